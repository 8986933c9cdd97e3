"""Model matrices, modes (paper Table 3), forcing and parameter validation."""

import numpy as np
import pytest

from groanmeter.errors import ModelError
from groanmeter.model.driveline import reduce_driveline
from groanmeter.model.forcing import CaseI, CaseII
from groanmeter.model.matrices import modes, slip_matrices, stick_matrices, sticking_torque
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem


def test_table3_sticking_modes():
    found = [
        (m.damped_frequency_hz, m.damping_ratio)
        for m in modes(*stick_matrices(ModelParams(dt=200)))
    ]
    expected = [(2.38, 0.0945), (4.63, 0.0452), (54.6, 0.0325)]
    for (f, z), (f_ref, z_ref) in zip(found, expected, strict=True):
        assert float(f"{f:.3g}") == f_ref  # the paper's three digits
        assert float(f"{z:.3g}") == z_ref


def test_table3_slipping_modes():
    oscillating = [
        m.damped_frequency_hz
        for m in modes(*slip_matrices(ModelParams(dt=200)))
        if m.damped_frequency_hz > 0
    ]
    assert oscillating == pytest.approx([4.33, 34.75, 95.4], abs=0.06)
    p = ModelParams()
    assert oscillating[-1] == pytest.approx(np.sqrt(p.kb / p.Jb) / (2 * np.pi), rel=2e-3)


def test_driveline_reduction_gives_fig1_values():
    reduced = reduce_driveline()
    assert reduced["Jd"] == pytest.approx(9.539, abs=1e-3)
    assert reduced["kd"] == pytest.approx(8788, abs=1)
    assert reduced["Td"] == pytest.approx(76.8)


def test_system_sticking_torque_is_eq16():
    p = ModelParams()
    system = ModelSystem(p, CaseI(p.slip_line_force_n))
    rng = np.random.default_rng(1)
    theta, omega = rng.normal(size=4), rng.normal(size=4)
    assert system.sticking_torque(0.3, theta, omega) == pytest.approx(
        sticking_torque(p, theta, omega)
    )


def test_initial_state_is_static_equilibrium():
    p = ModelParams()
    system = ModelSystem(p, CaseI(p.slip_line_force_n))
    x0 = system.initial_state()
    accel = system.acceleration(0.0, x0[:4], x0[4:], sticking=True)
    assert np.abs(accel).max() < 1e-9
    assert system.sticking_torque(0.0, x0[:4], x0[4:]) == pytest.approx(p.Td)


def test_case1_crosses_slip_line_at_tau():
    p = ModelParams()
    force = CaseI(p.slip_line_force_n, gamma=300, beta=50, length_s=2.0)
    assert force(force.tau_s) == pytest.approx(p.slip_line_force_n)
    assert force.tau_s == pytest.approx(0.05293, abs=1e-5)
    assert force(1.0) == pytest.approx(p.slip_line_force_n - 300 * 0.99)


def test_case2_settles_gamma_below_slip_line():
    p = ModelParams(dt=200)
    force = CaseII(p.slip_line_force_n, gamma=80)
    assert force(0.0) == pytest.approx(p.slip_line_force_n + 10)
    assert force(5.0) == pytest.approx(p.slip_line_force_n - 80, abs=1e-6)


@pytest.mark.parametrize("overrides", [{"Jd": -1.0}, {"mu_k": 0.7}, {"kb": 0.0}, {"nope": 1.0}])
def test_non_physical_parameters_rejected(overrides):
    with pytest.raises(ModelError):
        ModelParams().replace(**overrides)
