"""``groanmeter compare``: the self-contained report, its JSON twin, PNGs, failures, usage."""

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare.simulation import steady_spec
from groanmeter.io import Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.io.simulation import write_simulation
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec
from groanmeter.sim import simulate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _simulate(path, mu_k, gamma=60.0, fs_hz=24000.0):
    """1.6 s of a steady release (the whole record groans), with its normal_force."""
    spec = steady_spec(ModelSpec(params=ModelParams(dt=200.0, mu_k=mu_k)), gamma, fs_hz=fs_hz)
    write_simulation(path, simulate(spec.system(), fs_hz=fs_hz))
    return path


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    return _simulate(root / "measured.h5", 0.40), _simulate(root / "model.h5", 0.44)


def _assert_self_contained(text: str) -> None:
    assert "http://" not in text and "https://" not in text
    assert "href=" not in text
    sources = re.findall(r"src=['\"]([^'\"]*)", text)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)


@pytest.fixture
def no_figures(monkeypatch):
    """Reports without figures (drawing them takes seconds; the report test draws them)."""
    from groanmeter.compare import report

    monkeypatch.setattr(report, "comparison_figures", lambda comparison, measured: {})


def _errors(output):
    return [line for line in output.splitlines() if line.startswith("Error:")]


def test_compare_two_recordings_writes_a_self_contained_report(recordings, tmp_path):
    measured, model = recordings
    out = tmp_path / "out" / "report.html"
    result = CliRunner().invoke(
        cli, ["compare", str(measured), str(model), "-o", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    # mu_k 10 % high mostly changes the amplitude, which is not compared (an unknown
    # sensor gain scales it): E 0.033 from the cycle shape and the orders (with the
    # amplitude weighted it was above 0.05); the implied sensor gain shows the rest
    assert payload["error"] > 0.02 and payload["mode"] == "recording"
    assert payload["failing_part"] in ("slip", "stick")
    assert payload["where_it_fails"] and payload["error_covers"] == [None]
    text = out.read_text()
    _assert_self_contained(text)
    assert "Where it fails" in text and "Overall error E" in text and "Every event" in text
    report = json.loads((out.parent / "report.json").read_text())
    assert report["discrepancy"]["error"] == pytest.approx(payload["error"])
    assert report["discrepancy"]["gain_ratio"] > 1.1  # the lower mu_k's larger jumps
    assert set(report) >= {"measured_features", "simulated_features", "discrepancy", "events"}
    assert report["measured_features"]["overall"]["frequency_hz"] == pytest.approx(
        payload["measured_frequency_hz"]
    )
    (event,) = report["events"]
    assert event["kind"] == "record" and event["error"] == pytest.approx(payload["error"])
    pngs = sorted(out.parent.glob("report_*.png"))
    assert len(pngs) == len(report["figures"]) >= 4
    for png in pngs:
        assert png.read_bytes()[:8] == PNG_MAGIC
    assert {p.name for p in pngs} == set(report["figures"])
    assert sorted(payload["figures"]) == sorted(str(p) for p in pngs)


def test_compare_with_itself_is_near_zero(recordings, tmp_path, no_figures):
    measured, _ = recordings
    out = tmp_path / "self.html"
    result = CliRunner().invoke(
        cli, ["compare", str(measured), str(measured), "-o", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["error"] < 1e-9


def test_the_text_output_lists_every_event_and_what_e_covers(recordings, tmp_path, no_figures):
    measured, model = recordings
    out = tmp_path / "r.html"
    result = CliRunner().invoke(cli, ["compare", str(measured), str(model), "-o", str(out)])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    # the notes first: the measured recording's normal_force is not used
    assert lines[0].startswith("Brake input: normal force from the force channel 'normal_force'")
    assert "not used here (recording mode)" in lines[0]
    assert lines[1].startswith("overall error E = ")
    assert "(pooled steady features of the whole record against the model's" in lines[1]
    assert lines[2].startswith("  record ") and "E = " in lines[2]
    assert "where it fails (pooled events):" in lines and lines[-1] == f"wrote {out}"


def test_bad_channel_leaves_no_report(recordings, tmp_path):
    measured, model = recordings
    out = tmp_path / "report.html"
    result = CliRunner().invoke(
        cli, ["compare", str(measured), str(model), "--channel", "strut", "-o", str(out)]
    )
    assert result.exit_code == 1
    (error,) = _errors(result.output)
    assert "unknown channel 'strut'" in error
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "extra, hint",
    [
        (["--params", "PARAMS"], "SIMULATED"),
        (["--set", "mu_k=0.4"], "SIMULATED"),
        (["--forcing", "steady"], "--forcing"),
    ],
)
def test_simulated_with_a_model_or_a_forcing_is_a_usage_error(recordings, tmp_path, extra, hint):
    measured, model = recordings
    params = tmp_path / "m.toml"
    params.write_text(ModelSpec().to_toml())
    extra = [str(params) if a == "PARAMS" else a for a in extra]
    out = tmp_path / "r.html"
    result = CliRunner().invoke(cli, ["compare", str(measured), str(model), *extra, "-o", str(out)])
    assert result.exit_code == 2 and hint in result.output
    assert not out.exists()


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "Missing option '-o'"),
        (["--forcing", "sometimes", "-o", "r.html"], "--forcing"),
        (["--set", "mu_k", "-o", "r.html"], "is not NAME=VALUE"),
        (["--set", "mu_k=low", "-o", "r.html"], "is not a number"),
        (["--event", "one", "-o", "r.html"], "--event"),
        (["-o", "r.png"], "'r.png': an HTML report needs a name ending in .html"),
    ],
)
def test_usage_errors(recordings, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli, ["compare", str(recordings[0]), *args])
    assert result.exit_code == 2 and message in result.output
    assert list(tmp_path.iterdir()) == []


def test_a_report_that_would_overwrite_the_input_is_refused(recordings, tmp_path):
    """``-o rec.html`` writes rec.json: refused when that is a WAV input's sidecar (issue 13);
    an HDF5 input has no sidecar, so the same name beside it is fine."""
    from groanmeter.io import open_recording
    from groanmeter.io.soundfile_reader import write_soundfile

    measured, model = recordings
    wav = tmp_path / "rec.wav"
    with open_recording(measured) as rec:
        write_soundfile(wav, rec.read_channels(), rec.sample_rate_hz, list(rec.channels), "FLOAT")
    sidecar = wav.with_suffix(".json").read_bytes()
    result = CliRunner().invoke(
        cli, ["compare", str(wav), str(model), "-o", str(tmp_path / "rec.html")]
    )
    assert result.exit_code == 1 and "sidecar" in _errors(result.output)[0]
    assert wav.with_suffix(".json").read_bytes() == sidecar and not (tmp_path / "rec.html").exists()
    beside = measured.with_suffix(".html")
    ok = CliRunner().invoke(cli, ["compare", str(measured), str(model), "-o", str(beside)])
    assert ok.exit_code == 0, ok.output


def test_a_bad_parameter_file_is_one_line_naming_it(recordings, tmp_path):
    params = tmp_path / "m.toml"
    params.write_text("[model]\nmu_k = 0.4\n[effects.no_such]\nx = 1.0\n")
    out = tmp_path / "r.html"
    result = CliRunner().invoke(
        cli, ["compare", str(recordings[0]), "--params", str(params), "-o", str(out)]
    )
    assert result.exit_code == 1
    (error,) = _errors(result.output)
    assert error.startswith(f"Error: {params}: unknown effect 'no_such'")
    assert not out.exists()


def test_compare_against_a_parameter_file_model(recordings, tmp_path, no_figures):
    """With --forcing steady a parameter file with [forcing] is simulated as it is (no
    forcing-level fit), although the recording has a normal_force channel; the true model
    is within the noise floor, a file with kb 15 % low is not."""
    from groanmeter.compare import entry as comparison
    from groanmeter.io import open_recording

    measured, _ = recordings
    truth = ModelSpec(params=ModelParams(dt=200.0, mu_k=0.40))
    spec = steady_spec(truth, 60.0, fs_hz=16000.0)
    params = tmp_path / "fitted.toml"
    params.write_text(spec.to_toml())
    out = tmp_path / "model.html"
    result = CliRunner().invoke(
        cli,
        ["compare", str(measured), "--params", str(params), "--forcing", "steady"]
        + ["-o", str(out), "--json"],
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["mode"] == "steady" and payload["error_basis"] == "pooled"
    assert payload["model"]["forcing"] == spec.forcing.to_table()
    assert any(n.startswith("Forcing from the model: ") for n in payload["notes"])
    assert any("not used here (steady mode)" in n for n in payload["notes"])
    assert not any("fitted first" in n for n in payload["notes"])
    # E 0.036: the measured record groans from its release on, the model is compared
    # settled (a mu_k 10 % off scores about the same: the amplitude is not compared)
    assert payload["error"] < 0.05
    wrong = steady_spec(truth.with_values({"kb": 0.85 * truth.params.kb}), 60.0, fs_hz=16000.0)
    with open_recording(measured) as rec:
        assert comparison.run(rec, spec, mode="steady").error == payload["error"]
        assert comparison.run(rec, wrong, mode="steady").error > 3 * payload["error"]


def test_a_record_without_groan_is_a_one_line_error(tmp_path):
    """Issue #13: engine idle (25 Hz firing and its orders) and noise, no stick-slip:
    compare says there is no groan instead of comparing spurious cycles."""
    fs = 16000.0
    t = np.arange(int(6.0 * fs)) / fs
    rng = np.random.default_rng(3)
    idle = sum(a * np.sin(2 * np.pi * 25.0 * k * t + k) for k, a in ((1, 0.2), (2, 0.1), (4, 0.05)))
    caliper = idle + 0.02 * rng.standard_normal(t.size)
    path = tmp_path / "idle.h5"
    write_hdf5_recording(path, caliper[:, None], fs, [Channel("caliper", "acceleration", "g")])
    out = tmp_path / "report.html"
    result = CliRunner().invoke(cli, ["compare", str(path), "-o", str(out)])
    assert result.exit_code == 1
    (error,) = _errors(result.output)
    assert str(path) in error and "no groan on channel 'caliper'" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["idle.h5"]


@pytest.mark.slow
def test_compare_fits_the_forcing_level_first(recordings, tmp_path):
    measured, _ = recordings
    out = tmp_path / "model.html"
    args = ["compare", str(measured), "--forcing", "steady", "-o", str(out), "--json"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert any("Forcing level fitted first" in n for n in payload["notes"])
    assert payload["error"] < 0.1


@pytest.mark.slow
def test_compare_on_a_synth_recording(tmp_path):
    """A measured-like recording (groanmeter synth) against the baseline model."""
    from groanmeter.synth import write_synth

    wav = tmp_path / "synth.wav"
    write_synth(wav, seed=2, n_events=2, duration_s=5.0, variation="nominal")
    out = tmp_path / "report.html"  # synth.html would write over the sidecar synth.json
    result = CliRunner().invoke(cli, ["compare", str(wav), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["error"] > 0
    assert payload["events"] and any(e["compared"] for e in payload["events"])
    _assert_self_contained(out.read_text())
