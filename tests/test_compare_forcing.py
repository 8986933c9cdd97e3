"""``compare`` driven by the measured force, event by event (issue #4), and ``--forcing``.

The recording is a short synth test drive (seed 5: 2 steady releases, 8 s, 16 kHz,
both compared: event 2 sits 3 % off event 1's orbit, so it is not pooled, but in the
measured mode every event counts) with a ``normal_force`` channel in N; its variants
carry the same samples as a brake-pressure channel in kPa (400 N/bar), as a force
channel in an unknown unit, or no brake channel at all (the synth draws the force noise
after every other channel, so the caliper is the same in all of them). The model is
the synth's own true base parameters (``truth["base_params"]``), without or with a
steady [forcing] table, or with mu_k 10 % low or 20 % high.
"""

import html
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare import entry as comparison
from groanmeter.compare.features import extract_features, lowpassed_force_n
from groanmeter.compare.fit import fit
from groanmeter.compare.simulation import COMPARE_FS_HZ, FAILED_ERROR, steady_spec
from groanmeter.io import ArrayRecording, Channel, open_recording
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec
from groanmeter.synth import random_effect, synthesize

GAIN_N_PER_BAR = 400.0


def _write(path, data, fs_hz, channels):
    write_hdf5_recording(path, data, fs_hz, list(channels))
    return path


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The recording variants (paths and in memory), the true model and its files."""
    root = tmp_path_factory.mktemp("forcing")
    data, channels, truth = synthesize(
        seed=5, n_events=2, duration_s=8.0, fs_hz=16000.0, force_channel=True, variation="nominal"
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
    spec = ModelSpec(params=ModelParams(**truth["base_params"]), fs_hz=COMPARE_FS_HZ)
    steady = steady_spec(spec, 500.0, fs_hz=COMPARE_FS_HZ)
    toml = {"truth": root / "truth.toml", "truth_steady": root / "truth_steady.toml"}
    toml["truth"].write_text(spec.to_toml())
    toml["truth_steady"].write_text(steady.to_toml())
    return {
        "force": _write(root / "force.h5", data, fs, channels),
        "pressure": _write(root / "pressure.h5", pressure, fs, as_pressure),
        "furlong": _write(root / "furlong.h5", data, fs, furlong),
        "none": _write(root / "none.h5", data[:, keep], fs, [channels[j] for j in keep]),
        "recording": ArrayRecording(data, fs, channels),
        "pressure_recording": ArrayRecording(pressure, fs, as_pressure),
        "toml": toml,
        "spec": spec,
        "steady": steady,
    }


@pytest.fixture
def no_figures(monkeypatch):
    """Reports without figures (drawing them takes seconds; force_run draws them)."""
    from groanmeter.compare import report

    monkeypatch.setattr(report, "comparison_figures", lambda comparison, measured: {})


def _compare(args, out):
    result = CliRunner().invoke(cli, ["compare", *map(str, args), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _errors(output):
    return [line for line in output.splitlines() if line.startswith("Error:")]


@pytest.fixture(scope="module")
def force_run(drive, tmp_path_factory):
    """compare force.h5 against the true model (no [forcing]), the mode left to its default."""
    out = tmp_path_factory.mktemp("force_run") / "report.html"
    return _compare([drive["force"], "--params", drive["toml"]["truth"]], out), out


# -- the measured forcing -----------------------------------------------------------
def test_the_true_model_under_the_measured_force_is_close_event_by_event(force_run):
    payload, out = force_run
    assert payload["mode"] == "measured" and payload["error_basis"] == "events_rms"
    assert payload["brake_input"]["channel"] == "normal_force"
    assert any("simulated under its own normal force" in n for n in payload["notes"])
    events = payload["events"]
    assert [e["label"] for e in events] == ["event 1", "event 2"]
    for e in events:
        assert e["compared"] and e["in_overall"] and e["error"] < 0.05
        assert e["worst"] and e["failing_part"] in ("slip", "stick", "unknown")
        assert abs(e["simulated_frequency_hz"] / e["measured_frequency_hz"] - 1) < 0.02
    # every event counts in the measured mode, also the one off the pooled orbit
    assert "on another orbit" in events[1]["reason"] and payload["error_covers"] == [1, 2]
    assert payload["error"] == pytest.approx(math.sqrt(np.mean([e["error"] ** 2 for e in events])))
    assert payload["error_text"] == (
        "RMS of the events' errors, each under its own measured force (events 1, 2)"
    )
    report = json.loads((out.parent / "report.json").read_text())
    assert report["mode"] == "measured" and report["error"] == pytest.approx(payload["error"])
    assert report["discrepancy"]["error"] == pytest.approx(payload["pooled_error"])
    assert len(report["simulated_features"]["events"]) == 2
    text = html.unescape(out.read_text())
    assert "Mode: measured" in text and "RMS of the events' errors" in text
    assert "under its own normal force" in text and "each event's measured force" in text
    names = {p.split("/")[-1] for p in payload["figures"]}
    assert {f"report_event_{k}_{f}.png" for k in (1, 2) for f in ("time", "cycle")} <= names


def test_a_wrong_mu_k_is_clearly_further_away(drive, force_run):
    """mu_k 10 % low: E 0.092 against the truth's 0.019 (the amplitude, which mu_k moves
    most, is not compared: with it weighted the ratio was 0.100 / 0.045)."""
    spec = drive["spec"]
    wrong = comparison.run(drive["recording"], spec.with_values({"mu_k": 0.9 * spec.params.mu_k}))
    assert wrong.mode == "measured"
    assert wrong.error > 3 * force_run[0]["error"]


def test_the_overall_error_is_fits_measured_force_residual(drive, force_run):
    """sqrt(mean E_i^2) = the norm of fit's residual (events concatenated / sqrt(n)), and
    the fitted spec compares to the same E."""
    features = extract_features(drive["recording"])
    fitted = fit(features, drive["spec"], free=[], mode="measured", budget=1, refine=())
    assert fitted.mode == "measured" and fitted.n_evaluations == 1
    assert fitted.error_before == fitted.error == force_run[0]["error"]
    assert fitted.spec.forcing is None and fitted.spec.duration_s is None
    assert comparison.run(drive["recording"], fitted.spec).error == fitted.error


def test_an_event_the_model_does_not_reproduce_counts_the_failed_error(drive):
    """A viscous pad term (15 N m s/rad) damps event 1's groan out under its own force
    (event 2, at another force, still groans)."""
    spec = drive["spec"]
    result = comparison.run(drive["recording"], spec.with_values({"pad_viscous.c_v": 15.0}))
    first, second = result.events
    assert first.compared and first.discrepancy is None and first.error == FAILED_ERROR
    assert first.reason.startswith("the model gives no steady stick-slip under this event's force")
    assert second.discrepancy is not None  # groans, on another orbit than measured
    assert result.error == pytest.approx(math.sqrt((FAILED_ERROR**2 + second.error**2) / 2))
    assert any("it counts E = 3" in n for n in result.notes)
    # the pooled features leave the failed event out on both sides
    assert result.pooled.error == pytest.approx(second.discrepancy.error)


def test_a_pressure_channel_with_a_gain_gives_the_force_channel_result(drive, force_run):
    result = comparison.run(
        drive["pressure_recording"], drive["spec"], pressure_gain_n_per_bar=GAIN_N_PER_BAR
    )
    assert result.mode == "measured" and result.measured.brake.quantity == "pressure"
    assert result.error == pytest.approx(force_run[0]["error"], rel=1e-9)
    for a, b in zip(result.events, force_run[0]["events"], strict=True):
        assert a.error == pytest.approx(b["error"], rel=1e-9)


def test_one_event_and_the_text_output(drive, force_run, tmp_path, no_figures):
    args = ["compare", str(drive["force"]), "--params", str(drive["toml"]["truth"])]
    result = CliRunner().invoke(cli, [*args, "--event", "2", "-o", str(tmp_path / "e.html")])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("Each of the 1 steady event(s) is simulated under its own")
    (event,) = [line for line in lines if line.startswith("  event ")]
    assert event.startswith("  event 2") and "E = " in event and "worst " in event
    expected = force_run[0]["events"][1]["error"]
    assert f"overall error E = {expected:.4g} (RMS of the events' errors, each under its " in (
        result.stdout
    )
    assert "measured force (events 2)" in result.stdout


# -- --forcing and brake inputs that give no force ----------------------------------
@pytest.mark.parametrize(
    "variant, why",
    [
        ("none", "no usable brake input;"),
        ("pressure", "no pressure-to-force gain"),
        ("furlong", "has unit 'furlong', not a force unit"),
    ],
)
def test_forcing_measured_without_a_brake_input_is_a_one_line_error(drive, tmp_path, variant, why):
    out = tmp_path / "r.html"
    args = ["compare", str(drive[variant]), "--forcing", "measured", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1
    (error,) = _errors(result.output)
    assert str(drive[variant]) in error and why in error
    assert "force channel" in error and "pressure-to-force gain" in error
    assert list(tmp_path.iterdir()) == []


def test_without_a_brake_input_compare_stays_steady(drive, tmp_path, no_figures):
    """No force channel: the steady forcing, the same numbers as --forcing steady."""
    model = ["--params", drive["toml"]["truth_steady"], "--event", 1]
    without = _compare([drive["none"], *model], tmp_path / "a.html")
    assert without["mode"] == "steady" and without["brake_input"] is None
    assert any(n.startswith("Forcing from the model:") for n in without["notes"])
    assert without["error"] == without["pooled_error"]
    steady = _compare([drive["force"], *model, "--forcing", "steady"], tmp_path / "b.html")
    assert steady["mode"] == "steady"
    assert any("not used here (steady mode)" in n for n in steady["notes"])
    assert steady["error"] == pytest.approx(without["error"], rel=1e-12)
    for a, b in zip(steady["events"], without["events"], strict=True):
        assert a["error"] == pytest.approx(b["error"], rel=1e-12)


def test_a_force_channel_in_an_unknown_unit_is_reported_not_an_error(drive, tmp_path, no_figures):
    payload = _compare(
        [drive["furlong"], "--params", drive["toml"]["truth_steady"]], tmp_path / "r.html"
    )
    assert payload["mode"] == "steady"
    assert payload["brake_input"]["usable"] is False
    (note,) = [n for n in payload["notes"] if n.startswith("Brake input:")]
    assert "'normal_force' has unit 'furlong'" in note and "driven by a steady level" in note
    assert "furlong" in (tmp_path / "r.html").read_text()


def test_fit_with_a_force_channel_in_an_unknown_unit(drive, tmp_path, monkeypatch):
    """fit reads such a recording; only --forcing measured is an error (one line)."""
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "f.toml"
    args = ["fit", str(drive["furlong"]), "--free", "mu_k", "--forcing", "measured"]
    result = CliRunner().invoke(cli, [*args, "-o", str(out)])
    assert result.exit_code == 1
    (error,) = _errors(result.output)
    assert "'normal_force' has unit 'furlong'" in error and "no usable brake input" in error
    assert not out.exists() and list(tmp_path.iterdir()) == []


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
    fed unfiltered, events 2 and 4 landed on other orbits (E 0.28, 0.83). Simulated at
    the recording's 48 kHz (at 16 kHz the fast solver resolves the Stribeck drop less
    well: event 4 gives 0.09)."""
    effect = random_effect("stribeck", np.random.default_rng(1001))
    data, channels, truth = synthesize(
        effects=[effect], seed=1, force_channel=True, variation="nominal"
    )
    data[:, -1] /= truth["sensors"]["gains"]["normal_force"]
    rec = ArrayRecording(data, truth["sample_rate_hz"], channels)
    spec = ModelSpec(params=ModelParams(**truth["base_params"]), effects=(effect,), fs_hz=48000.0)
    result = comparison.run(rec, spec)
    assert result.mode == "measured" and len(result.events) == 4
    assert max(e.error for e in result.events) < 0.06, [e.error for e in result.events]


def test_the_fit_cli_drives_each_event_by_default(drive, tmp_path, monkeypatch):
    """fit --forcing auto on a recording with a force channel fits in the measured mode
    (no level, no bank) and writes a model without [forcing]. Without the refinement
    stages (100 simulations of both events, which test_fit covers)."""
    from groanmeter.compare import fit as fit_module

    monkeypatch.setitem(fit_module.fit.__kwdefaults__, "refine", ())
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "f.toml"
    args = ["fit", str(drive["force"]), "--params", str(drive["toml"]["truth"]), "--free", "mu_k"]
    result = CliRunner().invoke(cli, [*args, "--max-evaluations", "2", "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["mode"] == "measured" and payload["free"] == ["mu_k"]
    assert payload["n_evaluations"] == 2
    assert not (tmp_path / "cache").exists()  # the measured mode needs no bank
    spec = ModelSpec.from_toml(out)
    assert spec.forcing is None and spec.params.mu_k == payload["values"]["mu_k"]
    with open_recording(drive["force"]) as rec:
        assert comparison.run(rec, spec).error == payload["error"]
