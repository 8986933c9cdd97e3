"""``groanmeter plot``: time histories with the detected events shaded (paper Fig. 5)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from groanmeter.analysis import events as ev
from groanmeter.analysis.timehistory import time_history
from groanmeter.cli.options import (
    band_option,
    check_command_outputs,
    check_detection_recording,
    echo_json,
    events_option,
    json_option,
    load_detection,
)
from groanmeter.errors import GroanmeterError
from groanmeter.io import open_recording
from groanmeter.plots.timehistory import WIDTH_PX, plot_time_history

log = logging.getLogger(__name__)


def _time_cb(ctx, param, value):
    if value is not None and value < 0:
        raise click.BadParameter(f"{value!r} s must be >= 0")
    return value


@click.command(name="plot")
@click.argument("recording", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Figure file (PNG, SVG or PDF by suffix).",
)
@click.option(
    "--channel",
    "channels",
    multiple=True,
    metavar="NAME|INDEX",
    help="Channel to draw (one subplot each); repeat for several. Default: all channels.",
)
@click.option("--start", "start_s", type=float, callback=_time_cb, help="Start time, s.")
@click.option("--end", "end_s", type=float, callback=_time_cb, help="End time, s.")
@events_option(
    "Events to shade from 'groanmeter detect --json' of RECORDING (file or - for stdin). "
    "Default: detect them with detect's defaults."
)
@click.option("--no-events", is_flag=True, help="Draw the signals only.")
@band_option
@click.option(
    "--width",
    "width_px",
    type=click.IntRange(min=200),
    default=WIDTH_PX,
    show_default=True,
    help="Figure width in pixels; longer ranges are drawn as min/max envelopes, one "
    "column per pixel.",
)
@json_option
def command(
    recording: Path,
    output: Path,
    channels: tuple[str, ...],
    start_s: float | None,
    end_s: float | None,
    events_source: str | None,
    no_events: bool,
    band: tuple[float, float] | None,
    width_px: int,
    as_json: bool,
) -> None:
    """Plot the time histories of RECORDING with the events shaded and labelled.

    One subplot per channel in its physical unit; each event is shaded over
    its first-to-last-spike window on the channel it was found on and
    labelled with its id and kind (groan red, creak green), like the paper's
    Fig. 5. More samples than 2 per pixel column are drawn as the min/max
    envelope of each column, read block by block, so hour-long records plot
    quickly and no spike disappears.

    \b
    Examples:
      groanmeter plot data-samples/groan-run.wav -o groan-run.png
      groanmeter plot run.wav -o event.png --start 4.9 --end 6.7 --channel caliper
    """
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise click.BadParameter(f"--end {end_s:g} must be after --start {start_s:g}")
    check_command_outputs([], figures=[output], inputs=[recording, events_source])
    rec = open_recording(recording)
    with rec:
        rec.check_samples()
        names = [rec.channels[rec.channel_index(c)].name for c in channels] or None
        if start_s is not None and start_s >= rec.duration_s:
            raise GroanmeterError(
                f"{rec.label}: --start {start_s:g} s is past the end ({rec.duration_s:.3f} s)"
            )
        events: list[ev.Event] = []
        if not no_events:
            if events_source is not None:
                detection = load_detection(events_source)
                check_detection_recording(detection, rec)
                events = detection.events
            else:
                log.info("detecting events in %s", rec.label)
                events = ev.detect_events(rec, names).events
        history = time_history(
            rec, channels=names, start_s=start_s, end_s=end_s, band_hz=band, n_columns=width_px
        )
        info = plot_time_history(
            output, history, events=events, width_px=width_px, title=str(recording)
        )
    log.info("wrote %s", output)
    if as_json:
        echo_json({"output": str(output), **info})
    else:
        kind = "min/max envelope" if info["envelope"] else "samples"
        click.echo(
            f"{output}: {info['samples']} samples as {info['columns']} {kind} per channel, "
            f"{len(info['events'])} events shaded"
        )
