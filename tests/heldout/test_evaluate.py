"""The evaluation's tables on constructed results (fast: nothing is diagnosed)."""

from .evaluate import control_table, truth_fits


def _row(name: str, truth_error, verdict: str, hidden=()) -> dict:
    return {
        "recording": name,
        "hidden": list(hidden),
        "brake_channel": None,
        "truth_error": truth_error,
        "baseline_error": 0.05,
        "verdict": verdict,
    }


def test_the_control_table_counts_the_controls_the_true_model_fits():
    results = [
        _row("a.wav", 0.02, "none"),
        _row("b.wav", 0.25, "unexplained"),  # the truth is above the floor
        _row("c.wav", 0.05, "caliper_mode"),
        _row("d.wav", None, "none"),  # no steady stick-slip for the truth: not fitted
        _row("e.wav", None, "stribeck", hidden=["stribeck"]),  # not a control
    ]
    assert [truth_fits(r, 0.07) for r in results[:4]] == [True, False, True, False]
    table = control_table(results, 0.07)
    assert table.count("\n| ") == 4  # one row per control, none for the stribeck recording
    assert "| b.wav |  | 0.250 | 0.050 | unexplained |" in table
    assert table.endswith(
        "fits 2 of the 4 controls within the noise floor 0.07; 1 of those 2 got none."
    )
