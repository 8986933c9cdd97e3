"""``groanmeter spectrum``: narrowband and band-limited spectra, stick-slip orders."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.options import (
    channel_option,
    check_command_outputs,
    check_window_options,
    echo_json,
    json_option,
    parse_band,
    window_detection,
    window_options,
)

log = logging.getLogger(__name__)


def _search_callback(ctx, param, value):
    lo, hi = parse_band(value)
    if lo <= 0:
        raise click.BadParameter(f"{value!r}: the lower bound must be > 0 Hz")
    return lo, hi


@click.command(name="spectrum")
@click.argument("recording", metavar="REC")
@channel_option
@window_options
@click.option(
    "--band-width-bins",
    "m_bins",
    type=click.IntRange(min=1),
    default=None,
    metavar="M",
    help="Bins per band of the band-limited mean square. Default: round(10 Hz / df), "
    "55 at the paper's df = 0.183 Hz (fb = 10.07 Hz).",
)
@click.option(
    "--orders",
    "n_orders",
    type=click.IntRange(min=1),
    default=11,
    show_default=True,
    metavar="K",
    help="Stick-slip orders reported (paper: discernible to the 11th).",
)
@click.option(
    "--search",
    "search_hz",
    default="50-200",
    show_default=True,
    callback=_search_callback,
    metavar="LO-HI",
    help="Range scored for the stick-slip fundamental, Hz (engine idle lies below 50 Hz "
    "in measured data). A lower fundamental, e.g. the model's ~37 Hz orbit, is still "
    "reported when its odd orders are discernible (subharmonic check, down to 20 Hz).",
)
@click.option(
    "--bands-up-to",
    "bands_max_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=500.0,
    show_default=True,
    metavar="HZ",
    help="Highest band listed in the band table, Hz (all bands are in the Parseval total).",
)
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(dir_okay=False),
    default=None,
    metavar="FILE",
    help="Write a figure (PNG by suffix): narrowband with orders, band-limited bars.",
)
@json_option
def command(
    recording,
    channels,
    events_source,
    event,
    start_s,
    end_s,
    m_bins,
    n_orders,
    search_hz,
    bands_max_hz,
    plot_path,
    as_json,
):
    """Narrowband and band-limited spectra of REC and its stick-slip orders.

    Hann window, zero-padded to a bin spacing of 48000/2^18 = 0.183 Hz at
    any sample rate (paper section 3); the resolution is the window's, about
    1.5 / T (1.5 Hz for T = 1 s, 15 Hz for a 0.1 s creak). The window is event N (--event; the
    id detect printed when --events gives detect's JSON), or --start/--end in
    s, or by default the first 1 s of the record (the paper's T = 1 s; the
    whole record if shorter). Only that slice is read.

    The stick-slip fundamental is the repetition rate of its impulses: the
    narrowband harmonic series when the impulse train agrees with it, else
    the train's rate (the event's impulse rate with --event, or the envelope
    spectrum's fundamental), as detect and waterfall report it.

    Reports per channel: the stick-slip fundamental and its orders (frequency,
    peak amplitude in the channel's unit, and dB re 20 uPa for sound
    pressure), the band-limited mean square psi_ms (unit^2/Hz) and each
    band's mean square (unit^2) at the band centres, and the paper's
    50-250 Hz area (integral of the density psi^2: the band's mean square).

    \b
    Examples:
      groanmeter spectrum data-samples/groan-run.wav --event 4 --plot spec.png
      groanmeter detect run.wav --cutoff caliper=0.3 --json > ev.json
      groanmeter spectrum run.wav --events ev.json --event 3
    """
    from groanmeter.analysis.spectra import spectra_report
    from groanmeter.io import open_recording

    check_window_options(event, start_s, end_s, events_source)
    check_command_outputs([], figures=[plot_path], inputs=[recording, events_source])
    with open_recording(recording) as rec:
        rec.check_samples()
        report = spectra_report(
            rec,
            detection=window_detection(events_source, rec),
            channels=list(channels) or None,
            event=event,
            start_s=start_s,
            end_s=end_s,
            m_bins=m_bins,
            n_orders=n_orders,
            search_hz=search_hz,
        )
    if plot_path is not None:
        from groanmeter.plots.spectra import plot_spectra

        plot_spectra(
            plot_path,
            [(r.spectrum, r.bands, r.orders) for r in report.channels],
            title=f"{recording}  {report.window.start_s:.3f}-{report.window.end_s:.3f} s "
            f"({report.window.source})",
        )
        log.info("wrote %s", plot_path)
    if as_json:
        echo_json(report.to_dict(bands_max_hz=bands_max_hz))
        return
    _print_table(recording, report, bands_max_hz)


def _print_table(recording, report, bands_max_hz: float) -> None:
    w = report.window
    click.echo(f"{recording}: {w.start_s:.3f}-{w.end_s:.3f} s ({w.source})")
    for r in report.channels:
        s, unit = r.spectrum, r.spectrum.unit or "unit"
        sound = s.is_sound_pressure
        click.echo("")
        click.echo(
            f"channel {s.channel} ({s.quantity}, {unit}): T = {s.record_s:.3f} s, "
            f"resolution {s.resolution_hz:.3g} Hz (Hann, 1.5 / T), bin spacing "
            f"{s.df_hz:.4f} Hz (zero-padded to n_fft = {s.n_fft})"
        )
        f0 = r.orders.fundamental_hz
        if f0 is None:
            click.echo(
                f"  fundamental: none found in {r.orders.search_hz[0]:g}-"
                f"{r.orders.search_hz[1]:g} Hz"
            )
        else:
            click.echo(f"  fundamental: {f0:.2f} Hz ({r.orders.method})")
            head = f"  {'k':>3} {'freq_Hz':>9} {'amp_' + unit:>12} {'prom_dB':>8}"
            click.echo(head + (f" {'SPL_dB':>7}" if sound else "") + "  discernible")
            for o in r.orders.orders:
                line = (
                    f"  {o.k:>3} {o.frequency_hz:>9.2f} {o.amplitude:>12.4g} "
                    f"{o.prominence_db:>8.1f}"
                )
                if sound:
                    line += f" {o.level_db:>7.1f}"
                click.echo(line + ("  yes" if o.discernible else "  no"))
        b = r.bands
        click.echo(f"  bands: fb = {b.band_hz:.2f} Hz (m = {b.m_bins} bins)")
        head = f"  {'centre_Hz':>9} {'psi_ms_' + unit + '2/Hz':>16} {'ms_' + unit + '2':>12}"
        click.echo(head + (f" {'dB':>7}" if sound else ""))
        for i in range(b.centre_hz.size):
            if b.upper_hz[i] > bands_max_hz + 1e-9:
                break
            line = f"  {b.centre_hz[i]:>9.2f} {b.psi_ms[i]:>16.4g} {b.mean_square[i]:>12.4g}"
            if sound:
                line += f" {r.band_levels_db[i]:>7.1f}"
            click.echo(line)
        area = (
            f"  area 50-250 Hz: {r.area_50_250:.4g} {unit}^2 (rms {r.area_50_250**0.5:.4g} {unit}"
        )
        if sound:
            area += f", {r.area_level_db:.1f} dB re 20 uPa"
        click.echo(area + ")")
        click.echo(
            f"  total mean square: {b.mean_square.sum():.4g} {unit}^2 "
            f"(windowed; plain mean square of the record {s.record_mean_square:.4g})"
        )
