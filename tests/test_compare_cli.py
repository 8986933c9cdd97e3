"""``groanmeter compare``: the self-contained report, report.json, PNGs, failures."""

import json
import re

import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare.fit import fitted_toml
from groanmeter.io.simulation import write_simulation
from groanmeter.model.forcing import CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _simulate(path, mu_k, gamma=60.0, fs_hz=24000.0):
    p = ModelParams(dt=200.0, mu_k=mu_k)
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=gamma, tau_s=0.2), duration_s=1.6)
    write_simulation(path, simulate(system, fs_hz=fs_hz))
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


def test_compare_two_recordings_writes_a_self_contained_report(recordings, tmp_path):
    measured, model = recordings
    out = tmp_path / "out" / "report.html"
    result = CliRunner().invoke(
        cli, ["compare", str(measured), str(model), "-o", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["error"] > 0.05
    assert payload["failing_part"] in ("slip", "stick")
    assert payload["where_it_fails"]
    text = out.read_text()
    _assert_self_contained(text)
    assert "Where it fails" in text and "overall error E" in text
    report = json.loads((out.parent / "report.json").read_text())
    assert report["discrepancy"]["error"] == pytest.approx(payload["error"])
    assert set(report) >= {"measured", "simulated", "discrepancy", "per_event", "figures"}
    assert report["measured"]["overall"]["frequency_hz"] == pytest.approx(
        payload["measured_frequency_hz"]
    )
    pngs = sorted(out.parent.glob("report_*.png"))
    assert len(pngs) == len(report["figures"]) >= 4
    for png in pngs:
        assert png.read_bytes()[:8] == PNG_MAGIC
    assert {p.name for p in pngs} == set(report["figures"])


def test_compare_with_itself_is_near_zero(recordings, tmp_path):
    measured, _ = recordings
    out = tmp_path / "self.html"
    result = CliRunner().invoke(
        cli, ["compare", str(measured), str(measured), "-o", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["error"] < 1e-9


def test_bad_channel_leaves_no_report(recordings, tmp_path):
    measured, model = recordings
    out = tmp_path / "report.html"
    result = CliRunner().invoke(
        cli, ["compare", str(measured), str(model), "--channel", "strut", "-o", str(out)]
    )
    assert result.exit_code == 1
    assert "unknown channel 'strut'" in result.output
    assert list(tmp_path.iterdir()) == []


def test_simulated_and_params_together_is_a_usage_error(recordings, tmp_path):
    measured, model = recordings
    params = tmp_path / "m.toml"
    params.write_text(fitted_toml(ModelParams(dt=200.0)))
    result = CliRunner().invoke(
        cli,
        [
            "compare",
            str(measured),
            str(model),
            "--params",
            str(params),
            "-o",
            str(tmp_path / "r.html"),
        ],
    )
    assert result.exit_code == 2
    assert not (tmp_path / "r.html").exists()


def test_compare_against_a_parameter_file_model(recordings, tmp_path):
    """With --forcing steady a parameter file with [forcing] is simulated as it is (no
    forcing-level fit), although the recording has a normal_force channel."""
    measured, _ = recordings
    p = ModelParams(dt=200.0, mu_k=0.40)
    params = tmp_path / "fitted.toml"
    params.write_text(fitted_toml(p, [], CaseII(p.slip_line_force_n, gamma=60.0, tau_s=0.2)))
    out = tmp_path / "model.html"
    result = CliRunner().invoke(
        cli,
        ["compare", str(measured), "--params", str(params), "--forcing", "steady"]
        + ["-o", str(out), "--json"],
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["forcing"] == "steady" and payload["error_basis"] == "pooled"
    assert any("Forcing from the parameter file" in n for n in payload["notes"])
    assert any("not used (--forcing steady)" in n for n in payload["notes"])
    # the true model is closer than a recording with mu_k = 0.44 (what remains: the
    # measured record's steady run still settles, the file's model is simulated settled)
    wrong = CliRunner().invoke(
        cli,
        ["compare", str(measured), str(recordings[1]), "-o", str(tmp_path / "w.html"), "--json"],
    )
    assert payload["error"] < 0.8 * json.loads(wrong.stdout)["error"]
    _assert_self_contained(out.read_text())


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
    out = tmp_path / "synth.html"
    result = CliRunner().invoke(cli, ["compare", str(wav), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["error"] > 0
    assert payload["per_event"]
    _assert_self_contained(out.read_text())
