"""``groanmeter compare``: model vs measurement report, and where the model fails."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.model_options import effect_options, params_options
from groanmeter.cli.options import echo_json, json_option, pressure_gain_option

log = logging.getLogger(__name__)


def brake_notes(measured) -> list[str]:
    """What compare says about a brake-pressure channel (a force channel gets no note).

    compare never drives the model with the measured force (it simulates a
    fitted steady level or the parameter file's forcing, or reads
    SIMULATED); ``fit`` and ``diagnose`` do, so the note says how they get it.
    """
    brake = measured.brake
    if brake is None or brake.quantity != "pressure":
        return []
    if not brake.usable:
        return [
            f"Brake input: {brake.missing_gain} in fit and diagnose (compare does not "
            "drive the model with the measured force)."
        ]
    return [
        f"Brake input: normal force from the {brake.describe()}; fit and diagnose drive "
        "the model with it, compare does not."
    ]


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
@pressure_gain_option
@json_option
def command(
    measured, simulated, channel, event_id, pressure_gain_n_per_bar, output, as_json, **opts
):
    """Compare MEASURED with SIMULATED (a recording), or with a simulated model.

    Features of the steady part of each groan event are compared (cycle,
    frequency, spectra, stick/slip, Q1-Q4); the report shows both sides per
    event, the discrepancy of each feature, the overall error and where the
    model fails. Without SIMULATED the model (--params, --effect) is
    simulated; unless its file has a [forcing], the forcing level is fitted
    first and stated in the report.
    """
    from groanmeter.cli.fit import model_from_options
    from groanmeter.compare.discrepancy import compare_features
    from groanmeter.compare.features import extract_features
    from groanmeter.compare.fit import simulate_model
    from groanmeter.compare.report import comparison_figures, write_report
    from groanmeter.io import open_recording

    model_given = (
        opts.get("params_file") or opts.get("effect_specs") or opts.get("param_sets")
    ) or any(v is not None for v in (opts.get("param_flags") or {}).values())
    if simulated and model_given:
        raise click.BadParameter(
            "give either SIMULATED or a model (--params/--set/--effect), not both",
            param_hint="SIMULATED",
        )
    notes: list[str] = []
    with open_recording(measured) as meas_rec:
        meas = extract_features(
            meas_rec, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
        )
        notes += brake_notes(meas)
        if event_id is not None:
            chosen = meas.event(event_id)
            meas.events = [chosen]
            meas.overall = chosen
        if simulated:
            sim_rec = open_recording(simulated)
            sim = extract_features(sim_rec, channel=channel)
        else:
            params, effects, forcing = model_from_options(opts)
            sim_rec, sim, model_notes = simulate_model(meas, params, effects, forcing)
            notes += model_notes
        try:
            overall = compare_features(meas, sim)
            per_event = {seg.label: compare_features(seg, sim) for seg in meas.events}
            figures = comparison_figures(meas_rec, sim_rec, meas, sim, per_event)
        finally:
            sim_rec.close()
    written = write_report(output, meas, sim, overall, figures, per_event=per_event, notes=notes)
    log.info("compare: wrote %s", ", ".join(str(p) for p in written.values()))
    if as_json:
        echo_json(
            {
                "error": overall.error,
                "cycle_residual": overall.cycle_residual,
                "worst": overall.worst,
                "failing_part": overall.failing_part,
                "where_it_fails": overall.where_it_fails(),
                "per_event": {k: d.error for k, d in per_event.items()},
                "measured_frequency_hz": meas.overall.frequency_hz,
                "simulated_frequency_hz": sim.overall.frequency_hz,
                "notes": notes,
                "report": str(written["html"]),
                "json": str(written["json"]),
                "figures": [str(p) for k, p in written.items() if k.startswith("png:")],
            }
        )
        return
    for note in notes:
        click.echo(note)
    click.echo(
        f"overall error E = {overall.error:.4g} (cycle residual "
        f"{100 * overall.cycle_residual:.1f} %; measured {meas.overall.frequency_hz:.2f} Hz, "
        f"model {sim.overall.frequency_hz:.2f} Hz)"
    )
    for label, d in per_event.items():
        click.echo(f"  {label:<10} E = {d.error:.4g}")
    click.echo("where it fails:")
    for line in overall.where_it_fails():
        click.echo(f"  {line}")
    click.echo(f"wrote {written['html']}")
