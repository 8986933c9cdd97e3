"""Short-time spectra, dominant-frequency track and the waterfall command (paper Fig. 15)."""

from __future__ import annotations

import json

import h5py
import matplotlib
import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.analysis.waterfall import WATERFALL_DF_HZ, recording_waterfall, waterfall
from groanmeter.cli.main import cli
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.io.soundfile_reader import write_soundfile

matplotlib.use("Agg")


def switching_tone(fs: float, switch_s: float, duration_s: float, idle: float = 0.0) -> np.ndarray:
    """76 Hz until ``switch_s``, then 90 Hz (phase-continuous), plus optional 24 Hz idle."""
    t = np.arange(int(round(duration_s * fs))) / fs
    f = np.where(t < switch_s, 76.0, 90.0)
    phase = 2 * np.pi * np.cumsum(f) / fs
    return 0.5 * np.sin(phase) + idle * np.sin(2 * np.pi * 24.0 * t)


@pytest.mark.parametrize("fs", [48000, 44100, 25600])
def test_df_and_track_of_a_switching_tone(fs):
    wf = waterfall(switching_tone(fs, 1.2, 2.5), fs)
    assert wf.df_hz <= WATERFALL_DF_HZ + 1e-12
    assert wf.df_hz == pytest.approx(0.732, rel=0.01)
    if fs == 48000:
        assert wf.n_fft == 2**16
    assert wf.record_s == pytest.approx(0.2, abs=1 / fs)
    assert wf.freqs_hz[0] >= 50.0
    before = wf.times_s + wf.record_s / 2 < 1.2
    after = wf.times_s - wf.record_s / 2 > 1.2
    assert before.sum() >= 10 and after.sum() >= 10
    assert np.allclose(wf.dominant_line_hz[before], 76.0, atol=0.1)
    assert np.allclose(wf.dominant_line_hz[after], 90.0, atol=0.1)
    assert np.allclose(wf.dominant_line_amplitude[before | after], 0.5, rtol=0.01)
    # the switch is seen in the frame whose record straddles 1.2 s
    crossing = wf.times_s[np.argmax(wf.dominant_line_hz > 83.0)]
    assert crossing == pytest.approx(1.2, abs=0.1)


def test_track_follows_a_chirp():
    fs = 48000
    t = np.arange(3 * fs) / fs
    f_start, rate = 60.0, 40.0  # Hz, Hz/s: 60 -> 180 Hz
    x = np.sin(2 * np.pi * (f_start * t + 0.5 * rate * t**2))
    wf = waterfall(x, fs, overlap=0.5)
    expected = f_start + rate * wf.times_s
    assert np.max(np.abs(wf.dominant_line_hz - expected)) < 1.0
    assert wf.times_s[1] - wf.times_s[0] == pytest.approx(0.1, abs=1e-9)


def test_engine_idle_below_cut_off_is_never_dominant():
    fs = 48000
    x = switching_tone(fs, 1.0, 2.0, idle=5.0)  # idle 10x the groan amplitude
    wf = waterfall(x, fs)
    assert wf.dominant_line_hz.min() > 70.0
    assert wf.amplitude.max() == pytest.approx(0.5, rel=0.05)
    # without the cut-off the idle line would win
    assert waterfall(x, fs, low_cut_hz=10.0).dominant_line_hz.max() < 30.0


def test_too_short_input_and_bad_options():
    with pytest.raises(ValueError, match="overlap"):
        waterfall(np.zeros(48000), 48000, overlap=1.0)
    from groanmeter.errors import GroanmeterError

    with pytest.raises(GroanmeterError, match="at least one 0.2 s record"):
        waterfall(np.zeros(100), 48000)


def test_recording_waterfall_reads_only_the_window():
    fs = 25600
    data = np.zeros((30 * fs, 1))
    data[10 * fs : 12 * fs, 0] = switching_tone(fs, 1.0, 2.0)

    class Counting(ArrayRecording):
        spans: list = []

        def _read_raw(self, start, stop):
            self.spans.append((start, stop))
            return super()._read_raw(start, stop)

    rec = Counting(data, fs, [Channel("rotor", "acceleration", "g")])
    wf = recording_waterfall(rec, "Rotor", start_s=10.0, end_s=12.0)
    assert rec.spans == [(10 * fs, 12 * fs)]
    assert wf.times_s[0] == pytest.approx(10.1, abs=1e-6)
    assert wf.channel == "rotor" and wf.unit == "g"


@pytest.fixture
def tone_wav(tmp_path):
    fs = 44100
    x = switching_tone(fs, 1.0, 2.0, idle=2.0)
    path = tmp_path / "tone.wav"
    write_soundfile(
        path,
        np.column_stack([x, 0.1 * x]),
        fs,
        [
            Channel("caliper", "acceleration", "g", scale=4.0),  # |x| up to 2.5 g
            Channel("driver_ear", "sound_pressure", "Pa"),
        ],
        subtype="PCM_24",
    )
    return path


def test_cli_waterfall_png_data_and_json(tone_wav, tmp_path):
    png, h5 = tmp_path / "wf.png", tmp_path / "wf.h5"
    result = CliRunner().invoke(
        cli,
        [
            "waterfall",
            str(tone_wav),
            "--channel",
            "DRIVER_EAR",
            "-o",
            str(png),
            "--data",
            str(h5),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["channel"] == "driver_ear" and out["unit"] == "Pa"
    assert out["window"]["source"] == "whole record"
    track = out["track"]
    assert len(track) == out["n_frames"] > 20
    freqs = np.array([r["dominant_line_hz"] for r in track])
    times = np.array([r["time_s"] for r in track])
    assert np.allclose(freqs[times < 0.85], 76.0, atol=0.2)
    assert np.allclose(freqs[times > 1.15], 90.0, atol=0.2)
    assert png.stat().st_size > 20_000
    with h5py.File(h5) as fh:
        assert fh["amplitude"].shape == (len(track), fh["freqs_hz"].shape[0])
        assert fh.attrs["low_cut_hz"] == 50.0
        assert np.allclose(fh["dominant_line_hz"][:], freqs)


def test_cli_waterfall_table_on_simulated_hdf5(tmp_path):
    fs = 2**15
    x = switching_tone(fs, 0.5, 1.0)
    path = tmp_path / "sim.h5"
    write_hdf5_recording(
        path,
        np.column_stack([x, x]),
        fs,
        [Channel("caliper", "acceleration", "g"), Channel("rotor", "acceleration", "g")],
    )
    result = CliRunner().invoke(cli, ["waterfall", str(path), "--start", "0.1", "--end", "0.9"])
    assert result.exit_code == 0, result.output
    assert "channel caliper" in result.output
    assert " 76.0" in result.output and " 90.0" in result.output


def test_cli_waterfall_errors_leave_no_output(tone_wav, tmp_path):
    png = tmp_path / "wf.png"
    runner = CliRunner()
    r = runner.invoke(cli, ["waterfall", str(tone_wav), "--channel", "strut", "-o", str(png)])
    assert r.exit_code == 1
    assert "unknown channel 'strut'; channels are caliper, driver_ear" in r.output
    r = runner.invoke(
        cli, ["waterfall", str(tone_wav), "--start", "0", "--end", "0.1", "-o", str(png)]
    )
    assert r.exit_code == 1
    assert "0.2 s record" in r.output
    r = runner.invoke(cli, ["waterfall", str(tone_wav), "--low-cut", "500", "--max-freq", "400"])
    assert r.exit_code == 2
    assert list(tmp_path.glob("wf.png*")) == []
    assert list(tmp_path.glob(".wf.png*")) == []
