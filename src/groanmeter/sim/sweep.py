"""Parameter sweeps of the stick-slip model: motion type and stick-slip frequency maps.

A sweep is a *description* (:class:`SweepSpec`: the
:class:`~groanmeter.model.spec.ModelSpec` every point starts from, plus a
grid of values) separate from how it runs (serially or in local processes,
like a batch job, DESIGN.md). Every grid point is the spec with the point's values set by
:meth:`ModelSpec.with_values <groanmeter.model.spec.ModelSpec.with_values>`;
it is simulated with the spec's solver, sample rate and substeps, and measured:

- the motion type (:func:`groanmeter.sim.orbit.classify_motion`): "stuck",
  "steady sliding", "stick-slip" (with its stick phases per period) or
  "irregular" (paper section 7 types I-IV; docs/model.md sections 2.6, 3.5);
- the stick-slip frequency (Hz) of that orbit, 1 / its period over the last
  0.5 s (``classify_motion``), NaN where there is none;
- the slip rate (slip onsets per second over the same window, Hz), defined
  for irregular motion too;
- the transition log.

Grid parameter names (case-sensitive):

- any :class:`~groanmeter.model.parameters.ModelParams` field (``mu_k``,
  ``mu_s``, ``kb``, ``dt``, ...);
- a value of the spec's forcing (:class:`~groanmeter.model.spec.ForcingSpec`,
  set as ``forcing.<name>``): Case I ``gamma`` (N), ``beta`` (1/s),
  ``length_s`` (alias ``L``, s), ``delay_s`` (s, sets ``length_s``), ``eps``,
  ``tau_s`` (s, sets ``beta``); Case II ``gamma`` (N), ``tau_s`` (alias
  ``tau``, s), ``offset_n`` (N), or ``beta`` (1/s, sets tau_s =
  atanh(0.995)/beta); constant ``force_n`` (N);
- effect parameters as ``effect.param`` (e.g. ``stribeck.vs``); an effect
  named in the grid but not in the spec is added with its defaults.

Points run on an executor of :mod:`groanmeter.executors` (serially, or in
forked local worker processes that inherit the imports, compiled kernels and
the one-BLAS-thread environment the CLI sets), several points per task so
the per-task overhead is amortized; Ctrl-C stops the workers at once. Results
do not depend on the number of jobs.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from groanmeter.effects.registry import get_effect
from groanmeter.errors import ModelError
from groanmeter.executors import make_executor
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import FORCING_ALIASES, FORCING_DEFAULTS, ModelSpec
from groanmeter.model.system import ModelSystem
from groanmeter.sim.result import TRANSITION_DTYPE

log = logging.getLogger(__name__)

#: Motion types and their integer codes in the HDF5 map.
MOTION_CODES = {"stuck": 0, "steady sliding": 1, "stick-slip": 2, "irregular": 3}

#: Units of the forcing values and their aliases.
FORCING_UNITS = {
    "gamma": "N", "beta": "1/s", "length_s": "s", "L": "s", "delay_s": "s", "eps": "-",
    "tau_s": "s", "tau": "s", "offset_n": "N", "force_n": "N",
}  # fmt: skip

#: The forcing's case as the sweep's description (and HDF5 ``spec``) names it.
CASE_NAMES = {"case_I": "I", "case_II": "II", "constant": "constant"}

#: Grid points per process task: enough to amortize pickling and scheduling.
MIN_CHUNK = 4


@dataclass(frozen=True)
class SweepSpec:
    """Picklable description of the model every sweep point starts from.

    Parameters
    ----------
    model : ModelSpec
        Parameters, effects, forcing (Case I, Case II or constant; a measured
        force history cannot be swept), duration and solver settings (solver,
        ``fs_hz``, ``substeps``) of every point. The fast solver locates
        events exactly at any rate, so the sample rate only bounds the
        effects' step (the CLI's default is 8 kHz).
    """

    model: ModelSpec

    def __post_init__(self) -> None:
        forcing = self.model.forcing
        if forcing is None:
            raise ModelError("a sweep needs a forcing: case_I, case_II or constant")
        if forcing.kind not in CASE_NAMES:
            raise ModelError(
                "a measured (tabulated) force history cannot be swept; "
                "use a case_I, case_II or constant forcing"
            )

    @property
    def case(self) -> str:
        """The forcing case: ``"I"``, ``"II"`` or ``"constant"``."""
        return CASE_NAMES[self.model.forcing.kind]

    @property
    def duration_s(self) -> float:
        """Simulated time per point, s."""
        return self.model.simulated_duration_s

    def _forcing_names(self) -> list[str]:
        kind = self.model.forcing.kind
        extra = ["force_n"] if kind == "constant" else []
        return [*FORCING_DEFAULTS[kind], *FORCING_ALIASES[kind], *extra]

    def parameter_kind(self, name: str) -> str:
        """'model', 'forcing' or 'effect' for a grid parameter name; unknown names raise."""
        if "." in name:
            return "effect"
        if name in ModelParams.names():
            return "model"
        if name in self._forcing_names():
            return "forcing"
        raise ModelError(
            f"unknown sweep parameter {name!r} for case {self.case}; use a model parameter "
            f"({', '.join(ModelParams.names())}), a forcing parameter "
            f"({', '.join(self._forcing_names())}) or effect.param"
        )

    def value_name(self, name: str) -> str:
        """The :meth:`ModelSpec.with_values` name of a grid parameter (``forcing.gamma``)."""
        return f"forcing.{name}" if self.parameter_kind(name) == "forcing" else name

    def parameter_unit(self, name: str) -> str:
        """The unit of a grid parameter ('' when unknown)."""
        kind = self.parameter_kind(name)
        if kind == "model":
            return ModelParams.describe()[name]["unit"]
        if kind == "forcing":
            return FORCING_UNITS[name]
        effect, _, key = name.partition(".")
        spec = get_effect(effect).parameters.get(key)
        return spec.unit if spec else ""

    def check_grid(self, names: Sequence[str]) -> None:
        """Refuse unknown names and two names for one forcing value (``tau`` and ``beta``)."""
        aliases = FORCING_ALIASES[self.model.forcing.kind]
        owner: dict[str, str] = {}
        for name in names:
            if self.parameter_kind(name) != "forcing":
                continue
            target = aliases.get(name, name)
            if target in owner:
                raise ModelError(
                    f"case {self.case} forcing: sweep {owner[target]} or {name}, not both "
                    f"(both set {target})"
                )
            owner[target] = name

    def point(self, overrides: Mapping[str, float] | None = None) -> ModelSpec:
        """The ModelSpec of one grid point: the spec with ``overrides`` set.

        Forcing aliases are set last, so that one derived from other values
        (Case I ``delay_s`` from ``beta`` and ``eps``) sees the point's values.
        """
        overrides = dict(overrides or {})
        self.check_grid(list(overrides))
        aliases = FORCING_ALIASES[self.model.forcing.kind]
        ordered = sorted(overrides, key=lambda n: n in aliases and "." not in n)
        return self.model.with_values({self.value_name(n): overrides[n] for n in ordered})

    def build(self, overrides: Mapping[str, float] | None = None) -> ModelSystem:
        """The ModelSystem of one grid point (:meth:`point`)."""
        return self.point(overrides).system()

    def describe(self) -> dict:
        model = self.model
        return {
            "case": self.case,
            "params": model.params.to_dict(),
            "forcing": dict(model.forcing.values),
            "effects": [repr(e) for e in model.effects],
            "duration_s": self.duration_s,
            "fs_hz": model.fs_hz,
            "solver": model.solver,
            "substeps": model.substeps,
        }


@dataclass(frozen=True)
class PointResult:
    """What one grid point gives: motion type, frequency (Hz), stick phases, transitions."""

    motion: str
    frequency_hz: float
    stick_phases_per_period: int
    slip_rate_hz: float
    transitions: np.ndarray  # structured (time_s, is_slip, direction)
    wall_time_s: float


@dataclass
class SweepResult:
    """A sweep's grid and, per point, its motion type and stick-slip frequency.

    Arrays have the grid's shape (one axis per swept parameter, in order).
    """

    names: list[str]
    axes: list[np.ndarray]
    motion: np.ndarray  # str
    frequency_hz: np.ndarray
    stick_phases_per_period: np.ndarray
    slip_rate_hz: np.ndarray
    transitions: list[np.ndarray]  # flat, C order of the grid
    spec: dict
    jobs: int
    wall_time_s: float
    units: list[str] = field(default_factory=list)

    #: Motion type -> the integer code of :attr:`motion_codes`.
    MOTION_CODES: ClassVar[dict[str, int]] = MOTION_CODES

    def label(self, axis: int) -> str:
        """Axis label: parameter name with its unit."""
        unit = self.units[axis] if axis < len(self.units) else ""
        return f"{self.names[axis]} ({unit})" if unit else self.names[axis]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @property
    def motion_codes(self) -> np.ndarray:
        """Motion types as integer codes (:data:`MOTION_CODES`)."""
        return np.vectorize(MOTION_CODES.__getitem__, otypes=[np.int8])(self.motion)

    def points(self) -> list[dict]:
        """One dict per grid point (C order): parameter values, type, frequency, counts."""
        rows = []
        for flat, index in enumerate(np.ndindex(*self.shape)):
            row = {
                name: float(axis[i])
                for name, axis, i in zip(self.names, self.axes, index, strict=True)
            }
            row.update(
                motion=str(self.motion[index]),
                frequency_hz=float(self.frequency_hz[index]),
                stick_phases_per_period=int(self.stick_phases_per_period[index]),
                slip_rate_hz=float(self.slip_rate_hz[index]),
                transitions=int(len(self.transitions[flat])),
            )
            rows.append(row)
        return rows

    def to_dict(self) -> dict:
        return {
            "parameters": {n: a.tolist() for n, a in zip(self.names, self.axes, strict=True)},
            "units": dict(zip(self.names, self.units, strict=False)),
            "spec": self.spec,
            "jobs": self.jobs,
            "wall_time_s": self.wall_time_s,
            "points": self.points(),
        }

    def transition_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Every point's transitions in one structured array, and the offsets of each point.

        Point k (C order of the grid) owns rows ``offsets[k]:offsets[k + 1]``.
        """
        offsets = np.concatenate([[0], np.cumsum([len(t) for t in self.transitions])])
        flat = (
            np.concatenate(self.transitions)
            if self.transitions
            else np.zeros(0, dtype=TRANSITION_DTYPE)
        )
        return flat.astype(TRANSITION_DTYPE), offsets.astype(np.int64)


def measure_point(
    system: ModelSystem, solver: str = "fast", fs_hz: float = 8000.0, substeps: int = 1
) -> PointResult:
    """Simulate one system and classify its motion (the work of one grid point).

    ``substeps``: the fast solver's internal steps per output sample.
    """
    from groanmeter.sim import orbit, simulate

    started = time.perf_counter()
    options = {"substeps": substeps} if solver == "fast" else {}
    result = simulate(system, fs_hz=fs_hz, solver=solver, **options)
    motion = orbit.classify_motion(result)
    frequency = motion["frequency_hz"]
    transitions = result.transition_table()
    return PointResult(
        motion=motion["type"],
        frequency_hz=float("nan") if frequency is None else float(frequency),
        stick_phases_per_period=int(motion["stick_phases_per_period"] or 0),
        slip_rate_hz=float(motion["slip_rate_hz"]),
        transitions=transitions,
        wall_time_s=time.perf_counter() - started,
    )


def _run_point(task: tuple) -> PointResult:
    """Worker: one grid point ``(spec, overrides)``."""
    spec, overrides = task
    if isinstance(spec, SweepSpec):
        point = spec.point(overrides)
        return measure_point(point.system(), point.solver, point.fs_hz, point.substeps)
    return measure_point(spec(overrides), "fast", 8000.0)


def parse_values(text: str) -> np.ndarray:
    """``"20:600:30"`` (START:STOP:STEP, STOP included when on the grid) or ``"0.1,0.4"``."""
    text = text.strip()
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not step > 0 or stop < start:
                raise ModelError(f"range {text!r} needs STEP > 0 and STOP >= START")
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            return start + step * np.arange(count)
        values = np.array([float(x) for x in text.split(",") if x.strip()])
    except ValueError:
        raise ModelError(f"{text!r} is not START:STOP:STEP or a comma list of numbers") from None
    if values.size == 0:
        raise ModelError(f"{text!r} gives no values")
    return values


def run_sweep(
    spec: SweepSpec | ModelSpec | Callable[[dict[str, float]], ModelSystem],
    grid: Mapping[str, Sequence[float]],
    *,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Simulate and classify every point of ``grid`` (the Cartesian product of its values).

    Parameters
    ----------
    spec : SweepSpec, ModelSpec or callable
        The base model (a ModelSpec is taken as ``SweepSpec(spec)``); or a
        picklable (module-level) function mapping a point's ``{name: value}``
        to a ModelSystem (then solved by the fast solver at 8 kHz).
    grid : mapping name -> values
        Swept parameters (module docstring) and their values, in axis order.
    jobs : int, optional
        Worker processes; default ``os.cpu_count()``. ``1`` runs serially in
        this process.
    progress : callable(done, total), optional
        Called after each finished point with the number of points done.

    Returns
    -------
    SweepResult
    """
    if not grid:
        raise ModelError("a sweep needs at least one parameter to vary")
    if isinstance(spec, ModelSpec):
        spec = SweepSpec(spec)
    names = list(grid)
    axes = [np.asarray(grid[n], dtype=float).ravel() for n in names]
    if any(a.size == 0 for a in axes):
        raise ModelError("every swept parameter needs at least one value")
    if isinstance(spec, SweepSpec):
        spec.check_grid(names)
        spec.build({n: a[0] for n, a in zip(names, axes, strict=True)})  # fail early, here
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise ModelError(f"{jobs=} must be >= 1")
    points = [
        (spec, dict(zip(names, map(float, values), strict=True)))
        for values in itertools.product(*axes)
    ]
    chunk = 1 if jobs == 1 else max(MIN_CHUNK, math.ceil(len(points) / (4 * jobs)))
    if not isinstance(spec, SweepSpec) or spec.model.solver == "fast":
        from groanmeter.sim.fast import load_kernels

        load_kernels()  # here, once: forked workers inherit the compiled kernels
    started = time.perf_counter()
    with make_executor(jobs, n_tasks=math.ceil(len(points) / chunk)) as executor:
        ordered = list(executor.map(_run_point, points, chunksize=chunk, progress=progress))
    shape = tuple(a.size for a in axes)
    return SweepResult(
        names=names,
        axes=axes,
        motion=np.array([r.motion for r in ordered], dtype=object).reshape(shape),
        frequency_hz=np.array([r.frequency_hz for r in ordered]).reshape(shape),
        stick_phases_per_period=np.array(
            [r.stick_phases_per_period for r in ordered], dtype=np.int64
        ).reshape(shape),
        slip_rate_hz=np.array([r.slip_rate_hz for r in ordered]).reshape(shape),
        transitions=[r.transitions for r in ordered],
        spec=spec.describe() if isinstance(spec, SweepSpec) else {"factory": repr(spec)},
        jobs=jobs,
        wall_time_s=time.perf_counter() - started,
        units=[spec.parameter_unit(n) for n in names] if isinstance(spec, SweepSpec) else [],
    )
