"""Campaign figures of a :class:`groanmeter.batch.stats.CampaignStats` (its plain fields)
and of the campaign's diagnoses (plain lists and arrays).

- frequency vs severity: each groan/creak event's stick-slip fundamental
  (Hz) against its severity (e.g. sqrt(Q4), g s^0.5);
- history (VDA 306 style): event severity against recording order, so a
  trend over the campaign (bedding-in, wear, temperature) shows;
- distributions: histograms of fundamental frequency and severity;
- verdicts: how many recordings each diagnose verdict got;
- calibration strips: each calibrated baseline value of every diagnosed
  recording, one panel per parameter, a column and a colour per verdict.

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


#: Strip plot panels per row of the calibration figure.
STRIPS_PER_ROW = 5

#: Colours of the verdicts, in the order they are first given (tab10, cycled).
_VERDICT_COLOURS = (
    "tab:red",
    "tab:blue",
    "tab:green",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)


def verdict_colours(verdicts) -> dict[str, str]:
    """A colour per distinct verdict, in order of first appearance."""
    order = list(dict.fromkeys(verdicts))
    return {v: _VERDICT_COLOURS[i % len(_VERDICT_COLOURS)] for i, v in enumerate(order)}


def verdicts_png(verdicts, counts) -> bytes:
    """Horizontal bars: how many recordings got each verdict (``verdicts[i]``: ``counts[i]``)."""
    fig = new_figure((FIGSIZE_IN[0], max(1.6, 0.45 * len(verdicts) + 1.0)), dpi=DPI)
    ax = fig.add_subplot()
    if len(verdicts):
        colours = verdict_colours(verdicts)
        y = np.arange(len(verdicts))
        ax.barh(y, counts, color=[colours[v] for v in verdicts])
        ax.set_yticks(y, labels=list(verdicts))
        ax.invert_yaxis()
        for yi, n in zip(y, counts, strict=True):
            ax.text(n, yi, f" {n}", va="center", fontsize="small")
    else:
        ax.text(0.5, 0.5, "no recording diagnosed", ha="center", transform=ax.transAxes)
    ax.set_xlabel("recordings")
    ax.set_title("Which effect explains the groan")
    ax.grid(alpha=0.3, axis="x")
    return figure_png(fig)


def calibration_strips_png(names, units, values, verdicts, *, order=None) -> bytes:
    """One strip plot per calibrated parameter: every recording's value, by verdict.

    Parameters
    ----------
    names, units : sequence of str
        The parameters (columns of ``values``) and their units.
    values : (n_recordings, n_names) array
        Calibrated values; NaN where a recording has none (a value the user fixed).
    verdicts : sequence of str
        The verdict of each row: its column of the strip and its colour.
    order : sequence of str, optional
        The verdicts' columns, left to right (and so their colours, as
        :func:`verdicts_png` of the same order draws them); default: as first
        given.
    """
    values = np.asarray(values, dtype=float).reshape(len(verdicts), len(names))
    given = list(dict.fromkeys(verdicts))
    preferred = list(order or ())
    order = [v for v in preferred if v in given] + [v for v in given if v not in preferred]
    colours = verdict_colours(order)
    n_rows = max(1, -(-len(names) // STRIPS_PER_ROW))
    n_cols = max(1, min(len(names), STRIPS_PER_ROW))
    fig = new_figure((FIGSIZE_IN[0] * max(1.0, n_cols / 4), 2.8 * n_rows), dpi=DPI)
    if not len(names) or not len(verdicts):
        ax = fig.add_subplot()
        ax.text(0.5, 0.5, "no calibrated baseline", ha="center", transform=ax.transAxes)
        ax.set_axis_off()
        return figure_png(fig)
    for j, name in enumerate(names):
        ax = fig.add_subplot(n_rows, n_cols, j + 1)
        for k, verdict in enumerate(order):
            column = values[[v == verdict for v in verdicts], j]
            column = column[np.isfinite(column)]
            # evenly spread within the verdict's column (deterministic, no random jitter)
            offsets = np.linspace(-0.25, 0.25, column.size) if column.size > 1 else np.zeros(1)
            ax.scatter(
                k + offsets[: column.size],
                column,
                s=16,
                color=colours[verdict],
                edgecolors="none",
                alpha=0.85,
            )
        ax.set_xticks(
            np.arange(len(order)), labels=order, rotation=45, ha="right", fontsize="x-small"
        )
        ax.set_xlim(-0.6, len(order) - 0.4)
        unit = f" [{units[j]}]" if units[j] else ""
        ax.set_title(f"{name}{unit}", fontsize="small")
        ax.tick_params(axis="y", labelsize="x-small")
        ax.grid(alpha=0.3, axis="y")
    return figure_png(fig)
