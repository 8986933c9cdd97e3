"""Name the physical effect a model is missing, or say that none or no known one is.

``diagnose`` turns "which effect explains where the model fails?" into a
model comparison on the features ``compare`` uses, with ``fit`` as the only
optimizer (:func:`groanmeter.compare.fit.fit`):

1. **Baseline.** The paper's model with the parameters vehicles vary
   calibrated (:data:`groanmeter.compare.space.CALIBRATED`, minus any value
   the user fixed): a mis-set stiffness, damping or friction coefficient is
   calibration, not a missing effect. The fit starts from the calibration
   bank's entries nearest the measurement (:mod:`groanmeter.compare.bank`).
2. **Candidates.** Every effect in the registry that acceleration channels can
   reveal is fitted with the baseline's free parameters plus its own
   (:func:`fit_candidates`, on the executor): from its bank's nearest
   entries (the effect sampled jointly with the calibrated parameters), from
   the calibrated baseline with the effect at its vanishing limit (the
   candidate nests the baseline), from the effect's own hints and a scan of
   its parameters at the baseline's calibration, and, for an effect with
   hints, the baseline calibrated afresh with the effect held at each hint
   (an effect that moves the orbit is absorbed by a calibration far from the
   one that fits with it). Then the
   baseline is refitted from the best candidate calibration when that fits
   better (:func:`polish_baseline`): a candidate that wins by re-calibrating
   is not evidence of the effect. Effects the features cannot see are
   reported as not identifiable, unless the recording has a brake input in N
   and the effect acts on the force path: they get the force-timing test
   (:mod:`groanmeter.compare.timing`).
3. **Score.** BIC on the residual vector r (sum r^2 = E^2):
   score = n_eff ln(E_c^2 / E_b^2) + (k_c - k_b) ln(n_eff), negative when the
   candidate is better; n_eff counts the phase-averaged cycle as its resolved
   harmonics (:data:`Settings.cycle_dof`) and every other component as one
   (:func:`effective_observations`).
4. **Verdict.** The best-scoring candidate whose score is below
   -``score_margin`` (a force-timing candidate: -``timing_margin``) and that
   removes at least ``min_reduction`` of the baseline error (each threshold
   alone is past every development control), or ``floor_reduction`` when the
   baseline is already within the noise floor; a timing test whose baseline
   is more than :data:`~groanmeter.compare.timing.TIMING_VALID_S` off is no
   evidence;
   else ``none`` when the calibrated baseline is within the noise floor, and
   ``unexplained``, with the residual's signature, when it is not. The
   thresholds are set by rule from development recordings without any hidden
   effect (docs/design/diagnose.md); they are in :class:`Settings`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from groanmeter.compare.discrepancy import WEIGHTS, Discrepancy
from groanmeter.compare.features import BrakeInput, Features, extract_features
from groanmeter.compare.fit import FitResult, fit
from groanmeter.compare.signature import Signature, residual_signature
from groanmeter.compare.simulation import COMPARE_FS_HZ, Evaluation
from groanmeter.compare.space import CALIBRATED, LEVEL, ParameterSpace
from groanmeter.compare.starts import (
    bank_starts,
    hint_starts,
    neutral_effect,
    scan_starts,
    search_bounds,
)
from groanmeter.compare.timing import force_timing_test
from groanmeter.effects.base import Effect
from groanmeter.effects.registry import available_effects, get_effect, load_effect_file
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording
from groanmeter.model.spec import ModelSpec


@dataclass(frozen=True)
class Settings:
    """Thresholds and budgets of a diagnosis (module docstring).

    Attributes
    ----------
    noise_floor : float
        Calibrated baseline error below which the model is adequate: ``none``
        rather than ``unexplained`` when no candidate passes, and the end of the
        forward selection.
    score_margin : float
        A candidate must improve BIC by more than this.
    timing_margin : float
        The same for a force-timing candidate (its own rule, on development
        controls with a force channel).
    min_reduction : float
        ... and remove at least this fraction of the baseline error.
    floor_reduction : float
        ... or at least this fraction when the calibrated baseline is already within
        ``noise_floor`` (a feature candidate; :func:`required_reduction`).
    cycle_dof : int
        Independent observations credited to the phase-averaged cycle.
    bank_starts : int
        Nearest bank entries each candidate search starts from.
    baseline_starts : int
        Nearest bank entries the baseline descends from, each of them.
    baseline_budget, candidate_budget : int
        Simulations of the baseline fit and of each candidate stage.
    recalibration_range : float
        A candidate stage from the calibrated baseline moves its calibrated
        values within value / this .. value * this.
    max_effects : int
        Rounds of the forward selection: effects named at most.
    seed : int
    """

    noise_floor: float = 0.08
    score_margin: float = 6.0
    timing_margin: float = 13.0
    min_reduction: float = 0.30
    floor_reduction: float = 0.70
    cycle_dof: int = 12
    bank_starts: int = 4
    baseline_starts: int = 8
    baseline_budget: int = 300
    candidate_budget: int = 80
    recalibration_range: float = 1.3
    max_effects: int = 3
    seed: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# -- the criterion ------------------------------------------------------------------
def effective_observations(discrepancy: Discrepancy, cycle_dof: int = Settings.cycle_dof) -> int:
    """Independent observations in a discrepancy's residual vector: the cycle counts as
    ``cycle_dof`` (its resolved harmonics), every other weighted component as one."""
    present = [name for name, c in discrepancy.components.items() if c.weight > 0]
    return sum(cycle_dof if name == "cycle" else 1 for name in present if name in WEIGHTS)


def required_reduction(baseline_error: float, settings: Settings, *, timed: bool = False) -> float:
    """The fraction of the baseline error a candidate must remove to explain it.

    ``min_reduction``; for a feature candidate on a baseline already within the
    noise floor, ``floor_reduction``: there the paper model is as close as
    recordings without a missing effect get, and held-out controls below the floor
    lost up to 43 % of their error to a re-calibrating candidate (docs/design/
    diagnose.md, Thresholds). A force-timing candidate's reduction is of its timing
    residual, which the floor does not measure.
    """
    if timed or baseline_error > settings.noise_floor:
        return settings.min_reduction
    return max(settings.min_reduction, settings.floor_reduction)


def information_criterion(error: float, n_params: int, n_eff: int) -> float:
    """BIC = n_eff ln(E^2 / n_eff) + k ln(n_eff) for overall error E (sum r^2 = E^2)."""
    return n_eff * math.log(max(error, 1e-12) ** 2 / n_eff) + n_params * math.log(n_eff)


# -- stages ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CandidateJob:
    """Everything one candidate fit needs (picklable, for worker processes)."""

    measured: Features
    effect: str
    start: ModelSpec
    baseline: ModelSpec
    baseline_values: dict[str, float]
    free: tuple[str, ...]
    effect_files: tuple[str, ...]
    settings: Settings
    slip_residual_hz: float


@dataclass
class CandidateFit:
    """One candidate's best fit (or why it failed)."""

    effect: str
    fit: FitResult | None
    n_free: int
    n_evaluations: int
    wall_time_s: float
    baseline_free: tuple[str, ...] = ()
    failed: str = ""

    @property
    def error(self) -> float | None:
        return None if self.fit is None else self.fit.error

    @property
    def calibration(self) -> dict[str, float]:
        """The candidate's values of the baseline's free names (the calibrated parameters
        and, after a first round, the effects the baseline already has)."""
        if self.fit is None:
            return {}
        return {k: v for k, v in self.fit.values.items() if k in self.baseline_free}


#: A candidate fit's searches (:func:`run_search`), each its own task on the executor,
#: largest budget first: a round's searches of all candidates balance over the workers.
#: ``recalibrate`` runs once per hint of an effect that has hints (:func:`search_tasks`).
SEARCHES = ("bank", "recalibrate", "nested", "hints")


@dataclass(frozen=True)
class CandidateSearch:
    """One search of one candidate fit (picklable); ``held``: the effect's values a
    ``recalibrate`` search holds, ``starts``: the calibration-bank entries it starts
    from (the same for every hint of a candidate, looked up once)."""

    job: CandidateJob
    search: str
    held: tuple[tuple[str, float], ...] = ()
    starts: tuple[dict[str, float], ...] = ()


@dataclass(frozen=True)
class SearchOutcome:
    """A search's fit, or (fit None) why it failed; fit None and nothing failed: a
    recalibration whose held hint groans nowhere in the calibrated ranges."""

    fit: FitResult | None
    wall_time_s: float
    failed: str = ""


def _names(job: CandidateJob) -> tuple[type[Effect], list[str]]:
    """The candidate's effect class (its file loaded in this process) and free names."""
    for path in job.effect_files:
        load_effect_file(path)
    cls = get_effect(job.effect)
    return cls, [*job.free, *(f"{cls.name}.{k}" for k in cls.parameters)]


def run_search(task: CandidateSearch) -> SearchOutcome:
    """One of a candidate's searches (top level, so worker processes can run it).

    ``bank``: from the effect bank's entries nearest the measurement, every free
    value. ``nested``: from the calibrated baseline with the effect at its
    vanishing limit, the calibrated values within ``recalibration_range`` (the
    candidate nests the baseline: its start is the baseline's point). ``hints``:
    from the effect's hints and a scan of its own parameters
    (:func:`~groanmeter.compare.starts.scan_starts`) at the baseline's calibration,
    inside the same box. ``recalibrate``: the effect held at one hint, the
    baseline's free values calibrated afresh from the calibration bank's nearest
    entries and the level line, as the baseline was: an effect that moves the
    orbit (a caliper mode the baseline absorbed by moving mu_k, kb and the
    level) needs a calibration far outside the recalibration box. A hint where
    nothing groans is no fit, not a failure.
    """
    started = time.perf_counter()
    job, s = task.job, task.job.settings
    try:
        cls, names = _names(job)
        box = search_bounds(cls)
        if task.search == "recalibrate":
            held = dict(task.held)
            try:
                result = fit(
                    job.measured,
                    job.baseline.with_effects([neutral_effect(cls)]).with_values(held),
                    free=list(job.free),
                    starts=task.starts,
                    budget=s.candidate_budget,
                    n_scan=0,
                    level_line=LEVEL in job.free,
                    descents=2,
                    max_jacobians=3,
                    refine=(),
                    seed=s.seed,
                )
            except GroanmeterError:
                return SearchOutcome(None, time.perf_counter() - started)
            result = dataclasses.replace(result, values={**result.values, **held})
            return SearchOutcome(result, time.perf_counter() - started)
        if task.search == "bank":
            starts = bank_starts(job.measured, names, s.bank_starts, effect=cls)
            result = fit(
                job.measured,
                job.start.with_effects([neutral_effect(cls)]),
                free=names,
                bounds=box,
                starts=starts,
                budget=s.candidate_budget * 2,
                n_scan=0,
                level_line=False,
                descents=min(2, len(starts)),
                max_jacobians=3,
                refine=(),
                seed=s.seed,
            )
            return SearchOutcome(result, time.perf_counter() - started)
        nested = job.baseline.with_effects([neutral_effect(cls)])
        within = ParameterSpace.create(nested, job.free).bounds()
        recalibration = recalibration_bounds(job.baseline_values, s.recalibration_range, within)
        bounds = {**box, **recalibration}
        if task.search == "nested":
            result = fit(
                job.measured,
                nested,
                free=names,
                bounds=bounds,
                start_values=job.baseline_values,
                budget=s.candidate_budget,
                n_scan=4,
                level_line=False,
                descents=1,
                max_jacobians=4,
                refine=(),
                seed=s.seed,
            )
            return SearchOutcome(result, time.perf_counter() - started)
        levels = [job.baseline_values[LEVEL]] if LEVEL in job.baseline_values else []
        hints = hint_starts(
            job.measured,
            nested,
            [cls],
            names,
            levels_n=levels,
            slip_residual_hz=job.slip_residual_hz,
        ) + scan_starts(cls, nested.params, seed=s.seed)
        result = fit(
            job.measured,
            nested,
            free=names,
            bounds=bounds,
            start_values=job.baseline_values,
            starts=hints,
            budget=len(hints) + s.candidate_budget // 2,
            n_scan=0,
            level_line=False,
            descents=1,
            max_jacobians=3,
            refine=(),
            seed=s.seed,
        )
        return SearchOutcome(result, time.perf_counter() - started)
    except GroanmeterError as exc:
        return SearchOutcome(None, time.perf_counter() - started, str(exc))


def refine_candidate(item: tuple[CandidateJob, list[SearchOutcome]]) -> CandidateFit:
    """A candidate's fit from its searches (top level, for worker processes): the best
    search refined in every free value; the best of all counts. A failed search fails
    the candidate."""
    started = time.perf_counter()
    job, outcomes = item
    searched = sum(o.wall_time_s for o in outcomes)
    cls, names = _names(job)
    failed = next((o.failed for o in outcomes if o.failed), "")
    fits = [o.fit for o in outcomes if o.fit is not None]
    if not failed and not fits:
        failed = "no search gave steady stick-slip"
    if not failed:
        best = min(fits, key=lambda f: f.error)
        try:
            final = fit(
                job.measured,
                best.spec,
                free=names,
                bounds=search_bounds(cls),
                start_values=best.values,
                budget=1,
                n_scan=0,
                level_line=False,
                descents=0,
                refine=(0.03,),
                refine_budget=job.settings.candidate_budget // 2,
                seed=job.settings.seed,
            )
        except GroanmeterError as exc:
            failed = str(exc)
        else:
            fits.append(final)
    elapsed = searched + time.perf_counter() - started
    if failed:
        return CandidateFit(job.effect, None, len(names), 0, elapsed, job.free, failed)
    best = min(fits, key=lambda f: f.error)
    used = sum(f.n_evaluations for f in fits)
    return CandidateFit(job.effect, best, len(names), used, elapsed, job.free)


def search_tasks(jobs: Sequence[CandidateJob]) -> list[CandidateSearch]:
    """Every search of every candidate, in :data:`SEARCHES` order: one ``recalibrate``
    per hint (:func:`~groanmeter.compare.starts.hint_starts` at the baseline's
    slipping-phase residual peak; no simulation) of an effect that has hints, each
    from the candidate's nearest calibration-bank entries."""
    tasks = []
    for search in SEARCHES:
        for job in jobs:
            if search != "recalibrate":
                tasks.append(CandidateSearch(job, search))
                continue
            cls, _ = _names(job)
            hints = hint_starts(
                job.measured,
                job.baseline,
                [cls],
                [f"{cls.name}.{k}" for k in cls.parameters],
                levels_n=[],
                slip_residual_hz=job.slip_residual_hz,
            )
            if not hints:
                continue
            starts = tuple(bank_starts(job.measured, job.free, job.settings.bank_starts))
            tasks += [CandidateSearch(job, search, tuple(sorted(h.items())), starts) for h in hints]
    return tasks


def fit_candidates(jobs: Sequence[CandidateJob], map_fn: Callable = map) -> list[CandidateFit]:
    """Every candidate's fit (module docstring): all their searches as tasks of one
    ``map_fn``, then each candidate's refinement."""
    searches = search_tasks(jobs)
    outcomes = list(map_fn(run_search, searches))
    items = [
        (job, [o for t, o in zip(searches, outcomes, strict=True) if t.job is job]) for job in jobs
    ]
    return list(map_fn(refine_candidate, items))


def recalibration_bounds(
    values: dict[str, float], factor: float, within: dict[str, tuple[float, float]]
) -> dict[str, tuple[float, float]]:
    """Boxes of the calibrated values around an origin: value / and * ``factor``, inside
    ``within`` (the calibration's own bounds: a candidate's recalibration stays where
    vehicles are, as the baseline's did)."""
    out = {}
    for k, v in values.items():
        if v > 0:
            lo, hi = within.get(k, (-math.inf, math.inf))
            out[k] = (max(v / factor, lo), min(v * factor, hi))
    return out


# -- results ------------------------------------------------------------------------
@dataclass(frozen=True)
class BaselineRefit:
    """The baseline refitted from a candidate's calibration (:func:`polish_baseline`)."""

    origin: str
    error_before: float
    error: float

    @property
    def note(self) -> str:
        return (
            f"refitted from {self.origin}'s calibration (without the effect): "
            f"{self.error_before:.3f} -> {self.error:.3f}"
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Candidate:
    """One candidate effect as diagnose saw it.

    Attributes
    ----------
    effect, signature : str
    identifiable : bool
        Whether these channels can reveal it at all.
    tested : {"features", "force timing", "no"}
    error, baseline_error : float or None
        Fitted error E (force timing: RMS timing residual, s) and the baseline's.
    score : float or None
        BIC difference to the baseline (negative: better).
    params : dict
        Fitted effect parameters, and the recalibrated values under ``model``.
    explains : bool
    note : str
    fit : FitResult or None
        The fit (features test): its model and its comparison.
    """

    effect: str
    signature: str
    identifiable: bool
    tested: str
    error: float | None = None
    baseline_error: float | None = None
    score: float | None = None
    params: dict = field(default_factory=dict)
    explains: bool = False
    note: str = ""
    fit: FitResult | None = field(default=None, repr=False)
    n_evaluations: int = 0

    @property
    def spec(self) -> ModelSpec | None:
        """The fitted model (features test)."""
        return None if self.fit is None else self.fit.spec

    @property
    def evaluation(self) -> Evaluation | None:
        return None if self.fit is None else self.fit.evaluation

    @property
    def reduction(self) -> float | None:
        """Fraction of the baseline error removed, or None."""
        if self.error is None or not self.baseline_error:
            return None
        return 1.0 - self.error / self.baseline_error

    def to_dict(self) -> dict:
        return {
            "effect": self.effect,
            "error": self.error,
            "baseline_error": self.baseline_error,
            "score": self.score,
            "reduction": self.reduction,
            "params": self.params,
            "identifiable": self.identifiable,
            "tested": self.tested,
            "explains": self.explains,
            "signature": self.signature,
            "note": self.note,
            "n_evaluations": self.n_evaluations,
        }


@dataclass
class Round:
    """One round of the greedy forward selection: a baseline and the candidates on top.

    Round 1's baseline is the calibrated paper model; each later round's is the
    previous round's named model (its effects fitted again with the rest).
    """

    baseline: FitResult
    free: list[str]
    n_eff: int
    candidates: list[Candidate]
    verdict: str
    reason: str
    baseline_refit: BaselineRefit | None = None

    @property
    def named(self) -> Candidate | None:
        return next((c for c in self.candidates if c.effect == self.verdict), None)

    def to_dict(self) -> dict:
        b = self.baseline
        return {
            "baseline": {
                "effects": [e.name for e in b.spec.effects],
                "error": b.error,
                "error_before": b.error_before,
                "free": list(self.free),
                "values": dict(b.values),
                "model": b.spec.describe(),
                "n_eff": self.n_eff,
                "n_evaluations": b.n_evaluations,
                "window": b.evaluation.window,
                "where_it_fails": b.discrepancy.where_it_fails(),
                "gain_ratio": b.discrepancy.gain_ratio,
                "refit": None if self.baseline_refit is None else self.baseline_refit.to_dict(),
            },
            "candidates": [c.to_dict() for c in self.candidates],
            "verdict": self.verdict,
            "reason": self.reason,
        }


@dataclass
class Diagnosis:
    """The outcome of :func:`diagnose`; ``to_dict`` is ``diagnose --json``.

    ``rounds`` holds every round of the forward selection; ``baseline``,
    ``candidates`` and ``reason`` are the first round's (the paper model's), and
    ``verdict`` names every effect found, in order, joined by ``+``
    (``"caliper_mode+stribeck"``), or is ``none`` / ``unexplained``.
    """

    source: str
    channel: str
    measured: Features
    rounds: list[Round]
    fixed: list[str]
    settings: Settings
    residual_signature: Signature | None = None
    brake: BrakeInput | None = None
    wall_time_s: float = 0.0

    @property
    def baseline(self) -> FitResult:
        return self.rounds[0].baseline

    @property
    def free(self) -> list[str]:
        return self.rounds[0].free

    @property
    def n_eff(self) -> int:
        return self.rounds[0].n_eff

    @property
    def candidates(self) -> list[Candidate]:
        return self.rounds[0].candidates

    @property
    def baseline_refit(self) -> BaselineRefit | None:
        return self.rounds[0].baseline_refit

    @property
    def effects(self) -> list[str]:
        """The effects named, in the order they were found."""
        return [r.verdict for r in self.rounds if r.named is not None]

    @property
    def verdict(self) -> str:
        if self.effects:
            return "+".join(self.effects)
        return self.rounds[0].verdict

    @property
    def reason(self) -> str:
        return " Then: ".join(r.reason for r in self.rounds)

    @property
    def path(self) -> str:
        """The errors along the selection, e.g. ``baseline 0.31 -> +caliper_mode 0.12``
        (each named model's error after the next round recalibrated it, if one ran). An
        effect named by force timing shows its timing error in seconds, in parentheses:
        it is not an E."""
        text = f"baseline {self.rounds[0].baseline.error:.3g}"
        for k, r in enumerate(self.rounds):
            if r.named is not None and r.named.tested == "force timing":
                timing = f"{r.named.baseline_error:.3g} -> {r.named.error:.3g} s"
                text += f" -> +{r.named.effect} (RMS onset and end timing {timing})"
            elif r.named is not None:
                later = self.rounds[k + 1].baseline.error if k + 1 < len(self.rounds) else None
                text += f" -> +{r.named.effect} {later if later is not None else r.named.error:.3g}"
        return text

    @property
    def has_force(self) -> bool:
        return self.brake is not None and self.brake.usable

    @property
    def named(self) -> Candidate | None:
        """The last candidate named (its model holds every effect named), or None."""
        named = [r.named for r in self.rounds if r.named is not None]
        return named[-1] if named else None

    @property
    def fitted(self) -> FitResult:
        """The model the verdict stands for: the last round's named candidate, else the
        last round's baseline (the calibrated model with every effect named before it,
        recalibrated in that round)."""
        last = self.rounds[-1]
        if last.named is not None and last.named.fit is not None:
            return last.named.fit
        return last.baseline

    @property
    def fitted_spec(self) -> ModelSpec:
        """:attr:`fitted`'s model (what ``diagnose -o`` writes)."""
        return self.fitted.spec

    @property
    def fitted_error(self) -> float:
        """E of :attr:`fitted_spec` (what ``compare --params`` of it reproduces)."""
        return self.fitted.error

    @property
    def refit_note(self) -> str:
        return "" if self.baseline_refit is None else self.baseline_refit.note

    def to_dict(self) -> dict:
        first = self.rounds[0].to_dict()
        return {
            "source": self.source,
            "channel": self.channel,
            "baseline": {**first["baseline"], "fixed": list(self.fixed)},
            "candidates": first["candidates"],
            "verdict": self.verdict,
            "effects": self.effects,
            "path": self.path,
            "rounds": [r.to_dict() for r in self.rounds],
            "reason": self.reason,
            "residual_signature": (
                None if self.residual_signature is None else self.residual_signature.to_dict()
            ),
            "fitted_error": self.fitted_error,
            "has_force": self.has_force,
            "brake_input": None if self.brake is None else self.brake.to_dict(),
            "events": [a.to_dict() for a in self.measured.accounting],
            "settings": self.settings.to_dict(),
            "wall_time_s": self.wall_time_s,
        }


# -- identifiability -----------------------------------------------------------------
def acts_on_force_path(cls: type[Effect]) -> bool:
    """True when the effect changes the normal force (the ``normal_force`` plug-in point)."""
    return cls.normal_force is not Effect.normal_force


def identifiability_note(cls: type[Effect], brake: BrakeInput | None) -> str:
    """Why an effect the features cannot reveal is not tested, and what would reveal it."""
    if cls.identifiable_with:
        needs = f"needs {cls.identifiable_with}"
    elif acts_on_force_path(cls):
        if brake is not None and not brake.usable:
            needs = f"needs the brake force in N; {brake.unusable_reason}"
        else:
            needs = "needs a normal-force or brake-pressure channel"
    else:
        needs = "needs a channel that sees its input directly (e.g. drive torque or engine speed)"
    return f"not identifiable from these channels: {needs}. It would show as: {cls.signature}"


# -- the diagnosis ------------------------------------------------------------------
def diagnose(
    recording: Recording,
    spec: ModelSpec | None = None,
    *,
    fixed: Sequence[str] = (),
    channel: str = "caliper",
    candidates: Sequence[str] | None = None,
    settings: Settings = Settings(),
    map_fn: Callable = map,
    progress: Callable[[str], None] | None = None,
    pressure_gain_n_per_bar: float | None = None,
) -> Diagnosis:
    """Calibrate the baseline, fit every candidate effect, and name the missing one.

    Parameters
    ----------
    recording : Recording
        The measurement (caliper acceleration; optionally a force or brake-pressure
        channel).
    spec : ModelSpec, optional
        Start model and fixed values; default the paper's (dt 200) at
        :data:`~groanmeter.compare.simulation.COMPARE_FS_HZ`. Its
        ``effect_files`` are loaded here and in every worker.
    fixed : sequence of str
        Values the user knows: not calibrated (removed from
        :data:`~groanmeter.compare.space.CALIBRATED`).
    channel : str
        The acceleration channel compared.
    candidates : sequence of str, optional
        Test only these effects (default: every registered effect).
    settings : Settings
    map_fn : callable
        An ordered map for the candidate fits (an executor's ``map``; default serial).
    progress : callable(str), optional
        One line per finished stage.
    pressure_gain_n_per_bar : float, optional
        Normal force per bar of a brake-pressure channel.
    """
    started = time.perf_counter()
    say = progress or (lambda line: None)
    spec = ModelSpec(fs_hz=COMPARE_FS_HZ) if spec is None else spec
    for path in spec.effect_files:
        load_effect_file(path)
    spec = spec.without_effects()
    measured = extract_features(
        recording, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
    )
    fixed = sorted(set(fixed))
    free = [n for n in CALIBRATED if n not in fixed]
    registry = available_effects()
    if candidates is not None:
        registry = {get_effect(n).name.lower(): get_effect(n) for n in candidates}
    say(f"baseline: calibrating {', '.join(free)}")
    baseline = _fit_baseline(measured, spec, free, settings, map_fn, say)
    say(f"baseline: error {baseline.error_before:.3f} -> {baseline.error:.3f}")
    rounds = [_round(measured, recording, channel, baseline, free, registry, settings, map_fn, say)]
    while len(rounds) < settings.max_effects:
        named = rounds[-1].named
        if named is None or named.tested != "features" or named.error <= settings.noise_floor:
            break  # nothing named, a timing effect, or the named model is adequate: stop
        cls = get_effect(named.effect)
        free = [*rounds[-1].free, *(f"{cls.name}.{k}" for k in cls.parameters)]
        say(f"round {len(rounds) + 1}: {named.effect} in the baseline (error {named.error:.3f})")
        baseline = _named_baseline(measured, named, free, rounds[-1].baseline)
        remaining = {
            k: v for k, v in registry.items() if k not in {e.name for e in named.spec.effects}
        }
        rounds.append(
            _round(measured, recording, channel, baseline, free, remaining, settings, map_fn, say)
        )
    signature = None
    if rounds[-1].verdict == "unexplained":
        say("residual signature: probing where and how the last baseline fails")
        signature = residual_signature(measured, rounds[-1].baseline, map_fn=map_fn)
    return Diagnosis(
        source=measured.source,
        channel=measured.channel,
        measured=measured,
        rounds=rounds,
        fixed=fixed,
        residual_signature=signature,
        settings=settings,
        brake=measured.brake,
        wall_time_s=time.perf_counter() - started,
    )


def _named_baseline(measured, named: Candidate, free, previous: FitResult) -> FitResult:
    """The next round's baseline: the named candidate's fit, as a FitResult over ``free``."""
    values = {n: v for n, v in named.fit.values.items() if n in free}
    return dataclasses.replace(named.fit, values=values, error_before=previous.error)


def _round(measured, recording, channel, baseline, free, registry, settings, map_fn, say) -> Round:
    """One round: every candidate on top of ``baseline`` (its free names ``free``),
    the baseline polished from their calibrations, scores and the round's verdict."""
    base_spec = baseline.spec
    results, jobs, timing = _candidates(measured, base_spec, baseline, free, registry, settings)
    if base_spec.effects:
        timing = []  # force timing tests the paper model only (its first round)
        for cand in results:
            if cand.tested == "force timing":
                cand.tested, cand.note = "no", "force timing is tested in the first round"
    calibrated = [n for n in free if "." not in n]
    for job in jobs:  # the effect banks, built on the executor when not cached yet
        bank_starts(
            measured,
            calibrated,
            settings.bank_starts,
            effect=get_effect(job.effect),
            map_fn=map_fn,
            progress=_bank_progress(say, f"{job.effect} bank"),
        )
    say(f"candidates: fitting {', '.join(j.effect for j in jobs) or 'none'}")
    fitted = fit_candidates(jobs, map_fn)
    for out in fitted:
        say(
            f"{out.effect}: "
            + (f"fit failed ({out.failed})" if out.fit is None else f"error {out.error:.3f}")
        )
    polished, refit_from = polish_baseline(
        measured, baseline, {f.effect: f.calibration for f in fitted if f.fit is not None}, settings
    )
    refit = None
    if refit_from is not None:
        refit = BaselineRefit(refit_from, baseline.error, polished.error)
        say(f"baseline {refit.note}")
        baseline = polished
    n_eff = effective_observations(baseline.discrepancy, settings.cycle_dof)
    by_name = {c.effect: c for c in results}
    _score_fits(fitted, by_name, baseline, n_eff, len(free))
    no_evidence: set[str] = set()
    for cls in timing:
        cand = by_name[cls.name.lower()]
        outcome = force_timing_test(
            recording, channel, measured.brake, baseline.spec.params, cls, map_fn=map_fn
        )
        cand.error, cand.baseline_error = outcome.error, outcome.baseline_error
        cand.score, cand.params, cand.note = outcome.score, outcome.params, outcome.note
        if not outcome.evidence:
            no_evidence.add(cand.effect)
        say(f"{cand.effect}: force timing score {cand.score:+.1f}")
    for cand in results:
        if cand.score is None:
            continue
        timed = cand.tested == "force timing"
        margin = settings.timing_margin if timed else settings.score_margin
        need = required_reduction(baseline.error, settings, timed=timed)
        cand.explains = (
            cand.effect not in no_evidence
            and cand.score < -margin
            and (cand.reduction or 0) >= need
        )
        if cand.tested == "features":
            cand.note = _feature_note(cand, settings, need)
    verdict, reason = _verdict(baseline, results, free, settings)
    return Round(
        baseline=baseline,
        free=list(free),
        n_eff=n_eff,
        candidates=sorted(results, key=lambda c: (c.score is None, c.score or 0.0)),
        verdict=verdict,
        reason=reason,
        baseline_refit=refit,
    )


def _candidates(measured, spec, baseline, free, registry, settings):
    """The candidate rows, the feature fits to run and the force-timing tests to run."""
    brake = measured.brake
    results: list[Candidate] = []
    jobs: list[CandidateJob] = []
    timing: list[type[Effect]] = []
    for name, cls in sorted(registry.items()):
        cand = Candidate(effect=name, signature=cls.signature, identifiable=True, tested="no")
        results.append(cand)
        if cls.identifiable_from_acceleration:
            cand.tested = "features"
            jobs.append(
                CandidateJob(
                    measured,
                    name,
                    spec.with_values({n: baseline.values[n] for n in free if "." in n}),
                    baseline.spec,
                    {n: baseline.values[n] for n in free},
                    tuple(free),
                    tuple(spec.effect_files),
                    settings,
                    baseline.discrepancy.slip_residual_hz,
                )
            )
        elif brake is not None and brake.usable and acts_on_force_path(cls):
            cand.tested = "force timing"
            timing.append(cls)
        else:
            cand.identifiable = False
            cand.note = identifiability_note(cls, brake)
    return results, jobs, timing


def _score_fits(fitted, by_name, baseline: FitResult, n_eff: int, n_baseline: int) -> None:
    """Each feature fit's error and BIC score against the (final) baseline."""
    bic_base = information_criterion(baseline.error, n_baseline, n_eff)
    for out in fitted:
        cand = by_name[out.effect]
        cand.baseline_error = baseline.error
        cand.n_evaluations = out.n_evaluations
        if out.fit is None:
            cand.note = f"fit failed: {out.failed}"
            continue
        # the candidate nests the baseline: it is never worse than its vanishing limit
        better = out.error <= baseline.error
        cand.error = out.error if better else baseline.error
        cand.fit = out.fit if better else baseline
        own = {k.split(".", 1)[1]: v for k, v in out.fit.values.items() if "." in k}
        cand.params = {**own, "model": out.calibration}
        cand.score = information_criterion(cand.error, out.n_free, n_eff) - bic_base


def _fit_baseline(measured, spec, free, settings, map_fn, say) -> FitResult:
    """The calibrated baseline: a descent from each of the nearest bank entries and from
    the two best other points of its scan (the level line), then refined."""
    starts = bank_starts(
        measured,
        free,
        settings.baseline_starts,
        map_fn=map_fn,
        progress=_bank_progress(say, "calibration bank"),
    )
    return fit(
        measured,
        spec,
        free=free,
        starts=starts,
        budget=settings.baseline_budget,
        n_scan=0,
        level_line=LEVEL in free,
        descents=2,
        each_start=True,
        max_jacobians=3,
        seed=settings.seed,
        map_fn=map_fn,
    )


def _bank_progress(say: Callable[[str], None], what: str) -> Callable[[int, int], None]:
    """Progress of a bank's first build (once per install), every 256 entries."""

    def report(done: int, total: int) -> None:
        if done % 256 == 0 or done == total:
            say(f"building the {what} (once per install): {done}/{total} simulations")

    return report


def polish_baseline(
    measured: Features, baseline: FitResult, calibrations: dict[str, dict], settings: Settings
) -> tuple[FitResult, str | None]:
    """The baseline refitted from the best candidate calibration, when that fits better.

    Each candidate searched the calibrated values from other origins; when one
    lands where the baseline alone fits better, the difference is
    calibration, not an effect. A calibration where the baseline has no
    steady stick-slip is no better fit, and is passed over.
    """
    best, origin = None, None
    for name, values in calibrations.items():
        if not values:
            continue
        try:
            trial = fit(
                measured,
                baseline.spec,
                free=list(values),
                start_values=values,
                budget=1,
                n_scan=0,
                level_line=False,
                descents=0,
                refine=(),
            )
        except GroanmeterError:
            continue
        if best is None or trial.error < best.error:
            best, origin = trial, name
    if best is None or best.error >= baseline.error:
        return baseline, None
    bounds = ParameterSpace.create(baseline.spec, list(best.values)).zoom(best.values, 0.08)
    refit = fit(
        measured,
        baseline.spec,
        free=list(best.values),
        bounds=bounds.bounds(),
        start_values=best.values,
        budget=settings.candidate_budget // 2,
        n_scan=4,
        level_line=False,
        descents=1,
        max_jacobians=3,
        refine=(),
        seed=settings.seed,
    )
    if refit.error >= baseline.error:
        return baseline, None
    return dataclasses.replace(
        refit,
        error_before=baseline.error_before,
        history=baseline.history + [min(h, baseline.history[-1]) for h in refit.history],
    ), origin


def _feature_note(cand: Candidate, settings: Settings, need: float) -> str:
    head = f"addresses: {cand.signature}. "
    if cand.error is None:
        return head + cand.note
    change = (
        f"error {cand.baseline_error:.3f} -> {cand.error:.3f} "
        f"({-100 * cand.reduction:+.0f} % of the baseline)"
    )
    if cand.explains:
        return head + f"The data show it: {change}, score {cand.score:+.1f}."
    if cand.score >= -settings.score_margin:
        why = "the fall does not pay for its parameters"
    elif need > settings.min_reduction:
        why = (
            f"it removes less than {100 * need:.0f} % of an error already within the noise "
            f"floor {settings.noise_floor:g}"
        )
    else:
        why = f"it removes less than {100 * need:.0f} % of the error"

    return head + f"The data do not show it: {change}, score {cand.score:+.1f}; {why}."


def _verdict(
    baseline: FitResult, candidates: list[Candidate], free: Sequence[str], settings: Settings
) -> tuple[str, str]:
    """The explaining effect / none / unexplained (module docstring)."""
    error = baseline.error
    adequate = error <= settings.noise_floor
    explaining = sorted((c for c in candidates if c.explains), key=lambda c: c.score)
    if explaining:
        best = explaining[0]
        unit = " s RMS timing" if best.tested == "force timing" else ""
        return best.effect, (
            f"{best.effect} cuts the error from {best.baseline_error:.3g} to {best.error:.3g}"
            f"{unit} (score {best.score:+.1f}, the best of {len(explaining)} that pass); it "
            f"addresses: {best.signature}"
        )
    if adequate:
        return "none", (
            f"the calibrated baseline (free {', '.join(free)}) leaves error {error:.3f}, "
            f"within the noise floor {settings.noise_floor:g} of recordings without a "
            "missing effect"
        )
    return "unexplained", (
        f"the calibrated baseline leaves error {error:.3f} (noise floor "
        f"{settings.noise_floor:g}) and no candidate explains it (the residual signature "
        "says where and how the model fails)"
    )
