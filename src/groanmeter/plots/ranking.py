"""Events ranked by severity sqrt(Q4), like the paper's Fig. 10.

One subplot per channel: a bar per event, tallest first, height sqrt(Q4)
(unit s^0.5), labelled with the event id; groans and creaks in different
colours.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from groanmeter.errors import GroanmeterError
from groanmeter.plots.figure import new_figure, save_figure


def plot_ranking(path: str | Path, rows: Sequence[dict], *, title: str = "") -> None:
    """Write a bar chart of sqrt(Q4) per event and channel, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix picks the format.
    rows : sequence of dict
        Rows of :func:`groanmeter.analysis.metrics.event_metrics` (keys
        ``event``, ``kind``, ``channel``, ``unit``, ``sqrt_Q4``).
    title : str
    """
    if not rows:
        raise GroanmeterError(f"{path}: no event metrics to rank")
    channels = list(dict.fromkeys(r["channel"] for r in rows))
    fig = new_figure((8, 1.0 + 2.2 * len(channels)), dpi=110)
    axes = fig.subplots(len(channels), 1, squeeze=False)
    for name, ax in zip(channels, axes[:, 0], strict=True):
        mine = sorted((r for r in rows if r["channel"] == name), key=lambda r: -r["sqrt_Q4"])
        colors = ["C3" if r["kind"] == "groan" else "C2" for r in mine]
        ax.bar(range(len(mine)), [r["sqrt_Q4"] for r in mine], color=colors)
        ax.set_xticks(range(len(mine)), [str(r["event"]) for r in mine])
        unit = mine[0]["unit"] or "unit"
        ax.set_ylabel(f"{name}\nsqrt(Q4) ({unit} s$^{{0.5}}$)")
        ax.grid(True, axis="y", alpha=0.3)
    axes[-1, 0].set_xlabel("event (ranked by sqrt(Q4); red groan, green creak)")
    if title:
        axes[0, 0].set_title(title, fontsize=9)
    save_figure(fig, path)
