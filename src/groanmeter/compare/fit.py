"""Calibrate a model to a measurement: a bounded search over one comparison function.

``fit`` minimizes the overall error E of :func:`evaluate` (the function
``compare`` reports) over a :class:`~groanmeter.compare.space.ParameterSpace`:

1. **Global search** (``budget`` simulations): the given start points (an
   effect's own :meth:`~groanmeter.effects.base.Effect.search_starts`, or
   the nearest entries of the calibration bank,
   :mod:`groanmeter.compare.bank`), a line over the forcing level when it is
   free (the level decides the orbit type most), and a scrambled Sobol scan
   of the box; then Levenberg-Marquardt (:mod:`groanmeter.compare.optimize`)
   from the best two distinct points. Coexisting stick-slip orbits make the
   landscape discontinuous (docs/model.md section 2.6: "the transient decides"), so a local
   method alone stalls.
2. **Refinement**: the same search in boxes of half-width
   :data:`REFINE_WIDTHS` of each parameter's box around the optimum, each
   with :data:`REFINE_EVALUATIONS` simulations: a coarse scan cannot resolve
   the few-percent calibration errors that decide the fit.

Steady mode (the pedal is not measured) drives the model with the steady
release of :mod:`groanmeter.compare.simulation` at the free ``forcing_level``
(and ``forcing_fall_s`` when free), trying the release shapes until the
orbit lies near the measured stick-slip frequency. Measured mode drives
every event with its own measured force; the level is then not a
parameter. The fitted :attr:`FitResult.spec` holds everything simulated,
forcing and sample rate included, so ``compare --params`` of the written
file reproduces E.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from groanmeter.compare.comparison import comparison_of
from groanmeter.compare.discrepancy import Discrepancy, compare_features
from groanmeter.compare.features import Features
from groanmeter.compare.optimize import Search
from groanmeter.compare.simulation import (
    FAILED_ERROR,
    Evaluation,
    compare_run,
    evaluate_measured,
    onset_window,
    run_release,
)
from groanmeter.compare.space import FALL, LEVEL, ParameterSpace, split_values
from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.model.spec import ModelSpec

#: Default free parameters of ``fit`` besides every effect parameter.
DEFAULT_FREE = ("mu_k", "kb", LEVEL)
#: Default cap on the simulations of the global search.
DEFAULT_BUDGET = 60
#: Points of the line scan over the forcing level (other parameters at their start).
LEVEL_LINE_POINTS = 8
#: Half-widths of the refinement boxes around the optimum, fraction of each box.
REFINE_WIDTHS = (0.08, 0.03)
#: Simulations (cap) and Sobol scan points of each refinement stage.
REFINE_EVALUATIONS, REFINE_SCAN = 50, 16
#: Start value of the forcing level, N.
DEFAULT_LEVEL_N = 100.0


@dataclass
class FitResult:
    """What :func:`fit` found.

    Attributes
    ----------
    spec : ModelSpec
        The fitted model, exactly as simulated at the optimum (steady mode:
        with its steady forcing, duration and sample rate).
    evaluation : Evaluation
        The comparison at the optimum.
    mode : {"steady", "measured"}
    values : dict
        Fitted value of each free name.
    error_before : float
        E at the start point.
    history : list of float
        Best E so far after each simulation.
    wall_time_s : float
    measured : Features
        What was fitted.
    """

    spec: ModelSpec
    evaluation: Evaluation
    mode: str
    values: dict[str, float]
    error_before: float
    history: list[float]
    wall_time_s: float
    measured: Features

    @property
    def comparison(self):
        """The optimum as a :class:`~groanmeter.compare.comparison.Comparison` (every
        event accounted for)."""
        return comparison_of(self.measured, self.evaluation)

    @property
    def error(self) -> float:
        return self.evaluation.error

    @property
    def discrepancy(self) -> Discrepancy:
        return self.evaluation.pooled

    @property
    def free(self) -> list[str]:
        return list(self.values)

    @property
    def n_free(self) -> int:
        return len(self.values)

    @property
    def n_evaluations(self) -> int:
        return len(self.history)

    @property
    def level_n(self) -> float | None:
        """The fitted steady level gamma, N below the slip line (None in measured mode)."""
        forcing = self.spec.forcing
        return None if forcing is None or self.mode != "steady" else forcing.values["gamma"]

    def to_dict(self) -> dict:
        return {
            "mode": self.mode,
            "error_before": self.error_before,
            "error": self.error,
            "free": self.free,
            "values": dict(self.values),
            "model": self.spec.describe(),
            "n_evaluations": self.n_evaluations,
            "wall_time_s": self.wall_time_s,
            "history": list(self.history),
            "discrepancy": self.discrepancy.to_dict(),
            "events": [e.to_dict() for e in self.comparison.events],
        }


def default_free(spec: ModelSpec, *, mode: str = "steady") -> list[str]:
    """:data:`DEFAULT_FREE` (no level in measured mode) plus every effect parameter."""
    base = [n for n in DEFAULT_FREE if not (mode == "measured" and n == LEVEL)]
    return base + [f"{e.name}.{k}" for e in spec.effects for k in e.parameters]


def level_line_n() -> list[float]:
    """The forcing levels (N) of the level line: cell centres of the level's unit box."""
    space = ParameterSpace.create(ModelSpec(), [LEVEL])
    (level,) = space.parameters
    return [level.from_unit((i + 0.5) / LEVEL_LINE_POINTS) for i in range(LEVEL_LINE_POINTS)]


class Objective:
    """E of a spec with free values set, as a residual vector (the fit's one function).

    Steady mode: the release at the level (and fall) in ``values``, shapes tried
    until the orbit lies near the measured frequency, compared settled or aligned
    (:func:`~groanmeter.compare.simulation.compare_run`); measured mode: every
    event under its own force (:func:`~groanmeter.compare.simulation.evaluate_measured`).
    A parameter set without steady stick-slip scores :data:`FAILED_ERROR`.
    """

    def __init__(self, measured: Features, spec: ModelSpec, space: ParameterSpace, mode: str):
        self.measured, self.spec, self.space, self.mode = measured, spec, space, mode
        self.aligned_window = onset_window(measured) if mode == "steady" else None
        if mode == "measured":
            sizes = [compare_features(e, e).n_observations for e in measured.events]
            self.n_residual = sum(sizes)
        else:
            self.n_residual = compare_features(measured, measured).n_observations

    def spec_at(self, values: Mapping[str, float]) -> tuple[ModelSpec, dict[str, float]]:
        model, forcing = split_values(values)
        return self.spec.with_values(model), forcing

    def evaluation(self, values: Mapping[str, float]) -> Evaluation:
        spec, forcing = self.spec_at(values)
        if self.mode == "measured":
            return evaluate_measured(self.measured, spec)
        run = run_release(
            spec,
            forcing.get(LEVEL, DEFAULT_LEVEL_N),
            fall_s=forcing.get(FALL),
            target_hz=self.measured.overall.frequency_hz,
            aligned_window=self.aligned_window,
            fs_hz=spec.fs_hz,
        )
        return compare_run(self.measured, run)

    def __call__(self, u: np.ndarray) -> tuple[np.ndarray, Evaluation | None]:
        try:
            evaluation = self.evaluation(self.space.values(u))
        except (GroanmeterError, ModelError):
            return np.full(self.n_residual, FAILED_ERROR / math.sqrt(self.n_residual)), None
        return evaluation.residual, evaluation


def _zoomed_search(outer: Search, zoomed: ParameterSpace, budget: int) -> Search:
    """A refinement stage: the outer search's objective over ``zoomed``, with its
    progress report and map."""
    o = outer.objective
    objective = Objective(o.measured, o.spec, zoomed, o.mode)
    return Search(objective, zoomed.size, budget, outer.progress, outer.map_fn)


def fit(
    measured: Features,
    spec: ModelSpec,
    *,
    free: Sequence[str] | None = None,
    mode: str = "steady",
    bounds: Mapping[str, tuple[float, float]] | None = None,
    starts: Sequence[Mapping[str, float]] = (),
    start_values: Mapping[str, float] | None = None,
    budget: int = DEFAULT_BUDGET,
    n_scan: int | None = None,
    level_line: bool = True,
    descents: int = 2,
    each_start: bool = False,
    max_jacobians: int = 6,
    refine: Sequence[float] = REFINE_WIDTHS,
    refine_budget: int = REFINE_EVALUATIONS,
    seed: int = 0,
    progress: Callable[[int, int, float], None] | None = None,
    map_fn: Callable = map,
) -> FitResult:
    """Calibrate ``spec``'s free values to ``measured`` (module docstring).

    Parameters
    ----------
    measured : Features
    spec : ModelSpec
        Start values and every fixed value; its forcing is not used (steady
        mode fits the release, measured mode uses the events' forces).
    free : sequence of str, optional
        Names to fit (:mod:`groanmeter.compare.space`); default :func:`default_free`.
    mode : {"steady", "measured"}
    bounds : dict name -> (lo, hi), optional
        Override the default bounds.
    starts : sequence of dict
        Points scanned first (omitted names at their start, values clipped).
    start_values : dict, optional
        Start values of free names (default: the spec's; level 100 N).
    budget : int
        Simulations of the global search (the refinement adds ``refine_budget``
        per stage).
    n_scan : int, optional
        Sobol points; default min(max(8, 4 n_free), budget / 3); 0: none.
    level_line : bool
        Scan a line over the forcing level (when it is free).
    descents, each_start : int, bool
        Local descents from the best distinct points of the scan; with ``each_start``,
        from every start point first, then from ``descents`` others apart.
    max_jacobians : int
        Jacobians per descent (each costs one simulation per free parameter).
    refine : sequence of float
        Half-widths of the refinement stages; ``()``: none.
    seed : int
        Seed of the scrambled Sobol scan (the fit is deterministic).
    progress : callable(n_done, n_max, best_error), optional
        After every simulation.
    map_fn : callable
        An ordered map for the simulations of a scan or a Jacobian (an executor's
        ``map``; default serial). The fit is the same with any map.

    Raises
    ------
    GroanmeterError
        No parameter set in the range gives steady stick-slip.
    """
    started = time.perf_counter()
    if mode not in ("steady", "measured"):
        raise ModelError(f"{mode=} must be 'steady' or 'measured'")
    names = default_free(spec, mode=mode) if free is None else list(free)
    if mode == "measured" and {LEVEL, FALL} & set(names):
        raise ModelError(f"{LEVEL} and {FALL} are not free when a measured force drives the model")
    space = ParameterSpace.create(spec, names, bounds=bounds, starts=start_values)
    unknown = sorted({k for point in starts for k in point} - set(space.names))
    if unknown:
        raise ModelError(f"start point names {', '.join(unknown)}: not free")
    refine = tuple(refine) if space.size else ()
    cap = budget + len(refine) * refine_budget
    history: list[float] = []

    def report(_n: int, _cap: int, best: float) -> None:
        history.append(best if not history else min(best, history[-1]))
        if progress is not None:
            progress(len(history), cap, history[-1])

    objective = Objective(measured, spec, space, mode)
    search = Search(objective, space.size, budget, report, map_fn)
    first = search.evaluate(space.start_unit)
    error_before = first.error
    points = [space.unit(p) for p in starts] + _scan_points(
        space, level_line=level_line, n_scan=n_scan, budget=budget, seed=seed
    )
    trials = search.scan(points)
    for trial in search.descent_trials(trials[: len(starts)] if each_start else [], descents):
        search.local(trial, max_jacobians=max_jacobians)
    if search.best is None:
        raise GroanmeterError(
            f"{measured.source}: no parameter set in the fit's range gives steady stick-slip"
        )
    best_values, best_eval = space.values(search.best.u), search.best.payload
    for width in refine:
        zoomed = space.zoom(best_values, width)
        inner = _zoomed_search(search, zoomed, refine_budget)
        inner.evaluate(zoomed.unit(best_values))
        inner.scan(_sobol(zoomed.size, REFINE_SCAN, seed))
        for trial in inner.best_trials(1):
            inner.local(trial, max_jacobians=max_jacobians)
        if inner.best is not None and inner.best.error < best_eval.error:
            best_values, best_eval = zoomed.values(inner.best.u), inner.best.payload
    fitted = dataclasses.replace(best_eval.spec, effect_files=spec.effect_files)
    return FitResult(
        spec=fitted,
        evaluation=best_eval,
        mode=mode,
        values=best_values,
        error_before=error_before,
        history=history,
        wall_time_s=time.perf_counter() - started,
        measured=measured,
    )


def _sobol(n_dims: int, n_points: int, seed: int) -> list[np.ndarray]:
    """``n_points`` of a scrambled Sobol sequence in the unit box (deterministic)."""
    if n_dims == 0 or n_points <= 0:
        return []
    m = max(0, math.ceil(math.log2(n_points)))
    return list(qmc.Sobol(n_dims, scramble=True, seed=seed).random_base2(m)[:n_points])


def _scan_points(space: ParameterSpace, *, level_line: bool, n_scan, budget: int, seed: int):
    """The line over the forcing level (others at their start), then the Sobol scan."""
    points = []
    if LEVEL in space and level_line:
        i = space.names.index(LEVEL)
        for k in range(LEVEL_LINE_POINTS):
            u = space.start_unit.copy()
            u[i] = (k + 0.5) / LEVEL_LINE_POINTS
            points.append(u)
    n_scan = min(max(8, 4 * space.size), budget // 3) if n_scan is None else n_scan
    return points + _sobol(space.size, n_scan, seed)


def calibrate(
    measured: Features,
    spec: ModelSpec,
    *,
    free: Sequence[str] | None = None,
    fixed: Sequence[str] = (),
    mode: str = "steady",
    budget: int = DEFAULT_BUDGET,
    bank_starts: int = 4,
    seed: int = 0,
    map_fn: Callable = map,
    progress: Callable[[int, int, float], None] | None = None,
    bank_progress: Callable[[int, int], None] | None = None,
) -> FitResult:
    """:func:`fit` from the best start points there are: what ``groanmeter fit`` runs.

    Free by default: the calibrated parameters
    (:data:`~groanmeter.compare.space.CALIBRATED`) except ``fixed``, plus every
    effect parameter. In steady mode the fit starts from the calibration bank's
    nearest entries (the baseline bank; with one effect, that effect's bank) and
    from the effects' own hints (:mod:`groanmeter.compare.starts`), then
    descends from the best of them and of the level line.
    """
    from groanmeter.compare import starts as start_points
    from groanmeter.compare.space import CALIBRATED

    effects = [type(e) for e in spec.effects]
    if free is None:
        base = [n for n in CALIBRATED if n not in fixed and not (mode == "measured" and n == LEVEL)]
        free = base + [f"{e.name}.{k}" for e in spec.effects for k in e.parameters]
    free = list(free)
    points: list[dict[str, float]] = []
    if mode == "steady":
        calibrated = [n for n in free if "." not in n]
        effect = effects[0] if len(effects) == 1 else None
        if effect is not None:  # its bank when there is one (a user's is built by diagnose)
            points += start_points.bank_starts(
                measured, free, bank_starts, effect=effect, build_missing=False
            )
        if calibrated and not points:
            points += start_points.bank_starts(
                measured, free, bank_starts, map_fn=map_fn, progress=bank_progress
            )
        points += start_points.hint_starts(measured, spec, effects, free, levels_n=level_line_n())
    return fit(
        measured,
        spec,
        free=free,
        mode=mode,
        starts=[{k: v for k, v in p.items() if k in free} for p in points],
        budget=max(budget, len(points) + 1),
        descents=max(2, min(len(points), bank_starts)),
        seed=seed,
        progress=progress,
        map_fn=map_fn,
    )
