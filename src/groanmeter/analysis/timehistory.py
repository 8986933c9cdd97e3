"""What a time-history figure shows of a recording: samples, or their min/max per pixel column.

:func:`time_history` reads the channels over a time range (band-passed if
asked) and, when there are more than :data:`RAW_SAMPLES_PER_COLUMN` samples
per column, reduces them block by block to each column's minimum and
maximum (:func:`minmax_envelope`), so a 1 h record never puts millions of
points into a figure and every spike still shows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groanmeter.analysis.filters import bandpass_blocks
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import DEFAULT_BLOCK_SAMPLES, Recording

#: Keep raw samples when there are at most this many per pixel column.
RAW_SAMPLES_PER_COLUMN = 2


@dataclass(frozen=True)
class TimeHistory:
    """Channels over a time range, as samples or per-column min/max.

    Attributes
    ----------
    time_s : (m,) array
        Sample times, or the centre time of each column, s.
    low, high : (m, n_channels) arrays
        Column minimum and maximum in physical units (the same array, the
        samples, when ``envelope`` is False).
    channels, units : tuple of str
        Names and units of the columns of ``low``/``high``.
    envelope : bool
        Whether ``low``/``high`` are per-column min/max.
    start_s, end_s : float
        First and last sample time of the range, s.
    n_samples : int
        Samples per channel in the range.
    band_hz : (lo, hi) or None
        Zero-phase band-pass applied, Hz.
    label : str
        The recording's label (its path).
    """

    time_s: np.ndarray
    low: np.ndarray
    high: np.ndarray
    channels: tuple[str, ...]
    units: tuple[str, ...]
    envelope: bool
    start_s: float
    end_s: float
    n_samples: int
    band_hz: tuple[float, float] | None
    label: str


def time_history(
    recording: Recording,
    *,
    channels: Sequence[str] | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    band_hz: tuple[float, float] | None = None,
    n_columns: int = 1600,
) -> TimeHistory:
    """The channels of ``recording`` over [start_s, end_s] for a figure ``n_columns`` wide.

    Parameters
    ----------
    recording : Recording
    channels : names, optional
        Default every channel.
    start_s, end_s : float, optional
        Time range, s (default the whole record).
    band_hz : (lo, hi), optional
        Zero-phase band-pass in Hz first.
    n_columns : int
        Pixel columns of the figure; more samples than
        ``RAW_SAMPLES_PER_COLUMN * n_columns`` become per-column min/max.
    """
    names = (
        [recording.channels[recording.channel_index(c)].name for c in channels]
        if channels
        else recording.channel_names
    )
    fs = recording.sample_rate_hz
    start = 0 if start_s is None else recording.seconds_to_index(start_s)
    stop = recording.n_samples if end_s is None else recording.seconds_to_index(end_s)
    if stop <= start:
        raise GroanmeterError(f"{recording.label}: empty time range {start_s!r}-{end_s!r} s")
    n = stop - start
    envelope = n > RAW_SAMPLES_PER_COLUMN * n_columns
    if envelope:
        t, lo, hi = minmax_envelope(recording, names, start, stop, n_columns, band_hz=band_hz)
    else:
        t = (start + np.arange(n)) / fs
        if band_hz is None:
            lo = recording.read_channels(names, start, stop)
        else:
            _, lo = next(
                bandpass_blocks(recording, names, band_hz, block_samples=n, start=start, stop=stop)
            )
        hi = lo
    return TimeHistory(
        time_s=t,
        low=lo,
        high=hi,
        channels=tuple(names),
        units=tuple(recording.channel(name).unit for name in names),
        envelope=bool(envelope),
        start_s=start / fs,
        end_s=(stop - 1) / fs,
        n_samples=int(n),
        band_hz=band_hz,
        label=recording.label,
    )


def minmax_envelope(
    recording: Recording,
    channels: Sequence[str],
    start: int,
    stop: int,
    n_columns: int,
    *,
    band_hz: tuple[float, float] | None = None,
    block_samples: int = DEFAULT_BLOCK_SAMPLES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Min and max of each of ``n_columns`` equal bins of samples ``[start, stop)``.

    Returns
    -------
    time_s : (m,) array
        Centre time of each bin, s.
    lo, hi : (m, n_channels) arrays
        Bin minimum and maximum, physical units. ``m <= n_columns``; bins hold
        ``ceil((stop - start) / n_columns)`` samples (the last may hold fewer).
    """
    fs = recording.sample_rate_hz
    per_bin = max(1, math.ceil((stop - start) / max(n_columns, 1)))
    chunk = per_bin * max(1, block_samples // per_bin)
    lows, highs = [], []
    if band_hz is None:
        source = recording.blocks(channels, block_samples=chunk, start=start, stop=stop)
    else:
        source = bandpass_blocks(
            recording, channels, band_hz, block_samples=chunk, start=start, stop=stop
        )
    for _, block in source:
        n_full = len(block) // per_bin
        if n_full:
            shaped = block[: n_full * per_bin].reshape(n_full, per_bin, -1)
            lows.append(shaped.min(axis=1))
            highs.append(shaped.max(axis=1))
        if len(block) > n_full * per_bin:
            rest = block[n_full * per_bin :]
            lows.append(rest.min(axis=0, keepdims=True))
            highs.append(rest.max(axis=0, keepdims=True))
    lo = np.concatenate(lows) if lows else np.zeros((0, len(channels)))
    hi = np.concatenate(highs) if highs else np.zeros((0, len(channels)))
    first = start + np.arange(len(lo)) * per_bin
    last = np.minimum(first + per_bin, stop) - 1
    return (first + last) / 2.0 / fs, lo, hi
