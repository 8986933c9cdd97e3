"""The model side of a comparison: simulate a ModelSpec the way the measurement is measured.

Three ways to drive the model, one per comparison mode:

- **steady** (the pedal is not measured): Fn falls from ``offset_n`` above the
  slip line through it within ``fall_s`` and settles ``level`` N below it
  (the reconstructed Case II of docs/model.md section 2.6, :func:`steady_forcing`).
  The lightly damped driveline modes (2.4 Hz / 9.5 %, 4.6 Hz / 4.5 %,
  paper Table 3) take about a second to settle, so the model runs for
  :data:`SETTLE_S` + :data:`STEADY_S` and its features are taken over the last
  :data:`STEADY_S` ("settled"). A measured event need not have settled: a
  short release is over while the driveline still rings. So the release is
  also cut at the measured events' time after their groan onset
  (:func:`onset_window`, :func:`aligned_features`, "aligned"), and the closer
  of the two counts (:func:`evaluate`): whether an event is still in its
  transient depends on the unmeasured pedal, as the orbit does. Which of the
  coexisting stick-slip orbits a release reaches also depends on how the
  force crosses the slip line, so with a target frequency the release
  shapes :data:`RELEASE_SHAPES` are tried in turn until the orbit lies within
  :data:`ORBIT_TOLERANCE` of it (:func:`run_release`): a choice between orbits
  a factor 2.5 apart, not a fit of the frequency.
- **measured**: each measured event under its own measured normal force
  (low-passed at ``features.MODEL_FORCE_LOWPASS_HZ``, tabulated at
  :data:`MODEL_FORCE_RATE_HZ` from ``features.FORCE_PRE_ROLL_S`` before the
  event), compared event by event; E = sqrt(mean E_i^2), each event's
  residual divided by sqrt(n_events).
- **forcing**: a spec with its own non-steady forcing (Case I, constant,
  a table) is simulated to its end and its groan events detected.

The model runs at the spec's sample rate; the comparison commands use
:data:`COMPARE_FS_HZ` = 16 kHz: the features live below 1 kHz (they are
taken at ``features.FEATURE_RATE_HZ``) and the fast solver locates
transitions between samples. A simulation without steady stick-slip
(sliding, sticking, unphysical parameters) scores :data:`FAILED_ERROR`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from groanmeter.compare.discrepancy import Discrepancy, compare_features
from groanmeter.compare.features import (
    FEATURE_RATE_HZ,
    Features,
    SegmentFeatures,
    extract_features,
    feature_signal,
    groan_onset_index,
    lowpassed_force_n,
    pool,
    segment_features,
)
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording
from groanmeter.model.forcing import Tabulated
from groanmeter.model.spec import ForcingSpec, ModelSpec

#: Sample rate of the comparison commands' simulations, Hz (module docstring).
COMPARE_FS_HZ = 16000.0
#: Fall time tau_s of the steady forcing, s.
FALL_S = 0.2
#: Simulated time before the settled window, s (driveline modes settle).
SETTLE_S = 0.8
#: Length of the settled window at the end of a steady simulation, s.
STEADY_S = 0.8
#: The settled window starts at least this long after the fall, s.
MIN_SETTLE_AFTER_FALL_S = 0.6
#: Release shapes (offset above the slip line N, fall time s) tried in turn until the
#: simulated orbit lands near the measured stick-slip frequency.
RELEASE_SHAPES = ((10.0, FALL_S), (150.0, 0.3), (10.0, 0.4), (150.0, 0.15))
#: A simulated orbit within this fraction of the measured frequency is "the same orbit".
ORBIT_TOLERANCE = 0.25
#: Rate at which a measured force is tabulated for the model (after its low-pass), Hz.
MODEL_FORCE_RATE_HZ = 2000.0
#: A measured steady run starting longer than this after its onset is compared with the
#: simulation this long after its onset (the model has settled by then), s.
MAX_LEAD_S = 0.8
#: Overall error of a simulation without steady stick-slip.
FAILED_ERROR = 3.0
#: A simulated caliper acceleration beyond this has diverged (unstable parameters; the
#: paper's jumps are about 1.5 g), g.
DIVERGED_G = 1e4


# -- steady forcing ------------------------------------------------------------------
def settle_time_s(fall_s: float) -> float:
    """Start of the settled window, s: :data:`SETTLE_S`, at least
    :data:`MIN_SETTLE_AFTER_FALL_S` after the fall."""
    return max(SETTLE_S, fall_s + MIN_SETTLE_AFTER_FALL_S)


def steady_forcing(level_n: float, fall_s: float = FALL_S, offset_n: float = 10.0) -> ForcingSpec:
    """The steady release: from ``offset_n`` above the slip line, falling within
    ``fall_s``, settling ``level_n`` N below it (Case II kind)."""
    return ForcingSpec.create("case_II", gamma=level_n, tau_s=fall_s, offset_n=offset_n)


def steady_spec(
    spec: ModelSpec,
    level_n: float,
    fall_s: float = FALL_S,
    offset_n: float = 10.0,
    *,
    fs_hz: float | None = None,
) -> ModelSpec:
    """``spec`` driven by :func:`steady_forcing`, simulated to the end of its settled
    window (at ``fs_hz``, default the spec's)."""
    return dataclasses.replace(
        spec,
        forcing=steady_forcing(level_n, fall_s, offset_n),
        duration_s=settle_time_s(fall_s) + STEADY_S,
        fs_hz=spec.fs_hz if fs_hz is None else float(fs_hz),
    )


def is_steady(spec: ModelSpec) -> bool:
    """True when the spec's forcing is a steady release (Case II kind)."""
    return spec.forcing is not None and spec.forcing.kind == "case_II"


def steady_window(spec: ModelSpec) -> tuple[float, float]:
    """The settled window (s) of a steady spec: its last :data:`STEADY_S`."""
    end = spec.duration_s
    if end is None:
        end = settle_time_s(spec.forcing.values["tau_s"]) + STEADY_S
    return max(0.0, end - STEADY_S), end


# -- one simulation --------------------------------------------------------------------
@dataclass
class ModelRun:
    """One simulation of a spec, with its features.

    Attributes
    ----------
    spec : ModelSpec
        Exactly what was simulated (forcing, duration and sample rate included).
    features : Features
        Settled window of a steady run; the detected events otherwise.
    aligned : Features or None
        A steady run over the measured events' window after its own groan
        onset (:func:`aligned_features`), when asked for and found.
    recording : Recording or None
        The simulated recording, when kept (for figures).
    """

    spec: ModelSpec
    features: Features
    aligned: Features | None = None
    recording: Recording | None = field(default=None, repr=False)


def run_spec(
    spec: ModelSpec,
    *,
    aligned_window: tuple[float, float] | None = None,
    keep_recording: bool = False,
) -> ModelRun:
    """Simulate ``spec`` and take its features (module docstring).

    Raises
    ------
    GroanmeterError
        No steady stick-slip (sliding, sticking, unphysical parameters), or the
        simulation diverged (:data:`DIVERGED_G`).
    """
    from groanmeter.sim import simulate

    system = spec.system()
    result = simulate(system, fs_hz=spec.fs_hz, solver=spec.solver, **_solver_options(spec))
    recording = result.to_recording()
    peak_g = float(np.max(np.abs(recording.read("caliper"))))
    if not peak_g <= DIVERGED_G:
        raise GroanmeterError(f"the simulation diverged (|a| reaches {peak_g:.3g} g)")
    if is_steady(spec):
        features = extract_features(recording, window=steady_window(spec), simulated=True)
        aligned = None
        if aligned_window is not None:
            aligned = aligned_features(recording, result.transition_times("slip"), aligned_window)
    else:
        features, aligned = extract_features(recording, simulated=True), None
    return ModelRun(spec, features, aligned, recording if keep_recording else None)


def _solver_options(spec: ModelSpec) -> dict:
    return {"substeps": spec.substeps} if spec.solver == "fast" else {}


def run_release(
    spec: ModelSpec,
    level_n: float,
    *,
    fall_s: float | None = None,
    offset_n: float = 10.0,
    target_hz: float | None = None,
    aligned_window: tuple[float, float] | None = None,
    fs_hz: float = COMPARE_FS_HZ,
    keep_recording: bool = False,
) -> ModelRun:
    """A steady release of ``spec`` at ``level_n`` N below the slip line.

    With ``target_hz`` and no ``fall_s``, :data:`RELEASE_SHAPES` are tried in
    turn until the orbit lies within :data:`ORBIT_TOLERANCE` of it (else the
    closest is kept); else the release falls from ``offset_n`` above the slip
    line within ``fall_s``. The shape used is in the returned ``spec.forcing``.
    """
    if fall_s is not None or target_hz is None:
        shapes = [(offset_n, FALL_S if fall_s is None else fall_s)]
    else:
        shapes = list(RELEASE_SHAPES)
    best, best_off, failure = None, math.inf, None
    for offset_n, fall in shapes:
        try:
            run = run_spec(
                steady_spec(spec, level_n, fall, offset_n, fs_hz=fs_hz),
                aligned_window=aligned_window,
                keep_recording=keep_recording,
            )
        except GroanmeterError as exc:
            failure = failure or exc
            continue
        if target_hz is None:
            return run
        off = abs(run.features.overall.frequency_hz / target_hz - 1.0)
        if run.aligned is not None:
            off = min(off, abs(run.aligned.overall.frequency_hz / target_hz - 1.0))
        if off < best_off:
            best, best_off = run, off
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
    onset, found by the rule that found the measured ones
    (:func:`~groanmeter.compare.features.groan_onset_index`) on a provisional window
    ``lead`` after the first slip; None when it holds no 3 steady cycles."""
    if slip_times_s.size < 2:
        return None
    lead_s, length_s = window
    fs = recording.sample_rate_hz
    raw = recording.read("caliper")
    x = feature_signal(raw, fs)
    rate = float(FEATURE_RATE_HZ)
    i0 = int(round((slip_times_s[0] + lead_s) * rate))
    i1 = min(x.size, i0 + int(round(length_s * rate)))
    inside = slip_times_s[(slip_times_s >= i0 / rate) & (slip_times_s < i1 / rate)]
    if inside.size < 3:
        return None
    period = float(np.median(np.diff(inside))) * rate
    onset_s = (groan_onset_index(x[:i1], slice(i0, i1), period) + lead_s * rate) / rate
    a = int(round(onset_s * fs))
    b = min(raw.size, a + int(round(length_s * fs)))
    try:
        segment = segment_features(raw[a:b], fs, offset_s=a / fs, label="aligned")
    except GroanmeterError:
        return None
    return Features(recording.label, "caliper", "g", fs, [segment], pool([segment]))


def run_event(spec: ModelSpec, event: SegmentFeatures, *, keep_recording: bool = False):
    """``(ModelRun, SegmentFeatures)``: the model under one measured event's normal force.

    The force is low-passed (:func:`~groanmeter.compare.features.lowpassed_force_n`)
    and tabulated at :data:`MODEL_FORCE_RATE_HZ`; simulation time 0 is
    ``event.force_time_s[0]``.
    """
    if event.force_n is None or event.force_time_s is None:
        raise GroanmeterError(f"{event.label}: no measured normal force")
    t0 = float(event.force_time_s[0])
    fs_force = 1.0 / (event.force_time_s[1] - t0)
    step = max(1, int(round(fs_force / MODEL_FORCE_RATE_HZ)))
    # the low-pass rings below a fast re-application; a normal force is never negative
    force_n = np.maximum(lowpassed_force_n(event.force_n, fs_force), 0.0)
    table = Tabulated(
        event.force_time_s[::step] - t0, force_n[::step], source=f"{event.label} force"
    )
    event_spec = dataclasses.replace(
        spec,
        forcing=ForcingSpec.tabulated(table),
        duration_s=float(event.force_time_s[-1] - t0),
    )
    run = run_spec(event_spec, keep_recording=keep_recording)
    segment = dataclasses.replace(run.features.overall, label=event.label, event_id=event.event_id)
    return run, segment


# -- the comparison of one model with the measurement -------------------------------------
@dataclass
class EventResult:
    """One measured event against the model.

    ``discrepancy`` is None when the model gave no steady stick-slip for it
    (measured mode: under its own force; ``failure`` says why).
    """

    measured: SegmentFeatures
    discrepancy: Discrepancy | None
    simulated: SegmentFeatures | None
    failure: str = ""
    run: ModelRun | None = field(default=None, repr=False)

    @property
    def error(self) -> float:
        return FAILED_ERROR if self.discrepancy is None else self.discrepancy.error


@dataclass
class Evaluation:
    """A model compared with a measurement: what fit minimizes and compare reports.

    Attributes
    ----------
    mode : {"steady", "measured", "forcing"}
    window : str
        ``"settled"``, ``"aligned"`` (steady mode), ``"events"`` (measured) or
        ``"record"`` (forcing).
    error : float
        Overall E: the pooled discrepancy's (steady, forcing) or the RMS of
        the events' (measured).
    residual : array
        The residual vector, sum r^2 = E^2.
    pooled : Discrepancy
        Pooled measured events against the simulated features.
    simulated : Features
        The model's features that were compared.
    events : list of EventResult
        Every measured event with features, against the model.
    runs : list of ModelRun
        The simulations (one, or one per event).
    """

    mode: str
    window: str
    error: float
    residual: np.ndarray
    pooled: Discrepancy
    simulated: Features
    events: list[EventResult]
    runs: list[ModelRun]

    @property
    def spec(self) -> ModelSpec:
        """The spec simulated (the first run's; measured mode: the model without forcing)."""
        spec = self.runs[0].spec
        return (
            dataclasses.replace(spec, forcing=None, duration_s=None)
            if self.mode == "measured"
            else spec
        )


def compare_run(measured: Features, run: ModelRun) -> Evaluation:
    """A steady or forcing run against ``measured``: the settled or aligned window,
    whichever is closer (module docstring), and every event against it."""
    pooled, simulated, window = compare_features(measured, run.features), run.features, "settled"
    if not is_steady(run.spec):
        window = "record"
    elif run.aligned is not None:
        aligned = compare_features(measured, run.aligned)
        if aligned.error < pooled.error:
            pooled, simulated, window = aligned, run.aligned, "aligned"
    events = [
        EventResult(e, compare_features(e, simulated), simulated.overall) for e in measured.events
    ]
    mode = "steady" if is_steady(run.spec) else "forcing"
    return Evaluation(
        mode, window, pooled.error, pooled.residual_vector, pooled, simulated, events, [run]
    )


def evaluate_measured(
    measured: Features, spec: ModelSpec, *, keep_recording: bool = False
) -> Evaluation:
    """Every event under its own measured force (module docstring).

    Raises
    ------
    GroanmeterError
        No measured force; no event gives steady stick-slip.
    """
    if not measured.events or not measured.has_force:
        brake = measured.brake
        why = f" ({brake.unusable_reason})" if brake is not None and not brake.usable else ""
        raise GroanmeterError(f"{measured.source}: events carry no measured normal force{why}")
    results, runs = [], []
    for event in measured.events:
        try:
            run, segment = run_event(spec, event, keep_recording=keep_recording)
        except GroanmeterError as exc:
            results.append(EventResult(event, None, None, str(exc).removeprefix("<memory>: ")))
            continue
        runs.append(run)
        results.append(EventResult(event, compare_features(event, segment), segment, run=run))
    done = [r for r in results if r.discrepancy is not None]
    if not done:
        why = "; ".join(f"{r.measured.label}: {r.failure}" for r in results)
        raise GroanmeterError(
            f"{measured.source}: the model gives no steady stick-slip under any event's "
            f"measured force ({why})"
        )
    n = len(results)
    parts = []
    for r in results:
        full = compare_features(r.measured, r.measured).residual_vector.size
        parts.append(
            r.discrepancy.residual_vector / math.sqrt(n)
            if r.discrepancy is not None
            else np.full(full, FAILED_ERROR / math.sqrt(full * n))
        )
    residual = np.concatenate(parts)
    segments = [r.simulated for r in done]
    simulated = Features(
        "model (measured force)", "caliper", "g", spec.fs_hz, segments, pool(segments)
    )
    measured_pool = measured.overall if len(done) == n else pool([r.measured for r in done])
    pooled = compare_features(measured_pool, simulated)
    error = float(np.sqrt(np.sum(residual**2)))
    return Evaluation("measured", "events", error, residual, pooled, simulated, results, runs)
