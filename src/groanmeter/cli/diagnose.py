"""``groanmeter diagnose``: name the physical effect the model is missing."""

from __future__ import annotations

import logging
import shlex

import click

from groanmeter.cli.model_options import params_options, spec_from_options
from groanmeter.cli.options import (
    HTML_NAME,
    echo_json,
    json_option,
    pressure_gain_option,
    progress_callback,
    simulation_jobs_option,
)

log = logging.getLogger(__name__)


@click.command("diagnose")
@click.argument("measured", type=click.Path(exists=True, dir_okay=False))
@params_options
@click.option(
    "--channel",
    default="caliper",
    show_default=True,
    help="Acceleration channel whose groan the model is fitted to.",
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
@simulation_jobs_option("the candidate fits, the baseline's scans and the bank")
@pressure_gain_option
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    help="Write the model the verdict stands for (the calibrated baseline plus the named "
    "effect, fitted) as a model file (TOML) for compare --params / simulate --params.",
)
@click.option(
    "--report",
    type=click.Path(dir_okay=False),
    callback=HTML_NAME,
    help="Write a self-contained HTML report (and REPORT.json beside it).",
)
@json_option
def command(
    measured,
    channel,
    effect_files,
    candidates,
    jobs,
    pressure_gain_n_per_bar,
    output,
    report,
    as_json,
    **opts,
):
    """Calibrate the baseline model to MEASURED, fit every candidate effect, and say
    which effect explains the discrepancy (or `none`, or `unexplained` with where the
    residual lives).

    \b
    1. Baseline: the paper's model with the parameters vehicles vary calibrated
       (mu_k, kb, kt, dt and the forcing level; a mis-set parameter is calibration,
       not a missing effect). Values you know, give with --set NAME=VALUE or
       --params FILE.toml: they are not calibrated.
    2. Candidates: every registered effect (built-ins, plug-ins, --effect-file),
       fitted with the same parameters plus its own, in --jobs processes; effects
       these channels cannot reveal are reported with the data that would.
    3. Verdict: the best candidate whose BIC score beats the baseline's by a
       strong margin and that removes a set share of its error; else `none` when
       the calibrated baseline is within the noise floor of recordings without a
       missing effect; else `unexplained`, with the residual's signature. A named
       effect joins the model and the rest are tried on top (up to three). The
       thresholds are in the text output and under "settings" in --json; how they
       were set: docs/design/diagnose.md.

    The calibration banks of the built-in effects ship with groanmeter; a user
    effect's bank is simulated on its first use and cached. The output ends with
    the command that reproduces the fitted model's error in `compare`.
    """
    from groanmeter.compare.diagnose import diagnose
    from groanmeter.compare.report import output_paths, write_diagnosis
    from groanmeter.compare.simulation import COMPARE_FS_HZ
    from groanmeter.errors import GroanmeterError
    from groanmeter.executors import make_executor
    from groanmeter.io import open_recording
    from groanmeter.sim.fast import load_kernels

    if output is not None and not output.lower().endswith(".toml"):
        raise click.BadParameter(
            f"{output!r}: -o writes the fitted model as TOML (for an HTML report: --report)",
            param_hint="-o",
        )
    from groanmeter.io.outputs import check_outputs

    reports = [] if report is None else list(output_paths(report).values())
    check_outputs([output, *reports], inputs=[measured, opts.get("params_file"), *effect_files])
    opts["effect_files"] = effect_files
    spec, fixed = spec_from_options(opts, default_fs_hz=COMPARE_FS_HZ, forcing=False)
    if spec.effects:
        raise GroanmeterError(
            "diagnose fits the baseline without effects: drop [effects] from --params"
        )
    progress = progress_callback("diagnose")
    say = (lambda line: None) if progress is None else progress.say
    load_kernels()  # before forking: no worker compiles them again
    with open_recording(measured) as recording, make_executor(jobs) as executor:
        result = diagnose(
            recording,
            spec,
            fixed=fixed,
            channel=channel,
            candidates=list(candidates) or None,
            map_fn=executor.simulation_map(),
            progress=say,
            pressure_gain_n_per_bar=pressure_gain_n_per_bar,
        )
    if report is not None:
        write_diagnosis(report, result)
        log.info("wrote %s", ", ".join(str(p) for p in output_paths(report).values()))
    next_command = None
    if output is not None:
        from groanmeter.io.atomic import atomic_path

        what = "the calibrated baseline" if result.named is None else f"+ {result.verdict}"
        comment = (
            f"groanmeter diagnose {measured}: verdict {result.verdict}; "
            f"E {result.fitted_error:.4g} ({what})"
        )
        with atomic_path(output) as tmp:
            tmp.write_text(result.fitted_spec.to_toml(comment=comment))
        parts = ["groanmeter", "compare", measured, "--params", output, "-o", "after.html"]
        next_command = " ".join(shlex.quote(p) for p in parts)
    if as_json:
        echo_json({**result.to_dict(), "output": output, "next_command": next_command})
        return
    _echo_text(result, output, next_command)


def _echo_text(result, output, next_command) -> None:
    """The text output: baseline, events left out, each round's candidates, the verdict
    with the path of the errors, the thresholds, the next command."""
    b = result.baseline
    click.echo(f"{result.source} ({result.channel})")
    fixed_text = f"; known: {', '.join(result.fixed)}" if result.fixed else ""
    click.echo(
        f"baseline: error {b.error_before:.3f} -> {b.error:.3f} "
        f"({', '.join(f'{k}={v:.4g}' for k, v in b.values.items())}{fixed_text})"
    )
    for a in result.measured.accounting:
        if not a.compared or a.reason:
            click.echo(
                f"  {a.label}: {'not compared' if not a.compared else 'not in E'}: {a.reason}"
            )
    for k, r in enumerate(result.rounds, start=1):
        effects = [e.name for e in r.baseline.spec.effects]
        on_top = (
            f" (baseline with {', '.join(effects)}: error {r.baseline.error:.3g})"
            if effects
            else ""
        )
        click.echo(f"round {k}{on_top}")
        if r.baseline_refit is not None:
            click.echo(f"  baseline {r.baseline_refit.note}")
        click.echo(f"  {'effect':<16}{'error':>8}{'score':>9}  tested")
        for c in r.candidates:
            error = "-" if c.error is None else f"{c.error:.3g}"
            score = "-" if c.score is None else f"{c.score:+.1f}"
            mark = "  <- explains" if c.explains else ""
            click.echo(f"  {c.effect:<16}{error:>8}{score:>9}  {c.tested}{mark}")
    for c in result.candidates:
        click.echo(f"- {c.effect}: {c.note}")
    click.echo(f"verdict: {result.verdict}   ({result.path})")
    click.echo(f"reason: {result.reason}")
    if result.residual_signature is not None:
        click.echo("residual signature:")
        for line in result.residual_signature.lines():
            click.echo(f"  {line}")
    s = result.settings
    click.echo(
        f"thresholds: noise floor {s.noise_floor:g}, score below -{s.score_margin:g} "
        f"(force timing -{s.timing_margin:g}), at least {100 * s.min_reduction:.0f} % of the "
        f"baseline error removed ({100 * s.floor_reduction:.0f} % of a baseline within the floor)"
    )
    click.echo(f"time: {result.wall_time_s:.1f} s")
    if next_command is not None:
        click.echo(f"wrote {output} (E = {result.fitted_error:.4g}); next:")
        click.echo(f"  {next_command}")
