"""Motion-type / stick-slip frequency maps of a parameter sweep (paper sec. 7, Case II types).

- one swept parameter: stick-slip frequency (Hz) against the parameter,
  each point coloured by its motion type, stick-slip orbits marked by their
  number of stick phases per period (the paper's types I-III of growing
  complexity); points without a frequency (stuck, steady sliding,
  irregular) sit on a strip below the frequency axis;
- two swept parameters: an image of the motion types over the grid with
  contour lines of the stick-slip frequency (Hz) where it exists.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.errors import GroanmeterError
from groanmeter.io.atomic import atomic_path
from groanmeter.sim.sweep import MOTION_CODES, SweepResult

TYPE_COLOURS = {
    "stuck": "0.55",
    "steady sliding": "tab:orange",
    "stick-slip": "tab:blue",
    "irregular": "tab:red",
}
ORBIT_MARKERS = {1: "o", 2: "s", 3: "^"}  # stick phases per period; 4+ use "D"


def plot_sweep_map(result: SweepResult, path: str | Path, *, title: str | None = None) -> Path:
    """Write the sweep map of ``result`` (1-D or 2-D) to ``path``; the suffix sets the format."""
    from matplotlib.figure import Figure

    path = Path(path)
    if len(result.names) not in (1, 2):
        raise GroanmeterError(
            f"a sweep map shows 1 or 2 swept parameters, this sweep has {len(result.names)} "
            f"({', '.join(result.names)}); use --data for the full grid"
        )
    fig = Figure(figsize=(9, 5.5), dpi=100, layout="constrained")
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
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png")
    return path


def _one_axis(ax, result: SweepResult) -> None:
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


def _two_axes(fig, ax, result: SweepResult) -> None:
    from matplotlib.colors import BoundaryNorm, ListedColormap

    x, y = result.axes
    codes = result.motion_codes.T.astype(float)  # rows follow the second parameter
    names = sorted(MOTION_CODES, key=MOTION_CODES.get)
    cmap = ListedColormap([TYPE_COLOURS[n] for n in names])
    norm = BoundaryNorm(np.arange(len(names) + 1) - 0.5, cmap.N)
    mesh = ax.pcolormesh(x, y, codes, cmap=cmap, norm=norm, shading="nearest")
    bar = fig.colorbar(mesh, ax=ax, ticks=range(len(names)))
    bar.ax.set_yticklabels(names)
    freq = result.frequency_hz.T
    if np.isfinite(freq).sum() >= 4 and len(x) > 1 and len(y) > 1:
        lines = ax.contour(x, y, np.ma.masked_invalid(freq), colors="k", linewidths=0.8)
        ax.clabel(lines, fmt="%.0f Hz", fontsize="small")
    ax.set_xlabel(result.label(0))
    ax.set_ylabel(result.label(1))
