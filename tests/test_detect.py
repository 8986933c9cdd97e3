"""Event detection: synthetic impulse trains with known on/off times and rates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.analysis.events import (
    Detection,
    Event,
    classify,
    default_channels,
    detect_events,
    find_impulses,
    merge_events,
)
from groanmeter.cli.main import cli
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording

FS = 48000
SAMPLES = Path(__file__).resolve().parent.parent / "data-samples"


def idle_signal(n: int, rng: np.random.Generator, level: float = 0.02) -> np.ndarray:
    """Engine idle: 24 Hz firing and orders with random phases plus noise, RMS ~ level."""
    t = np.arange(n) / FS
    x = sum(
        a * np.sin(2 * np.pi * 24.0 * k * t + rng.uniform(0, 2 * np.pi))
        for k, a in ((1, 1.0), (2, 0.5), (3, 0.3), (4, 0.2))
    )
    x = x + 0.3 * rng.standard_normal(n)
    return x * level / np.sqrt(np.mean(x**2))


def add_impulses(
    x: np.ndarray, times_s, amp: float, *, freq_hz: float = 450.0, tau_s: float = 0.001
) -> None:
    """Add decaying-sine impulse responses starting at the given times (s)."""
    t = np.arange(int(12 * tau_s * FS)) / FS
    h = amp * np.exp(-t / tau_s) * np.sin(2 * np.pi * freq_hz * t + 0.4)
    for t0 in times_s:
        i = int(round(t0 * FS))
        m = min(len(h), len(x) - i)
        x[i : i + m] += h[:m]


def groan_times(start_s: float, length_s: float, rate_hz: float) -> np.ndarray:
    return start_s + np.arange(int(length_s * rate_hz) + 1) / rate_hz


def recording(x: np.ndarray, name: str = "caliper") -> ArrayRecording:
    return ArrayRecording(x, FS, [Channel(name, "acceleration", "g")])


@pytest.fixture(scope="module")
def three_events() -> tuple[ArrayRecording, dict]:
    rng = np.random.default_rng(7)
    x = idle_signal(6 * FS, rng)
    truth = {
        "creak": (0.7,),
        "groan1": tuple(groan_times(1.5, 0.8, 76.0)),
        "creak2": (3.2, 3.2135),
        "groan2": tuple(groan_times(4.0, 1.2, 82.0)),
    }
    add_impulses(x, truth["creak"], 2.0, tau_s=0.002)
    add_impulses(x, truth["groan1"], 2.0)
    add_impulses(x, truth["creak2"], 1.8, tau_s=0.002)
    add_impulses(x, truth["groan2"], 1.6)
    return recording(x), truth


def test_event_times_kinds_and_rates(three_events):
    rec, truth = three_events
    det = detect_events(rec)
    assert [e.kind for e in det.events] == ["creak", "groan", "creak", "groan"]
    groan1, groan2 = det.events[1], det.events[3]
    for ev, times in ((groan1, truth["groan1"]), (groan2, truth["groan2"])):
        assert abs(ev.start_s - times[0]) < 0.010
        # the last spike lies within the last impulse's ring-down (12 tau = 12 ms)
        assert -0.001 < ev.end_s - times[-1] < 0.012
        assert ev.n_impulses == len(times)
    assert groan1.impulse_rate_hz == pytest.approx(76.0, rel=0.01)
    assert groan2.impulse_rate_hz == pytest.approx(82.0, rel=0.01)
    assert det.events[0].n_impulses == 1 and det.events[0].impulse_rate_hz is None
    assert det.events[2].n_impulses == 2
    assert [e.id for e in det.events] == [1, 2, 3, 4]
    assert all(e.channel == "caliper" for e in det.events)
    assert det.events[1].peak_abs > 1.0


def test_blockwise_equals_whole_array(three_events):
    rec, _ = three_events
    whole = detect_events(rec, block_samples=rec.n_samples)
    for block in (997, 4096, 65536):
        blocked = detect_events(rec, block_samples=block)
        assert blocked.events == whole.events
        assert [c.cutoff for c in blocked.channels] == [c.cutoff for c in whole.channels]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("level", [1e-3, 0.02, 0.5, 30.0])
def test_idle_gives_no_events(seed, level):
    rng = np.random.default_rng(seed)
    det = detect_events(recording(idle_signal(3 * FS, rng, level)))
    assert det.events == []
    assert det.channels[0].cutoff_source == "noise-floor guard"


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_white_noise_gives_no_events(seed):
    rng = np.random.default_rng(seed)
    det = detect_events(recording(rng.standard_normal(4 * FS)))
    assert det.events == []


def test_given_cutoff_and_reference_range(three_events):
    rec, _ = three_events
    det = detect_events(rec, reference_range=3.0)
    assert det.channels[0].cutoff == pytest.approx(0.375)
    assert det.channels[0].cutoff_source == "fraction of given reference"
    det = detect_events(rec, cutoff={"CALIPER": 0.5})
    assert det.channels[0].cutoff == 0.5 and det.channels[0].cutoff_source == "given"
    assert det.channels[0].noise_floor is None  # no statistics pass needed
    # a cutoff above every spike finds nothing
    assert detect_events(rec, cutoff=100.0).events == []


def test_max_gap_splits_and_joins():
    x = np.zeros(2 * FS)
    add_impulses(x, [0.5, 0.62], 1.0)  # 120 ms apart
    joined = detect_events(recording(x), cutoff=0.3, max_gap_s=0.15)
    split = detect_events(recording(x), cutoff=0.3, max_gap_s=0.05)
    assert len(joined.events) == 1 and joined.events[0].n_impulses == 2
    assert len(split.events) == 2


def test_classify_rules():
    assert classify([0.0]) == ("creak", None)
    assert classify([0.0, 0.013]) == ("creak", None)
    kind, rate = classify(np.arange(5) / 75.0)
    assert kind == "groan" and rate == pytest.approx(75.0)
    assert classify([0.0, 0.01, 0.05, 0.051, 0.2])[0] == "creak"  # irregular


def test_a_train_that_starts_with_long_two_impulse_cycles_is_rated_by_its_steady_part():
    """groan-stribeck.flac's events 3 and 4: 20 cycles of 27.7 ms with a re-stick
    impulse 7.2 ms in, then 110 cycles at 12.5 ms. A cycle of 25 ms over the steady
    part skips the impulse at its middle: the rate is 80 Hz, not 40."""
    start = np.cumsum(np.tile([0.0072, 0.0205], 20))
    steady = start[-1] + 0.0125 * np.arange(1, 111)
    kind, rate = classify(np.concatenate([[0.0], start, steady]))
    assert kind == "groan" and rate == pytest.approx(80.0, rel=1e-6)


def test_the_bundled_stribeck_events_are_rated_alike_on_strut_and_caliper():
    from groanmeter.io import open_recording

    with open_recording(SAMPLES / "groan-stribeck.flac") as rec:
        det = detect_events(rec)
    strut, caliper = det.events_on("strut"), det.events_on("caliper")
    assert len(strut) == len(caliper) == 4
    for a, b in zip(strut, caliper, strict=True):
        assert 75.0 < a.impulse_rate_hz < 90.0
        assert a.impulse_rate_hz == pytest.approx(b.impulse_rate_hz, rel=0.02)


def test_find_impulses_keeps_one_per_cycle():
    # a ring-down: same-polarity peaks 3.3 ms apart, decaying -> one impulse
    idx = np.array([0, 160, 320, 480])
    val = np.array([1.0, 0.8, 0.6, 0.45])
    assert find_impulses(idx, val, spacing=288).tolist() == [0]
    # two equal impulses 13 ms apart -> two
    idx = np.array([0, 624])
    assert find_impulses(idx, np.array([1.0, 1.0]), spacing=288).tolist() == [0, 624]
    # the larger peak within the spacing wins
    assert find_impulses(np.array([0, 100]), np.array([0.5, 1.0]), 288).tolist() == [100]


def test_default_channels_skip_force_and_velocity():
    n = FS
    rng = np.random.default_rng(3)
    x = idle_signal(n, rng)
    add_impulses(x, groan_times(0.3, 0.3, 80.0), 2.0)
    data = np.column_stack([x, x, np.full(n, 1000.0), rng.standard_normal(n)])
    channels = [
        Channel("caliper", "acceleration", "g"),
        Channel("rotor", "acceleration", "g"),
        Channel("normal_force", "force", "N"),
        Channel("slip_velocity", "velocity", "rad/s"),
    ]
    rec = ArrayRecording(data, FS, channels)
    assert default_channels(rec) == ["caliper", "rotor"]
    det = detect_events(rec)
    assert {c.name for c in det.channels} == {"caliper", "rotor"}
    # one groan seen on both channels is one event with one id and two detections
    (event,) = det.events
    assert event.channel == "caliper+rotor" and event.kind == "groan" and event.id == 1
    assert [d.channel for d in event.detections] == ["caliper", "rotor"]
    assert [e.id for e in det.events_on("ROTOR")] == [1]
    assert merge_events(det.events) == det.events  # regrouping the detections is stable


def test_detection_round_trip(three_events):
    rec, _ = three_events
    det = detect_events(rec)
    payload = json.loads(json.dumps(det.to_dict()))
    back = Detection.from_dict(payload)
    assert back.events == det.events
    assert back.channels == det.channels
    assert payload["events"][1]["duration_s"] == pytest.approx(det.events[1].duration_s)
    assert Event.from_dict(payload["events"][0]) == det.events[0]


def test_sample_recordings_match_their_truth():
    from groanmeter.io import open_recording

    with open_recording(SAMPLES / "groan-run.wav") as rec:
        det = detect_events(rec)
    for name in ("strut", "caliper"):
        mine = det.events_on(name)
        assert [e.kind for e in mine] == ["creak", "groan", "creak", "groan", "groan"]
        assert [round(e.start_s, 2) for e in mine] == [0.8, 1.8, 3.9, 5.0, 8.0]
    cal = {c.name: c for c in det.channels}
    # the automatic cutoff lands near the paper's +-0.25 g and +-0.5 g
    assert cal["strut"].cutoff == pytest.approx(0.25, rel=0.1)
    assert cal["caliper"].cutoff == pytest.approx(0.5, rel=0.1)
    with open_recording(SAMPLES / "idle.wav") as rec:
        assert detect_events(rec).events == []


# -- CLI ----------------------------------------------------------------------
def test_no_events_under_the_guard_suggests_the_cutoff_for_a_record_that_groans_throughout(
    tmp_path,
):
    """A steady groan over the whole record has no quiet part: the guard hides it, and
    the table says which --cutoff would find it; that cutoff does."""
    t = np.arange(2 * FS) / FS
    x = np.where((t * 75.0) % 1.0 < 0.02, 2.0, 0.0) + 0.01 * np.sin(2 * np.pi * 24 * t)
    path = tmp_path / "all.h5"
    write_hdf5_recording(path, x[:, None], FS, [Channel("caliper", "acceleration", "g")])
    result = CliRunner().invoke(cli, ["detect", str(path)])
    assert result.exit_code == 0, result.output
    assert "no events" in result.output and "groans from start to end" in result.output
    cutoff = result.output.split("--cutoff ")[1].split()[0]
    again = CliRunner().invoke(cli, ["detect", str(path), "--cutoff", cutoff, "--json"])
    (event,) = json.loads(again.output)["events"]
    assert event["kind"] == "groan" and event["impulse_rate_hz"] == pytest.approx(75.0, rel=0.01)


@pytest.fixture()
def wav_run(tmp_path, three_events) -> Path:
    from groanmeter.io.soundfile_reader import write_soundfile

    rec, _ = three_events
    path = tmp_path / "run.wav"
    write_soundfile(
        path, rec.read_channels(), FS, [Channel("caliper", "acceleration", "g")], "FLOAT"
    )
    return path


def test_cli_detect_table_json_csv(wav_run, tmp_path):
    runner = CliRunner()
    result = runner.invoke(cli, ["detect", str(wav_run)])
    assert result.exit_code == 0, result.output
    assert "4 events (2 groan, 2 creak)" in result.output
    result = runner.invoke(
        cli, ["detect", str(wav_run), "--json", "--csv", str(tmp_path / "e.csv")]
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert payload["recording"] == str(wav_run.resolve())
    assert payload["sample_rate_hz"] == FS
    assert {"settings", "channels", "events"} <= set(payload)
    assert [e["kind"] for e in payload["events"]] == ["creak", "groan", "creak", "groan"]
    rows = (tmp_path / "e.csv").read_text().splitlines()
    assert rows[0].startswith("id,channel,kind") and len(rows) == 5


def test_cli_detect_bad_input(wav_run, tmp_path):
    runner = CliRunner()
    out = tmp_path / "never.csv"
    result = runner.invoke(cli, ["detect", str(wav_run), "--channel", "nope", "--csv", str(out)])
    assert result.exit_code == 1
    assert "unknown channel 'nope'" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not out.exists()
    result = runner.invoke(cli, ["detect", str(wav_run), "--cutoff", "-1"])
    assert result.exit_code == 2
    result = runner.invoke(cli, ["detect", str(wav_run), "--band", "300-100"])
    assert result.exit_code == 2
    result = runner.invoke(cli, ["detect", str(tmp_path / "missing.wav")])
    assert result.exit_code == 1 and "no such file" in result.output


def test_cli_detect_hdf5_one_event_over_channels(tmp_path):
    rng = np.random.default_rng(5)
    x = idle_signal(FS, rng)
    add_impulses(x, groan_times(0.2, 0.4, 70.0), 2.0)
    channels = [
        Channel("caliper", "acceleration", "g"),
        Channel("rotor", "acceleration", "g"),
        Channel("normal_force", "force", "N"),
    ]
    path = tmp_path / "sim.h5"
    write_hdf5_recording(path, np.column_stack([x, 0.5 * x, np.full(FS, 900.0)]), FS, channels)
    result = CliRunner().invoke(cli, ["detect", str(path), "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output)
    assert [e["channel"] for e in payload["events"]] == ["caliper+rotor"]
    assert payload["events"][0]["impulse_rate_hz"] == pytest.approx(70.0, rel=0.01)
    assert [d["channel"] for d in payload["events"][0]["detections"]] == ["caliper", "rotor"]
    assert {d["id"] for d in payload["events"][0]["detections"]} == {1}


def test_groan_filling_most_of_a_silent_record():
    # like a Case I simulation: stick-slip over 80 % of the record, exact zeros elsewhere
    x = np.zeros(int(2.5 * FS))
    times = groan_times(0.05, 1.95, 37.0)
    add_impulses(x, times, 2.0, freq_hz=300.0, tau_s=0.002)
    det = detect_events(recording(x))
    assert len(det.events) == 1
    ev = det.events[0]
    assert ev.kind == "groan" and ev.n_impulses == len(times)
    assert ev.impulse_rate_hz == pytest.approx(37.0, rel=0.01)
    assert abs(ev.start_s - 0.05) < 0.010


def test_slowly_ringing_creak_is_not_a_groan():
    # one impulse exciting a lightly damped 76 Hz mode: its same-polarity peaks
    # repeat at 76 Hz but each is smaller than the last (a free decay)
    x = idle_signal(2 * FS, np.random.default_rng(9))
    add_impulses(x, [0.5], 2.0, freq_hz=76.0, tau_s=0.05)
    det = detect_events(recording(x))
    assert len(det.events) == 1
    assert det.events[0].n_impulses >= 3  # the ring passes the spacing/ratio rules
    assert det.events[0].kind == "creak"
    assert classify([0.0, 0.013, 0.026], [1.0, 0.8, 0.6]) == ("creak", None)
    assert classify([0.0, 0.013, 0.026], [1.0, 1.02, 0.97])[0] == "groan"


def test_table_and_csv_list_each_channels_detection_under_one_id(tmp_path):
    rng = np.random.default_rng(5)
    x = idle_signal(FS, rng)
    add_impulses(x, groan_times(0.2, 0.4, 70.0), 2.0)
    channels = [Channel("caliper", "acceleration", "g"), Channel("rotor", "acceleration", "g")]
    path = tmp_path / "two.h5"
    write_hdf5_recording(path, np.column_stack([x, 0.5 * x]), FS, channels)
    csv_path = tmp_path / "ev.csv"
    result = CliRunner().invoke(cli, ["detect", str(path), "--csv", str(csv_path)])
    assert result.exit_code == 0, result.output
    assert "1 events (1 groan, 0 creak)" in result.output
    lines = result.output.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("  1  caliper+rotor"))
    assert lines[head + 1].split()[0] == "caliper" and lines[head + 2].split()[0] == "rotor"
    rows = csv_path.read_text().splitlines()
    assert [r.split(",")[:2] for r in rows[1:]] == [["1", "caliper"], ["1", "rotor"]]


def test_a_microphone_rated_off_its_lead_gets_a_note_naming_the_band():
    """On the bundled groan-run.wav the raw driver's-ear microphone follows the 25 Hz idle
    while the accelerometers rate the groans at 76 Hz: the table says so and what to do;
    with the band the microphone rates the stick-slip and the note is gone."""
    sample = str(SAMPLES / "groan-run.wav")
    raw = CliRunner().invoke(cli, ["detect", sample])
    assert raw.exit_code == 0, raw.output
    (note,) = [line for line in raw.output.splitlines() if line.startswith("note: ")]
    assert note.startswith("note: driver_ear rates groan 2, 4, 5 at 25.")
    assert "against 75.6-76.4 Hz on the lead channel" in note and "--band 50-250" in note
    banded = CliRunner().invoke(cli, ["detect", sample, "--band", "50-250"])
    assert banded.exit_code == 0 and "note: " not in banded.output
    accelerometers = CliRunner().invoke(
        cli, ["detect", sample, "--channel", "strut", "--channel", "caliper"]
    )
    assert accelerometers.exit_code == 0 and "note: " not in accelerometers.output
