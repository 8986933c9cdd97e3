"""Phase-plane plots of a simulated stick-slip motion, like the paper's Fig. 26.

Two panels: (a) slip velocity v = r' - b' (rad/s) against the relative
displacement delta = r - b (rad), where sticking shows as the flat segment
v ~ 0 along which delta stays (nearly) fixed (marked by a dot); (b) rotor velocity r' (rad/s)
against rotor displacement r (rad). Sticking samples are drawn thick in a
second colour, the slip phases thin, so each closed loop of a steady orbit
reads as stick segment + slip arc.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.errors import GroanmeterError
from groanmeter.plots.figure import new_figure, save_figure

SLIP_COLOUR, STICK_COLOUR = "tab:blue", "tab:red"


def _segments(x: np.ndarray, y: np.ndarray, mask: np.ndarray):
    """Runs of consecutive samples where ``mask`` holds, as (x, y) pieces."""
    edges = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [len(mask)]])
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        if hi > lo and mask[lo]:
            yield x[lo:hi], y[lo:hi]


def plot_phase_plane(
    result,
    path: str | Path,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    title: str | None = None,
) -> Path:
    """Write the phase-plane figure of ``result`` over [start_s, end_s] to ``path``.

    Parameters
    ----------
    result : SimResult
        A simulation from any solver: ``time_s``, ``slip_displacement``,
        ``slip_velocity``, ``rotor_angle``, ``rotor_speed``, ``sticking``,
        ``solver``.
    path : str or Path
        Output image; the format follows the suffix (png, pdf, svg).
    start_s, end_s : float, optional
        Time window (s); default the whole record. A window over the last
        orbits shows the steady stick-slip loop of Fig. 26.
    title : str, optional
        Figure title; default names the solver and the window.

    Returns
    -------
    Path
        The written file.
    """
    t = result.time_s
    lo = t[0] if start_s is None else float(start_s)
    hi = t[-1] if end_s is None else float(end_s)
    keep = (t >= lo) & (t <= hi)
    if keep.sum() < 2:
        raise GroanmeterError(f"phase plane window {lo:g}-{hi:g} s holds fewer than two samples")
    delta = result.slip_displacement[keep]
    v = result.slip_velocity[keep]
    r, r_dot = result.rotor_angle[keep], result.rotor_speed[keep]
    stuck = result.sticking[keep]

    fig = new_figure((11, 4.5), dpi=100)
    panels = fig.subplots(1, 2)
    for ax, (x, y, xlabel, ylabel) in zip(
        panels,
        [
            (delta, v, "relative displacement r - b (rad)", "slip velocity r' - b' (rad/s)"),
            (r, r_dot, "rotor displacement r (rad)", "rotor velocity r' (rad/s)"),
        ],
        strict=True,
    ):
        ax.plot(x, y, color=SLIP_COLOUR, lw=0.8, label="slip")
        for k, (xs, ys) in enumerate(_segments(x, y, stuck)):
            ax.plot(
                xs,
                ys,
                color=STICK_COLOUR,
                lw=2.5,
                marker="o" if ax is panels[0] else None,  # a stick is a point in (a)
                markersize=4,
                markevery=[0],
                label="stick" if k == 0 else None,
            )
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    panels[0].axhline(0.0, color="0.5", lw=0.5)
    panels[0].legend(loc="best")
    panels[0].set_title("(a) slip phase plane")
    panels[1].set_title("(b) rotor phase plane")
    fig.suptitle(title or f"{result.solver}: {lo:.3f}-{hi:.3f} s")
    return save_figure(fig, path)
