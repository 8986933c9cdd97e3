"""diagnose on recordings made outside its development family (issue 12's test set; slow).

The recordings come from this package's independent generator (another model
implementation, solver, forcing and sensor chain than groanmeter's own
simulator and synth; README.md), drawn across issue 12's ranges. Nothing in
diagnose was tuned on them: its thresholds were derived by rule on synth's
``vehicle`` family and the retired rounds' controls (docs/design/diagnose.md)
before these sets were first diagnosed.
The confusion table is printed (``pytest -s``) and written beside the sets.
"""

from __future__ import annotations

import pytest

from groanmeter.compare.diagnose import Settings

from .evaluate import (
    IDENTIFIABLE,
    confusion_table,
    diagnose_recordings,
    recordings,
    tables,
    truth_fits,
    visible,
)
from .generator import SETS, generate_set


@pytest.fixture(scope="session")
def heldout(tmp_path_factory) -> list[dict]:
    root = tmp_path_factory.mktemp("heldout")
    paths = []
    for name in ("controls", "effects"):
        generate_set(name, root / name, jobs=2)
        paths += recordings(root / name)
    results = list(diagnose_recordings(paths, jobs=2))
    table = tables(results)
    (root / "confusion.md").write_text(table + "\n")
    print(f"\n{table}\n(written to {root / 'confusion.md'})")
    return results


def _of(results: list[dict], hidden: list[str], brake: bool | None = None) -> list[dict]:
    return [
        r
        for r in results
        if r["hidden"] == hidden and (brake is None or bool(r["brake_channel"]) == brake)
    ]


#: What the one evaluation of these sets (round 13, 2026-12-25, thresholds 0.08 / 0.30 / 6, 0.70
#: on a baseline within the floor, and timing 13, committed before the sets were diagnosed;
#: README, "Does diagnose hold ...") measured where issue 12's or 14's criterion is not met.
#: These stay as expected failures, not loosened tests: the criterion is the issue's.
MISSED = {
    "stribeck": (
        "measured: 4 of 6 named (effects-01 -52 %, -03 -61 %, -04 -63 %, -05 -50 %); "
        "effects-00 and -02 none, their baselines inside the floor (0.032, 0.050), where the "
        "truth itself falls only 28 and 37 %"
    ),
    "caliper_mode": (
        "measured: 4 of 6 named (effects-06 -54 %, -08 -90 %, -11 -83 %; effects-09 -76 % "
        "with a false second step, +pad_viscous); effects-07 and -10 none: the calibration "
        "absorbed the mode inside the floor (0.072 and 0.038, the truth without it 0.137 and "
        "0.132)"
    ),
    "visible": (
        "measured: the truth shows 14 effects; all 14 named with their error halved, 13 of "
        "them alone: effects-09 (caliper_mode) took a second step, +pad_viscous 0.0989 -> "
        "0.0501"
    ),
    "hydraulic_lag": "measured: 1 of 3 timed (effects-21); effects-20 and -22 none",
    "torque_ripple": (
        "measured: effects-18 (force) got caliper_mode, 0.0921 -> 0.0357 (-61 %); effects-19 none"
    ),
    "single_step": (
        "measured: effects-09 (caliper_mode) took a second step: baseline 0.415 -> "
        "+caliper_mode 0.0989 -> +pad_viscous 0.0501; every other single effect stopped"
    ),
    "two_effects": (
        "measured: none of the 3 identifiable pairs found whole; each named its stronger "
        "effect first and cut the error by >= 40 %: stribeck+caliper_mode 0.626 -> "
        "+caliper_mode 0.0799 (-87 %, inside the floor, so the selection stopped), "
        "pad_viscous+caliper_mode 0.606 -> +caliper_mode 0.122 (-80 %, no second candidate "
        "explained), stribeck+pad_viscous (force) 0.133 -> +stribeck 0.0516 (-61 %, inside "
        "the floor); caliper_mode+hydraulic_lag: caliper_mode, the lag untimed"
    ),
}


@pytest.mark.slow
def test_controls_give_none_on_95_percent(heldout):
    controls = _of(heldout, [])
    assert len(controls) == len(SETS["controls"])
    wrong = [(r["recording"], r["verdict"], r["baseline_error"]) for r in controls]
    wrong = [w for w in wrong if w[1] != "none"]
    assert len(wrong) <= 0.05 * len(controls), wrong  # >= 95 % none


@pytest.mark.slow
def test_controls_the_true_model_fits_give_none_on_95_percent(heldout):
    """The issue's share on the controls that the true model itself fits within the noise
    floor (evaluate.control_table): there diagnose's calibration and candidates decide
    alone. A control the truth does not fit is beyond one steady orbit of the paper's
    model (events on orbits from 19 to 37 Hz in one recording); the test above counts it."""
    controls = [r for r in _of(heldout, []) if truth_fits(r, Settings.noise_floor)]
    assert len(controls) >= 0.5 * len(SETS["controls"]), len(controls)
    wrong = [(r["recording"], r["verdict"], r["baseline_error"]) for r in controls]
    wrong = [w for w in wrong if w[1] != "none"]
    assert len(wrong) <= 0.05 * len(controls), wrong  # >= 95 % none


def _missed(key: str) -> list:
    return [pytest.mark.xfail(reason=MISSED[key], strict=False)] if key in MISSED else []


@pytest.mark.slow
@pytest.mark.parametrize(
    "effect", [pytest.param(e, marks=_missed(e)) for e in sorted(IDENTIFIABLE)]
)
def test_each_identifiable_effect_is_named_and_its_error_falls_by_half(heldout, effect):
    found = _of(heldout, [effect])
    assert len(found) == sum(1 for s in SETS["effects"] if s.effects == (effect,))
    for r in found:
        assert r["verdict"] == effect, (r["recording"], r["verdict"], r["path"])
        assert r["reduction"] >= 0.5, (r["recording"], r["path"])


@pytest.mark.slow
@pytest.mark.xfail(reason=MISSED["visible"], strict=False)
def test_every_effect_the_truth_shows_is_named_and_its_error_falls_by_half(heldout):
    """Per recording, by the oracle (evaluate.py): where the true model in diagnose's own
    comparison shows the effect (its error falls >= 50 % with it) and the calibrated
    baseline is not already within the noise floor, the effect is named and the error
    falls by half."""
    shown = [r for r in heldout if len(r["hidden"]) == 1 and visible(r, Settings.noise_floor)]
    assert len(shown) >= 6, [r["recording"] for r in shown]
    for r in shown:
        assert r["verdict"] == r["hidden"][0], (r["recording"], r["verdict"], r["path"])
        assert r["reduction"] >= 0.5, (r["recording"], r["path"])


@pytest.mark.slow
def test_an_effect_the_truth_cannot_show_is_not_named_as_another(heldout):
    """Where even the true model cannot show its effect, the verdict is `none`,
    `unexplained` or (by chance) the effect itself: never another effect."""
    hidden = [r for r in heldout if r["oracle"] is not None and not r["oracle"]["shows_effect"]]
    for r in hidden:
        assert r["verdict"] in ("none", "unexplained", *r["hidden"]), (r["recording"], r["path"])


@pytest.mark.slow
@pytest.mark.xfail(reason=MISSED["hydraulic_lag"], strict=False)
def test_a_hydraulic_lag_with_a_force_channel_is_timed_and_named(heldout):
    found = _of(heldout, ["hydraulic_lag"], brake=True)
    assert len(found) == 3
    for r in found:
        assert r["verdict"] == "hydraulic_lag", (r["recording"], r["verdict"])


@pytest.mark.slow
def test_what_cannot_be_identified_is_reported_with_the_channel_that_would_show_it(heldout):
    """A torque ripple (not seen in caliper acceleration) and a hydraulic lag without any
    brake channel: the report says which channel would make each identifiable."""
    ripple = _of(heldout, ["torque_ripple"])
    lag = _of(heldout, ["hydraulic_lag"], brake=False)
    assert len(ripple) == 2 and len(lag) == 1
    for r in ripple:
        assert "drive torque or engine speed" in r["not_tested"]["torque_ripple"]
    assert "normal-force or brake-pressure channel" in lag[0]["not_tested"]["hydraulic_lag"]


@pytest.mark.slow
def test_a_lag_without_a_brake_channel_names_no_effect(heldout):
    (r,) = _of(heldout, ["hydraulic_lag"], brake=False)
    assert r["verdict"] in ("none", "unexplained"), (r["recording"], r["verdict"])


@pytest.mark.slow
@pytest.mark.xfail(reason=MISSED["torque_ripple"], strict=False)
def test_a_torque_ripple_names_no_effect(heldout):
    for r in _of(heldout, ["torque_ripple"]):
        assert r["verdict"] in ("none", "unexplained"), (r["recording"], r["verdict"])


@pytest.fixture(scope="session")
def heldout_two(tmp_path_factory) -> list[dict]:
    root = tmp_path_factory.mktemp("heldout_two")
    generate_set("two_effects", root / "two_effects", jobs=2)
    results = list(diagnose_recordings(recordings(root / "two_effects"), jobs=2))
    print("\n" + confusion_table(results))
    return results


@pytest.mark.slow
@pytest.mark.xfail(reason=MISSED["two_effects"], strict=False)
def test_two_effects_are_found_one_after_the_other(heldout_two):
    """Issue 14: the stronger effect first, then the second on top of it (the same BIC
    rule), each step cutting the remaining error by at least 40 %."""
    for r in heldout_two:
        identifiable = [e for e in r["hidden"] if e in IDENTIFIABLE]
        if len(identifiable) < 2:
            continue  # caliper_mode + hydraulic_lag: the lag is timed in the first round
        assert sorted(r["effects"]) == sorted(identifiable), (r["recording"], r["path"])
        assert all(x >= 0.4 for x in r["round_reductions"] if x is not None), r["path"]


@pytest.mark.slow
@pytest.mark.xfail(reason=MISSED["single_step"], strict=False)
def test_a_single_effect_stops_after_one_step(heldout):
    for r in heldout:
        if len(r["hidden"]) == 1 and r["hidden"][0] in IDENTIFIABLE:
            assert len(r["effects"]) <= 1, (r["recording"], r["path"])
