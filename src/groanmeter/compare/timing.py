"""The force-timing test: onset and end of every groan against the measured normal force.

Force-path effects (hydraulic lag) do not change the steady orbit, so the
features cannot see them; a measured force (or brake pressure times a
pressure-to-force gain) can. Driving the model with the measured force, a
lag delays *both* the groan onset and its end, while a change of mu_s (the
breakaway threshold, eq. 7) moves them in opposite directions.
:func:`force_timing_test` fits mu_s alone (baseline) and mu_s plus the
effect's parameters (candidate) to the onset and end times of all events and
compares them with the information criterion (n = 2 n_events independent
times).

The force *sensor* lags too: a load cell or line-pressure transducer behind a
DAQ low-pass reads the force late by up to tens of ms. Its lag is a nuisance
of both fits, between 0 and :data:`SENSOR_LAG_MAX_S` (the model is driven by
the reading advanced by it). It has a sign the hydraulic lag does not share: a
late reading makes the model groan late (onset and end), a lag in the brake
makes the brake groan late, so the one cannot stand in for the other (a
28 ms sensor lag on a recording without any effect was timed as a hydraulic
lag before the nuisance was there).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from groanmeter.compare.features import BrakeInput, lowpassed_force_n
from groanmeter.compare.simulation import MODEL_FORCE_RATE_HZ
from groanmeter.effects.base import Effect
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording
from groanmeter.model.parameters import ModelParams

#: Sample rate (Hz) of the test's simulations, low-pass (Hz, 2nd order) of the measured
#: force (tabulated at MODEL_FORCE_RATE_HZ), window before/after each event (s),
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
#: Largest lag of the force reading behind the force in the brake, s (a first-order sensor
#: chain with a corner down to 4 Hz; synth's vehicle family draws 10-30 ms).
SENSOR_LAG_MAX_S = 0.04
#: Nuisance parameters of both fits: mu_s, the sensor lag.
N_NUISANCE = 2
#: The test is evidence only when the baseline times the groans within this RMS, s: the
#: longest lag searched is 0.2 s, so a baseline further off has the wrong thresholds (mu_k
#: from a steady-mode calibration), and a lag that "fixes" it changes whether the orbit
#: survives, not when it starts and ends (a synth control with a force channel went
#: 1.56 s -> 78 ms RMS with a 66 ms lag).
TIMING_VALID_S = 0.2


@dataclass(frozen=True)
class TimingResult:
    """What the force-timing test found: RMS timing residuals (s), score, fitted values."""

    error: float
    baseline_error: float
    score: float
    params: dict
    note: str

    @property
    def evidence(self) -> bool:
        """Whether the baseline times the groans closely enough to weigh a lag
        (:data:`TIMING_VALID_S`)."""
        return self.baseline_error <= TIMING_VALID_S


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


def event_times(task: tuple) -> list[float]:
    """[onset, end] (s, recording time) of the first/last |caliper| > cutoff of one event,
    ``task`` = (params, effects, event, cutoff_g, sensor_lag_s): the model driven by the
    force reading advanced by the sensor lag (top level, so worker processes can run it)."""
    from groanmeter.model.forcing import Tabulated
    from groanmeter.model.system import CALIPER, ModelSystem
    from groanmeter.sim import simulate

    params, effects, e, cutoff_g, sensor_lag_s = task
    forcing = Tabulated(e.time_s - sensor_lag_s, e.force_n, source="measured force")
    system = ModelSystem(params, forcing, effects, duration_s=float(e.time_s[-1]))
    result = simulate(system, fs_hz=TIMING_FS_HZ)
    spikes = np.flatnonzero(np.abs(result.accel_g(CALIPER)) > cutoff_g)
    if spikes.size:
        return [e.t0_s + result.time_s[spikes[0]], e.t0_s + result.time_s[spikes[-1]]]
    return [e.t1_s, e.t0_s]  # no groan at all: as far off as the window allows


def _simulated_times(
    params: ModelParams,
    effects: Sequence[Effect],
    events,
    cutoff_g: float,
    sensor_lag_s: float,
    map_fn: Callable = map,
) -> np.ndarray:
    """Every event's [onset, end] (:func:`event_times`), the events on ``map_fn``."""
    tasks = [(params, list(effects), e, cutoff_g, sensor_lag_s) for e in events]
    return np.array([t for times in map_fn(event_times, tasks) for t in times])


def force_timing_test(
    recording: Recording,
    channel: str,
    brake: BrakeInput,
    params: ModelParams,
    cls: type[Effect],
    map_fn: Callable = map,
) -> TimingResult:
    """Onset and end of every event against the measured force (module docstring).

    The model (baseline parameters) is driven by the measured, 20 Hz
    low-passed force (``brake``, in N: ``compare.features.brake_input``) on a
    window around each detected event, and the first and last caliper sample
    beyond the detection cutoff give the simulated onset and end. Baseline:
    mu_s free (it moves the breakaway threshold, so onset and end move in
    opposite directions) and the sensor lag (0 .. :data:`SENSOR_LAG_MAX_S`).
    Candidate: those and the effect's parameters. Both
    are fitted by bounded least squares on the 2 n_events timing residuals
    (s), with a robust soft-L1 loss (:data:`TIMING_SCALE_S`), each keeping the
    better of its start and end by plain RSS; the score is the BIC difference
    with n = 2 n_events independent times, the candidate's RSS at most the
    baseline's (it nests it, as a feature candidate does). ``map_fn`` (an ordered
    map, e.g. an executor's) simulates the events of each evaluation.

    Returns
    -------
    TimingResult
    """
    from scipy import optimize

    events, cutoff = _timed_events(recording, channel, brake)
    measured = np.array([t for e in events for t in (e.onset_s, e.end_s)])
    mu_lo, mu_hi = max(1.02 * params.mu_k, 0.85 * params.mu_s), 1.15 * params.mu_s
    specs = list(cls.parameters.items())

    def unpack(u):
        u = np.clip(u, 0, 1)
        mu_s = mu_lo + float(u[0]) * (mu_hi - mu_lo)
        values = {}
        for (key, spec), ui in zip(specs, u[N_NUISANCE:], strict=False):
            lo = max(spec.lo, 1e-6 * max(spec.hi, 1.0))
            values[key] = float(lo * (spec.hi / lo) ** float(ui))
        return params.replace(mu_s=mu_s), float(u[1]) * SENSOR_LAG_MAX_S, values

    def residual(u, with_effect):
        p, sensor_lag_s, values = unpack(u)
        effects = [cls(**values)] if with_effect else []
        return _simulated_times(p, effects, events, cutoff, sensor_lag_s, map_fn) - measured

    def rss(fitted):
        """Plain sum of squared timing residuals (s^2) of a (u, residuals) pair."""
        return float(np.sum(fitted[1] ** 2))

    def fit(with_effect, starts):
        """The best start refined by the robust descent; the better of the two by plain RSS
        (the score's measure: the soft-L1 descent can end worse than it began)."""
        n_par = N_NUISANCE + (len(specs) if with_effect else 0)
        scored = [(u, residual(u, with_effect)) for u in starts]
        u_best, r_best = min(scored, key=rss)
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
        return min([(u_best, r_best), (np.clip(sol.x, 0, 1), sol.fun)], key=rss)

    # the times are steps in the parameters: coarse scans first (the sensor lag; the
    # effect's range from its vanishing limit, from the baseline's nuisances and from the
    # middle: the effect's lag and the sensor's trade off), then the candidate nests the
    # baseline, so the baseline is refitted from the candidate's nuisances too
    lags = (0.125, 0.375, 0.625, 0.875)
    u_b, r_b = fit(False, [np.array([0.5, q]) for q in lags])
    scan = [np.full(len(specs), q) for q in (0.0, 0.2, 0.4, 0.6, 0.8)]
    fits = [fit(True, [np.r_[u, q] for q in scan]) for u in (u_b, np.full(N_NUISANCE, 0.5))]
    u_c, r_c = min(fits, key=rss)
    u_b, r_b = min([(u_b, r_b), fit(False, [u_c[:N_NUISANCE]])], key=rss)
    n = measured.size
    rss_b, fitted_rss_c = float(np.sum(r_b**2)), float(np.sum(r_c**2))
    # the candidate nests the baseline (the effect's vanishing limit): never worse than it,
    # as in the feature scores; the step-like times can leave its descent above it
    rss_c = min(fitted_rss_c, rss_b)
    floor = (1.0 / TIMING_FS_HZ) ** 2 * n  # one sample per time: the resolution
    score = n * math.log(max(rss_c, floor) / max(rss_b, floor)) + len(specs) * math.log(n)
    p_c, lag_c, values = unpack(u_c)
    p_b, lag_b, _ = unpack(u_b)
    baseline_error = math.sqrt(rss_b / n)
    note = _note(
        cls, brake, len(events), r_b, (p_b.mu_s, lag_b), (values, lag_c, fitted_rss_c), score
    )
    return TimingResult(
        error=math.sqrt(rss_c / n),
        baseline_error=baseline_error,
        score=score,
        params={**values, "model": {"mu_s": p_c.mu_s}, "sensor_lag_s": lag_c},
        note=note,
    )


def _note(cls, brake, n_events, r_b, baseline, candidate, score) -> str:
    """What the timing test found, in words: the baseline's onset/end offsets (from its
    residuals ``r_b``, s), ``baseline`` = (mu_s, sensor lag s), ``candidate`` = (effect
    values, sensor lag s, its own RSS s^2), and why a result is scored as it is."""
    (mu_s_b, lag_b), (values, lag_c, fitted_rss_c) = baseline, candidate
    n = r_b.size
    rss_b = float(np.sum(r_b**2))
    source = (
        repr(brake.channel)
        if brake.quantity == "force" and brake.n_per_unit == 1.0
        else f"from the {brake.describe()}"
    )
    note = (
        f"addresses: {cls.signature}. Timed against the measured force "
        f"{source} over {n_events} events: the baseline (mu_s refitted to "
        f"{mu_s_b:.4f}, the reading {1000 * lag_b:.0f} ms late) puts the groan "
        f"{-1000 * float(np.mean(r_b[0::2])):+.0f} ms (onset) and "
        f"{-1000 * float(np.mean(r_b[1::2])):+.0f} ms (end) off the measurement; with "
        f"{cls.name} "
        + ", ".join(f"{k}={v:.4g}" for k, v in values.items())
        + f" the RMS timing residual is {1000 * math.sqrt(fitted_rss_c / n):.1f} ms "
        f"(baseline {1000 * math.sqrt(rss_b / n):.1f} ms; the reading {1000 * lag_c:.0f} ms "
        f"late), score {score:+.1f}."
    )
    if fitted_rss_c > rss_b:
        note += (
            " The search ended above the baseline, which the effect's vanishing limit "
            "contains: scored as the baseline."
        )
    baseline_error = math.sqrt(rss_b / n)
    if baseline_error > TIMING_VALID_S:
        note += (
            f" No evidence either way: the baseline's groan times are {baseline_error:.2f} s "
            f"RMS off the measured force, more than any lag searched ({TIMING_VALID_S:g} s); "
            "its thresholds are wrong, not its timing."
        )
    return note
