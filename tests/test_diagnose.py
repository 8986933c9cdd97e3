"""diagnose: the criterion, identifiability, the CLI, and hidden effects found (slow).

Seeds. diagnose was developed on synth seeds 1-20 (effect parameters drawn
with ``numpy.random.default_rng(1000 + seed)``). The slow tests use seeds
that were never looked at during development: :data:`TEST_SEEDS`, derived
from ``numpy.random.SeedSequence(20261213)``, and effect parameters drawn
at random within ``groanmeter.synth.PLAUSIBLE_RANGES`` (not the defaults)
with a generator seeded from the same sequence.
"""

import functools
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare.diagnose import (
    CYCLE_DOF,
    MIN_REDUCTION,
    NOISE_FLOOR,
    SCORE_MARGIN,
    SEARCH_FACTOR,
    diagnose,
    effective_observations,
    information_criterion,
    neutral_effect,
    polish_baseline,
    search_bounds,
)
from groanmeter.compare.discrepancy import compare_features
from groanmeter.compare.fit import fit_model, simulate_features
from groanmeter.effects.registry import available_effects
from groanmeter.io import ArrayRecording
from groanmeter.model.parameters import ModelParams
from groanmeter.synth import random_effect, synthesize, write_synth

#: Seeds never used while developing diagnose (module docstring).
TEST_SEEDS = [int(s % 100000) + 100 for s in np.random.SeedSequence(20261213).generate_state(8)]


def _recording(effects=(), seed=TEST_SEEDS[0], force=False, **kw):
    data, channels, truth = synthesize(
        effects=effects, seed=seed, force_channel=force, variation="nominal", **kw
    )
    return ArrayRecording(data, truth["sample_rate_hz"], channels), truth


# -- the criterion (fast) ------------------------------------------------------------
def test_information_criterion_pays_for_parameters():
    n = 20
    base = information_criterion(0.4, 3, n)
    assert information_criterion(0.4, 5, n) - base == pytest.approx(2 * math.log(n))
    # halving the error is worth n ln 4, far more than two extra parameters
    assert information_criterion(0.2, 5, n) - base == pytest.approx(
        n * math.log(0.25) + 2 * math.log(n)
    )


def test_effective_observations_count_the_cycle_as_its_harmonics():
    p = ModelParams(dt=200.0)
    a = simulate_features(p, forcing_level=200.0)
    b = simulate_features(p.replace(mu_k=0.38), forcing_level=200.0)
    d = compare_features(a, b)
    weighted = [c for c in d.components.values() if c.weight > 0]
    assert effective_observations(d) == CYCLE_DOF + len(weighted) - 1
    assert effective_observations(d) < d.n_observations  # 200 cycle points are not 200 facts


def test_baseline_is_refitted_from_a_better_candidate_calibration():
    """A baseline stuck in a local optimum (a 6-simulation fit from mu_k 0.46) is refitted
    from a candidate's calibration near the truth; a worse calibration changes nothing."""
    truth = ModelParams(dt=200.0, mu_k=0.40)
    measured = simulate_features(truth, forcing_level=60.0, fs_hz=16000.0)
    stuck = fit_model(
        measured,
        params=ModelParams(dt=200.0, mu_k=0.46),
        free=["mu_k", "kb", "forcing_level"],
        max_evaluations=6,
        refine_widths=(),
    )
    near = {"mu_k": 0.41, "kb": truth.kb, "forcing_level": 70.0}
    polished, origin = polish_baseline(measured, stuck, {"stribeck": near})
    assert origin == "stribeck"
    assert polished.error_after < 0.5 * stuck.error_after
    assert polished.params.mu_k == pytest.approx(0.40, rel=0.02)
    assert polished.error_before == stuck.error_before
    assert polished.n_evaluations == len(polished.history) > stuck.n_evaluations
    far = {"mu_k": 0.25, "kb": truth.kb, "forcing_level": 400.0}
    assert polish_baseline(measured, polished, {"pad_viscous": far}) == (polished, None)


@pytest.mark.parametrize("name", sorted(available_effects()))
def test_candidates_start_at_the_vanishing_limit_inside_their_box(name):
    cls = available_effects()[name]
    start = neutral_effect(cls)
    box = search_bounds(cls)
    for key, spec in cls.parameters.items():
        lo, hi = box[f"{cls.name}.{key}"]
        assert start.values[key] == spec.lo
        assert spec.lo <= lo < hi <= spec.hi
        # the scan starts at the vanishing limit, or SEARCH_FACTOR**2 below the default
        assert lo == (max(spec.lo, spec.default / SEARCH_FACTOR**2) if spec.lo > 0 else spec.lo)


def test_guided_starts_cross_the_effect_points_with_the_level_line():
    from groanmeter.compare.fit import FORCING_LEVEL_BOUNDS, LEVEL_LINE_POINTS, guided_starts
    from groanmeter.effects.caliper_mode import START_INERTIA_RATIOS

    p = ModelParams(dt=200.0)
    cls = available_effects()["caliper_mode"]
    points = guided_starts([cls], p, 185.0, with_level=True)
    assert len(points) == len(START_INERTIA_RATIOS) * LEVEL_LINE_POINTS
    assert set(points[0]) == {
        "caliper_mode.Jc",
        "caliper_mode.kc",
        "caliper_mode.cc",
        "forcing_level",
    }
    levels = sorted({pt["forcing_level"] for pt in points})
    assert len(levels) == LEVEL_LINE_POINTS
    assert FORCING_LEVEL_BOUNDS[0] < levels[0] < levels[-1] < FORCING_LEVEL_BOUNDS[1]
    for pt in points[::LEVEL_LINE_POINTS]:
        mode = cls(Jc=pt["caliper_mode.Jc"], kc=pt["caliper_mode.kc"], cc=pt["caliper_mode.cc"])
        assert mode.slip_frequencies_hz(p)[1] == pytest.approx(185.0)
    assert len(guided_starts([cls], p, 185.0, with_level=False)) == len(START_INERTIA_RATIOS)
    assert guided_starts([available_effects()["stribeck"]], p, 185.0, with_level=True) == []
    assert guided_starts([cls], p, float("nan"), with_level=True) == []


@pytest.mark.parametrize(
    "name", sorted(n for n, c in available_effects().items() if c.identifiable_from_acceleration)
)
def test_vanishing_limits_leave_the_baseline_features(name):
    """A candidate nests the baseline: at its lower bounds the effect barely moves the
    features (the fit's error scale), at forcing levels on both orbit types."""
    p = ModelParams(dt=200.0)
    neutral = neutral_effect(available_effects()[name])
    for level in (150.0, 320.0):
        base = simulate_features(p, forcing_level=level, target_hz=85.0)
        with_limit = simulate_features(p, [neutral], forcing_level=level, target_hz=85.0)
        d = compare_features(base, with_limit)
        assert d.components["cycle"].error < 0.02, (level, d.components["cycle"].error)
        assert abs(d.components["frequency_hz"].error) < 0.005
    # a calibrated model near the slip line (pad_viscous dev seed 2's baseline, 33 Hz orbit):
    # the limit keeps the orbit (stribeck's old floor vs = 1e-5 moved it to 89 Hz, E 1.5)
    p = ModelParams(dt=200.0, mu_k=0.4413, kb=65254.0)
    base = simulate_features(p, forcing_level=293.2, target_hz=33.0)
    with_limit = simulate_features(p, [neutral], forcing_level=293.2, target_hz=33.0)
    d = compare_features(base, with_limit)
    assert abs(d.components["frequency_hz"].error) < 0.005 and d.error < 0.05


# -- identifiability and the CLI (fast: baseline fit only, few evaluations) -----------
def test_force_path_and_ripple_effects_are_not_identifiable_without_force():
    rec, _ = _recording(n_events=2, duration_s=8.0, fs_hz=16000.0)
    result = diagnose(rec, candidates=["hydraulic_lag", "torque_ripple"], max_evaluations=10)
    by_name = {c.effect: c for c in result.candidates}
    lag, ripple = by_name["hydraulic_lag"], by_name["torque_ripple"]
    assert not lag.identifiable and not ripple.identifiable
    assert "not identifiable from these channels" in lag.note
    assert "normal-force or brake-pressure channel" in lag.note
    assert "not identifiable from these channels" in ripple.note
    assert lag.score is None and ripple.score is None
    assert result.verdict in ("none", "unexplained")


def test_backlash_is_reported_not_identifiable_with_the_data_that_would_show_it():
    rec, _ = _recording(n_events=2, duration_s=8.0, fs_hz=16000.0)
    result = diagnose(rec, candidates=["backlash"], max_evaluations=10)
    (lash,) = result.candidates
    assert not lash.identifiable and lash.score is None
    assert "not identifiable from these channels" in lash.note
    assert "unloads the driveline" in lash.note
    assert "never opens" in lash.signature


def test_cli_json_and_self_contained_html(tmp_path):
    path = tmp_path / "rec.wav"
    write_synth(
        path, seed=TEST_SEEDS[1], n_events=2, duration_s=8.0, fs_hz=16000.0, variation="nominal"
    )
    html = tmp_path / "report.html"
    result = CliRunner().invoke(
        cli,
        [
            "diagnose",
            str(path),
            "--candidate",
            "torque_ripple",
            "--max-evaluations",
            "8",
            "--jobs",
            "1",
            "--json",
            "-o",
            str(html),
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert set(report) >= {"baseline", "candidates", "verdict", "reason"}
    assert report["baseline"]["error"] > 0 and "mu_k" in report["baseline"]["params"]
    assert report["baseline"]["refit"] is None  # no candidate fitted on features
    (cand,) = report["candidates"]
    assert cand["effect"] == "torque_ripple" and cand["identifiable"] is False
    assert report["verdict"] in ("none", "unexplained")
    text = html.read_text()
    assert "Verdict:" in text and "data:image/png;base64," in text
    assert "http://" not in text and "https://" not in text  # nothing fetched from outside


def test_cli_text_names_the_thresholds(tmp_path):
    path = tmp_path / "rec.wav"
    write_synth(
        path, seed=TEST_SEEDS[1], n_events=2, duration_s=8.0, fs_hz=16000.0, variation="nominal"
    )
    args = ["diagnose", str(path), "--candidate", "backlash", "--max-evaluations", "8"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[1].startswith("baseline: error ")
    assert any(line.startswith("verdict: ") for line in lines)
    assert lines[-1] == (
        f"thresholds: noise floor {NOISE_FLOOR:g}, score below -{SCORE_MARGIN:g}, at least "
        f"{100 * MIN_REDUCTION:.0f} % of the baseline error removed"
    )


def test_cli_rejects_a_non_html_report(tmp_path):
    path = tmp_path / "rec.wav"
    path.write_bytes(b"")
    result = CliRunner().invoke(cli, ["diagnose", str(path), "-o", str(tmp_path / "r.txt")])
    assert result.exit_code == 2
    assert not (tmp_path / "r.txt").exists()


# -- hidden effects (slow: full diagnoses on 15 s, 4-event recordings) ---------------
FEATURE_EFFECTS = sorted(
    n for n, c in available_effects().items() if c.identifiable_from_acceleration
)
#: Each effect's index into the test seeds and parameter draws: its place among the
#: effects fitted on features when the held-out recordings were drawn (backlash was one
#: of them then), so every effect keeps its held-out recording.
TEST_INDEX = {"backlash": 0, "caliper_mode": 1, "pad_viscous": 2, "stribeck": 3}


def _test_index(name):
    return TEST_INDEX.get(name, len(TEST_INDEX) + FEATURE_EFFECTS.index(name))


#: What diagnose measurably does NOT achieve on the held-out recordings (reason as
#: measured; docs/guide/synth-diagnose.md), as strict=False xfails. Measured once per
#: change, after the thresholds had been fixed on dev seeds, and not tuned. Session 5
#: (the onset-aligned comparison): none left; caliper_mode, short of half before
#: (0.202 -> 0.110, as far as the settled truth model went), now halves it.
RANKING_GAPS: dict[str, str] = {}
VERDICT_GAPS: dict[str, str] = {}


def _gap(name, gaps):
    reason = gaps.get(name)
    return [pytest.mark.xfail(reason=reason, strict=False)] if reason else []


@functools.cache
def _diagnosed(index, name):
    """One full diagnosis per hidden effect, shared by the ranking and verdict tests."""
    seed = TEST_SEEDS[2 + index % 6]
    rng = np.random.default_rng(np.random.SeedSequence([20261213, index]))
    effect = random_effect(name, rng)
    rec, _ = _recording([effect], seed=seed)
    return effect, diagnose(rec, jobs=2)


@pytest.mark.slow
@pytest.mark.parametrize(
    "index,name",
    [pytest.param(_test_index(n), n, marks=_gap(n, RANKING_GAPS)) for n in FEATURE_EFFECTS],
)
def test_right_effect_halves_the_error_and_ranks_first(index, name):
    effect, result = _diagnosed(index, name)
    right = next(c for c in result.candidates if c.effect == name)
    assert right.error is not None
    assert right.error <= 0.5 * result.baseline.error_after, (effect, right.note)
    scored = [c for c in result.candidates if c.score is not None]
    assert min(scored, key=lambda c: c.score).effect == name, (effect, result.reason)


@pytest.mark.slow
@pytest.mark.parametrize(
    "index,name",
    [pytest.param(_test_index(n), n, marks=_gap(n, VERDICT_GAPS)) for n in FEATURE_EFFECTS],
)
def test_hidden_effect_is_the_verdict(index, name):
    effect, result = _diagnosed(index, name)
    assert result.verdict == name, (effect, result.reason)


@pytest.mark.slow
def test_control_recording_without_effect_is_none():
    rec, _ = _recording((), seed=TEST_SEEDS[7])
    result = diagnose(rec, jobs=2)
    assert result.verdict == "none", result.reason


@pytest.mark.slow
def test_hydraulic_lag_with_force_channel_is_timed():
    rng = np.random.default_rng(np.random.SeedSequence([20261213, 99]))
    effect = random_effect("hydraulic_lag", rng)
    rec, _ = _recording([effect], seed=TEST_SEEDS[3], force=True)
    result = diagnose(rec, candidates=["hydraulic_lag"], jobs=1)
    (lag,) = result.candidates
    assert lag.identifiable and lag.tested == "force timing"
    assert lag.params["tau_h"] == pytest.approx(effect.tau_h, rel=0.35)
    assert lag.explains, lag.note
    assert result.verdict == "hydraulic_lag", result.reason
