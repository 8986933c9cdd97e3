"""The paper's RK solver (sec. 6) reproduces the Case I sample (docs/model.md section 3.3)."""

import numpy as np
import pytest

from groanmeter.effects.registry import available_effects, parse_effect
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI, CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.sim import simulate
from groanmeter.sim.paper import PAPER_MAX_STEP_S, simulate_paper


def case_i_system(duration_s=2.6, effects=()):
    p = ModelParams()
    forcing = CaseI(p.slip_line_force_n, gamma=300, beta=50, length_s=2.0)
    return ModelSystem(p, forcing, effects=effects, duration_s=duration_s)


@pytest.fixture(scope="module")
def case_i():
    return simulate_paper(case_i_system(), fs_hz=48000.0, method="RK23")


def steady_orbit(result, after_s=1.0):
    """(stick, slip) durations (s) of the first full orbit starting after ``after_s``."""
    tr = result.transitions
    i = next(j for j, x in enumerate(tr) if x.time_s > after_s and x.kind == "stick")
    return tr[i + 1].time_s - tr[i].time_s, tr[i + 2].time_s - tr[i + 1].time_s


def test_case_i_first_transitions(case_i):
    tr = case_i.transitions
    assert (tr[0].kind, tr[1].kind) == ("slip", "stick")
    # independent event-located values 0.05293 s and 0.06042 s; one step is 3.05e-5 s
    assert tr[0].time_s == pytest.approx(0.05293, abs=2 * PAPER_MAX_STEP_S)
    assert tr[1].time_s == pytest.approx(0.06042, abs=2 * PAPER_MAX_STEP_S)
    assert tr[0].direction == 1


def test_case_i_steady_orbit_and_count(case_i):
    stick, slip = steady_orbit(case_i)
    assert stick == pytest.approx(0.01966, abs=1e-4)
    assert slip == pytest.approx(0.00754, abs=1e-4)
    assert 1 / (stick + slip) == pytest.approx(36.76, abs=0.15)
    kinds = [t.kind for t in case_i.transitions]
    assert 140 <= len(kinds) <= 148  # the event-located reference has 144
    assert all(a != b for a, b in zip(kinds, kinds[1:], strict=False))  # alternating


def test_case_i_accelerations_and_abrupt_end(case_i):
    steady = (case_i.time_s > 0.5) & (case_i.time_s < 1.9)
    rotor, caliper = case_i.accel_g(ROTOR), case_i.accel_g(CALIPER)
    assert np.max(np.abs(rotor[steady])) < 0.55  # paper Fig. 23: about +-0.5 g
    assert np.max(np.abs(caliper[steady])) < 2.0  # about +-2 g
    assert 0.3 < np.max(np.abs(rotor[steady]))
    assert 1.0 < np.max(np.abs(caliper[steady]))
    # the brake force rises well above the slip line: the last stick is final
    assert case_i.transitions[-1].kind == "stick"
    assert 2.0 < case_i.transitions[-1].time_s < 2.1
    assert case_i.sticking[case_i.time_s > 2.1].all()


def test_case_i_quality_indices_of_papers_order(case_i):
    q = case_i.quality
    n_slip = len(case_i.transition_times("slip"))
    assert len(q["breakaway_overshoot"]) == n_slip
    assert len(q["residual_slip_velocity_rad_s"]) == len(case_i.transition_times("stick"))
    assert 0 < q["breakaway_overshoot_max_percent"] < 0.6  # paper 0.41 %
    assert 0.05 < q["breakaway_overshoot_mean_percent"] < 0.3  # paper 0.186 %
    assert 0 < q["residual_slip_velocity_max_rad_s"] < 5e-3  # paper 1.57e-3 rad/s
    assert 2e-4 < q["residual_slip_velocity_mean_rad_s"] < 1.5e-3  # paper 5.55e-4 rad/s
    # the steps never exceed dt_max, so there are at least duration / dt_max of them
    assert q["steps_accepted"] >= 2.6 / PAPER_MAX_STEP_S
    assert q["rhs_evaluations"] >= 3 * q["steps_accepted"]


def test_sticking_keeps_residual_velocity_and_shares_acceleration(case_i):
    stuck = case_i.sticking
    np.testing.assert_allclose(
        case_i.accel[stuck, ROTOR], case_i.accel[stuck, CALIPER], rtol=0, atol=1e-9
    )
    # within one stick phase the residual slip velocity is constant (left as it is)
    tr = case_i.transitions
    lo, hi = tr[1].time_s + 1e-4, tr[2].time_s - 1e-4
    v = case_i.slip_velocity[(case_i.time_s > lo) & (case_i.time_s < hi)]
    assert np.ptp(v) < 1e-12
    assert abs(v[0]) == pytest.approx(case_i.quality["residual_slip_velocity_rad_s"][0])


def test_uniform_grid_at_requested_rate():
    result = simulate_paper(case_i_system(duration_s=0.1), fs_hz=10000.0)
    assert len(result.time_s) == 1001
    np.testing.assert_allclose(np.diff(result.time_s), 1e-4, rtol=1e-9)
    assert result.fs_hz == pytest.approx(10000.0)
    assert result.solver == "paper-rk23"


def test_rk45_matches_rk23_early_transitions():
    rk23 = simulate(case_i_system(duration_s=0.15), solver="paper-rk23")
    rk45 = simulate(case_i_system(duration_s=0.15), solver="paper-rk45")
    assert rk45.solver == "paper-rk45"
    assert rk45.quality["rhs_evaluations"] > 1.5 * rk23.quality["rhs_evaluations"]
    np.testing.assert_allclose(
        rk23.transition_times(), rk45.transition_times(), atol=2 * PAPER_MAX_STEP_S
    )


def test_smaller_step_converges_toward_event_located_times():
    coarse = simulate_paper(case_i_system(duration_s=0.07), fs_hz=8000.0)
    fine = simulate_paper(case_i_system(duration_s=0.07), fs_hz=8000.0, max_step_s=2.0**-18)
    reference = np.array([0.05293, 0.06042])
    err_coarse = np.abs(coarse.transition_times()[:2] - reference)
    err_fine = np.abs(fine.transition_times()[:2] - reference)
    assert np.all(err_fine < 1e-5)
    assert err_fine.max() < err_coarse.max()


def test_extra_dof_effect_runs_through_model_system():
    effect = parse_effect("caliper_mode")
    result = simulate_paper(case_i_system(duration_s=0.3, effects=[effect]), fs_hz=8000.0)
    assert result.theta.shape[1] == 5  # d, r, b, t + the effect's coordinate
    assert len(result.transitions) >= 4
    assert result.transitions[0].time_s == pytest.approx(0.0529, abs=5e-4)


def test_case_ii_settles_to_an_orbit():
    p = ModelParams(dt=200.0)
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=80.0, tau_s=0.4), duration_s=1.0)
    result = simulate_paper(system, fs_hz=4000.0)
    ts = result.transition_times("slip")
    period = np.diff(ts[ts > 0.7])
    assert len(period) >= 5
    assert np.ptp(period) < 0.02 * period.mean()  # a repeating orbit, still settling
    # docs/model.md section 3.5: ~38 Hz for gamma <= 100 N
    assert 1 / period.mean() == pytest.approx(38.0, abs=3.0)


def test_bad_method_and_tolerance():
    with pytest.raises(ModelError, match="RK23 or RK45"):
        simulate_paper(case_i_system(duration_s=0.01), method="RK4")
    with pytest.raises(ModelError, match="must be > 0"):
        simulate_paper(case_i_system(duration_s=0.01), rtol=0.0)


# -- held to the fast event-located solver (the plain reference twin, DESIGN.md) ---------------


def steady_frequency_hz(result, lo_s=0.6, hi_s=1.9):
    """Mean stick-slip frequency (Hz) from the slips in [lo_s, hi_s]."""
    slips = result.transition_times("slip")
    slips = slips[(slips > lo_s) & (slips < hi_s)]
    return (len(slips) - 1) / (slips[-1] - slips[0])


def test_paper_and_fast_agree_on_case_i(case_i):
    from groanmeter.sim.fast import simulate_fast

    fast = simulate_fast(case_i_system(), fs_hz=48000.0)
    assert len(fast.transitions) == len(case_i.transitions)
    assert [t.kind for t in fast.transitions] == [t.kind for t in case_i.transitions]
    # the paper's algorithm switches on the step after a crossing: up to one step late
    lag = case_i.transition_times()[:4] - fast.transition_times()[:4]
    assert np.all((lag > -PAPER_MAX_STEP_S) & (lag < 2 * PAPER_MAX_STEP_S))
    assert steady_frequency_hz(case_i) == pytest.approx(steady_frequency_hz(fast), rel=1e-3)


def test_paper_converges_to_fast_transitions_with_smaller_steps():
    from groanmeter.sim.fast import simulate_fast

    fast = simulate_fast(case_i_system(duration_s=0.17), fs_hz=48000.0).transition_times()
    fine = simulate_paper(case_i_system(duration_s=0.17), fs_hz=4000.0, max_step_s=2.0**-17)
    times = fine.transition_times()
    assert len(times) == len(fast)
    np.testing.assert_allclose(times, fast, atol=1e-5)  # pairwise, through one grazing stick


def test_state_dependent_effect_converges_and_conserves_energy():
    """Stribeck friction (mu depends on |v|) acts through ModelSystem in the paper solver."""
    from groanmeter.sim.energy import energy_balance

    def run(max_step_s):
        system = case_i_system(duration_s=0.1, effects=[parse_effect("stribeck:vs=0.05")])
        return simulate_paper(system, fs_hz=96000.0, max_step_s=max_step_s)

    coarse, fine = run(PAPER_MAX_STEP_S), run(2.0**-17)
    plain = simulate_paper(case_i_system(duration_s=0.1), fs_hz=8000.0)
    assert len(coarse.transitions) == len(fine.transitions) >= 4
    np.testing.assert_allclose(coarse.transition_times(), fine.transition_times(), atol=4e-5)
    # velocity weakening lengthens the first slip (0.0604 s re-stick without it)
    assert fine.transitions[1].time_s - plain.transitions[1].time_s > 3e-4
    assert abs(energy_balance(fine)["relative_residual"]) < 1e-6


def test_phase_plane_plot(case_i, tmp_path):
    from groanmeter.plots.phase_plane import plot_phase_plane

    out = plot_phase_plane(case_i, tmp_path / "phase.png", start_s=1.5, end_s=1.56)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["phase.png"]  # no temporary left
    with pytest.raises(Exception, match="fewer than two samples"):
        plot_phase_plane(case_i, tmp_path / "none.png", start_s=5.0, end_s=6.0)
    assert not (tmp_path / "none.png").exists()


@pytest.mark.parametrize("name", sorted(available_effects()))
def test_every_registered_effect_runs_in_the_paper_solver(name):
    from groanmeter.effects.registry import get_effect
    from groanmeter.sim.energy import energy_balance

    effect = get_effect(name)()  # the effect's defaults
    result = simulate_paper(case_i_system(duration_s=0.12, effects=[effect]), fs_hz=48000.0)
    assert result.transitions and result.transitions[0].kind == "slip"
    assert np.all(np.isfinite(result.theta)) and np.all(np.isfinite(result.accel))
    assert abs(energy_balance(result)["relative_residual"]) < 1e-5


@pytest.mark.slow
def test_case_i_rk45_full_record_matches_rk23(case_i):
    rk45 = simulate_paper(case_i_system(), fs_hz=8000.0, method="RK45")
    assert len(rk45.transitions) == len(case_i.transitions)
    assert steady_frequency_hz(rk45) == pytest.approx(steady_frequency_hz(case_i), rel=1e-3)
    q = rk45.quality
    assert 0 < q["breakaway_overshoot_max_percent"] < 0.6  # paper RK45: max 0.41 %, mean 0.206 %
    assert 0 < q["residual_slip_velocity_max_rad_s"] < 5e-3  # paper RK45: 2.18e-3 rad/s
    assert q["rhs_evaluations"] >= 6 * q["steps_accepted"]
