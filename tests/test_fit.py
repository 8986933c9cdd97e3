"""Calibration (compare.fit): recovery of mu_k, parameter files, the fit CLI."""

import json
import time

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare.discrepancy import compare_features
from groanmeter.compare.features import extract_features
from groanmeter.compare.fit import (
    FORCING_LEVEL_BOUNDS,
    REFINE_EVALUATIONS,
    REFINE_WIDTHS,
    compare_simulated,
    fit_forcing,
    fit_model,
    fitted_toml,
    free_parameters,
    load_fitted,
    onset_window,
    simulate_features,
)
from groanmeter.effects.registry import available_effects, get_effect
from groanmeter.errors import ModelError
from groanmeter.io import ArrayRecording
from groanmeter.io.simulation import write_simulation
from groanmeter.model.forcing import CaseII
from groanmeter.model.parameters import ModelParams, load_params_toml
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate

TRUTH = ModelParams(dt=200.0, mu_k=0.40)
TRUE_LEVEL_N = 60.0


@pytest.fixture(scope="module")
def measured():
    """The 'measurement': the model at 48 kHz with mu_k = 0.40, settled 60 N below the slip line."""
    return simulate_features(TRUTH, forcing_level=TRUE_LEVEL_N, fs_hz=48000.0)


def test_fit_recovers_mu_k_and_reduces_the_error(measured):
    start = ModelParams(dt=200.0, mu_k=0.44)
    calls = []
    t0 = time.perf_counter()
    result = fit_model(
        measured,
        params=start,
        free=["mu_k", "forcing_level"],
        forcing_level=100.0,
        max_evaluations=40,
        progress=lambda done, total, best: calls.append((done, total, best)),
    )
    wall = time.perf_counter() - t0
    assert result.error_before > 0.1
    assert result.error_after <= result.error_before / 5
    assert result.params.mu_k == pytest.approx(0.40, rel=0.03)
    assert result.forcing_level == pytest.approx(TRUE_LEVEL_N, rel=0.25)
    refinement = len(REFINE_WIDTHS) * REFINE_EVALUATIONS
    assert result.n_evaluations <= 40 + refinement
    assert len(result.history) == result.n_evaluations
    assert all(b <= a for a, b in zip(result.history, result.history[1:], strict=False))
    assert calls[-1][0] == result.n_evaluations and calls[-1][2] == result.history[-1]
    assert result.n_free == 2 and result.free == ["mu_k", "forcing_level"]
    assert isinstance(result.forcing, CaseII) and result.forcing.gamma == result.forcing_level
    print(
        f"fit: {result.n_evaluations} simulations in {wall:.2f} s, "
        f"error {result.error_before:.3f} -> {result.error_after:.4f}"
    )


def test_refinement_resolves_what_the_coarse_search_leaves(measured):
    """A 12-simulation global search ends at its start (mu_k 0.44, error 0.055); the
    refinement stages around it reach the truth's error floor and mu_k 0.40 within 5 %."""
    start = ModelParams(dt=200.0, mu_k=0.44)
    kw = dict(params=start, free=["mu_k", "kb", "forcing_level"], max_evaluations=12)
    coarse = fit_model(measured, refine_widths=(), **kw)
    refined = fit_model(measured, **kw)
    assert coarse.n_evaluations <= 12 < refined.n_evaluations
    assert refined.error_before == coarse.error_before
    assert refined.error_after < 0.4 * coarse.error_after
    assert abs(refined.params.mu_k - 0.40) < abs(coarse.params.mu_k - 0.40)
    assert refined.params.mu_k == pytest.approx(0.40, rel=0.05)


def test_free_parameter_bounds():
    params = ModelParams(dt=200.0)
    effect = get_effect(sorted(available_effects())[0])()
    key = next(iter(effect.parameters))
    space = free_parameters(params, [effect], ["mu_k", "kb", "forcing_level", key])
    by_name = {fp.name: fp for fp in space}
    assert by_name["mu_k"].hi < params.mu_s
    assert (by_name["forcing_level"].lo, by_name["forcing_level"].hi) == FORCING_LEVEL_BOUNDS
    spec = effect.parameters[key]
    fp = by_name[f"{effect.name}.{key}"]
    assert (fp.lo, fp.hi) == (spec.lo, spec.hi)
    for fp in space:
        assert fp.from_unit(fp.to_unit(fp.start)) == pytest.approx(fp.start)
    with pytest.raises(ModelError, match="unknown free parameter 'nonsense'"):
        free_parameters(params, [], ["nonsense"])


def test_fitted_toml_round_trip(tmp_path):
    effects = [cls() for cls in list(available_effects().values())[:2]]
    params = ModelParams(dt=200.0, mu_k=0.37, kb=61000.0)
    forcing = CaseII(params.slip_line_force_n, gamma=123.0, tau_s=0.2)
    path = tmp_path / "fitted.toml"
    path.write_text(fitted_toml(params, effects, forcing, comment="a test"))
    loaded_params, loaded_effects, loaded_forcing = load_fitted(path)
    assert loaded_params == params
    assert [e.describe() for e in loaded_effects] == [e.describe() for e in effects]
    assert loaded_forcing == forcing
    # the model loader of `simulate --params` reads the same file
    plain, rest = load_params_toml(path)
    assert plain == params and set(rest) == {"effects", "forcing"}


def test_load_fitted_rejects_an_unknown_effect(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[model]\nmu_k = 0.4\n\n[effects.no_such_effect]\nx = 1.0\n")
    with pytest.raises(ModelError, match="unknown effect"):
        load_fitted(path)


@pytest.fixture(scope="module")
def measured_h5(tmp_path_factory):
    p = ModelParams(dt=200.0, mu_k=0.40)
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=60.0, tau_s=0.2), duration_s=1.6)
    path = tmp_path_factory.mktemp("fit") / "measured.h5"
    write_simulation(path, simulate(system, fs_hz=48000.0))
    return path


def test_fit_cli_json_schema(measured_h5, tmp_path):
    out = tmp_path / "fitted.toml"
    result = CliRunner().invoke(
        cli,
        [
            "fit",
            str(measured_h5),
            "--forcing",
            "steady",
            "--free",
            "mu_k,forcing_level",
            "--max-evaluations",
            "6",
            "-o",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert {"error_before", "error_after", "params", "effects", "history"} <= set(payload)
    assert payload["error_after"] <= payload["error_before"]
    # the global search's 6 simulations, then the refinement stages
    assert 6 < len(payload["history"]) <= 6 + len(REFINE_WIDTHS) * REFINE_EVALUATIONS
    assert set(payload["params"]) == set(ModelParams.names())
    assert payload["effects"] == {}
    params, effects, forcing = load_fitted(out)
    assert params.mu_k == pytest.approx(payload["params"]["mu_k"])
    assert forcing.gamma == pytest.approx(payload["forcing_level"])


def test_fit_cli_bad_free_name_fails_without_output(measured_h5, tmp_path):
    out = tmp_path / "fitted.toml"
    result = CliRunner().invoke(
        cli, ["fit", str(measured_h5), "--free", "mu_k,bogus", "-o", str(out)]
    )
    assert result.exit_code == 1
    assert "bogus" in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_fit_with_the_measured_force(measured_h5):
    """Driven event by event by its own normal_force channel, the true model fits closely."""
    from groanmeter.compare.features import extract_features
    from groanmeter.io import open_recording

    with open_recording(measured_h5) as rec:
        features = extract_features(rec)
    assert features.has_force
    result = fit_model(
        features, params=ModelParams(dt=200.0, mu_k=0.42), free=["mu_k"], max_evaluations=16
    )
    assert result.measured_force and result.forcing is None
    assert result.error_after < 0.05
    assert result.params.mu_k == pytest.approx(0.40, rel=0.03)
    assert np.isfinite(result.discrepancy.error)


def test_a_failed_event_simulation_scores_a_residual_of_the_right_length(monkeypatch):
    """Measured-force fit: a parameter set without stick-slip in one event scores the
    failure residual, sized like the events' concatenated residuals (they differ per
    event), so least squares keeps going instead of failing on mismatched shapes."""
    import groanmeter.compare.fit as fit_module
    from groanmeter.compare.discrepancy import compare_features
    from groanmeter.compare.features import extract_features
    from groanmeter.errors import GroanmeterError
    from groanmeter.io import ArrayRecording
    from groanmeter.synth import synthesize

    data, channels, truth = synthesize(
        seed=6, force_channel=True, n_events=2, duration_s=8.0, fs_hz=16000.0, variation="nominal"
    )
    features = extract_features(ArrayRecording(data, truth["sample_rate_hz"], channels))
    assert features.has_force
    sizes = [compare_features(ev, ev).n_observations for ev in features.events]
    assert len(set(sizes)) > 1  # one event lacks some orders: residuals of other lengths
    real = fit_module.simulate_event_features
    calls = []

    def every_third_fails(*args, **kwargs):
        calls.append(1)
        if len(calls) % 3 == 0:
            raise GroanmeterError("no steady stick-slip (test)")
        return real(*args, **kwargs)

    monkeypatch.setattr(fit_module, "simulate_event_features", every_third_fails)
    result = fit_model(
        features,
        params=ModelParams(**truth["base_params"]),
        free=["mu_k"],
        max_evaluations=8,
        refine_widths=(),
    )
    assert result.n_evaluations == 8 and len(calls) >= 8
    assert np.isfinite(result.error_after) and result.error_after < fit_module.FAILED_ERROR


def test_start_points_are_scanned_first(measured):
    """A given start point is the second simulation (after the start), clipped to its box."""
    errors = []
    fit_model(
        measured,
        params=ModelParams(dt=200.0, mu_k=0.44),
        free=["mu_k"],
        forcing_level=TRUE_LEVEL_N,
        starts=[{"mu_k": 0.40}],
        max_evaluations=3,
        refine_widths=(),
        use_measured_force=False,
        progress=lambda n, total, best: errors.append(best),
    )
    assert errors[1] < 0.02 < errors[0]  # the truth, found at once
    with pytest.raises(ModelError, match="not free"):
        fit_model(measured, free=["mu_k"], starts=[{"kb": 1.0}], max_evaluations=2)


def test_guided_pass_finds_a_caliper_mode_the_scan_misses():
    """fit(guided=True) also fits from the effect's own start points (the upper slipping
    mode at the plain model's residual peak): on this simulated caliper mode the scan
    alone stops at 0.27 with the upper mode 13 Hz off, the guided pass gets closer."""
    from groanmeter.effects.caliper_mode import CaliperMode

    p = ModelParams(dt=200.0)
    truth = CaliperMode(Jc=0.03, kc=35000.0, cc=1.5)
    measured = simulate_features(p, [truth], forcing_level=210.0, fs_hz=48000.0)
    free = ["forcing_level", "caliper_mode.Jc", "caliper_mode.kc", "caliper_mode.cc"]
    calls = []
    fits = {
        guided: fit_model(
            measured,
            params=p,
            effects=[CaliperMode()],
            free=free,
            max_evaluations=60,
            use_measured_force=False,
            guided=guided,
            progress=(lambda *c: calls.append(c)) if guided else None,
        )
        for guided in (False, True)
    }
    assert fits[True].n_evaluations > fits[False].n_evaluations  # the pass ran
    # progress counts the pass too: one call per simulation, never beyond the raised cap
    assert [c[0] for c in calls] == list(range(1, fits[True].n_evaluations + 1))
    assert all(done <= cap for done, cap, _ in calls) and calls[-1][1] > calls[0][1]
    assert fits[True].error_after < fits[False].error_after - 0.05
    upper_hz = truth.slip_frequencies_hz(p)[1]
    off = {g: abs(f.effects[0].slip_frequencies_hz(p)[1] - upper_hz) for g, f in fits.items()}
    assert off[True] < off[False]


# -- onset-aligned windows -------------------------------------------------------------
@pytest.mark.parametrize("level", [100.0, 200.0])
def test_a_short_release_is_matched_at_its_time_after_the_onset(level):
    """A "measured" event that ends 0.45 s after its first slip (between quiet
    stretches) is still in its release transient: the same model under the same
    forcing matches it at the same time after its onset, not settled."""
    p = ModelParams().replace(dt=200.0)
    fs = 16000.0
    result = simulate(ModelSystem(p, fit_forcing(p, level), [], duration_s=1.6), fs_hz=fs)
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
    simulated = simulate_features(p, forcing_level=level, aligned_window=(lead_s, length_s))
    settled = compare_features(measured, simulated).error
    chosen, features = compare_simulated(measured, simulated)
    assert features is not simulated and chosen.error < 0.06 < 0.15 < settled
