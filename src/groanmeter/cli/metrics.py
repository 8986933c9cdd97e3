"""``groanmeter metrics``: Q1-Q4 severity per event and channel, levels, Table 1."""

from __future__ import annotations

import csv
import logging
import sys
from pathlib import Path

import click

from groanmeter.analysis import events as ev
from groanmeter.analysis import metrics as mt
from groanmeter.cli.options import (
    CSV_NAME,
    band_option,
    check_command_outputs,
    check_detection_recording,
    echo_json,
    events_option,
    json_option,
    load_detection,
    parse_range,
)
from groanmeter.errors import GroanmeterError
from groanmeter.io import open_recording
from groanmeter.io.atomic import atomic_outputs, atomic_path

log = logging.getLogger(__name__)

CSV_COLUMNS = (
    "event",
    "kind",
    "detected_on",
    "channel",
    "unit",
    "start_s",
    "end_s",
    "Q1",
    "Q2",
    "Q3",
    "Q4",
    "sqrt_Q4",
    "rank",
    "level_db",
    "level_dba",
    "fundamental_hz",
    "dominant_line_hz",
    "noise_class",
)


def parse_window(value: str | None) -> tuple[float, float] | None:
    """``"0.5-1.5"`` -> (0.5, 1.5) s; raises click.BadParameter otherwise."""
    return parse_range(value, what="START-END", unit="s", example="0.2-1.2")


def _window_cb(ctx, param, value):
    return parse_window(value)


def _fmt(value, spec: str = ".4g") -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and value != value:
        return "nan"
    return format(value, spec)


def format_metrics(rows: list[dict], record_rows: list[dict], band) -> str:
    band_text = f"band-passed {band[0]:g}-{band[1]:g} Hz (zero phase)" if band else "unfiltered"
    lines = [
        f"Q1-Q4 per event, {band_text}; each event measured on every channel over its window",
        "Q1 unit, Q2 unit^2, Q3 s, Q4 unit^2 s, sqrtQ4 unit s^0.5; rank by sqrtQ4 per channel "
        "(paper Fig. 10); dB re 20 uPa; f0: the event's stick-slip fundamental (its impulse "
        "rate), line: the channel's largest FFT line (often a harmonic)",
        "",
    ]
    header = (
        f"{'event':>6} {'kind':<5} {'channel':<11} {'unit':<4} {'window s':>15} "
        f"{'Q1':>8} {'Q2':>9} {'Q3 s':>7} {'Q4':>9} {'sqrtQ4':>8} {'rank':>4} "
        f"{'dB':>5} {'dB(A)':>5} {'f0 Hz':>7} {'line Hz':>8}  class"
    )
    lines.append(header)
    last_event = None
    for r in [*rows, *record_rows]:
        if last_event is not None and r["event"] != last_event:
            lines.append("")
        last_event = r["event"]
        window = f"{r['start_s']:.3f}-{r['end_s']:.3f}"
        lines.append(
            f"{r['event']!s:>6} {r['kind'] or '':<5} {r['channel']:<11} {r['unit']:<4} "
            f"{window:>15} {_fmt(r['Q1']):>8} {_fmt(r['Q2']):>9} {_fmt(r['Q3'], '.4f'):>7} "
            f"{_fmt(r['Q4']):>9} {_fmt(r['sqrt_Q4']):>8} {_fmt(r.get('rank'), 'd'):>4} "
            f"{_fmt(r['level_db'], '.1f'):>5} {_fmt(r['level_dba'], '.1f'):>5} "
            f"{_fmt(r['fundamental_hz'], '.2f'):>7} {_fmt(r['dominant_line_hz'], '.1f'):>8}  "
            f"{r['noise_class'] or ''}".rstrip()
        )
    return "\n".join(lines)


def format_table1(rows: list[dict], event: ev.Event, reference_label: str, band) -> str:
    band_text = f", band {band[0]:g}-{band[1]:g} Hz" if band else ""
    length = rows[0]["length_s"] if rows else 0.0
    lines = [
        f"Table 1: event {event.id} ({event.kind}, {rows[0]['groan_start_s']:.3f} s + "
        f"{length:.3f} s) vs no groan ({reference_label} from {rows[0]['ref_start_s']:.3f} s, "
        f"equal length{band_text})",
        f"{'channel':<11} {'unit':<4} {'Q1 no groan':>11} {'Q2 no groan':>11} "
        f"{'Q1 groan':>9} {'Q2 groan':>9} {'ratio Q1':>8} {'ratio Q2':>8}",
    ]
    for r in rows:
        lines.append(
            f"{r['channel']:<11} {r['unit']:<4} {_fmt(r['Q1_ref']):>11} {_fmt(r['Q2_ref']):>11} "
            f"{_fmt(r['Q1_groan']):>9} {_fmt(r['Q2_groan']):>9} {_fmt(r['ratio_Q1'], '.1f'):>8} "
            f"{_fmt(r['ratio_Q2'], '.1f'):>8}"
        )
    return "\n".join(lines)


def warn_band_removes_fundamental(events: list[ev.Event], band: tuple[float, float]) -> None:
    """One stderr line when ``band`` filters out the stick-slip fundamental of groans."""
    outside = [
        e
        for e in events
        if e.impulse_rate_hz is not None and not band[0] <= e.impulse_rate_hz <= band[1]
    ]
    if not outside:
        return
    rates = ", ".join(f"{e.id} ({e.impulse_rate_hz:.1f} Hz)" for e in outside[:5])
    more = f" and {len(outside) - 5} more" if len(outside) > 5 else ""
    log.warning(
        "--band %g-%g Hz removes the stick-slip fundamental of event %s%s; Q1-Q4 then "
        "measure its harmonics only",
        band[0],
        band[1],
        rates,
        more,
    )


def table1_event(events: list[ev.Event], chosen: tuple[int, ...]) -> ev.Event:
    """The event Table 1 compares: --event N, else the longest groan (else event)."""
    if chosen:
        return events[0]
    if not events:
        raise GroanmeterError("no events: nothing to compare with the no-groan reference")
    groans = [e for e in events if e.kind == "groan"]
    return max(groans or events, key=lambda e: e.duration_s)


def write_csv(path: Path, rows: list[dict]) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(CSV_COLUMNS)
            for r in rows:
                writer.writerow(["" if r.get(k) is None else r.get(k) for k in CSV_COLUMNS])


@click.command(name="metrics")
@click.argument("recording", required=False, type=click.Path(path_type=Path))
@events_option(
    "Events from 'groanmeter detect --json' (a file, or - for stdin); with RECORDING "
    "they must be RECORDING's. Default: detect them in RECORDING with detect's defaults; "
    "with no RECORDING, read stdin."
)
@band_option
@click.option(
    "--event",
    "event_ids",
    multiple=True,
    type=int,
    metavar="N",
    help="Only event N (the id detect prints; an event seen on several channels is one "
    "id); repeat for several.",
)
@click.option(
    "--channel",
    "channels",
    multiple=True,
    metavar="NAME|INDEX",
    help="Channel to measure; repeat for several. Default: every acceleration and "
    "sound_pressure channel.",
)
@click.option(
    "--reference",
    "reference_path",
    type=click.Path(path_type=Path),
    metavar="QUIET_REC",
    help="No-groan (engine idle) recording: print the paper's Table 1, Q1 and Q2 of the "
    "groan event (--event N, default the longest groan) vs the first equal-length "
    "stretch of QUIET_REC, and their ratios.",
)
@click.option(
    "--reference-window",
    callback=_window_cb,
    metavar="START-END",
    help="As --reference, with a no-groan window of the same recording in s.",
)
@json_option
@click.option(
    "--csv",
    "csv_path",
    type=click.Path(dir_okay=False, path_type=Path),
    callback=CSV_NAME,
    help="Also write the metric rows (events and whole record) as CSV.",
)
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the events ranked by sqrt(Q4) per channel as a bar chart "
    "(paper Fig. 10; PNG/SVG/PDF by suffix).",
)
def command(
    recording: Path | None,
    events_source: str | None,
    band: tuple[float, float] | None,
    event_ids: tuple[int, ...],
    channels: tuple[str, ...],
    reference_path: Path | None,
    reference_window: tuple[float, float] | None,
    as_json: bool,
    csv_path: Path | None,
    plot_path: Path | None,
) -> None:
    """Severity metrics of every event on every channel, and of the whole record.

    Q1 peak-to-peak (g or Pa), Q2 mean square (1/T) int x^2 dt, Q3 event
    length T from the first to the last significant spike (s), Q4 'energy'
    int x^2 dt and sqrt(Q4) (paper section 3); the integrals use the
    trapezoidal rule. An event found on one channel is measured on every
    channel over the same window. Each row gives the event's stick-slip
    fundamental f0 (a groan's impulse rate, as detect prints it) and the
    channel's dominant line (largest FFT peak above 20 Hz, or above the
    band's lower edge; for a groan often a harmonic). Sound-pressure channels
    in Pa also get the level in dB re 20 uPa, the A-weighted level dB(A) and
    the noise class of f0 (of the dominant line for a creak). A --band that
    leaves out a groan's fundamental is reported on stderr.

    With no RECORDING the events come from detect's JSON on stdin (or
    --events FILE), and the recording is the one named in it.

    \b
    Examples:
      groanmeter detect run.wav --json | groanmeter metrics --band 50-250
      groanmeter metrics run.wav --band 50-250 --plot ranking.png
      groanmeter metrics run.wav --reference idle.wav
    """
    if reference_path is not None and reference_window is not None:
        raise click.UsageError("give --reference or --reference-window, not both")
    recording, events_source, detection = _events_source(recording, events_source)
    check_command_outputs(
        [csv_path], figures=[plot_path], inputs=[recording, reference_path, events_source]
    )
    rec = open_recording(recording)
    with rec:
        measured = [rec.channel(c).name for c in channels] or ev.default_channels(rec)
        rec.check_samples([c for c in rec.channel_names if c not in measured])  # read below
        if detection is None:
            log.info("detecting events in %s", rec.label)
            detection = ev.detect_events(rec)
        else:
            check_detection_recording(detection, rec)
        events = _chosen_events(detection, event_ids)
        names = [rec.channels[rec.channel_index(c)].name for c in channels] or None
        if band is not None:
            warn_band_removes_fundamental(events, band)
        rows = mt.event_metrics(rec, events, band_hz=band, channels=names)
        record_rows = mt.record_metrics(rec, band_hz=band, channels=names)
        table = None
        if reference_path is not None or reference_window is not None:
            target = table1_event(events, event_ids)
            table, ref_label = _table1(
                rec, target, reference_path, reference_window, channels=names, band=band
            )
        label = rec.label

    if plot_path is not None and not rows:
        raise GroanmeterError(f"{label}: no events to rank; --plot needs at least one")
    with atomic_outputs(csv_path, plot_path) as (csv_tmp, plot_tmp):  # both or neither
        if csv_tmp is not None:
            write_csv(csv_tmp, rows + record_rows)
        if plot_tmp is not None:
            from groanmeter.plots.ranking import plot_ranking

            band_text = f", band {band[0]:g}-{band[1]:g} Hz" if band else ""
            plot_ranking(plot_tmp, rows, title=f"{label}: events by sqrt(Q4){band_text}")
    for path in (csv_path, plot_path):
        if path is not None:
            log.info("wrote %s", path)
    if as_json:
        payload = {
            "recording": label,
            "band_hz": None if band is None else list(band),
            "events": [e.to_dict() for e in events],
            "metrics": rows,
            "record": record_rows,
        }
        if table is not None:
            payload["table1"] = {"event": target.id, "reference": ref_label, "rows": table}
        echo_json(payload)
        return
    click.echo(f"{label}: {len(events)} events")
    click.echo(format_metrics(rows, record_rows, band))
    if table is not None:
        click.echo("")
        click.echo(format_table1(table, target, ref_label, band))


def _events_source(recording: Path | None, events_source: str | None) -> tuple:
    """``(recording, events source, detection)``: the recording to measure, and detect's
    events when given (--events FILE, or ``"-"``: stdin; the recording then defaults to
    the one they name)."""
    if events_source is None and recording is None:
        if sys.stdin is None or sys.stdin.isatty():
            raise click.UsageError(
                "no RECORDING and no events: give RECORDING, --events FILE.json, or pipe "
                "'groanmeter detect REC --json' into this command"
            )
        events_source = "-"
    if events_source is None:
        return recording, None, None
    detection = load_detection(events_source)
    if recording is None:
        if not detection.recording:
            raise GroanmeterError(
                "the events name no recording (detected in memory); give RECORDING"
            )
        recording = Path(detection.recording)
    return recording, events_source, detection


def _chosen_events(detection: ev.Detection, event_ids: tuple[int, ...]) -> list[ev.Event]:
    """The events with ``event_ids`` (all when none), in that order; an unknown id raises."""
    events = list(detection.events)
    if not event_ids:
        return events
    known = {e.id: e for e in events}
    missing = [i for i in event_ids if i not in known]
    if missing:
        ids = ", ".join(str(i) for i in known) or "none"
        raise GroanmeterError(f"no event {missing[0]}; events are {ids}")
    return [known[i] for i in event_ids]


def _table1(rec, target: ev.Event, reference_path, reference_window, *, channels, band):
    """``(rows, reference label)`` of paper Table 1 for ``target`` against the quiet
    reference: another recording, or a window of this one."""
    window = (target.start_s, target.end_s)
    if reference_path is not None:
        with open_recording(reference_path) as quiet:
            quiet.check_samples()
            table = mt.table1(rec, window, quiet, channels=channels, band_hz=band)
        return table, str(reference_path)
    table = mt.table1(rec, window, reference_window, channels=channels, band_hz=band)
    return table, "window"
