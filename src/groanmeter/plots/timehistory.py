"""Time histories with the detected events shaded, like the paper's Fig. 5.

One subplot per channel (physical unit on the y axis, time in s on a shared
x axis), every event shaded over [start_s, end_s] and labelled with its id
and kind. A long record is drawn as its min/max envelope per pixel column
(:func:`minmax_envelope`, computed block by block), so a 1 h record never
puts millions of points into matplotlib and the envelope still shows every
spike.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from groanmeter.analysis.events import Event
from groanmeter.analysis.filters import bandpass_blocks
from groanmeter.io.atomic import atomic_path
from groanmeter.io.recording import DEFAULT_BLOCK_SAMPLES, Recording

#: Plot raw samples when there are at most this many per pixel column.
RAW_SAMPLES_PER_COLUMN = 2

#: Default figure width in pixels (also the number of envelope columns).
WIDTH_PX = 1600

DPI = 100


def minmax_envelope(
    recording: Recording,
    channels: Sequence[str],
    start: int,
    stop: int,
    n_columns: int,
    *,
    band_hz: tuple[float, float] | None = None,
    block_samples: int = DEFAULT_BLOCK_SAMPLES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Min and max of each of ``n_columns`` equal bins of samples ``[start, stop)``.

    Returns
    -------
    time_s : (m,) array
        Centre time of each bin, s.
    lo, hi : (m, n_channels) arrays
        Bin minimum and maximum, physical units. ``m <= n_columns``; bins hold
        ``ceil((stop - start) / n_columns)`` samples (the last may hold fewer).
    """
    fs = recording.sample_rate_hz
    per_bin = max(1, math.ceil((stop - start) / max(n_columns, 1)))
    chunk = per_bin * max(1, block_samples // per_bin)
    lows, highs = [], []
    if band_hz is None:
        source = recording.blocks(channels, block_samples=chunk, start=start, stop=stop)
    else:
        source = bandpass_blocks(
            recording, channels, band_hz, block_samples=chunk, start=start, stop=stop
        )
    for _, block in source:
        n_full = len(block) // per_bin
        if n_full:
            shaped = block[: n_full * per_bin].reshape(n_full, per_bin, -1)
            lows.append(shaped.min(axis=1))
            highs.append(shaped.max(axis=1))
        if len(block) > n_full * per_bin:
            rest = block[n_full * per_bin :]
            lows.append(rest.min(axis=0, keepdims=True))
            highs.append(rest.max(axis=0, keepdims=True))
    lo = np.concatenate(lows) if lows else np.zeros((0, len(channels)))
    hi = np.concatenate(highs) if highs else np.zeros((0, len(channels)))
    first = start + np.arange(len(lo)) * per_bin
    last = np.minimum(first + per_bin, stop) - 1
    return (first + last) / 2.0 / fs, lo, hi


def plot_time_history(
    path: str | Path,
    recording: Recording,
    *,
    channels: Sequence[str] | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    events: Iterable[Event] = (),
    band_hz: tuple[float, float] | None = None,
    width_px: int = WIDTH_PX,
    title: str = "",
) -> dict:
    """Write a figure of the channels' time histories with events shaded, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix picks the format (PNG, SVG, PDF).
    recording : Recording
    channels : names, optional
        Default: every channel of the recording.
    start_s, end_s : float, optional
        Time range in s (default: the whole record).
    events : iterable of Event
        Each detection of an event is shaded over its own [start_s, end_s]
        on the subplot of its channel and labelled with the event's id and
        the detection's kind.
    band_hz : (lo, hi), optional
        Zero-phase band-pass in Hz before plotting.
    width_px : int
        Figure width in pixels; longer ranges are drawn as min/max envelopes
        with one bin per pixel.
    title : str

    Returns
    -------
    dict
        ``columns`` (bins drawn per channel), ``samples`` (in the range),
        ``envelope`` (bool), ``events`` (ids drawn).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = (
        [recording.channels[recording.channel_index(c)].name for c in channels]
        if channels
        else recording.channel_names
    )
    fs = recording.sample_rate_hz
    start = 0 if start_s is None else recording.seconds_to_index(start_s)
    stop = recording.n_samples if end_s is None else recording.seconds_to_index(end_s)
    if stop <= start:
        raise ValueError(f"empty time range {start_s!r}-{end_s!r} s")
    n = stop - start
    envelope = n > RAW_SAMPLES_PER_COLUMN * width_px
    if envelope:
        t, lo, hi = minmax_envelope(recording, names, start, stop, width_px, band_hz=band_hz)
    elif band_hz is None:
        t = (start + np.arange(n)) / fs
        lo = hi = recording.read_channels(names, start, stop)
    else:
        t = (start + np.arange(n)) / fs
        _, lo = next(
            bandpass_blocks(recording, names, band_hz, block_samples=n, start=start, stop=stop)
        )
        hi = lo

    height_in = 1.0 + 1.9 * len(names)
    fig, axes = plt.subplots(
        len(names),
        1,
        figsize=(width_px / DPI, height_in),
        sharex=True,
        squeeze=False,
        constrained_layout=True,
    )
    t0, t1 = start / fs, (stop - 1) / fs
    drawn: list[int] = []
    event_list = [e for e in events if e.end_s >= t0 and e.start_s <= t1]
    for j, (name, ax) in enumerate(zip(names, axes[:, 0], strict=True)):
        ch = recording.channel(name)
        if envelope:
            ax.fill_between(t, lo[:, j], hi[:, j], color="C0", lw=0.4, step="mid")
        else:
            ax.plot(t, lo[:, j], color="C0", lw=0.6)
        y0, y1 = float(lo[:, j].min()), float(hi[:, j].max())
        if y0 < 0 < y1:  # oscillating about zero (accelerations, pressures): symmetric
            y1 = max(-y0, y1)
            y0 = -y1
        pad = 0.08 * (y1 - y0) or max(abs(y1), 1.0) * 0.1
        y0, y1 = y0 - pad, y1 + pad
        for e in event_list:
            for d in e.on(name):  # this channel's detection of the event, with the event's id
                if d.end_s < t0 or d.start_s > t1:
                    continue
                color = "C3" if d.kind == "groan" else "C2"
                ax.axvspan(max(d.start_s, t0), min(d.end_s, t1), color=color, alpha=0.2, lw=0)
                ax.text(
                    max(d.start_s, t0),
                    y1 - 0.05 * (y1 - y0),
                    f"{e.id} {d.kind}",
                    fontsize=7,
                    color=color,
                    va="top",
                    ha="left",
                )
                drawn.append(e.id)
        ax.set_ylim(y0, y1)
        ax.set_xlim(t0, t1)
        ax.set_ylabel(f"{name} ({ch.unit or 'raw'})")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    band = f", band {band_hz[0]:g}-{band_hz[1]:g} Hz" if band_hz else ""
    head = title or recording.label
    axes[0, 0].set_title(
        f"{head}{band}" + (" (min/max envelope per pixel)" if envelope else ""), fontsize=9
    )
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=DPI)
    plt.close(fig)
    return {
        "columns": int(len(t)),
        "samples": int(n),
        "envelope": bool(envelope),
        "events": sorted(set(drawn)),
    }
