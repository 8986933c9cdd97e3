"""Waterfall figure: stacked short-time spectra (paper Fig. 15) and a spectrogram.

The left panel draws each short-time spectrum as a line in a 3-D view,
offset along the time axis, as the paper's waterfall does; the right panel
is the same matrix as a spectrogram image (dB re the largest bin) with the
dominant-frequency track drawn over it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.plots.figure import decimate_minmax, new_figure, save_figure

#: Most short-time spectra drawn as lines in the 3-D panel (every n-th beyond).
MAX_LINES = 60
#: Points per line of the 3-D panel at most (min/max per column beyond).
LINE_COLUMNS = 600


def plot_waterfall(path: str | Path, wf, *, max_hz: float | None = None, title: str = "") -> None:
    """Write the waterfall and spectrogram of ``wf`` to one image, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix picks the format (PNG by default).
    wf : Waterfall
        :class:`groanmeter.analysis.waterfall.Waterfall`: ``times_s``,
        ``freqs_hz``, ``amplitude`` (time x frequency), ``dominant_hz``,
        ``unit``, ``channel``, ``record_s``, ``df_hz``, ``low_cut_hz``.
    max_hz : float, optional
        Upper frequency limit shown, Hz; default the waterfall's full range.
    title : str
    """
    from matplotlib import colormaps

    top = wf.freqs_hz[-1] if max_hz is None else min(max_hz, wf.freqs_hz[-1])
    keep = wf.freqs_hz <= top
    freqs = wf.freqs_hz[keep]
    amp = wf.amplitude[:, keep]
    unit = wf.unit or "unit"

    fig = new_figure((13, 5.2), dpi=110)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    step = max(1, int(np.ceil(wf.times_s.size / MAX_LINES)))
    colors = colormaps["viridis"](np.linspace(0, 1, wf.times_s[::step].size))
    for t, row, color in zip(wf.times_s[::step], amp[::step], colors, strict=True):
        f_line, a_line = decimate_minmax(freqs, row, LINE_COLUMNS)
        ax3.plot(f_line, np.full(f_line.size, t), a_line, lw=0.7, color=color)
    ax3.set_xlim(freqs[0], freqs[-1])
    ax3.set_xlabel("frequency (Hz)")
    ax3.set_ylabel("time (s)")
    ax3.set_zlabel(f"amplitude ({unit}, peak)")
    ax3.view_init(elev=35, azim=-60)
    ax3.set_title(
        f"{wf.channel}: T = {wf.record_s:.4g} s, Hann: resolution {wf.resolution_hz:.3g} Hz "
        f"(bins {wf.df_hz:.3g} Hz, zero-padded), cut-off {wf.low_cut_hz:g} Hz",
        fontsize=9,
    )

    ax = fig.add_subplot(1, 2, 2)
    ref = float(np.max(amp)) if amp.size and np.max(amp) > 0 else 1.0
    with np.errstate(divide="ignore"):
        db = 20.0 * np.log10(np.maximum(amp, ref * 1e-6) / ref)
    half = 0.5 * (wf.times_s[1] - wf.times_s[0]) if wf.times_s.size > 1 else wf.record_s / 2
    mesh = ax.imshow(
        db.T,
        origin="lower",
        aspect="auto",
        extent=(wf.times_s[0] - half, wf.times_s[-1] + half, freqs[0], freqs[-1]),
        vmin=-60,
        vmax=0,
        cmap="magma",
        interpolation="nearest",
    )
    ax.plot(wf.times_s, wf.dominant_line_hz, ".", color="cyan", ms=3, label="dominant line")
    ax.plot(wf.times_s, wf.fundamental_hz, "x", color="lime", ms=4, label="stick-slip fundamental")
    ax.set_ylim(freqs[0], freqs[-1])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("frequency (Hz)")
    ax.set_title(f"spectrogram, dB re {ref:.3g} {unit}", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(mesh, ax=ax, label="dB")
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(fig, path)
