"""Campaign figures of a :class:`groanmeter.batch.stats.CampaignStats` (its plain fields).

- frequency vs severity: each groan/creak event's stick-slip fundamental
  (Hz) against its severity (e.g. sqrt(Q4), g s^0.5);
- history (VDA 306 style): event severity against recording order, so a
  trend over the campaign (bedding-in, wear, temperature) shows;
- distributions: histograms of fundamental frequency and severity.

Each function returns PNG bytes (:func:`groanmeter.plots.figure.figure_png`),
so the HTML report can embed them and a caller can also write them to a file.
"""

from __future__ import annotations

import numpy as np

from groanmeter.plots.figure import figure_png, new_figure

#: Figure size, inches, and resolution, dots per inch, of every campaign figure.
FIGSIZE_IN = (7.0, 3.6)
DPI = 110

_KIND_STYLE = {"groan": ("tab:red", "o"), "creak": ("tab:blue", "^")}


def _severity_label(stats) -> str:
    sev = stats.severity
    unit = f" [{sev['unit']}]" if sev.get("unit") else ""
    return f"{sev['metric']} on {sev['channel']}{unit}"


def frequency_severity_png(stats) -> bytes:
    """Scatter of fundamental frequency (Hz) against severity, by event kind."""
    fig = new_figure(FIGSIZE_IN, dpi=DPI)
    ax = fig.add_subplot()
    for kind, (colour, marker) in _KIND_STYLE.items():
        points = [
            (h["fundamental_hz"], h["severity"])
            for h in stats.history
            if h["kind"] == kind and h["fundamental_hz"] is not None
        ]
        if points:
            f_hz, sev = np.array(points).T
            ax.scatter(f_hz, sev, c=colour, marker=marker, s=18, label=f"{kind} ({len(points)})")
    ax.set_xlabel("stick-slip fundamental [Hz]")
    ax.set_ylabel(_severity_label(stats))
    ax.set_title("Frequency vs severity")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
    else:
        ax.text(0.5, 0.5, "no events with a fundamental", ha="center", transform=ax.transAxes)
    return figure_png(fig)


def history_png(stats) -> bytes:
    """Event severity against recording order (VDA 306-style history chart)."""
    fig = new_figure(FIGSIZE_IN, dpi=DPI)
    ax = fig.add_subplot()
    for kind, (colour, marker) in _KIND_STYLE.items():
        points = [(h["recording_index"], h["severity"]) for h in stats.history if h["kind"] == kind]
        if points:
            index, sev = np.array(points, dtype=float).T
            ax.scatter(index, sev, c=colour, marker=marker, s=18, label=kind)
    failed = [r["index"] for r in stats.recordings if r["status"] != "ok"]
    for index in failed:
        ax.axvline(index, color="grey", alpha=0.3, lw=1)
    from matplotlib.ticker import MaxNLocator

    ax.set_xlim(-0.5, max(len(stats.recordings) - 0.5, 0.5))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("recording (campaign order)" + ("; grey: failed" if failed else ""))
    ax.set_ylabel(_severity_label(stats))
    ax.set_title("Severity history")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
    return figure_png(fig)


def distributions_png(stats) -> bytes:
    """Histograms of the fundamental frequency and the severity of groan/creak events."""
    fig = new_figure(FIGSIZE_IN, dpi=DPI)
    panels = (
        ("fundamental_hz", "stick-slip fundamental [Hz]"),
        ("severity", _severity_label(stats)),
    )
    for i, (key, label) in enumerate(panels):
        ax = fig.add_subplot(1, 2, i + 1)
        hist = stats.distributions.get(key, {}).get("histogram")
        if hist:
            edges = np.asarray(hist["edges"])
            ax.bar(edges[:-1], hist["counts"], width=np.diff(edges), align="edge", color="tab:gray")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", transform=ax.transAxes)
        ax.set_xlabel(label)
        ax.set_ylabel("events")
        ax.grid(alpha=0.3)
    return figure_png(fig)
