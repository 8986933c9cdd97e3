"""Synthetic measured-like recordings: determinism, format, truth, sensor paths."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.errors import ModelError
from groanmeter.io import open_recording
from groanmeter.synth import ReleaseForcing, synthesize, truth_path, write_synth

FS = 8000.0  # low rate keeps these tests quick; the sensor paths stay below Nyquist


def _short(**kw):
    return synthesize(seed=kw.pop("seed", 3), n_events=2, duration_s=6.0, fs_hz=FS, **kw)


def test_same_seed_same_recording_other_seed_differs():
    a, channels, truth = _short()
    b, _, _ = _short()
    c, _, _ = _short(seed=4)
    assert np.array_equal(a, b)
    assert a.shape == c.shape and not np.allclose(a, c)
    assert [ch.name for ch in channels] == ["strut", "caliper", "wheel_arch", "driver_ear"]
    assert truth["seed"] == 3 and len(truth["events"]) == 2


def test_events_groan_where_the_truth_says_and_idle_between():
    data, channels, truth = _short()
    caliper = data[:, [c.name for c in channels].index("caliper")]
    for event in truth["events"]:
        assert event["n_slips"] > 3  # a real stick-slip event, not a creak
        on, off = event["groan_onset_s"], event["groan_end_s"]
        assert event["start_s"] < on < off < event["end_s"]
        inside = caliper[int(on * FS) : int(off * FS)]
        assert np.ptp(inside) > 1.0  # groan: g-level impulses (Table 1: 3.8 g)
    first = truth["events"][0]["start_s"]
    quiet = caliper[: int(first * FS)]
    assert 0.03 < np.ptp(quiet) < 0.4  # engine idle + noise only (Table 1: 0.127 g)


def test_parameters_are_perturbed_a_few_percent_and_recorded():
    _, _, truth = _short()
    for name in ("mu_k", "kb"):
        ratio = truth["base_params"][name] / truth["nominal_params"][name]
        assert ratio != 1.0 and abs(ratio - 1) < 0.2


def test_force_channel_is_the_command_before_a_hydraulic_lag():
    data, channels, truth = _short(effects=["hydraulic_lag:tau_h=0.08"], force_channel=True)
    names = [c.name for c in channels]
    assert names[-1] == "normal_force" and channels[-1].unit == "N"
    assert truth["effects"] == [{"effect": "hydraulic_lag", "params": {"tau_h": 0.08}}]
    force = data[:, -1]
    event = truth["events"][0]
    slip_line = event["forcing"]["release"]["slip_line"]
    # the measured force crosses below the slip line before the lagged groan starts
    i0 = int(event["start_s"] * FS)
    below = i0 + np.argmax(force[i0:] < slip_line)
    assert below / FS < event["groan_onset_s"]


def test_release_forcing_falls_holds_and_reapplies():
    f = ReleaseForcing(
        slip_line=1000.0,
        gamma=200.0,
        applied_n=1200.0,
        fall_s=0.3,
        rise_s=0.1,
        fall_at_s=0.2,
        rise_at_s=1.5,
    )
    assert f(0.0) == pytest.approx(1200.0, abs=15)
    assert f(0.9) == pytest.approx(800.0, abs=1e-6)
    assert f(f.end_s) == pytest.approx(1200.0, abs=5)
    with pytest.raises(ModelError):
        ReleaseForcing(1000.0, 200.0, 1200.0, 0.3, 0.1, 1.0, 0.5)


def test_write_pcm24_with_scale_reads_back(tmp_path):
    path = tmp_path / "rec.wav"
    truth = write_synth(path, subtype="PCM_24", seed=5, n_events=2, duration_s=6.0, fs_hz=FS)
    side = json.loads((tmp_path / "rec.json").read_text())
    assert side["sample_rate"] == FS and all(c["scale"] != 1.0 for c in side["channels"])
    assert json.loads(truth_path(path).read_text()) == json.loads(json.dumps(truth))
    data, _, _ = synthesize(seed=5, n_events=2, duration_s=6.0, fs_hz=FS)
    with open_recording(path) as rec:
        back = rec.read_channels()
    full = np.max(np.abs(data), axis=0)
    assert np.max(np.abs(back - data), axis=0) == pytest.approx(0.0, abs=1e-5 * full.max())


def test_too_short_record_is_an_error():
    with pytest.raises(ModelError, match="too short"):
        synthesize(n_events=4, duration_s=4.0, fs_hz=FS)


def test_cli_synth_writes_three_files_and_reports(tmp_path):
    out = tmp_path / "r.wav"
    result = CliRunner().invoke(
        cli,
        [
            "synth",
            "--effect",
            "caliper_mode:Jc=0.05",
            "--seed",
            "2",
            "--events",
            "2",
            "--duration",
            "6",
            "--fs",
            str(FS),
            "--force-channel",
            "--json",
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["output"] == str(out) and len(report["events"]) == 2
    assert out.exists() and (tmp_path / "r.json").exists() and (tmp_path / "r.truth.json").exists()
    truth = json.loads((tmp_path / "r.truth.json").read_text())
    assert truth["effects"][0]["effect"] == "caliper_mode"
    with open_recording(out) as rec:
        assert rec.channel_names[-1] == "normal_force"


def test_cli_synth_bad_effect_is_one_line_error(tmp_path):
    result = CliRunner().invoke(
        cli, ["synth", "--effect", "no_such_effect", "-o", str(tmp_path / "x.wav")]
    )
    assert result.exit_code != 0
    assert "no_such_effect" in result.output
    assert not (tmp_path / "x.wav").exists()
