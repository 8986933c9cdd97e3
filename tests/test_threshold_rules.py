"""The threshold rules of benchmarks/retired_controls.py (docs/design/diagnose.md,
Thresholds), on made-up development results with known answers."""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "retired_controls.py"


@pytest.fixture(scope="module")
def rules():
    spec = importlib.util.spec_from_file_location("retired_controls", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def control(error: float, *reductions: float) -> dict:
    return {
        "baseline_error": error,
        "candidates": {f"e{i}": {"reduction": r} for i, r in enumerate(reductions)},
    }


def test_the_floor_is_what_95_percent_of_the_controls_reach(rules):
    # 40 controls: 0.001 .. 0.040; ceil(0.95 * 40) = 38, the 38th smallest is 0.038
    dev = [{"effect": "none", "baseline_error": (i + 1) / 1000} for i in range(20)]
    dev.append({"effect": "stribeck", "baseline_error": 0.5})  # not a control
    retired = [control((i + 21) / 1000) for i in range(20)]
    retired.append({"recording": "x", "error": "no steady stick-slip cycles"})  # refused
    out = rules.thresholds(retired, dev, min_reduction=0.3)
    assert out["n_controls"] == 40
    assert out["control_error_at_share"] == pytest.approx(0.038)
    assert out["noise_floor"] == 0.04  # rounded up to the next 0.01
    assert out["largest_control_error"] == pytest.approx(0.040)


def test_the_floor_reduction_counts_only_controls_within_the_floor(rules):
    dev = [{"effect": "none", "baseline_error": 0.01}] * 19
    retired = [control(0.02, 0.41, 0.12), control(0.5, 0.9)]  # the second is above the floor
    out = rules.thresholds(retired, dev, min_reduction=0.3)
    assert out["noise_floor"] == 0.02 and out["n_retired_within_floor"] == 1
    assert out["largest_reduction_within_floor"] == pytest.approx(0.41)
    assert out["floor_reduction"] == 0.45
    weak = rules.thresholds([control(0.02, 0.1)], dev, min_reduction=0.3)
    assert weak["floor_reduction"] == 0.3  # never below min_reduction
