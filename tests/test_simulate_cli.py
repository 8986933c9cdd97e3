"""``groanmeter simulate``: summary, outputs readable by the analysis side, clean failures."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.errors import ModelError
from groanmeter.io import open_recording


def invoke(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_default_is_the_papers_case1_sample():
    result = invoke("simulate", "--json")
    assert result.exit_code == 0, result.output
    s = json.loads(result.output)
    assert s["n_transitions"] == 144
    assert s["first_slip_s"] == pytest.approx(0.05293, abs=1e-4)
    assert s["first_stick_s"] == pytest.approx(0.06042, abs=1e-4)
    assert s["stick_slip_frequency_hz"] == pytest.approx(36.76, abs=0.1)
    assert s["steady_sticking_s"] == pytest.approx(0.01966, abs=1e-4)
    assert s["motion_type"] == "stuck"  # the event has ended by 2.5 s
    assert s["solver"] == "fast" and s["wall_time_s"] > 0 and s["outputs"] == []


def test_table_output_names_the_numbers():
    result = invoke("simulate", "--case", "II", "--gamma", "300", "--duration", "1.5")
    assert result.exit_code == 0, result.output
    assert "stick-slip frequency" in result.output and "Hz" in result.output
    line = next(x for x in result.output.splitlines() if x.startswith("motion type"))
    assert line.split()[-1] == "stick-slip"


def test_outputs_hdf5_wav_plot(tmp_path):
    h5, wav, png = tmp_path / "sim.h5", tmp_path / "sim.wav", tmp_path / "sim.png"
    result = invoke(
        "simulate",
        "--duration",
        "0.4",
        "--fs",
        "25600",
        "-o",
        str(h5),
        "--wav",
        str(wav),
        "--plot",
        str(png),
        "--json",
    )
    assert result.exit_code == 0, result.output
    s = json.loads(result.output)
    assert s["outputs"] == [str(h5), str(wav), str(png)]
    with open_recording(h5) as rec:
        assert rec.sample_rate_hz == pytest.approx(25600)
        assert {"caliper", "rotor"} <= set(rec.channel_names)
        caliper = rec.read("caliper")
        assert np.max(np.abs(caliper)) == pytest.approx(s["peak_caliper_g"], rel=1e-9)
    with open_recording(wav) as rec:
        assert rec.channel("caliper").unit == "g"
        assert np.allclose(rec.read("caliper"), caliper, atol=1e-6)
    assert png.stat().st_size > 10000
    import h5py

    with h5py.File(h5) as fh:
        assert fh["transitions"].shape[0] == s["n_transitions"]
        assert json.loads(fh.attrs["model"])["params"]["dt"] == 600.0


def test_case2_defaults_dt200_and_parameter_flags():
    def run(*extra):
        args = ["simulate", "--case", "II", "--duration", "0.3", "--json", *extra]
        return json.loads(invoke(*args).output)

    out, flag, sets = run(), run("--mu-k", "0.45"), run("--set", "mu_k=0.45")
    assert out["model"]["params"]["dt"] == 200.0
    assert out["model"]["forcing"] == {
        "kind": "case_II",
        "gamma": 200.0,
        "tau_s": 0.4,
        "offset_n": 10.0,
    }
    assert out["model"]["slip_line_force_n"] == pytest.approx(1066.67, abs=0.01)
    assert flag["model"]["params"]["mu_k"] == 0.45 == sets["model"]["params"]["mu_k"]
    assert flag["first_stick_s"] != out["first_stick_s"]
    assert flag["first_stick_s"] == sets["first_stick_s"]
    assert run("--dt", "600")["model"]["params"]["dt"] == 600.0


def test_params_file_and_effects(tmp_path):
    toml = tmp_path / "model.toml"
    toml.write_text("[model]\nmu_k = 0.45\n\n[effects.pad_viscous]\nc_v = 10.0\n")
    a = json.loads(invoke("simulate", "--params", str(toml), "--json").output)
    b = json.loads(
        invoke("simulate", "--mu-k", "0.45", "--effect", "pad_viscous:c_v=10", "--json").output
    )
    assert a["n_transitions"] == b["n_transitions"]
    assert a["first_stick_s"] == pytest.approx(b["first_stick_s"], abs=1e-12)


def test_force_from_recording_channel_reproduces_the_run(tmp_path):
    h5 = tmp_path / "a.h5"
    first = json.loads(invoke("simulate", "--duration", "0.3", "-o", str(h5), "--json").output)
    again = json.loads(invoke("simulate", "--force-from", f"{h5}:normal_force", "--json").output)
    # the tabulated force is the sampled Case I history: same transitions to ~1e-7 s
    assert again["n_transitions"] == first["n_transitions"]
    assert again["first_stick_s"] == pytest.approx(first["first_stick_s"], abs=1e-6)
    csv = tmp_path / "f.csv"
    csv.write_text("# time_s, force_n\n0, 900\n0.2, 900\n")
    c = json.loads(invoke("simulate", "--force-from", str(csv), "--json").output)
    assert c["first_slip_s"] == pytest.approx(0.0, abs=1e-9)  # 900 N < slip line 1066.7 N


def test_a_force_file_with_a_line_of_column_names_reads_the_same(tmp_path):
    """A logger's CSV starts with its column names; it was 'unreadable force history'."""
    from groanmeter.model.forcing import Tabulated

    plain, named = tmp_path / "plain.csv", tmp_path / "named.csv"
    plain.write_text("0, 900\n0.1, 1200\n0.2, 800\n")
    named.write_text("# logged 2026-12-22\ntime_s,force_n\n0, 900\n0.1, 1200\n0.2, 800\n")
    a, b = Tabulated.from_text(plain), Tabulated.from_text(named)
    np.testing.assert_array_equal(a.force_n, b.force_n)
    np.testing.assert_array_equal(a.time_s, b.time_s)
    assert b.force_n.tolist() == [900.0, 1200.0, 800.0]
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,force_n\n0, 900\n0.1, lots\n")
    with pytest.raises(ModelError, match="bad.csv: unreadable force history"):
        Tabulated.from_text(bad)


def test_effect_file_python_path(tmp_path):
    py = tmp_path / "my_effect.py"
    py.write_text(
        "from groanmeter.effects.base import Effect, EffectParam\n"
        "class Sticky(Effect):\n"
        "    name = 'sticky'\n"
        "    parameters = {'c': EffectParam(5.0, 0.0, 100.0, 'N m s/rad', 'viscous')}\n"
        "    def friction_torque(self, v, fn, rb):\n"
        "        return self.c * abs(v)\n"
    )
    result = invoke(
        "simulate",
        "--duration",
        "0.15",
        "--effect-file",
        str(py),
        "--effect",
        "sticky:c=10",
        "--json",
    )
    assert result.exit_code == 0, result.output
    user = json.loads(result.output)
    builtin = json.loads(
        invoke("simulate", "--duration", "0.15", "--effect", "pad_viscous:c_v=10", "--json").output
    )
    assert user["quality"]["effects_path"] == "python"
    assert user["first_stick_s"] == pytest.approx(builtin["first_stick_s"], abs=1e-9)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--jd", "-1"], "Jd"),
        (["--mu-k", "0.7"], "mu_k"),
        (["--set", "nope=1"], "known:"),
        (["--effect", "nonexistent"], "choose from"),
        (["--effect", "stribeck:vs=-1"], "vs"),
    ],
)
def test_bad_model_is_one_line_error_and_no_output(tmp_path, args, needle):
    out = tmp_path / "x.h5"
    result = CliRunner().invoke(cli, ["simulate", *args, "-o", str(out)])
    assert result.exit_code == 1
    assert needle in result.output and result.output.count("\n") == 1
    assert result.output.startswith("Error:")
    assert list(tmp_path.iterdir()) == []


def test_bad_option_values_exit_2(tmp_path):
    assert CliRunner().invoke(cli, ["simulate", "--set", "mu_k"]).exit_code == 2
    assert CliRunner().invoke(cli, ["simulate", "--case", "III"]).exit_code == 2
    r = CliRunner().invoke(cli, ["simulate", "--length", "2", "--delay", "1"])
    assert r.exit_code == 2
    r = CliRunner().invoke(cli, ["simulate", "--case", "constant"])
    assert r.exit_code == 2 and "--force" in r.output
    r = CliRunner().invoke(cli, ["simulate", "--fs", "44100.5", "--wav", str(tmp_path / "a.wav")])
    assert r.exit_code == 2 and list(tmp_path.iterdir()) == []


def test_help_mentions_units_and_defaults():
    text = invoke("simulate", "--help").output
    for needle in ("--gamma", "N", "--fs", "48000", "--solver", "--effect", "--mu-k", "1/s"):
        assert needle in text
