"""``groanmeter waterfall``: short-time spectra over an event (paper Fig. 15)."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.options import (
    HDF5_NAME,
    check_command_outputs,
    check_window_options,
    echo_json,
    json_option,
    window_detection,
    window_options,
)

log = logging.getLogger(__name__)


@click.command(name="waterfall")
@click.argument("recording", metavar="REC")
@click.option(
    "--channel",
    default=None,
    metavar="NAME|INDEX",
    help="Channel by name (case-insensitive) or index. Default: with --event the "
    "event's lead channel (a groan detection, most impulses), else the first channel.",
)
@window_options
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(dir_okay=False),
    default=None,
    metavar="FILE.png",
    help="Figure: 3-D waterfall of stacked spectra and a spectrogram with the "
    "dominant-frequency track (format by suffix).",
)
@click.option(
    "--data",
    "data_path",
    type=click.Path(dir_okay=False),
    callback=HDF5_NAME,
    default=None,
    metavar="FILE.h5",
    help="Also write the amplitude matrix, frequencies, times and track to HDF5.",
)
@click.option(
    "--record",
    "record_s",
    type=click.FloatRange(min=0, min_open=True),
    default=0.2,
    show_default=True,
    metavar="S",
    help="Short record length T, s (paper: 0.2 s).",
)
@click.option(
    "--overlap",
    type=click.FloatRange(min=0, max=1, max_open=True),
    default=0.75,
    show_default=True,
    help="Fraction of each short record shared with the next.",
)
@click.option(
    "--low-cut",
    "low_cut_hz",
    type=click.FloatRange(min=0),
    default=50.0,
    show_default=True,
    metavar="HZ",
    help="Lower cut-off, Hz: bins below are dropped (engine idle, paper: 50 Hz).",
)
@click.option(
    "--max-freq",
    "max_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=1000.0,
    show_default=True,
    metavar="HZ",
    help="Highest frequency kept, Hz.",
)
@json_option
def command(
    recording,
    channel,
    events_source,
    event,
    start_s,
    end_s,
    output,
    data_path,
    record_s,
    overlap,
    low_cut_hz,
    max_hz,
    as_json,
):
    """Short-time spectra of one channel of REC over a window.

    Hann-windowed records of T = 0.2 s zero-padded to a frequency spacing of
    48000/2^16 = 0.732 Hz at any sample rate, kept from the 50 Hz cut-off to
    --max-freq (paper section 3, Fig. 15). The window is event N (--event;
    detect's id with --events FILE.json|-), --start/--end in s, or by
    default the whole record (at most 120 s).
    Prints two tracks per frame: the stick-slip fundamental (its narrowband
    series, or the impulse train's rate when the lines disagree with it, as
    'spectrum' reports it) and the dominant line (the largest bin, often a
    harmonic) with its peak amplitude in the channel's unit. The bin spacing
    is that of the zero-padded FFT; the resolution is the Hann window's,
    about 1.5 / T (7.5 Hz for T = 0.2 s). -o draws the figure, --data stores
    the matrix.

    Example: groanmeter waterfall data-samples/groan-run.wav --event 4 -o wf.png
    """
    from groanmeter.analysis.spectra import select_window
    from groanmeter.analysis.waterfall import recording_waterfall, write_waterfall_hdf5
    from groanmeter.io import open_recording
    from groanmeter.io.atomic import atomic_outputs

    check_window_options(event, start_s, end_s, events_source)
    if low_cut_hz >= max_hz:
        raise click.BadParameter(f"{low_cut_hz=} must be < {max_hz=}", param_hint="--low-cut")
    check_command_outputs([data_path], figures=[output], inputs=[recording, events_source])
    with open_recording(recording) as rec:
        rec.check_samples()
        window = select_window(
            rec,
            event=event,
            start_s=start_s,
            end_s=end_s,
            default_s=None,
            detection=window_detection(events_source, rec),
        )
        # an event seen on several channels is drawn on its lead channel
        key = channel if channel is not None else window.lead_channel or 0
        try:
            wf = recording_waterfall(
                rec,
                key,
                start_s=window.start_s,
                end_s=window.end_s,
                record_s=record_s,
                overlap=overlap,
                low_cut_hz=low_cut_hz,
                max_hz=max_hz,
                rate_hz=window.rate_hz,
            )
        except ValueError as exc:
            raise click.BadParameter(str(exc)) from None
    with atomic_outputs(output, data_path) as (figure_tmp, data_tmp):  # both or neither
        if figure_tmp is not None:
            from groanmeter.plots.waterfall import plot_waterfall

            plot_waterfall(
                figure_tmp,
                wf,
                title=f"{recording}  {window.start_s:.3f}-{window.end_s:.3f} s ({window.source})",
            )
        if data_tmp is not None:
            write_waterfall_hdf5(wf, data_tmp)
    for path in (output, data_path):
        if path is not None:
            log.info("wrote %s", path)
    if as_json:
        echo_json(
            {
                "recording": str(recording),
                "channel": wf.channel,
                "unit": wf.unit,
                "window": window.to_dict(),
                "record_s": wf.record_s,
                "overlap": wf.overlap,
                "df_hz": wf.df_hz,
                "resolution_hz": wf.resolution_hz,
                "n_fft": wf.n_fft,
                "low_cut_hz": wf.low_cut_hz,
                "n_frames": int(wf.times_s.size),
                "track": wf.track(),
            }
        )
        return
    unit = wf.unit or "unit"
    click.echo(
        f"{recording}: channel {wf.channel}, {window.start_s:.3f}-{window.end_s:.3f} s "
        f"({window.source}); T = {wf.record_s:.4g} s, resolution {wf.resolution_hz:.3g} Hz "
        f"(Hann), bin spacing {wf.df_hz:.3f} Hz (zero-padded), cut-off {wf.low_cut_hz:g} Hz"
    )
    click.echo(f"  {'time_s':>8} {'fundamental_Hz':>14} {'dom_line_Hz':>11} {'amp_' + unit:>12}")
    for row in wf.track():
        f0 = "-" if row["fundamental_hz"] is None else f"{row['fundamental_hz']:.2f}"
        click.echo(
            f"  {row['time_s']:>8.3f} {f0:>14} {row['dominant_line_hz']:>11.2f} "
            f"{row['amplitude']:>12.4g}"
        )
