"""``groanmeter modes``: paper Table 3, extra DOFs, JSON and errors."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli


def modes_json(*args):
    result = CliRunner().invoke(cli, ["modes", "--json", *args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_reproduces_table3_at_default_dt200():
    out = modes_json()
    assert out["dt"] == 200.0
    stick = [(m["damped_frequency_hz"], m["damping_ratio"]) for m in out["sticking"]]
    assert [float(f"{f:.3g}") for f, _ in stick] == [2.38, 4.63, 54.6]
    assert [float(f"{z:.3g}") for _, z in stick] == [0.0945, 0.0452, 0.0325]
    slip = [m["damped_frequency_hz"] for m in out["slipping"]]
    assert slip[0] == 0.0  # rigid body (d, r, t turn together)
    oscillating = [f for f in slip if f > 0]
    assert oscillating == pytest.approx([4.33, 34.75, 95.4], abs=0.06)
    brake = out["slipping"][-1]["shape"]
    assert abs(brake["b"]) == pytest.approx(1.0) and abs(brake["r"]) < 1e-6  # caliper alone
    assert set(out["sticking"][0]["shape"]) == {"d", "r=b", "t"}


def test_dt_and_extra_dof_and_state_effects():
    case1 = modes_json("--dt", "600")
    assert case1["dt"] == 600.0
    assert case1["sticking"][0]["damping_ratio"] > 0.0945
    out = modes_json("--effect", "caliper_mode", "--effect", "stribeck")
    assert out["not_included"] == ["stribeck"]
    assert "c" in out["slipping"][0]["shape"] and "c" in out["sticking"][0]["shape"]
    slip = [m["damped_frequency_hz"] for m in out["slipping"] if m["damped_frequency_hz"] > 0]
    # caliper_mode splits the 95.4 Hz brake mode into two (its docstring: ~79 and ~178 Hz)
    assert len(slip) == 4 and 75 < slip[2] < 85 and 170 < slip[3] < 185
    assert not np.isclose(slip, 95.4, atol=1).any()


def test_table_and_errors():
    runner = CliRunner()
    text = runner.invoke(cli, ["modes"]).output
    assert "sticking (d, r=b, t)" in text and "54.554" in text and "95.446" in text
    bad = runner.invoke(cli, ["modes", "--kb", "-5"])
    assert bad.exit_code == 1 and "kb" in bad.output
    assert runner.invoke(cli, ["modes", "--effect", "nope"]).exit_code == 1
