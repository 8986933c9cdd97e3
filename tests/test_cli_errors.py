"""Bad values get one line and a non-zero exit, never a traceback or a silent guess.

Bands the filter cannot apply at the file's sample rate, simulations too
large to hold or with inf/NaN values, per-channel values for channels that
are not there, negative normal forces, NaN/inf samples anywhere in the
record; and library functions raise GroanmeterError subclasses whose
messages name the value, not a command-line flag.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import soundfile
from click.testing import CliRunner
from test_ingest import groan_like

from groanmeter.analysis import filters, spectra
from groanmeter.cli.main import cli
from groanmeter.errors import GroanmeterError, ModelError, ParameterError
from groanmeter.io import Channel
from groanmeter.io.soundfile_reader import write_soundfile
from groanmeter.model.forcing import Constant, Tabulated

FS = 8000  # Nyquist 4 kHz


@pytest.fixture
def rec(tmp_path):
    path = tmp_path / "rec.wav"
    write_soundfile(path, groan_like(FS)[:, None], FS, [Channel("caliper", "acceleration", "g")])
    return path


def _one_line(result, *problems, code=1):
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, result.output
    for problem in problems:
        assert problem in errors[0], errors[0]
    if code == 1:
        assert result.output.strip().splitlines() == errors
    return errors[0]


@pytest.mark.parametrize(
    "band, problem",
    [
        ("0-30000", "band 0-30000 Hz covers 0 Hz to the Nyquist frequency 4000 Hz"),
        ("30000-40000", "band 30000-40000 Hz starts at or above the Nyquist frequency 4000 Hz"),
        ("0.000001-1", "a band edge must be 0 or at least 0.08 Hz at 8000 Hz"),
    ],
)
@pytest.mark.parametrize(
    "command",
    [["detect"], ["metrics"], ["plot", "-o", "{tmp}/p.png"]],
)
def test_a_band_the_filter_cannot_apply_is_one_line(rec, tmp_path, command, band, problem):
    args = [command[0], str(rec), *(a.format(tmp=tmp_path) for a in command[1:])]
    result = CliRunner().invoke(cli, [*args, "--band", band])
    _one_line(result, f"{rec}: ", problem)
    assert not (tmp_path / "p.png").exists()


def test_a_band_above_nyquist_is_a_high_pass_with_a_warning(rec, caplog):
    filters._warn_high_pass.cache_clear()  # warned once per process and band
    with caplog.at_level(logging.WARNING):
        clipped = CliRunner().invoke(cli, ["detect", str(rec), "--band", "10-30000", "--json"])
    assert clipped.exit_code == 0, clipped.output
    warned = [r.getMessage() for r in caplog.records if "Nyquist" in r.getMessage()]
    assert warned == [
        "band 10-30000 Hz reaches the Nyquist frequency 4000 Hz: filtering with a 10 Hz high-pass"
    ]
    high_pass = CliRunner().invoke(cli, ["detect", str(rec), "--band", "10-4000", "--json"])
    assert json.loads(clipped.stdout)["events"] == json.loads(high_pass.stdout)["events"]


def test_library_band_errors_name_the_value_not_a_flag():
    for band in ((0, 30000), (30000, 40000), (1e-6, 1), (300, 50), (0, float("inf"))):
        with pytest.raises(ParameterError) as info:
            filters.design_bandpass(FS, band)
        assert isinstance(info.value, GroanmeterError) and isinstance(info.value, ValueError)
        assert "--" not in str(info.value) and "band " in str(info.value)
    with pytest.raises(ParameterError, match="m_bins=0"):
        spectra.band_mean_square(spectra.narrowband(np.ones(100), FS), m_bins=0)
    with pytest.raises(ParameterError, match="search_hz"):
        spectra.find_orders(spectra.narrowband(np.ones(100), FS), search_hz=(0, 10))


@pytest.mark.parametrize(
    "args, flag, problem",
    [
        (["--duration", "1e6"], "--duration/--fs", "4.8e+10 samples, more than 1e+07"),
        (["--fs", "1e9"], "--duration/--fs", "2.5e+09 samples"),
        (["--duration", "inf"], "--duration", "inf is not a finite number"),
        (["--fs", "inf"], "--fs", "inf is not a finite number"),
        (["--gamma", "nan"], "--gamma", "nan is not a finite number"),
        (["--set", "mu_k=inf"], "--set", "mu_k=inf is not a finite number"),
        (["--gamma", "3000"], "--gamma/--force/--force-from", "a normal force cannot be negative"),
    ],
)
def test_simulate_refuses_what_it_cannot_run(tmp_path, args, flag, problem):
    out = tmp_path / "sim.h5"
    result = CliRunner().invoke(cli, ["simulate", *args, "-o", str(out)])
    line = _one_line(result, problem, code=2)
    assert f"Invalid value for {flag}:" in line
    assert not out.exists()


def test_sweep_refuses_inf_and_huge_runs():
    inf = CliRunner().invoke(cli, ["sweep", "--vary", "mu_k=0.3,inf", "--duration", "0.1"])
    _one_line(inf, "mu_k=inf is not a finite number", code=2)
    huge = CliRunner().invoke(cli, ["sweep", "--vary", "mu_k=0.3,0.4", "--duration", "1e5"])
    _one_line(huge, "8e+08 samples", code=2)


def test_a_negative_normal_force_is_refused(tmp_path):
    constant = CliRunner().invoke(cli, ["simulate", "--case", "constant", "--force", "-5"])
    _one_line(constant, "constant normal force -5.0 N must be finite and >= 0")
    table = tmp_path / "force.csv"
    table.write_text("0,1000\n0.5,-200\n1,1000\n")
    tabulated = CliRunner().invoke(cli, ["simulate", "--force-from", str(table)])
    _one_line(tabulated, f"{table}: normal force -200 N at 0.5 s")
    with pytest.raises(ModelError):
        Constant(float("nan"))
    # sensor noise around a released brake (within 1 % of the peak) is not a sign error
    Tabulated(np.array([0.0, 1.0, 2.0]), np.array([1000.0, -5.0, 0.0]))


def test_a_cutoff_for_a_channel_that_is_not_there_is_refused(tmp_path):
    path = tmp_path / "two.wav"
    channels = [Channel("strut", "acceleration", "g"), Channel("force", "force", "N")]
    write_soundfile(path, np.column_stack([groan_like(FS), np.full(3 * FS, 900.0)]), FS, channels)
    for value, listed in (("nosuch=1", "'nosuch'"), ("force=1", "'force'")):
        result = CliRunner().invoke(cli, ["detect", str(path), "--cutoff", value])
        line = _one_line(result, listed, "is not a channel detected on (channels: strut)", code=2)
        assert "--cutoff" in line
    ok = CliRunner().invoke(cli, ["detect", str(path), "--cutoff", "STRUT=0.1", "--json"])
    assert ok.exit_code == 0 and json.loads(ok.stdout)["channels"][0]["cutoff"] == 0.1
    bad_ref = CliRunner().invoke(cli, ["detect", str(path), "--reference-range", "calipr=2"])
    _one_line(bad_ref, "'calipr'", code=2)


@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_nan_or_inf_anywhere_is_refused_by_every_command(tmp_path, bad):
    """The bad sample is on the second channel at 2.5 s: outside spectrum's 1 s window
    and off the channel waterfall draws, yet every command refuses the file."""
    path = tmp_path / "bad.wav"
    x = np.column_stack([groan_like(FS), groan_like(FS)])
    x[int(2.5 * FS), 1] = bad
    soundfile.write(str(path), x, FS, subtype="FLOAT")
    out = tmp_path / "out"
    commands = {
        "detect": ["detect", str(path), "--channel", "ch0", "--csv", f"{out}.csv"],
        "metrics": ["metrics", str(path), "--channel", "ch0", "--csv", f"{out}.csv"],
        "spectrum": ["spectrum", str(path), "--plot", f"{out}.png"],
        "waterfall": ["waterfall", str(path), "-o", f"{out}.png", "--data", f"{out}.h5"],
        "plot": ["plot", str(path), "-o", f"{out}.png", "--channel", "ch0"],
    }
    for name, args in commands.items():
        result = CliRunner().invoke(cli, args)
        _one_line(result, f"{path}: channel 'ch1' has NaN/inf samples (first at 2.500000 s)")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.wav"], name
    store = tmp_path / "camp" / "c.h5"
    batch = CliRunner().invoke(cli, ["batch", str(path), "--channel", "ch0", "-o", str(store)])
    assert batch.exit_code == 1, batch.output
    assert f"FAILED {path}: channel 'ch1' has NaN/inf samples (first at 2.500000 s)" in batch.output
