"""Motion-type / stick-slip frequency maps of a parameter sweep (paper sec. 7, Case II types).

- one swept parameter: stick-slip frequency (Hz) against the parameter,
  each point coloured by its motion type, stick-slip orbits marked by their
  number of stick phases per period (the paper's types I-III of growing
  complexity); points without a frequency (stuck, steady sliding,
  irregular) sit on a strip below the frequency axis;
- two swept parameters: an image over the grid, coloured by the stick-slip
  frequency (Hz, with the value in each cell of small grids) where the
  motion is a stick-slip orbit and by the motion type elsewhere. Frequency
  contours would mislead: coexisting orbit families make the frequency jump
  (e.g. 31 <-> 88 Hz in Case II) between neighbouring cells.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.errors import GroanmeterError
from groanmeter.plots.figure import new_figure, save_figure

TYPE_COLOURS = {
    "stuck": "0.55",
    "steady sliding": "tab:orange",
    "stick-slip": "tab:blue",
    "irregular": "tab:red",
}
ORBIT_MARKERS = {1: "o", 2: "s", 3: "^"}  # stick phases per period; 4+ use "D"


def plot_sweep_map(result, path: str | Path, *, title: str | None = None) -> Path:
    """Write the sweep map of ``result`` (1-D or 2-D) to ``path``; the suffix sets the format.

    ``result`` is a :class:`groanmeter.sim.sweep.SweepResult` (``names``,
    ``axes``, ``label(i)``, ``motion``, ``frequency_hz``,
    ``stick_phases_per_period``, ``spec``).
    """
    if len(result.names) not in (1, 2):
        raise GroanmeterError(
            f"a sweep map shows 1 or 2 swept parameters, this sweep has {len(result.names)} "
            f"({', '.join(result.names)}); its HDF5 data holds the full grid"
        )
    fig = new_figure((9, 5.5), dpi=100)
    ax = fig.subplots()
    if len(result.names) == 1:
        _one_axis(ax, result)
    else:
        _two_axes(fig, ax, result)
    spec = result.spec
    fig.suptitle(
        title
        or f"case {spec.get('case', '?')}, {spec.get('duration_s', '?')} s, "
        f"solver {spec.get('solver', '?')}"
    )
    return save_figure(fig, path)


def _one_axis(ax, result) -> None:
    x = result.axes[0]
    freq = result.frequency_hz
    finite = np.isfinite(freq)
    strip = (np.nanmin(freq) if finite.any() else 1.0) * 0.9 - 2.0
    ax.plot(x[finite], freq[finite], color="0.8", lw=0.8, zorder=1)
    for motion, colour in TYPE_COLOURS.items():
        here = result.motion == motion
        if not here.any():
            continue
        if motion != "stick-slip":
            ax.scatter(x[here], np.full(here.sum(), strip), color=colour, marker="|", s=200,
                       label=motion, zorder=2)  # fmt: skip
            continue
        for k in np.unique(result.stick_phases_per_period[here]):
            sel = here & (result.stick_phases_per_period == k) & finite
            ax.scatter(x[sel], freq[sel], color=colour, marker=ORBIT_MARKERS.get(int(k), "D"),
                       label=f"stick-slip, {k} stick phase(s)/period", zorder=3)  # fmt: skip
    ax.set_xlabel(result.label(0))
    ax.set_ylabel("stick-slip frequency (Hz)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def _two_axes(fig, ax, result) -> None:
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    x, y = result.axes
    freq = result.frequency_hz.T  # rows follow the second parameter
    motion = result.motion.T
    others = [m for m in TYPE_COLOURS if m != "stick-slip" and (motion == m).any()]
    if others:
        codes = np.full(motion.shape, np.nan)
        for k, m in enumerate(others):
            codes[motion == m] = k
        cmap = ListedColormap([TYPE_COLOURS[m] for m in others])
        ax.pcolormesh(x, y, np.ma.masked_invalid(codes), cmap=cmap, vmin=-0.5,
                      vmax=len(others) - 0.5, shading="nearest")  # fmt: skip
    stick_slip = np.where(motion == "stick-slip", freq, np.nan)
    if np.isfinite(stick_slip).any():
        mesh = ax.pcolormesh(x, y, np.ma.masked_invalid(stick_slip), cmap="viridis",
                             shading="nearest")  # fmt: skip
        fig.colorbar(mesh, ax=ax, label="stick-slip frequency (Hz)")
        if len(x) * len(y) <= 400:  # small grids: the number in each cell
            middle = 0.5 * (np.nanmin(stick_slip) + np.nanmax(stick_slip))
            for j, yy in enumerate(y):
                for i, xx in enumerate(x):
                    if np.isfinite(stick_slip[j, i]):
                        ax.text(xx, yy, f"{stick_slip[j, i]:.0f}", ha="center", va="center",
                                fontsize="x-small",
                                color="k" if stick_slip[j, i] > middle else "w")  # fmt: skip
    handles = [Patch(color=TYPE_COLOURS[m], label=m) for m in others]
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize="small", framealpha=0.8)
    ax.set_xlabel(result.label(0))
    ax.set_ylabel(result.label(1))
