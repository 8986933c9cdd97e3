"""Solvers of the stick-slip model: the fast event-located default and the paper's RK path.

``simulate(system, fs_hz=48000, solver="fast")`` is the one entry point;
``solver`` is ``"fast"``, ``"paper-rk23"`` or ``"paper-rk45"``.
"""

from __future__ import annotations

import importlib

from groanmeter.errors import ModelError

SOLVERS = {
    "fast": ("groanmeter.sim.fast", "simulate_fast", {}),
    "paper-rk23": ("groanmeter.sim.paper", "simulate_paper", {"method": "RK23"}),
    "paper-rk45": ("groanmeter.sim.paper", "simulate_paper", {"method": "RK45"}),
}


def simulate(system, *, fs_hz: float = 48000.0, solver: str = "fast", **options):
    """Integrate ``system`` (a ModelSystem) over [0, system.duration_s]; return a SimResult.

    ``options`` go to the solver function (e.g. ``substeps`` of the fast solver).
    """
    try:
        module_name, function_name, kwargs = SOLVERS[solver.lower()]
    except KeyError:
        raise ModelError(f"unknown solver {solver!r}; choose from {', '.join(SOLVERS)}") from None
    if not fs_hz > 0:
        raise ModelError(f"{fs_hz=} must be > 0")
    function = getattr(importlib.import_module(module_name), function_name)
    return function(system, fs_hz=fs_hz, **kwargs, **options)
