"""``groanmeter fit``: calibrate model (and effect) parameters to a measurement."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.model_options import effect_options, params_options, spec_from_options
from groanmeter.cli.options import (
    echo_json,
    json_option,
    pressure_gain_option,
    progress_callback,
    simulation_jobs_option,
)

log = logging.getLogger(__name__)


def _free_callback(ctx, param, value):
    if value is None:
        return None
    names = [n.strip() for n in value.split(",") if n.strip()]
    if not names:
        raise click.BadParameter(f"{value!r} names no parameter, e.g. mu_k,kb,forcing_level")
    return names


@click.command("fit")
@click.argument("measured", type=click.Path(dir_okay=False))
@click.option(
    "--free",
    callback=_free_callback,
    metavar="A,B,...",
    help="Parameters to fit: model names (mu_k, kb, dt...), forcing_level, forcing_fall_s, "
    "effect parameters (stribeck.vs). Default: the calibrated set mu_k,kb,kt,dt,"
    "forcing_level (minus values given with --set or --params) + every effect parameter.",
)
@params_options
@effect_options
@click.option("--channel", default="caliper", show_default=True, help="Acceleration channel.")
@click.option(
    "--max-evaluations",
    "budget",
    type=click.IntRange(min=1),
    default=60,
    show_default=True,
    help="Simulations of the global search; the two refinement stages around its "
    "optimum add up to 50 each.",
)
@click.option(
    "--forcing",
    "forcing_mode",
    type=click.Choice(["auto", "steady", "measured"]),
    default="auto",
    show_default=True,
    help="steady: one steady release, its level fitted as forcing_level; measured: drive "
    "every event with the recording's force channel (or brake-pressure channel with "
    "--pressure-gain); auto: measured when the recording has a usable brake input.",
)
@simulation_jobs_option("the simulations of a scan or a Jacobian (the same fit with any number)")
@pressure_gain_option
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Fitted model file (TOML); `compare --params` and `simulate --params` run exactly "
    "this model, forcing and sample rate included.",
)
@json_option
def command(
    measured,
    free,
    channel,
    budget,
    forcing_mode,
    jobs,
    pressure_gain_n_per_bar,
    output,
    as_json,
    **opts,
):
    """Calibrate MEASURED: bounded search, progress on stderr, the fitted model as TOML.

    The pedal is not measured, so unless a force channel (or a brake-pressure
    channel with --pressure-gain) drives the model, the depth gamma of a
    steady release below the slip line (forcing_level) is fitted too. Start
    values: paper defaults < --params file < --set; values given there are
    known and not fitted (unless named in --free). The search starts from the
    calibration bank's entries nearest the measurement (built once per
    install).
    """
    from groanmeter.compare.entry import choose_mode
    from groanmeter.compare.features import extract_features
    from groanmeter.compare.fit import calibrate
    from groanmeter.compare.simulation import COMPARE_FS_HZ
    from groanmeter.executors import make_executor
    from groanmeter.io import open_recording
    from groanmeter.io.outputs import check_outputs
    from groanmeter.sim.fast import load_kernels

    check_outputs(
        [output], inputs=[measured, opts.get("params_file"), *(opts.get("effect_files") or ())]
    )
    spec, fixed = spec_from_options(opts, default_fs_hz=COMPARE_FS_HZ, forcing=False)
    with open_recording(measured) as recording:
        features = extract_features(
            recording, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
        )
    brake = features.brake
    # --forcing measured without a usable brake input is an error (compare's rule)
    mode = choose_mode(features, spec, None if forcing_mode == "auto" else forcing_mode)
    if brake is not None and not brake.usable and forcing_mode == "auto":
        log.warning("fit: %s; fitting a steady forcing level instead", brake.unusable_reason)
    if mode == "measured":
        log.info("fit: driving the model with the %s", brake.describe() if brake else "force")
    progress = progress_callback("fit")
    bank_progress = progress_callback("fit: building the calibration bank (once per install)")
    load_kernels()  # before forking: no worker compiles them again
    with make_executor(jobs) as executor:
        result = calibrate(
            features,
            spec,
            free=free,
            fixed=fixed,
            mode=mode,
            budget=budget,
            map_fn=executor.simulation_map(),
            progress=progress,
            bank_progress=None if bank_progress is None else lambda d, t: bank_progress(d, t),
        )
    comment = (
        f"groanmeter fit {measured}: error {result.error_before:.4g} -> {result.error:.4g} "
        f"({result.mode} mode)\nfree: {', '.join(result.free)}"
    )
    from groanmeter.io.atomic import atomic_path

    with atomic_path(output) as tmp:
        tmp.write_text(result.spec.to_toml(comment=comment))
    log.info("fit: wrote %s", output)
    if as_json:
        echo_json({**result.to_dict(), "output": output})
        return
    click.echo(
        f"error {result.error_before:.4g} -> {result.error:.4g} ({result.n_evaluations} "
        f"simulations, {result.wall_time_s:.1f} s, {result.mode} mode)"
    )
    for name, value in result.values.items():
        click.echo(f"  {name:<24} {value:.6g}")
    for e in result.comparison.events:
        text = f"E = {e.error:.4g}" if e.compared else f"not compared: {e.reason}"
        click.echo(f"  {e.label:<10} {text}")
    for line in result.discrepancy.where_it_fails():
        click.echo(f"  remaining: {line}")
    click.echo(f"wrote {output}")
    click.echo(f"next: groanmeter compare {measured} --params {output} -o fitted.html")
