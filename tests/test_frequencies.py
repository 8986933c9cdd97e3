"""The stick-slip fundamental is the impulses' repetition rate, everywhere (issue 13)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.io import Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.io.simulation import write_simulation
from groanmeter.model.forcing import CaseI
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate

FS = 48000.0
RATE_HZ = 107.4
GROAN_RUN = Path(__file__).resolve().parent.parent / "data-samples" / "groan-run.wav"


def bearing_like(duration_s: float = 2.0, seed: int = 0) -> np.ndarray:
    """Impulses at 107.4 Hz, each a 3 ms burst ringing 3.7 and 4.6 kHz, beside a shaft's
    29.56 Hz harmonic series and noise: the narrowband lines below 1 kHz are the shaft's."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS)
    t = np.arange(n) / FS
    x = 0.05 * rng.standard_normal(n)
    x += sum(
        0.02 / k * np.sin(2 * np.pi * 29.56 * k * t + rng.uniform(0, 6.3)) for k in range(1, 9)
    )
    m = int(0.003 * FS)
    tb = np.arange(m) / FS
    window = np.hanning(m)
    burst = window * (np.sin(2 * np.pi * 3700 * tb) + 0.6 * np.sin(2 * np.pi * 4600 * tb + 1))
    burst -= burst.mean() * window / window.mean()  # no content below 1 kHz
    for k in range(int(duration_s * RATE_HZ)):
        i = int(round((k / RATE_HZ + 0.0002 * rng.standard_normal()) * FS))
        if 0 <= i < n - m:
            x[i : i + m] += (0.8 + 0.4 * rng.random()) * burst
    return x


@pytest.fixture(scope="module")
def bearing_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bearing") / "bearing.h5"
    write_hdf5_recording(path, bearing_like()[:, None], FS, [Channel("accel", "acceleration", "g")])
    return path


def _json(*args: str) -> dict:
    result = CliRunner().invoke(cli, [*args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_detect_spectrum_and_waterfall_agree_on_the_impulse_rate(bearing_file):
    (event,) = _json("detect", str(bearing_file), "--cutoff", "0.3")["events"]
    assert event["impulse_rate_hz"] == pytest.approx(RATE_HZ, rel=0.003)
    (channel,) = _json("spectrum", str(bearing_file))["channels"]
    assert channel["fundamental_hz"] == pytest.approx(RATE_HZ, rel=0.003)
    assert channel["method"] == "envelope spectrum"
    track = _json("waterfall", str(bearing_file), "--start", "0.5", "--end", "1.5")["track"]
    f0 = np.array([row["fundamental_hz"] for row in track], dtype=float)
    assert np.all(np.abs(f0 / RATE_HZ - 1) < 0.01)
    # the dominant line is the shaft's, not the impulse rate
    assert all(abs(row["dominant_line_hz"] - RATE_HZ) > 20 for row in track)


def test_groan_fundamental_is_not_its_strongest_harmonic():
    """Groan C of the sample (76 Hz): the caliper's largest line is the 2nd order."""
    rows = _json("metrics", str(GROAN_RUN), "--event", "2")["metrics"]
    caliper = next(r for r in rows if r["channel"] == "caliper")
    assert caliper["dominant_line_hz"] == pytest.approx(152.0, abs=1.0)
    assert caliper["fundamental_hz"] == pytest.approx(76.0, abs=0.3)
    assert {r["fundamental_hz"] for r in rows} == {caliper["fundamental_hz"]}
    track = _json("waterfall", str(GROAN_RUN), "--event", "2")["track"]
    assert sum(abs(row["dominant_line_hz"] - 152.0) < 2 for row in track) > len(track) / 2
    assert all(abs(row["fundamental_hz"] - 76.0) < 1.0 for row in track)


@pytest.fixture(scope="module")
def sim_file(tmp_path_factory) -> Path:
    params = ModelParams()
    result = simulate(ModelSystem(params, CaseI(params.slip_line_force_n), duration_s=2.5))
    path = tmp_path_factory.mktemp("sim") / "sim.h5"
    write_simulation(path, result)
    return path


def test_model_orbit_fundamental_and_band_warning(sim_file, caplog):
    track = _json("waterfall", str(sim_file), "--start", "0.5", "--end", "1.5")["track"]
    f0 = np.array([row["fundamental_hz"] for row in track], dtype=float)
    line = np.array([row["dominant_line_hz"] for row in track])
    assert np.all(np.abs(f0 - 36.8) < 0.8) and np.all(np.abs(line - 73.6) < 1.5)
    # the warning is logged to stderr (one line)
    with caplog.at_level("WARNING"):
        result = CliRunner().invoke(cli, ["metrics", str(sim_file), "--band", "50-250"])
    assert result.exit_code == 0, result.output
    warnings = [r.getMessage() for r in caplog.records if "--band 50-250" in r.getMessage()]
    assert len(warnings) == 1 and "removes the stick-slip fundamental" in warnings[0]
    assert "\n" not in warnings[0] and ("36.7 Hz" in warnings[0] or "36.8 Hz" in warnings[0])
    caplog.clear()
    with caplog.at_level("WARNING"):
        CliRunner().invoke(cli, ["metrics", str(sim_file), "--band", "20-250"])
    assert not any("removes the stick-slip" in r.getMessage() for r in caplog.records)


def test_labels_state_bin_spacing_and_resolution():
    args = ["spectrum", str(GROAN_RUN), "--channel", "caliper", "--start", "1.9", "--end", "2.0"]
    (channel,) = _json(*args)["channels"]
    assert channel["df_hz"] == pytest.approx(0.1831, abs=1e-4)
    assert channel["resolution_hz"] == pytest.approx(15.0, rel=0.01)  # Hann, 1.5 / 0.1 s
    text = CliRunner().invoke(cli, args).output
    assert "resolution 15 Hz" in text and "bin spacing 0.1831 Hz" in text
    out = _json("waterfall", str(GROAN_RUN), "--event", "2")
    assert out["resolution_hz"] == pytest.approx(7.5, rel=0.01) and out["df_hz"] < 0.74
