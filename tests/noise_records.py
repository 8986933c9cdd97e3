"""Noise-only records for the detector's false-alarm tests: coloured noise and engine idle."""

from __future__ import annotations

import numpy as np


def coloured_noise(n: int, fs_hz: float, colour: str, rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise of unit RMS with a white, pink (1/f) or brown (1/f^2) power spectrum.

    Shaped in the frequency domain over the whole record; the 1/f slopes start
    at 1 Hz (flat below, as an AC-coupled sensor sees them).
    """
    slope = {"white": 0.0, "pink": 0.5, "brown": 1.0}[colour]
    spectrum = rng.standard_normal(n // 2 + 1) + 1j * rng.standard_normal(n // 2 + 1)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    spectrum *= np.maximum(f, 1.0) ** -slope
    spectrum[0] = 0.0
    x = np.fft.irfft(spectrum, n)
    return x / np.std(x)


def _wander(n: int, fs_hz: float, rng: np.random.Generator, period_s: float) -> np.ndarray:
    """A slow random wander of unit RMS (noise low-passed to about 1 / period_s)."""
    m = max(4, int(n / fs_hz / period_s * 4))
    knots = rng.standard_normal(m)
    return np.interp(np.linspace(0, m - 1, n), np.arange(m), knots)


def engine_idle(
    n: int, fs_hz: float, rng: np.random.Generator, *, noise: float = 0.3
) -> np.ndarray:
    """Engine idle: a peaky firing line wandering over 22-28 Hz, orders 2-4, plus noise.

    The orders start in phase (a pulse-like firing waveform, crest factor
    about 2.6) and their phases, the firing frequency and the amplitude
    wander slowly and independently, so the peaks change shape over
    seconds; white and pink noise of ``noise`` times the idle RMS ride on
    top.
    """
    firing_hz = 25.0 + 3.0 * np.clip(_wander(n, fs_hz, rng, 8.0), -1, 1)
    phase = 2 * np.pi * np.cumsum(firing_hz) / fs_hz
    amplitude = 1.0 + 0.15 * np.clip(_wander(n, fs_hz, rng, 5.0), -2, 2)
    x = np.zeros(n)
    for k, a in ((1, 1.0), (2, 0.6), (3, 0.4), (4, 0.3)):
        x += a * np.cos(k * phase + 0.8 * _wander(n, fs_hz, rng, 3.0))
    x *= amplitude
    x /= np.std(x)
    return x + noise * (
        0.5 * coloured_noise(n, fs_hz, "white", rng) + 0.5 * coloured_noise(n, fs_hz, "pink", rng)
    )


def idling_car_microphone(n: int, fs_hz: float, rng: np.random.Generator) -> np.ndarray:
    """A microphone in an idling car: engine idle, low-frequency rumble and hiss."""
    return (
        engine_idle(n, fs_hz, rng, noise=0.1)
        + 0.8 * coloured_noise(n, fs_hz, "brown", rng)
        + 0.1 * coloured_noise(n, fs_hz, "white", rng)
    )
