"""The threshold rules of benchmarks/retired_controls.py (docs/design/diagnose.md,
Thresholds), on made-up development results with known answers."""

import importlib.util
from pathlib import Path

import pytest

from groanmeter.compare.diagnose import Settings

SHIPPED = Settings(min_reduction=0.3, timing_margin=7.0)

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "retired_controls.py"


@pytest.fixture(scope="module")
def rules():
    spec = importlib.util.spec_from_file_location("retired_controls", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def control(error: float, *reductions: float, timed: tuple = ()) -> dict:
    """A logged control: feature candidates removing ``reductions``, and force-timing ones
    (score, baseline RMS s, reduction) ``timed``."""
    features = {f"e{i}": {"reduction": r, "tested": "features"} for i, r in enumerate(reductions)}
    timing = {
        f"t{i}": {
            "score": score,
            "baseline_error": base_s,
            "reduction": r,
            "error": base_s * (1 - r),
            "tested": "force timing",
        }
        for i, (score, base_s, r) in enumerate(timed)
    }
    return {"baseline_error": error, "candidates": {**features, **timing}}


def test_the_floor_is_what_95_percent_of_the_controls_reach(rules):
    # 40 controls: 0.001 .. 0.040; ceil(0.95 * 40) = 38, the 38th smallest is 0.038
    dev = [{"effect": "none", "baseline_error": (i + 1) / 1000} for i in range(20)]
    dev.append({"effect": "stribeck", "baseline_error": 0.5})  # not a control
    retired = [control((i + 21) / 1000) for i in range(20)]
    retired.append({"recording": "x", "error": "no steady stick-slip cycles"})  # refused
    out = rules.thresholds(retired, dev, SHIPPED)
    assert out["n_controls"] == 40
    assert out["control_error_at_share"] == pytest.approx(0.038)
    assert out["noise_floor"] == 0.04  # rounded up to the next 0.01
    assert out["largest_control_error"] == pytest.approx(0.040)


def test_the_floor_reduction_counts_only_controls_within_the_floor(rules):
    dev = [{"effect": "none", "baseline_error": 0.01}] * 19
    retired = [control(0.02, 0.41, 0.12), control(0.5, 0.9)]  # the second is above the floor
    out = rules.thresholds(retired, dev, SHIPPED)
    assert out["noise_floor"] == 0.02 and out["n_retired_within_floor"] == 1
    assert out["largest_reduction_within_floor"] == pytest.approx(0.41)
    assert out["floor_reduction"] == 0.45
    weak = rules.thresholds([control(0.02, 0.1)], dev, SHIPPED)
    assert weak["floor_reduction"] == 0.3  # never below min_reduction


def test_a_timing_reduction_does_not_set_the_floor_reduction(rules):
    # a timed lag removing 90 % of a timing residual is not a feature fit's fall
    dev = [{"effect": "none", "baseline_error": 0.01}] * 19
    retired = [control(0.02, 0.41, timed=((-3.0, 0.5, 0.9),)), control(0.5)]
    out = rules.thresholds(retired, dev, SHIPPED)
    assert out["noise_floor"] == 0.02 and out["n_retired_within_floor"] == 1
    assert out["floor_reduction"] == 0.45


def test_the_timing_margin_is_past_every_retired_control_with_evidence(rules):
    dev = [{"effect": "none", "baseline_error": 0.01}] * 19
    retired = [
        control(0.02, timed=((-12.2, 0.027, 0.59),)),  # evidence: the baseline within 0.2 s
        control(0.02, timed=((-34.9, 0.9, 0.9),)),  # no evidence: 0.9 s off
    ]
    out = rules.thresholds(retired, dev, SHIPPED)
    assert out["n_timing_evidence"] == 1 and out["most_negative_timing_score"] == -12.2
    assert out["timing_margin"] == 13.0  # rounded away from zero
    # a line logged before ``tested`` and the baseline RMS were: by the effect, from
    # error / (1 - reduction)
    old = {"baseline_error": 0.02, "candidates": {"hydraulic_lag": {"score": -9.2,
           "error": 0.042, "reduction": 0.505}}}  # fmt: skip
    assert rules.thresholds([old], dev, SHIPPED)["timing_margin"] == 10.0
    calm = rules.thresholds([control(0.02, timed=((-2.0, 0.03, 0.1),))], dev, SHIPPED)
    assert calm["timing_margin"] == 7.0  # never below the shipped margin
