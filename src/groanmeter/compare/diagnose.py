"""Name the physical effect a model is missing, or say that none or no known one is.

``diagnose`` turns the question "which effect explains where the model fails?"
into a model comparison on the pedal-independent features of
:mod:`groanmeter.compare.features` (the same ones ``compare`` and ``fit``
use; the fitter is :func:`groanmeter.compare.fit.fit_model`, nothing here
fits features on its own):

1. **Baseline.** The paper's model is calibrated first (free ``mu_k``,
   ``kb`` and the forcing level, :data:`BASELINE_FREE`): a mis-set friction
   coefficient or stiffness is calibration, not a missing effect.
2. **Candidates.** Every effect in the registry (built-ins, entry points,
   ``--effect-file`` plug-ins) is fitted with the baseline's free parameters
   plus all of its own parameters (two stages from the start model and the
   effect's vanishing limit, :func:`~groanmeter.compare.fit.neutral_effect`, plus the effect's own
   start points from the baseline residual when it has any; see
   :func:`_fit_candidate`), in parallel (``ProcessPoolExecutor``). Effects
   that acceleration channels cannot reveal
   (``Effect.identifiable_from_acceleration = False``) are not fitted on
   features; they are reported as not identifiable unless the recording has
   a brake input in N (a force channel, or a pressure channel with a
   pressure-to-force gain: ``compare.features.brake_input``) and the effect
   acts on the force path, in which case they get the force-timing test
   below (:func:`identifiability_note` says what is missing). Then the
   baseline is refitted from the best of the candidates' calibrations when
   that fits better (:func:`polish_baseline`): a candidate that wins by
   re-calibrating, with its effect at the vanishing limit, is not evidence
   of the effect.
3. **Score.** An information criterion on the residual vector r of
   :class:`~groanmeter.compare.discrepancy.Discrepancy` (sum r^2 = E^2):

       BIC = n_eff ln(E^2 / n_eff) + k ln(n_eff),
       score = BIC(candidate) - BIC(baseline)
             = n_eff ln(E_c^2 / E_b^2) + (k_c - k_b) ln(n_eff),

   negative when the candidate is better. The elements of r are not
   independent (200 points of one smooth averaged cycle, neighbouring 10 Hz
   bands), so n = ``n_observations`` would make any small fall look
   significant. ``n_eff`` is the number of *independent* observations: the
   cycle counts as its number of resolved harmonics (:data:`CYCLE_DOF`) and
   every other component as one, see :func:`effective_observations`.
4. **Verdict.** Two thresholds, both set by rule from full diagnoses of
   control recordings without any hidden effect (synth, dev seeds 1-20;
   ``benchmarks/diagnose_bench.py --controls 1-20``):
   - ``none`` when the fitted baseline error is within the noise floor
     :data:`NOISE_FLOOR` = 0.05: the largest baseline error of the 20
     controls (0.049), rounded up to the next 0.01; unless a force-timing
     candidate explains its own observations (onset/end against the force,
     which the feature error does not see);
   - otherwise the best-scoring candidate that *explains* the discrepancy:
     score below -:data:`SCORE_MARGIN` and at least :data:`MIN_REDUCTION`
     of the baseline error removed: the largest fraction any candidate
     removed on the controls (0.09), rounded up to the next 0.05. On the
     controls no candidate scored below +2.7, so the score margin alone
     also separates them;
   - ``unexplained`` otherwise, with the baseline residual's signature
     (e.g. "residual peak at 150 Hz while sticking").

Force-path effects with a measured force (hydraulic lag): with a force
channel (or a brake-pressure channel times ``pressure_gain_n_per_bar``) the
groan onset and end of every event can be timed against the force. Driving
the model with the measured force, a lag delays *both* onset and end, while
a change of mu_s (the breakaway threshold) moves them in opposite directions
(DISCOVERY-NOTES.md). :func:`force_timing_test` fits mu_s alone (baseline)
and mu_s plus the effect's parameters (candidate) to the onset and end times
of all events and compares them with the same criterion (n = 2 events, every
time an independent observation).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from groanmeter.compare.discrepancy import WEIGHTS, Discrepancy
from groanmeter.compare.features import BrakeInput, Features, lowpassed_force_n
from groanmeter.compare.fit import (
    GUIDED_EVALUATIONS,
    MODEL_FORCE_RATE_HZ,
    FitResult,
    fit_model,
    guided_starts,
    neutral_effect,
    simulated_discrepancy,
)
from groanmeter.effects.base import Effect
from groanmeter.effects.registry import available_effects, get_effect, load_effect_file
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording
from groanmeter.model.parameters import ModelParams

log = logging.getLogger(__name__)

#: Model parameters (and the forcing level) calibrated before any effect is tried.
BASELINE_FREE = ("mu_k", "kb", "forcing_level")
#: Independent observations credited to the phase-averaged cycle: the harmonics it resolves.
CYCLE_DOF = 12
#: Fitted baseline error below which the model is adequate (noise-only variation): the
#: largest baseline error of the 20 control recordings (synth dev seeds 1-20, no hidden
#: effect; 0.021-0.049 with the onset-aligned comparison), rounded up to the next 0.01.
NOISE_FLOOR = 0.05
#: A candidate must improve the criterion by at least this much (BIC units: "strong").
SCORE_MARGIN = 6.0
#: ... and remove at least this fraction of the baseline error: the largest fraction any
#: candidate removed on the 20 controls (0.09), rounded up to the next 0.05.
MIN_REDUCTION = 0.10
#: Stage 2 of a candidate fit moves the calibrated parameters within value / this .. * this.
RECALIBRATION_RANGE = 1.3
#: A candidate's parameters are searched up to this factor times their default.
SEARCH_FACTOR = 8.0
#: Simulations (cap) and Sobol scan points of the baseline fit.
MAX_EVALUATIONS = 200
BASELINE_SCAN = 64
#: Simulations (and Sobol scan points) of the two stages of a candidate fit.
STAGE1_EVALUATIONS, STAGE1_SCAN = 160, 96
STAGE2_EVALUATIONS, STAGE2_SCAN = 60, 4
#: Force-timing test: sample rate (Hz) of its simulations, low-pass (Hz, 2nd order) of
#: the measured force (tabulated at MODEL_FORCE_RATE_HZ), window before/after each event (s),
#: least-squares step (fraction of each parameter's box) and evaluations.
TIMING_FS_HZ = 8000.0
TIMING_FORCE_LOWPASS_HZ = 20.0
TIMING_PRE_S = 1.0
TIMING_POST_S = 0.6
TIMING_DIFF_STEP = 0.05
TIMING_MAX_NFEV = 12
#: Residual scale of the robust (soft L1) timing loss, s: the end of a groan is
#: sometimes a late isolated spike of a dying orbit, which must not dominate.
TIMING_SCALE_S = 0.03


# -- the criterion ------------------------------------------------------------------
def effective_observations(discrepancy: Discrepancy) -> int:
    """Independent observations in a discrepancy's residual vector.

    The averaged cycle is a smooth curve: its 200 points carry about as much
    independent information as its resolved harmonics (:data:`CYCLE_DOF`);
    the band spectrum and the order ratios are one shape each, and every
    scalar feature is one observation. Components the measurement lacks are
    not counted.
    """
    present = [name for name, c in discrepancy.components.items() if c.weight > 0]
    return sum(CYCLE_DOF if name == "cycle" else 1 for name in present if name in WEIGHTS)


def information_criterion(error: float, n_params: int, n_eff: int) -> float:
    """BIC = n_eff ln(E^2 / n_eff) + k ln(n_eff) for overall error E (sum r^2 = E^2)."""
    return n_eff * math.log(max(error, 1e-12) ** 2 / n_eff) + n_params * math.log(n_eff)


# -- results ------------------------------------------------------------------------
@dataclass
class Candidate:
    """One candidate effect as diagnose saw it.

    Attributes
    ----------
    effect : str
    signature : str
        What the effect changes in a recording (``Effect.signature``).
    identifiable : bool
        Whether these channels can reveal it at all.
    tested : str
        ``"features"`` (fitted on features), ``"force timing"`` (onset/end
        against a measured force) or ``"no"``.
    error : float or None
        Fitted error: overall feature error E, or for the force-timing test
        the RMS timing residual in s.
    baseline_error : float or None
        The baseline's error in the same test.
    score : float or None
        Information-criterion difference to the baseline (negative: better).
    params : dict
        Fitted effect parameters (and the refitted model parameters under ``model``).
    explains : bool
        The data show the effect (score and error reduction pass).
    note : str
        In words: what the effect addresses and whether the data show it.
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
    discrepancy: Discrepancy | None = field(default=None, repr=False)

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
        }


@dataclass
class Diagnosis:
    """The outcome of :func:`diagnose`; ``to_dict`` is ``diagnose --json``."""

    source: str
    channel: str
    baseline: FitResult
    n_eff: int
    candidates: list[Candidate]
    verdict: str
    reason: str
    residual_signature: list[str]
    has_force: bool
    settings: dict
    #: How :func:`polish_baseline` changed the baseline: ``{"from": effect,
    #: "error_before_refit", "error"}``, or None when it did not.
    baseline_refit: dict | None = None
    #: The recording's brake input (``compare.features.brake_input``), or None.
    brake: BrakeInput | None = None

    @property
    def refit_note(self) -> str:
        """The baseline refit in words, or ""."""
        r = self.baseline_refit
        if r is None:
            return ""
        return (
            f"refitted from {r['from']}'s calibrated {', '.join(BASELINE_FREE)} (without "
            f"the effect): {r['error_before_refit']:.3f} -> {r['error']:.3f}"
        )

    def to_dict(self) -> dict:
        b = self.baseline
        return {
            "source": self.source,
            "channel": self.channel,
            "baseline": {
                "error": b.error_after,
                "error_before": b.error_before,
                "params": {name: b.values[name] for name in b.free},
                "model": b.params.to_dict(),
                "n_free": b.n_free,
                "n_eff": self.n_eff,
                "where_it_fails": b.discrepancy.where_it_fails(),
                "refit": self.baseline_refit,
            },
            "candidates": [c.to_dict() for c in self.candidates],
            "verdict": self.verdict,
            "reason": self.reason,
            "residual_signature": self.residual_signature,
            "has_force": self.has_force,
            "brake_input": None if self.brake is None else self.brake.to_dict(),
            "settings": self.settings,
        }


# -- candidate fits (run in worker processes) -----------------------------------------
@dataclass
class _Job:
    measured: Features
    effect: str
    params: ModelParams
    forcing_level: float | None
    free: tuple[str, ...]
    effect_files: tuple[str, ...]
    seed: int
    baseline_params: ModelParams
    baseline_level: float | None
    slip_residual_hz: float


def _fit_candidate(job: _Job) -> dict:
    """Fit one candidate (top level, so worker processes can run it); plain data back.

    Two stages through :func:`~groanmeter.compare.fit.fit_model`: (1) the
    effect's parameters and the forcing level in their search boxes
    (:func:`search_bounds`) with the model at the *start* (uncalibrated)
    parameters, a wide scan, because coexisting orbits make the landscape
    discontinuous; an effect with :meth:`Effect.search_starts` (caliper_mode)
    gets a second, guided stage 1 from its own start points at every level
    of the level line (:func:`~groanmeter.compare.fit.guided_starts`), in addition to the scan, so a
    hint can only add a basin; (2) every parameter, the calibrated ones within
    a factor :data:`RECALIBRATION_RANGE` of the origin and refined, from each
    stage-1 optimum and from the calibrated baseline with the effect at its
    vanishing limit (the candidate nests the baseline); the best of all fits
    and of that vanishing-limit point itself (:func:`_nest`) counts.
    Stage 1 starts from the start parameters, not the baseline's optimum: a
    calibration that has absorbed part of a missing effect (kb lowered to
    mimic an extra caliper mode's frequency shift) leads the effect's search
    astray, while the paper's parameters plus the effect find
    its basin; yet on other recordings the search from the baseline finds the
    better fit, hence both (docs/design/diagnose.md).
    """
    for path in job.effect_files:
        load_effect_file(path)
    cls = get_effect(job.effect)
    own = [f"{cls.name}.{k}" for k in cls.parameters]
    box = search_bounds(cls)
    level = {} if job.forcing_level is None else {"forcing_level": job.forcing_level}
    held = [n for n in job.free if n == "forcing_level"]

    def stage1(starts: list[dict[str, float]]) -> FitResult:
        """Effect parameters and level at the start model: the Sobol scan, or only
        ``starts`` (with the level line)."""
        return fit_model(
            job.measured,
            params=job.params,
            effects=[neutral_effect(cls)],
            free=own + held,
            bounds=box,
            max_evaluations=len(starts) + GUIDED_EVALUATIONS if starts else STAGE1_EVALUATIONS,
            n_scan=0 if starts else STAGE1_SCAN,
            seed=job.seed,
            use_measured_force=False,
            refine_widths=(),  # stage 2 refines
            starts=starts,
            **level,
        )

    try:
        firsts = [stage1([])]
        guided = guided_starts([cls], job.params, job.slip_residual_hz, bool(held))
        if guided:
            firsts.append(stage1(guided))
        # stage 2 (refined) from each stage-1 optimum and from the calibrated baseline with
        # the effect at its vanishing limit (the candidate nests the baseline)
        origins = [(f.params, f.effects, f.forcing_level) for f in firsts]
        origins.append((job.baseline_params, [neutral_effect(cls)], job.baseline_level))
        fits = list(firsts)
        for origin_params, origin_effects, origin_level in origins:
            bounds = {**box, **recalibration_bounds(job.free, origin_params, origin_level)}
            level = {} if origin_level is None else {"forcing_level": origin_level}
            fits.append(
                fit_model(
                    job.measured,
                    params=origin_params,
                    effects=origin_effects,
                    free=list(job.free) + own,
                    bounds=bounds,
                    max_evaluations=STAGE2_EVALUATIONS,
                    n_scan=STAGE2_SCAN,
                    seed=job.seed,
                    use_measured_force=False,
                    **level,
                )
            )
    except GroanmeterError as exc:
        return {"effect": job.effect, "failed": str(exc)}
    fit = min(fits, key=lambda f: f.error_after)
    out = {
        "effect": job.effect,
        "error": fit.error_after,
        "n_free": len(job.free) + len(own),
        "values": _calibration(job.free, fit.params, fit.forcing_level),
        "effect_params": dict(fit.effects[0].values),
        "discrepancy": fit.discrepancy,
        "n_evaluations": sum(f.n_evaluations for f in fits) + 1,
        "wall_time_s": sum(f.wall_time_s for f in fits),
    }
    return _nest(out, job.measured, cls, job.free, job.baseline_params, job.baseline_level)


def _calibration(free: Sequence[str], params: ModelParams, level: float | None) -> dict:
    """The calibrated values (model parameters and forcing level) of a fit, by name."""
    return {
        **{n: getattr(params, n) for n in free if n != "forcing_level"},
        **({"forcing_level": level} if level is not None else {}),
    }


def _nest(
    out: dict,
    measured: Features,
    cls: type[Effect],
    free: Sequence[str],
    params: ModelParams,
    level: float | None,
) -> dict:
    """A candidate's outcome, or the baseline ``params``/``level`` with the effect at its
    vanishing limit when that fits better.

    The candidate nests the baseline: this point of its parameter space always
    counts among its fits, so no candidate ends above the baseline by more
    than its vanishing limit's own (tiny) change of the features.
    """
    neutral = neutral_effect(cls)
    forcing = {} if level is None else {"forcing_level": level}
    try:
        discrepancy = simulated_discrepancy(measured, params, [neutral], **forcing)
    except GroanmeterError:
        return out
    if discrepancy.error >= out["error"]:
        return out
    return {
        **out,
        "error": discrepancy.error,
        "values": _calibration(free, params, level),
        "effect_params": dict(neutral.values),
        "discrepancy": discrepancy,
    }


def recalibration_bounds(
    free: Sequence[str], params: ModelParams, level: float | None
) -> dict[str, tuple[float, float]]:
    """Boxes of the calibrated parameters around an origin: value / and * RECALIBRATION_RANGE
    (mu_k kept below mu_s)."""
    bounds = {}
    for name in free:
        value = level if name == "forcing_level" else getattr(params, name)
        bounds[name] = (value / RECALIBRATION_RANGE, value * RECALIBRATION_RANGE)
    if "mu_k" in bounds:
        hi = min(bounds["mu_k"][1], 0.99 * params.mu_s)
        bounds["mu_k"] = (min(bounds["mu_k"][0], 0.98 * hi), hi)
    return bounds


def polish_baseline(
    measured: Features, baseline: FitResult, calibrations: dict[str, dict], seed: int = 0
) -> tuple[FitResult, str | None]:
    """The baseline refitted from the best of the candidates' calibrations, if better.

    Every candidate nests the baseline and its fits search the calibrated
    parameters from other origins; when one lands where the baseline alone
    would fit better (on a synth control recording, dev seed 14: stribeck
    with vs ~ 2e-5, i.e. at its vanishing limit, at mu_k 0.418 against the
    baseline's 0.340), the difference is calibration, not an effect. The
    baseline model is simulated at each candidate's calibrated values
    (``calibrations``: candidate name -> dict of :data:`BASELINE_FREE`
    values), refitted from the best within :func:`recalibration_bounds`, and
    kept when it beats the baseline. Returns the baseline to use and the name
    of the calibration it was refitted from (None: unchanged).
    """
    best_start, best_error, origin = None, math.inf, None
    for name, values in calibrations.items():
        model = {k: v for k, v in values.items() if k != "forcing_level"}
        params = baseline.params.replace(**model)
        level = values.get("forcing_level", baseline.forcing_level)
        try:
            error = simulated_discrepancy(measured, params, forcing_level=level).error
        except GroanmeterError:
            continue
        if error < best_error:
            best_start, best_error, origin = (params, level), error, name
    if best_start is None:
        return baseline, None
    params, level = best_start
    refit = fit_model(
        measured,
        params=params,
        free=list(BASELINE_FREE),
        bounds=recalibration_bounds(BASELINE_FREE, params, level),
        forcing_level=level,
        max_evaluations=STAGE2_EVALUATIONS,
        n_scan=STAGE2_SCAN,
        seed=seed,
        use_measured_force=False,
    )
    if refit.error_after >= baseline.error_after:
        return baseline, None
    polished = replace(
        refit,
        error_before=baseline.error_before,
        history=baseline.history + [min(h, baseline.history[-1]) for h in refit.history],
        n_evaluations=baseline.n_evaluations + refit.n_evaluations,
        wall_time_s=baseline.wall_time_s + refit.wall_time_s,
    )
    return polished, origin


def search_bounds(cls: type[Effect]) -> dict[str, tuple[float, float]]:
    """Where a candidate's parameters are searched: from the vanishing limit to a typical scale.

    Each parameter spans ``[lo, min(hi, SEARCH_FACTOR * default)]``: from its
    lower bound (the effect's vanishing limit for the built-ins) to
    :data:`SEARCH_FACTOR` times its default (the effect author's typical
    value); a parameter whose default is its lower bound spans the first
    1 / :data:`SEARCH_FACTOR` of its bounds. A positive lower bound more than
    ``SEARCH_FACTOR**2`` below the default is raised to ``default /
    SEARCH_FACTOR**2``: such a parameter is scanned on a log scale, and decades
    of an effect that has already vanished would take the scan's points (the
    stage-2 fit from the vanishing limit still reaches the bound,
    :func:`_fit_candidate`). The declared bounds are limits of validity, often
    decades wide, where a budget of ~100 simulations cannot find a stick-slip
    orbit's basin.
    """
    out = {}
    for key, spec in cls.parameters.items():
        lo = spec.lo
        if spec.default > spec.lo:
            hi = min(spec.hi, SEARCH_FACTOR * spec.default) if spec.default > 0 else spec.hi
            if lo > 0:
                lo = max(lo, spec.default / SEARCH_FACTOR**2)
        else:
            hi = spec.lo + (spec.hi - spec.lo) / SEARCH_FACTOR
        out[f"{cls.name}.{key}"] = (lo, hi)
    return out


# -- identifiability -----------------------------------------------------------------
def acts_on_force_path(cls: type[Effect]) -> bool:
    """True when the effect changes the normal force (the ``normal_force`` plug-in point)."""
    return cls.normal_force is not Effect.normal_force


def identifiability_note(cls: type[Effect], brake: BrakeInput | None) -> str:
    """Why an effect that the acceleration features cannot reveal is not tested, in words.

    For a force-path effect with a brake-pressure channel but no
    pressure-to-force gain the note says to pass the gain.
    """
    if cls.identifiable_with:
        needs = f"needs {cls.identifiable_with}"
    elif acts_on_force_path(cls):
        if brake is not None and not brake.usable:
            needs = f"needs the brake force in N; {brake.missing_gain}"
        else:
            needs = "needs a normal-force or brake-pressure channel"
    else:
        needs = "needs a channel that sees its input directly (e.g. drive torque or engine speed)"
    return f"not identifiable from these channels: {needs}. It would show as: {cls.signature}"


# -- the diagnosis ------------------------------------------------------------------
def diagnose(
    recording: Recording,
    *,
    channel: str = "caliper",
    effect_files: Sequence[str] = (),
    jobs: int = 1,
    params: ModelParams | None = None,
    max_evaluations: int = MAX_EVALUATIONS,
    seed: int = 0,
    candidates: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
    pressure_gain_n_per_bar: float | None = None,
) -> Diagnosis:
    """Fit the baseline, then every candidate effect, and name the missing one.

    Parameters
    ----------
    recording : Recording
        The measurement (caliper acceleration in g, optionally a force or
        brake-pressure channel).
    channel : str
        Acceleration channel the features are taken from.
    effect_files : sequence of str
        Python files with extra Effect subclasses (loaded here and in every worker).
    jobs : int
        Worker processes for the candidate fits (1: in this process).
    params : ModelParams, optional
        Start model; default the paper's with dt = 200 (``fit_model``'s).
    max_evaluations : int
        Simulations of the baseline fit (candidates: STAGE1_ and STAGE2_EVALUATIONS).
    seed : int
        Seed of the fits' Sobol scans (the diagnosis is deterministic).
    candidates : sequence of str, optional
        Test only these effects (default: every effect in the registry).
    progress : callable(str), optional
        Receives one line per finished step (for stderr).
    pressure_gain_n_per_bar : float, optional
        Normal force per bar of a brake-pressure channel, N/bar
        (``compare.features.brake_input``); without it a pressure channel is
        not used as the force.

    Returns
    -------
    Diagnosis
    """
    from groanmeter.compare.features import extract_features

    say = progress or (lambda line: None)
    for path in effect_files:
        load_effect_file(path)
    measured = extract_features(
        recording, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
    )
    brake = measured.brake
    has_force = brake is not None and brake.usable
    start = ModelParams(dt=200.0) if params is None else params
    baseline = fit_model(
        measured,
        params=start,
        free=list(BASELINE_FREE),
        max_evaluations=max_evaluations,
        n_scan=min(BASELINE_SCAN, max(1, max_evaluations // 2)),
        seed=seed,
        use_measured_force=False,
    )
    n_eff = effective_observations(baseline.discrepancy)
    say(f"baseline: error {baseline.error_before:.3f} -> {baseline.error_after:.3f}")
    bic_base = information_criterion(baseline.error_after, baseline.n_free, n_eff)

    slip_residual_hz = baseline.discrepancy.slip_residual_hz
    registry = available_effects()
    if candidates is not None:
        registry = {get_effect(n).name.lower(): get_effect(n) for n in candidates}
    results: list[Candidate] = []
    jobs_to_run: list[_Job] = []
    timing: list[type[Effect]] = []
    for name, cls in sorted(registry.items()):
        cand = Candidate(effect=name, signature=cls.signature, identifiable=True, tested="no")
        results.append(cand)
        if cls.identifiable_from_acceleration:
            cand.tested = "features"
            jobs_to_run.append(
                _Job(
                    measured,
                    name,
                    start,
                    None,
                    tuple(BASELINE_FREE),
                    tuple(str(p) for p in effect_files),
                    seed,
                    baseline.params,
                    baseline.forcing_level,
                    slip_residual_hz,
                )
            )
        elif has_force and acts_on_force_path(cls):
            cand.tested = "force timing"
            timing.append(cls)
        else:
            cand.identifiable = False
            cand.note = identifiability_note(cls, brake)
    by_name = {c.effect: c for c in results}

    if jobs > 1 and len(jobs_to_run) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(jobs_to_run))) as pool:
            outcomes = list(pool.map(_fit_candidate, jobs_to_run))
    else:
        outcomes = [_fit_candidate(job) for job in jobs_to_run]
    fitted = [out for out in outcomes if "failed" not in out]
    polished, refit_from = polish_baseline(
        measured, baseline, {out["effect"]: out["values"] for out in fitted}, seed
    )
    baseline_refit = None
    if refit_from is not None:
        baseline_refit = {
            "from": refit_from,
            "error_before_refit": baseline.error_after,
            "error": polished.error_after,
        }
        say(
            f"baseline refitted from {refit_from}'s calibration: error "
            f"{baseline.error_after:.3f} -> {polished.error_after:.3f}"
        )
        baseline = polished
        n_eff = effective_observations(baseline.discrepancy)
        bic_base = information_criterion(baseline.error_after, baseline.n_free, n_eff)
        # the refitted baseline with each effect at its vanishing limit counts too
        outcomes = [
            out
            if "failed" in out or out["error"] <= baseline.error_after
            else _nest(
                out,
                measured,
                get_effect(out["effect"]),
                BASELINE_FREE,
                baseline.params,
                baseline.forcing_level,
            )
            for out in outcomes
        ]
    for out in outcomes:
        cand = by_name[out["effect"]]
        cand.baseline_error = baseline.error_after
        if "failed" in out:
            cand.note = f"fit failed: {out['failed']}"
            say(f"{cand.effect}: fit failed")
            continue
        cand.error = out["error"]
        cand.discrepancy = out["discrepancy"]
        cand.params = {
            **out["effect_params"],
            "model": {k: v for k, v in out["values"].items() if "." not in k},
        }
        cand.score = information_criterion(cand.error, out["n_free"], n_eff) - bic_base
        say(f"{cand.effect}: error {cand.error:.3f}, score {cand.score:+.1f}")

    if timing:
        for cls in timing:
            cand = by_name[cls.name.lower()]
            outcome = force_timing_test(recording, channel, brake, baseline.params, cls)
            cand.tested = "force timing"
            cand.error, cand.baseline_error = outcome["error"], outcome["baseline_error"]
            cand.score, cand.params = outcome["score"], outcome["params"]
            cand.note = outcome["note"]
            say(f"{cand.effect}: force timing score {cand.score:+.1f}")

    for cand in results:
        if cand.score is None:
            continue
        cand.explains = cand.score < -SCORE_MARGIN and (cand.reduction or 0) >= MIN_REDUCTION
        if cand.tested == "features":
            cand.note = _feature_note(cand, baseline)

    verdict, reason = _verdict(baseline, results)
    return Diagnosis(
        source=recording.label,
        channel=measured.channel,
        baseline=baseline,
        n_eff=n_eff,
        candidates=sorted(
            results, key=lambda c: (c.score is None, c.score if c.score is not None else 0)
        ),
        verdict=verdict,
        reason=reason,
        residual_signature=residual_signature(baseline.discrepancy),
        has_force=has_force,
        baseline_refit=baseline_refit,
        brake=brake,
        settings={
            "baseline_free": list(BASELINE_FREE),
            "noise_floor": NOISE_FLOOR,
            "score_margin": SCORE_MARGIN,
            "min_reduction": MIN_REDUCTION,
            "cycle_dof": CYCLE_DOF,
            "max_evaluations": max_evaluations,
            "seed": seed,
        },
    )


def residual_signature(discrepancy: Discrepancy) -> list[str]:
    """Where the residual lives, in words: cycle part with its peak, worst bands."""
    part = discrepancy.failing_part
    lines = []
    if part == "unknown":  # no re-stick impulses split the measured cycle: the whole cycle
        info = discrepancy.cycle_parts["stick"]
        if np.isfinite(info["peak_hz"]):
            lines.append(f"residual peak at {info['peak_hz']:.0f} Hz over the whole cycle")
    else:
        info = discrepancy.cycle_parts[part]
        gerund = {"slip": "slipping", "stick": "sticking"}[part]
        if np.isfinite(info["peak_hz"]):
            lines.append(
                f"residual peak at {info['peak_hz']:.0f} Hz while {gerund} "
                f"({100 * info['share']:.0f} % of the cycle residual)"
            )
    lines += [line for line in discrepancy.where_it_fails() if not line.startswith("cycle ")]
    return lines


def _feature_note(cand: Candidate, baseline: FitResult) -> str:
    head = f"addresses: {cand.signature}. "
    if cand.error is None:
        return head + cand.note
    change = f"error {cand.baseline_error:.3f} -> {cand.error:.3f} ({100 * cand.reduction:+.0f} % "
    change = change.replace("(+", "(-").replace("(--", "(+") + "of the baseline)"
    if cand.explains:
        return head + f"The data show it: {change}, score {cand.score:+.1f}."
    why = (
        "the fall does not pay for its parameters"
        if cand.score >= -SCORE_MARGIN
        else f"it removes less than {100 * MIN_REDUCTION:.0f} % of the error"
    )
    return head + f"The data do not show it: {change}, score {cand.score:+.1f}; {why}."


def _verdict(baseline: FitResult, candidates: list[Candidate]) -> tuple[str, str]:
    """The explaining effect / none / unexplained (module docstring)."""
    error = baseline.error_after
    adequate = error <= NOISE_FLOOR
    explaining = sorted(
        (c for c in candidates if c.explains and (c.tested == "force timing" or not adequate)),
        key=lambda c: c.score,
    )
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
            f"the calibrated baseline (free {', '.join(BASELINE_FREE)}) leaves error "
            f"{error:.3f}, within the noise floor {NOISE_FLOOR:g} of recordings without a "
            "missing effect"
        )
    return "unexplained", (
        f"the calibrated baseline leaves error {error:.3f} (noise floor {NOISE_FLOOR:g}) and no "
        f"candidate explains it; residual: {'; '.join(residual_signature(baseline.discrepancy))}"
    )


# -- force-path effects with a measured force ----------------------------------------------
@dataclass(frozen=True)
class _TimedEvent:
    """One measured event: window (s), measured onset/end (s), force history on the window."""

    t0_s: float
    t1_s: float
    onset_s: float
    end_s: float
    time_s: np.ndarray
    force_n: np.ndarray


def _timed_events(recording: Recording, channel: str, brake: BrakeInput):
    """Detected events with the low-passed measured force (N) around each, and the spike
    cutoff."""
    from groanmeter.analysis.events import detect_events

    detection = detect_events(recording, [channel])
    events = detection.events_on(recording.channel(channel).name)
    if not events:
        raise GroanmeterError(f"{recording.label}: no event on {channel!r} to time")
    cutoff = detection.channels[0].cutoff
    fs = recording.sample_rate_hz
    force = lowpassed_force_n(brake.read_force_n(recording), fs, TIMING_FORCE_LOWPASS_HZ, order=2)
    step = max(1, int(round(fs / MODEL_FORCE_RATE_HZ)))
    out = []
    for i, e in enumerate(events):
        lo = 0.0 if i == 0 else 0.5 * (events[i - 1].end_s + e.start_s)
        hi = (
            recording.duration_s
            if i == len(events) - 1
            else 0.5 * (e.end_s + events[i + 1].start_s)
        )
        t0, t1 = max(lo, e.start_s - TIMING_PRE_S), min(hi, e.end_s + TIMING_POST_S)
        i0, i1 = recording.seconds_to_index(t0), recording.seconds_to_index(t1)
        idx = np.arange(i0, i1, step)
        out.append(_TimedEvent(t0, t1, e.start_s, e.end_s, idx / fs - t0, force[idx]))
    return out, cutoff


def _simulated_times(
    params: ModelParams, effects: Sequence[Effect], events, cutoff_g: float
) -> np.ndarray:
    """[onset, end] (s, recording time) of the first/last |caliper| > cutoff per event."""
    from groanmeter.model.forcing import Tabulated
    from groanmeter.model.system import CALIPER, ModelSystem
    from groanmeter.sim import simulate

    times = []
    for e in events:
        forcing = Tabulated(e.time_s, e.force_n, source="measured force")
        system = ModelSystem(params, forcing, effects, duration_s=float(e.time_s[-1]))
        result = simulate(system, fs_hz=TIMING_FS_HZ)
        spikes = np.flatnonzero(np.abs(result.accel_g(CALIPER)) > cutoff_g)
        if spikes.size:
            times += [e.t0_s + result.time_s[spikes[0]], e.t0_s + result.time_s[spikes[-1]]]
        else:  # no groan at all: as far off as the window allows
            times += [e.t1_s, e.t0_s]
    return np.array(times)


def force_timing_test(
    recording: Recording,
    channel: str,
    brake: BrakeInput,
    params: ModelParams,
    cls: type[Effect],
) -> dict:
    """Onset and end of every event against the measured force (module docstring).

    The model (baseline parameters) is driven by the measured, 20 Hz
    low-passed force (``brake``, in N: ``compare.features.brake_input``) on a
    window around each detected event, and the first and last caliper sample
    beyond the detection cutoff give the simulated onset and end. Baseline:
    mu_s free (it moves the breakaway threshold, so onset and end move in
    opposite directions). Candidate: mu_s and the effect's parameters. Both
    are fitted by bounded least squares on the 2 n_events timing residuals
    (s), with a robust soft-L1 loss (:data:`TIMING_SCALE_S`); the score is the
    BIC difference with n = 2 n_events independent times.

    Returns
    -------
    dict with error / baseline_error (RMS timing residual, s), score, params, note.
    """
    from scipy import optimize

    events, cutoff = _timed_events(recording, channel, brake)
    measured = np.array([t for e in events for t in (e.onset_s, e.end_s)])
    mu_lo, mu_hi = max(1.02 * params.mu_k, 0.85 * params.mu_s), 1.15 * params.mu_s
    specs = list(cls.parameters.items())

    def unpack(u):
        mu_s = mu_lo + float(np.clip(u[0], 0, 1)) * (mu_hi - mu_lo)
        values = {}
        for (key, spec), ui in zip(specs, u[1:], strict=False):
            lo = max(spec.lo, 1e-6 * max(spec.hi, 1.0))
            values[key] = float(lo * (spec.hi / lo) ** float(np.clip(ui, 0, 1)))
        return params.replace(mu_s=mu_s), values

    def residual(u, with_effect):
        p, values = unpack(u)
        effects = [cls(**values)] if with_effect else []
        return _simulated_times(p, effects, events, cutoff) - measured

    def fit(with_effect):
        n_par = 1 + (len(specs) if with_effect else 0)
        starts = [np.full(n_par, 0.5)]
        if with_effect:  # coarse scan of the effect's range, mu_s at the middle
            starts = [np.r_[0.5, np.full(n_par - 1, q)] for q in (0.2, 0.4, 0.6, 0.8)]
        scored = [(float(np.sum(residual(u, with_effect) ** 2)), u) for u in starts]
        u_best = min(scored, key=lambda item: item[0])[1]
        sol = optimize.least_squares(
            residual,
            u_best,
            args=(with_effect,),
            bounds=(np.zeros(n_par), np.ones(n_par)),
            diff_step=TIMING_DIFF_STEP,
            max_nfev=TIMING_MAX_NFEV,
            loss="soft_l1",
            f_scale=TIMING_SCALE_S,
        )
        return sol.x, sol.fun

    u_b, r_b = fit(False)
    u_c, r_c = fit(True)
    n = measured.size
    rss_b, rss_c = float(np.sum(r_b**2)), float(np.sum(r_c**2))
    floor = (1.0 / TIMING_FS_HZ) ** 2 * n  # one sample per time: the resolution
    score = n * math.log(max(rss_c, floor) / max(rss_b, floor)) + len(specs) * math.log(n)
    p_c, values = unpack(u_c)
    p_b, _ = unpack(u_b)
    onset_delay = float(np.mean(r_b[0::2]))
    end_delay = float(np.mean(r_b[1::2]))
    source = (
        repr(brake.channel)
        if brake.quantity == "force" and brake.n_per_unit == 1.0
        else f"from the {brake.describe()}"
    )
    note = (
        f"addresses: {cls.signature}. Timed against the measured force "
        f"{source} over {len(events)} events: the baseline (mu_s refitted to "
        f"{p_b.mu_s:.4f}) puts the groan {-1000 * onset_delay:+.0f} ms (onset) and "
        f"{-1000 * end_delay:+.0f} ms (end) off the measurement; with {cls.name} "
        + ", ".join(f"{k}={v:.4g}" for k, v in values.items())
        + f" the RMS timing residual is {1000 * math.sqrt(rss_c / n):.1f} ms "
        f"(baseline {1000 * math.sqrt(rss_b / n):.1f} ms), score {score:+.1f}."
    )
    return {
        "error": math.sqrt(rss_c / n),
        "baseline_error": math.sqrt(rss_b / n),
        "score": score,
        "params": {**values, "model": {"mu_s": p_c.mu_s}},
        "note": note,
    }


# -- the HTML report -------------------------------------------------------------------
def _cycle_figure_png(diagnosis: Diagnosis) -> bytes:
    """PNG of the measured normalized cycle against the baseline and the best candidate."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = diagnosis.baseline.discrepancy
    fig, ax = plt.subplots(figsize=(7.5, 3.2), dpi=100)
    ax.plot(d.cycle_phase, d.measured_cycle, "k", lw=1.6, label="measured")
    ax.plot(d.cycle_phase, d.simulated_cycle, "C0", lw=1, label="baseline (fitted)")
    tested = [c for c in diagnosis.candidates if c.discrepancy is not None]
    if tested:
        best = min(tested, key=lambda c: c.score)
        ax.plot(
            best.discrepancy.cycle_phase,
            best.discrepancy.simulated_cycle,
            "C3",
            lw=1,
            label=f"with {best.effect} (fitted)",
        )
    ax.set_xlabel("phase of the stick-slip cycle (0 = slip onset)")
    ax.set_ylabel("caliper accel. / RMS (-)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return buffer.getvalue()


def html_report(diagnosis: Diagnosis) -> str:
    """A self-contained HTML page (inline CSS and figure) of a diagnosis."""
    import base64
    from html import escape

    def num(value, fmt):
        return "-" if value is None else format(value, fmt)

    b = diagnosis.baseline
    rows = "\n".join(
        "<tr{cls}><td>{effect}</td><td>{tested}</td><td>{error}</td><td>{score}</td>"
        "<td>{params}</td><td>{note}</td></tr>".format(
            cls=' class="hit"' if c.explains else "",
            effect=escape(c.effect),
            tested=escape(c.tested if c.identifiable else "not identifiable"),
            error=num(c.error, ".4g"),
            score=num(c.score, "+.1f"),
            params=escape(
                ", ".join(f"{k}={v:.4g}" for k, v in c.params.items() if not isinstance(v, dict))
            ),
            note=escape(c.note),
        )
        for c in diagnosis.candidates
    )
    figure = base64.b64encode(_cycle_figure_png(diagnosis)).decode("ascii")
    fails = "".join(f"<li>{escape(line)}</li>" for line in b.discrepancy.where_it_fails())
    values = ", ".join(f"{k} = {v:.4g}" for k, v in b.values.items())
    brake = diagnosis.brake
    if not diagnosis.has_force:
        force_note = f"; {brake.missing_gain}" if brake is not None else ""
    elif brake is None or (brake.quantity == "force" and brake.n_per_unit == 1.0):
        force_note = ", with a force channel"
    else:
        force_note = f", with the brake force from the {brake.describe()}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>groanmeter diagnose: {escape(diagnosis.source)}</title>
<style>
body {{ font-family: sans-serif; max-width: 70em; margin: 2em auto; color: #222; }}
table {{ border-collapse: collapse; width: 100%; font-size: 0.9em; }}
td, th {{ border: 1px solid #ccc; padding: 0.3em 0.5em; vertical-align: top; text-align: left; }}
tr.hit {{ background: #e6f4e6; }}
.verdict {{ font-size: 1.4em; font-weight: bold; }}
</style></head><body>
<h1>Which effect is the model missing?</h1>
<p>Recording <code>{escape(diagnosis.source)}</code>, channel
<code>{escape(diagnosis.channel)}</code>{force_note}.</p>
<p class="verdict">Verdict: {escape(diagnosis.verdict)}</p>
<p>{escape(diagnosis.reason)}</p>
<h2>Baseline (calibration only)</h2>
<p>Free {escape(", ".join(b.free))}: error {b.error_before:.4f} &rarr; {b.error_after:.4f}
({escape(values)}){escape("; " + diagnosis.refit_note if diagnosis.refit_note else "")};
noise floor {NOISE_FLOOR:g}; {diagnosis.n_eff} independent observations for the
criterion.</p>
<ul>{fails}</ul>
<img alt="phase-averaged cycles" src="data:image/png;base64,{figure}">
<h2>Candidates</h2>
<p>score = BIC(candidate) - BIC(baseline); an effect explains the discrepancy when its
score is below -{SCORE_MARGIN:g} and it removes at least {100 * MIN_REDUCTION:.0f} % of the
baseline error.</p>
<table><tr><th>effect</th><th>test</th><th>error</th><th>score</th><th>fitted</th>
<th>what it addresses, and whether the data show it</th></tr>
{rows}
</table>
</body></html>
"""


def write_report(path, diagnosis: Diagnosis) -> None:
    """Write :func:`html_report` atomically."""
    from groanmeter.io.atomic import atomic_path

    text = html_report(diagnosis)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
