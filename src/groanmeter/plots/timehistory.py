"""Time histories with the detected events shaded, like the paper's Fig. 5.

One subplot per channel (physical unit on the y axis, time in s on a shared
x axis), every event shaded over [start_s, end_s] and labelled with its id
and kind. It draws a :class:`groanmeter.analysis.timehistory.TimeHistory`:
the samples, or for a long record their min/max per pixel column as a band.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from groanmeter.plots.figure import new_figure, save_figure

#: Default figure width in pixels (also the number of envelope columns).
WIDTH_PX = 1600

DPI = 100


def plot_time_history(
    path: str | Path,
    history,
    *,
    events: Iterable = (),
    width_px: int = WIDTH_PX,
    title: str = "",
) -> dict:
    """Write a figure of the channels' time histories with events shaded, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix picks the format (PNG, SVG, PDF).
    history : TimeHistory
        What to draw (:func:`groanmeter.analysis.timehistory.time_history`):
        ``time_s``, ``low``/``high`` per channel, ``channels``, ``units``,
        ``envelope``, ``start_s``/``end_s``, ``n_samples``, ``band_hz``,
        ``label``.
    events : iterable of Event
        Objects with ``id`` and ``on(channel)`` (an event's detections per channel,
        each with ``kind``, ``start_s``, ``end_s``): each detection is shaded on its
        channel's subplot and labelled with the event's id and its kind.
    width_px : int
        Figure width in pixels.
    title : str
        Default: the recording's label.

    Returns
    -------
    dict
        ``columns`` (points drawn per channel), ``samples`` (in the range),
        ``envelope`` (bool), ``events`` (ids drawn).
    """
    h = history
    names = h.channels
    fig = new_figure((width_px / DPI, 1.0 + 1.9 * len(names)), dpi=DPI)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    t0, t1 = h.start_s, h.end_s
    drawn: list[int] = []
    event_list = [e for e in events if e.end_s >= t0 and e.start_s <= t1]
    for j, (name, unit, ax) in enumerate(zip(names, h.units, axes, strict=True)):
        lo, hi = h.low[:, j], h.high[:, j]
        if h.envelope:
            ax.fill_between(h.time_s, lo, hi, color="C0", lw=0.4, step="mid")
        else:
            ax.plot(h.time_s, lo, color="C0", lw=0.6)
        y0, y1 = float(lo.min()), float(hi.max())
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
        ax.set_ylabel(f"{name} ({unit or 'raw'})")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    band = f", band {h.band_hz[0]:g}-{h.band_hz[1]:g} Hz" if h.band_hz else ""
    envelope = " (min/max envelope per pixel)" if h.envelope else ""
    axes[0].set_title(f"{title or h.label}{band}{envelope}", fontsize=9)
    save_figure(fig, path)
    return {
        "columns": int(len(h.time_s)),
        "samples": int(h.n_samples),
        "envelope": bool(h.envelope),
        "events": sorted(set(drawn)),
    }
