"""``compare`` driven by the measured force, event by event (issue #4), and ``--forcing``.

The recording is a short synth test drive (seed 2: 2 steady releases, 8 s,
16 kHz) with a ``normal_force`` channel in N; its variants carry the same
samples as a brake-pressure channel in kPa (400 N/bar), as a force channel in
an unknown unit, or no brake channel at all (the synth draws the force noise
after every other channel, so the caliper is the same in all of them). The
model is the synth's own true base parameters (``truth["base_params"]``),
without or with a steady [forcing] table, or with mu_k 10 % low or 15 % high.
"""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from groanmeter.compare.measured_force import combined_error, compare_measured_force

from groanmeter.cli.main import cli
from groanmeter.compare.features import extract_features, lowpassed_force_n
from groanmeter.compare.fit import FAILED_ERROR, fit_model, fitted_toml
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.model.forcing import CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.synth import random_effect, synthesize

GAIN_N_PER_BAR = 400.0


def _write(path, data, fs_hz, channels):
    write_hdf5_recording(path, data, fs_hz, list(channels))
    return path


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The recording variants (paths), the measured features and the true parameters."""
    root = tmp_path_factory.mktemp("forcing")
    data, channels, truth = synthesize(
        seed=2, n_events=2, duration_s=8.0, fs_hz=16000.0, force_channel=True, variation="nominal"
    )
    fs = truth["sample_rate_hz"]
    i = [c.name for c in channels].index("normal_force")
    pressure = data.copy()
    pressure[:, i] = data[:, i] / (GAIN_N_PER_BAR * 1e-2)  # kPa: 1e-2 bar
    as_pressure = list(channels)
    as_pressure[i] = Channel("line_pressure", "pressure", "kPa")
    furlong = list(channels)
    furlong[i] = Channel("normal_force", "force", "furlong")
    keep = [j for j in range(len(channels)) if j != i]
    params = ModelParams(**truth["base_params"])
    steady = CaseII(params.slip_line_force_n, gamma=500.0, tau_s=0.2)
    toml = {"truth": root / "truth.toml", "truth_steady": root / "truth_steady.toml"}
    toml["truth"].write_text(fitted_toml(params))
    toml["truth_steady"].write_text(fitted_toml(params, [], steady))
    rec = ArrayRecording(data, fs, channels)
    return {
        "force": _write(root / "force.h5", data, fs, channels),
        "pressure": _write(root / "pressure.h5", pressure, fs, as_pressure),
        "furlong": _write(root / "furlong.h5", data, fs, furlong),
        "none": _write(root / "none.h5", data[:, keep], fs, [channels[j] for j in keep]),
        "toml": toml,
        "params": params,
        "features": extract_features(rec),
    }


def _compare(args, out):
    result = CliRunner().invoke(cli, ["compare", *map(str, args), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def force_run(drive, tmp_path_factory):
    """compare force.h5 against the true model, --forcing left to its default."""
    out = tmp_path_factory.mktemp("force_run") / "report.html"
    return _compare([drive["force"], "--params", drive["toml"]["truth_steady"]], out), out


# -- the measured forcing -----------------------------------------------------------
def test_the_true_model_under_the_measured_force_is_close_event_by_event(force_run):
    payload, out = force_run
    assert payload["forcing"] == "measured" and payload["error_basis"] == "events_rms"
    assert payload["brake_input"]["channel"] == "normal_force"
    assert any("[forcing] is not used" in n for n in payload["notes"])
    events = payload["events"]
    assert [e["label"] for e in events] == ["event 1", "event 2"]
    for e in events:
        assert e["error"] < 0.08 and not e["failure"]
        assert e["worst"] and e["failing_part"] in ("slip", "stick", "unknown")
        assert abs(e["simulated_frequency_hz"] / e["measured_frequency_hz"] - 1) < 0.02
        assert 400.0 < e["force_mean_n"] < 900.0  # N below the ~1110 N slip line
    assert payload["per_event"] == {e["label"]: e["error"] for e in events}
    assert payload["error"] == pytest.approx(math.sqrt(np.mean([e["error"] ** 2 for e in events])))
    report = json.loads((out.parent / "report.json").read_text())
    assert report["forcing"] == "measured" and report["error"] == pytest.approx(payload["error"])
    assert report["discrepancy"]["error"] == pytest.approx(payload["pooled_error"])
    assert len(report["simulated"]["events"]) == 2
    text = out.read_text()
    assert "Forcing: measured" in text and "RMS of the per-event errors" in text
    assert "under its own measured force" in text
    names = {p.split("/")[-1] for p in payload["figures"]}
    assert {f"report_event_{k}_{f}.png" for k in (1, 2) for f in ("time", "cycle")} <= names
    assert "report_event_1_model_waterfall.png" in names


def test_a_wrong_mu_k_is_clearly_further_away(drive, force_run):
    p = drive["params"]
    wrong = compare_measured_force(drive["features"], p.replace(mu_k=0.9 * p.mu_k))
    assert wrong.error > 1.8 * force_run[0]["error"]  # 0.100 against 0.045


def test_the_overall_error_is_fits_measured_force_residual(drive, force_run):
    """sqrt(mean E_i^2) = the norm of fit's residual (events concatenated / sqrt(n))."""
    fitted = fit_model(
        drive["features"],
        params=drive["params"],
        free=[],
        use_measured_force=True,
        fs_hz=16000.0,
        refine_widths=(),
    )
    assert fitted.measured_force and fitted.n_evaluations == 1
    assert force_run[0]["error"] == pytest.approx(fitted.error_before, rel=1e-9)


def test_an_event_the_model_does_not_reproduce_counts_the_failed_error(drive):
    """mu_k 15 % high: under event 2's force the model gives no steady stick-slip."""
    p = drive["params"]
    result = compare_measured_force(drive["features"], p.replace(mu_k=1.15 * p.mu_k))
    first, second = result.events
    assert first.discrepancy is not None and second.discrepancy is None
    assert "no steady stick-slip" in second.failure and second.error == FAILED_ERROR
    assert result.failures == {"event 2": second.failure}
    assert result.error == pytest.approx(combined_error([first.error, FAILED_ERROR]))
    # the pooled features leave the failed event out on both sides
    assert result.measured_pooled.frequency_hz == pytest.approx(first.measured.frequency_hz)
    assert result.pooled.error == pytest.approx(first.discrepancy.error)


def test_a_pressure_channel_with_a_gain_gives_the_force_channel_result(drive, force_run, tmp_path):
    args = [drive["pressure"], "--params", drive["toml"]["truth_steady"], "--pressure-gain", 400]
    payload = _compare(args, tmp_path / "p.html")
    assert payload["forcing"] == "measured"
    assert payload["brake_input"]["quantity"] == "pressure"
    assert payload["error"] == pytest.approx(force_run[0]["error"], rel=1e-9)
    for a, b in zip(payload["events"], force_run[0]["events"], strict=True):
        assert a["error"] == pytest.approx(b["error"], rel=1e-9)
        assert a["force_mean_n"] == pytest.approx(b["force_mean_n"], rel=1e-9)


def test_one_event_and_the_text_output(drive, force_run, tmp_path):
    args = ["compare", str(drive["force"]), "--params", str(drive["toml"]["truth"])]
    result = CliRunner().invoke(cli, [*args, "--event", "2", "-o", str(tmp_path / "e.html")])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("forcing: measured (each event under its own force from the")
    (event,) = [line for line in lines if line.startswith("  event ")]
    assert event.startswith("  event 2") and "worst " in event and "failing " in event
    expected = force_run[0]["per_event"]["event 2"]
    assert f"overall error E = {expected:.4g} (RMS of 1 events' E" in result.stdout


# -- --forcing and brake inputs that give no force ----------------------------------
@pytest.mark.parametrize(
    "variant, why",
    [
        ("none", "has no usable brake input;"),
        ("pressure", "no pressure-to-force gain"),
        ("furlong", "has unit 'furlong', not a force unit"),
    ],
)
def test_forcing_measured_without_a_brake_input_is_a_one_line_usage_error(
    drive, tmp_path, variant, why
):
    out = tmp_path / "r.html"
    args = ["compare", str(drive[variant]), "--forcing", "measured", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, result.output
    assert str(drive[variant]) in errors[0] and why in errors[0]
    assert "force channel" in errors[0] and "--pressure-gain" in errors[0]
    assert list(tmp_path.iterdir()) == []


def test_without_a_brake_input_compare_stays_steady(drive, tmp_path):
    """No force channel: the steady forcing, the same numbers as --forcing steady."""
    model = ["--params", drive["toml"]["truth_steady"], "--event", 1]
    without = _compare([drive["none"], *model], tmp_path / "a.html")
    assert without["forcing"] == "steady" and without["brake_input"] is None
    assert any("Forcing from the parameter file" in n for n in without["notes"])
    assert without["error"] == without["pooled_error"]
    steady = _compare([drive["force"], *model, "--forcing", "steady"], tmp_path / "b.html")
    assert steady["forcing"] == "steady"
    assert steady["error"] == pytest.approx(without["error"], rel=1e-12)
    assert steady["per_event"] == pytest.approx(without["per_event"], rel=1e-12)


def test_a_force_channel_in_an_unknown_unit_is_reported_not_an_error(drive, tmp_path):
    payload = _compare(
        [drive["furlong"], "--params", drive["toml"]["truth_steady"]], tmp_path / "r.html"
    )
    assert payload["forcing"] == "steady"
    assert payload["brake_input"]["usable"] is False
    (note,) = [n for n in payload["notes"] if n.startswith("Brake input:")]
    assert "'normal_force' has unit 'furlong'" in note and "steady forcing level" in note
    assert "furlong" in (tmp_path / "r.html").read_text()


def test_fit_with_a_force_channel_in_an_unknown_unit(drive, tmp_path):
    """fit reads such a recording; only --forcing measured is an error (one line)."""
    out = tmp_path / "f.toml"
    args = ["fit", str(drive["furlong"]), "--free", "mu_k", "--forcing", "measured"]
    result = CliRunner().invoke(cli, [*args, "-o", str(out)])
    assert result.exit_code == 1
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "'normal_force' has unit 'furlong'" in errors[0]
    assert not out.exists()


def test_forcing_with_a_simulated_recording_is_a_usage_error(drive, tmp_path):
    out = tmp_path / "r.html"
    args = ["compare", str(drive["force"]), str(drive["force"]), "--forcing", "steady"]
    result = CliRunner().invoke(cli, [*args, "-o", str(out)])
    assert result.exit_code == 2 and "--forcing" in result.output
    assert not out.exists()


# -- the force that drives the model ---------------------------------------------------
def test_the_low_pass_keeps_the_pedal_and_removes_the_sensor_noise():
    fs = 48000.0
    t = np.arange(int(2 * fs)) / fs
    k = 2 * np.arctanh(0.99)
    pedal = 1000.0 - 150.0 * 0.5 * (1 + np.tanh(k * (t - 1.0) / 0.05))  # a 50 ms fall
    noise = 2.0 * np.random.default_rng(0).standard_normal(t.size)
    out = lowpassed_force_n(pedal + noise, fs)
    # the fastest synth fall (50 ms) keeps its shape within 1.3 % of its depth (1.2 N)
    assert np.max(np.abs(lowpassed_force_n(pedal, fs) - pedal)) < 2.0
    assert np.std(out - pedal) < 0.15 * np.std(noise)  # 50 Hz of 24 kHz: ~0.05


def test_sensor_noise_on_the_force_does_not_move_the_true_model_to_another_orbit():
    """Dev recording stribeck 1 (48 kHz, 2 N RMS force noise, force gain divided out):
    fed unfiltered, events 2 and 4 landed on other orbits (E 0.28, 0.83)."""
    effect = random_effect("stribeck", np.random.default_rng(1001))
    data, channels, truth = synthesize(
        effects=[effect], seed=1, force_channel=True, variation="nominal"
    )
    data[:, -1] /= truth["sensors"]["gains"]["normal_force"]
    features = extract_features(ArrayRecording(data, truth["sample_rate_hz"], channels))
    result = compare_measured_force(features, ModelParams(**truth["base_params"]), [effect])
    assert len(result.events) == 4
    assert max(e.error for e in result.events) < 0.06, [e.error for e in result.events]
