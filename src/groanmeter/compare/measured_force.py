"""``compare`` under the measured brake force: each steady event against its own simulation.

When the measured recording has a usable brake input
(:func:`groanmeter.compare.features.brake_input`: a force channel in N, daN,
kN or lbf, or a brake-pressure channel times the user's pressure-to-force
gain), the pedal is in effect measured, and nothing has to be fitted to
drive the model. Every steady groan event is then simulated under its own
normal force with :func:`groanmeter.compare.fit.simulate_event`, the
simulator of ``fit --forcing measured`` (the force low-passed at
:data:`~groanmeter.compare.features.MODEL_FORCE_LOWPASS_HZ` = 50 Hz and
tabulated at 2 kHz from
:data:`~groanmeter.compare.features.FORCE_PRE_ROLL_S` = 0.5 s before the
event; the model starts sticking at rest, eq. 13), and compared with that
event alone (:func:`groanmeter.compare.discrepancy.compare_features`).

Overall error. The events are combined as fit's measured-force residual
combines them: each event's residual vector divided by sqrt(n_events) and
concatenated, so

    E = sqrt( sum_i E_i^2 / n_events ),

the RMS of the per-event errors E_i. An event whose model gives no steady
stick-slip (steady sliding or sticking under that force) counts
E_i = :data:`~groanmeter.compare.fit.FAILED_ERROR` (3), the score fit gives a
failed simulation; fit scores the whole parameter set 3 then, since it only
needs a ranking, while compare keeps the other events' numbers.

The features table and "where it fails" of the report come from the pooled
features (the measured events pooled against the simulated events pooled,
:func:`groanmeter.compare.features.pool`), as ``FitResult.discrepancy`` of a
measured-force fit does, over the events the model reproduced as stick-slip;
per event the report has each event's own discrepancy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groanmeter.compare.discrepancy import Discrepancy, compare_features
from groanmeter.compare.features import (
    FORCE_PRE_ROLL_S,
    MODEL_FORCE_LOWPASS_HZ,
    Features,
    SegmentFeatures,
    pool,
)
from groanmeter.compare.fit import FAILED_ERROR, MODEL_FORCE_RATE_HZ, simulate_event
from groanmeter.effects.base import Effect
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording
from groanmeter.model.parameters import ModelParams

#: How the overall error combines the events (report and JSON ``error_basis``).
ERROR_BASIS = "events_rms"
#: The same in words, for the report.
ERROR_BASIS_TEXT = (
    "E = sqrt(sum of E_i^2 / n_events), the RMS of the per-event errors: the events' "
    "residual vectors / sqrt(n_events) concatenated, as fit --forcing measured combines them"
)


def combined_error(errors: Sequence[float]) -> float:
    """sqrt(mean E_i^2): the norm of the events' residuals concatenated / sqrt(n_events)."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        raise GroanmeterError("no events to combine")
    return float(np.sqrt(np.mean(e**2)))


def mean_force_n(segment: SegmentFeatures) -> float:
    """Mean measured normal force over the segment's steady part, N (NaN without force)."""
    if segment.force_n is None or segment.force_time_s is None:
        return float("nan")
    inside = (segment.force_time_s >= segment.start_s) & (segment.force_time_s < segment.end_s)
    return float(np.mean(segment.force_n[inside])) if inside.any() else float("nan")


@dataclass
class EventComparison:
    """One measured event against the model driven by the event's own force.

    Attributes
    ----------
    measured : SegmentFeatures
        The measured event (with ``force_time_s``, ``force_n``).
    simulated : SegmentFeatures or None
        The model's features, labelled like the event; times (``start_s``,
        ``end_s``) are s from the start of the simulation, i.e. from
        ``measured.force_time_s[0]``. None when the model gave no steady
        stick-slip.
    recording : Recording or None
        The simulated recording (for the figures).
    discrepancy : Discrepancy or None
    failure : str
        Why there is no simulated steady stick-slip ("" otherwise).
    """

    measured: SegmentFeatures
    simulated: SegmentFeatures | None
    recording: Recording | None
    discrepancy: Discrepancy | None
    failure: str = ""

    @property
    def label(self) -> str:
        return self.measured.label

    @property
    def error(self) -> float:
        """E_i; :data:`FAILED_ERROR` when the model gave no steady stick-slip."""
        return FAILED_ERROR if self.discrepancy is None else self.discrepancy.error

    @property
    def simulation_start_s(self) -> float:
        """Time of the simulation's start in the measured recording, s."""
        return float(self.measured.force_time_s[0])

    def to_dict(self) -> dict:
        d, s = self.discrepancy, self.simulated
        return {
            "label": self.label,
            "event_id": self.measured.event_id,
            "error": self.error,
            "cycle_residual": None if d is None else d.cycle_residual,
            "worst": [] if d is None else d.worst[:3],
            "failing_part": None if d is None else d.failing_part,
            "where_it_fails": [] if d is None else d.where_it_fails(),
            "measured_frequency_hz": self.measured.frequency_hz,
            "simulated_frequency_hz": None if s is None else s.frequency_hz,
            "force_mean_n": mean_force_n(self.measured),
            "simulation_start_s": self.simulation_start_s,
            "failure": self.failure,
        }


@dataclass
class MeasuredForceComparison:
    """Every steady event against the model under its own measured force (module docstring).

    Attributes
    ----------
    events : list of EventComparison
        In the order of the measured events.
    error : float
        Overall E, the RMS of the per-event errors (:func:`combined_error`).
    pooled : Discrepancy
        Pooled measured events against the pooled simulated events (the
        events the model reproduced as stick-slip).
    measured_pooled : SegmentFeatures
        The pool of those measured events (``measured.overall`` when none failed).
    simulated : Features
        The simulated events (``events``) and their pool (``overall``).
    fs_hz : float
        Sample rate of the simulations, Hz.
    notes : list of str
        What was done, in words, for the report.
    """

    events: list[EventComparison]
    error: float
    pooled: Discrepancy
    measured_pooled: SegmentFeatures
    simulated: Features
    fs_hz: float
    notes: list[str]

    @property
    def per_event(self) -> dict[str, Discrepancy]:
        """Event label -> discrepancy, for the events the model reproduced as stick-slip."""
        return {e.label: e.discrepancy for e in self.events if e.discrepancy is not None}

    @property
    def failures(self) -> dict[str, str]:
        """Event label -> why the model gave no steady stick-slip under its force."""
        return {e.label: e.failure for e in self.events if e.discrepancy is None}


def compare_measured_force(
    measured: Features,
    params: ModelParams,
    effects: Sequence[Effect] = (),
    *,
    fs_hz: float | None = None,
) -> MeasuredForceComparison:
    """Simulate every steady event of ``measured`` under its own force and compare it.

    Parameters
    ----------
    measured : Features
        With a measured normal force per event (:attr:`Features.has_force`).
    params : ModelParams
    effects : sequence of Effect
    fs_hz : float, optional
        Sample rate of the simulations; default the measured one (as the
        steady ``compare`` simulates).

    Returns
    -------
    MeasuredForceComparison

    Raises
    ------
    GroanmeterError
        No measured force (the message says why, e.g. a pressure channel
        without a gain); no event gives steady stick-slip in the model.
    """
    if not measured.events or not measured.has_force:
        brake = measured.brake
        why = f" ({brake.unusable_reason})" if brake is not None and not brake.usable else ""
        raise GroanmeterError(f"{measured.source}: events carry no measured normal force{why}")
    fs = measured.sample_rate_hz if fs_hz is None else float(fs_hz)
    effects = list(effects)
    results: list[EventComparison] = []
    for event in measured.events:
        try:
            recording, seg = simulate_event(params, effects, event, fs_hz=fs)
        except GroanmeterError as exc:
            why = str(exc).removeprefix("<memory>: ")  # the simulated recording's label
            results.append(EventComparison(event, None, None, None, failure=why))
            continue
        seg = dataclasses.replace(seg, label=event.label, event_id=event.event_id)
        results.append(EventComparison(event, seg, recording, compare_features(event, seg)))
    done = [r for r in results if r.discrepancy is not None]
    if not done:
        why = "; ".join(f"{r.label}: {r.failure}" for r in results)
        raise GroanmeterError(
            f"{measured.source}: the model gives no steady stick-slip under any event's "
            f"measured force ({why})"
        )
    segments = [r.simulated for r in done]
    names = ", ".join(repr(e) for e in effects) or "no effects"
    simulated = Features(
        source=f"model ({names}; measured force)",
        channel="caliper",
        unit="g",
        sample_rate_hz=fs,
        events=segments,
        overall=pool(segments),
    )
    if len(done) == len(results):
        measured_pooled = measured.overall
    else:
        measured_pooled = pool([r.measured for r in done])
    pooled = compare_features(measured_pooled, simulated)
    error = combined_error([r.error for r in results])
    brake = measured.brake
    source = "the measured normal force" if brake is None else f"the {brake.describe()}"
    notes = [
        f"Forcing: measured. Each of the {len(results)} steady event(s) is simulated under "
        f"its own normal force from {source} (low-passed at {MODEL_FORCE_LOWPASS_HZ:g} Hz, "
        f"tabulated at {MODEL_FORCE_RATE_HZ:g} Hz from {FORCE_PRE_ROLL_S:g} s before the "
        f"event, from rest) at {fs:g} Hz with {names}, and compared with that event alone.",
    ]
    for r in results:
        if r.discrepancy is None:
            notes.append(
                f"{r.label}: the model gives no steady stick-slip under this event's force "
                f"({r.failure}); it counts E = {FAILED_ERROR:g} and is left out of the "
                "pooled features."
            )
    return MeasuredForceComparison(results, error, pooled, measured_pooled, simulated, fs, notes)
