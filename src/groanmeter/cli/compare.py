"""``groanmeter compare``: model vs measurement report, and where the model fails."""

from __future__ import annotations

import dataclasses
import logging
import math

import click

from groanmeter.cli.model_options import effect_options, params_options
from groanmeter.cli.options import echo_json, json_option, pressure_gain_option

log = logging.getLogger(__name__)


def brake_notes(measured, forcing: str = "recording") -> list[str]:
    """What compare says about the recording's brake input.

    ``forcing`` is how the model is driven: ``measured`` (each event by its own
    force: the forcing note says which channel, so no note here), ``steady``
    (a steady level although a force may be measured) or ``recording`` (the
    model is the SIMULATED recording). A usable force channel gets no note
    unless the forcing is steady; a brake input that gives no force (a
    pressure channel without a gain, a force channel in an unknown unit) says
    why, naming the channel and the unit.
    """
    brake = measured.brake
    if brake is None:
        return []
    if not brake.usable:
        tail = {
            "steady": "; the model is driven by a steady forcing level instead",
            "recording": " (not needed here: the model is the SIMULATED recording)",
        }.get(forcing, "")
        return [f"Brake input: {brake.unusable_reason}{tail}."]
    if forcing == "measured":
        return []
    if forcing == "steady":
        return [
            f"Brake input: normal force from the {brake.describe()}, not used "
            "(--forcing steady); --forcing measured drives each event with it."
        ]
    if brake.quantity == "force":
        return []
    return [
        f"Brake input: normal force from the {brake.describe()}; not used here, since the "
        "model is the SIMULATED recording (with a model instead, compare drives each event "
        "with it)."
    ]


def choose_forcing(measured, requested: str | None, path: str) -> str:
    """``measured`` or ``steady``: the requested forcing, by default measured when the
    recording has a usable brake input; click.BadParameter (one line, naming the file)
    for ``measured`` without one."""
    usable = measured.brake is not None and measured.brake.usable and measured.has_force
    if requested is None:
        return "measured" if usable else "steady"
    if requested == "measured" and not usable:
        brake = measured.brake
        why = f" ({brake.unusable_reason})" if brake is not None else ""
        raise click.BadParameter(
            f"measured: {path} has no usable brake input{why}; it needs a force channel "
            "(N, daN, kN, lbf) or a brake-pressure channel with --pressure-gain",
            param_hint="--forcing",
        )
    return requested


@click.command("compare")
@click.argument("measured", type=click.Path(dir_okay=False))
@click.argument("simulated", required=False, type=click.Path(dir_okay=False))
@params_options
@effect_options
@click.option("--channel", default="caliper", show_default=True, help="Acceleration channel.")
@click.option(
    "--event",
    "event_id",
    type=int,
    default=None,
    help="Compare only this measured event (id from `groanmeter detect`); default all.",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="HTML report; PNGs and report.json are written beside it.",
)
@click.option(
    "--forcing",
    "forcing_mode",
    type=click.Choice(["steady", "measured"]),
    default=None,
    help="How the model is driven. measured: every steady event under its own measured "
    "normal force (a force channel, or a brake-pressure channel with --pressure-gain), "
    "compared event by event; E is the RMS of the events' errors. steady: one steady "
    "level (the --params file's [forcing], else fitted first) against the pooled events. "
    "Default: measured when the recording has a usable brake input, else steady. "
    "Not with SIMULATED.",
)
@pressure_gain_option
@json_option
def command(
    measured,
    simulated,
    channel,
    event_id,
    forcing_mode,
    pressure_gain_n_per_bar,
    output,
    as_json,
    **opts,
):
    """Compare MEASURED with SIMULATED (a recording), or with a simulated model.

    Features of the steady part of each groan event are compared (cycle,
    frequency, spectra, stick/slip, Q1-Q4); the report shows both sides per
    event, the discrepancy of each feature, the overall error and where the
    model fails. Without SIMULATED the model (--params, --effect) is
    simulated. When MEASURED has a force channel (or a brake-pressure channel
    and --pressure-gain), each event is simulated under its own measured force
    and compared event by event (--forcing measured, the default then).
    Otherwise (--forcing steady) the model runs at one steady forcing level:
    the --params file's [forcing], else a level fitted first; the report
    states which.
    """
    from groanmeter.cli.fit import model_from_options
    from groanmeter.compare.discrepancy import compare_features
    from groanmeter.compare.features import extract_features
    from groanmeter.compare.fit import FAILED_ERROR, simulate_model
    from groanmeter.compare.measured_force import (
        ERROR_BASIS,
        ERROR_BASIS_TEXT,
        compare_measured_force,
    )
    from groanmeter.compare.report import comparison_figures, event_model_figures, write_report
    from groanmeter.io import open_recording

    model_given = (
        opts.get("params_file") or opts.get("effect_specs") or opts.get("param_sets")
    ) or any(v is not None for v in (opts.get("param_flags") or {}).values())
    if simulated and model_given:
        raise click.BadParameter(
            "give either SIMULATED or a model (--params/--set/--effect), not both",
            param_hint="SIMULATED",
        )
    if simulated and forcing_mode is not None:
        raise click.BadParameter(
            "drives a simulated model; SIMULATED is a recording with its own forcing",
            param_hint="--forcing",
        )
    notes: list[str] = []
    comparison = None
    with open_recording(measured) as meas_rec:
        meas = extract_features(
            meas_rec, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
        )
        forcing = "recording" if simulated else choose_forcing(meas, forcing_mode, measured)
        brake = meas.brake
        if brake is not None and not brake.usable:
            log.warning("compare: %s", brake.unusable_reason)
        notes += brake_notes(meas, forcing)
        if event_id is not None:
            chosen = meas.event(event_id)
            meas.events = [chosen]
            meas.overall = chosen
        if forcing == "measured":
            params, effects, file_forcing = model_from_options(opts)
            if file_forcing is not None:
                notes.append(
                    "The --params file's [forcing] is not used: the measured force drives "
                    "each event (--forcing steady uses it)."
                )
            comparison = compare_measured_force(meas, params, effects)
            notes += comparison.notes
            # the pooled features of the events the model reproduced (all, unless one failed)
            meas = dataclasses.replace(meas, overall=comparison.measured_pooled)
            sim, overall = comparison.simulated, comparison.pooled
            per_event = comparison.per_event
            error = comparison.error
            models = {
                e.label: (e.recording, e.simulated, e.simulation_start_s)
                for e in comparison.events
                if e.simulated is not None
            }
            figures = event_model_figures(meas_rec, meas, per_event, models)
        else:
            if simulated:
                sim_rec = open_recording(simulated)
                sim = extract_features(sim_rec, channel=channel)
            else:
                params, effects, file_forcing = model_from_options(opts)
                sim_rec, sim, model_notes = simulate_model(meas, params, effects, file_forcing)
                notes += model_notes
            try:
                overall = compare_features(meas, sim)
                per_event = {seg.label: compare_features(seg, sim) for seg in meas.events}
                figures = comparison_figures(meas_rec, sim_rec, meas, sim, per_event)
            finally:
                sim_rec.close()
            error = overall.error
    if comparison is not None:
        events = [e.to_dict() for e in comparison.events]
        per_event_error = {e.label: e.error for e in comparison.events}
    else:
        events = [_event_entry(seg, per_event[seg.label], sim.overall) for seg in meas.events]
        per_event_error = {k: d.error for k, d in per_event.items()}
    summary = {
        "forcing": forcing,
        "error": error,
        "error_basis": ERROR_BASIS if comparison is not None else "pooled",
        "pooled_error": overall.error,
        "events": events,
        "brake_input": None if meas.brake is None else meas.brake.to_dict(),
    }
    written = write_report(
        output,
        meas,
        sim,
        overall,
        figures,
        per_event=per_event,
        notes=notes,
        extra=summary,
        forcing=_forcing_words(forcing, meas),
        error=error if comparison is not None else None,
        error_basis=None
        if comparison is None
        else f"{ERROR_BASIS_TEXT}. Where it fails and the features table below compare the "
        "pooled events.",
        models=None if comparison is None else {k: v[1] for k, v in models.items()},
        failures=None if comparison is None else comparison.failures,
        failed_error=FAILED_ERROR,
    )
    log.info("compare: wrote %s", ", ".join(str(p) for p in written.values()))
    if as_json:
        echo_json(
            {
                "forcing": forcing,
                "error": error,
                "error_basis": summary["error_basis"],
                "pooled_error": overall.error,
                "cycle_residual": overall.cycle_residual,
                "worst": overall.worst,
                "failing_part": overall.failing_part,
                "where_it_fails": overall.where_it_fails(),
                "per_event": per_event_error,
                "events": events,
                "measured_frequency_hz": meas.overall.frequency_hz,
                "simulated_frequency_hz": sim.overall.frequency_hz,
                "brake_input": summary["brake_input"],
                "notes": notes,
                "report": str(written["html"]),
                "json": str(written["json"]),
                "figures": [str(p) for k, p in written.items() if k.startswith("png:")],
            }
        )
        return
    click.echo(f"forcing: {_forcing_words(forcing, meas)}")
    for note in notes:
        click.echo(note)
    if comparison is not None:
        click.echo(
            f"overall error E = {error:.4g} (RMS of {len(events)} events' E; pooled features "
            f"E = {overall.error:.4g}, cycle residual {100 * overall.cycle_residual:.1f} %; "
            f"measured {meas.overall.frequency_hz:.2f} Hz, model {sim.overall.frequency_hz:.2f} Hz)"
        )
    else:
        click.echo(
            f"overall error E = {overall.error:.4g} (cycle residual "
            f"{100 * overall.cycle_residual:.1f} %; measured {meas.overall.frequency_hz:.2f} Hz, "
            f"model {sim.overall.frequency_hz:.2f} Hz)"
        )
    for entry in events:
        if entry["failure"]:
            line = f"model gives no steady stick-slip ({entry['failure']})"
        else:
            worst = ", ".join(entry["worst"][:2])
            line = f"worst {worst}; failing {entry['failing_part']}"
        detail = ""
        if comparison is not None and entry["simulated_frequency_hz"] is not None:
            detail += f"  model {entry['simulated_frequency_hz']:.2f} Hz"
        if math.isfinite(entry["force_mean_n"]):
            detail += f"  Fn {entry['force_mean_n']:.0f} N"
        click.echo(f"  {entry['label']:<10} E = {entry['error']:.4g}{detail}  {line}")
    click.echo("where it fails" + (" (pooled events):" if comparison is not None else ":"))
    for line in overall.where_it_fails():
        click.echo(f"  {line}")
    click.echo(f"wrote {written['html']}")


def _forcing_words(forcing: str, measured) -> str:
    """The forcing in a few words, for the report's and the text output's first line."""
    if forcing == "measured":
        return f"measured (each event under its own force from the {measured.brake.describe()})"
    if forcing == "steady":
        return "steady (one steady level for every event)"
    return "recording (the model is the SIMULATED recording)"


def _event_entry(seg, discrepancy, model) -> dict:
    """The JSON entry of one event compared with one steady model."""
    from groanmeter.compare.measured_force import mean_force_n

    return {
        "label": seg.label,
        "event_id": seg.event_id,
        "error": discrepancy.error,
        "cycle_residual": discrepancy.cycle_residual,
        "worst": discrepancy.worst[:3],
        "failing_part": discrepancy.failing_part,
        "where_it_fails": discrepancy.where_it_fails(),
        "measured_frequency_hz": seg.frequency_hz,
        "simulated_frequency_hz": model.frequency_hz,
        "force_mean_n": mean_force_n(seg),
        "simulation_start_s": None,
        "failure": "",
    }
