"""diagnose: the criterion, the stages, identifiability, force timing, the CLI and its
loop (diagnose -o -> the printed compare command reproduces E), and hidden effects
found (slow).

Seeds. diagnose was developed on synth seeds 1-20 (effect parameters drawn
with ``numpy.random.default_rng(1000 + seed)``). The slow tests use seeds
that were never looked at during development: :data:`TEST_SEEDS`, derived
from ``numpy.random.SeedSequence(20261213)``, and effect parameters drawn
at random within ``groanmeter.synth.PLAUSIBLE_RANGES`` (not the defaults)
with a generator seeded from the same sequence.

The fast tests run diagnose with the ``tiny_calibration`` fixture (16-entry banks in a
tmp cache, a few simulations per stage): they test what it reports, not how well it
calibrates.
"""

import dataclasses
import functools
import json
import math
import shlex
import types

import numpy as np
import pytest
from _example_effects import effects_with_examples
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare import diagnose as diagnose_module
from groanmeter.compare import timing
from groanmeter.compare.diagnose import (
    SEARCHES,
    Candidate,
    CandidateJob,
    Settings,
    diagnose,
    effective_observations,
    information_criterion,
    polish_baseline,
    refine_candidate,
    required_reduction,
    run_search,
    search_tasks,
)
from groanmeter.compare.discrepancy import compare_features
from groanmeter.compare.features import brake_input, extract_features
from groanmeter.compare.fit import LEVEL_LINE_POINTS, fit, level_line_n
from groanmeter.compare.report import diagnosis_page
from groanmeter.compare.simulation import COMPARE_FS_HZ, run_release
from groanmeter.compare.space import LEVEL, LEVEL_BOUNDS_N
from groanmeter.compare.starts import (
    SCAN_POINTS,
    SEARCH_FACTOR,
    hint_starts,
    neutral_effect,
    scan_starts,
    search_bounds,
)
from groanmeter.compare.timing import force_timing_test
from groanmeter.effects.caliper_mode import SAMPLE_MODE_HZ, START_INERTIA_RATIOS
from groanmeter.effects.registry import available_effects, get_effect
from groanmeter.errors import GroanmeterError
from groanmeter.executors import make_executor
from groanmeter.io import ArrayRecording
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec
from groanmeter.synth import random_effect, synthesize, write_synth

#: Seeds never used while developing diagnose (module docstring).
TEST_SEEDS = [int(s % 100000) + 100 for s in np.random.SeedSequence(20261213).generate_state(8)]
PAPER = ModelSpec(params=ModelParams(dt=200.0), fs_hz=COMPARE_FS_HZ)
#: Built-in effects and the documented examples: the candidate contract covers both.
WITH_EXAMPLES = effects_with_examples()


def _recording(effects=(), seed=TEST_SEEDS[0], force=False, **kw):
    data, channels, truth = synthesize(
        effects=effects, seed=seed, force_channel=force, variation="nominal", **kw
    )
    return ArrayRecording(data, truth["sample_rate_hz"], channels), truth


@pytest.fixture(scope="module")
def short_drive():
    """8 s, 2 groans (TEST_SEEDS[0]: both have steady features), 16 kHz, no effect."""
    return _recording(n_events=2, duration_s=8.0, fs_hz=16000.0)[0]


# -- the criterion (fast) ------------------------------------------------------------
def test_information_criterion_pays_for_parameters():
    n = 20
    base = information_criterion(0.4, 3, n)
    assert base == pytest.approx(n * math.log(0.16 / n) + 3 * math.log(n))
    assert information_criterion(0.4, 5, n) - base == pytest.approx(2 * math.log(n))
    # halving the error is worth n ln 4, far more than two extra parameters
    assert information_criterion(0.2, 5, n) - base == pytest.approx(
        n * math.log(0.25) + 2 * math.log(n)
    )
    assert math.isfinite(information_criterion(0.0, 3, n))  # a perfect fit is not -inf


def test_effective_observations_count_the_cycle_as_its_harmonics():
    a = run_release(PAPER, 200.0).features
    b = run_release(PAPER.with_values({"mu_k": 0.38}), 200.0).features
    d = compare_features(a, b)
    weighted = [c for c in d.components.values() if c.weight > 0]
    assert effective_observations(d) == Settings.cycle_dof + len(weighted) - 1
    assert effective_observations(d, cycle_dof=3) == 3 + len(weighted) - 1
    assert effective_observations(d) < d.n_observations  # 200 cycle points are not 200 facts


def test_baseline_is_refitted_from_a_better_candidate_calibration():
    """A baseline stuck on another orbit (a fit that never left its start, mu_k 0.46 at
    100 N: E 0.6) is refitted from a candidate's calibration near the truth; a worse
    calibration changes nothing. (A 6-simulation fit from there is no longer stuck: its
    level line reaches the mu_k-level valley, E 0.012.)"""
    truth = ModelSpec(params=ModelParams(dt=200.0, mu_k=0.40), fs_hz=COMPARE_FS_HZ)
    measured = run_release(truth, 60.0, fs_hz=48000.0).features
    start = truth.with_values({"mu_k": 0.46})
    stuck = fit(
        measured, start, free=["mu_k", "kb", LEVEL], budget=1, n_scan=0, level_line=False,
        descents=0, refine=(),
    )  # fmt: skip
    assert stuck.error > 0.3
    settings = Settings(candidate_budget=20)
    near = {"mu_k": 0.41, "kb": truth.params.kb, LEVEL: 70.0}
    polished, origin = polish_baseline(measured, stuck, {"stribeck": near}, settings)
    assert origin == "stribeck"
    assert polished.error < min(0.5 * stuck.error, settings.noise_floor)
    assert polished.free == stuck.free and polished.spec.effects == ()
    assert polished.error_before == stuck.error_before
    assert polished.n_evaluations == len(polished.history) > stuck.n_evaluations
    assert polished.history[: stuck.n_evaluations] == stuck.history
    far = {"mu_k": 0.25, "kb": truth.params.kb, LEVEL: 400.0}
    same, none = polish_baseline(measured, polished, {"pad_viscous": far}, settings)
    assert same is polished and none is None


def test_a_calibration_without_stick_slip_is_passed_over(monkeypatch):
    """A candidate's calibration where the baseline has no steady stick-slip (the fit finds
    no orbit: held-out effects-05, round 2) leaves the baseline as it is instead of ending
    the diagnosis with an error."""
    import groanmeter.compare.diagnose as diagnose_module

    def no_orbit(measured, spec, **kw):
        raise GroanmeterError("rec.wav: no parameter set in the range gives steady stick-slip")

    monkeypatch.setattr(diagnose_module, "fit", no_orbit)
    baseline = types.SimpleNamespace(error=0.2, spec=PAPER)
    same, origin = polish_baseline(None, baseline, {"stribeck": {"mu_k": 0.69}}, Settings())
    assert same is baseline and origin is None


@pytest.mark.parametrize("name", sorted(WITH_EXAMPLES))
def test_candidates_start_at_the_vanishing_limit_inside_their_box(name):
    cls = WITH_EXAMPLES[name]
    start = neutral_effect(cls)
    box = search_bounds(cls)
    assert set(box) == {f"{cls.name}.{k}" for k in cls.parameters}
    for key, spec in cls.parameters.items():
        lo, hi = box[f"{cls.name}.{key}"]
        assert start.values[key] == spec.lo
        assert spec.lo <= lo < hi <= spec.hi
        # the scan starts at the vanishing limit, or SEARCH_FACTOR**2 below the default
        assert lo == (max(spec.lo, spec.default / SEARCH_FACTOR**2) if spec.lo > 0 else spec.lo)


def test_hint_starts_cross_the_effect_points_with_the_level_line():
    cls = available_effects()["caliper_mode"]
    measured = run_release(PAPER, 200.0).features  # not used: the residual peak is given
    names = [LEVEL, *(f"caliper_mode.{k}" for k in cls.parameters)]
    hints = functools.partial(hint_starts, measured, PAPER, slip_residual_hz=185.0)
    points = hints([cls], names, levels_n=level_line_n())
    assert len(points) == len(START_INERTIA_RATIOS) * LEVEL_LINE_POINTS
    assert set(points[0]) == {"caliper_mode.Jc", "caliper_mode.kc", "caliper_mode.cc", LEVEL}
    levels = sorted({pt[LEVEL] for pt in points})
    assert levels == level_line_n()
    assert LEVEL_BOUNDS_N[0] < levels[0] < levels[-1] < LEVEL_BOUNDS_N[1]
    for pt in points[::LEVEL_LINE_POINTS]:
        mode = cls(Jc=pt["caliper_mode.Jc"], kc=pt["caliper_mode.kc"], cc=pt["caliper_mode.cc"])
        assert mode.slip_frequencies_hz(PAPER.params)[1] == pytest.approx(185.0)
    without_level = hints([cls], names[1:], levels_n=level_line_n())
    assert len(without_level) == len(START_INERTIA_RATIOS)
    assert hints([available_effects()["stribeck"]], names, levels_n=level_line_n()) == []
    nan = hint_starts(measured, PAPER, [cls], names, levels_n=[100.0], slip_residual_hz=math.nan)
    assert nan == []


@pytest.mark.parametrize(
    "name", sorted(n for n, c in WITH_EXAMPLES.items() if c.identifiable_from_acceleration)
)
def test_the_scan_spreads_the_effect_over_its_box(name):
    """scan_starts: SCAN_POINTS distinct points inside the search box, over both halves
    of each parameter's range (log-scaled when it spans decades), the same on every call."""
    cls = WITH_EXAMPLES[name]
    points = scan_starts(cls, PAPER.params)
    box = search_bounds(cls)
    assert len(points) == SCAN_POINTS == len({tuple(sorted(p.items())) for p in points})
    assert points == scan_starts(cls, PAPER.params)
    for key, (lo, hi) in box.items():
        values = np.array([p[key] for p in points])
        assert np.all((lo <= values) & (values <= hi)), key
        middle = math.sqrt(lo * hi) if lo > 0 and hi / lo > 10 else (lo + hi) / 2
        assert (values < middle).any() and (values > middle).any(), key


def test_the_scan_of_a_mode_samples_its_frequency_not_its_box():
    """caliper_mode's scan goes through its search_sample: every point's own mode
    sqrt(kc / Jc) / 2 pi lies in SAMPLE_MODE_HZ (a box in (Jc, kc) would put most far
    outside it), clipped only by the search box."""
    box = search_bounds(get_effect("caliper_mode"))
    for p in scan_starts(get_effect("caliper_mode"), PAPER.params):
        f_hz = math.sqrt(p["caliper_mode.kc"] / p["caliper_mode.Jc"]) / (2 * math.pi)
        clipped = any(p[k] in box[k] for k in ("caliper_mode.Jc", "caliper_mode.kc"))
        assert clipped or SAMPLE_MODE_HZ[0] <= f_hz <= SAMPLE_MODE_HZ[1]


def _job(recording, effect, settings, slip_residual_hz=260.0):
    """A candidate job on a baseline calibrated in a few simulations."""
    measured = extract_features(recording)
    free = ("mu_k", "kb", LEVEL)
    base = fit(measured, PAPER, free=free, budget=4, n_scan=0, descents=1, max_jacobians=1)
    values = {n: base.values[n] for n in free}
    return CandidateJob(
        measured, effect, base.spec, base.spec, values, free, (), settings, slip_residual_hz
    )


def test_every_hint_of_an_effect_gets_its_own_recalibration(short_drive, tiny_calibration):
    """search_tasks: each search once per candidate, and one ``recalibrate`` per hint of
    an effect that has hints (caliper_mode: one per inertia ratio), none for one that has
    none; the held values are the hint's; the tasks come in SEARCHES order (largest
    budget first)."""
    mode = _job(short_drive, "caliper_mode", tiny_calibration)
    plain = dataclasses.replace(mode, effect="stribeck")
    tasks = search_tasks([mode, plain])
    order = [SEARCHES.index(t.search) for t in tasks]
    assert order == sorted(order)
    for job, n_hints in ((mode, len(START_INERTIA_RATIOS)), (plain, 0)):
        mine = [t.search for t in tasks if t.job is job]
        assert mine.count("recalibrate") == n_hints
        assert sorted(s for s in mine if s != "recalibrate") == sorted(
            s for s in SEARCHES if s != "recalibrate"
        )
    held = [dict(t.held) for t in tasks if t.search == "recalibrate"]
    hints = get_effect("caliper_mode").search_starts(mode.baseline.params, 260.0)
    assert held == [{f"caliper_mode.{k}": v for k, v in h.items()} for h in hints]


def test_a_recalibration_holds_the_effect_and_moves_the_calibration(short_drive, tiny_calibration):
    """run_search("recalibrate"): the effect stays at the hint, the baseline's free
    values are fitted afresh (from the calibration bank, not the baseline's point), and
    the fit's values name the held ones too, so the refinement starts from them."""
    job = _job(short_drive, "caliper_mode", tiny_calibration)
    task = next(t for t in search_tasks([job]) if t.search == "recalibrate")
    out = run_search(task)
    assert out.failed == "" and out.fit is not None
    (effect,) = out.fit.spec.effects
    held = dict(task.held)
    assert {f"caliper_mode.{k}": getattr(effect, k) for k in effect.parameters} == held
    assert set(out.fit.values) == {*job.free, *held}
    assert {k: out.fit.values[k] for k in job.free} != job.baseline_values


def test_a_hint_where_nothing_groans_is_no_fit_not_a_failure(
    short_drive, tiny_calibration, monkeypatch
):
    job = _job(short_drive, "caliper_mode", tiny_calibration)
    task = next(t for t in search_tasks([job]) if t.search == "recalibrate")

    def no_stick_slip(*args, **kwargs):
        raise GroanmeterError("no parameter set in the fit's range gives steady stick-slip")

    monkeypatch.setattr(diagnose_module, "fit", no_stick_slip)
    out = run_search(task)
    assert (out.fit, out.failed) == (None, "")
    # a candidate none of whose searches fitted fails, with the reason
    failed = refine_candidate((job, [out]))
    assert failed.fit is None and "steady stick-slip" in failed.failed


@pytest.mark.parametrize(
    "name", sorted(n for n, c in WITH_EXAMPLES.items() if c.identifiable_from_acceleration)
)
def test_vanishing_limits_leave_the_baseline_features(name):
    """A candidate nests the baseline: at its lower bounds the effect barely moves the
    features (the fit's error scale), at forcing levels on both orbit types."""
    neutral = neutral_effect(WITH_EXAMPLES[name])
    for level in (150.0, 320.0):
        base = run_release(PAPER, level, target_hz=85.0).features
        with_limit = run_release(PAPER.with_effects([neutral]), level, target_hz=85.0).features
        d = compare_features(base, with_limit)
        assert d.components["cycle"].error < 0.02, (level, d.components["cycle"].error)
        assert abs(d.components["frequency_hz"].error) < 0.005
    # a calibrated model near the slip line (pad_viscous dev seed 2's baseline, 33 Hz orbit):
    # the limit keeps the orbit (stribeck's old floor vs = 1e-5 moved it to 89 Hz, E 1.5)
    near = PAPER.with_values({"mu_k": 0.4413, "kb": 65254.0})
    base = run_release(near, 293.2, target_hz=33.0).features
    with_limit = run_release(near.with_effects([neutral]), 293.2, target_hz=33.0).features
    d = compare_features(base, with_limit)
    assert abs(d.components["frequency_hz"].error) < 0.005 and d.error < 0.05


# -- identifiability (fast: a tiny calibration) ----------------------------------------
def test_force_path_and_ripple_effects_are_not_identifiable_without_force(
    short_drive, tiny_calibration
):
    result = diagnose(short_drive, candidates=["hydraulic_lag", "torque_ripple"])
    by_name = {c.effect: c for c in result.candidates}
    lag, ripple = by_name["hydraulic_lag"], by_name["torque_ripple"]
    assert not lag.identifiable and not ripple.identifiable
    assert lag.tested == ripple.tested == "no"
    assert "not identifiable from these channels" in lag.note
    assert "normal-force or brake-pressure channel" in lag.note
    assert "not identifiable from these channels" in ripple.note
    assert "drive torque or engine speed" in ripple.note
    assert lag.score is None and ripple.score is None
    assert result.verdict in ("none", "unexplained")
    assert result.settings == tiny_calibration and result.free == ["mu_k", "kb", "kt", "dt", LEVEL]
    assert (
        result.fitted_spec == result.baseline.spec and result.fitted_error == result.baseline.error
    )


def test_backlash_is_reported_not_identifiable_with_the_data_that_would_show_it(
    short_drive, tiny_calibration
):
    result = diagnose(short_drive, candidates=["backlash"])
    (lash,) = result.candidates
    assert not lash.identifiable and lash.score is None
    assert "not identifiable from these channels" in lash.note
    assert "unloads the driveline" in lash.note
    assert "never opens" in lash.signature


def test_the_path_gives_a_timing_verdict_in_seconds_not_as_an_e(short_drive, tiny_calibration):
    """A lag named by force timing has an RMS timing error in s, not a feature E: the
    path says so instead of printing it beside the errors."""
    result = diagnose(short_drive, candidates=["backlash"])
    lag = Candidate(effect="hydraulic_lag", signature="", identifiable=True, tested="force timing")
    lag.error, lag.baseline_error = 0.040, 0.0935
    first = dataclasses.replace(result.rounds[0], verdict="hydraulic_lag", candidates=[lag])
    timed = dataclasses.replace(result, rounds=[first])
    base = f"baseline {result.baseline.error:.3g}"
    assert timed.path == f"{base} -> +hydraulic_lag (RMS onset and end timing 0.0935 -> 0.04 s)"
    assert result.path == base


def test_an_unexplained_residual_gets_its_signature(short_drive, tiny_calibration, monkeypatch):
    """Noise floor 0 and only an unidentifiable candidate: nothing can explain the
    residual, so diagnose probes its signature (text, JSON, report)."""
    settings = dataclasses.replace(tiny_calibration, noise_floor=0.0)
    result = diagnose(short_drive, candidates=["backlash"], settings=settings)
    assert result.verdict == "unexplained"
    sig = result.residual_signature
    assert sig is not None and sig.part in ("slip", "stick", "cycle")
    assert sig.error == pytest.approx(result.baseline.error)
    lines = sig.lines()
    assert lines[0].startswith("where: ") and any(x.startswith("grows with: ") for x in lines)
    payload = result.to_dict()["residual_signature"]
    assert payload["part"] == sig.part and payload["lines"] == lines
    assert "residual signature says where" in result.reason
    page = diagnosis_page(result).text()
    assert "Residual signature" in page and lines[0].split(" (")[0] in page


def test_the_signature_is_probed_only_for_an_unexplained_residual(short_drive, tiny_calibration):
    settings = dataclasses.replace(tiny_calibration, noise_floor=1.0)  # everything adequate
    result = diagnose(short_drive, candidates=["backlash"], settings=settings)
    assert result.verdict == "none"
    assert result.residual_signature is None and result.to_dict()["residual_signature"] is None


def test_known_values_are_not_calibrated(short_drive, tiny_calibration):
    known = PAPER.with_values({"dt": 350.0, "kt": 21000.0})
    result = diagnose(short_drive, known, fixed=["dt", "kt"], candidates=["backlash"])
    assert result.fixed == ["dt", "kt"] and result.free == ["mu_k", "kb", LEVEL]
    assert set(result.baseline.values) == {"mu_k", "kb", LEVEL}
    assert (result.baseline.spec.params.dt, result.baseline.spec.params.kt) == (350.0, 21000.0)
    payload = result.to_dict()
    assert payload["baseline"]["fixed"] == ["dt", "kt"]
    assert [e["label"] for e in payload["events"]] == ["event 1", "event 2"]


def test_a_feature_candidate_nests_the_baseline(short_drive, tiny_calibration):
    """A candidate fitted on the features never scores worse than the baseline (its
    vanishing limit is the baseline), and its spec carries the effect."""
    result = diagnose(short_drive, candidates=["pad_viscous"])
    (cand,) = result.candidates
    assert cand.tested == "features" and cand.identifiable and cand.error is not None
    assert cand.error <= cand.baseline_error == result.baseline.error
    assert cand.score is not None and cand.n_evaluations > 0
    assert set(cand.params) == {*get_effect("pad_viscous").parameters, "model"}
    assert set(cand.params["model"]) == set(result.free)
    if cand.error < result.baseline.error:
        assert [e.name for e in cand.spec.effects] == ["pad_viscous"]
    assert cand.note.startswith("addresses: ")


def test_a_baseline_within_the_floor_needs_the_larger_reduction():
    s = Settings()
    assert s.floor_reduction > s.min_reduction
    assert required_reduction(s.noise_floor + 0.01, s) == s.min_reduction
    assert required_reduction(s.noise_floor, s) == s.floor_reduction
    assert required_reduction(0.01, s, timed=True) == s.min_reduction  # timing: not E


@pytest.mark.parametrize("floor", [0.0, 1.0])
def test_the_floor_rule_decides_the_same_fit(short_drive, tiny_calibration, floor):
    """The same candidate fit, every other threshold passed: named when the baseline is
    above the floor, not named (and told why) when the baseline is within it."""
    settings = dataclasses.replace(
        tiny_calibration,
        noise_floor=floor,
        score_margin=-1e9,
        min_reduction=0.0,
        floor_reduction=0.999,
        max_effects=1,
    )
    result = diagnose(short_drive, candidates=["pad_viscous"], settings=settings)
    (cand,) = result.candidates
    assert cand.reduction is not None and cand.reduction < 0.999
    if floor == 0.0:
        assert cand.explains and result.verdict == "pad_viscous"
    else:
        assert not cand.explains and result.verdict == "none"
        assert "of an error already within the noise floor 1" in cand.note


# -- force timing --------------------------------------------------------------------
def _late_force(rec, delay_s):
    """``rec`` with its force reading ``delay_s`` later (the first sample held)."""
    data = np.stack([rec.read(i) for i in range(len(rec.channels))], axis=1)
    k = rec.channel_index("normal_force")
    shift = int(round(delay_s * rec.sample_rate_hz))
    data[:, k] = np.r_[np.full(shift, data[0, k]), data[:-shift, k]]
    return ArrayRecording(data, rec.sample_rate_hz, rec.channels)


@functools.cache
def _timed(effects: tuple, force_delay_s: float = 0.0, jobs: int = 1):
    rec, truth = _recording(
        list(effects), seed=5, force=True, n_events=4, duration_s=15.0, fs_hz=16000.0
    )
    if force_delay_s:
        rec = _late_force(rec, force_delay_s)
    params = ModelParams(**truth["base_params"])
    lag = get_effect("hydraulic_lag")
    with make_executor(jobs) as executor:
        return force_timing_test(
            rec, "caliper", brake_input(rec), params, lag, map_fn=executor.simulation_map()
        )


def test_force_timing_on_worker_processes_is_the_serial_result():
    """The events of every timing evaluation simulated on two worker processes: the same
    result to the bit as in this process."""
    serial = _timed(("hydraulic_lag:tau_h=0.08",))
    assert _timed(("hydraulic_lag:tau_h=0.08",), jobs=2) == serial


def test_force_timing_finds_a_hidden_hydraulic_lag_and_not_a_missing_one():
    """Driven by the measured force, an 80 ms lag delays onset and end of all four groans:
    the timing test recovers it (80 ms behind the reading) with a score beyond the margin;
    on the same drive without a lag the effect does not pay for its parameter."""
    found, control = _timed(("hydraulic_lag:tau_h=0.08",)), _timed(())
    # the times show the brake's lag behind the reading (the reading is on time here)
    for outcome in (found, control):
        assert set(outcome.params) == {"tau_h", "model", "sensor_lag_s"}
        assert "Timed against the measured force 'normal_force' over 4 events" in outcome.note
    relative_s = found.params["tau_h"] - found.params["sensor_lag_s"]
    assert relative_s == pytest.approx(0.08, rel=0.15), found.note
    assert found.score < -Settings.score_margin < control.score
    assert found.error <= (1 - Settings.min_reduction) * found.baseline_error
    # the lag's vanishing limit (5 ms) times this control at 6.9 ms against the baseline's
    # 3.5 ms, but the candidate nests the baseline: scored as it, paying only for tau_h
    assert control.error == control.baseline_error, control.note
    assert control.score == pytest.approx(math.log(8))  # k ln n: one parameter, 8 times
    assert "scored as the baseline" in control.note


def test_force_timing_keeps_its_start_when_the_descent_ends_worse(monkeypatch):
    """The robust (soft-L1) descent can end at a worse plain RSS than it began, and the
    score compares plain RSS: each fit keeps the better of its start and its end, so the
    candidate nests the baseline's start (round 7's two_effects-03 had ended at 81.0 ms
    against the baseline's 45.6 ms). A descent sabotaged to end in the far corner of the
    box gives the same result as no descent at all."""
    from scipy import optimize

    real = optimize.least_squares

    def ending_at(corner):
        def fake(fun, x0, args=(), **kwargs):
            x = np.ones_like(x0) if corner else np.asarray(x0, float)
            return optimize.OptimizeResult(x=x, fun=fun(x, *args))

        return fake

    outcomes = []
    for corner in (True, False):
        monkeypatch.setattr(optimize, "least_squares", ending_at(corner))
        outcomes.append(_timed.__wrapped__(("hydraulic_lag:tau_h=0.08",)))
    monkeypatch.setattr(optimize, "least_squares", real)
    sabotaged, undescended = outcomes
    assert sabotaged.baseline_error == undescended.baseline_error
    assert sabotaged.error == undescended.error and sabotaged.score == undescended.score
    assert sabotaged.params["sensor_lag_s"] < timing.SENSOR_LAG_MAX_S  # not the corner


def test_a_late_force_reading_is_the_sensor_not_a_hydraulic_lag(monkeypatch):
    """A force reading 25 ms later than the force in the brake (a sensor chain's lag) on a
    drive without any lag: the model driven by it groans late, the opposite of what a
    hydraulic lag does, so the baseline's sensor lag takes it up and the lag does not pay
    for its parameter. Without the sensor lag the same reading leaves the groan times off
    by more than 10 ms RMS. (The fitted lag itself is loose: on 2 events mu_s and the
    sensor lag trade off within the 2 ms RMS residual.)"""
    late = _timed((), force_delay_s=0.025)
    assert late.score > -Settings.score_margin, late.note
    assert late.baseline_error < 0.005, late.note  # the 25 ms are taken up
    assert "the reading" in late.note and "ms late" in late.note
    monkeypatch.setattr(timing, "SENSOR_LAG_MAX_S", 0.0)
    assert _timed.__wrapped__((), force_delay_s=0.025).baseline_error > 0.01


def test_force_timing_off_by_more_than_any_lag_is_no_evidence(tiny_calibration):
    """A force reading 0.6 s late (far beyond the 40 ms a sensor may lag, and the 0.2 s a
    lag is searched over): the baseline's groan times are off by more than any lag, so
    whatever the candidate scores, it is no evidence and names nothing."""
    rec, _ = _recording((), seed=5, force=True, n_events=2, duration_s=8.0, fs_hz=16000.0)
    result = diagnose(_late_force(rec, 0.6), candidates=["hydraulic_lag"])
    (lag,) = result.candidates
    assert lag.tested == "force timing" and lag.score is not None
    assert lag.baseline_error > timing.TIMING_VALID_S
    assert not lag.explains and result.verdict != "hydraulic_lag"
    assert "No evidence either way" in lag.note


# -- the CLI -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def wav(tmp_path_factory):
    path = tmp_path_factory.mktemp("diagnose") / "rec.wav"
    write_synth(
        path, seed=TEST_SEEDS[0], n_events=2, duration_s=8.0, fs_hz=16000.0, variation="nominal"
    )
    return path


def test_cli_json_and_self_contained_html(wav, tmp_path, tiny_calibration):
    html = tmp_path / "report.html"
    result = CliRunner().invoke(
        cli,
        ["diagnose", str(wav), "--candidate", "torque_ripple", "--jobs", "1", "--json"]
        + ["--report", str(html), "--set", "dt=350"],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    # a value the user knows is not calibrated (issue #12 item 2)
    assert report["baseline"]["fixed"] == ["dt"] and "dt" not in report["baseline"]["free"]
    assert report["baseline"]["model"]["params"]["dt"] == 350.0
    assert set(report) >= {"baseline", "candidates", "verdict", "reason", "fitted_error"}
    assert report["baseline"]["error"] > 0 and "mu_k" in report["baseline"]["values"]
    assert report["baseline"]["refit"] is None  # no candidate fitted on features
    assert report["output"] is None and report["next_command"] is None
    (cand,) = report["candidates"]
    assert cand["effect"] == "torque_ripple" and cand["identifiable"] is False
    assert report["verdict"] in ("none", "unexplained")
    assert report["fitted_error"] == report["baseline"]["error"]
    text = html.read_text()
    assert "Verdict:" in text and "data:image/png;base64," in text
    assert "http://" not in text and "https://" not in text  # nothing fetched from outside
    assert json.loads(html.with_suffix(".json").read_text())["verdict"] == report["verdict"]


def test_cli_text_names_the_thresholds(wav, tiny_calibration):
    args = ["diagnose", str(wav), "--candidate", "backlash", "--jobs", "1"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == f"{wav} (caliper)" and lines[1].startswith("baseline: error ")
    assert any(line.startswith("verdict: ") for line in lines)
    s = tiny_calibration
    assert (
        f"thresholds: noise floor {s.noise_floor:g}, score below -{s.score_margin:g} (force "
        f"timing -{s.timing_margin:g}), at least {100 * s.min_reduction:.0f} % of the baseline "
        f"error removed ({100 * s.floor_reduction:.0f} % of a baseline within the floor)"
    ) in lines
    assert lines[-1].startswith("time: ")  # no -o: no next command


@pytest.mark.parametrize(
    "args, message",
    [
        (["--report", "r.txt"], "an HTML report needs a name ending in .html"),
        (["-o", "r.html"], "-o writes the fitted model as TOML"),
        (["--candidate"], "--candidate"),
        (["--jobs", "0"], "--jobs"),
        (["--set", "dt"], "is not NAME=VALUE"),
    ],
)
def test_cli_usage_errors(wav, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli, ["diagnose", str(wav), *args])
    assert result.exit_code == 2 and message in result.output
    assert list(tmp_path.iterdir()) == []


def test_cli_refuses_a_model_with_effects(wav, tmp_path):
    params = tmp_path / "m.toml"
    params.write_text("[effects.stribeck]\nvs = 0.04\n")
    out = tmp_path / "fitted.toml"
    result = CliRunner().invoke(
        cli, ["diagnose", str(wav), "--params", str(params), "-o", str(out)]
    )
    assert result.exit_code == 1 and "without effects" in result.output
    assert not out.exists()


def test_diagnose_o_and_the_next_command_reproduce_the_fitted_error(
    wav, tmp_path, tiny_calibration
):
    """Issue #12 item 5: -o writes the model the verdict stands for; the text output ends
    with the exact compare command, and running it gives the E diagnose printed."""
    from groanmeter.compare import report

    out = tmp_path / "fitted.toml"
    args = ["diagnose", str(wav), "--candidate", "stribeck", "--jobs", "1", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    wrote, command = lines[-2], lines[-1]
    assert wrote.startswith(f"wrote {out} (E = ") and wrote.endswith("); next:")
    printed = wrote.split("(E = ")[1].split(")")[0]
    parts = shlex.split(command)
    assert parts == ["groanmeter", "compare", str(wav), "--params", str(out), "-o", "after.html"]
    spec = ModelSpec.from_toml(out)
    assert spec.forcing.kind == "case_II" and spec.fs_hz == COMPARE_FS_HZ
    assert out.read_text().startswith(f"# groanmeter diagnose {wav}: verdict ")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path)
        mp.setattr(report, "comparison_figures", lambda comparison, measured: {})
        compared = CliRunner().invoke(cli, [*parts[1:], "--json"])
    assert compared.exit_code == 0, compared.output
    payload = json.loads(compared.stdout)
    assert payload["mode"] == "steady" and f"{payload['error']:.4g}" == printed
    assert (tmp_path / "after.html").exists()


def test_diagnose_json_next_command_and_fitted_error_are_exact(wav, tmp_path, tiny_calibration):
    """The same through --json: the compare of the written file gives fitted_error exactly."""
    from groanmeter.compare import entry as comparison
    from groanmeter.io import open_recording

    out = tmp_path / "fitted.toml"
    args = ["diagnose", str(wav), "--candidate", "pad_viscous", "--jobs", "1", "-o", str(out)]
    result = CliRunner().invoke(cli, [*args, "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["output"] == str(out)
    assert shlex.split(payload["next_command"])[:5] == [
        "groanmeter",
        "compare",
        str(wav),
        "--params",
        str(out),
    ]
    spec = ModelSpec.from_toml(out)
    named = payload["verdict"] not in ("none", "unexplained")
    assert [e.name for e in spec.effects] == (["pad_viscous"] if named else [])
    with open_recording(wav) as rec:
        assert comparison.run(rec, spec).error == payload["fitted_error"]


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


def _diagnose_on_two_workers(rec, **kw):
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2) as pool:
        return diagnose(rec, map_fn=lambda fn, items: pool.map(fn, items, chunksize=4), **kw)


@functools.cache
def _diagnosed(index, name):
    """One full diagnosis per hidden effect, shared by the ranking and verdict tests."""
    seed = TEST_SEEDS[2 + index % 6]
    rng = np.random.default_rng(np.random.SeedSequence([20261213, index]))
    effect = random_effect(name, rng)
    rec, _ = _recording([effect], seed=seed)
    return effect, _diagnose_on_two_workers(rec)


@pytest.mark.slow
@pytest.mark.parametrize("index,name", [(_test_index(n), n) for n in FEATURE_EFFECTS])
def test_right_effect_halves_the_error_and_ranks_first(index, name):
    effect, result = _diagnosed(index, name)
    right = next(c for c in result.candidates if c.effect == name)
    assert right.error is not None
    assert right.error <= 0.5 * result.baseline.error, (effect, right.note)
    scored = [c for c in result.candidates if c.score is not None]
    assert min(scored, key=lambda c: c.score).effect == name, (effect, result.reason)


@pytest.mark.slow
@pytest.mark.parametrize("index,name", [(_test_index(n), n) for n in FEATURE_EFFECTS])
def test_hidden_effect_is_the_verdict(index, name):
    effect, result = _diagnosed(index, name)
    assert result.verdict == name, (effect, result.reason)


@pytest.mark.slow
def test_control_recording_without_effect_is_none():
    rec, _ = _recording((), seed=TEST_SEEDS[7])
    result = _diagnose_on_two_workers(rec)
    assert result.verdict == "none", result.reason


@pytest.mark.slow
def test_hydraulic_lag_with_force_channel_is_timed():
    """Measured 2026-12-24 (mu_k bounded, timing margin 7): the baseline puts the groan
    +99 ms (onset) and +211 ms (end) off; tau_h 0.176 s (true 0.141) cuts the RMS timing
    residual from 168.8 to 44.2 ms, score -19.4. With mu_k unbounded and margin 12 it was
    -7.2, not named."""
    rng = np.random.default_rng(np.random.SeedSequence([20261213, 99]))
    effect = random_effect("hydraulic_lag", rng)
    rec, _ = _recording([effect], seed=TEST_SEEDS[3], force=True)
    result = diagnose(rec, candidates=["hydraulic_lag"])
    (lag,) = result.candidates
    assert lag.identifiable and lag.tested == "force timing"
    assert lag.params["tau_h"] == pytest.approx(effect.tau_h, rel=0.35)
    assert lag.explains, lag.note
    assert result.verdict == "hydraulic_lag", result.reason
