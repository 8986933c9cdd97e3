"""Time histories of a simulated stick-slip event, like the paper's Figs. 22-25.

Four stacked panels on one time axis: the normal force Fn (N) with the slip
line Fn_hat = Td/(rb mu_s), the slip velocity r' - b' (rad/s), and the rotor
and caliper accelerations rb theta''/g (g). Sticking intervals are shaded in
every panel. Long records are drawn as per-column min/max envelopes so every
slip impulse stays visible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.io.atomic import atomic_path
from groanmeter.model.system import CALIPER, ROTOR

#: Envelope columns (about the figure width in pixels).
COLUMNS = 1400


def _envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time, value) with min and max of each column interleaved, or the samples as they are."""
    if t.size <= 2 * COLUMNS:
        return t, y
    edges = np.linspace(0, t.size, COLUMNS + 1).astype(int)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    tt = np.repeat(t[edges[:-1]], 2)
    yy = np.column_stack([lo, hi]).ravel()
    return tt, yy


def _stick_spans(t: np.ndarray, sticking: np.ndarray) -> list[tuple[float, float]]:
    change = np.flatnonzero(np.diff(sticking.astype(np.int8))) + 1
    bounds = np.concatenate([[0], change, [sticking.size]])
    return [
        (float(t[a]), float(t[min(b, t.size - 1)]))
        for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        if sticking[a]
    ]


def plot_simulation(result, path: str | Path, *, title: str | None = None) -> Path:
    """Write the time-history figure of a SimResult to ``path`` (format from the suffix).

    Parameters
    ----------
    result : SimResult
        Any solver's result.
    path : str or Path
        Output image (png, pdf, svg), written atomically.
    title : str, optional
        Figure title; default names the forcing and the solver.

    Returns
    -------
    Path
    """
    from matplotlib.figure import Figure

    path = Path(path)
    t = result.time_s
    p = result.system.params
    panels = [
        (result.normal_force_n, "Fn (N)"),
        (result.slip_velocity, "r' - b' (rad/s)"),
        (result.accel_g(ROTOR), "rotor (g)"),
        (result.accel_g(CALIPER), "caliper (g)"),
    ]
    fig = Figure(figsize=(11, 8), dpi=100, layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True)
    spans = _stick_spans(t, result.sticking)
    for ax, (values, label) in zip(axes, panels, strict=True):
        for a, b in spans:
            ax.axvspan(a, b, color="tab:red", alpha=0.12, lw=0)
        ax.plot(*_envelope(t, values), lw=0.6, color="tab:blue")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].axhline(p.slip_line_force_n, color="0.3", ls="--", lw=0.8, label="slip line")
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    forcing = result.system.forcing.describe().get("kind", "")
    fig.suptitle(title or f"{forcing} - {result.solver} solver (shaded: sticking)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png")
    return path
