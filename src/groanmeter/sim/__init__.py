"""Solvers of the stick-slip model: the fast event-located default and the paper's RK path.

``simulate(system, fs_hz=48000, solver="fast")`` is the one entry point;
``solver`` names an entry of :data:`SOLVERS` (case-insensitive): ``"fast"``,
``"paper-rk23"`` or ``"paper-rk45"``. ``SOLVERS.register(name, function)``
adds one: ``function(system, *, fs_hz, **options) -> SimResult``.
"""

from __future__ import annotations

from groanmeter.errors import ModelError
from groanmeter.registry import Registry


def _fast(system, **options):
    from groanmeter.sim.fast import simulate_fast

    return simulate_fast(system, **options)


def _paper_rk23(system, **options):
    from groanmeter.sim.paper import simulate_paper

    return simulate_paper(system, method="RK23", **options)


def _paper_rk45(system, **options):
    from groanmeter.sim.paper import simulate_paper

    return simulate_paper(system, method="RK45", **options)


#: Solver name -> function; each imports its module at its first run.
SOLVERS = Registry(
    "solver",
    builtins={"fast": _fast, "paper-rk23": _paper_rk23, "paper-rk45": _paper_rk45},
    error=ModelError,
)


def simulate(system, *, fs_hz: float = 48000.0, solver: str = "fast", **options):
    """Integrate ``system`` (a ModelSystem) over [0, system.duration_s]; return a SimResult.

    ``options`` go to the solver function (e.g. ``substeps`` of the fast solver).
    """
    function = SOLVERS.get(solver)
    if not fs_hz > 0:
        raise ModelError(f"{fs_hz=} must be > 0")
    return function(system, fs_hz=fs_hz, **options)
