"""``groanmeter diagnose``: name the physical effect the model is missing."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.options import echo_json, json_option, pressure_gain_option

log = logging.getLogger(__name__)


@click.command("diagnose")
@click.argument("measured", type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--channel",
    default="caliper",
    show_default=True,
    help="Acceleration channel (g) whose groan the model is fitted to.",
)
@click.option(
    "--effect-file",
    "effect_files",
    multiple=True,
    type=click.Path(exists=True, dir_okay=False),
    help="Python file with Effect subclasses to test as candidates too (repeatable).",
)
@click.option(
    "--candidate",
    "candidates",
    multiple=True,
    metavar="NAME",
    help="Test only this effect (repeatable; default every registered effect).",
)
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Worker processes for the candidate fits.",
)
@click.option(
    "--max-evaluations",
    type=click.IntRange(min=4),
    default=None,
    help="Simulations of the baseline fit's global search (default "
    "groanmeter.compare.diagnose.MAX_EVALUATIONS); its refinement stages add their own.",
)
@pressure_gain_option
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    help="Write a self-contained HTML report here.",
)
@json_option
def command(
    measured,
    channel,
    effect_files,
    candidates,
    jobs,
    max_evaluations,
    pressure_gain_n_per_bar,
    output,
    as_json,
):
    """Fit the baseline model to MEASURED, then every candidate effect, and say which
    effect explains the discrepancy (or `none`, or `unexplained` with the residual).

    \b
    1. Baseline: the paper's model with mu_k, kb and the forcing level calibrated
       (a mis-set parameter is calibration, not a missing effect).
    2. Candidates: every registered effect (built-ins, plug-ins, --effect-file),
       fitted with the same parameters plus its own, in --jobs processes; effects
       these channels cannot reveal are reported with the data that would.
    3. Verdict: `none` when the baseline error is within the noise floor of
       recordings without a missing effect; else the best candidate whose BIC
       score beats the baseline's by a strong margin and that removes a set share
       of its error; else `unexplained`, with where the residual lives. The
       thresholds are in the text output and under "settings" in --json; how
       they were set: docs/guide/synth-diagnose.md.

    A 15 s recording with 4 events takes under a minute on 2 cores.
    """
    from groanmeter.compare.diagnose import MAX_EVALUATIONS, diagnose
    from groanmeter.compare.features import brake_input
    from groanmeter.io import open_recording

    if output is not None and not output.lower().endswith((".html", ".htm")):
        raise click.BadParameter(f"{output!r} must end in .html", param_hint="-o")
    with open_recording(measured) as recording:
        brake = brake_input(recording, pressure_gain_n_per_bar=pressure_gain_n_per_bar)
        if brake is not None and not brake.usable:
            log.warning("diagnose: %s", brake.unusable_reason)
        result = diagnose(
            recording,
            channel=channel,
            effect_files=effect_files,
            jobs=jobs,
            candidates=list(candidates) or None,
            max_evaluations=max_evaluations or MAX_EVALUATIONS,
            progress=lambda line: log.info("%s", line),
            pressure_gain_n_per_bar=pressure_gain_n_per_bar,
        )
    if output is not None:
        from groanmeter.compare.diagnose import write_report

        write_report(output, result)
        log.info("wrote %s", output)
    if as_json:
        echo_json(result.to_dict())
        return
    b = result.baseline
    click.echo(f"{result.source} ({result.channel})")
    click.echo(
        f"baseline: error {b.error_before:.3f} -> {b.error_after:.3f} "
        f"({', '.join(f'{k}={v:.4g}' for k, v in b.values.items())})"
    )
    if result.refit_note:
        click.echo(f"  {result.refit_note}")
    click.echo(f"{'effect':<16}{'error':>8}{'score':>9}  tested")
    for c in result.candidates:
        error = "-" if c.error is None else f"{c.error:.3g}"
        score = "-" if c.score is None else f"{c.score:+.1f}"
        mark = "  <- explains" if c.explains else ""
        click.echo(f"{c.effect:<16}{error:>8}{score:>9}  {c.tested}{mark}")
    for c in result.candidates:
        click.echo(f"- {c.effect}: {c.note}")
    click.echo(f"verdict: {result.verdict}")
    click.echo(f"reason: {result.reason}")
    t = result.settings
    click.echo(
        f"thresholds: noise floor {t['noise_floor']:g}, score below -{t['score_margin']:g}, "
        f"at least {100 * t['min_reduction']:.0f} % of the baseline error removed"
    )
