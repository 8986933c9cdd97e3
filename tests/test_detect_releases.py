"""Groan or creak on simulated brake releases: the stick-slip train decides (issue 13).

The model's caliper acceleration often carries a second impulse of the same
polarity per cycle (the re-stick jump), and a release's first slip is its
largest; the labels and rates must follow the slips the simulation counts.
"""

from __future__ import annotations

import numpy as np
import pytest

from groanmeter.analysis.events import classify, detect_events, find_impulses
from groanmeter.effects.registry import parse_effect
from groanmeter.io import ArrayRecording, Channel
from groanmeter.model.forcing import CaseI, CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ModelSystem
from groanmeter.sim import simulate
from groanmeter.synth import synthesize

FS = 48000.0
QUIET_S = 0.5


def _idle(n: int, rng: np.random.Generator) -> np.ndarray:
    """Engine idle at 24 Hz with orders 2-3 and sensor noise, about 0.1 g peak-to-peak."""
    t = np.arange(n) / FS
    x = sum(
        a * np.sin(2 * np.pi * 24.0 * k * t + rng.uniform(0, 6.3))
        for k, a in ((1, 1), (2, 0.5), (3, 0.3))
    )
    return 0.025 * x + 0.004 * rng.standard_normal(n)


@pytest.mark.parametrize(
    ("case", "effect"),
    [
        ("I", None),
        ("II", None),
        ("I", "caliper_mode"),
        ("II", "caliper_mode"),
        ("I", "pad_viscous"),
        ("II", "pad_viscous"),
    ],
)
def test_simulated_release_is_one_groan_at_the_slip_rate(case, effect):
    params = ModelParams()
    forcing = CaseI(params.slip_line_force_n) if case == "I" else CaseII(params.slip_line_force_n)
    effects = [parse_effect(effect)] if effect else []
    result = simulate(ModelSystem(params, forcing, effects, duration_s=2.5), fs_hz=FS)
    slips = result.transition_times("slip")
    assert slips.size > 40
    rng = np.random.default_rng(1)
    quiet = int(QUIET_S * FS)
    caliper = result.accel_g(CALIPER)
    x = _idle(caliper.size + 2 * quiet, rng)
    x[quiet : quiet + caliper.size] += caliper
    det = detect_events(ArrayRecording(x, FS, [Channel("caliper", "acceleration", "g")]))
    (event,) = det.events
    assert event.kind == "groan"
    # about one impulse per slip, not per slip and re-stick (a re-stick jump reaching
    # 0.7 of the slip's onset counts: idle on top of pad_viscous lifts a few)
    assert event.n_impulses == pytest.approx(slips.size, rel=0.2)
    steady = np.median(np.diff(slips)[slips.size // 3 :])
    assert event.impulse_rate_hz == pytest.approx(1.0 / steady, rel=0.06)


def test_second_impulse_per_cycle_keeps_the_cycle_period():
    # a caliper orbit that bounces: 11 + 19.5 ms on some cycles of a 30.5 ms train
    rng = np.random.default_rng(4)
    starts = np.cumsum(np.full(40, 0.0305))
    extra = starts[rng.random(40) < 0.6] + 0.011
    times = np.sort(np.concatenate([starts, extra]))
    kind, rate = classify(times)
    assert kind == "groan" and rate == pytest.approx(1 / 0.0305, rel=0.01)
    every = np.sort(np.concatenate([starts, starts + 0.011]))  # on every cycle
    assert classify(every) == ("groan", pytest.approx(1 / 0.0305, rel=0.01))
    # one or two impulses and a decay stay creaks (paper events A, B, E, G)
    assert classify([0.8]) == ("creak", None)
    assert classify([3.9, 3.9135]) == ("creak", None)


def test_a_train_whose_first_slip_is_largest_keeps_its_slips():
    # breakaway at -1.6 g, then slips of -0.9 g every 33 ms with a small re-stick
    # onset (-0.45 g) 10 ms after each; ring peaks 2 ms apart decay within each slip
    idx, val = [], []
    spacing = int(0.006 * FS)
    for k in range(12):
        i0 = int(k * 0.033 * FS)
        peak = 1.6 if k == 0 else 0.9
        idx += [i0, i0 + 96, i0 + 480]
        val += [-peak, -0.6 * peak, -0.45]
    impulses = find_impulses(np.array(idx), np.array(val), spacing)
    assert impulses.tolist() == [int(k * 0.033 * FS) for k in range(12)]


@pytest.mark.parametrize(
    ("effect", "seed"),
    [(None, 0), (None, 1), (None, 2), ("caliper_mode", 0), ("pad_viscous", 0), ("pad_viscous", 2)],
)
def test_synth_releases_are_groans(effect, seed):
    """Every release with stick-slip is a groan (seeds 0 and 2 hold Case II-like releases)."""
    # the nominal family: the one these seeds were checked on (11 creaks before the fix)
    data, channels, truth = synthesize(
        effects=[effect] if effect else [], seed=seed, variation="nominal"
    )
    det = detect_events(ArrayRecording(data, truth["sample_rate_hz"], channels))
    for release in truth["events"]:
        if release["n_slips"] < 10:
            continue
        onset, end = release["groan_onset_s"], release["groan_end_s"]
        (event,) = [e for e in det.events if e.start_s < end and e.end_s > onset]
        assert event.kind == "groan", (release, event)
        caliper = event.on("caliper")
        assert caliper and all(d.kind == "groan" for d in caliper), (release, caliper)
