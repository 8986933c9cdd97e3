"""No events on noise: the noise guard holds false alarms far below 1 per 10 min (issue 13).

The records are 10 min long at 2 kHz (the guard's statistics are per 50 ms
window, so a low sample rate keeps the test fast without changing what it
checks). The old guard, 3 x the 5th percentile of window half-ranges, gave
14 events per 10 min on pink noise, 640 on brown noise and 33 on the
idling-car microphone: low-frequency content reaches far beyond the range
of one 50 ms window.
"""

from __future__ import annotations

import numpy as np
import pytest
from noise_records import coloured_noise, engine_idle, idling_car_microphone

from groanmeter.analysis.events import FALSE_ALARM_INTERVAL_S, detect_events, noise_guard
from groanmeter.io import ArrayRecording, Channel

FS = 2000.0
TEN_MIN = int(600 * FS)


def _record(x: np.ndarray, fs_hz: float = FS) -> ArrayRecording:
    return ArrayRecording(x, fs_hz, [Channel("mic", "sound_pressure", "Pa")])


@pytest.mark.parametrize("kind", ["white", "pink", "brown", "idle", "car microphone"])
@pytest.mark.parametrize("seed", [0, 1])
def test_ten_minutes_of_noise_give_no_event(kind, seed):
    rng = np.random.default_rng(seed)
    if kind == "idle":
        x = engine_idle(TEN_MIN, FS, rng)
    elif kind == "car microphone":
        x = idling_car_microphone(TEN_MIN, FS, rng)
    else:
        x = coloured_noise(TEN_MIN, FS, kind, rng)
    det = detect_events(_record(x))
    assert det.events == []
    (channel,) = det.channels
    assert channel.cutoff_source == "noise-floor guard"
    assert channel.background_fraction > 0.99
    # the guard sits above the record's largest peak, but not absurdly far
    assert 1.0 < channel.cutoff / np.max(np.abs(x)) < 2.0


def test_guard_rate_matches_its_design_on_a_known_tail():
    """Window peaks with an exponential tail: the guard's exceedance rate is the design's."""
    rng = np.random.default_rng(3)
    window_s = 0.05
    peaks = 1.0 + rng.exponential(0.2, 200_000)  # 2.8 h of 50 ms windows
    guard = noise_guard(peaks, window_s, interval_s=60.0)
    rate_per_s = np.mean(peaks > guard.cutoff) / window_s
    # the tail is fitted on the windows below the cutoff, which shortens it a little:
    # measured 1.3 x the design rate
    assert rate_per_s == pytest.approx(1 / 60.0, rel=0.5)
    assert guard.background_fraction == pytest.approx(1.0, abs=5e-3)
    assert FALSE_ALARM_INTERVAL_S >= 600.0


def test_groan_in_brown_noise_is_found_and_the_noise_is_not():
    rng = np.random.default_rng(5)
    n = int(60 * FS)
    x = coloured_noise(n, FS, "brown", rng)
    t = np.arange(int(0.03 * FS)) / FS
    ring = 12.0 * np.exp(-t / 0.004) * np.sin(2 * np.pi * 180.0 * t)
    times = 20.0 + np.arange(60) / 40.0  # 1.5 s of groan at 40 Hz
    for t0 in times:
        i = int(t0 * FS)
        x[i : i + ring.size] += ring
    det = detect_events(_record(x))
    (event,) = det.events
    assert event.kind == "groan" and event.impulse_rate_hz == pytest.approx(40.0, rel=0.02)
    assert abs(event.start_s - times[0]) < 0.01 and event.n_impulses == pytest.approx(60, abs=3)


def test_groan_filling_most_of_a_noisy_record_is_not_hidden():
    # like a simulation after its transient, with sensor noise: stick-slip over 85 %
    rng = np.random.default_rng(6)
    fs = 8000.0
    n = int(4 * fs)
    x = 0.01 * rng.standard_normal(n)
    t = np.arange(int(0.02 * fs)) / fs
    ring = 2.0 * np.exp(-t / 0.002) * np.sin(2 * np.pi * 400.0 * t)
    for t0 in 0.5 + np.arange(int(3.4 * 37)) / 37.0:
        i = int(t0 * fs)
        x[i : i + ring.size] += ring
    (event,) = detect_events(_record(x, fs)).events
    assert event.kind == "groan" and event.impulse_rate_hz == pytest.approx(37.0, rel=0.01)
