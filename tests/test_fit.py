"""Calibration (compare.fit): recovery, refinement, start points, failed simulations, hints,
onset-aligned releases, the fit CLI, and the round trip fit -o -> simulate/compare --params.

The "measurement" is the paper's model (dt 200, mu_k 0.40) at 48 kHz under a steady
release 60 N below the slip line (and 100 N, the level a fit assumes when the level is
not free); the fits simulate at 16 kHz (COMPARE_FS_HZ), so the truth itself scores
E = 0.003 (60 N) and 0.009 (100 N), the floor of these tests.

mu_k and the level trade off. Since the amplitude is no longer compared (an unknown
sensor gain scales it), a lower mu_k at a deeper release gives nearly the same steady
orbit: (mu_k, level) = (0.32, 80 N) and (0.47, 40 N) score E < 0.01 against the
(0.40, 60 N) truth. So the fit recovers mu_k when the level is known and the level when
mu_k is known; freeing both, it reaches the error floor somewhere on that valley.
"""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare import bank
from groanmeter.compare import simulation as simulation_module
from groanmeter.compare.discrepancy import compare_features
from groanmeter.compare.features import extract_features
from groanmeter.compare.fit import (
    DEFAULT_LEVEL_N,
    LEVEL_LINE_POINTS,
    REFINE_EVALUATIONS,
    REFINE_WIDTHS,
    Objective,
    fit,
    level_line_n,
)
from groanmeter.compare.simulation import (
    COMPARE_FS_HZ,
    FAILED_ERROR,
    compare_run,
    onset_window,
    run_release,
    run_spec,
    steady_spec,
)
from groanmeter.compare.space import (
    CALIBRATION_RANGES,
    LEVEL,
    LEVEL_BOUNDS_N,
    MU_K_RATIO_RANGE,
    ParameterSpace,
)
from groanmeter.compare.starts import hint_starts
from groanmeter.effects.caliper_mode import START_INERTIA_RATIOS, CaliperMode
from groanmeter.effects.registry import available_effects, get_effect
from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.io import ArrayRecording, open_recording
from groanmeter.io.simulation import write_simulation
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec
from groanmeter.sim import simulate

TRUTH = ModelSpec(params=ModelParams(dt=200.0, mu_k=0.40))
TRUE_LEVEL_N = 60.0
#: The fits' start: mu_k 10 % high, on the compare commands' sample rate.
START = ModelSpec(params=ModelParams(dt=200.0, mu_k=0.44), fs_hz=COMPARE_FS_HZ)
#: Above what the truth at 16 kHz scores against its own 48 kHz measurement (the floor of
#: these fits): 0.003 released 60 N below the slip line, 0.009 at 100 N.
FLOOR = 0.015


@pytest.fixture(scope="module")
def measured():
    return run_release(TRUTH, TRUE_LEVEL_N, fs_hz=48000.0).features


@pytest.fixture(scope="module")
def measured_at_start_level():
    """The truth released to the level a fit uses when the level is not free."""
    return run_release(TRUTH, DEFAULT_LEVEL_N, fs_hz=48000.0).features


@pytest.fixture(scope="module")
def fits(measured):
    """A 12-simulation global search over mu_k, kb and the level: alone (coarse) and
    followed by the refinement stages (refined, with its progress calls)."""
    kw = dict(free=["mu_k", "kb", LEVEL], budget=12)
    calls = []
    coarse = fit(measured, START, refine=(), **kw)
    refined = fit(measured, START, progress=lambda *c: calls.append(c), **kw)
    return coarse, refined, calls


# -- recovery ---------------------------------------------------------------------------
def test_the_fit_reaches_the_error_floor(fits):
    _, result, calls = fits
    assert result.error_before > 0.1  # mu_k 0.44 at 100 N: another orbit
    assert result.error < FLOOR
    assert result.mode == "steady" and result.free == ["mu_k", "kb", LEVEL] and result.n_free == 3
    assert result.n_evaluations <= 12 + len(REFINE_WIDTHS) * REFINE_EVALUATIONS
    assert len(result.history) == result.n_evaluations
    assert all(b <= a for a, b in zip(result.history, result.history[1:], strict=False))
    assert result.history[-1] == result.error and result.history[0] == result.error_before
    # one progress call per simulation, against a cap that counts the refinement
    assert [c[0] for c in calls] == list(range(1, result.n_evaluations + 1))
    assert {c[1] for c in calls} == {12 + len(REFINE_WIDTHS) * REFINE_EVALUATIONS}
    assert [c[2] for c in calls] == result.history
    # the fitted spec is what was simulated: the steady release at the fitted level
    spec = result.spec
    assert spec.forcing.kind == "case_II" and spec.fs_hz == COMPARE_FS_HZ
    assert spec.forcing.values["gamma"] == result.values[LEVEL] == result.level_n
    assert spec.params.mu_k == result.values["mu_k"] and spec.params.kb == result.values["kb"]
    assert result.comparison.error == result.error and result.comparison.covers == [None]


def test_refinement_resolves_what_the_coarse_search_leaves(fits):
    """The 12-simulation search ends 10x above the floor (E 0.031, the level line's
    nearest level); the refinement stages around it reach the floor."""
    coarse, refined, _ = fits
    assert coarse.n_evaluations <= 12 < refined.n_evaluations
    assert refined.error_before == coarse.error_before
    assert refined.error < 0.4 * coarse.error


def test_mu_k_is_recovered_when_the_level_is_known(measured_at_start_level):
    result = fit(measured_at_start_level, START, free=["mu_k"], budget=16, refine=())
    assert result.error < FLOOR < 0.1 < result.error_before
    # E is flat from mu_k 0.391 (0.0093) to the true 0.400 (0.0093) and jumps to 0.033 at
    # 0.405 (measured): the fit lands anywhere in that valley, 2.5 % wide
    assert result.values["mu_k"] == pytest.approx(0.40, rel=0.025)
    assert result.spec.forcing.values["gamma"] == DEFAULT_LEVEL_N


def test_the_level_is_recovered_when_mu_k_is_known(measured):
    known = ModelSpec(params=TRUTH.params, fs_hz=COMPARE_FS_HZ)
    result = fit(measured, known, free=[LEVEL], budget=20, refine=())
    assert result.error < FLOOR < result.error_before
    assert result.level_n == pytest.approx(TRUE_LEVEL_N, rel=0.05)


def test_mu_k_and_the_level_trade_off_without_the_amplitude(measured):
    """Why the fits above hold one of the two (module docstring)."""
    space = ParameterSpace.create(START, ["mu_k", LEVEL])
    objective = Objective(measured, START, space, "steady")
    error = lambda mu_k, level: objective.evaluation({"mu_k": mu_k, LEVEL: level}).error  # noqa: E731
    assert error(0.40, 60.0) < FLOOR
    assert error(0.32, 80.0) < 2 * FLOOR and error(0.47, 40.0) < 2 * FLOOR
    assert error(0.32, 60.0) > 0.04 and error(0.47, 60.0) > 0.04


def test_the_fitted_model_file_reproduces_the_fit(fits, measured, tmp_path):
    """The file fit -o writes is the fitted spec, and simulating it gives the fit's E."""
    _, result, _ = fits
    path = tmp_path / "fitted.toml"
    path.write_text(result.spec.to_toml(comment="test"))
    spec = ModelSpec.from_toml(path)
    assert spec == result.spec
    again = compare_run(measured, run_spec(spec, aligned_window=onset_window(measured)))
    assert again.error == result.error and again.window == result.evaluation.window


# -- the parameter space -----------------------------------------------------------------
def test_parameter_space_bounds():
    effect = get_effect(sorted(available_effects())[0])()
    spec = ModelSpec(effects=(effect,))
    key = next(iter(effect.parameters))
    space = ParameterSpace.create(spec, ["mu_k", "kb", "cd", LEVEL, key])
    by_name = {p.name: p for p in space.parameters}
    assert space.names == ["mu_k", "kb", "cd", LEVEL, f"{effect.name}.{key}"]
    ratio = (by_name["mu_k"].lo / spec.params.mu_s, by_name["mu_k"].hi / spec.params.mu_s)
    assert ratio == pytest.approx(MU_K_RATIO_RANGE)  # mu_s held: mu_k a fraction of it
    assert by_name["mu_k"].hi < spec.params.mu_s  # mu_k stays below mu_s
    other = spec.with_values({"mu_s": 0.7})  # a known mu_s (--set) moves the range with it
    mu_k = ParameterSpace.create(other, ["mu_k"]).parameters[0]
    assert (mu_k.lo, mu_k.hi) == pytest.approx(
        (0.7 * MU_K_RATIO_RANGE[0], 0.7 * MU_K_RATIO_RANGE[1])
    )
    both = {p.name: p for p in ParameterSpace.create(spec, ["mu_k", "mu_s"]).parameters}
    assert (both["mu_k"].lo, both["mu_k"].hi) == CALIBRATION_RANGES["mu_k"]  # mu_s free too
    assert (by_name["kb"].lo, by_name["kb"].hi) == CALIBRATION_RANGES["kb"]
    assert (by_name["cd"].lo, by_name["cd"].hi) == CALIBRATION_RANGES["cd"]
    assert (by_name[LEVEL].lo, by_name[LEVEL].hi) == LEVEL_BOUNDS_N and by_name[LEVEL].log_scale
    assert by_name[LEVEL].start == 100.0 and not by_name["kb"].log_scale
    param = effect.parameters[key]
    fp = by_name[f"{effect.name}.{key}"]
    assert (fp.lo, fp.hi) == (param.lo, param.hi)
    for p in space.parameters:
        assert p.from_unit(p.to_unit(p.start)) == pytest.approx(p.start)
        assert (p.from_unit(-1.0), p.from_unit(2.0)) == (p.lo, p.hi)  # clipped to the box
    other = ParameterSpace.create(ModelSpec(), ["Jd"])  # no calibration range: start / 2 .. x 2
    assert (other.parameters[0].lo, other.parameters[0].hi) == pytest.approx((9.54 / 2, 9.54 * 2))
    with pytest.raises(ModelError, match="unknown free parameter 'nonsense'"):
        ParameterSpace.create(spec, ["nonsense"])
    with pytest.raises(ModelError, match="free parameters repeat"):
        ParameterSpace.create(spec, ["mu_k", "mu_k"])


def test_the_level_line_spans_the_level_bounds():
    levels = level_line_n()
    assert len(levels) == LEVEL_LINE_POINTS and levels == sorted(levels)
    assert LEVEL_BOUNDS_N[0] < levels[0] < levels[-1] < LEVEL_BOUNDS_N[1]
    ratios = np.diff(np.log(levels))
    np.testing.assert_allclose(ratios, ratios[0])  # log-spaced: the level is log-scaled


# -- start points and failed simulations ----------------------------------------------------
def test_start_points_are_scanned_first(measured_at_start_level):
    """A given start point is the second simulation (after the start), clipped to its box."""
    errors = []
    fit(
        measured_at_start_level,
        START,
        free=["mu_k"],
        starts=[{"mu_k": 0.40}],
        budget=3,
        refine=(),
        progress=lambda n, total, best: errors.append(best),
    )
    assert errors[1] < FLOOR < 0.1 < errors[0]  # the truth, found at once
    with pytest.raises(ModelError, match="not free"):
        fit(measured_at_start_level, START, free=["mu_k"], starts=[{"kb": 1.0}], budget=2)


@pytest.fixture(scope="module")
def drive_with_force():
    """A synth drive with a normal_force channel whose two events have residuals of
    different lengths (event 1 lacks some orders)."""
    from groanmeter.synth import synthesize

    data, channels, truth = synthesize(
        seed=9, force_channel=True, n_events=2, duration_s=8.0, fs_hz=16000.0, variation="nominal"
    )
    features = extract_features(ArrayRecording(data, truth["sample_rate_hz"], channels))
    spec = ModelSpec(params=ModelParams(**truth["base_params"]), fs_hz=COMPARE_FS_HZ)
    return features, spec


def test_a_failed_event_simulation_scores_a_residual_of_the_right_length(
    drive_with_force, monkeypatch
):
    """Measured-force fit: a parameter set without stick-slip in one event scores the
    failure residual, sized like the events' concatenated residuals, so least squares
    keeps going instead of failing on mismatched shapes."""
    features, spec = drive_with_force
    assert features.has_force and len(features.events) == 2
    sizes = [compare_features(ev, ev).n_observations for ev in features.events]
    space = ParameterSpace.create(spec, ["mu_k"])
    objective = Objective(features, spec, space, "measured")
    assert objective.n_residual == sum(sizes)
    real = simulation_module.run_event
    calls = []

    def failing(pattern):
        def run_event(*args, **kwargs):
            calls.append(1)
            if pattern(len(calls)):
                raise GroanmeterError("no steady stick-slip (test)")
            return real(*args, **kwargs)

        return run_event

    u = space.start_unit
    for pattern, n_failed in ((lambda n: False, 0), (lambda n: n % 2 == 0, 1), (lambda n: True, 2)):
        monkeypatch.setattr(simulation_module, "run_event", failing(pattern))
        calls.clear()
        residual, evaluation = objective(u)
        assert residual.size == objective.n_residual
        if n_failed == 2:
            assert evaluation is None
            assert np.sqrt(np.sum(residual**2)) == pytest.approx(FAILED_ERROR)
        else:
            failed = [r for r in evaluation.events if r.discrepancy is None]
            assert len(failed) == n_failed and evaluation.residual is residual
    monkeypatch.setattr(simulation_module, "run_event", failing(lambda n: n % 3 == 0))
    calls.clear()
    result = fit(features, spec, free=["mu_k"], mode="measured", budget=8, refine=())
    assert result.n_evaluations == 8 and len(calls) >= 8
    assert np.isfinite(result.error) and result.error < FAILED_ERROR
    with pytest.raises(ModelError, match="not free when a measured force"):
        fit(features, spec, free=["mu_k", LEVEL], mode="measured", budget=2)


def test_hint_starts_find_a_caliper_mode_the_scan_misses():
    """caliper_mode's own start points (the upper slipping mode at the plain model's
    residual peak, at each level given) find the simulated caliper mode: from them the
    same budget ends at E 0.04 with the upper mode within 2 % of the truth, while the
    Sobol scan alone stops at 0.58 (measured)."""
    p = ModelParams(dt=200.0)
    truth = CaliperMode(Jc=0.03, kc=35000.0, cc=1.5)
    # 300 N below the slip line: an 82 Hz orbit (at 150-210 N this mode's orbits give
    # the features fewer than 3 steady cycles)
    measured = run_release(ModelSpec(params=p, effects=(truth,)), 300.0, fs_hz=48000.0).features
    spec = ModelSpec(params=p, effects=(CaliperMode(),), fs_hz=COMPARE_FS_HZ)
    free = [LEVEL, "caliper_mode.Jc", "caliper_mode.kc", "caliper_mode.cc"]
    hints = hint_starts(measured, spec, [CaliperMode], free, levels_n=[300.0])
    assert len(hints) == len(START_INERTIA_RATIOS) and {h[LEVEL] for h in hints} == {300.0}
    upper = [
        CaliperMode(**{k.split(".")[1]: v for k, v in h.items() if "." in k}).slip_frequencies_hz(
            p
        )[1]
        for h in hints
    ]
    np.testing.assert_allclose(upper, upper[0], rtol=1e-9)  # all at the residual's peak
    true_upper = truth.slip_frequencies_hz(p)[1]
    assert upper[0] == pytest.approx(true_upper, rel=0.05)
    kw = dict(free=free, budget=16, refine=(), level_line=False)
    plain = fit(measured, spec, **kw)
    hinted = fit(measured, spec, starts=hints, **kw)
    assert hinted.n_evaluations == plain.n_evaluations == 16
    assert hinted.error < 0.1 < 0.3 < plain.error

    def upper_of(result):
        own = {k.split(".")[1]: v for k, v in result.values.items() if "." in k}
        return CaliperMode(**own).slip_frequencies_hz(p)[1]

    assert upper_of(hinted) == pytest.approx(true_upper, rel=0.02)
    assert abs(upper_of(hinted) - true_upper) < abs(upper_of(plain) - true_upper)
    # effects without hints give none
    assert hint_starts(measured, spec, [get_effect("stribeck")], free, levels_n=[300.0]) == []


# -- onset-aligned windows -------------------------------------------------------------
@pytest.mark.parametrize("level", [100.0, 200.0])
def test_a_short_release_is_matched_at_its_time_after_the_onset(level):
    """A "measured" event that ends 0.45 s after its first slip (between quiet
    stretches) is still in its release transient: the same model under the same
    forcing matches it at the same time after its onset (E 0.056 and 0.041), not
    settled (0.23, 0.62)."""
    fs = 16000.0
    base = ModelSpec(params=ModelParams(dt=200.0))
    spec = steady_spec(base, level, fs_hz=fs)
    result = simulate(spec.system(), fs_hz=fs)
    first_slip = float(result.transition_times("slip")[0])
    rec = result.to_recording()
    groan = rec.read_channels()[: int((first_slip + 0.45) * fs)]
    quiet = np.zeros((int(0.5 * fs), groan.shape[1]))
    data = np.vstack([quiet, groan, quiet])
    data += 1e-3 * np.random.default_rng(0).standard_normal(data.shape)
    measured = extract_features(ArrayRecording(data, fs, rec.channels), channel="caliper")
    (event,) = measured.events
    assert event.onset_s == pytest.approx(0.5 + first_slip, abs=0.01)
    lead_s, length_s = onset_window(measured)
    assert lead_s == pytest.approx(event.start_s - event.onset_s)
    assert length_s == pytest.approx(event.end_s - event.start_s)
    run = run_release(base, level, aligned_window=(lead_s, length_s), fs_hz=fs)
    settled = compare_features(measured, run.features).error
    chosen = compare_run(measured, run)
    assert chosen.window == "aligned" and chosen.simulated is run.aligned
    assert chosen.error < 0.06 < 0.15 < settled


# -- the fit CLI and the round trip -----------------------------------------------------------
@pytest.fixture(scope="module")
def measured_h5(tmp_path_factory):
    """The truth at 48 kHz, released 60 N below the slip line (with its normal_force)."""
    spec = steady_spec(ModelSpec(params=TRUTH.params), TRUE_LEVEL_N, fs_hz=48000.0)
    path = tmp_path_factory.mktemp("fit") / "measured.h5"
    write_simulation(path, simulate(spec.system(), fs_hz=48000.0))
    return path


@pytest.fixture(scope="module")
def fit_cli(measured_h5, tmp_path_factory):
    """``fit --forcing steady --free mu_k,forcing_level --max-evaluations 6 -o f.toml
    --json`` with a 16-entry calibration bank in a tmp cache."""
    root = tmp_path_factory.mktemp("fit_cli")
    out = root / "fitted.toml"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GROANMETER_CACHE", str(root / "cache"))
        mp.setattr(bank, "BASELINE_SIZE", 16)
        result = CliRunner().invoke(
            cli,
            ["fit", str(measured_h5), "--forcing", "steady", "--free", "mu_k,forcing_level"]
            + ["--max-evaluations", "6", "-o", str(out), "--json"],
        )
        assert result.exit_code == 0, result.output
        banks = list((root / "cache").glob("bank-baseline-*.npz"))
    return json.loads(result.stdout), out, banks


def test_fit_cli_json_schema(fit_cli):
    payload, out, banks = fit_cli
    assert len(banks) == 1  # the calibration bank, built once into the cache
    assert {"mode", "error_before", "error", "free", "values", "model", "history"} <= set(payload)
    assert payload["mode"] == "steady" and payload["free"] == ["mu_k", LEVEL]
    assert payload["error"] <= payload["error_before"] and payload["error"] < 0.05
    # the global search's 6 simulations, then the refinement stages
    assert 6 < len(payload["history"]) <= 6 + len(REFINE_WIDTHS) * REFINE_EVALUATIONS
    assert payload["n_evaluations"] == len(payload["history"])
    assert set(payload["model"]["params"]) == set(ModelParams.names())
    assert payload["model"]["effects"] == []
    (event,) = payload["events"]
    assert event["kind"] == "record" and event["in_overall"]  # groans throughout
    spec = ModelSpec.from_toml(out)
    assert spec.params.mu_k == payload["values"]["mu_k"]
    assert spec.forcing.values["gamma"] == payload["values"][LEVEL]
    assert out.read_text().startswith(f"# groanmeter fit {out.parent.parent}")


def test_fit_cli_in_one_process_is_the_same_fit(fit_cli, measured_h5, tmp_path, monkeypatch):
    """The fixture ran with the default two worker processes; --jobs 1 runs every
    simulation in this process and must give the same search, number for number."""
    payload, _, banks = fit_cli
    monkeypatch.setenv("GROANMETER_CACHE", str(banks[0].parent))
    monkeypatch.setattr(bank, "BASELINE_SIZE", 16)
    args = ["fit", str(measured_h5), "--forcing", "steady", "--free", "mu_k,forcing_level"]
    args += ["--max-evaluations", "6", "--jobs", "1", "-o", str(tmp_path / "f.toml"), "--json"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    serial = json.loads(result.stdout)
    assert serial["history"] == payload["history"] and serial["values"] == payload["values"]
    assert serial["error"] == payload["error"]


def test_fit_o_runs_exactly_the_fitted_model_in_simulate_and_compare(
    fit_cli, measured_h5, tmp_path
):
    """Issue #11's round trip: the file fit -o writes is the fitted model (forcing, duration
    and sample rate included); simulate --params runs exactly it, and compare --params
    gives exactly the E fit reported (the same comparison on the same simulation)."""
    payload, out, _ = fit_cli
    spec = ModelSpec.from_toml(out)
    assert json.loads(json.dumps(spec.describe())) == payload["model"]
    assert spec.forcing.kind == "case_II" and spec.fs_hz == COMPARE_FS_HZ
    sim_h5 = tmp_path / "sim.h5"
    result = CliRunner().invoke(cli, ["simulate", "--params", str(out), "-o", str(sim_h5)])
    assert result.exit_code == 0, result.output
    direct = simulate(spec.system(), fs_hz=spec.fs_hz, solver=spec.solver).to_recording()
    with open_recording(sim_h5) as rec:
        assert rec.sample_rate_hz == spec.fs_hz
        assert [c.name for c in rec.channels] == [c.name for c in direct.channels]
        np.testing.assert_array_equal(rec.read_channels(), direct.read_channels())
    report = tmp_path / "after.html"
    args = ["compare", str(measured_h5), "--params", str(out), "-o", str(report), "--json"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    compared = json.loads(result.stdout)
    assert compared["mode"] == "steady" and compared["error"] == payload["error"]
    assert compared["model"] == payload["model"]


def test_fit_cli_bad_free_name_fails_without_output(measured_h5, tmp_path, monkeypatch):
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "fitted.toml"
    result = CliRunner().invoke(
        cli, ["fit", str(measured_h5), "--free", "mu_k,bogus", "-o", str(out)]
    )
    assert result.exit_code == 1
    (error,) = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert "bogus" in error
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args, message",
    [
        (["--free", " , "], "names no parameter"),
        (["--max-evaluations", "0"], "--max-evaluations"),
        (["--forcing", "sometimes"], "--forcing"),
    ],
)
def test_fit_cli_usage_errors(measured_h5, tmp_path, args, message):
    out = tmp_path / "fitted.toml"
    result = CliRunner().invoke(cli, ["fit", str(measured_h5), *args, "-o", str(out)])
    assert result.exit_code == 2 and message in result.output
    assert not out.exists()


@pytest.mark.slow
def test_fit_with_the_measured_force(measured_h5):
    """Driven by its own normal_force channel, the true model fits closely and mu_k is
    recovered (the force fixes the level)."""
    with open_recording(measured_h5) as rec:
        features = extract_features(rec)
    assert features.has_force
    result = fit(features, START, free=["mu_k"], mode="measured", budget=16)
    assert result.mode == "measured" and result.spec.forcing is None and result.level_n is None
    assert result.error < 0.05
    assert result.values["mu_k"] == pytest.approx(0.40, rel=0.03)
    assert math.isfinite(result.discrepancy.error)
