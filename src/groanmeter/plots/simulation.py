"""Time histories of a simulated stick-slip event, like the paper's Figs. 22-25.

Four stacked panels on one time axis: the normal force Fn (N) with the slip
line Fn_hat = Td/(rb mu_s), the slip velocity r' - b' (rad/s), and the rotor
and caliper accelerations rb theta''/g (g). Sticking intervals are shaded in
every panel. Lines are drawn at the pixel width of their axes (min/max per
column), so every slip impulse stays visible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.plots.figure import new_figure, plot_line, save_figure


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
        Any solver's result: ``time_s``, ``sticking``, ``channel_data()``
        with ``CHANNELS`` (normal_force, slip_velocity, rotor, caliper),
        ``system.params.slip_line_force_n``, ``system.forcing``, ``solver``.
    path : str or Path
        Output image (png, pdf, svg), written atomically.
    title : str, optional
        Figure title; default names the forcing and the solver.

    Returns
    -------
    Path
    """
    t = result.time_s
    data = dict(zip((c.name for c in result.CHANNELS), result.channel_data().T, strict=True))
    panels = [
        (data["normal_force"], "Fn (N)"),
        (data["slip_velocity"], "r' - b' (rad/s)"),
        (data["rotor"], "rotor (g)"),
        (data["caliper"], "caliper (g)"),
    ]
    fig = new_figure((11, 8), dpi=100)
    axes = fig.subplots(len(panels), 1, sharex=True)
    spans = _stick_spans(t, result.sticking)
    for ax, (values, label) in zip(axes, panels, strict=True):
        for a, b in spans:
            ax.axvspan(a, b, color="tab:red", alpha=0.12, lw=0)
        plot_line(ax, t, values, lw=0.6, color="tab:blue")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    slip_line_n = result.system.params.slip_line_force_n
    axes[0].axhline(slip_line_n, color="0.3", ls="--", lw=0.8, label="slip line")
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    forcing = result.system.forcing.describe().get("kind", "")
    fig.suptitle(title or f"{forcing} - {result.solver} solver (shaded: sticking)")
    return save_figure(fig, path)
