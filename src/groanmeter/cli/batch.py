"""``groanmeter batch``: detect, metrics and spectrum over a whole test campaign.

Exit status, a sum of bits so a gate violation shows even when a file failed:
0 every recording analysed (and diagnosed, with ``--diagnose``) and no
``--fail-if`` tripped; +1 (:data:`EXIT_FAILED`) a recording or its diagnosis
failed or was not run (``--fail-fast``);
+4 (:data:`EXIT_GATE`) a ``--fail-if`` condition was true for some event of
the recordings analysed; so 5 is both. 1 alone is also any error that
stopped the command (one ``Error:`` line), 2 bad usage (click), 143 SIGTERM.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from groanmeter.cli.options import (
    HDF5_NAME,
    SUMMARY_NAME,
    band_option,
    echo_json,
    json_option,
    parse_band,
    progress_enabled,
)
from groanmeter.errors import GroanmeterError
from groanmeter.tomlfile import is_number, read_toml

log = logging.getLogger("groanmeter.batch")


#: Exit status bit: a recording or its diagnosis failed, or was not run (--fail-fast stop).
EXIT_FAILED = 1
#: Exit status bit: a --fail-if condition was true for an event (4, clear of click's 2).
EXIT_GATE = 4

#: The type each [batch] key takes (a value of another type is a one-line error).
_CONFIG_BATCH_TYPES = {
    "jobs": ("a whole number >= 1", lambda v: _is_int(v) and v >= 1),
    "scheduler": ("an address string", lambda v: isinstance(v, str)),
    "output": ("a .h5 file name", lambda v: _ends(v, HDF5_NAME.suffixes)),
    "summary": ("a .csv or .json name", lambda v: _ends(v, SUMMARY_NAME.suffixes)),
    "band": ('"LO-HI" or [LO, HI] in Hz', lambda v: isinstance(v, str | list)),
    "detect_band": ('"LO-HI" or [LO, HI] in Hz', lambda v: isinstance(v, str | list)),
    "channels": ("a list of channel names", lambda v: _is_names(v)),
    "cutoff_fraction": ("a number", is_number),
    "spectrum_max_hz": ("a number", is_number),
    "keep_going": ("true or false", lambda v: isinstance(v, bool)),
    "diagnose": ("true or false", lambda v: isinstance(v, bool)),
}


def _ends(value: object, suffixes: tuple[str, ...]) -> bool:
    return isinstance(value, str) and value.lower().endswith(suffixes)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_names(value: object) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _band(value: object, name: str, config_path) -> tuple[float, float] | None:
    if value is None:
        return None
    if isinstance(value, list):
        if not (len(value) == 2 and all(is_number(v) for v in value)):
            raise GroanmeterError(
                f"{config_path}: [batch] {name} = {value!r} is not [LO, HI] in Hz"
            )
        value = f"{value[0]}-{value[1]}"
    try:
        return parse_band(str(value))
    except click.BadParameter as exc:
        raise GroanmeterError(f"{config_path}: [batch] {name}: {exc.message}") from None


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
    data = read_toml(path, "config")
    unknown_tables = sorted(set(data) - {"batch", "gate", "diagnose"})
    if unknown_tables:
        raise GroanmeterError(
            f"{path}: unknown table(s) {unknown_tables}; known: batch, gate, diagnose"
        )
    batch, gate = data.get("batch", {}), data.get("gate", {})
    if not (isinstance(batch, dict) and isinstance(gate, dict)):
        raise GroanmeterError(f"{path}: batch and gate must be tables ([batch], [gate])")
    unknown = sorted(set(batch) - set(_CONFIG_BATCH_TYPES))
    if unknown:
        raise GroanmeterError(
            f"{path}: unknown [batch] key(s) {unknown}; known: {sorted(_CONFIG_BATCH_TYPES)}"
        )
    for key, value in batch.items():
        what, ok = _CONFIG_BATCH_TYPES[key]
        if not ok(value):
            raise GroanmeterError(f"{path}: [batch] {key} = {value!r} is not {what}")
    if set(gate) - {"fail_if"}:
        raise GroanmeterError(f"{path}: [gate] takes only fail_if (a list of expressions)")
    fail_if = gate.get("fail_if", [])
    if isinstance(fail_if, str):
        fail_if = [fail_if]
    if not _is_names(fail_if):
        raise GroanmeterError(f"{path}: [gate] fail_if = {fail_if!r} is not a list of expressions")
    diagnose = data.get("diagnose", {})
    if not isinstance(diagnose, dict):
        raise GroanmeterError(f"{path}: diagnose must be a table ([diagnose])")
    return {"batch": batch, "fail_if": list(fail_if), "diagnose": diagnose}


def diagnose_settings(config_path, table: dict, channel: str | None, candidates):
    """The DiagnoseSettings of the config's [diagnose] table and the command line's
    --diagnose-channel / --candidate (which win), checked before anything runs."""
    from groanmeter.batch.diagnosis import DiagnoseSettings

    table = dict(table)
    if channel is not None:
        table["channel"] = channel
    if candidates:
        table["candidates"] = list(candidates)
    try:
        settings = DiagnoseSettings.from_config(table)
        settings.tested_effects()  # an unknown candidate is an error now, not per recording
    except GroanmeterError as exc:
        raise GroanmeterError(f"{config_path}: {exc}" if config_path else str(exc)) from None
    return settings


@click.command("batch")
@click.argument("paths", nargs=-1, required=True)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    callback=HDF5_NAME,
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
    callback=SUMMARY_NAME,
    default=None,
    help="Per-recording summary file, .csv or .json.",
)
@click.option(
    "--diagnose/--no-diagnose",
    "run_diagnose",
    default=None,
    help="Also diagnose every recording with a groan event: which physical effect the "
    "model misses there (groanmeter diagnose, one recording per worker). Resumable too.",
)
@click.option(
    "--diagnose-channel",
    metavar="NAME",
    default=None,
    help="Acceleration channel diagnose fits the model to. Default caliper.",
)
@click.option(
    "--candidate",
    "candidates",
    multiple=True,
    metavar="NAME",
    help="With --diagnose: test only this effect (repeatable; default every registered one).",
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
    run_diagnose,
    diagnose_channel,
    candidates,
    as_json,
):
    """Analyse every recording under PATH... (files, folders, globs) into one store.

    Each recording is detected, rated (Q1-Q4) and its event spectra searched
    for the stick-slip fundamental; results go to one HDF5 store with a group
    per recording. A rerun skips recordings already analysed with the same
    settings (same file bytes and sidecar), also after a killed run. Bad
    files are listed with their error and the others still analysed.

    With --diagnose, every recording with a groan event is then diagnosed
    (the verdict, calibrated baseline and candidate fits of groanmeter
    diagnose, stored per recording); recordings diagnosed with the same
    settings are not rerun. The first run builds the calibration banks once.
    [diagnose] in --config takes channel, candidates and diagnose's settings
    (e.g. baseline_budget).

    \b
    Exit status, a sum of bits:
      0  every recording analysed, no --fail-if tripped
      1  a recording (or its diagnosis) failed or was not run (also: an error
         stopped the command)
      4  a --fail-if condition was true for an event (5 = both 1 and 4)
      2  bad usage
    """
    from groanmeter.batch.causes import campaign_causes
    from groanmeter.batch.executors import make_executor
    from groanmeter.batch.job import AnalysisSettings, BatchJob, discover
    from groanmeter.batch.report import write_summary
    from groanmeter.batch.stats import campaign_stats, event_rows, known_names
    from groanmeter.batch.store import STORE_FORMAT, CampaignStore, open_campaign
    from groanmeter.io.outputs import check_output_path, check_outputs

    config = (
        load_config(config_path) if config_path else {"batch": {}, "fail_if": [], "diagnose": {}}
    )
    cfg = config["batch"]
    output = output or Path(cfg.get("output", "campaign.h5"))
    summary = summary or (Path(cfg["summary"]) if cfg.get("summary") else None)
    keep_going = cfg.get("keep_going", True) if keep_going is None else keep_going
    settings = AnalysisSettings(
        band_hz=band if band is not None else _band(cfg.get("band"), "band", config_path),
        detect_band_hz=_band(cfg.get("detect_band"), "detect_band", config_path),
        channels=tuple(channels) or (tuple(cfg["channels"]) if cfg.get("channels") else None),
        **{k: cfg[k] for k in ("cutoff_fraction", "spectrum_max_hz") if k in cfg},
    )
    gate = _gate(config["fail_if"], fail_if, config_path, settings.channels)
    run_diagnose = bool(cfg.get("diagnose", False)) if run_diagnose is None else run_diagnose
    if not run_diagnose and (diagnose_channel or candidates):
        raise click.UsageError("--diagnose-channel and --candidate need --diagnose")
    diagnose = (
        diagnose_settings(config_path, config["diagnose"], diagnose_channel, candidates)
        if run_diagnose
        else None
    )

    check_output_path(output, inputs=[config_path], store_format=STORE_FORMAT)
    store = CampaignStore(output)
    recordings = discover(paths, exclude=[store.path, store.parts_dir])
    if not recordings:
        raise GroanmeterError(f"no recordings found under {', '.join(paths)}")
    check_outputs([summary], inputs=[*recordings, config_path, store.path])
    check_bands(recordings, settings)
    job = BatchJob(paths=recordings, settings=settings)

    initializer = None
    if diagnose is not None:
        from groanmeter.sim.fast import load_kernels

        initializer = load_kernels  # Dask workers; forked local workers inherit them
    with (
        store.lock(),
        make_executor(
            jobs or cfg.get("jobs"), scheduler or cfg.get("scheduler"), initializer=initializer
        ) as executor,
    ):
        log.info("analysing %d recordings on %s", len(recordings), executor.description)
        run = _run(job, store, executor, fail_fast=not keep_going, diagnose=diagnose)

    campaign = open_campaign(store.path)
    rows = event_rows(campaign)
    violations = gate.check(rows, known_names(rows)) if gate else []
    stats = campaign_stats(campaign)
    causes = campaign_causes(campaign) if diagnose is not None else None
    if summary is not None:
        write_summary(summary, stats, violations, causes=causes)

    failed = run.failed
    not_done = failed or run.pending or run.failed_diagnoses or run.pending_diagnoses
    code = (EXIT_FAILED if not_done else 0) | (EXIT_GATE if violations else 0)
    _echo_run(run, store, stats, violations, causes, code, as_json=as_json)
    click.get_current_context().exit(code)


def _echo_run(run, store, stats, violations, causes, code, *, as_json) -> None:
    """The run's results on stdout: JSON, or the FAILED/GATE lines and the summary lines."""
    failed = run.failed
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
                "diagnosis": None if causes is None else _diagnosis_json(run, causes),
                "exit_code": code,
            }
        )
    else:
        for entry in failed:
            click.echo(f"FAILED {entry.error}")
        for outcome in run.failed_diagnoses:
            click.echo(f"FAILED diagnose {outcome.reason}")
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
        if causes is not None:
            c = causes.counts
            verdicts = ", ".join(f"{v} {n}" for v, n in c["verdicts"].items()) or "-"
            click.echo(
                f"diagnosis: {c['n_diagnosed']} diagnosed ({run.n_diagnoses_skipped} already "
                f"done), {c['n_no_groan']} no groan, {c['n_failed']} failed, "
                f"{c['n_pending']} not run; verdicts: {verdicts}"
            )
            click.echo(causes.answer)


def _run(job, store, executor, *, fail_fast, diagnose):
    """run_batch with progress bars on a terminal (analysis, then diagnosis)."""
    import contextlib

    from groanmeter.batch.run import run_batch

    if not progress_enabled():
        return run_batch(
            job, store.path, executor, fail_fast=fail_fast, diagnose=diagnose, on_bank=_bank_log
        )
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(
            click.progressbar(length=len(job.paths), label="batch", file=sys.stderr)
        )
        bars = {}

        def start_diagnosis(n_groan: int, n_done: int) -> None:
            bars["diagnose"] = stack.enter_context(
                click.progressbar(length=n_groan, label="diagnose", file=sys.stderr)
            )
            bars["diagnose"].update(n_done)

        return run_batch(
            job,
            store.path,
            executor,
            fail_fast=fail_fast,
            on_outcome=lambda _: bar.update(1),
            on_skipped=bar.update,
            diagnose=diagnose,
            on_diagnose_start=start_diagnosis,
            on_diagnosis=lambda _: bars["diagnose"].update(1),
            on_bank=_bank_log,
        )


def _bank_log(bank: str, done: int, total: int) -> None:
    """Progress of a calibration bank's first build, every 256 simulations (stderr log)."""
    if done % 256 == 0 or done == total:
        log.warning(
            "building the %s calibration bank (once per install): %d/%d simulations",
            bank,
            done,
            total,
        )


def _diagnosis_json(run, causes) -> dict:
    """--json's diagnosis: the campaign's causes (with each recording's stored summary)
    and what this run did."""
    return {
        **causes.to_dict(),
        "n_diagnosed_now": len(run.diagnosis_outcomes),
        "n_skipped": run.n_diagnoses_skipped,
        "banks_built": run.banks_built,
        "failed": [{"recording": d.path, "error": d.reason} for d in run.failed_diagnoses],
    }
