"""Figures of the model-vs-measurement report (``groanmeter compare``).

Each function returns PNG bytes (matplotlib, Agg backend) so that the report
can embed them and write them beside the HTML:

- :func:`time_histories_png`: measured and simulated acceleration over the
  same span, both starting at their first steady slip onset (the phase of
  two orbits drifts apart after a few cycles, so only the start is aligned);
- :func:`cycle_png`: the RMS-normalized phase-averaged cycles overlaid
  (simulated circularly aligned), the slip phase [0, s) of each shaded, and
  the residual;
- :func:`spectra_png`: narrowband amplitude spectra (paper Figs. 11-12) and
  the normalized 10 Hz band shares (paper Figs. 13-14, 50-500 Hz);
- :func:`waterfall_png`: the waterfall of ``groanmeter.plots.waterfall``.
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import numpy as np

from groanmeter.analysis.waterfall import Waterfall
from groanmeter.compare.discrepancy import Discrepancy
from groanmeter.compare.features import SegmentFeatures

MEASURED_COLOR = "#1f4e9c"
SIMULATED_COLOR = "#d0661c"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    _pyplot().close(fig)
    return buffer.getvalue()


def time_histories_png(
    measured: tuple[np.ndarray, float],
    simulated: tuple[np.ndarray, float],
    *,
    unit: str = "g",
    title: str = "",
) -> bytes:
    """Two time histories, each ``(x, fs_hz)`` starting at its first steady slip onset."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True, constrained_layout=True)
    for ax, (x, fs), label, color in zip(
        axes,
        (measured, simulated),
        ("measured", "model"),
        (MEASURED_COLOR, SIMULATED_COLOR),
        strict=True,
    ):
        t_ms = 1000.0 * np.arange(x.size) / fs
        ax.plot(t_ms, x, lw=0.7, color=color)
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time from the first steady slip onset (ms)")
    axes[0].set_title(title or "time histories aligned at the first slip", fontsize=10)
    return _png(fig)


def cycle_png(
    measured: SegmentFeatures,
    simulated: SegmentFeatures,
    discrepancy: Discrepancy,
    *,
    title: str = "",
) -> bytes:
    """Normalized phase-averaged cycles overlaid, slip phases shaded, residual below."""
    plt = _pyplot()
    fig, (ax, axr) = plt.subplots(
        2, 1, figsize=(10, 5.5), sharex=True, height_ratios=(3, 1.3), constrained_layout=True
    )
    phase = discrepancy.cycle_phase
    ax.axvspan(0, measured.slip_fraction, color=MEASURED_COLOR, alpha=0.08, label="slip (measured)")
    shift = discrepancy.alignment
    lo, hi = shift % 1.0, (shift + simulated.slip_fraction) % 1.0
    spans = [(lo, hi)] if lo <= hi else [(lo, 1.0), (0.0, hi)]
    for i, (a, b) in enumerate(spans):
        ax.axvspan(
            a,
            b,
            ymin=0,
            ymax=0.06,
            color=SIMULATED_COLOR,
            alpha=0.6,
            label=None if i else "slip (model)",
        )
    band = measured.cycle_std / measured.cycle_rms
    ax.fill_between(
        phase,
        discrepancy.measured_cycle - band,
        discrepancy.measured_cycle + band,
        color=MEASURED_COLOR,
        alpha=0.15,
        lw=0,
        label="measured +- cycle std",
    )
    ax.plot(phase, discrepancy.measured_cycle, color=MEASURED_COLOR, lw=1.5, label="measured")
    ax.plot(
        phase, discrepancy.simulated_cycle, color=SIMULATED_COLOR, lw=1.5, label="model (aligned)"
    )
    ax.set_ylabel("acceleration / cycle RMS")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    ax.set_title(
        title
        or (
            f"phase-averaged cycle: measured {measured.frequency_hz:.1f} Hz "
            f"({measured.n_cycles} cycles), model {simulated.frequency_hz:.1f} Hz; "
            f"residual {100 * discrepancy.cycle_residual:.1f} %"
        ),
        fontsize=10,
    )
    axr.axvspan(0, measured.slip_fraction, color=MEASURED_COLOR, alpha=0.08)
    axr.plot(phase, discrepancy.cycle_difference, color="k", lw=1)
    axr.axhline(0, color="0.5", lw=0.5)
    axr.set_ylabel("measured - model")
    axr.set_xlabel("phase (0 = slip onset)")
    axr.set_xlim(0, 1)
    axr.grid(alpha=0.3)
    return _png(fig)


def spectra_png(
    measured: SegmentFeatures, simulated: SegmentFeatures, *, max_hz: float = 600.0, title: str = ""
) -> bytes:
    """Narrowband amplitude spectra (log) and the normalized 10 Hz band shares."""
    plt = _pyplot()
    fig, (ax, axb) = plt.subplots(2, 1, figsize=(10, 6), constrained_layout=True)
    for seg, label, color in (
        (measured, "measured", MEASURED_COLOR),
        (simulated, "model", SIMULATED_COLOR),
    ):
        if seg.spectrum is not None:
            keep = seg.spectrum.freqs_hz <= max_hz
            ax.semilogy(
                seg.spectrum.freqs_hz[keep],
                seg.spectrum.amplitude[keep],
                lw=0.7,
                color=color,
                label=f"{label} (f0 {seg.frequency_hz:.1f} Hz)",
            )
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"amplitude ({measured.spectrum.unit if measured.spectrum else ''}, peak)")
    ax.set_xlim(0, max_hz)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title or "narrowband spectra of the steady part (Hann, df 0.18 Hz)", fontsize=10)
    width = (
        0.4 * float(np.median(np.diff(measured.band_centre_hz)))
        if measured.band_centre_hz.size > 1
        else 4.0
    )
    axb.bar(
        measured.band_centre_hz - width / 2,
        100 * measured.band_share,
        width,
        color=MEASURED_COLOR,
        label="measured",
    )
    sim_share = np.interp(measured.band_centre_hz, simulated.band_centre_hz, simulated.band_share)
    axb.bar(
        measured.band_centre_hz + width / 2,
        100 * sim_share,
        width,
        color=SIMULATED_COLOR,
        label="model",
    )
    axb.set_xlabel("band centre (Hz)")
    axb.set_ylabel("share of 50-500 Hz mean square (%)")
    axb.legend(fontsize=8)
    axb.grid(alpha=0.3)
    return _png(fig)


def waterfall_png(wf: Waterfall, *, max_hz: float = 600.0, title: str = "") -> bytes:
    """The waterfall and spectrogram of ``groanmeter.plots.waterfall`` as PNG bytes."""
    from groanmeter.plots.waterfall import plot_waterfall

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "waterfall.png"
        plot_waterfall(path, wf, max_hz=max_hz, title=title)
        return path.read_bytes()
