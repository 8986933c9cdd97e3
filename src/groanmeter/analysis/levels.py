"""Sound levels and the noise class of an event.

For the microphone channels (wheel arch, driver's ear; paper section 3) the
metrics are complemented by

- the sound pressure level ``L = 10 log10(p_ms / p_ref^2)`` dB re
  ``p_ref = 20 uPa`` (:func:`spl_db`),
- the A-weighted level (:func:`laeq_db`) through the IEC 61672-1 A-weighting
  filter (:func:`a_weighting_sos`), a causal IIR filter (second-order
  sections, so it streams block by block with its state carried) whose
  magnitude follows the analog A-weighting ``R_A(f)`` normalised to 0 dB at
  1 kHz (:func:`a_weighting_analog_db`). From 10 Hz up, the largest
  deviation is 0.01 dB to 16 kHz and 0.03 dB to 20 kHz at 48 kHz, 0.002 dB to
  20 kHz at 88.2 and 96 kHz, and 0.03 dB to 16 kHz and 0.09 dB to 20 kHz at
  44.1 kHz; at rates below 42 kHz up to 0.17 dB near 0.95 x Nyquist. The
  design is described in :func:`a_weighting_sos`,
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

from groanmeter.errors import ParameterError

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


def a_weighting_analog_db(freq_hz: float | np.ndarray) -> np.ndarray:
    """IEC 61672-1 analog A-weighting (dB) at the given frequencies.

    ``20 log10(R_A(f) / R_A(1 kHz))`` with
    ``R_A(f) = f4^2 f^4 / ((f^2 + f1^2) sqrt((f^2 + f2^2)(f^2 + f3^2)) (f^2 + f4^2))``
    and ``f1..f4`` the :data:`A_WEIGHTING_POLES_HZ`: 0 dB at 1 kHz, and -1.1 dB
    and -6.6 dB at the exact base-10 frequencies behind the nominal 8 and
    16 kHz (7943 and 15849 Hz) as in the IEC table. ``-inf`` at 0 Hz.
    """
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    with np.errstate(divide="ignore"):
        return _a_weighting_analog_db(f) - _a_weighting_analog_db(np.array([1000.0]))


def _a_weighting_analog_db(f: np.ndarray) -> np.ndarray:
    f1, f2, f3, f4 = A_WEIGHTING_POLES_HZ
    f2_ = f * f
    r_a = f4**2 * f2_**2 / ((f2_ + f1**2) * np.sqrt((f2_ + f2**2) * (f2_ + f3**2)) * (f2_ + f4**2))
    return 20.0 * np.log10(r_a)


def a_weighting_sos(fs_hz: float) -> np.ndarray:
    """IEC 61672-1 A-weighting as digital second-order sections at ``fs_hz``.

    The analog filter is
    ``H(s) = k s^4 / ((s + w1)^2 (s + w2) (s + w3) (s + w4)^2)``,
    ``wi = 2 pi fi`` with :data:`A_WEIGHTING_POLES_HZ`. Its digital version
    is built in two parts and normalised to ``|H| = 1`` (0 dB) at 1 kHz:

    - the four zeros at 0 Hz and the poles at 20.6 Hz (double), 107.7 Hz and
      737.9 Hz by the bilinear transform; these lie far below Nyquist, where
      its frequency warping is negligible;
    - the 12.2 kHz double pole, where the bilinear transform fails (it puts
      a double zero at Nyquist: the whole filter was 0.5 dB low at 8 kHz and
      6.4 dB low at 16 kHz at 48 kHz), by its exact image
      ``exp(-w4 / fs_hz)`` (matched z-transform, double) over a 4th-order
      minimum-phase FIR numerator fitted so that the magnitude of the whole
      filter matches :func:`a_weighting_analog_db` from 10 Hz to
      ``min(20 kHz, 0.95 fs_hz / 2)``: ``|B(e^jw)|^2`` is a cosine polynomial,
      fitted by linear least squares in relative terms, and ``B`` is its
      minimum-phase spectral factor.

    Why this design: the callers filter long records block by block with the
    filter state carried (:func:`scipy.signal.sosfilt` with ``zi``) and
    settle it on a pre-roll, so the weighting has to stay a causal IIR
    filter (a frequency-domain weighting per block would need overlapping
    blocks and a different interface). Fixing the poles keeps it stable and
    makes the fit linear (no iteration, no starting guess); the numerator is
    minimum phase, so it adds no delay beyond that of the poles. The
    magnitude error (see the module docstring) is below the 0.1 dB that
    tables of A-weighting are rounded to.

    Parameters
    ----------
    fs_hz : float
        Sample rate in Hz (must be above 2 x 12.2 kHz for a meaningful filter).
    """
    return _a_weighting_sos(float(fs_hz)).copy()


#: Order of the fitted FIR numerator of the 12.2 kHz section.
_A_HIGH_NUMERATOR_ORDER = 4
#: Upper end of the fitted band, Hz (and at most 0.95 x Nyquist).
_A_FIT_MAX_HZ = 20000.0


@functools.lru_cache(maxsize=16)
def _a_weighting_sos(fs_hz: float) -> np.ndarray:
    if not fs_hz > 2 * A_WEIGHTING_POLES_HZ[3]:
        raise ParameterError(
            f"A-weighting needs a sample rate above {2 * A_WEIGHTING_POLES_HZ[3]:.0f} Hz, "
            f"got {fs_hz:g} Hz"
        )
    f1, f2, f3, f4 = A_WEIGHTING_POLES_HZ
    poles = -2 * np.pi * np.array([f1, f1, f2, f3])
    z, p, k = signal.bilinear_zpk(np.zeros(4), poles, 1.0, fs_hz)
    low = signal.zpk2sos(z, p, k)

    # 12.2 kHz section: matched double pole r, numerator B fitted to what is left.
    n = _A_HIGH_NUMERATOR_ORDER
    freqs = np.geomspace(10.0, min(_A_FIT_MAX_HZ, 0.95 * fs_hz / 2), 400)
    r = np.exp(-2 * np.pi * f4 / fs_hz)
    _, h_low = signal.sosfreqz(low, worN=freqs, fs=fs_hz)
    _, h_pole = signal.freqz([1.0], [1.0, -2 * r, r * r], worN=freqs, fs=fs_hz)
    wanted = 10 ** (a_weighting_analog_db(freqs) / 10) / np.abs(h_low * h_pole) ** 2
    w = 2 * np.pi * freqs / fs_hz
    # |B|^2 = c0 + 2 sum_k c_k cos(k w); minimise sum (|B|^2 / wanted - 1)^2.
    basis = np.column_stack([np.ones_like(w)] + [2 * np.cos(j * w) for j in range(1, n + 1)])
    c, *_ = np.linalg.lstsq(basis / wanted[:, None], np.ones_like(w), rcond=None)
    roots = np.roots(np.r_[c[::-1], c[1:]])  # z^n |B|^2: pairs q, 1/conj(q)
    inside = roots[np.argsort(np.abs(roots))][:n]
    high = signal.zpk2sos(inside, np.r_[r, r, np.zeros(n - 2)], 1.0)

    sos = np.vstack([low, high])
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
