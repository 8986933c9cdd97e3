"""The model compared with a measurement: one entry point, :func:`run`, and its result.

A notebook gets what ``groanmeter compare`` prints from three lines::

    from groanmeter import compare, io, model
    with io.open_recording("rec.wav") as rec:
        comparison = compare.run(rec, model.ModelSpec.from_toml("fitted.toml"))
    print(comparison.error, [e.error for e in comparison.events])

How the model is driven (``mode``):

- ``"measured"``: each steady event under its own measured normal force (a
  force channel, or a brake-pressure channel with a pressure-to-force gain),
  compared event by event; E is the RMS of the events' errors. The default
  when the recording has a usable brake input and the spec no forcing.
- ``"steady"``: one steady release against the pooled events. The spec's
  own steady forcing (a ``[forcing]`` table of kind ``case_II``, as ``fit -o``
  writes), else a forcing level fitted first (the pedal is not measured).
- ``"forcing"``: the spec's own non-steady forcing (Case I, constant, a
  table), simulated to its end and its groan events detected.

Every event of the recording is accounted for (:attr:`Comparison.events`):
compared with its own E, or left out with the reason (a creak, too few
steady cycles, on another orbit than the pooled events), and the overall E
says which events it covers (:attr:`Comparison.covers`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from groanmeter.compare.discrepancy import Discrepancy, compare_features
from groanmeter.compare.features import (
    MODEL_FORCE_LOWPASS_HZ,
    Features,
    SegmentFeatures,
    extract_features,
)
from groanmeter.compare.simulation import (
    COMPARE_FS_HZ,
    FAILED_ERROR,
    MODEL_FORCE_RATE_HZ,
    Evaluation,
    ModelRun,
    compare_run,
    evaluate_measured,
    is_steady,
    onset_window,
    run_spec,
)
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording
from groanmeter.model.spec import ModelSpec

#: Simulations of the forcing-level fit that precedes a steady comparison without a forcing.
LEVEL_FIT_BUDGET = 20
#: Modes a comparison can run in.
MODES = ("steady", "measured", "forcing")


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


def choose_mode(measured: Features, spec: ModelSpec, requested: str | None) -> str:
    """The comparison mode (module docstring): the requested one, checked, or the default."""
    usable = measured.brake is not None and measured.brake.usable and measured.has_force
    if requested is None:
        if spec.forcing is not None:
            return "steady" if is_steady(spec) else "forcing"
        return "measured" if usable else "steady"
    if requested not in MODES:
        raise GroanmeterError(f"comparison mode {requested!r}: choose from {', '.join(MODES)}")
    if requested == "measured" and not usable:
        brake = measured.brake
        why = f" ({brake.unusable_reason})" if brake is not None and not brake.usable else ""
        raise GroanmeterError(
            f"{measured.source}: no usable brake input{why}; the measured mode needs a force "
            "channel (N, daN, kN, lbf) or a brake-pressure channel with a pressure-to-force gain"
        )
    if requested == "forcing" and (spec.forcing is None or is_steady(spec)):
        raise GroanmeterError(
            "the forcing mode needs a spec with a Case I, constant or tabulated forcing"
        )
    return requested


def run(
    recording: Recording,
    spec: ModelSpec | None = None,
    *,
    mode: str | None = None,
    channel: str = "caliper",
    event_id: int | None = None,
    pressure_gain_n_per_bar: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    keep_recordings: bool = False,
) -> Comparison:
    """Compare ``spec`` (default: the paper's model) with ``recording`` (module docstring).

    Parameters
    ----------
    recording : Recording
        The measurement (caliper acceleration; optionally a force or
        brake-pressure channel).
    spec : ModelSpec, optional
    mode : {"steady", "measured", "forcing"}, optional
        Default :func:`choose_mode`.
    channel : str
        The acceleration channel compared.
    event_id : int, optional
        Compare only this event (the detection's id).
    pressure_gain_n_per_bar : float, optional
        Normal force per bar of a brake-pressure channel.
    progress : callable(n_done, n_max, best_error), optional
        The forcing-level fit's progress, when one runs.
    keep_recordings : bool
        Keep the simulated recordings (for figures).

    Raises
    ------
    GroanmeterError
        No groan in the recording; the model gives no steady stick-slip.
    """
    spec = ModelSpec(fs_hz=COMPARE_FS_HZ) if spec is None else spec
    measured = extract_features(
        recording, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
    )
    if event_id is not None:
        measured = measured.only(event_id)
    mode = choose_mode(measured, spec, mode)
    notes = _brake_notes(measured, mode)
    if mode == "measured":
        evaluation = evaluate_measured(measured, spec, keep_recording=keep_recordings)
        notes.append(
            f"Each of the {len(measured.events)} steady event(s) is simulated under its own "
            f"normal force (low-passed at {MODEL_FORCE_LOWPASS_HZ:g} Hz, tabulated at "
            f"{MODEL_FORCE_RATE_HZ:g} Hz, from rest) at {spec.fs_hz:g} Hz and compared with "
            "that event alone."
        )
        for r in evaluation.events:
            if r.discrepancy is None:
                notes.append(
                    f"{r.measured.label}: the model gives no steady stick-slip under its force "
                    f"({r.failure}); it counts E = {FAILED_ERROR:g}."
                )
    elif mode == "steady" and spec.forcing is None:
        from groanmeter.compare.fit import fit

        fitted = fit(
            measured,
            spec,
            free=["forcing_level"],
            budget=LEVEL_FIT_BUDGET,
            refine=(),
            progress=progress,
        )
        evaluation = fitted.evaluation
        gamma = fitted.spec.forcing.values["gamma"]
        notes.append(
            f"Forcing level fitted first (the pedal is not measured): Fn settles gamma = "
            f"{gamma:.1f} N below the slip line {spec.params.slip_line_force_n:.1f} N (error "
            f"{fitted.error_before:.3g} -> {fitted.error:.3g} in {fitted.n_evaluations} "
            "simulations)."
        )
        if keep_recordings:
            evaluation = compare_run(
                measured,
                run_spec(fitted.spec, aligned_window=onset_window(measured), keep_recording=True),
            )
    else:
        evaluation = compare_run(
            measured,
            run_spec(spec, aligned_window=onset_window(measured), keep_recording=keep_recordings),
        )
        notes.append(f"Forcing from the model: {spec.forcing.describe()}.")
    if evaluation.window == "aligned":
        notes.append(
            "Compared at the measured events' time after their groan onsets (the release "
            "transient), which fits better than the settled orbit."
        )
    return comparison_of(measured, evaluation, notes)


def run_recordings(
    measured_recording: Recording,
    simulated_recording: Recording,
    *,
    channel: str = "caliper",
    event_id: int | None = None,
    pressure_gain_n_per_bar: float | None = None,
) -> Comparison:
    """Compare two recordings (the model side already simulated): pooled features;
    the notes say what the measured recording's brake input is (it is not used)."""
    measured = extract_features(
        measured_recording, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
    )
    if event_id is not None:
        measured = measured.only(event_id)
    simulated = extract_features(simulated_recording, channel=channel)
    pooled = compare_features(measured, simulated)
    from groanmeter.compare.simulation import EventResult

    events = [
        EventResult(e, compare_features(e, simulated), simulated.overall) for e in measured.events
    ]
    evaluation = Evaluation(
        "recording", "record", pooled.error, pooled.residual_vector, pooled, simulated, events, []
    )
    comparison = comparison_of(measured, evaluation, _brake_notes(measured, "recording"))
    comparison.simulated_recording = simulated_recording
    return comparison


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


def _brake_notes(measured: Features, mode: str) -> list[str]:
    """What the comparison says about the recording's brake input."""
    brake = measured.brake
    if brake is None:
        return []
    if not brake.usable:
        used = {
            "steady": "the model is driven by a steady level",
            "forcing": "the model runs its own forcing",
            "recording": "the model side is the simulated recording",
        }[mode]
        return [f"Brake input: {brake.unusable_reason}; {used}."]
    if mode == "measured":
        return []
    return [
        f"Brake input: normal force from the {brake.describe()}, not used here ({mode} "
        "mode); the measured mode drives each event with it."
    ]
