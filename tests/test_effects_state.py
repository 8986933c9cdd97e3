"""The state-dependent built-in effects change what their physics says (fast solver)."""

import numpy as np
import pytest

from groanmeter.effects.registry import get_effect, parse_effect
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim.fast import simulate_fast
from groanmeter.sim.orbit import summarize

PAPER = ModelParams()


def run(effects=(), params=PAPER, duration_s=2.5):
    forcing = CaseI(params.slip_line_force_n, gamma=300, beta=50, length_s=2.0)
    system = ModelSystem(params, forcing, [parse_effect(e) for e in effects], duration_s)
    return simulate_fast(system)


@pytest.fixture(scope="module")
def baseline():
    return summarize(run())


@pytest.mark.parametrize("name", ["stribeck", "pad_viscous", "backlash"])
def test_effect_contract(name):
    cls = get_effect(name)
    assert cls.__doc__ and cls.signature and cls.kernel == name
    effect = cls()
    for key, spec in cls.parameters.items():
        assert spec.lo <= spec.default <= spec.hi and spec.unit
        with pytest.raises(ModelError):
            cls(**{key: spec.hi * 10 + 1})
    row = effect.kernel_params(ModelSystem(PAPER, CaseI(PAPER.slip_line_force_n)))
    assert 0 < len(row) <= 4


def test_stribeck_law_limits():
    effect = parse_effect("stribeck:vs=0.05,delta=1")
    assert effect.friction_coefficient(0.0, 0.4, 0.6) == pytest.approx(0.6)
    assert effect.friction_coefficient(10.0, 0.4, 0.6) == pytest.approx(0.4)
    assert effect.friction_coefficient(0.05, 0.4, 0.6) == pytest.approx(0.4 + 0.2 / np.e)


def test_stribeck_small_vs_approaches_the_paper_law(baseline):
    # mu drops to mu_k within |v| ~ vs: vs -> 0 is the paper's instant drop (eq. 6)
    near = summarize(run(["stribeck:vs=1e-5"]))
    assert near["n_transitions"] == baseline["n_transitions"]
    assert near["first_stick_s"] == pytest.approx(baseline["first_stick_s"], abs=3e-5)
    assert near["stick_slip_period_s"] == pytest.approx(baseline["stick_slip_period_s"], rel=1e-3)


def test_stribeck_weakening_lengthens_the_slip_and_the_cycle(baseline):
    weak = summarize(run(["stribeck:vs=0.05"]))
    # friction above mu_k early in each slip: the slip lasts longer, the cycle too
    assert weak["steady_slipping_s"] > baseline["steady_slipping_s"] * 1.005  # +1.2 %
    assert weak["stick_slip_period_s"] > baseline["stick_slip_period_s"] * 1.02  # +3.1 %
    assert weak["first_stick_s"] > baseline["first_stick_s"] + 3e-4


def test_pad_viscous_lowers_the_stick_slip_frequency(baseline):
    for spec in ("pad_viscous", "pad_viscous:c_v=0,slope=0.05"):
        viscous = summarize(run([spec]))
        assert viscous["stick_slip_frequency_hz"] < 0.9 * baseline["stick_slip_frequency_hz"], spec
        assert viscous["n_transitions"] < baseline["n_transitions"]


def test_backlash_is_invisible_while_the_driveline_stays_loaded(baseline):
    # at the paper's Td the wind-up d - r never reverses, so only the static
    # wind-up grows by gap/2; the transitions do not move
    r = run(["backlash:gap_rad=0.01"])
    assert summarize(r)["n_transitions"] == baseline["n_transitions"]
    wind = r.theta[:, 0] - r.theta[:, 1]
    assert wind.min() > 0.005  # always in contact: |d - r| > gap/2
    static = r.system.initial_state()
    assert static[0] - static[1] == pytest.approx(PAPER.Td / PAPER.kd + 0.005, rel=1e-9)


def test_backlash_changes_the_cycle_when_the_driveline_unloads():
    # a light drive torque (2 N m): the baseline wind-up reverses during the slips,
    # so the clearance opens and the second slip comes later
    light = PAPER.replace(Td=2.0)
    base = run(params=light, duration_s=0.3)
    lash = run(["backlash:gap_rad=0.002"], params=light, duration_s=0.3)
    wind = base.theta[:, 0] - base.theta[:, 1]
    assert wind.min() < 0 < wind.max()
    assert base.transitions[0].time_s == pytest.approx(lash.transitions[0].time_s, abs=1e-9)
    assert lash.transition_times("slip")[1] > base.transition_times("slip")[1] + 1e-3
