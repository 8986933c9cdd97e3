"""Steady-orbit summary and motion classification: known transition logs, then Case II."""

import numpy as np
import pytest

from groanmeter.model.forcing import CaseI, CaseII, Constant
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim.fast import simulate_fast
from groanmeter.sim.orbit import classify_motion, cycles, summarize
from groanmeter.sim.result import SimResult, Transition

FS = 10000.0


def synthetic(stick_s, slip_s, *, start_s=0.05, duration_s=2.0, end_stuck=False):
    """A SimResult whose transition log has the given stick/slip durations (repeated)."""
    p = ModelParams()
    system = ModelSystem(p, CaseI(p.slip_line_force_n), duration_s=duration_s)
    time_s = np.arange(int(duration_s * FS) + 1) / FS
    trans, t, i = [], start_s, 0
    while True:
        slip, stick = slip_s[i % len(slip_s)], stick_s[i % len(stick_s)]
        if t + slip + stick > duration_s - (0.5 if end_stuck else 0.0):
            break
        trans += [Transition(t, "slip", 1), Transition(t + slip, "stick", 1)]
        t += slip + stick
        i += 1
    sticking = np.ones(time_s.size, bool)
    for a, b in zip(trans[::2], trans[1::2], strict=True):
        sticking[(time_s >= a.time_s) & (time_s < b.time_s)] = False
    accel = np.zeros((time_s.size, 4))
    accel[:, 2] = np.sin(2 * np.pi * 95 * time_s) * 9.80665 / p.rb  # 1 g caliper
    return SimResult(
        system, time_s, accel * 0, accel * 0, accel, sticking, np.zeros(time_s.size), trans, "x"
    )


def test_summary_of_a_known_single_orbit():
    r = synthetic([0.02], [0.008])
    s = summarize(r)
    assert s["first_slip_s"] == pytest.approx(0.05)
    assert s["first_stick_s"] == pytest.approx(0.058)
    assert s["steady_sticking_s"] == pytest.approx(0.02)
    assert s["steady_slipping_s"] == pytest.approx(0.008)
    assert s["stick_slip_frequency_hz"] == pytest.approx(1 / 0.028)
    assert s["stick_phases_per_period"] == 1
    assert s["peak_caliper_g"] == pytest.approx(1.0, abs=1e-3)
    assert s["stick_slip_end_s"] is None  # the log ends with a stick but runs to the end


@pytest.mark.parametrize("k", [2, 3])
def test_classify_finds_k_stick_phases(k):
    sticks = [0.010, 0.017, 0.023][:k]
    r = synthetic(sticks, [0.006] * k)
    c = classify_motion(r, window_s=1.0)
    assert c["type"] == "stick-slip" and c["stick_phases_per_period"] == k
    assert c["frequency_hz"] == pytest.approx(1 / (sum(sticks) + 0.006 * k))
    s = summarize(r)
    assert s["stick_phases_per_period"] == k
    assert s["steady_sticking_s"] == pytest.approx(sum(sticks))


def test_classify_irregular_stuck_and_sliding():
    rng = np.random.default_rng(3)
    irregular = synthetic(list(rng.uniform(0.01, 0.03, 97)), list(rng.uniform(0.004, 0.01, 89)))
    assert classify_motion(irregular, window_s=1.0)["type"] == "irregular"
    ended = synthetic([0.02], [0.008], end_stuck=True)
    assert classify_motion(ended, window_s=0.6)["type"] == "stuck"
    assert summarize(ended)["stick_slip_end_s"] == pytest.approx(ended.transitions[-1].time_s)
    p = ModelParams()
    above = simulate_fast(ModelSystem(p, Constant(p.slip_line_force_n + 50), duration_s=0.2))
    assert classify_motion(above, window_s=0.1)["type"] == "stuck"
    assert summarize(above)["first_slip_s"] is None
    sliding = simulate_fast(ModelSystem(p, Constant(0.0), duration_s=0.2))
    assert classify_motion(sliding, window_s=0.1)["type"] == "steady sliding"


def test_cycles_table():
    r = synthetic([0.02], [0.008], duration_s=0.2)
    table = cycles(r)
    assert table.shape[1] == 3 and table.shape[0] >= 4
    assert np.allclose(table[:, 1] - table[:, 0], 0.008)
    assert np.allclose(table[:, 2] - table[:, 1], 0.02)


@pytest.fixture(scope="module")
def case2_types():
    p = ModelParams(dt=200)
    out = {}
    for gamma in (30, 80, 200, 300, 600):
        system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=gamma, tau_s=0.4), (), 2.0)
        out[gamma] = classify_motion(simulate_fast(system), window_s=0.5)
    return out


def test_case2_motion_types_at_the_papers_gammas(case2_types):
    # The reconstructed Case II forcing (docs/model.md section 2.6) does not give the paper's four
    # types at 30/80/200/300 N: all four are single stick-phase orbits, from three
    # coexisting orbit families (~38 Hz, ~32 Hz, ~90 Hz). Steady sliding needs ~600 N.
    for gamma in (30, 80, 200, 300):
        assert case2_types[gamma]["type"] == "stick-slip"
        assert case2_types[gamma]["stick_phases_per_period"] == 1
    freq = {g: case2_types[g]["frequency_hz"] for g in (30, 80, 200, 300)}
    assert 37 < freq[30] < 39 and 37 < freq[80] < 39
    assert 30 < freq[200] < 33.5
    assert 88 < freq[300] < 93
    assert case2_types[600]["type"] == "steady sliding"
