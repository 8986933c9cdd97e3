"""Short-time spectra over an event: waterfall and dominant-frequency track (paper Fig. 15).

The paper builds its waterfall from short records of T = 0.2 s, Hann
window, zero-padded to 2^16 points at 48 kHz (df = 0.732 Hz), with a lower
cut-off of 50 Hz that removes the engine-idle content; through each groan
event the dominant energy stays in a narrow band around 76 Hz.

Each frame is scaled as :func:`groanmeter.analysis.spectra.narrowband`'s
``amplitude``: peak amplitude in the channel's unit (a sine of amplitude A
reads A). At other sample rates the same df is kept (next fast FFT length
>= fs / df). df is the spacing of the zero-padded bins; the resolution is
the Hann window's noise bandwidth 1.5 / T = 7.5 Hz for T = 0.2 s. The matrix
covers ``low_cut_hz`` <= f <= ``max_hz`` only, so its size is n_frames x
(max_hz - low_cut_hz) / df, and frequencies below the cut-off never become
the dominant line.

Two tracks: the stick-slip **fundamental** of each frame
(:func:`groanmeter.analysis.spectra.stick_slip_orders`: its narrowband
series, or its impulse train's rate, so that it agrees with ``detect`` and
``spectrum``), and the **dominant line**, the largest bin above the
cut-off, which for a groan is often a harmonic (152 Hz for a 76 Hz groan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft
from scipy import signal

from groanmeter.analysis.spectra import (
    DEFAULT_SEARCH_HZ,
    fft_length,
    frame_spectra,
    hann_resolution_hz,
    parabolic_peak,
    stick_slip_orders,
)
from groanmeter.errors import GroanmeterError, ParameterError
from groanmeter.io.recording import Recording

#: The paper's waterfall spacing, Hz: 48 kHz zero-padded to 2^16 points.
WATERFALL_DF_HZ = 48000.0 / 2**16
#: Short record length, s (paper T = 0.2 s).
DEFAULT_RECORD_S = 0.2
#: Lower cut-off, Hz (paper: 50 Hz, removes engine idle).
DEFAULT_LOW_CUT_HZ = 50.0
#: Highest frequency kept in the matrix, Hz.
DEFAULT_MAX_HZ = 1000.0
#: Fraction of a record shared with the next one.
DEFAULT_OVERLAP = 0.75
#: Longest window a waterfall covers, s (bounds the matrix in memory).
MAX_WINDOW_S = 120.0
#: Orders scored per frame for its fundamental (the paper's first six).
FRAME_ORDERS = 6


@dataclass(frozen=True)
class Waterfall:
    """Short-time amplitude spectra of one channel.

    Attributes
    ----------
    times_s : (n_frames,) array
        Centre time of each short record in the recording, s.
    freqs_hz : (n_freqs,) array
        Bin frequencies from ``low_cut_hz`` to ``max_hz``, Hz.
    amplitude : (n_frames, n_freqs) array
        Peak amplitude per bin and frame, unit.
    fundamental_hz : (n_frames,) array
        Stick-slip fundamental of each frame, Hz (NaN where none).
    dominant_line_hz : (n_frames,) array
        Frequency of the largest bin above the cut-off, refined by parabolic
        interpolation of the log amplitude, Hz (often a harmonic).
    dominant_line_amplitude : (n_frames,) array
        Its amplitude, unit.
    fs_hz, record_s, overlap, low_cut_hz : float
    n_fft : int
    unit, channel : str
    """

    times_s: np.ndarray
    freqs_hz: np.ndarray
    amplitude: np.ndarray
    fundamental_hz: np.ndarray
    dominant_line_hz: np.ndarray
    dominant_line_amplitude: np.ndarray
    fs_hz: float
    record_s: float
    overlap: float
    low_cut_hz: float
    n_fft: int
    unit: str = ""
    channel: str = ""

    @property
    def df_hz(self) -> float:
        """Spacing of the zero-padded bins fs / n_fft, Hz (not the resolution)."""
        return self.fs_hz / self.n_fft

    @property
    def resolution_hz(self) -> float:
        """Frequency resolution of one frame, Hz: the Hann noise bandwidth, about 1.5 / T."""
        return hann_resolution_hz(self.fs_hz, int(round(self.record_s * self.fs_hz)))

    def track(self) -> list[dict]:
        """One dict per frame: ``time_s``, ``fundamental_hz`` (None where none),
        ``dominant_line_hz`` and its ``amplitude``."""
        return [
            {
                "time_s": float(t),
                "fundamental_hz": float(f0) if np.isfinite(f0) else None,
                "dominant_line_hz": float(f),
                "amplitude": float(a),
            }
            for t, f0, f, a in zip(
                self.times_s,
                self.fundamental_hz,
                self.dominant_line_hz,
                self.dominant_line_amplitude,
                strict=True,
            )
        ]


def waterfall(
    x: np.ndarray,
    fs_hz: float,
    *,
    record_s: float = DEFAULT_RECORD_S,
    resolution_hz: float | None = None,
    overlap: float = DEFAULT_OVERLAP,
    low_cut_hz: float = DEFAULT_LOW_CUT_HZ,
    max_hz: float = DEFAULT_MAX_HZ,
    start_s: float = 0.0,
    unit: str = "",
    channel: str = "",
    search_hz: tuple[float, float] = DEFAULT_SEARCH_HZ,
    rate_hz: float | None = None,
) -> Waterfall:
    """Hann-windowed short-time spectra of ``x`` (paper section 3, Fig. 15).

    Parameters
    ----------
    x : (N,) array
        Samples in physical units; N >= one short record.
    fs_hz : float
        Sample rate, Hz.
    record_s : float
        Short record length T, s (default 0.2 s).
    resolution_hz : float, optional
        Frequency spacing, Hz; default 48000 / 2^16 = 0.732 Hz.
    overlap : float
        Fraction 0 <= overlap < 1 of each record shared with the next
        (default 0.75: a frame every 0.05 s).
    low_cut_hz, max_hz : float
        Frequency range kept and searched for the dominant frequency, Hz
        (default 50-1000 Hz).
    start_s : float
        Time of ``x[0]`` in the recording, s (offsets ``times_s``).
    unit, channel : str
        Carried into the result.
    search_hz : (lo, hi)
        Range searched for each frame's stick-slip fundamental, Hz
        (:func:`groanmeter.analysis.spectra.find_orders`).
    rate_hz : float, optional
        The impulse rate of the event the window holds (Hz), when known.

    Returns
    -------
    Waterfall
    """
    x = np.asarray(x, dtype=float)
    if not 0 <= overlap < 1:
        raise ParameterError(f"{overlap=} must be in [0, 1)")
    if not 0 <= low_cut_hz < max_hz:
        raise ParameterError(f"{low_cut_hz=} and {max_hz=} need 0 <= low_cut < max")
    n_rec = int(round(record_s * fs_hz))
    if n_rec < 4:
        raise ParameterError(f"{record_s=} s is shorter than 4 samples at {fs_hz:g} Hz")
    if x.ndim != 1 or x.size < n_rec:
        raise GroanmeterError(
            f"a waterfall needs at least one {record_s:g} s record ({n_rec} samples), "
            f"got {x.size} samples"
        )
    n_fft = fft_length(fs_hz, WATERFALL_DF_HZ if resolution_hz is None else resolution_hz, n_rec)
    hop = max(1, int(round(n_rec * (1.0 - overlap))))
    starts = np.arange(0, x.size - n_rec + 1, hop)
    df = fs_hz / n_fft
    i_lo = int(np.ceil(low_cut_hz / df - 1e-9))
    i_hi = min(int(np.floor(max_hz / df + 1e-9)), n_fft // 2)
    if i_hi <= i_lo:
        raise ParameterError(f"no bins between {low_cut_hz=} and {max_hz=} Hz")
    amplitude, fundamental_hz = _frames(
        x,
        fs_hz,
        starts,
        n_rec,
        n_fft,
        (i_lo, i_hi),
        unit=unit,
        search_hz=search_hz,
        rate_hz=rate_hz,
    )
    freqs = np.arange(i_lo, i_hi + 1) * df
    dominant_hz, dominant_amp = _dominant_lines(amplitude, freqs, df)
    return Waterfall(
        times_s=start_s + (starts + n_rec / 2) / fs_hz,
        freqs_hz=freqs,
        amplitude=amplitude,
        fundamental_hz=fundamental_hz,
        dominant_line_hz=dominant_hz,
        dominant_line_amplitude=dominant_amp,
        fs_hz=float(fs_hz),
        record_s=n_rec / fs_hz,
        overlap=float(overlap),
        low_cut_hz=float(low_cut_hz),
        n_fft=n_fft,
        unit=unit,
        channel=channel,
    )


def _frames(x, fs_hz, starts, n_rec, n_fft, bins, *, unit, search_hz, rate_hz):
    """Each frame's amplitude spectrum over ``bins`` (i_lo..i_hi) and its fundamental (Hz).

    The frames' FFTs (and their envelopes' FFTs) come in batches of frames,
    reused for each frame's :func:`stick_slip_orders`; NaN where a frame has
    no fundamental.
    """
    i_lo, i_hi = bins
    window = signal.get_window("hann", n_rec, fftbins=False)
    gain = 2.0 / float(np.sum(window))
    amplitude = np.empty((starts.size, i_hi - i_lo + 1))
    fundamental_hz = np.full(starts.size, np.nan)
    # bins the fundamental's search reads: FRAME_ORDERS orders of the search range
    # and the running-median floor beyond them
    f_top = FRAME_ORDERS * search_hz[1] * 1.05 + max(20.0, 8 * hann_resolution_hz(fs_hz, n_rec))
    chunk = max(1, 2**24 // n_fft)  # frames per FFT call: bounds the complex buffer
    for c0 in range(0, starts.size, chunk):
        idx = starts[c0 : c0 + chunk, None] + np.arange(n_rec)[None, :]
        frames = x[idx]
        spec = sp_fft.rfft(frames * window, n=n_fft, axis=1)
        amplitude[c0 : c0 + chunk] = gain * np.abs(spec[:, i_lo : i_hi + 1])
        envelopes = np.abs(signal.hilbert(frames - frames.mean(axis=1, keepdims=True), axis=1))
        envelopes -= envelopes.mean(axis=1, keepdims=True)
        pairs = zip(
            frame_spectra(frames, fs_hz, n_fft, f_top, unit=unit, transform=spec),
            frame_spectra(envelopes, fs_hz, n_fft, f_top, unit=unit),
            strict=True,
        )
        for j, (lines, envelope) in enumerate(pairs, start=c0):
            orders = stick_slip_orders(
                frames[j - c0],
                lines,
                search_hz=search_hz,
                n_orders=FRAME_ORDERS,
                n_score=FRAME_ORDERS,
                rate_hz=rate_hz,
                envelope=envelope,
            )
            if orders.fundamental_hz is not None:
                fundamental_hz[j] = orders.fundamental_hz
    return amplitude, fundamental_hz


def _dominant_lines(amplitude: np.ndarray, freqs: np.ndarray, df: float) -> tuple:
    """Each frame's largest line: frequency (Hz, interpolated) and amplitude."""
    dominant_hz = np.empty(len(amplitude))
    dominant_amp = np.empty(len(amplitude))
    tiny = 1e-300
    for j, row in enumerate(amplitude):
        i = int(np.argmax(row))
        offset, log_peak = parabolic_peak(np.log(np.maximum(row, tiny)), i)
        dominant_hz[j] = freqs[i] + offset * df
        dominant_amp[j] = np.exp(log_peak)
    return dominant_hz, dominant_amp


def recording_waterfall(
    recording: Recording,
    channel: str | int,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    **options,
) -> Waterfall:
    """:func:`waterfall` of one channel over ``[start_s, end_s)``, reading only that slice.

    Defaults to the whole record. Windows longer than :data:`MAX_WINDOW_S`
    (120 s) are refused so the matrix stays bounded in memory.
    """
    start = 0.0 if start_s is None else float(start_s)
    end = recording.duration_s if end_s is None else min(float(end_s), recording.duration_s)
    if start < 0 or not end > start:
        raise GroanmeterError(
            f"{recording.label}: window {start:g}-{end:g} s is empty or outside the record "
            f"(0-{recording.duration_s:g} s)"
        )
    if end - start > MAX_WINDOW_S:
        raise GroanmeterError(
            f"{recording.label}: window of {end - start:g} s is longer than {MAX_WINDOW_S:g} s; "
            "choose an event or a shorter start-end window"
        )
    ch = recording.channel(channel)
    first = recording.seconds_to_index(start)
    x = recording.read(channel, first, recording.seconds_to_index(end))
    try:
        return waterfall(
            x,
            recording.sample_rate_hz,
            start_s=first / recording.sample_rate_hz,
            unit=ch.unit,
            channel=ch.name,
            **options,
        )
    except GroanmeterError as exc:
        raise GroanmeterError(f"{recording.label}: {exc}") from None


def write_waterfall_hdf5(wf: Waterfall, path: str) -> None:
    """Write the matrix and track to HDF5 atomically.

    Datasets ``times_s``, ``freqs_hz``, ``amplitude`` (n_frames x n_freqs, in
    ``unit``), ``fundamental_hz`` (NaN where none), ``dominant_line_hz``,
    ``dominant_line_amplitude``; attributes ``fs_hz``, ``record_s``,
    ``overlap``, ``low_cut_hz``, ``n_fft``, ``df_hz`` (bin spacing),
    ``resolution_hz``, ``unit``, ``channel``.
    """
    import h5py

    from groanmeter.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as fh:
            for name in (
                "times_s",
                "freqs_hz",
                "fundamental_hz",
                "dominant_line_hz",
                "dominant_line_amplitude",
            ):
                fh.create_dataset(name, data=getattr(wf, name))
            ds = fh.create_dataset("amplitude", data=wf.amplitude, compression="gzip")
            ds.attrs["unit"] = wf.unit
            for name in (
                "fs_hz",
                "record_s",
                "overlap",
                "low_cut_hz",
                "n_fft",
                "df_hz",
                "resolution_hz",
            ):
                fh.attrs[name] = getattr(wf, name)
            fh.attrs["unit"] = wf.unit
            fh.attrs["channel"] = wf.channel
