"""Physical-effect plug-ins (issue #3): one contract over every registered effect, then physics.

The contract holds for every effect the registry knows (built-ins, entry
points and the documented user example ``examples/my_effect.py``). The
physics tests check that each of caliper_mode, hydraulic_lag and
torque_ripple changes what its physics says it changes, and that
ModelSystem applies the hooks exactly (no effects: bit-for-bit the paper's
model). Simulations use the fast solver; the paper's reference RK45 path is
held to it on the first transitions with each of these effects.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from _example_effects import EXAMPLE_FILES, effects_with_examples, register_examples

from groanmeter.effects.base import Effect
from groanmeter.effects.caliper_mode import CaliperMode
from groanmeter.effects.hydraulic_lag import HydraulicLag, first_order_lag
from groanmeter.effects.registry import available_effects, parse_effect
from groanmeter.effects.torque_ripple import TorqueRipple
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI, CaseII, Constant, Tabulated
from groanmeter.model.matrices import modes, slip_matrices
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, EFFECT_GRID_S, ROTOR, ModelSystem
from groanmeter.sim import simulate

EXAMPLE = EXAMPLE_FILES[0]
EFFECTS = sorted(effects_with_examples())


@pytest.fixture(autouse=True)
def examples_registered():
    """The examples are registered for each of this module's tests."""
    register_examples()


SOLVER = "fast"
FS_HZ = 8192.0
HOOKS = (
    "friction_coefficient",
    "friction_torque",
    "normal_force",
    "drive_torque",
    "extra_dofs",
    "nonlinear_force",
)
CASE_II = ModelParams(dt=200.0)


def run(system: ModelSystem):
    return simulate(system, fs_hz=FS_HZ, solver=SOLVER)


def case_ii(effects=(), gamma=300.0, duration_s=0.3, params=CASE_II):
    return ModelSystem(params, CaseII(params.slip_line_force_n, gamma=gamma), effects, duration_s)


def power_spectrum(signal: np.ndarray, fs_hz: float, pad: int = 8):
    """(f in Hz, |X|^2) of a Hann-windowed, zero-padded record."""
    n = pad * signal.size
    spectrum = np.abs(np.fft.rfft(signal * np.hanning(signal.size), n)) ** 2
    return np.fft.rfftfreq(n, 1.0 / fs_hz), spectrum


def band_fraction(f, spectrum, centre_hz, half_width_hz=5.0):
    """Share of the record's energy within centre_hz +- half_width_hz."""
    return spectrum[np.abs(f - centre_hz) < half_width_hz].sum() / spectrum.sum()


@pytest.fixture(scope="module")
def baseline_short():
    return run(case_ii())


# -- the contract, for every registered effect ----------------------------------


def test_registry_knows_the_builtins_and_the_example():
    assert {"caliper_mode", "hydraulic_lag", "torque_ripple", "pad_temperature"} <= set(EFFECTS)


@pytest.mark.parametrize("name", EFFECTS)
def test_defaults_instantiate_within_bounds(name):
    cls = available_effects()[name]
    effect = cls()
    assert set(effect.values) == set(cls.parameters)
    for key, spec in cls.parameters.items():
        assert spec.lo <= spec.default <= spec.hi, key
        assert effect.values[key] == spec.default
        assert getattr(effect, key) == spec.default
        assert spec.unit and spec.doc, f"{name}.{key} needs a unit and a meaning"


@pytest.mark.parametrize("name", EFFECTS)
def test_bounds_are_enforced(name):
    cls = available_effects()[name]
    for key, spec in cls.parameters.items():
        for outside in (spec.lo - 1.0 - abs(spec.lo), spec.hi + 1.0 + abs(spec.hi)):
            if math.isfinite(outside):
                with pytest.raises(ModelError, match=key):
                    cls(**{key: outside})


@pytest.mark.parametrize("name", EFFECTS)
def test_unknown_parameter_lists_the_parameters(name):
    cls = available_effects()[name]
    with pytest.raises(ModelError) as info:
        cls(no_such_parameter=1.0)
    message = str(info.value)
    assert "no_such_parameter" in message
    for key in cls.parameters:
        assert key in message


@pytest.mark.parametrize("name", EFFECTS)
def test_parse_effect_round_trips_repr(name):
    effect = available_effects()[name]()
    again = parse_effect(repr(effect))
    assert type(again) is type(effect)
    assert again.values == effect.values
    assert repr(again) == repr(effect)
    assert type(parse_effect(name.upper())) is type(effect)  # names are case-insensitive
    rng = np.random.default_rng(3)
    values = {
        key: float(rng.uniform(spec.lo, min(spec.hi, spec.lo + 10.0 * max(1.0, abs(spec.lo)))))
        for key, spec in type(effect).parameters.items()
    }
    odd = type(effect)(**values)
    assert parse_effect(repr(odd)).values == odd.values  # every digit survives the text form


@pytest.mark.parametrize("name", EFFECTS)
def test_documented_and_acts_somewhere(name):
    cls = available_effects()[name]
    assert inspect.getdoc(cls) and len(inspect.getdoc(cls)) > 20
    assert isinstance(cls.signature, str) and len(cls.signature) > 20
    assert isinstance(cls.identifiable_from_acceleration, bool)
    overridden = [h for h in HOOKS if getattr(cls, h) is not getattr(Effect, h)]
    assert overridden, f"{name} overrides no plug-in point"
    for hook in overridden:
        assert inspect.getdoc(getattr(cls, hook)), f"{name}.{hook} has no docstring"


@pytest.mark.parametrize("name", EFFECTS)
def test_short_case_ii_run_differs_from_baseline(name, baseline_short):
    """Every effect with its defaults changes the motion of the paper's four coordinates.

    Compared are the caliper acceleration and the angles of d, r, b, t: an
    effect may act only on the static wind-up (backlash under a steady
    creep torque does), which the angles still show.
    """
    effect = available_effects()[name]()
    result = run(case_ii([effect]))
    caliper = result.accel_g(CALIPER)
    assert np.all(np.isfinite(caliper)) and np.all(np.isfinite(result.theta))
    assert result.time_s.size == baseline_short.time_s.size
    assert result.theta.shape[1] == result.system.n_dof
    base_caliper = baseline_short.accel_g(CALIPER)
    accel_change = np.abs(caliper - base_caliper).max() / np.abs(base_caliper).max()
    base_theta = baseline_short.theta
    span = np.ptp(base_theta, axis=0) + np.abs(base_theta).max(axis=0)
    angle_change = (np.abs(result.theta[:, :4] - base_theta).max(axis=0) / span).max()
    assert max(accel_change, angle_change) > 1e-3


@pytest.mark.parametrize(
    "name", ["caliper_mode", "hydraulic_lag", "torque_ripple", "pad_temperature"]
)
def test_fast_and_reference_solvers_agree_on_the_first_transitions(name):
    system = case_ii([parse_effect(name)], duration_s=0.04)
    fast = run(system).transitions[:2]
    reference = simulate(system, fs_hz=FS_HZ, solver="paper-rk45").transitions[:2]
    assert [t.kind for t in fast] == [t.kind for t in reference] == ["slip", "stick"]
    for ours, theirs in zip(fast, reference, strict=True):
        assert theirs.time_s == pytest.approx(ours.time_s, abs=6e-5)  # ~2 paper steps of 2^-15 s


# -- ModelSystem applies the hooks exactly ----------------------------------------


def test_no_effects_is_the_papers_model_bit_for_bit():
    p = CASE_II
    forcing = CaseII(p.slip_line_force_n, gamma=300.0)
    system = ModelSystem(p, forcing, [])
    t = np.linspace(0.0, 2.0, 10007)
    assert np.array_equal(system.normal_force(t), forcing(t))
    assert np.array_equal(system.drive_torque(t), np.full_like(t, p.Td))
    for ours, papers in zip((system.J, system.C, system.K), slip_matrices(p), strict=True):
        assert np.array_equal(ours, papers)
    assert system.coordinates == ("d", "r", "b", "t")


def test_force_and_torque_tables_interpolate_between_grid_points():
    p = CASE_II
    ramp = Tabulated(np.array([0.0, 1.0]), np.array([1100.0, 800.0]))
    lag = HydraulicLag(tau_h=0.02)
    ripple = TorqueRipple(a=0.3, f_hz=24.0, phase_rad=0.5)
    system = ModelSystem(p, ramp, [lag, ripple], duration_s=0.5)
    t = np.linspace(0.0, 0.5, 1001) + 0.37 * EFFECT_GRID_S  # off the table grid
    slope = -300.0
    exact_force = ramp(t) - lag.tau_h * slope * (1.0 - np.exp(-t / lag.tau_h))
    np.testing.assert_allclose(system.normal_force(t), exact_force, rtol=0, atol=1e-6)
    exact_torque = p.Td * (1.0 + 0.3 * np.sin(2 * np.pi * 24.0 * t + 0.5))
    np.testing.assert_allclose(system.drive_torque(t), exact_torque, rtol=0, atol=1e-4)


def test_initial_state_uses_the_effect_inputs_at_t0():
    p = CASE_II
    ripple = TorqueRipple(a=0.2, phase_rad=np.pi / 2)  # Td(0) = 1.2 Td
    system = case_ii([ripple, CaliperMode()])
    x0 = system.initial_state()
    n = system.n_dof
    assert n == 5
    accel = system.acceleration(0.0, x0[:n], x0[n:], sticking=True)
    assert np.abs(accel).max() < 1e-8
    assert system.sticking_torque(0.0, x0[:n], x0[n:]) == pytest.approx(1.2 * p.Td)
    assert x0[4] == pytest.approx(x0[CALIPER])  # the extra inertia rests with b, spring unloaded


# -- caliper_mode: an extra mode at its frequency -----------------------------------


def _stick_matrices(system: ModelSystem):
    """Sticking J, C, K with r and b locked, by the transform of ModelSystem.initial_state."""
    lock = np.delete(np.eye(system.n_dof), CALIPER, axis=1)
    lock[CALIPER, ROTOR] = 1.0
    return tuple(lock.T @ m @ lock for m in (system.J, system.C, system.K))


def test_caliper_mode_slip_frequencies_match_the_assembled_matrices():
    p = CASE_II.replace(cb=0.0)  # undamped caliper pair: natural frequencies are exact
    effect = CaliperMode(cc=0.0)
    system = case_ii([effect], params=p)
    assert system.coordinates == ("d", "r", "b", "t", "c")
    found = [m.natural_frequency_hz for m in modes(system.J, system.C, system.K)]
    for expected in effect.slip_frequencies_hz(p):
        assert min(abs(np.array(found) - expected)) < 1e-9 * expected


def test_caliper_mode_adds_a_slip_mode_and_moves_the_brake_mode():
    p = CASE_II
    effect = CaliperMode()
    lower, upper = effect.slip_frequencies_hz(p)
    assert (lower, upper) == pytest.approx((79.41, 178.13), abs=0.01)
    base = [m.damped_frequency_hz for m in modes(*slip_matrices(p)) if m.damped_frequency_hz > 0]
    system = case_ii([effect])
    found = [m.damped_frequency_hz for m in modes(system.J, system.C, system.K)]
    found = [f for f in found if f > 0]
    assert len(found) == len(base) + 1
    assert found[:2] == pytest.approx(base[:2], rel=1e-9)  # driveline modes untouched
    assert found[2:] == pytest.approx([lower, upper], rel=2e-3)  # 95.4 Hz is gone
    assert min(abs(np.array(found) - base[-1])) > 10.0


def test_caliper_mode_adds_a_sticking_mode_near_sqrt_kc_over_jc():
    effect = CaliperMode()
    base_system = case_ii([])
    system = case_ii([effect])
    base = [m for m in modes(*_stick_matrices(base_system)) if m.damped_frequency_hz > 0]
    found = [m for m in modes(*_stick_matrices(system)) if m.damped_frequency_hz > 0]
    assert [m.damped_frequency_hz for m in base] == pytest.approx([2.38, 4.63, 54.6], abs=0.05)
    assert len(found) == len(base) + 1
    for old, new in zip(base, found[:3], strict=True):
        assert new.damped_frequency_hz == pytest.approx(old.damped_frequency_hz, rel=0.05)
    new_mode = found[-1]
    # r = b is 14x heavier than Jc and grounded by kd + kt + kb: Jc swings on a nearly fixed base
    assert new_mode.damped_frequency_hz == pytest.approx(
        np.sqrt(effect.kc / effect.Jc) / (2 * np.pi), rel=0.06
    )
    c_index = system.coordinates.index("c") - 1  # b is folded into r = b
    assert abs(new_mode.shape[c_index]) == pytest.approx(1.0)  # Jc carries the new mode


def test_caliper_mode_rings_in_the_simulated_caliper_acceleration():
    """Steady sliding after the last transition: b rings at the new slip modes, not 95.4 Hz."""
    effect = CaliperMode()
    lower, upper = effect.slip_frequencies_hz(CASE_II)
    tails = {}
    for key, effects in (("base", []), ("mode", [effect])):
        result = run(case_ii(effects, gamma=800.0, duration_s=1.0))
        last = result.transitions[-1]
        assert last.kind == "slip" and last.time_s < 0.4  # steady sliding well before the end
        f, spectrum = power_spectrum(result.accel_g(CALIPER)[result.time_s > last.time_s], FS_HZ)
        tails[key] = (f, spectrum)
    f_base, base = tails["base"]
    f_mode, mode = tails["mode"]  # tails differ in length: each has its own frequency grid
    assert f_mode[np.argmax(mode)] == pytest.approx(lower, abs=1.0)
    assert f_base[np.argmax(base)] == pytest.approx(95.4, abs=1.0)
    assert band_fraction(f_mode, mode, upper) > 1e-4
    assert band_fraction(f_mode, mode, upper) > 1e3 * band_fraction(f_base, base, upper)


def test_caliper_mode_rings_after_the_final_stick_of_a_case_i_event():
    effect = CaliperMode()
    p = ModelParams()
    stick_mode = max(
        m.damped_frequency_hz
        for m in modes(*_stick_matrices(ModelSystem(p, Constant(1000.0), [effect])))
    )
    fractions = {}
    for key, effects in (("base", []), ("mode", [effect])):
        system = ModelSystem(p, CaseI(p.slip_line_force_n, length_s=0.3), effects, 1.2)
        result = run(system)
        last = result.transitions[-1]
        assert last.kind == "stick" and last.time_s < 0.5
        tail = result.accel_g(CALIPER)[result.time_s > last.time_s]
        fractions[key] = band_fraction(*power_spectrum(tail, FS_HZ), stick_mode)
    assert fractions["mode"] > 1e-5
    assert fractions["mode"] > 1e3 * fractions["base"]


# -- hydraulic_lag: a first-order lag that delays onset and end ----------------------


def test_hydraulic_lag_step_response_reaches_63_percent_at_tau():
    tau = 0.05
    t = np.arange(0.0, 0.5, EFFECT_GRID_S)
    step_at = 0.1
    command = np.where(t < step_at, 1000.0, 800.0)
    force = HydraulicLag(tau_h=tau).normal_force(t, command)
    assert force[0] == 1000.0 and np.all(force[t < step_at] == 1000.0)
    fallen = (1000.0 - np.interp(step_at + tau, t, force)) / 200.0
    assert fallen == pytest.approx(1.0 - np.exp(-1.0), abs=2e-4)
    assert force[-1] == pytest.approx(800.0 + 200.0 * np.exp(-(0.5 - step_at) / tau), rel=1e-4)


def test_first_order_lag_is_exact_for_piecewise_linear_input_and_keeps_dc():
    tau, slope = 0.03, 250.0
    t = np.arange(0.0, 0.4, 1e-3)  # coarse grid: exactness does not depend on the step
    lagged = first_order_lag(t, 500.0 + slope * t, tau)
    exact = 500.0 + slope * t - tau * slope * (1.0 - np.exp(-t / tau))
    np.testing.assert_allclose(lagged, exact, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(first_order_lag(t, np.full_like(t, 987.0), tau), 987.0, rtol=1e-13)
    with pytest.raises(ModelError, match="uniform"):
        first_order_lag(np.array([0.0, 0.1, 0.3]), np.ones(3), tau)


def _slip_window_s(system: ModelSystem) -> tuple[float, float]:
    """First and last time (s) rb mu_s Fn(t) is below the static load Td: the brake must slip."""
    t = np.arange(0.0, system.duration_s, EFFECT_GRID_S)
    below = np.flatnonzero(system.breakaway_torque(t) < system.params.Td)
    return float(t[below[0]]), float(t[below[-1]])


def test_hydraulic_lag_delays_the_first_slip_by_the_lagged_crossing():
    lag = HydraulicLag(tau_h=0.05)
    base_system, lag_system = case_ii([], duration_s=0.1), case_ii([lag], duration_s=0.1)
    first = {}
    for key, system in (("base", base_system), ("lag", lag_system)):
        result = run(system)
        first[key] = result.transition_times("slip")[0]
        assert first[key] == pytest.approx(_slip_window_s(system)[0], abs=2.0 / FS_HZ)
    # the commanded force starts falling at t = 0: a lag from rest costs ~sqrt(2 tau t_cross)
    assert first["lag"] - first["base"] > 0.3 * lag.tau_h


@pytest.mark.parametrize("tau_h", [0.02, 0.05])
def test_hydraulic_lag_delays_both_onset_and_end_of_a_case_i_event(tau_h):
    """Onset and end follow the lagged force: both come later than without the lag."""
    p = ModelParams()
    windows = {}
    for key, effects in (("base", []), ("lag", [HydraulicLag(tau_h=tau_h)])):
        system = ModelSystem(p, CaseI(p.slip_line_force_n, length_s=0.5), effects, 1.2)
        result = run(system)
        down, up = _slip_window_s(system)
        slips, sticks = result.transition_times("slip"), result.transition_times("stick")
        period = np.diff(slips[-4:]).mean()
        assert slips[0] == pytest.approx(down, abs=2.0 / FS_HZ)  # onset: the force falls below
        assert abs(sticks[-1] - up) < period  # end: within a cycle of the force rising above
        windows[key] = (down, up)
    assert windows["lag"][0] - windows["base"][0] > 0.3 * tau_h
    assert windows["lag"][1] - windows["base"][1] > 0.3 * tau_h


# -- torque_ripple: a (weak) line at the firing frequency ------------------------------


def test_torque_ripple_keeps_the_mean_torque():
    ripple = TorqueRipple(a=0.35, f_hz=24.0, phase_rad=0.3)
    t = np.arange(0.0, 1.0, 1e-5)  # 24 whole periods
    torque = ripple.drive_torque(t, np.full_like(t, 76.8))
    assert torque.mean() == pytest.approx(76.8, rel=1e-6)
    assert torque.max() == pytest.approx(76.8 * 1.35, rel=1e-6)


def test_torque_ripple_of_zero_amplitude_changes_nothing(baseline_short):
    result = run(case_ii([TorqueRipple(a=0.0)]))
    assert np.array_equal(result.accel_g(CALIPER), baseline_short.accel_g(CALIPER))


def _line_prominence(signal: np.ndarray, f0_hz: float) -> tuple[float, float]:
    """(|X| at f0 / median |X| 1.5-6 Hz either side, |X| at f0 / spectral peak)."""
    f, spectrum = power_spectrum(signal, FS_HZ)
    amplitude = np.sqrt(spectrum)
    at_line = amplitude[np.abs(f - f0_hz) < 0.3].max()
    ring = amplitude[(np.abs(f - f0_hz) < 6.0) & (np.abs(f - f0_hz) > 1.5)]
    return at_line / np.median(ring), at_line / amplitude.max()


def test_torque_ripple_adds_a_line_at_f_that_barely_reaches_the_caliper():
    """A clear line at f on the drive side (rotor); in the caliper well under 1 % of the peak."""
    ripple = TorqueRipple()
    lines = {}
    for key, effects in (("base", []), ("ripple", [ripple])):
        result = run(case_ii(effects, duration_s=2.0))
        steady = result.time_s >= 1.0
        lines[key] = (
            _line_prominence(result.accel_g(ROTOR)[steady], ripple.f_hz),
            _line_prominence(result.accel_g(CALIPER)[steady], ripple.f_hz),
        )
    (rotor, caliper), (base_rotor, _) = lines["ripple"], lines["base"]
    assert rotor[0] > 10.0 and rotor[0] > 5.0 * base_rotor[0]
    assert caliper[1] < 0.01  # it barely shows where a measurement has its sensor
    assert TorqueRipple.identifiable_from_acceleration is False


def test_caliper_mode_search_starts_put_the_upper_slipping_mode_at_the_residual_peak():
    from groanmeter.effects.caliper_mode import START_INERTIA_RATIOS, CaliperMode

    p = ModelParams()
    starts = CaliperMode.search_starts(p, 180.0)
    assert len(starts) == len(START_INERTIA_RATIOS)
    for point in starts:
        lower, upper = CaliperMode(**point).slip_frequencies_hz(p)
        assert upper == pytest.approx(180.0, rel=1e-9)
        assert lower < np.sqrt(p.kb / p.Jb) / (2 * np.pi)  # the pair's modes repel
    brake_mode_hz = np.sqrt(p.kb / p.Jb) / (2 * np.pi)
    assert CaliperMode.search_starts(p, 0.9 * brake_mode_hz) == []  # no upper mode there
    assert CaliperMode.search_starts(p, float("nan")) == []
