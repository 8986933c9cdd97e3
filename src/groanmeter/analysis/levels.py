"""Sound levels and the noise class of an event.

For the microphone channels (wheel arch, driver's ear; paper section 3) the
metrics are complemented by

- the sound pressure level ``L = 10 log10(p_ms / p_ref^2)`` dB re
  ``p_ref = 20 uPa`` (:func:`spl_db`),
- the A-weighted level (:func:`laeq_db`) through the IEC 61672-1 A-weighting
  filter (:func:`a_weighting_sos`): the analog poles at 20.598997 Hz (double),
  107.65265 Hz, 737.86223 Hz and 12194.217 Hz (double) and four zeros at 0 Hz,
  mapped to the sample rate by the bilinear transform and normalised to 0 dB
  at 1 kHz (the bilinear transform compresses the response near Nyquist: at
  48 kHz the error stays below 0.1 dB up to about 5 kHz, far above groan),
- a noise class from the dominant frequency (:func:`noise_class`): the
  largest FFT peak above 20 Hz of the (band-passed) event
  (:func:`dominant_frequency_hz`). Brake NVH practice calls low-frequency
  stick-slip noise below about 100 Hz *creep groan*, 100-500 Hz *moan/groan*
  and above 1 kHz *squeal*; 500 Hz-1 kHz is not consistently named and is
  reported as such.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import signal

#: Reference sound pressure, Pa.
P_REF_PA = 20e-6

#: IEC 61672-1 A-weighting pole frequencies, Hz.
A_WEIGHTING_POLES_HZ = (20.598997, 107.65265, 737.86223, 12194.217)

#: Lower search limit of the dominant frequency, Hz (below: engine idle, DC).
DOMINANT_MIN_HZ = 20.0

#: Upper limits (Hz) of the noise classes; above the last: squeal.
CREEP_GROAN_MAX_HZ = 100.0
MOAN_MAX_HZ = 500.0
SQUEAL_MIN_HZ = 1000.0


def spl_db(mean_square_pa2: float | np.ndarray) -> float | np.ndarray:
    """Sound pressure level in dB re 20 uPa of a mean-square pressure (Pa^2).

    A zero mean square gives ``-inf``.
    """
    ms = np.asarray(mean_square_pa2, dtype=float)
    with np.errstate(divide="ignore"):
        level = 10.0 * np.log10(ms / P_REF_PA**2)
    return float(level) if level.ndim == 0 else level


def a_weighting_sos(fs_hz: float) -> np.ndarray:
    """IEC 61672-1 A-weighting as digital second-order sections at ``fs_hz``.

    Bilinear transform of the analog filter
    ``H(s) = k s^4 / ((s + w1)^2 (s + w2) (s + w3) (s + w4)^2)``,
    ``wi = 2 pi fi`` with :data:`A_WEIGHTING_POLES_HZ`, gain set so that
    ``|H| = 1`` (0 dB) at 1 kHz.

    Parameters
    ----------
    fs_hz : float
        Sample rate in Hz (must be above 2 x 12.2 kHz for a meaningful filter).
    """
    return _a_weighting_sos(float(fs_hz)).copy()


@functools.lru_cache(maxsize=16)
def _a_weighting_sos(fs_hz: float) -> np.ndarray:
    if not fs_hz > 2 * A_WEIGHTING_POLES_HZ[3]:
        raise ValueError(
            f"A-weighting needs a sample rate above {2 * A_WEIGHTING_POLES_HZ[3]:.0f} Hz, "
            f"got {fs_hz:g} Hz"
        )
    f1, f2, f3, f4 = A_WEIGHTING_POLES_HZ
    poles = -2 * np.pi * np.array([f1, f1, f2, f3, f4, f4])
    zeros = np.zeros(4)
    z, p, k = signal.bilinear_zpk(zeros, poles, 1.0, fs_hz)
    sos = signal.zpk2sos(z, p, k)
    _, h = signal.sosfreqz(sos, worN=[1000.0], fs=fs_hz)
    sos[0, :3] /= np.abs(h[0])
    return sos


def a_weighting_db(freq_hz: float | np.ndarray, fs_hz: float) -> np.ndarray:
    """Magnitude (dB) of :func:`a_weighting_sos` at the given frequencies."""
    _, h = signal.sosfreqz(a_weighting_sos(fs_hz), worN=np.atleast_1d(freq_hz), fs=fs_hz)
    return 20.0 * np.log10(np.abs(h))


def laeq_db(pressure_pa: np.ndarray, fs_hz: float, *, pre_roll: np.ndarray | None = None) -> float:
    """A-weighted equivalent continuous level L_Aeq (dB(A) re 20 uPa).

    Parameters
    ----------
    pressure_pa : array
        Sound pressure over the averaging time, Pa.
    fs_hz : float
        Sample rate in Hz.
    pre_roll : array, optional
        Samples just before ``pressure_pa`` (Pa); filtered first so that the
        filter has settled when the averaging time begins (as a sound level
        meter that was already running), then discarded.
    """
    x = np.asarray(pressure_pa, dtype=float)
    if x.size == 0:
        return float("nan")
    sos = a_weighting_sos(fs_hz)
    if pre_roll is not None and len(pre_roll):
        y = signal.sosfilt(sos, np.concatenate([np.asarray(pre_roll, float), x]))[-x.size :]
    else:
        y = signal.sosfilt(sos, x)
    return spl_db(float(np.mean(y**2)))


def dominant_frequency_hz(
    x: np.ndarray, fs_hz: float, *, min_hz: float = DOMINANT_MIN_HZ
) -> float | np.ndarray:
    """Frequency (Hz) of the largest Hann-windowed FFT peak above ``min_hz``.

    The signal is zero-padded to at least 2^16 points or 2x its length (a
    frequency step of at most 0.73 Hz at 48 kHz), and a peak that is a local
    maximum is refined by parabolic interpolation of the log magnitude (at most
    half a bin). A window of only a few periods resolves the frequency
    coarsely. NaN for fewer than 3 samples. A 2-D ``x`` (samples x channels)
    is transformed in one call and gives one frequency per column.
    """
    x = np.asarray(x, dtype=float)
    columns = x.reshape(x.shape[0], -1)
    n = columns.shape[0]
    if n < 3:
        found = np.full(columns.shape[1], np.nan)
        return float(found[0]) if x.ndim == 1 else found
    n_fft = 1 << max(16, int(np.ceil(np.log2(2 * n))))
    window = np.hanning(n)[:, None]
    spec = np.abs(np.fft.rfft((columns - columns.mean(axis=0)) * window, n_fft, axis=0))
    freqs = np.fft.rfftfreq(n_fft, 1.0 / fs_hz)
    above = np.flatnonzero(freqs >= min_hz)
    found = np.full(columns.shape[1], np.nan)
    if above.size:
        for j in range(columns.shape[1]):
            found[j] = _refined_peak_hz(spec[:, j], freqs, int(above[np.argmax(spec[above, j])]))
    return float(found[0]) if x.ndim == 1 else found


def _refined_peak_hz(spec: np.ndarray, freqs: np.ndarray, k: int) -> float:
    """Parabolic interpolation of the log magnitude around a local maximum at bin k."""
    is_local_max = 0 < k < spec.size - 1 and spec[k] >= max(spec[k - 1], spec[k + 1])
    if is_local_max and spec[k] > 0:
        a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
        denom = a - 2 * b + c
        shift = float(np.clip(0.5 * (a - c) / denom, -0.5, 0.5)) if denom != 0 else 0.0
        return float(freqs[k] + shift * (freqs[1] - freqs[0]))
    return float(freqs[k])


def noise_class(dominant_frequency_hz: float) -> str:
    """Brake noise class of a dominant frequency in Hz.

    ``"creep groan"`` (< 100 Hz), ``"moan/groan"`` (100-500 Hz),
    ``"unclassified (500 Hz-1 kHz, between groan and squeal)"``,
    ``"squeal"`` (>= 1 kHz), ``"unknown"`` for NaN.
    """
    f = float(dominant_frequency_hz)
    if not np.isfinite(f):
        return "unknown"
    if f < CREEP_GROAN_MAX_HZ:
        return "creep groan"
    if f < MOAN_MAX_HZ:
        return "moan/groan"
    if f < SQUEAL_MIN_HZ:
        return "unclassified (500 Hz-1 kHz, between groan and squeal)"
    return "squeal"
