"""The fast event-located solver against the paper's numbers and independent references."""

import numpy as np
import pytest
from _tight_reference import reference_transitions
from scipy.linalg import expm

from groanmeter.effects.registry import parse_effect
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI, CaseII, Constant
from groanmeter.model.matrices import slip_matrices
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.sim import simulate
from groanmeter.sim.fast import simulate_fast
from groanmeter.sim.orbit import summarize

PAPER = ModelParams()


def case1(duration_s=2.5, effects=(), params=PAPER):
    forcing = CaseI(params.slip_line_force_n, gamma=300, beta=50, length_s=2.0, eps=0.99)
    return ModelSystem(params, forcing, effects, duration_s=duration_s)


@pytest.fixture(scope="module")
def case1_result():
    return simulate_fast(case1())


def test_case1_reproduces_paper_section7(case1_result):
    summary = summarize(case1_result)
    assert summary["first_slip_s"] == pytest.approx(0.05293, abs=1e-4)
    assert summary["first_stick_s"] == pytest.approx(0.06042, abs=1e-4)
    assert summary["n_transitions"] == 144
    assert summary["steady_sticking_s"] == pytest.approx(0.01966, abs=1e-4)
    assert summary["steady_slipping_s"] == pytest.approx(0.00754, abs=1e-4)
    assert summary["stick_slip_period_s"] == pytest.approx(0.02720, abs=1e-4)
    assert summary["stick_slip_frequency_hz"] == pytest.approx(36.76, abs=0.1)


def test_case1_accelerations_and_abrupt_end(case1_result):
    r = case1_result
    assert 0.3 < np.max(np.abs(r.accel_g(ROTOR))) < 0.75  # "about +-0.5 g"
    assert 1.5 < np.max(np.abs(r.accel_g(CALIPER))) < 2.5  # "about +-2 g"
    summary = summarize(r)
    assert 0.3 < summary["steady_peak_rotor_g"] <= summary["peak_rotor_g"]
    assert 1.5 < summary["steady_peak_caliper_g"] <= summary["peak_caliper_g"]
    end = summary["stick_slip_end_s"]
    forcing = r.system.forcing
    # stick-slip stops for good shortly after Fn rises back through the slip line
    assert forcing.length_s + forcing.tau_s - 0.05 < end < forcing.length_s + forcing.tau_s + 0.05
    assert np.all(r.sticking[r.time_s > end])
    assert np.all(np.abs(r.slip_velocity[r.sticking]) < 1e-9)


def test_first_slip_is_where_fn_crosses_the_slip_line(case1_result):
    # at rest Tb_ST = Td, so sticking breaks exactly at Fn = Td/(rb mu_s) (eqs. 7, 13)
    first = case1_result.transitions[0]
    assert first.kind == "slip" and first.direction == 1
    assert first.time_s == pytest.approx(case1_result.system.forcing.tau_s, abs=1e-9)


def test_transitions_match_tight_dop853_reference_short():
    system = case1(duration_s=0.3)
    fast = simulate_fast(system).transitions
    ref = reference_transitions(system, 0.3)
    assert [(t.kind, t.direction) for t in fast] == [(k, d) for _, k, d in ref]
    assert max(abs(t.time_s - r[0]) for t, r in zip(fast, ref, strict=True)) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize(
    "system",
    [
        case1(),
        ModelSystem(
            ModelParams(dt=200), CaseII(ModelParams().slip_line_force_n, gamma=300), (), 2.0
        ),
    ],
    ids=["case1", "case2-300N"],
)
def test_all_transitions_match_tight_dop853_reference(system):
    fast = simulate_fast(system).transitions
    ref = reference_transitions(system, system.duration_s)
    assert len(fast) == len(ref)
    assert max(abs(t.time_s - r[0]) for t, r in zip(fast, ref, strict=True)) < 1e-6


def test_zero_friction_is_the_linear_free_response():
    # Fn = 0: slipping from t = 0 with no friction torque, i.e. the 4-DOF linear
    # system x' = A x + [0, Td/J] from the sticking equilibrium (eq. 13)
    p = PAPER
    system = ModelSystem(p, Constant(0.0), duration_s=0.2)
    r = simulate_fast(system, fs_hz=10000)
    assert r.transitions[0].kind == "slip" and r.transitions[0].time_s < 1e-9
    # never re-sticks (breakaway torque 0); each zero of v is a direction reversal
    assert not r.sticking[1:].any()
    assert all(t.kind == "slip" for t in r.transitions) and len(r.transitions) > 3
    J, C, K = slip_matrices(p)
    A = np.block([[np.zeros((4, 4)), np.eye(4)], [-np.linalg.solve(J, K), -np.linalg.solve(J, C)]])
    b = np.concatenate([np.zeros(4), np.linalg.solve(J, [p.Td, 0, 0, 0])])
    # augmented exponential for the constant input
    Z = np.zeros((9, 9))
    Z[:8, :8], Z[:8, 8] = A, b
    x = np.concatenate([system.initial_state(), [1.0]])
    exact = np.array([(expm(Z * t) @ x)[:8] for t in r.time_s[::200]])
    got = np.hstack([r.theta, r.omega])[::200]
    assert np.max(np.abs(got - exact)) < 1e-9 * np.max(np.abs(exact))
    assert np.max(np.abs(r.omega[:, ROTOR] - r.omega[:, CALIPER])) > 0.01  # it really moves


def test_other_sample_rate_gives_the_same_transitions(case1_result):
    other = simulate_fast(case1(), fs_hz=25600)
    assert len(other.transitions) == len(case1_result.transitions)
    worst = max(
        abs(a.time_s - b.time_s)
        for a, b in zip(other.transitions, case1_result.transitions, strict=True)
    )
    assert worst < 1e-7
    assert other.time_s[1] == pytest.approx(1 / 25600)
    # a coarse output grid marches internally at <= 1/8000 s: same events
    coarse = simulate_fast(case1(), fs_hz=500)
    assert coarse.quality["substeps"] == 16 and coarse.time_s.size == 1251
    assert np.allclose(coarse.transition_times(), case1_result.transition_times(), atol=1e-7)


def test_runs_are_bit_identical_and_neutral_effects_change_nothing(case1_result):
    again = simulate_fast(case1())
    neutral = simulate_fast(
        case1(
            effects=[parse_effect("pad_viscous:c_v=0,slope=0"), parse_effect("backlash:gap_rad=0")]
        )
    )
    for other in (again, neutral):
        for name in ("theta", "omega", "accel", "sticking", "normal_force_n"):
            assert np.array_equal(getattr(other, name), getattr(case1_result, name)), name
        assert other.transitions == case1_result.transitions
    assert neutral.quality["effects_path"] == "compiled"


def test_python_effect_path_matches_compiled_kernels():
    effects = [parse_effect("stribeck:vs=0.05"), parse_effect("backlash:gap_rad=0.004")]
    compiled = simulate_fast(case1(duration_s=0.12, effects=effects))

    class PlainStribeck(type(effects[0])):  # same physics, no compiled kernel
        name = "plain_stribeck"
        kernel = None

    plain = [PlainStribeck(vs=0.05), effects[1]]
    python = simulate_fast(case1(duration_s=0.12, effects=plain))
    assert python.quality["effects_path"] == "python"
    assert compiled.quality["effects_path"] == "compiled"
    assert len(python.transitions) == len(compiled.transitions) > 2
    for a, b in zip(python.transitions, compiled.transitions, strict=True):
        assert a.time_s == pytest.approx(b.time_s, abs=1e-12)
    assert np.allclose(python.omega, compiled.omega, rtol=0, atol=1e-10)


def test_nonlinear_effect_is_second_order_and_matches_reference():
    system = case1(duration_s=0.3, effects=[parse_effect("stribeck:vs=0.05")])
    ref = np.array([t for t, _, _ in reference_transitions(system, 0.3, rtol=1e-11)])

    def worst(substeps):
        got = simulate_fast(system, substeps=substeps).transition_times()
        assert got.size == ref.size
        return np.max(np.abs(got - ref))

    one, four = worst(1), worst(4)
    assert one < 1e-5 and four < 3e-7  # measured 2.0e-6 s and 1.3e-7 s
    assert one / four > 10  # second order: 16 in theory


def test_dispatch_and_quality():
    r = simulate(case1(duration_s=0.1), fs_hz=48000, solver="fast")
    assert r.solver == "fast" and r.wall_time_s > 0
    assert r.time_s.size == 4801 and r.theta.shape == (4801, 4)
    # quadratic input error of the smooth tanh ramp (no jump before 0.1 s): ~1e-8 N
    assert r.quality["input_interp_error_n"] < 1e-6


def test_bad_substeps_rejected():
    with pytest.raises(ModelError):
        simulate_fast(case1(duration_s=0.01), substeps=0)


def test_extra_dof_effect_runs_through_the_fast_path():
    system = case1(duration_s=0.3, effects=[parse_effect("caliper_mode")])
    r = simulate_fast(system)
    assert r.theta.shape[1] == 5
    ref = reference_transitions(system, 0.3)
    assert len(r.transitions) == len(ref)
    assert max(abs(t.time_s - x[0]) for t, x in zip(r.transitions, ref, strict=True)) < 1e-8


@pytest.mark.slow
def test_agrees_with_the_papers_rk23_algorithm(case1_result):
    paper = simulate(case1(), solver="paper-rk23")
    fast, ref = case1_result.transition_times(), paper.transition_times()
    assert fast.size == ref.size == 144
    # the paper's algorithm applies a transition from the step after it (held,
    # paper Fig. 19), so its first events are late by up to ~one 2^-15 s step ...
    assert np.max(np.abs(fast[:4] - ref[:4])) < 2 * 2.0**-15
    # ... which shifts the orbit's phase later on, but not its frequency
    f_fast = summarize(case1_result)["stick_slip_frequency_hz"]
    f_paper = summarize(paper)["stick_slip_frequency_hz"]
    assert f_fast == pytest.approx(f_paper, rel=1e-3)
