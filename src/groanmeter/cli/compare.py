"""``groanmeter compare``: model vs measurement report, and where the model fails."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.model_options import effect_options, params_options, spec_from_options
from groanmeter.cli.options import (
    HTML_NAME,
    echo_json,
    json_option,
    pressure_gain_option,
    progress_callback,
)

log = logging.getLogger(__name__)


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
    help="Compare only this event (its id in `groanmeter detect`); default all.",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    callback=HTML_NAME,
    help="HTML report; NAME.json (every number) and NAME_<figure>.png are written beside it.",
)
@click.option(
    "--forcing",
    "mode",
    type=click.Choice(["steady", "measured"]),
    default=None,
    help="How the model is driven. measured: every steady event under its own measured "
    "normal force (a force channel, or a brake-pressure channel with --pressure-gain), "
    "compared event by event; E is the RMS of the events' errors. steady: one steady "
    "release against the pooled events (the --params file's [forcing], else a level "
    "fitted first). Default: the --params file's forcing when it has one, else measured "
    "when the recording has a usable brake input, else steady. Not with SIMULATED.",
)
@pressure_gain_option
@json_option
def command(
    measured, simulated, channel, event_id, mode, pressure_gain_n_per_bar, output, as_json, **opts
):
    """Compare MEASURED with SIMULATED (a recording), or with a simulated model.

    The features of the steady part of every groan event are compared (the
    phase-averaged cycle, frequency, breakaway share, spectra, stick/slip;
    not the amplitude, which an uncalibrated sensor changes). The report lists
    every event with its own E, or why it is left out, and says which events
    the overall E covers; "where it fails" names the features, the phase of
    the cycle and the bands that hold the error. Without SIMULATED the model
    (--params, --set, --effect) is simulated; a file written by `fit -o` or
    `diagnose -o` runs exactly the fitted model, forcing included, and
    reproduces its E.
    """
    from groanmeter import compare
    from groanmeter.compare.report import output_paths, write_comparison
    from groanmeter.compare.simulation import COMPARE_FS_HZ
    from groanmeter.io import open_recording

    model_given = any(opts.get(k) for k in ("params_file", "effect_specs", "param_sets"))
    model_given = model_given or bool(opts.get("param_flags"))
    if simulated and model_given:
        raise click.BadParameter(
            "give either SIMULATED or a model (--params/--set/--effect), not both",
            param_hint="SIMULATED",
        )
    if simulated and mode is not None:
        raise click.BadParameter(
            "drives a simulated model; SIMULATED is a recording with its own forcing",
            param_hint="--forcing",
        )
    from groanmeter.io.outputs import check_outputs

    inputs = [measured, simulated, opts.get("params_file"), *(opts.get("effect_files") or ())]
    check_outputs(list(output_paths(output).values()), inputs=inputs)
    spec, _ = spec_from_options(opts, default_fs_hz=COMPARE_FS_HZ, forcing=False)
    with open_recording(measured) as recording:
        if simulated:
            with open_recording(simulated) as model:
                result = compare.run_recordings(
                    recording,
                    model,
                    channel=channel,
                    event_id=event_id,
                    pressure_gain_n_per_bar=pressure_gain_n_per_bar,
                )
                written = write_comparison(output, result, recording)
        else:
            result = compare.run(
                recording,
                spec,
                mode=mode,
                channel=channel,
                event_id=event_id,
                pressure_gain_n_per_bar=pressure_gain_n_per_bar,
                progress=progress_callback("compare: fitting the forcing level"),
                keep_recordings=True,
            )
            written = write_comparison(output, result, recording)
    log.info("compare: wrote %s", ", ".join(str(p) for p in written.values()))
    if as_json:
        payload = result.to_dict()
        payload["report"] = str(written["html"])
        payload["json"] = str(written["json"])
        payload["figures"] = [str(p) for k, p in written.items() if k.startswith("png:")]
        echo_json(payload)
        return
    for note in result.notes:
        click.echo(note)
    click.echo(
        f"overall error E = {result.error:.4g} ({result.error_text}; measured "
        f"{result.measured.overall.frequency_hz:.2f} Hz, model "
        f"{result.simulated.overall.frequency_hz:.2f} Hz)"
    )
    for e in result.events:
        if e.compared:
            worst = ", ".join(e.discrepancy.worst[:2]) if e.discrepancy is not None else "-"
            detail = f"E = {e.error:.4g}  worst {worst}"
            if e.reason:
                detail += f"  ({e.reason})"
        else:
            detail = f"not compared: {e.reason}"
        click.echo(f"  {e.label:<10} {e.start_s:7.2f}-{e.end_s:6.2f} s  {detail}")
    click.echo("where it fails (pooled events):")
    for line in result.pooled.where_it_fails():
        click.echo(f"  {line}")
    click.echo(f"wrote {written['html']}")
