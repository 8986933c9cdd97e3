"""Energy balance: drive work = damping + friction + stored change, for both solvers."""

import numpy as np
import pytest

from groanmeter.effects.base import Effect, EffectParam
from groanmeter.effects.registry import parse_effect
from groanmeter.model.forcing import CaseI, Constant
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim.energy import energy_balance, integrate_phases, power_terms
from groanmeter.sim.fast import simulate_fast
from groanmeter.sim.paper import simulate_paper


class CubicTire(Effect):
    """A hardening tire spring k3 (t - r)^3 (N m/rad^3): a state-dependent force doing work."""

    name = "test_cubic_tire"
    parameters = {"k3": EffectParam(2e8, 0.0, 1e12, "N m/rad^3", "cubic tire stiffness")}

    def nonlinear_force(self, theta, omega, params):
        torque = self.k3 * (theta[3] - theta[1]) ** 3
        force = np.zeros_like(theta)
        force[1], force[3] = torque, -torque
        return force


def case_i(duration_s=2.6, effects=()):
    p = ModelParams()
    forcing = CaseI(p.slip_line_force_n, gamma=300, beta=50, length_s=2.0)
    return ModelSystem(p, forcing, effects=effects, duration_s=duration_s)


def assert_terms_physical(balance):
    assert balance["drive_work_j"] > 0
    assert balance["damping_dissipation_j"] > 0
    assert balance["friction_dissipation_j"] > 0


def test_fast_solver_balances_to_1e_6():
    balance = energy_balance(simulate_fast(case_i(), fs_hz=48000.0))
    assert_terms_physical(balance)
    # friction dissipates about half the drive work over the groan event
    assert 0.3 < balance["friction_dissipation_j"] / balance["drive_work_j"] < 0.7
    assert abs(balance["relative_residual"]) < 1e-6


def test_paper_solver_balances_to_1e_5():
    """Looser: the paper solver's residual slip velocity and 3rd-order interpolant."""
    balance = energy_balance(simulate_paper(case_i(duration_s=0.6), fs_hz=48000.0))
    assert_terms_physical(balance)
    assert abs(balance["relative_residual"]) < 1e-5


def test_balance_detects_a_wrong_trajectory():
    result = simulate_fast(case_i(duration_s=0.3), fs_hz=48000.0)
    result.omega[:, 0] *= 1.001  # a drive velocity 0.1 % off the equations of motion
    assert abs(energy_balance(result)["relative_residual"]) > 1e-4


def test_split_quadrature_beats_trapezoid_at_transitions():
    result = simulate_fast(case_i(duration_s=0.3), fs_hz=24000.0)
    reference = energy_balance(simulate_fast(case_i(duration_s=0.3), fs_hz=192000.0))
    friction = power_terms(result)["friction"]
    split = integrate_phases(result, friction)
    trapezoid = np.trapezoid(friction, result.time_s)
    exact = reference["friction_dissipation_j"]
    assert abs(split - exact) < 0.2 * abs(trapezoid - exact)


@pytest.mark.parametrize("spec", ["caliper_mode", "torque_ripple", "hydraulic_lag"])
def test_builtin_effects_balance(spec):
    effect = parse_effect(spec)
    balance = energy_balance(simulate_fast(case_i(duration_s=0.5, effects=[effect])))
    assert_terms_physical(balance)
    assert abs(balance["relative_residual"]) < 1e-6


def test_nonlinear_effect_work_is_counted():
    system = case_i(duration_s=0.3, effects=[CubicTire()])
    balance = energy_balance(simulate_paper(system, fs_hz=48000.0))
    assert abs(balance["effect_work_j"]) > 1e-4  # the cubic spring stores and returns energy
    assert abs(balance["relative_residual"]) < 1e-5


def test_pure_sticking_has_no_friction_work():
    p = ModelParams()
    system = ModelSystem(p, Constant(2 * p.slip_line_force_n), duration_s=0.2)
    result = simulate_fast(system, fs_hz=8000.0)
    balance = energy_balance(result)
    assert result.transitions == []
    assert balance["friction_dissipation_j"] == pytest.approx(0.0, abs=1e-15)
    assert balance["drive_work_j"] == pytest.approx(0.0, abs=1e-12)  # starts in equilibrium
