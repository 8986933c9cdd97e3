"""Bounded calibration of model and effect parameters to measured features.

The driver's pedal is not measured, so the model is driven by a steady-level
Case II-like forcing (MODEL.md section 2, *reconstructed* Case II): Fn falls
from Fn_hat + 10 N through the slip line within :data:`FALL_S` and settles at
Fn_hat - gamma, where gamma = ``forcing_level`` (N below the slip line) is a
free parameter. The lightly damped driveline modes (2.4 Hz / 9.5 %, 4.6 Hz /
4.5 %, paper Table 3) take about a second to settle after the fall, so the
model is simulated for :data:`SETTLE_S` + :data:`STEADY_S` and its features
are taken over the last :data:`STEADY_S` (about 30 cycles at 37 Hz, 70 at
90 Hz). When every measured event carries a normal force
(:attr:`Features.has_force`), the model is instead driven by that force
(``Tabulated``) event by event and the events' discrepancies are combined;
``forcing_level`` is then not a parameter.

Which of the coexisting stick-slip orbits (e.g. ~30 Hz and ~85-93 Hz at the
same settled force, MODEL.md) a release reaches depends on how the force
crosses the slip line, i.e. on the unmeasured pedal. A single fixed fall
therefore lands on the "wrong" orbit at scattered points of the parameter
space, and the calibration bends mu_k or kb to find the measured orbit
elsewhere. :func:`simulate_features` with ``target_hz`` (the measured
stick-slip frequency; the fit passes it) tries the release shapes
:data:`RELEASE_SHAPES` (from 10 N or 150 N above the slip line, falls of
0.15-0.4 s) in turn and keeps the first whose orbit is within
:data:`ORBIT_TOLERANCE` (25 %) of the measured frequency: a choice between
orbits, not a fit of the frequency (the orbits are a factor 2.5 apart).

A measured event need not have settled: a short release is over while the
driveline modes still ring, and its orbit can be one the same model would
leave if the force stayed (on a held-out synth recording the true model
settles on 71 Hz under the true force, while all four measured events groan
at 34 Hz for their 0.4 s). So each measured event also carries its groan
onset (``SegmentFeatures.onset_s``, found by
:func:`~groanmeter.compare.features.groan_onset_index`), and
:func:`onset_window` spans the events' steady runs in time after their
onsets: from the earliest start to the latest end. The simulated release is
cut by the same onset rule at the same window (:func:`aligned_features`),
and :func:`compare_simulated` keeps whichever of the settled window and the
aligned one is closer to the measurement: whether an event is still in its
transient depends on the unmeasured pedal, as the orbit does. Both come
from the one simulation. (One window spanning the events rather than one
per event: on seven synth recordings with the true model it fitted as well,
0.029-0.085 spanning against 0.037-0.082 per event, at a quarter of the feature extraction.)

The simulation runs at :data:`FIT_FS_HZ` = 16 kHz rather than 48 kHz: the
features live below 500 Hz (bands) and in the 200-point phase-averaged cycle
(0.05-0.14 ms per point for 37-90 Hz orbits, i.e. about one sample at 16 kHz),
and the fast solver locates transitions between samples, so the overall
error of a 16 kHz simulation against the same model at 48 kHz is about 0.01,
well below the discrepancies a fit has to resolve (0.1-1).

Optimizer (``scipy.optimize``): every free parameter is mapped onto [0, 1]
(logarithmically when its bounds span a factor of 10 or more). A line scan
over the forcing level (the other parameters at their start values; the
level decides the orbit type most) and a scrambled Sobol scan of the box
(plus the start point) find the basin, because
coexisting stick-slip orbits make the error landscape discontinuous (MODEL.md:
"the transient decides"); then ``least_squares`` (trust-region reflective,
bounded, forward differences of 2 % of the box) refines the best two scan
points on :attr:`Discrepancy.residual_vector`, whose squared sum is the
overall error. The total number of simulations of this global search is
capped by ``max_evaluations``. Then the fit is *refined*: the same search
(scan + least squares) is repeated in boxes of half-width
:data:`REFINE_WIDTHS` (8 %, then 3 % of each parameter's box) around the
optimum, each with :data:`REFINE_EVALUATIONS` simulations. The coarse scan
over a box of start/2 .. 2 start cannot resolve the few-percent calibration
errors that decide the fit, and ``least_squares`` from a scan point often
stops at once (its 2 % difference steps straddle orbit jumps and
band-edge crossings). On synth control recordings the refinement brought
the fitted baseline error down to about the error of the synth's own true
parameters (dev seed 10: 0.118 -> 0.034, truth 0.040; docs/design/diagnose.md).
A simulation that gives no steady stick-slip (steady sliding, sticking, or
an unphysical parameter set) scores the residual of error
:data:`FAILED_ERROR`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import optimize
from scipy.stats import qmc

from groanmeter.compare.discrepancy import Discrepancy, compare_features
from groanmeter.compare.features import (
    Features,
    SegmentFeatures,
    extract_features,
    groan_onset_index,
    lowpassed_force_n,
    pool,
    segment_features,
)
from groanmeter.effects.base import Effect
from groanmeter.effects.registry import get_effect
from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.io.recording import Recording
from groanmeter.model.forcing import CaseI, CaseII, Constant, Forcing, Tabulated
from groanmeter.model.parameters import ModelParams, load_params_toml
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate

log = logging.getLogger(__name__)

#: Sample rate of the fit's simulations, Hz (module docstring).
FIT_FS_HZ = 16000.0
#: Fall time tau_s of the Case II-like forcing, s.
FALL_S = 0.2
#: Simulated time before the features window, s (driveline modes settle).
SETTLE_S = 0.8
#: Length of the features window at the end of the simulation, s.
STEADY_S = 0.8
#: Release shapes (offset above the slip line N, fall time s) tried in turn until the
#: simulated orbit lands near the measured stick-slip frequency (module docstring).
RELEASE_SHAPES = ((10.0, FALL_S), (150.0, 0.3), (10.0, 0.4), (150.0, 0.15))
#: A simulated orbit within this fraction of the measured frequency is "the same orbit".
ORBIT_TOLERANCE = 0.25
#: Rate at which a measured force is tabulated for the model (after its low-pass), Hz.
MODEL_FORCE_RATE_HZ = 2000.0
#: A measured steady run starting longer than this after its onset is compared with the
#: simulation this long after its onset (the model has settled by then), s.
MAX_LEAD_S = 0.8
#: Default free parameters.
DEFAULT_FREE = ("mu_k", "kb", "forcing_level")
#: Bounds of the forcing level gamma (N below the slip line).
FORCING_LEVEL_BOUNDS = (5.0, 600.0)
#: Bounds of the fall time tau_s of the forcing (``forcing_fall_s``), s.
FALL_BOUNDS_S = (0.05, 1.0)
#: The features window starts at least this long after the fall has ended, s.
MIN_SETTLE_AFTER_FALL_S = 0.6
#: Start value of the forcing level, N.
DEFAULT_FORCING_LEVEL = 100.0
#: Model parameters without an explicit range are fitted within start/2 .. 2 start.
RELATIVE_RANGE = 2.0
#: Overall error assigned to a simulation without steady stick-slip.
FAILED_ERROR = 3.0
#: Default cap on the number of simulations of one fit.
DEFAULT_MAX_EVALUATIONS = 60
#: Points of the line scan over the forcing level (other parameters at their start).
LEVEL_LINE_POINTS = 8
#: Simulations of a guided pass beyond its start points (an effect's own
#: ``search_starts`` at each level of the level line): the level line and least squares.
GUIDED_EVALUATIONS = 40
#: Forward-difference step of least_squares, fraction of each parameter's box.
DIFF_STEP = 0.02
#: Half-widths of the refinement boxes around the optimum, fraction of each parameter's
#: box (in the unit coordinates, i.e. relative for log-scaled parameters), in turn.
REFINE_WIDTHS = (0.08, 0.03)
#: Simulations (cap) and Sobol scan points of each refinement stage.
REFINE_EVALUATIONS, REFINE_SCAN = 50, 16


@dataclass(frozen=True)
class FreeParameter:
    """One fitted quantity: ``model.<name>``, ``<effect>.<name>`` or ``forcing_level``."""

    name: str
    lo: float
    hi: float
    start: float
    log_scale: bool

    def to_unit(self, value: float) -> float:
        if self.log_scale:
            return math.log(value / self.lo) / math.log(self.hi / self.lo)
        return (value - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if self.log_scale:
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + u * (self.hi - self.lo)


@dataclass
class FitResult:
    """What :func:`fit_model` found.

    Attributes
    ----------
    params : ModelParams
        Fitted model parameters.
    effects : list of Effect
        Fitted effect instances.
    forcing : Forcing or None
        The fitted Case II-like forcing (None when driven by a measured force).
    forcing_level : float or None
        gamma, N below the slip line (None with a measured force).
    error_before, error_after : float
        Overall error E at the start point and at the optimum.
    history : list of float
        Best error so far after each simulation.
    n_free : int
    free : list of str
        Fitted names (``mu_k``, ``stribeck.vs``, ``forcing_level``...).
    values : dict
        Fitted value of each free name.
    discrepancy : Discrepancy
        At the optimum.
    simulated : Features
        Features of the fitted model.
    n_evaluations : int
    wall_time_s : float
    """

    params: ModelParams
    effects: list[Effect]
    forcing: Forcing | None
    forcing_level: float | None
    error_before: float
    error_after: float
    history: list[float]
    n_free: int
    free: list[str]
    values: dict[str, float]
    discrepancy: Discrepancy
    simulated: Features
    n_evaluations: int
    wall_time_s: float
    measured_force: bool = False

    def to_dict(self) -> dict:
        return {
            "error_before": self.error_before,
            "error_after": self.error_after,
            "params": self.params.to_dict(),
            "effects": {e.name: dict(e.values) for e in self.effects},
            "forcing": None if self.forcing is None else self.forcing.describe(),
            "forcing_level": self.forcing_level,
            "measured_force": self.measured_force,
            "free": list(self.free),
            "values": dict(self.values),
            "n_free": self.n_free,
            "n_evaluations": self.n_evaluations,
            "wall_time_s": self.wall_time_s,
            "history": list(self.history),
            "discrepancy": self.discrepancy.to_dict(),
        }


# -- the model the fit simulates ----------------------------------------------------
def fit_forcing(
    params: ModelParams, forcing_level: float, fall_s: float = FALL_S, offset_n: float = 10.0
) -> CaseII:
    """The steady-level Case II-like forcing: falls from ``offset_n`` above the slip line
    within ``fall_s`` and settles ``forcing_level`` N below it."""
    return CaseII(
        params.slip_line_force_n,
        gamma=float(forcing_level),
        tau_s=float(fall_s),
        offset_n=float(offset_n),
    )


def settle_time_s(fall_s: float, settle_s: float = SETTLE_S) -> float:
    """Start of the features window, s: ``settle_s``, but at least
    :data:`MIN_SETTLE_AFTER_FALL_S` after the fall."""
    return max(settle_s, fall_s + MIN_SETTLE_AFTER_FALL_S)


def simulate_features(
    params: ModelParams,
    effects: Sequence[Effect] = (),
    *,
    forcing_level: float = DEFAULT_FORCING_LEVEL,
    fall_s: float = FALL_S,
    fs_hz: float = FIT_FS_HZ,
    settle_s: float = SETTLE_S,
    steady_s: float = STEADY_S,
    target_hz: float | None = None,
    aligned_window: tuple[float, float] | None = None,
) -> Features:
    """Features of the model under the fit's steady forcing (module docstring).

    With ``aligned_window`` ((lead, length) s after the groan onset,
    :func:`onset_window`) the features over that window after the simulated
    onset are in ``Features.aligned`` (:func:`aligned_features`).

    With ``target_hz`` (the measured stick-slip frequency) and the default
    ``fall_s``, the release shapes :data:`RELEASE_SHAPES` are tried in turn
    until the orbit lands within :data:`ORBIT_TOLERANCE` of it (else the one
    closest to it is kept): which of the coexisting orbits a release reaches
    depends on how the unmeasured pedal crosses the slip line, not on the
    brake. The forcing used is in ``Features.forcing``.

    Raises
    ------
    GroanmeterError
        No steady stick-slip in the window (sliding, sticking, unphysical).
    """
    if target_hz is None or fall_s != FALL_S:
        shapes = [(10.0, fall_s)]
    else:
        shapes = list(RELEASE_SHAPES)
    best, best_off, failure = None, math.inf, None
    for offset_n, fall in shapes:
        settle = settle_time_s(fall, settle_s)
        duration = settle + steady_s
        forcing = fit_forcing(params, forcing_level, fall, offset_n)
        system = ModelSystem(params, forcing, effects, duration_s=duration)
        result = simulate(system, fs_hz=fs_hz)
        recording = result.to_recording()
        try:
            features = extract_features(recording, window=(settle, duration))
        except GroanmeterError as exc:
            failure = failure or exc
            continue
        features.forcing = forcing
        if aligned_window is not None:
            slips = result.transition_times("slip")
            features.aligned = aligned_features(recording, slips, aligned_window)
        if target_hz is None:
            return features
        off = abs(features.overall.frequency_hz / target_hz - 1.0)
        if features.aligned is not None:
            off = min(off, abs(features.aligned.overall.frequency_hz / target_hz - 1.0))
        if off < best_off:
            best, best_off = features, off
        if off <= ORBIT_TOLERANCE:
            break
    if best is None:
        raise failure
    return best


def onset_window(measured: Features) -> tuple[float, float] | None:
    """(lead, length), s: the window after the groan onset that spans the measured
    events' steady runs, from the earliest start (at most :data:`MAX_LEAD_S` after
    the onset) to the latest end; None without onsets."""
    events = [e for e in measured.events if math.isfinite(e.onset_s)]
    if not events:
        return None
    lead = min(min(e.start_s - e.onset_s for e in events), MAX_LEAD_S)
    end = max(min(e.start_s - e.onset_s, MAX_LEAD_S) + e.end_s - e.start_s for e in events)
    return lead, end - lead


def aligned_features(
    recording: Recording, slip_times_s: np.ndarray, window: tuple[float, float]
) -> Features | None:
    """Features of a simulated release over ``window`` (lead, length) after its groan
    onset.

    The onset is found by the rule that found the measured ones
    (:func:`~groanmeter.compare.features.groan_onset_index`), on a provisional
    window ``lead`` after the first slip; the window then starts ``lead``
    after that onset (clipped to the record). None when it holds no 3 steady
    cycles.
    """
    if slip_times_s.size < 2:
        return None
    lead_s, length_s = window
    fs = recording.sample_rate_hz
    x = recording.read("caliper")
    i0 = int(round((slip_times_s[0] + lead_s) * fs))
    i1 = min(x.size, i0 + int(round(length_s * fs)))
    inside = slip_times_s[(slip_times_s >= i0 / fs) & (slip_times_s < i1 / fs)]
    if inside.size < 3:
        return None
    period = float(np.median(np.diff(inside))) * fs
    a = groan_onset_index(x[:i1], slice(i0, i1), period) + int(round(lead_s * fs))
    b = min(x.size, a + int(round(length_s * fs)))
    try:
        segment = segment_features(x[a:b], fs, offset_s=a / fs, label="aligned")
    except GroanmeterError:
        return None
    return Features(recording.label, "caliper", "g", fs, [segment], pool([segment]))


def compare_simulated(measured: Features, simulated: Features) -> tuple[Discrepancy, Features]:
    """The discrepancy of the settled window or of the onset-aligned one
    (``simulated.aligned``), whichever is smaller, and those features.

    Whether a measured event is still in its release transient or has settled
    depends on the unmeasured pedal, as the orbit does (module docstring).
    """
    steady = compare_features(measured, simulated)
    if simulated.aligned is None:
        return steady, simulated
    aligned = compare_features(measured, simulated.aligned)
    if aligned.error < steady.error:  # the same residual elements: the measured side's
        return aligned, replace(simulated.aligned, forcing=simulated.forcing)
    return steady, simulated


def simulated_discrepancy(
    measured: Features, params: ModelParams, effects: Sequence[Effect] = (), **kwargs
) -> Discrepancy:
    """:func:`simulate_features` (target and aligned window from ``measured``,
    ``kwargs`` passed on) compared with ``measured`` (:func:`compare_simulated`)."""
    simulated = simulate_features(
        params,
        effects,
        target_hz=measured.overall.frequency_hz,
        aligned_window=onset_window(measured),
        **kwargs,
    )
    return compare_simulated(measured, simulated)[0]


def simulate_event_features(
    params: ModelParams,
    effects: Sequence[Effect],
    event: SegmentFeatures,
    *,
    fs_hz: float = FIT_FS_HZ,
) -> SegmentFeatures:
    """Features of the model driven by one measured event's normal force: low-passed
    (:func:`~groanmeter.compare.features.lowpassed_force_n`) and tabulated at
    :data:`MODEL_FORCE_RATE_HZ` (``Tabulated``)."""
    return simulate_event(params, effects, event, fs_hz=fs_hz)[1]


def simulate_event(
    params: ModelParams,
    effects: Sequence[Effect],
    event: SegmentFeatures,
    *,
    fs_hz: float = FIT_FS_HZ,
) -> tuple[Recording, SegmentFeatures]:
    """:func:`simulate_event_features` with the simulated recording (time 0 is
    ``event.force_time_s[0]``), for ``compare``'s per-event figures."""
    if event.force_n is None or event.force_time_s is None:
        raise GroanmeterError(f"{event.label}: no measured normal force")
    t0 = float(event.force_time_s[0])
    fs_force = 1.0 / (event.force_time_s[1] - t0)
    step = max(1, int(round(fs_force / MODEL_FORCE_RATE_HZ)))
    force_n = lowpassed_force_n(event.force_n, fs_force)
    forcing = Tabulated(
        event.force_time_s[::step] - t0, force_n[::step], source=f"{event.label} force"
    )
    duration = float(event.force_time_s[-1] - t0)
    system = ModelSystem(params, forcing, effects, duration_s=duration)
    recording = simulate(system, fs_hz=fs_hz).to_recording()
    return recording, extract_features(recording, window=(0.0, duration)).overall


def simulate_model(
    measured: Features,
    params: ModelParams,
    effects: Sequence[Effect] = (),
    forcing: Forcing | None = None,
    *,
    fs_hz: float | None = None,
    max_evaluations: int = 20,
) -> tuple[Recording, Features, list[str]]:
    """Simulate a given model for ``compare``: its recording, features and what was done.

    Without ``forcing`` the forcing level gamma is fitted first (only it is
    free, :func:`fit_model`), since the pedal is not measured; a Case II
    forcing is simulated for :data:`SETTLE_S` + :data:`STEADY_S` and its
    features taken over the last :data:`STEADY_S`; any other forcing is
    simulated to its end (``end_s`` + 0.2 s, else 2 s) and its groan events
    detected. ``fs_hz`` defaults to the measured sample rate.
    """
    notes = []
    if forcing is None:
        level = fit_model(
            measured,
            params=params,
            effects=effects,
            free=["forcing_level"],
            max_evaluations=max_evaluations,
            use_measured_force=False,
        )
        forcing = level.forcing
        notes.append(
            f"Forcing level fitted first (the pedal is not measured): Fn settles "
            f"gamma = {level.forcing_level:.1f} N below the slip line "
            f"{params.slip_line_force_n:.1f} N (error {level.error_before:.3g} -> "
            f"{level.error_after:.3g} in {level.n_evaluations} simulations)."
        )
    else:
        notes.append(f"Forcing from the parameter file: {forcing.describe()}.")
    fs = measured.sample_rate_hz if fs_hz is None else fs_hz
    if isinstance(forcing, CaseII):
        settle = settle_time_s(forcing.tau_s)
        duration, window = settle + STEADY_S, (settle, settle + STEADY_S)
    else:
        duration, window = float(getattr(forcing, "end_s", 1.8)) + 0.2, None
    system = ModelSystem(params, forcing, effects, duration_s=duration)
    result = simulate(system, fs_hz=fs)
    recording = result.to_recording()
    features = extract_features(recording, window=window)
    names = ", ".join(repr(e) for e in effects) or "no effects"
    notes.append(f"Model simulated at {fs:g} Hz for {duration:g} s with {names}.")
    aligned = onset_window(measured) if window is not None else None
    if aligned is not None:
        features.aligned = aligned_features(recording, result.transition_times("slip"), aligned)
        chosen, chosen_features = compare_simulated(measured, features)
        if chosen_features is not features:
            features = chosen_features
            notes.append(
                "Compared at the measured events' times after their groan onsets (the "
                f"release transient: E {chosen.error:.3g}), which fits better than the "
                "settled orbit."
            )
    features.source = f"model ({names}; {forcing.kind})"
    return recording, features, notes


# -- parameters ---------------------------------------------------------------------
def free_parameters(
    params: ModelParams,
    effects: Sequence[Effect],
    free: Sequence[str],
    *,
    forcing_level: float = DEFAULT_FORCING_LEVEL,
    fall_s: float = FALL_S,
    bounds: dict[str, tuple[float, float]] | None = None,
) -> list[FreeParameter]:
    """Resolve free names into bounded parameters.

    ``mu_k``, ``kb`` ... are model parameters (bounds start/2 .. 2 start within
    ``ModelParams.describe()``; mu_k stays below mu_s); ``stribeck.vs`` or a
    bare effect parameter name (``vs``, when one given effect has it) are
    effect parameters (bounds from its ``EffectParam``); ``forcing_level`` is
    gamma (:data:`FORCING_LEVEL_BOUNDS`) and ``forcing_fall_s`` the fall time
    tau_s (:data:`FALL_BOUNDS_S`; coexisting orbits: the transient decides
    which one is reached). ``bounds`` overrides any of them.
    """
    described = ModelParams.describe()
    out: list[FreeParameter] = []
    bounds = dict(bounds or {})
    for name in free:
        name = name.strip()
        if name == "forcing_level":
            lo, hi = FORCING_LEVEL_BOUNDS
            start = forcing_level
        elif name == "forcing_fall_s":
            lo, hi = FALL_BOUNDS_S
            start = fall_s
        elif name in described:
            start = getattr(params, name)
            spec = described[name]
            if start > 0:
                lo, hi = start / RELATIVE_RANGE, start * RELATIVE_RANGE
            else:
                lo, hi = -abs(start) - 1.0, abs(start) + 1.0
            lo, hi = max(lo, spec["lo"]), min(hi, spec["hi"])
            if name == "mu_k":
                hi = min(hi, 0.99 * params.mu_s)
            if name == "mu_s":
                lo = max(lo, 1.01 * params.mu_k)
        else:
            effect, key = _effect_key(effects, name)
            spec = effect.parameters[key]
            lo, hi, start = spec.lo, spec.hi, effect.values[key]
            name = f"{effect.name}.{key}"
        lo, hi = bounds.get(name, (lo, hi))
        if not lo < hi:
            raise ModelError(f"free parameter {name}: empty range {lo:g} .. {hi:g}")
        start = min(max(start, lo), hi)
        log_scale = lo > 0 and hi / lo >= 10.0
        out.append(FreeParameter(name, float(lo), float(hi), float(start), log_scale))
    names = [p.name for p in out]
    if len(set(names)) != len(names):
        raise ModelError(f"free parameters repeat: {', '.join(names)}")
    return out


def _effect_key(effects: Sequence[Effect], name: str) -> tuple[Effect, str]:
    owner, sep, key = name.partition(".")
    if sep:
        for effect in effects:
            if effect.name.lower() == owner.lower() and key in effect.parameters:
                return effect, key
    else:
        owners = [e for e in effects if name in e.parameters]
        if len(owners) == 1:
            return owners[0], name
    known = sorted(ModelParams.names()) + ["forcing_level", "forcing_fall_s"]
    known += [f"{e.name}.{k}" for e in effects for k in e.parameters]
    raise ModelError(f"unknown free parameter {name!r}; choose from {', '.join(known)}")


def default_free(effects: Sequence[Effect], has_force: bool = False) -> list[str]:
    """:data:`DEFAULT_FREE` (without ``forcing_level`` under a measured force) + effect params."""
    base = [n for n in DEFAULT_FREE if not (has_force and n == "forcing_level")]
    return base + [f"{e.name}.{k}" for e in effects for k in e.parameters]


def apply_values(
    params: ModelParams, effects: Sequence[Effect], values: dict[str, float]
) -> tuple[ModelParams, list[Effect], float | None]:
    """Model, effects and forcing level with the free values set."""
    model = {k: v for k, v in values.items() if k in ModelParams.names()}
    # forcing_level and forcing_fall_s are read by the caller
    new_params = params.replace(**model) if model else params
    new_effects = []
    for effect in effects:
        own = {
            k.split(".", 1)[1]: v for k, v in values.items() if k.split(".", 1)[0] == effect.name
        }
        new_effects.append(type(effect)(**{**effect.values, **own}) if own else effect)
    return new_params, new_effects, values.get("forcing_level")


# -- the fit -----------------------------------------------------------------------
class _Budget(Exception):
    """The evaluation budget is spent."""


def fit_model(
    measured: Features,
    *,
    params: ModelParams | None = None,
    effects: Sequence[Effect] = (),
    free: Sequence[str] | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    forcing_level: float = DEFAULT_FORCING_LEVEL,
    fall_s: float = FALL_S,
    fs_hz: float = FIT_FS_HZ,
    settle_s: float = SETTLE_S,
    steady_s: float = STEADY_S,
    max_evaluations: int = DEFAULT_MAX_EVALUATIONS,
    n_scan: int | None = None,
    seed: int = 0,
    use_measured_force: bool | None = None,
    refine_widths: Sequence[float] = REFINE_WIDTHS,
    refine_evaluations: int = REFINE_EVALUATIONS,
    starts: Sequence[dict[str, float]] = (),
    guided: bool = False,
    progress: Callable[[int, int, float], None] | None = None,
) -> FitResult:
    """Calibrate model and effect parameters to measured features (module docstring).

    Parameters
    ----------
    measured : Features
        Features of the measurement (``extract_features``).
    params : ModelParams, optional
        Start values and every fixed parameter; default the paper's with dt = 200
        (Case II).
    effects : sequence of Effect
        Effects in the model; their parameters are free by default.
    free : sequence of str, optional
        Names to fit; default :func:`default_free`.
    bounds : dict name -> (lo, hi), optional
        Override the default bounds.
    forcing_level : float
        Start value of gamma, N below the slip line.
    fall_s : float
        Fall time tau_s of the forcing, s (start value when ``forcing_fall_s`` is free).
    fs_hz, settle_s, steady_s : float
        Simulation sample rate (Hz), settling time and features window (s).
    max_evaluations : int
        Cap on the number of simulations (scan + refinement).
    n_scan : int, optional
        Sobol scan points; default min(max(8, 4 n_free), max_evaluations / 3).
    seed : int
        Seed of the scrambled Sobol scan (the fit is deterministic).
    use_measured_force : bool, optional
        Drive the model with the measured force; default when every event has one
        and ``forcing_level`` is not asked to be free.
    refine_widths : sequence of float
        Half-widths (fraction of each parameter's box) of the refinement stages
        after the global search; ``()``: none.
    refine_evaluations : int
        Cap on the simulations of each refinement stage (on top of ``max_evaluations``).
    starts : sequence of dict name -> value
        Points scanned before the Sobol points (free parameters by name; omitted ones
        at their start value, values clipped to the bounds), e.g. an effect's
        :meth:`~groanmeter.effects.base.Effect.search_starts`.
    guided : bool
        After the global search, also fit from the effects' own start points
        (:func:`guided_starts`, from the residual of the model with every effect at
        its vanishing limit) as a separate pass, and keep the better before the
        refinement; a hint can only add a basin (docs/design/diagnose.md).
    progress : callable(n_done, n_max, best_error), optional
        Called after every simulation (``n_max``: the cap of the global search and
        the refinement, raised by a guided pass when it starts).

    Returns
    -------
    FitResult
    """
    started = time.perf_counter()
    params = ModelParams(dt=200.0) if params is None else params
    effects = list(effects)
    if use_measured_force is None:
        use_measured_force = measured.has_force and (free is None or "forcing_level" not in free)
    with_force = bool(use_measured_force)
    if with_force and not measured.has_force:
        brake = getattr(measured, "brake", None)
        why = f" ({brake.missing_gain})" if brake is not None and not brake.usable else ""
        raise GroanmeterError(f"{measured.source}: events carry no measured normal force{why}")
    names = default_free(effects, with_force) if free is None else list(free)
    steady_only = {"forcing_level", "forcing_fall_s"} & set(names)
    if with_force and steady_only:
        raise ModelError(
            f"{', '.join(sorted(steady_only))} not free when a measured force drives the model"
        )
    space = free_parameters(
        params, effects, names, forcing_level=forcing_level, fall_s=fall_s, bounds=bounds
    )
    n_free = len(space)
    refine_widths = tuple(refine_widths) if n_free else ()
    # the cap reported to ``progress``: global search and refinement, plus a guided pass
    cap = {"n": max_evaluations + len(refine_widths) * refine_evaluations}
    n_events = len(measured.events)
    # length of the residual vector (set by the measured features): pooled, or the events'
    if with_force:
        n_residual = sum(compare_features(ev, ev).n_observations for ev in measured.events)
    else:
        n_residual = compare_features(measured, measured).n_observations

    aligned_window = None if with_force else onset_window(measured)

    def evaluate(values: dict[str, float]) -> tuple[np.ndarray, Discrepancy | None, Features]:
        try:
            p, e, level = apply_values(params, effects, values)
            if with_force:
                parts, discs, segs = [], [], []
                for event in measured.events:
                    seg = simulate_event_features(p, e, event, fs_hz=fs_hz)
                    d = compare_features(event, seg)
                    parts.append(d.residual_vector / np.sqrt(n_events))
                    discs.append(d)
                    segs.append(seg)
                simulated = Features("<fit>", measured.channel, measured.unit, fs_hz, segs, segs[0])
                residual = np.concatenate(parts)
                overall = compare_features(measured, pool(segs))
                return residual, overall, simulated
            level = forcing_level if level is None else level
            simulated = simulate_features(
                p,
                e,
                forcing_level=level,
                fall_s=values.get("forcing_fall_s", fall_s),
                fs_hz=fs_hz,
                settle_s=settle_s,
                steady_s=steady_s,
                target_hz=measured.overall.frequency_hz,
                aligned_window=aligned_window,
            )
            d, simulated = compare_simulated(measured, simulated)
            return d.residual_vector, d, simulated
        except GroanmeterError as exc:
            log.debug("fit: %s -> no steady stick-slip (%s)", values, exc)
            return np.full(n_residual, FAILED_ERROR / np.sqrt(n_residual)), None, None

    history: list[float] = []
    best: dict = {"error": np.inf}

    def residual_u(u: np.ndarray) -> np.ndarray:
        if len(history) >= max_evaluations:
            raise _Budget
        values = {fp.name: fp.from_unit(ui) for fp, ui in zip(space, u, strict=True)}
        r, d, simulated = evaluate(values)
        error = float(np.sqrt(np.sum(r**2)))
        if error < best["error"] and d is not None:
            best.update(
                error=error, u=np.array(u, dtype=float), values=values, disc=d, sim=simulated
            )
        history.append(min(error, history[-1]) if history else error)
        if progress is not None:
            progress(len(history), cap["n"], history[-1])
        log.info("fit evaluation %d: error %.4f (best %.4f)", len(history), error, history[-1])
        return r

    u0 = np.array([fp.to_unit(fp.start) for fp in space])
    error_before = float(np.sqrt(np.sum(residual_u(u0) ** 2)))
    scan_errors = [(error_before, u0)]
    if n_free:
        n_scan = n_scan if n_scan is not None else min(max(8, 4 * n_free), max_evaluations // 3)
        m = max(0, math.ceil(math.log2(max(n_scan, 1))))
        points = list(qmc.Sobol(n_free, scramble=True, seed=seed).random_base2(m)[:n_scan])
        names = [fp.name for fp in space]
        if "forcing_level" in names:
            # the level decides the orbit type most: a line over it at the start values first
            i_level = names.index("forcing_level")
            line = np.repeat(u0[None, :], LEVEL_LINE_POINTS, axis=0)
            line[:, i_level] = (np.arange(LEVEL_LINE_POINTS) + 0.5) / LEVEL_LINE_POINTS
            points = list(line) + points
        given = []
        for values in starts:
            unknown = set(values) - set(names)
            if unknown:
                raise ModelError(f"start point names {', '.join(sorted(unknown))}: not free")
            given.append(
                np.array(
                    [
                        fp.to_unit(min(max(values.get(fp.name, fp.start), fp.lo), fp.hi))
                        for fp in space
                    ]
                )
            )
        points = given + points
        try:
            for u in points:
                scan_errors.append((float(np.sqrt(np.sum(residual_u(u) ** 2))), u))
        except _Budget:
            pass
        starts = [u for _, u in sorted(scan_errors, key=lambda item: item[0])[:2]]
        for u_start in starts:
            if len(history) >= max_evaluations:
                break
            try:
                optimize.least_squares(
                    residual_u,
                    u_start,
                    bounds=(np.zeros(n_free), np.ones(n_free)),
                    method="trf",
                    diff_step=DIFF_STEP,
                    x_scale=np.ones(n_free),
                    max_nfev=max(1, max_evaluations - len(history)),
                )
            except _Budget:
                break
    if "values" not in best:
        raise GroanmeterError(
            f"{measured.source}: no parameter set in the fit's range gives steady stick-slip"
        )
    if guided and not with_force and n_free:
        _guided_pass(
            measured,
            best,
            history,
            space,
            params=params,
            effects=effects,
            free=names,
            bounds=bounds,
            forcing_level=forcing_level,
            fall_s=fall_s,
            fs_hz=fs_hz,
            settle_s=settle_s,
            steady_s=steady_s,
            seed=seed,
            progress=None if progress is None else _pass_progress(progress, history, cap),
        )
    p, e, level = apply_values(params, effects, best["values"])
    if with_force:
        level = None
    elif level is None:
        level = forcing_level
    result = FitResult(
        params=p,
        effects=e,
        forcing=None
        if with_force
        else (
            getattr(best["sim"], "forcing", None)
            or fit_forcing(p, level, best["values"].get("forcing_fall_s", fall_s))
        ),
        forcing_level=level,
        error_before=error_before,
        error_after=best["error"],
        history=history,
        n_free=n_free,
        free=[fp.name for fp in space],
        values=dict(best["values"]),
        discrepancy=best["disc"],
        simulated=best["sim"],
        n_evaluations=len(history),
        wall_time_s=time.perf_counter() - started,
        measured_force=with_force,
    )
    for width in refine_widths:
        done, so_far = len(history), history[-1]

        def offset_progress(n, _total, best_error, done=done, so_far=so_far):
            if progress is not None:
                progress(done + n, cap["n"], min(best_error, so_far))

        zoom = {
            fp.name: (fp.from_unit(u - width), fp.from_unit(u + width))
            for fp, u in zip(space, best["u"], strict=True)
        }
        finer = fit_model(
            measured,
            params=result.params,
            effects=result.effects,
            free=result.free,
            bounds=zoom,
            forcing_level=forcing_level if result.forcing_level is None else result.forcing_level,
            fall_s=result.values.get("forcing_fall_s", fall_s),
            fs_hz=fs_hz,
            settle_s=settle_s,
            steady_s=steady_s,
            max_evaluations=refine_evaluations,
            n_scan=REFINE_SCAN,
            seed=seed,
            use_measured_force=with_force,
            refine_widths=(),
            progress=offset_progress,
        )
        history += [min(h, so_far) for h in finer.history]
        if finer.error_after < result.error_after:
            best["u"] = np.array([fp.to_unit(finer.values[fp.name]) for fp in space])
            result = replace(finer, error_before=result.error_before, history=history)
        result.history = history
        result.n_evaluations = len(history)
    result.wall_time_s = time.perf_counter() - started
    return result


def neutral_effect(cls: type[Effect]) -> Effect:
    """The effect with every parameter at its lower bound: its vanishing limit.

    For every built-in the lower bounds are the effect's vanishing limit (no
    viscous term, no clearance, an instantaneous Stribeck drop, a vanishing
    caliper mass, no ripple, a negligible lag), so a candidate fit from a
    calibrated baseline starts at the baseline's error (tests/test_diagnose.py
    checks the features barely move).
    """
    return cls(**{key: spec.lo for key, spec in cls.parameters.items()})


def level_line_n() -> list[float]:
    """The forcing levels (N) of fit_model's level line: LEVEL_LINE_POINTS cell centres,
    log-spaced over FORCING_LEVEL_BOUNDS (the level's unit coordinates)."""
    lo, hi = FORCING_LEVEL_BOUNDS
    u = (np.arange(LEVEL_LINE_POINTS) + 0.5) / LEVEL_LINE_POINTS
    return [float(v) for v in lo * (hi / lo) ** u]


def guided_starts(
    effect_types: Sequence[type[Effect]],
    params: ModelParams,
    slip_residual_hz: float,
    with_level: bool,
) -> list[dict[str, float]]:
    """The effects' own start points (:meth:`Effect.search_starts`), named for the fit.

    Each point is tried at every level of the level line when the level is
    free: at an uncalibrated model the orbit a parameter set reaches depends
    on the forcing level most.
    """
    levels = [{"forcing_level": v} for v in level_line_n()] if with_level else [{}]
    return [
        {**{f"{cls.name}.{k}": v for k, v in point.items()}, **level}
        for cls in effect_types
        for point in cls.search_starts(params, slip_residual_hz)
        for level in levels
    ]


def _pass_progress(progress: Callable, history: list[float], cap: dict) -> Callable:
    """The guided pass's progress on the outer fit's count; its own cap joins ``cap``."""
    base, done = cap["n"], len(history)  # the outer history grows only after the pass

    def report(n: int, pass_cap: int, error: float) -> None:
        cap["n"] = base + pass_cap
        progress(done + n, cap["n"], min(error, history[-1]))

    return report


#: The base class's search_starts (no hint): effects that keep it cost the guided pass nothing.
_NO_STARTS = Effect.search_starts.__func__


def _guided_pass(
    measured, best, history, space, *, params, effects, free, progress, **kwargs
) -> None:
    """fit_model's guided pass: fit from the effects' start points, keep it if better."""
    hinted = [type(e) for e in effects if type(e).search_starts.__func__ is not _NO_STARTS]
    if not hinted:
        return
    names = [fp.name for fp in space]
    with_level = "forcing_level" in names
    # the residual of the model without the effects, at the level of the level line whose
    # orbit is nearest the measured frequency (on another orbit the residual is the orbit's)
    plain = []
    for level in level_line_n() if with_level else [kwargs["forcing_level"]]:
        try:
            simulated = simulate_features(
                params,
                [neutral_effect(type(e)) for e in effects],
                forcing_level=level,
                fs_hz=kwargs["fs_hz"],
                settle_s=kwargs["settle_s"],
                steady_s=kwargs["steady_s"],
                target_hz=measured.overall.frequency_hz,
            )
        except GroanmeterError:
            continue
        plain.append(compare_features(measured, simulated))
    if not plain:
        return
    nearest = min(plain, key=lambda d: abs(d.components["frequency_hz"].error))
    peak_hz = nearest.slip_residual_hz
    points = [
        pt for pt in guided_starts(hinted, params, peak_hz, with_level) if set(pt) <= set(names)
    ]
    if not points:
        return
    pass_ = fit_model(
        measured,
        params=params,
        effects=effects,
        free=free,
        max_evaluations=len(points) + GUIDED_EVALUATIONS,
        n_scan=0,
        use_measured_force=False,
        refine_widths=(),
        starts=points,
        progress=progress,
        **kwargs,
    )
    so_far = history[-1]
    history += [min(h, so_far) for h in pass_.history]
    if pass_.error_after < best["error"]:
        best.update(
            error=pass_.error_after,
            u=np.array([fp.to_unit(pass_.values[fp.name]) for fp in space]),
            values=dict(pass_.values),
            disc=pass_.discrepancy,
            sim=pass_.simulated,
        )


# -- parameter files -----------------------------------------------------------------
def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value))
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def fitted_toml(
    params: ModelParams,
    effects: Sequence[Effect] = (),
    forcing: Forcing | None = None,
    *,
    comment: str = "",
) -> str:
    """A parameter file ``[model]`` + ``[effects.NAME]`` + ``[forcing]`` (read by
    :func:`groanmeter.model.parameters.load_params_toml` and :func:`load_fitted`)."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines.append("[model]")
    lines += [f"{k} = {_toml_value(v)}" for k, v in params.to_dict().items()]
    for effect in effects:
        lines += ["", f"[effects.{effect.name}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in effect.values.items()]
    if forcing is not None:
        described = forcing.describe()
        if described.get("kind") == "tabulated":
            raise ModelError("a tabulated forcing cannot be written to a parameter file")
        lines += ["", "[forcing]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in described.items() if k != "slip_line"]
    return "\n".join(lines) + "\n"


def write_fitted(path: str | Path, result: FitResult, *, comment: str = "") -> None:
    """Write a :class:`FitResult` as a parameter TOML atomically."""
    from groanmeter.io.atomic import atomic_path

    text = fitted_toml(result.params, result.effects, result.forcing, comment=comment)
    with atomic_path(path) as tmp:
        tmp.write_text(text)


FORCINGS = {"case_II": CaseII, "case_I": CaseI, "constant": Constant}


def forcing_from_table(table: dict, params: ModelParams, source: str = "") -> Forcing:
    """A forcing from a ``[forcing]`` table: kind case_II / case_I (slip line from
    ``params``) or constant."""
    values = dict(table)
    kind = values.pop("kind", "case_II")
    cls = FORCINGS.get(kind)
    if cls is None:
        raise ModelError(
            f"{source}: unknown forcing kind {kind!r}; choose from {', '.join(FORCINGS)}"
        )
    try:
        if cls is Constant:
            return Constant(**values)
        return cls(slip_line=params.slip_line_force_n, **values)
    except TypeError as exc:
        raise ModelError(f"{source}: bad [forcing] table ({exc})") from None


def load_fitted(path: str | Path) -> tuple[ModelParams, list[Effect], Forcing | None]:
    """Parameters, effects and forcing from a parameter TOML (:func:`fitted_toml`).

    ``[effects.NAME]`` tables name registered effects (``groanmeter.effects``)
    with their parameter values; ``[forcing]`` is optional.
    """
    params, rest = load_params_toml(path)
    tables = rest.get("effects", {})
    if not isinstance(tables, dict):
        raise ModelError(f"{path}: [effects] must hold one table per effect")
    effects = []
    for name, values in tables.items():
        if not isinstance(values, dict):
            raise ModelError(f"{path}: [effects.{name}] must be a table of parameter values")
        try:
            effects.append(get_effect(name)(**values))
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}") from None
    forcing = forcing_from_table(rest["forcing"], params, str(path)) if "forcing" in rest else None
    return params, effects, forcing
