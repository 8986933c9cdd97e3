"""The one entry point of a model-vs-measurement comparison: :func:`run`.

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

from groanmeter.compare.comparison import Comparison, comparison_of
from groanmeter.compare.discrepancy import compare_features
from groanmeter.compare.features import (
    MODEL_FORCE_LOWPASS_HZ,
    Features,
    extract_features,
)
from groanmeter.compare.fit import fit
from groanmeter.compare.simulation import (
    COMPARE_FS_HZ,
    FAILED_ERROR,
    MODEL_FORCE_RATE_HZ,
    Evaluation,
    EventResult,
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
    simulated = extract_features(simulated_recording, channel=channel, simulated=True)
    pooled = compare_features(measured, simulated)
    events = [
        EventResult(e, compare_features(e, simulated), simulated.overall) for e in measured.events
    ]
    evaluation = Evaluation(
        "recording", "record", pooled.error, pooled.residual_vector, pooled, simulated, events, []
    )
    comparison = comparison_of(measured, evaluation, _brake_notes(measured, "recording"))
    comparison.simulated_recording = simulated_recording
    return comparison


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
