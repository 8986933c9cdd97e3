"""``groanmeter fit``: calibrate model (and effect) parameters to a measurement."""

from __future__ import annotations

import logging
import sys

import click

from groanmeter.cli.model_options import (
    effect_options,
    effects_from_options,
    params_from_options,
    params_options,
)
from groanmeter.cli.options import (
    echo_json,
    json_option,
    pressure_gain_option,
    progress_enabled,
)

log = logging.getLogger(__name__)


def model_from_options(opts: dict) -> tuple:
    """Parameters, effects and the file's forcing from the shared CLI model options.

    ``opts`` are the keyword arguments of ``groanmeter.cli.model_options``'s
    ``params_options`` and ``effect_options``; the defaults are the paper's
    with dt = 200 (Case II); a ``[forcing]`` table of the ``--params`` file
    is read by :func:`forcing_from_table`. An effect both in the file and in
    ``--effect`` keeps the ``--effect`` values.
    """
    from groanmeter.compare.fit import forcing_from_table

    params, tables = params_from_options(opts, default_dt=200.0)
    effects = {}
    for effect in effects_from_options(opts, tables):
        effects[effect.name] = effect
    forcing = None
    if "forcing" in tables:
        forcing = forcing_from_table(tables["forcing"], params, str(opts.get("params_file")))
    return params, list(effects.values()), forcing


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
    help="Parameters to fit: model names (mu_k, kb...), forcing_level, effect "
    "parameters (stribeck.vs). Default: mu_k,kb,forcing_level + every effect parameter.",
)
@params_options
@effect_options
@click.option("--channel", default="caliper", show_default=True, help="Acceleration channel.")
@click.option(
    "--max-evaluations",
    type=click.IntRange(min=1),
    default=None,
    help="Cap on the simulations of the global search (default 60); the two refinement "
    "stages around its optimum add up to 50 each.",
)
@click.option(
    "--forcing",
    "forcing_mode",
    type=click.Choice(["auto", "steady", "measured"]),
    default="auto",
    show_default=True,
    help="steady: Case II-like level fitted as forcing_level; measured: drive the model "
    "with the recording's force channel (or brake-pressure channel with --pressure-gain) "
    "event by event; auto: measured when present.",
)
@pressure_gain_option
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Fitted parameter TOML (reusable by compare --params / simulate --params).",
)
@json_option
def command(
    measured,
    free,
    channel,
    max_evaluations,
    forcing_mode,
    pressure_gain_n_per_bar,
    output,
    as_json,
    **opts,
):
    """Bounded calibration of MEASURED: error per iteration on stderr, TOML out.

    The brake input is not measured, so unless a force channel (or a
    brake-pressure channel with --pressure-gain) drives the model, the level
    gamma of a steady Case II-like forcing (N below the slip line) is fitted
    too. Start values: paper defaults with dt = 200 (Case II) < --params file
    ([model], [effects.NAME], [forcing] gamma) < --set / flags; --effect adds
    effects (an effect named twice keeps the --effect values).
    """
    from groanmeter.compare.features import extract_features
    from groanmeter.compare.fit import (
        DEFAULT_MAX_EVALUATIONS,
        REFINE_EVALUATIONS,
        REFINE_WIDTHS,
        default_free,
        fit_model,
        write_fitted,
    )
    from groanmeter.io import open_recording

    params, effects, forcing = model_from_options(opts)
    with open_recording(measured) as recording:
        features = extract_features(
            recording, channel=channel, pressure_gain_n_per_bar=pressure_gain_n_per_bar
        )
    brake = features.brake
    if brake is not None and not brake.usable and forcing_mode == "auto":
        log.warning("fit: %s; fitting a steady forcing level instead", brake.missing_gain)
    elif brake is not None and features.has_force and forcing_mode != "steady":
        log.info("fit: driving the model with the %s", brake.describe())
    level = getattr(forcing, "gamma", None)
    budget = max_evaluations or DEFAULT_MAX_EVALUATIONS
    use_force = {"auto": None, "steady": False, "measured": True}[forcing_mode]
    if use_force is False and free is None:
        free = default_free(effects, has_force=False)
    kwargs = {"forcing_level": level} if level is not None else {}
    if progress_enabled():
        total = budget + len(REFINE_WIDTHS) * REFINE_EVALUATIONS  # global search + refinement
        with click.progressbar(length=total, label="fit", file=sys.stderr) as bar:

            def progress(done, total, best):
                bar.length = max(bar.length, total)  # a guided pass raises the cap
                bar.label = f"fit (error {best:.4f})"
                bar.update(1)

            result = fit_model(
                features,
                params=params,
                effects=effects,
                free=free,
                max_evaluations=budget,
                use_measured_force=use_force,
                guided=True,
                progress=progress,
                **kwargs,
            )
    else:
        result = fit_model(
            features,
            params=params,
            effects=effects,
            free=free,
            max_evaluations=budget,
            use_measured_force=use_force,
            guided=True,
            **kwargs,
        )
    comment = (
        f"groanmeter fit {measured}: error {result.error_before:.4g} -> {result.error_after:.4g}\n"
        f"free: {', '.join(result.free)}"
    )
    write_fitted(output, result, comment=comment)
    log.info("fit: wrote %s", output)
    if as_json:
        echo_json(
            {
                "error_before": result.error_before,
                "error_after": result.error_after,
                "params": result.params.to_dict(),
                "effects": {e.name: dict(e.values) for e in result.effects},
                "forcing": None if result.forcing is None else result.forcing.describe(),
                "forcing_level": result.forcing_level,
                "free": result.values,
                "history": result.history,
                "n_evaluations": result.n_evaluations,
                "wall_time_s": result.wall_time_s,
                "where_it_fails": result.discrepancy.where_it_fails(),
                "output": output,
            }
        )
        return
    click.echo(
        f"error {result.error_before:.4g} -> {result.error_after:.4g} "
        f"({result.n_evaluations} simulations, {result.wall_time_s:.1f} s)"
    )
    for name, value in result.values.items():
        click.echo(f"  {name:<24} {value:.6g}")
    for line in result.discrepancy.where_it_fails():
        click.echo(f"  remaining: {line}")
    click.echo(f"wrote {output}")
