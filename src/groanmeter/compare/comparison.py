"""A model compared with a measurement: the result of ``compare`` (and of a fit's optimum).

:class:`Comparison` holds what was compared, the overall error E with its
basis, and every event of the recording (:class:`EventComparison`): compared
with its own E, or left out with the reason (a creak, too few steady cycles,
on another orbit than the pooled events); :attr:`Comparison.covers` says which
events E covers. :func:`comparison_of` builds it from an evaluation
(:mod:`groanmeter.compare.simulation`); :func:`groanmeter.compare.entry.run`
is the entry point that simulates and evaluates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from groanmeter.compare.discrepancy import Discrepancy
from groanmeter.compare.features import Features, SegmentFeatures
from groanmeter.compare.simulation import FAILED_ERROR, Evaluation, ModelRun
from groanmeter.io.recording import Recording
from groanmeter.model.spec import ModelSpec


@dataclass
class EventComparison:
    """One event of the recording: compared (with its E) or left out (with the reason).

    Attributes
    ----------
    event_id : int or None
        The detection's event id (None: a window or the whole record).
    label : str
    kind : str
        ``"groan"`` or ``"creak"`` (detection), ``"window"``/``"record"``.
    start_s, end_s : float
        The event's span in the recording, s.
    compared : bool
    in_overall : bool
        The event is one of those the overall E covers.
    reason : str
        Why the event is not compared or not in the overall E ("" otherwise).
    error : float or None
        The event's E (measured mode: under its own force; steady: against the
        one steady model); None when not compared.
    discrepancy : Discrepancy or None
    measured, simulated : SegmentFeatures or None
    run : ModelRun or None
        Measured mode: this event's own simulation (for figures).
    """

    event_id: int | None
    label: str
    kind: str
    start_s: float
    end_s: float
    compared: bool
    in_overall: bool
    reason: str = ""
    error: float | None = None
    discrepancy: Discrepancy | None = field(default=None, repr=False)
    measured: SegmentFeatures | None = field(default=None, repr=False)
    simulated: SegmentFeatures | None = field(default=None, repr=False)
    run: ModelRun | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        d = self.discrepancy
        return {
            "event_id": self.event_id,
            "label": self.label,
            "kind": self.kind,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "compared": self.compared,
            "in_overall": self.in_overall,
            "reason": self.reason,
            "error": self.error,
            "cycle_residual": None if d is None else d.cycle_residual,
            "worst": [] if d is None else d.worst[:3],
            "failing_part": None if d is None else d.failing_part,
            "where_it_fails": [] if d is None else d.where_it_fails(),
            "measured_frequency_hz": None if self.measured is None else self.measured.frequency_hz,
            "simulated_frequency_hz": None
            if self.simulated is None
            else self.simulated.frequency_hz,
        }


@dataclass
class Comparison:
    """What :func:`run` found (module docstring); ``to_dict`` is ``compare --json``.

    Attributes
    ----------
    source, channel : str
    mode : {"steady", "measured", "forcing", "recording"}
    spec : ModelSpec or None
        The model as compared (steady: with the forcing used); None when the
        model side is a simulated recording.
    measured, simulated : Features
    pooled : Discrepancy
        The pooled measured events against the simulated features.
    error : float
        The overall E (:attr:`error_basis`).
    error_basis : {"pooled", "events_rms"}
    events : list of EventComparison
        Every event of the recording, in time order.
    window : str
        Which simulated window was compared (``settled``, ``aligned``,
        ``events``, ``record``).
    notes : list of str
        What was done, in words.
    simulated_recording : Recording or None
        The simulated recording (steady/forcing/recording modes), for figures.
    """

    source: str
    channel: str
    mode: str
    spec: ModelSpec | None
    measured: Features
    simulated: Features
    pooled: Discrepancy
    error: float
    error_basis: str
    events: list[EventComparison]
    window: str
    notes: list[str] = field(default_factory=list)
    simulated_recording: Recording | None = field(default=None, repr=False)

    @property
    def covers(self) -> list[int | None]:
        """Ids of the events the overall E covers."""
        return [e.event_id for e in self.events if e.in_overall]

    @property
    def error_text(self) -> str:
        """The overall E in words: its basis and the events it covers."""
        ids = ", ".join(str(i) for i in self.covers if i is not None)
        over = f"events {ids}" if ids else "the whole record"
        if self.error_basis == "events_rms":
            return f"RMS of the events' errors, each under its own measured force ({over})"
        return f"pooled steady features of {over} against the model's {self.window} window"

    def to_dict(self) -> dict:
        return {
            "source": self.source,
            "channel": self.channel,
            "mode": self.mode,
            "error": self.error,
            "error_basis": self.error_basis,
            "error_covers": self.covers,
            "error_text": self.error_text,
            "window": self.window,
            "pooled_error": self.pooled.error,
            "cycle_residual": self.pooled.cycle_residual,
            "worst": self.pooled.worst,
            "failing_part": self.pooled.failing_part,
            "where_it_fails": self.pooled.where_it_fails(),
            "measured_frequency_hz": self.measured.overall.frequency_hz,
            "simulated_frequency_hz": self.simulated.overall.frequency_hz,
            "events": [e.to_dict() for e in self.events],
            "model": None if self.spec is None else self.spec.describe(),
            "brake_input": None if self.measured.brake is None else self.measured.brake.to_dict(),
            "notes": list(self.notes),
        }


def comparison_of(
    measured: Features, evaluation: Evaluation, notes: list[str] | None = None
) -> Comparison:
    """The :class:`Comparison` of an evaluation (e.g. a fit's optimum): every event of
    the recording accounted for."""
    by_id = {r.measured.event_id: r for r in evaluation.events}
    pooled_ids = {s.event_id for s in measured.pooled_segments}
    events = []
    for entry in measured.accounting:
        r = by_id.get(entry.event_id) if entry.compared else None
        reason = entry.reason
        in_overall = entry.compared and entry.event_id in pooled_ids
        if evaluation.mode == "measured":
            in_overall = entry.compared
        if r is not None and r.discrepancy is None:
            reason = f"the model gives no steady stick-slip under this event's force ({r.failure})"
        events.append(
            EventComparison(
                event_id=entry.event_id,
                label=entry.label,
                kind=entry.kind,
                start_s=entry.start_s,
                end_s=entry.end_s,
                compared=r is not None,
                in_overall=in_overall,
                reason=reason,
                error=None
                if r is None
                else (r.error if r.discrepancy is not None else FAILED_ERROR),
                discrepancy=None if r is None else r.discrepancy,
                measured=None if r is None else r.measured,
                simulated=None if r is None else r.simulated,
                run=None if r is None else r.run,
            )
        )
    runs = evaluation.runs
    simulated_recording = (
        runs[0].recording if len(runs) == 1 and evaluation.mode != "measured" else None
    )
    return Comparison(
        source=measured.source,
        channel=measured.channel,
        mode=evaluation.mode,
        spec=evaluation.spec if runs else None,
        measured=measured,
        simulated=evaluation.simulated,
        pooled=evaluation.pooled,
        error=evaluation.error,
        error_basis="events_rms" if evaluation.mode == "measured" else "pooled",
        events=events,
        window=evaluation.window,
        notes=list(notes or []),
        simulated_recording=simulated_recording,
    )
