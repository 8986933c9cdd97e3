"""Figures of the model-vs-measurement reports (``compare``, ``diagnose``), as PNG bytes.

Every function draws the arrays it is handed (nothing here computes
features): phase-averaged cycles overlaid with their residual
(:func:`cycle_png`), time histories side by side (:func:`time_histories_png`),
spectra and band shares (:func:`spectra_png`) and a waterfall
(:func:`waterfall_png`). Lines are thinned to the pixels they cover (the
minimum and maximum of each pixel column, so peaks survive) and the layout
is set once, so a report costs less than the comparison it shows.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np

MEASURED_COLOR = "#1f4e9c"
MODEL_COLORS = ("#d0661c", "#2b8a3e", "#8e44ad", "#7f6000")
#: Pixel width of the figures (dpi x width in inches).
DPI, WIDTH_IN = 100, 10.0


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    _pyplot().close(fig)
    return buffer.getvalue()


def thin(x: np.ndarray, y: np.ndarray, columns: int = int(DPI * WIDTH_IN)):
    """``(x, y)`` reduced to the minimum and maximum of ``y`` per pixel column (peaks
    kept): what a line of more points than pixels shows anyway."""
    if y.size <= 2 * columns:
        return x, y
    edges = np.linspace(0, y.size, columns + 1).astype(int)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    centres = x[np.minimum(edges[:-1], y.size - 1)]
    return np.repeat(centres, 2), np.column_stack([lo, hi]).ravel()


def cycle_png(
    phase: np.ndarray,
    measured: np.ndarray,
    models: Sequence[tuple[str, np.ndarray]],
    *,
    measured_std: np.ndarray | None = None,
    slip_fraction: float = float("nan"),
    title: str = "",
) -> bytes:
    """RMS-normalized cycles: the measured one (with +- its cycle-to-cycle std) and each
    model's (aligned), slip phase shaded; the first model's residual below."""
    plt = _pyplot()
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(WIDTH_IN, 5), sharex=True, height_ratios=(3, 1.2))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.92, bottom=0.1, hspace=0.08)
    for a in (ax, axr):
        if np.isfinite(slip_fraction):
            a.axvspan(0, slip_fraction, color=MEASURED_COLOR, alpha=0.07)
        a.grid(alpha=0.3)
    if measured_std is not None:
        ax.fill_between(
            phase, measured - measured_std, measured + measured_std,
            color=MEASURED_COLOR, alpha=0.15, lw=0, label="measured +- cycle std",
        )  # fmt: skip
    ax.plot(phase, measured, color=MEASURED_COLOR, lw=1.6, label="measured")
    for (label, cycle), color in zip(models, MODEL_COLORS, strict=False):
        ax.plot(phase, cycle, color=color, lw=1.2, label=label)
    ax.set_ylabel("acceleration / cycle RMS")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title, fontsize=10)
    if models:
        axr.plot(phase, measured - models[0][1], color="k", lw=1)
    axr.axhline(0, color="0.5", lw=0.5)
    axr.set_ylabel("measured - model")
    axr.set_xlabel("phase of the stick-slip cycle (0 = slip onset; shaded: slipping)")
    axr.set_xlim(0, 1)
    return _png(fig)


def time_histories_png(
    traces: Sequence[tuple[str, np.ndarray, float]], *, unit: str = "g", title: str = ""
) -> bytes:
    """One panel per ``(label, x, fs_hz)``, time from each trace's start in ms."""
    plt = _pyplot()
    fig, axes = plt.subplots(
        len(traces), 1, figsize=(WIDTH_IN, 1.9 * len(traces) + 0.6), sharex=True
    )
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.14, hspace=0.1)
    axes = np.atleast_1d(axes)
    colors = (MEASURED_COLOR, *MODEL_COLORS)
    for ax, (label, x, fs), color in zip(axes, traces, colors, strict=False):
        t_ms, y = thin(1000.0 * np.arange(x.size) / fs, np.asarray(x, dtype=float))
        ax.plot(t_ms, y, lw=0.7, color=color)
        ax.set_ylabel(f"{label} ({unit})", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time from the first slip onset of the steady part (ms)")
    axes[0].set_title(title, fontsize=10)
    return _png(fig)


def spectra_png(
    spectra: Sequence[tuple[str, np.ndarray, np.ndarray]],
    band_centre_hz: np.ndarray,
    bands: Sequence[tuple[str, np.ndarray]],
    *,
    unit: str = "g",
    max_hz: float = 600.0,
    title: str = "",
) -> bytes:
    """Amplitude spectra ``(label, freqs_hz, amplitude)`` (log) and band shares
    ``(label, shares)`` over ``band_centre_hz`` (%)."""
    plt = _pyplot()
    fig, (ax, axb) = plt.subplots(2, 1, figsize=(WIDTH_IN, 5.5))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.93, bottom=0.09, hspace=0.35)
    colors = (MEASURED_COLOR, *MODEL_COLORS)
    top = 0.0
    for (label, freqs, amplitude), color in zip(spectra, colors, strict=False):
        keep = freqs <= max_hz
        f, a = thin(freqs[keep], amplitude[keep])
        top = max(top, float(np.max(a)) if a.size else 0.0)
        ax.semilogy(f, np.maximum(a, 1e-12), lw=0.7, color=color, label=label)
    if top > 0:  # four decades: what the orders show (a 1e-12 floor would make it slow and empty)
        ax.set_ylim(top * 1e-4, top * 2)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"amplitude ({unit}, peak)")
    ax.set_xlim(0, max_hz)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title, fontsize=10)
    n = max(1, len(bands))
    step = float(np.median(np.diff(band_centre_hz))) if band_centre_hz.size > 1 else 10.0
    width = 0.8 * step / n
    for k, ((label, shares), color) in enumerate(zip(bands, colors, strict=False)):
        axb.bar(
            band_centre_hz + (k - (n - 1) / 2) * width,
            100 * shares,
            width,
            color=color,
            label=label,
        )
    axb.set_xlabel("band centre (Hz)")
    axb.set_ylabel("share of 50-500 Hz (%)")
    axb.legend(fontsize=8)
    axb.grid(alpha=0.3)
    return _png(fig)


def waterfall_png(wf, *, max_hz: float = 600.0, title: str = "") -> bytes:
    """The waterfall and spectrogram of ``groanmeter.plots.waterfall`` as PNG bytes."""
    import tempfile
    from pathlib import Path

    from groanmeter.plots.waterfall import plot_waterfall

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "waterfall.png"
        plot_waterfall(path, wf, max_hz=max_hz, title=title)
        return path.read_bytes()
