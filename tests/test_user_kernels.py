"""User effects with their own compiled kernel (groanmeter.sim.user_kernels): the same
result as their Python hooks, at compiled speed; a kernel that disagrees is refused."""

import numba
import numpy as np
import pytest

from groanmeter.effects.backlash import Backlash
from groanmeter.effects.base import Effect, EffectParam
from groanmeter.effects.stribeck import Stribeck
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.sim.fast import simulate_fast
from groanmeter.sim.user_kernels import KERNEL_SIGNATURE


@numba.njit(KERNEL_SIGNATURE)
def stribeck_forces(t, x, fn, direction, sticking, n, p, out):
    """p = [rb, mu_k, mu_s, vs, delta]: the Python hook's arithmetic, in its order."""
    if not sticking:
        speed = abs(x[n + 1] - x[n + 2])
        mu = p[1] + (p[2] - p[1]) * np.exp(-((speed / p[3]) ** p[4]))
        out[0] += direction * (p[0] * (mu - p[1]) * fn)


class PlainStribeck(Stribeck):
    """The built-in Stribeck law through its Python hooks (no compiled kernel)."""

    name = "plain_stribeck"
    kernel = None


class UserStribeck(Stribeck):
    """The same law with a user kernel."""

    name = "user_stribeck"
    kernel = stribeck_forces

    def kernel_params(self, system):
        p = system.params
        return np.array([p.rb, p.mu_k, p.mu_s, self.vs, self.delta])


@numba.njit(KERNEL_SIGNATURE)
def caliper_spring_forces(t, x, fn, direction, sticking, n, p, out):
    """p = [k3]: a cubic caliper spring -k3 b^3 (N m)."""
    b = x[2]
    out[1 + 2] += -p[0] * b * b * b


class CubicCaliper(Effect):
    """A hardening caliper mount: generalized force -k3 theta_b^3 on b."""

    name = "cubic_caliper"
    parameters = {"k3": EffectParam(2e9, 0.0, 1e12, "N m/rad^3", "cubic stiffness")}
    signature = "test effect"
    kernel = caliper_spring_forces

    def kernel_params(self, system):
        return np.array([self.k3])

    def nonlinear_force(self, theta, omega, params):
        force = np.zeros(theta.size)
        force[CALIPER] = -self.k3 * theta[CALIPER] ** 3
        return force


class WrongKernel(CubicCaliper):
    name = "wrong_kernel"

    def kernel_params(self, system):
        return np.array([2.0 * self.k3])  # twice what the hook computes


def case1(effects, duration_s=0.15):
    p = ModelParams()
    forcing = CaseI(p.slip_line_force_n, gamma=300, beta=50, length_s=2.0, eps=0.99)
    return ModelSystem(p, forcing, effects, duration_s=duration_s)


def assert_same_run(a, b):
    assert len(a.transitions) == len(b.transitions) > 2
    for x, y in zip(a.transitions, b.transitions, strict=True):
        assert (x.kind, x.direction) == (y.kind, y.direction)
        assert x.time_s == pytest.approx(y.time_s, abs=1e-12)
    for name in ("theta", "omega", "accel"):
        scale = np.max(np.abs(getattr(b, name)))
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12 * scale), name
    assert np.array_equal(a.sticking, b.sticking)


def test_user_kernel_gives_the_python_path_result():
    python = simulate_fast(case1([PlainStribeck(vs=0.05)]))
    user = simulate_fast(case1([UserStribeck(vs=0.05)]))
    assert python.quality["effects_path"] == "python"
    assert user.quality["effects_path"] == "compiled-user"
    assert_same_run(user, python)


def test_user_kernel_beside_builtin_kernels_and_extra_forces():
    effects = [UserStribeck(vs=0.05), Backlash(gap_rad=0.004), CubicCaliper()]
    reference = [PlainStribeck(vs=0.05), Backlash(gap_rad=0.004), CubicPython()]
    user = simulate_fast(case1(effects))
    python = simulate_fast(case1(reference))
    assert user.quality["effects_path"] == "compiled-user"
    assert python.quality["effects_path"] == "python"
    assert_same_run(user, python)
    plain = simulate_fast(case1([UserStribeck(vs=0.05), Backlash(gap_rad=0.004)]))
    assert not np.allclose(plain.theta[:, CALIPER], user.theta[:, CALIPER], rtol=0, atol=1e-9)


class CubicPython(CubicCaliper):
    name = "cubic_python"
    kernel = None


def test_kernel_that_disagrees_with_its_hooks_is_refused():
    with pytest.raises(ModelError, match="wrong_kernel.*compiled kernel gives"):
        simulate_fast(case1([WrongKernel()]))


def test_kernel_params_must_be_a_finite_row():
    class NanRow(CubicCaliper):
        name = "nan_row"

        def kernel_params(self, system):
            return np.array([np.nan])

    with pytest.raises(ModelError, match="nan_row.*finite 1-D row"):
        simulate_fast(case1([NanRow()]))


def test_rotor_and_caliper_indices_of_the_protocol():
    assert (ROTOR, CALIPER) == (1, 2)  # the kernels above index x[n + 1], x[n + 2], x[2]


def test_example_compiled_effect_matches_its_hooks_bit_for_bit():
    from pathlib import Path

    from groanmeter.effects.registry import load_effect_file

    example = Path(__file__).resolve().parents[1] / "examples" / "compiled_effect.py"
    (rate,) = load_effect_file(example)
    python_rate = type("RatePython", (rate,), {"name": "rate_python", "kernel": None})
    user = simulate_fast(case1([rate(a_minus_b=0.03, v0=0.02)]))
    python = simulate_fast(case1([python_rate(a_minus_b=0.03, v0=0.02)]))
    assert user.quality["effects_path"] == "compiled-user"
    assert python.quality["effects_path"] == "python"
    assert user.transitions == python.transitions
    for name in ("theta", "omega", "accel", "sticking"):
        assert np.array_equal(getattr(user, name), getattr(python, name)), name
    paper = simulate_fast(case1([]))
    assert user.transitions != paper.transitions  # the law changes the groan
