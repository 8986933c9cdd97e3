"""Zero-phase band-pass filters for the Q1-Q4 metrics and detection.

The paper (section 7, discussion of Table 1 and Fig. 10) suggests band-pass
filtering, e.g. 50-250 Hz, before computing the time-domain metrics Q1-Q4 of
docs/model.md section 1.2, so that engine idle (below 50 Hz) and background noise do
not dominate the sound-pressure metrics. The filter must not move the event in
time (Q3 is the time from the first to the last significant spike), so it is
applied forward and backward (zero phase):

- design: a Butterworth of order ``order`` (default 4) as second-order
  sections (``scipy.signal.butter(..., output="sos")``); a band ``(0, hi)`` is
  a low-pass and a band whose upper edge reaches the Nyquist frequency is a
  high-pass;
- application: ``scipy.signal.sosfiltfilt``, i.e. the magnitude response
  squared (an 8th-order roll-off for ``order=4``, -6 dB at the band edges)
  and zero phase.

For records too long to hold in memory, :func:`bandpass_blocks` filters block
by block, each block read with a margin of ``filter_margin_samples`` on both
sides (long enough for the filter's impulse response to decay to 1e-6 of its
peak) and the margins cut off again, which matches filtering the whole array
to within that tolerance.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Iterator, Sequence

import numpy as np
from scipy import signal

from groanmeter.errors import ParameterError, RecordingError
from groanmeter.io.recording import DEFAULT_BLOCK_SAMPLES, Recording

log = logging.getLogger(__name__)

#: Butterworth order of one pass; forward-backward doubles the roll-off.
DEFAULT_ORDER = 4

#: Relative level at which the impulse response counts as decayed (margins).
MARGIN_TOLERANCE = 1e-6

#: Lowest non-zero band edge as a fraction of the sample rate (0.48 Hz at 48 kHz):
#: the filter's impulse response, and so the block margin, lasts ~60 / edge seconds,
#: and a Butterworth section that close to 0 Hz is numerically meaningless.
MIN_EDGE_FRACTION = 1e-5


def check_band(fs_hz: float, band_hz: tuple[float, float]) -> tuple[float, float]:
    """``(lo, hi)`` in Hz, checked against the sample rate ``fs_hz``.

    An upper edge at or above the Nyquist frequency makes the band a
    high-pass at ``lo``; a warning says so (once per sample rate and band).

    Raises
    ------
    ParameterError
        The band is not ``0 <= lo < hi`` (finite), starts at or above the
        Nyquist frequency, covers 0 Hz to Nyquist (nothing to filter), or
        has a non-zero edge below :data:`MIN_EDGE_FRACTION` of the sample rate.
    """
    lo, hi = float(band_hz[0]), float(band_hz[1])
    text = f"band {lo:g}-{hi:g} Hz"
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ParameterError(f"{text} needs 0 <= lo < hi, both finite")
    nyquist = fs_hz / 2.0
    if lo >= nyquist:
        raise ParameterError(
            f"{text} starts at or above the Nyquist frequency {nyquist:g} Hz "
            f"(sample rate {fs_hz:g} Hz)"
        )
    if lo <= 0 and hi >= nyquist:
        raise ParameterError(
            f"{text} covers 0 Hz to the Nyquist frequency {nyquist:g} Hz: nothing to filter"
        )
    lowest = MIN_EDGE_FRACTION * fs_hz
    low_edges = [edge for edge in (lo, hi if hi < nyquist else None) if edge]
    if any(edge < lowest for edge in low_edges):
        raise ParameterError(
            f"{text}: a band edge must be 0 or at least {lowest:.3g} Hz at {fs_hz:g} Hz "
            f"({MIN_EDGE_FRACTION:g} of the sample rate)"
        )
    if hi >= nyquist:
        _warn_high_pass(fs_hz, lo, hi)
    return lo, hi


@functools.lru_cache(maxsize=64)
def _warn_high_pass(fs_hz: float, lo: float, hi: float) -> None:
    log.warning(
        "band %g-%g Hz reaches the Nyquist frequency %g Hz: filtering with a %g Hz high-pass",
        lo,
        hi,
        fs_hz / 2.0,
        lo,
    )


def check_recording_band(
    recording: Recording, band_hz: tuple[float, float] | None
) -> tuple[float, float] | None:
    """:func:`check_band` at the recording's sample rate; the error names the file."""
    if band_hz is None:
        return None
    try:
        return check_band(recording.sample_rate_hz, band_hz)
    except ParameterError as exc:
        raise RecordingError(recording.path, str(exc)) from None


def design_bandpass(
    fs_hz: float, band_hz: tuple[float, float], *, order: int = DEFAULT_ORDER
) -> np.ndarray:
    """Second-order sections of a Butterworth band-pass.

    Parameters
    ----------
    fs_hz : float
        Sample rate in Hz.
    band_hz : (float, float)
        Lower and upper -3 dB edge (of one pass) in Hz. ``lo <= 0`` gives a
        low-pass at ``hi``; ``hi >= fs_hz / 2`` gives a high-pass at ``lo``.
    order : int
        Butterworth order of one pass (the band-pass has ``2 * order`` poles).

    Returns
    -------
    sos : ndarray (n_sections, 6)

    Raises
    ------
    ParameterError
        The band is not accepted by :func:`check_band`, or ``order < 1``.
    """
    lo, hi = check_band(fs_hz, band_hz)
    nyquist = fs_hz / 2.0
    if order < 1:
        raise ParameterError(f"filter order {order} must be >= 1")
    if lo <= 0:
        return signal.butter(order, hi, btype="lowpass", fs=fs_hz, output="sos")
    if hi >= nyquist:
        return signal.butter(order, lo, btype="highpass", fs=fs_hz, output="sos")
    return signal.butter(order, [lo, hi], btype="bandpass", fs=fs_hz, output="sos")


def bandpass(
    x: np.ndarray,
    fs_hz: float,
    band_hz: tuple[float, float],
    *,
    order: int = DEFAULT_ORDER,
    axis: int = 0,
) -> np.ndarray:
    """Zero-phase Butterworth band-pass of ``x`` (forward-backward, ``sosfiltfilt``).

    Parameters
    ----------
    x : array
        Samples (any unit; the output has the same unit).
    fs_hz : float
        Sample rate in Hz.
    band_hz : (float, float)
        Pass band in Hz, see :func:`design_bandpass`.
    order : int
        Order of one pass; the applied magnitude is that of ``2 * order``.
    axis : int
        Time axis.

    Returns
    -------
    ndarray, same shape as ``x``
        Filtered samples with zero phase shift. Arrays too short for
        ``sosfiltfilt``'s default edge padding are padded as far as they allow.
    """
    x = np.asarray(x, dtype=float)
    sos = design_bandpass(fs_hz, band_hz, order=order)
    n = x.shape[axis]
    if n == 0:
        return x.copy()
    default_pad = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    return signal.sosfiltfilt(sos, x, axis=axis, padlen=min(default_pad, n - 1))


def filter_margin_samples(
    fs_hz: float, band_hz: tuple[float, float], *, order: int = DEFAULT_ORDER
) -> int:
    """Samples after which the filter's impulse response has decayed to 1e-6.

    Used as the overlap margin on both sides of a block in
    :func:`bandpass_blocks`.
    """
    return _margin(float(fs_hz), (float(band_hz[0]), float(band_hz[1])), int(order))


@functools.lru_cache(maxsize=64)
def _margin(fs_hz: float, band_hz: tuple[float, float], order: int) -> int:
    sos = design_bandpass(fs_hz, band_hz, order=order)
    slowest_hz = band_hz[0] if band_hz[0] > 0 else band_hz[1]
    n = max(64, math.ceil(fs_hz * 60.0 / slowest_hz))
    impulse = np.zeros(n)
    impulse[0] = 1.0
    h = np.abs(signal.sosfilt(sos, impulse))
    above = np.flatnonzero(h > MARGIN_TOLERANCE * h.max())
    return int(above[-1] + 1)


def bandpass_blocks(
    recording: Recording,
    channels: Sequence[str | int] | None,
    band_hz: tuple[float, float],
    *,
    block_samples: int = DEFAULT_BLOCK_SAMPLES,
    start: int = 0,
    stop: int | None = None,
    order: int = DEFAULT_ORDER,
) -> Iterator[tuple[int, np.ndarray]]:
    """Zero-phase band-pass of a long record, block by block.

    Each block ``[first, first + block_samples)`` of ``[start, stop)`` is read
    with ``filter_margin_samples`` extra samples on both sides (clipped to the
    record, so the margins may come from outside ``[start, stop)``), filtered
    with :func:`bandpass` and trimmed back. Memory stays at a few blocks
    whatever the record length.

    Yields
    ------
    (first_sample_index, block) : (int, ndarray (n, n_channels))
        Filtered samples in physical units.
    """
    if block_samples < 1:
        raise ParameterError(f"block of {block_samples} samples: must be >= 1")
    check_recording_band(recording, band_hz)
    margin = filter_margin_samples(recording.sample_rate_hz, band_hz, order=order)
    stop = recording.n_samples if stop is None else min(int(stop), recording.n_samples)
    for first in range(max(int(start), 0), stop, block_samples):
        last = min(first + block_samples, stop)
        lo = max(first - margin, 0)
        hi = min(last + margin, recording.n_samples)
        raw = recording.read_channels(channels, lo, hi)
        filtered = bandpass(raw, recording.sample_rate_hz, band_hz, order=order, axis=0)
        yield first, filtered[first - lo : first - lo + (last - first)]


def read_filtered(
    recording: Recording,
    channels: Sequence[str | int] | None,
    start: int,
    stop: int,
    band_hz: tuple[float, float] | None,
    *,
    order: int = DEFAULT_ORDER,
) -> np.ndarray:
    """Samples ``[start, stop)`` (n, n_channels), band-passed when ``band_hz`` is given.

    The filter sees ``filter_margin_samples`` of context on both sides, so a
    short event window is filtered as it would be inside the whole record.
    """
    if band_hz is None:
        return recording.read_channels(channels, start, stop)
    if stop <= start:
        return recording.read_channels(channels, start, stop)
    _, block = next(
        bandpass_blocks(
            recording,
            channels,
            band_hz,
            block_samples=stop - start,
            start=start,
            stop=stop,
            order=order,
        )
    )
    return block
