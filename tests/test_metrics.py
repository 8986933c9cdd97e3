"""Q1-Q4, band-pass, levels and the metrics command (pipe from detect, HDF5, Table 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import signal

from groanmeter.analysis import levels
from groanmeter.analysis.events import Event
from groanmeter.analysis.filters import bandpass, bandpass_blocks, read_filtered
from groanmeter.analysis.metrics import event_metrics, q_metrics, record_metrics, table1
from groanmeter.cli.main import cli
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording

FS = 48000
SAMPLES = Path(__file__).resolve().parent.parent / "data-samples"
GROAN_RUN = SAMPLES / "groan-run.wav"
IDLE = SAMPLES / "idle.wav"


# -- Q1-Q4 by hand --------------------------------------------------------------
def test_q_metrics_by_hand():
    q = q_metrics(np.array([1.0, -1.0, 2.0]), 10.0)
    # T = 2 samples / 10 Hz; trapezoid: 0.1 * (1/2 + 1 + 4/2) = 0.35
    assert q["Q1"] == pytest.approx(3.0)
    assert q["Q3"] == pytest.approx(0.2)
    assert q["Q4"] == pytest.approx(0.35)
    assert q["Q2"] == pytest.approx(0.35 / 0.2)
    assert q["sqrt_Q4"] == pytest.approx(np.sqrt(0.35))


def test_q_metrics_constant_and_sine():
    q = q_metrics(np.full(101, 2.0), 100.0)
    assert q["Q1"] == 0.0 and q["Q3"] == pytest.approx(1.0)
    assert q["Q2"] == pytest.approx(4.0) and q["Q4"] == pytest.approx(4.0)
    t = np.arange(FS + 1) / FS
    q = q_metrics(3.0 * np.sin(2 * np.pi * 76.0 * t), FS)
    assert q["Q1"] == pytest.approx(6.0, rel=1e-4)
    assert q["Q2"] == pytest.approx(4.5, rel=1e-3)
    one = q_metrics(np.array([2.0]), FS)
    assert one["Q3"] == 0.0 and one["Q4"] == 0.0 and one["Q2"] == 4.0


def test_record_metrics_blockwise_equal_whole():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(200_001)
    rec = ArrayRecording(x, FS, [Channel("strut", "acceleration", "g")])
    whole = q_metrics(x, FS)
    row = record_metrics(rec, block_samples=4096)[0]
    for key in ("Q1", "Q2", "Q3", "Q4", "sqrt_Q4"):
        assert row[key] == pytest.approx(whole[key], rel=1e-12)


# -- band-pass ------------------------------------------------------------------
def test_bandpass_is_zero_phase():
    t = np.arange(FS) / FS
    burst = np.exp(-(((t - 0.5) / 0.02) ** 2)) * np.sin(2 * np.pi * 120.0 * t)
    y = bandpass(burst, FS, (50.0, 250.0))
    env_in = np.abs(signal.hilbert(burst))
    env_out = np.abs(signal.hilbert(y))
    assert abs(np.argmax(env_out) - np.argmax(env_in)) / FS < 0.0005
    # a causal filter of the same order would delay it by several ms
    causal = signal.sosfilt(signal.butter(4, [50, 250], "bandpass", fs=FS, output="sos"), burst)
    assert (np.argmax(np.abs(signal.hilbert(causal))) - np.argmax(env_in)) / FS > 0.002


@pytest.mark.parametrize(
    ("freq", "low", "high"), [(120.0, 0.97, 1.01), (10.0, 0, 0.01), (2000.0, 0, 1e-3)]
)
def test_bandpass_passes_and_rejects(freq, low, high):
    t = np.arange(2 * FS) / FS
    x = np.sin(2 * np.pi * freq * t)
    y = bandpass(x, FS, (50.0, 250.0))
    mid = slice(FS // 2, 3 * FS // 2)
    gain = np.sqrt(np.mean(y[mid] ** 2) / np.mean(x[mid] ** 2))
    assert low <= gain <= high


def test_bandpass_edges_are_minus_6_db():
    # forward-backward doubles the Butterworth's -3 dB into -6 dB at the edges
    t = np.arange(4 * FS) / FS
    mid = slice(FS, 3 * FS)
    for edge in (50.0, 250.0):
        y = bandpass(np.sin(2 * np.pi * edge * t), FS, (50.0, 250.0))
        gain_db = 10 * np.log10(np.mean(y[mid] ** 2) / 0.5)
        assert gain_db == pytest.approx(-6.02, abs=0.1)


def test_bandpass_blocks_match_whole_array():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(5 * FS)
    rec = ArrayRecording(x, FS, [Channel("p", "sound_pressure", "Pa")])
    whole = bandpass(x, FS, (50.0, 250.0))
    blocks = np.concatenate(
        [b[:, 0] for _, b in bandpass_blocks(rec, None, (50, 250), block_samples=30000)]
    )
    assert np.max(np.abs(blocks - whole)) < 1e-5 * np.max(np.abs(whole))
    seg = read_filtered(rec, None, 100_000, 120_000, (50.0, 250.0))[:, 0]
    assert np.max(np.abs(seg - whole[100_000:120_000])) < 1e-5 * np.max(np.abs(whole))


def test_bandpass_rejects_bad_bands():
    with pytest.raises(ValueError):
        bandpass(np.zeros(100), FS, (300.0, 100.0))
    with pytest.raises(ValueError):
        bandpass(np.zeros(100), FS, (30000.0, 40000.0))


# -- levels ---------------------------------------------------------------------
def test_spl_and_a_weighting_table_values():
    assert levels.spl_db(1.0) == pytest.approx(93.98, abs=0.01)
    assert levels.spl_db(0.0) == -np.inf
    iec = {50: -30.2, 100: -19.1, 500: -3.2, 1000: 0.0, 2000: 1.2, 4000: 1.0}
    got = levels.a_weighting_db(list(iec), FS)
    for (f, want), value in zip(iec.items(), got, strict=True):
        assert value == pytest.approx(want, abs=0.15), f
    with pytest.raises(ValueError):
        levels.a_weighting_sos(8000.0)


def test_laeq_of_tones():
    t = np.arange(FS) / FS
    one_pa_rms = np.sqrt(2) * np.sin(2 * np.pi * 1000.0 * t)
    assert levels.laeq_db(one_pa_rms, FS, pre_roll=one_pa_rms[:4800]) == pytest.approx(
        93.98, abs=0.05
    )
    low = np.sqrt(2) * np.sin(2 * np.pi * 100.0 * t)
    assert levels.laeq_db(low, FS, pre_roll=low[:9600]) == pytest.approx(93.98 - 19.1, abs=0.2)


#: IEC 61672-1 Table 3 A-weighting (dB) at the nominal frequencies, which stand
#: for the exact base-10 frequencies 1000 * 10^(n/10) Hz.
IEC_A_TABLE = {
    31.5: (-15, -39.4),
    63: (-12, -26.2),
    100: (-10, -19.1),
    1000: (0, 0.0),
    4000: (6, 1.0),
    8000: (9, -1.1),
    10000: (10, -2.5),
    12500: (11, -4.3),
    16000: (12, -6.6),
    20000: (13, -9.3),
}


@pytest.mark.parametrize("fs, top_hz", [(44100.0, 16000.0), (48000.0, 20000.0), (96000.0, 20000.0)])
def test_a_weighting_matches_analog_iec61672(fs, top_hz):
    # The bilinear design was 0.54 dB low at 8 kHz and 6.4 dB low at 16 kHz at 48 kHz.
    freqs = np.geomspace(10.0, top_hz, 2000)
    err = levels.a_weighting_db(freqs, fs) - levels.a_weighting_analog_db(freqs)
    assert np.max(np.abs(err)) < 0.1
    for nominal, (n, want) in IEC_A_TABLE.items():
        f = 1000.0 * 10 ** (n / 10)
        analog = float(levels.a_weighting_analog_db(f)[0])
        assert analog == pytest.approx(want, abs=0.05), nominal  # the table's rounding
        if f <= top_hz:
            # within the rounding too: the filter adds at most 0.01 dB here
            assert float(levels.a_weighting_db(f, fs)[0]) == pytest.approx(want, abs=0.05), nominal


def test_laeq_of_pure_tones_matches_analog():
    t = np.arange(-FS // 5, FS) / FS  # 0.2 s pre-roll, then 1 s averaged
    for f in (31.5, 100.0, 1000.0, 4000.0, 8000.0, 12500.0, 16000.0):
        x = np.sqrt(2) * np.sin(2 * np.pi * f * t)  # 1 Pa rms: 93.98 dB
        level = levels.laeq_db(x[FS // 5 :], FS, pre_roll=x[: FS // 5])
        want = levels.spl_db(1.0) + float(levels.a_weighting_analog_db(f)[0])
        assert level == pytest.approx(want, abs=0.1), f


def test_dominant_frequency_and_noise_class():
    t = np.arange(FS // 2) / FS
    x = np.sin(2 * np.pi * 76.3 * t) + 3 * np.sin(2 * np.pi * 12.0 * t)
    assert levels.dominant_frequency_hz(x, FS) == pytest.approx(76.3, abs=0.2)
    assert levels.noise_class(76.0) == "creep groan"
    assert levels.noise_class(300.0) == "moan/groan"
    assert levels.noise_class(700.0).startswith("unclassified")
    assert levels.noise_class(3000.0) == "squeal"
    assert levels.noise_class(float("nan")) == "unknown"


# -- event metrics and Table 1 --------------------------------------------------
def two_channel_recording() -> tuple[ArrayRecording, Event]:
    rng = np.random.default_rng(4)
    n = 3 * FS
    t = np.arange(n) / FS
    quiet = 0.01 * rng.standard_normal((n, 2))
    groan = np.where((t >= 1.0) & (t <= 2.0), np.sin(2 * np.pi * 76.0 * t), 0.0)
    data = quiet + np.column_stack([2.0 * groan, 0.5 * groan])
    rec = ArrayRecording(
        data,
        FS,
        [Channel("caliper", "acceleration", "g"), Channel("driver_ear", "sound_pressure", "Pa")],
    )
    ev = Event(1, "caliper", 1.0, 2.0, 76, "groan", (), 76.0, 2.0)
    return rec, ev


def test_event_measured_on_every_channel():
    rec, ev = two_channel_recording()
    rows = event_metrics(rec, [ev])
    assert [r["channel"] for r in rows] == ["caliper", "driver_ear"]
    cal, mic = rows
    assert cal["detected_on"] == "caliper" and mic["detected_on"] == "caliper"
    assert cal["Q3"] == pytest.approx(1.0)
    assert cal["Q2"] == pytest.approx(2.0, rel=0.01)  # (2 g)^2 / 2
    assert mic["Q2"] == pytest.approx(0.125, rel=0.01)
    assert mic["level_db"] == pytest.approx(levels.spl_db(mic["Q2"]))
    assert mic["dominant_line_hz"] == pytest.approx(76.0, abs=0.5)
    assert mic["fundamental_hz"] == 76.0  # the event's impulse rate
    assert mic["noise_class"] == "creep groan"
    assert cal["level_db"] is None and cal["rank"] == 1


def test_table1_ratios():
    rec, ev = two_channel_recording()
    rows = table1(rec, (ev.start_s, ev.end_s), (0.0, 0.99 + 0.02))
    cal = rows[0]
    assert cal["length_s"] == pytest.approx(1.0)
    assert cal["Q1_groan"] == pytest.approx(4.0, rel=0.02)
    assert cal["ratio_Q2"] == pytest.approx(cal["Q2_groan"] / cal["Q2_ref"])
    assert cal["ratio_Q2"] > 1000
    from groanmeter.errors import GroanmeterError

    with pytest.raises(GroanmeterError, match="shorter"):
        table1(rec, (1.0, 2.0), (0.0, 0.5))


def test_table1_on_samples_is_near_the_paper():
    from groanmeter.io import open_recording

    with open_recording(GROAN_RUN) as rec, open_recording(IDLE) as quiet:
        rows = {r["channel"]: r for r in table1(rec, (5.5, 6.5), quiet)}
    # paper Table 1: strut ratios 20.1 / 430, caliper 29.9 / 162.8
    assert rows["strut"]["ratio_Q1"] == pytest.approx(20.1, rel=0.15)
    assert rows["strut"]["ratio_Q2"] == pytest.approx(430, rel=0.15)
    assert rows["caliper"]["Q1_groan"] == pytest.approx(3.801, rel=0.05)
    assert rows["caliper"]["ratio_Q2"] == pytest.approx(162.8, rel=0.15)


# -- CLI ------------------------------------------------------------------------
def test_pipe_detect_json_into_metrics():
    runner = CliRunner()
    detected = runner.invoke(cli, ["detect", str(GROAN_RUN), "--json"])
    assert detected.exit_code == 0
    result = runner.invoke(cli, ["metrics", "--band", "50-250", "--json"], input=detected.output)
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert payload["recording"] == str(GROAN_RUN.resolve())
    assert payload["band_hz"] == [50.0, 250.0]
    assert [e["kind"] for e in payload["events"]] == ["creak", "groan", "creak", "groan", "groan"]
    assert len(payload["metrics"]) == 5 * 4 and len(payload["record"]) == 4
    strut = [r for r in payload["metrics"] if r["channel"] == "strut"]
    top = min(strut, key=lambda r: r["rank"])
    assert top["event"] == 4  # the longest groan (F) is the most severe
    table = runner.invoke(cli, ["metrics", "--band", "50-250"], input=detected.output)
    assert table.exit_code == 0 and "sqrtQ4" in table.output and "creep groan" in table.output


def test_metrics_events_file_keeps_detects_ids(tmp_path):
    runner = CliRunner()
    events = tmp_path / "events.json"
    events.write_text(runner.invoke(cli, ["detect", str(GROAN_RUN), "--json"]).output)
    result = runner.invoke(cli, ["metrics", "--events", str(events), "--event", "4", "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert [e["id"] for e in payload["events"]] == [4]
    assert {r["event"] for r in payload["metrics"]} == {4}
    assert {r["detected_on"] for r in payload["metrics"]} == {"strut+caliper+driver_ear"}


def test_one_event_numbering_in_every_command():
    """detect's id N is the same event (same window) in metrics, spectrum and waterfall."""
    runner = CliRunner()
    detected = json.loads(runner.invoke(cli, ["detect", str(GROAN_RUN), "--json"]).output)
    assert [e["id"] for e in detected["events"]] == [1, 2, 3, 4, 5]  # A C B F H, once each
    want = next(e for e in detected["events"] if e["id"] == 4)
    assert want["kind"] == "groan" and round(want["start_s"], 2) == 5.0
    window = (want["start_s"], want["end_s"])
    args = ["metrics", str(GROAN_RUN), "--event", "4", "--json"]
    rows = json.loads(runner.invoke(cli, args).output)["metrics"]
    assert len(rows) == 4  # one event rated on the four channels
    for r in rows:
        assert (r["start_s"], r["end_s"]) == pytest.approx(window, abs=1 / FS)
    for command in ("spectrum", "waterfall"):
        result = runner.invoke(cli, [command, str(GROAN_RUN), "--event", "4", "--json"])
        assert result.exit_code == 0, result.output
        out = json.loads(result.output)["window"]
        assert (out["start_s"], out["end_s"]) == window, command


def test_metrics_reference_table1_and_plot(tmp_path):
    png = tmp_path / "rank.png"
    result = CliRunner().invoke(
        cli,
        ["metrics", str(GROAN_RUN), "--reference", str(IDLE), "--plot", str(png), "--json"],
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert payload["table1"]["event"] == 4
    assert {r["channel"] for r in payload["table1"]["rows"]} == {
        "strut",
        "caliper",
        "wheel_arch",
        "driver_ear",
    }
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_metrics_on_simulated_hdf5(tmp_path):
    n = FS
    t = np.arange(n) / FS
    accel = np.sin(2 * np.pi * 85.0 * t) * (t > 0.3)
    channels = [
        Channel("caliper", "acceleration", "g"),
        Channel("rotor", "acceleration", "g"),
        Channel("normal_force", "force", "N"),
        Channel("slip_velocity", "velocity", "rad/s"),
    ]
    data = np.column_stack([accel, 0.3 * accel, np.full(n, 1000.0), 0.1 * accel])
    path = tmp_path / "sim.h5"
    write_hdf5_recording(path, data, FS, channels)
    result = CliRunner().invoke(cli, ["metrics", str(path), "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert {r["channel"] for r in payload["record"]} == {"caliper", "rotor"}
    assert payload["events"] and payload["events"][0]["kind"] == "groan"
    rec_cal = [r for r in payload["record"] if r["channel"] == "caliper"][0]
    assert rec_cal["Q1"] == pytest.approx(2.0, rel=1e-3)


def test_metrics_bad_input(tmp_path):
    runner = CliRunner()
    out_csv, out_png = tmp_path / "m.csv", tmp_path / "m.png"
    args = ["metrics", str(GROAN_RUN), "--csv", str(out_csv), "--plot", str(out_png)]
    result = runner.invoke(cli, [*args, "--channel", "nope"])
    assert result.exit_code == 1
    assert len(result.output.strip().splitlines()) == 1 and "unknown channel" in result.output
    result = runner.invoke(cli, [*args, "--band", "fifty"])
    assert result.exit_code == 2
    result = runner.invoke(cli, [*args, "--event", "99"])
    assert result.exit_code == 1 and "no event 99" in result.output
    assert not out_csv.exists() and not out_png.exists()
    result = runner.invoke(cli, ["metrics"], input="not json")
    assert result.exit_code == 1 and "not detect --json output" in result.output


def test_metrics_without_input_on_a_terminal(monkeypatch):
    import groanmeter.cli.metrics as metrics_cli

    class Tty:
        @staticmethod
        def isatty():
            return True

    class FakeSys:
        stdin = Tty()

    monkeypatch.setattr(metrics_cli, "sys", FakeSys)
    result = CliRunner().invoke(cli, ["metrics"])
    assert result.exit_code == 2 and "pipe" in result.output


def test_metrics_csv(tmp_path):
    out = tmp_path / "m.csv"
    result = CliRunner().invoke(cli, ["metrics", str(GROAN_RUN), "--csv", str(out)])
    assert result.exit_code == 0, result.output
    lines = out.read_text().splitlines()
    assert lines[0].startswith("event,kind,detected_on,channel")
    assert len(lines) == 1 + 5 * 4 + 4
