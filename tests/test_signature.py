"""The residual signature (compare.signature) on constructed cases whose answer is known:
a "measured" model is the paper's model plus a known extra term, the baseline is the
paper's model calibrated to it, and the signature must point at the term."""

import functools
import math

import numpy as np
import pytest

from groanmeter.compare.fit import fit
from groanmeter.compare.signature import (
    QUANTITIES,
    TERM_QUANTITIES,
    phase_averaged_quantities,
    residual_signature,
)
from groanmeter.compare.simulation import compare_run, run_release
from groanmeter.compare.space import LEVEL
from groanmeter.effects.base import Effect, EffectParam
from groanmeter.effects.registry import parse_effect
from groanmeter.executors import make_executor
from groanmeter.model.spec import ModelSpec
from groanmeter.model.system import CALIPER, ROTOR

LEVEL_N = 100.0
SPEC = ModelSpec(fs_hz=16000.0)
#: Normal force of the steady release at LEVEL_N below the slip line, N.
FN_N = SPEC.params.slip_line_force_n - LEVEL_N
#: The caliper displacement that doubles the normal force in DisplacementFriction, m.
X_REF_M = 1e-4


class DisplacementFriction(Effect):
    """Test physics: the slipping friction of a normal force that grows with the caliper
    displacement at a constant command, rb mu_k Fn (1 + gain rb theta_b / x_ref), as a
    force pair on r and b while slipping (|v| > 1e-6 rad/s)."""

    name = "displacement_friction"
    parameters = {
        "gain": EffectParam(0.1, 0.0, 1.0, "-", "relative Fn change per x_ref"),
        "fn_n": EffectParam(FN_N, 0.0, 1e4, "N", "normal force"),
    }
    signature = "test physics"

    def nonlinear_force(self, theta, omega, params):
        force = np.zeros(theta.size)
        v = omega[ROTOR] - omega[CALIPER]
        if abs(v) > 1e-6:
            extra = params.rb * params.mu_k * self.fn_n * self.gain * params.rb
            torque = np.sign(v) * extra * theta[CALIPER] / X_REF_M
            force[ROTOR], force[CALIPER] = -torque, torque
        return force


@functools.cache
def case(name):
    """(measured features, calibrated baseline, signature) of one constructed case."""
    extra = {
        "viscous": parse_effect("pad_viscous:c_v=3"),
        "displacement": DisplacementFriction(gain=0.1),
        "caliper_mode": parse_effect("caliper_mode"),
    }[name]
    measured = run_release(SPEC.with_effects([extra]), LEVEL_N).features
    baseline = fit(measured, SPEC, free=["mu_k", "kb", LEVEL], budget=40, refine=(0.08,))
    return measured, baseline, residual_signature(measured, baseline)


def test_friction_growing_with_slip_speed_is_found():
    _, baseline, sig = case("viscous")
    best = sig.grows_with
    assert best is not None and best.quantity == "slip_speed", sig.lines()
    assert best.amplitude == pytest.approx(3.0, rel=0.25)  # the hidden c_v, N m s/rad
    assert best.reduction >= 0.5 and best.r > 0.9
    other = next(t for t in sig.terms if t.quantity == "caliper_displacement")
    assert other.reduction < 0.2
    # friction ~ |v| acts through the slip, most in its second half; the residual's mean
    # position there was 0.75 of the slip (next to the re-stick, beyond 2/3) and is 0.63 since
    # the train period is summed within each jump class (a baseline 0.0548 instead of 0.0538)
    assert sig.part == "slip" and sig.position > 0.5, sig.lines()
    assert sig.near in ("", "re-stick")
    assert sig.error == baseline.error
    assert any("slip speed |v|" in line for line in sig.lines())


def test_friction_growing_with_caliper_displacement_is_found():
    _, _, sig = case("displacement")
    best = sig.grows_with
    assert best is not None and best.quantity == "caliper_displacement", sig.lines()
    # r 0.91 before the smooth-breakaway fix of the cycle extraction, 0.80 after: the term
    # fits take another path to about the same amplitude's order
    assert best.amplitude > 0 and best.reduction >= 0.25 and best.r > 0.75
    # as a normal-force gain: the hidden one is gain / x_ref = 100 % per mm; the calibration
    # takes up part of it, the order of magnitude stays
    assert 0.05 < best.per_mm < 2.0
    other = next(t for t in sig.terms if t.quantity == "slip_speed")
    assert other.reduction < 0.2


def test_a_mode_is_no_friction_term():
    _, _, sig = case("caliper_mode")
    assert sig.grows_with is None
    assert all(t.reduction < 0.2 for t in sig.terms) and len(sig.terms) == len(TERM_QUANTITIES)
    assert "no slipping friction term" in sig.growth()
    assert 100 < sig.peak_hz < 300  # the (b, c) pair's upper mode rings while slipping
    assert sig.carriers and sig.carriers[0].share >= sig.carriers[-1].share


def test_quantities_are_on_the_residual_phase_axis():
    extra = parse_effect("pad_viscous:c_v=3")
    measured = run_release(SPEC.with_effects([extra]), LEVEL_N).features
    evaluation = compare_run(measured, run_release(SPEC, LEVEL_N))
    quantities, reconstruction_r = phase_averaged_quantities(evaluation)
    assert set(quantities) == set(QUANTITIES)
    assert reconstruction_r > 0.99  # the model's own cycle, averaged the same way
    v = quantities["slip_velocity"]
    phase = evaluation.pooled.cycle_phase
    slip = phase < evaluation.simulated.overall.slip_fraction
    # sticking: r and b locked; slipping: in the creep direction
    assert np.max(np.abs(v[~slip][5:-5])) < 1e-6 * np.max(np.abs(v))
    assert np.median(v[slip]) > 0
    fn = quantities["normal_force"]
    assert np.ptp(fn) < 1e-6 * fn.mean()  # a settled steady release


def test_signature_to_dict_is_complete():
    _, _, sig = case("viscous")
    d = sig.to_dict()
    assert d["grows_with"] == "slip_speed" and d["part"] == "slip"
    assert {c["quantity"] for c in d["correlations"]} == set(QUANTITIES)
    normal = next(c for c in d["correlations"] if c["quantity"] == "normal_force")
    assert normal["r_part"] is None  # constant under the steady release
    assert d["lines"] == sig.lines() and math.isfinite(d["reconstruction_r"])


def test_the_friction_terms_are_the_same_through_an_executor():
    """The terms' fits on worker processes (diagnose's map) give the serial numbers."""
    measured, baseline, serial = case("viscous")
    with make_executor(2) as executor:
        pooled = residual_signature(
            measured, baseline, map_fn=lambda fn, items: executor.map(fn, items)
        )
    assert serial.terms
    numbers = [(t.quantity, t.amplitude, t.error, t.n_runs) for t in serial.terms]
    assert [(t.quantity, t.amplitude, t.error, t.n_runs) for t in pooled.terms] == numbers
