"""``groanmeter batch``: detect, metrics and spectrum over a whole test campaign.

Exit status, a sum of bits so a gate violation shows even when a file failed:
0 every recording analysed and no ``--fail-if`` tripped; +1
(:data:`EXIT_FAILED`) a recording failed or was not run (``--fail-fast``);
+4 (:data:`EXIT_GATE`) a ``--fail-if`` condition was true for some event of
the recordings analysed; so 5 is both. 1 alone is also any error that
stopped the command (one ``Error:`` line), 2 bad usage (click), 143 SIGTERM.
"""

from __future__ import annotations

import logging
import sys
import tomllib
from pathlib import Path

import click

from groanmeter.cli.options import band_option, echo_json, json_option, parse_band, progress_enabled
from groanmeter.errors import GroanmeterError

log = logging.getLogger("groanmeter.batch")


#: Exit status bit: a recording failed, or was not run (the run stopped at one, --fail-fast).
EXIT_FAILED = 1
#: Exit status bit: a --fail-if condition was true for an event (4, clear of click's 2).
EXIT_GATE = 4

_CONFIG_BATCH_KEYS = {
    "jobs",
    "scheduler",
    "band",
    "detect_band",
    "channels",
    "cutoff_fraction",
    "spectrum_max_hz",
    "output",
    "summary",
    "keep_going",
}


def _band(value: object, name: str) -> tuple[float, float] | None:
    if value is None or isinstance(value, list | tuple):
        return None if value is None else tuple(float(v) for v in value)
    try:
        return parse_band(str(value))
    except click.BadParameter as exc:
        raise GroanmeterError(f"config {name}: {exc.message}") from None


def _fail_if_callback(ctx, param, value):
    from groanmeter.batch.gate import Condition

    for text in value:
        try:
            Condition.parse(text)
        except GroanmeterError as exc:
            raise click.BadParameter(str(exc)) from None
    return value


def _gate(config_fail_if, fail_if, config_path, channels):
    """The Gate of the config's and the command line's conditions, their names checked
    against what the default analysis writes (and --channel) before anything runs."""
    from groanmeter.batch.gate import Gate, default_analysis_names

    known = default_analysis_names()
    try:
        Gate(config_fail_if).check_names(known, channels)
    except GroanmeterError as exc:
        raise GroanmeterError(f"{config_path}: [gate] fail_if: {exc}") from None
    try:
        Gate(fail_if).check_names(known, channels)
    except GroanmeterError as exc:
        raise click.BadParameter(str(exc), param_hint="--fail-if") from None
    return Gate([*config_fail_if, *fail_if])


def check_bands(recordings, settings) -> None:
    """Refuse a band that no filter can apply at a recording's sample rate before the run
    (e.g. --band 0-30000 on 8 kHz files), naming the first such recording."""
    from groanmeter.analysis.filters import check_band
    from groanmeter.io import open_recording

    bands = {"band": settings.band_hz, "detect_band": settings.detect_band_hz}
    bands = {name: band for name, band in bands.items() if band is not None}
    if not bands:
        return
    seen: set[float] = set()
    for path in recordings:
        try:
            with open_recording(path) as rec:
                rate = rec.sample_rate_hz
        except GroanmeterError:
            continue  # a bad file fails in the run, with its own error
        if rate in seen:
            continue
        seen.add(rate)
        for name, band in bands.items():
            try:
                check_band(rate, band)
            except GroanmeterError as exc:
                raise GroanmeterError(f"{path}: {name}: {exc}") from None


def load_config(path: Path) -> dict:
    """The ``[batch]`` and ``[gate]`` tables of a TOML config, checked for unknown keys."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise GroanmeterError(f"{path}: unreadable config ({exc})") from None
    unknown_tables = sorted(set(data) - {"batch", "gate"})
    if unknown_tables:
        raise GroanmeterError(f"{path}: unknown table(s) {unknown_tables}; known: batch, gate")
    batch = data.get("batch", {})
    unknown = sorted(set(batch) - _CONFIG_BATCH_KEYS)
    if unknown:
        raise GroanmeterError(
            f"{path}: unknown [batch] key(s) {unknown}; known: {sorted(_CONFIG_BATCH_KEYS)}"
        )
    gate = data.get("gate", {})
    if set(gate) - {"fail_if"}:
        raise GroanmeterError(f"{path}: [gate] takes only fail_if (a list of expressions)")
    fail_if = gate.get("fail_if", [])
    if isinstance(fail_if, str):
        fail_if = [fail_if]
    return {"batch": batch, "fail_if": list(fail_if)}


@click.command("batch")
@click.argument("paths", nargs=-1, required=True)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Campaign results store (HDF5). Default campaign.h5.",
)
@click.option(
    "--jobs",
    "-j",
    type=click.IntRange(min=1),
    default=None,
    help="Local worker processes. Default: one per CPU; 1 runs in this process.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    default=None,
    help="Run on an existing Dask cluster, e.g. tcp://host:8786 (groanmeter[dask]).",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="TOML file with [batch] settings and [gate] fail_if.",
)
@band_option
@click.option(
    "--channel",
    "channels",
    multiple=True,
    metavar="NAME",
    help="Channel to analyse; repeat for several. Default: accelerations and sound pressures.",
)
@click.option(
    "--fail-if",
    "fail_if",
    multiple=True,
    callback=_fail_if_callback,
    metavar="EXPR",
    help="Gate: exit status bit 4 when EXPR is true for any event, e.g. "
    "'caliper.sqrt_Q4 > 0.3' (CHANNEL.NAME reads that channel, so g and Pa are not held "
    "to one limit; a plain name reads every channel); repeatable.",
)
@click.option(
    "--keep-going/--fail-fast",
    default=None,
    help="Analyse every recording despite failures (default), or stop at the first.",
)
@click.option(
    "--summary",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Per-recording summary file, .csv or .json.",
)
@json_option
def command(
    paths,
    output,
    jobs,
    scheduler,
    config_path,
    band,
    channels,
    fail_if,
    keep_going,
    summary,
    as_json,
):
    """Analyse every recording under PATH... (files, folders, globs) into one store.

    Each recording is detected, rated (Q1-Q4) and its event spectra searched
    for the stick-slip fundamental; results go to one HDF5 store with a group
    per recording. A rerun skips recordings already analysed with the same
    settings (same file bytes and sidecar), also after a killed run. Bad
    files are listed with their error and the others still analysed.

    \b
    Exit status, a sum of bits:
      0  every recording analysed, no --fail-if tripped
      1  a recording failed or was not run (also: an error stopped the command)
      4  a --fail-if condition was true for an event (5 = both 1 and 4)
      2  bad usage
    """
    from groanmeter.batch.executors import make_executor
    from groanmeter.batch.job import AnalysisSettings, BatchJob, discover
    from groanmeter.batch.report import write_summary
    from groanmeter.batch.run import run_batch
    from groanmeter.batch.stats import campaign_stats, event_rows, known_names
    from groanmeter.batch.store import STORE_FORMAT, CampaignStore, open_campaign
    from groanmeter.io.outputs import check_output_path, check_outputs

    config = load_config(config_path) if config_path else {"batch": {}, "fail_if": []}
    cfg = config["batch"]
    output = output or Path(cfg.get("output", "campaign.h5"))
    summary = summary or (Path(cfg["summary"]) if cfg.get("summary") else None)
    keep_going = cfg.get("keep_going", True) if keep_going is None else keep_going
    settings = AnalysisSettings(
        band_hz=band if band is not None else _band(cfg.get("band"), "band"),
        detect_band_hz=_band(cfg.get("detect_band"), "detect_band"),
        channels=tuple(channels) or (tuple(cfg["channels"]) if cfg.get("channels") else None),
        **{k: cfg[k] for k in ("cutoff_fraction", "spectrum_max_hz") if k in cfg},
    )
    gate = _gate(config["fail_if"], fail_if, config_path, settings.channels)

    check_output_path(output, inputs=[config_path], store_format=STORE_FORMAT)
    store = CampaignStore(output)
    recordings = discover(paths, exclude=[store.path, store.parts_dir])
    if not recordings:
        raise GroanmeterError(f"no recordings found under {', '.join(paths)}")
    check_outputs([summary], inputs=[*recordings, config_path, store.path])
    check_bands(recordings, settings)
    job = BatchJob(paths=recordings, settings=settings)

    show = progress_enabled()
    stderr = sys.stderr
    with (
        store.lock(),
        make_executor(jobs or cfg.get("jobs"), scheduler or cfg.get("scheduler")) as executor,
    ):
        log.info("analysing %d recordings on %s", len(recordings), executor.description)
        if show:
            with click.progressbar(length=len(recordings), label="batch", file=stderr) as bar:
                run = run_batch(
                    job,
                    store.path,
                    executor,
                    fail_fast=not keep_going,
                    on_outcome=lambda _: bar.update(1),
                    on_skipped=bar.update,
                )
        else:
            run = run_batch(job, store.path, executor, fail_fast=not keep_going)

    campaign = open_campaign(store.path)
    rows = event_rows(campaign)
    violations = gate.check(rows, known_names(rows)) if gate else []
    stats = campaign_stats(campaign)
    if summary is not None:
        write_summary(summary, stats, violations)

    failed = run.failed
    code = (EXIT_FAILED if failed or run.pending else 0) | (EXIT_GATE if violations else 0)
    if as_json:
        echo_json(
            {
                "store": str(store.path),
                "n_recordings": len(run.entries),
                "n_analysed": len(run.outcomes),
                "n_skipped": run.n_skipped,
                "n_failed": len(failed),
                "n_pending": len(run.pending),
                "failed": [{"recording": e.path, "error": e.error} for e in failed],
                "violations": [v.to_dict() for v in violations],
                "totals": stats.totals,
                "occurrence": stats.occurrence,
                "exit_code": code,
            }
        )
    else:
        for entry in failed:
            click.echo(f"FAILED {entry.error}")
        for violation in violations:
            click.echo(f"GATE {violation.line()}")
        occurrence = stats.occurrence["fraction_of_recordings"]
        click.echo(
            f"{len(run.entries)} recordings: {len(run.entries) - len(failed) - len(run.pending)} "
            f"ok ({run.n_skipped} already done), {len(failed)} failed, "
            f"{len(run.pending)} not run; {stats.totals['n_events']} events, groan in "
            + ("-" if occurrence is None else f"{100 * occurrence:.0f} %")
            + f" of recordings; {len(violations)} gate violations -> {store.path}"
        )
    click.get_current_context().exit(code)
