"""Figures of narrowband and band-limited spectra, like the paper's Figs. 11-14.

One row per channel: the narrowband amplitude spectrum (log amplitude) with
the stick-slip orders marked, and beside it the band-limited mean square
psi_ms(n) as bars at the band centres (paper section 3). The narrowband
line is drawn at the pixel width of its axes (min/max per column), so a
2^18-bin spectrum draws as fast as a short one and keeps its peaks.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from groanmeter.plots.figure import new_figure, plot_line, save_figure


def plot_spectra(
    path: str | Path,
    rows: Sequence[tuple],
    *,
    max_hz: float | None = None,
    title: str = "",
) -> None:
    """Write a PNG (or any matplotlib format by suffix) of spectra, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix picks the format.
    rows : sequence of (Spectrum, BandSpectrum, Orders)
        One figure row per channel (:mod:`groanmeter.analysis.spectra`):
        ``Spectrum`` with ``freqs_hz``, ``amplitude``, ``unit``, ``channel``,
        ``record_s``, ``df_hz``; ``BandSpectrum`` with ``centre_hz``,
        ``upper_hz``, ``mean_square``, ``band_hz``, ``m_bins``; ``Orders`` with
        ``fundamental_hz`` and ``orders`` (``k``, ``frequency_hz``,
        ``amplitude``, ``nominal_hz``, ``discernible``).
    max_hz : float, optional
        Upper frequency limit, Hz; default: just past the highest reported
        order, at least 300 Hz (the paper shows 0-300 Hz).
    title : str
        Figure title.
    """
    fig = new_figure((12, 3.2 * len(rows)), dpi=110)
    axes = fig.subplots(len(rows), 2, squeeze=False)
    for (spec, bands, orders), (ax_nb, ax_band) in zip(rows, axes, strict=True):
        top = max_hz
        if top is None:
            top = max([300.0] + [o.nominal_hz * 1.05 for o in orders.orders])
        keep = (spec.freqs_hz > 0) & (spec.freqs_hz <= top)
        unit = spec.unit or "unit"
        plot_line(ax_nb, spec.freqs_hz[keep], spec.amplitude[keep], lw=0.7, color="C0")
        ax_nb.set_yscale("log")
        for o in orders.orders:
            if o.discernible:
                ax_nb.plot(o.frequency_hz, o.amplitude, "v", color="C3", ms=5)
                ax_nb.annotate(
                    str(o.k),
                    (o.frequency_hz, o.amplitude),
                    textcoords="offset points",
                    xytext=(0, 6),
                    ha="center",
                    fontsize=7,
                    color="C3",
                )
        f0 = orders.fundamental_hz
        head = (
            f"{spec.channel}: f0 = {f0:.2f} Hz ({orders.method})"
            if f0
            else f"{spec.channel}: no orders found"
        )
        ax_nb.set_title(
            f"{head}  (T = {spec.record_s:.4g} s, Hann: resolution {spec.resolution_hz:.3g} Hz, "
            f"bins {spec.df_hz:.3g} Hz zero-padded)",
            fontsize=9,
        )
        ax_nb.set_xlim(0, top)
        if np.any(spec.amplitude[keep] > 0):
            ax_nb.set_ylim(top=4.0 * float(np.max(spec.amplitude[keep])))  # room for labels
        ax_nb.set_xlabel("frequency (Hz)")
        ax_nb.set_ylabel(f"amplitude ({unit}, peak)")
        ax_nb.grid(True, which="both", alpha=0.3)

        inside = bands.upper_hz <= top + bands.band_hz
        values = bands.mean_square[inside]
        positive = values[values > 0]
        bottom = float(positive.min()) / 2 if positive.size else 1e-12
        ax_band.bar(
            bands.centre_hz[inside],
            np.maximum(values, bottom),
            width=0.9 * bands.band_hz,
            bottom=0,
            color="C1",
        )
        ax_band.set_yscale("log")
        ax_band.set_ylim(bottom=bottom)
        ax_band.set_xlim(0, top)
        ax_band.set_title(
            f"band-limited mean square, fb = {bands.band_hz:.2f} Hz (m = {bands.m_bins})",
            fontsize=9,
        )
        ax_band.set_xlabel("band centre frequency (Hz)")
        ax_band.set_ylabel(f"mean square ({unit}$^2$)")
        ax_band.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(fig, path)
