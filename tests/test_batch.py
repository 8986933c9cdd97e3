"""Batch machinery: discovery, keys, store, executors, resume, isolation, gate, stats.

The per-recording analysis is injected (:func:`tiny_analysis`) so these
tests check the machinery, not the analysis library; ``test_batch_cli.py``
runs the real analysis end to end.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from groanmeter.batch.executors import ProcessExecutor, SerialExecutor, make_executor
from groanmeter.batch.gate import Condition, Gate
from groanmeter.batch.job import (
    AnalysisSettings,
    BatchJob,
    RecordingResult,
    content_hash,
    discover,
    settings_hash,
)
from groanmeter.batch.run import run_batch
from groanmeter.batch.stats import campaign_stats, event_rows, known_names
from groanmeter.batch.store import CampaignStore, open_campaign, read_table, write_table
from groanmeter.errors import GroanmeterError
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.io.recording import Channel

FS_HZ = 2000.0
BURST_LEVEL = 0.5


# -- helpers shared with the other test_batch_* modules ---------------------------
def tiny_analysis(recording, settings: AnalysisSettings) -> RecordingResult:
    """One event where |x| of the first channel exceeds BURST_LEVEL; Q metrics of it."""
    name = recording.channels[0].name
    x = recording.read(0)
    fs = recording.sample_rate_hz
    if settings.band_hz is not None:
        x = x * settings.band_hz[1] / (settings.band_hz[1] + 1.0)
    events, metrics = [], []
    above = np.flatnonzero(np.abs(x) > BURST_LEVEL)
    if above.size:
        seg = x[above[0] : above[-1] + 1]
        q4 = float(np.sum(seg**2) / fs)
        n_impulses = int(above.size)
        events.append(
            {
                "id": 1,
                "channel": name,
                "kind": "groan" if n_impulses >= 3 else "creak",
                "start_s": above[0] / fs,
                "end_s": above[-1] / fs,
                "duration_s": (above[-1] - above[0]) / fs,
                "n_impulses": n_impulses,
                "impulse_rate_hz": 76.0 if n_impulses >= 3 else None,
                "peak_abs": float(np.max(np.abs(seg))),
            }
        )
        metrics.append(
            {
                "event_id": 1,
                "channel": name,
                "unit": "g",
                "Q1": float(np.ptp(seg)),
                "Q4": q4,
                "sqrt_Q4": math.sqrt(q4),
            }
        )
    metrics.append({"event_id": None, "channel": name, "unit": "g", "Q1": float(np.ptp(x))})
    return RecordingResult(
        tables={"events": events, "metrics": metrics, "spectrum": []},
        arrays={"head": x[:16]},
        attrs={"sample_rate_hz": fs, "duration_s": recording.duration_s},
    )


def slow_tiny_analysis(recording, settings: AnalysisSettings) -> RecordingResult:
    """:func:`tiny_analysis` taking long enough for a kill to land mid-run."""
    time.sleep(0.08)
    return tiny_analysis(recording, settings)


def dying_analysis(recording, settings: AnalysisSettings) -> RecordingResult:
    """:func:`tiny_analysis`, but the worker process dies on files named ``die*``."""
    if recording.path.name.startswith("die"):
        os._exit(1)
    return tiny_analysis(recording, settings)


def make_recording(path: Path, burst_amplitude: float, n_samples: int = 4000) -> Path:
    """An HDF5 recording with a burst of ``burst_amplitude`` in its middle (0: none)."""
    rng = np.random.default_rng(abs(hash(path.name)) % 2**32)
    x = 0.01 * rng.standard_normal(n_samples)
    mid = n_samples // 2
    x[mid : mid + 200] += burst_amplitude * np.sin(np.arange(200) * 0.5)
    write_hdf5_recording(path, x[:, None], FS_HZ, [Channel("caliper", "acceleration", "g")])
    return path


def make_campaign(folder: Path, amplitudes: list[float]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return [make_recording(folder / f"run{i:03d}.h5", a) for i, a in enumerate(amplitudes)]


def store_snapshot(path: Path) -> dict:
    """Every group/dataset path with its attributes and data, for equality checks."""
    out = {}
    with h5py.File(path, "r") as fh:
        out["/"] = ({k: _plain(v) for k, v in fh.attrs.items()}, None)

        def visit(name, item):
            attrs = {k: _plain(v) for k, v in item.attrs.items()}
            data = _plain(item[()]) if isinstance(item, h5py.Dataset) else None
            out[name] = (attrs, data)

        fh.visititems(visit)
    return out


def assert_same_store(a: Path, b: Path, rel: float = 1e-12) -> None:
    """Stores equal in structure, attributes and strings; floats to ``rel``.

    Worker processes of different executors may differ in BLAS threading
    (Dask sets one thread per worker), which changes float sums in the last
    bits; results in the same setup are compared exactly instead.
    """
    snap_a, snap_b = store_snapshot(a), store_snapshot(b)
    assert snap_a.keys() == snap_b.keys()
    for key in snap_a:
        assert snap_a[key][0] == snap_b[key][0], key
        _assert_close(snap_a[key][1], snap_b[key][1], rel, key)


def _assert_close(a, b, rel: float, key: str) -> None:
    """Numeric data equal to ``rel`` (NaN == NaN); anything else (None, strings) exactly."""
    try:
        a_num, b_num = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        assert a == b, key
        return
    np.testing.assert_allclose(a_num, b_num, rtol=rel, atol=0, equal_nan=True, err_msg=key)


def _plain(value):
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


# -- discovery and keys -----------------------------------------------------------
def test_discover_folders_globs_and_exclusions(tmp_path):
    make_campaign(tmp_path / "a" / "deep", [1.0])
    make_recording(tmp_path / "a" / "top.h5", 0.0)
    (tmp_path / "a" / "top.json").write_text("{}")
    (tmp_path / "a" / "notes.txt").write_text("not a recording")
    (tmp_path / "a" / ".hidden.h5").write_text("temp")
    store = CampaignStore(tmp_path / "a" / "campaign.h5")
    store.parts_dir.mkdir()
    make_recording(store.parts_dir / "part.h5", 0.0)
    make_recording(store.path, 0.0)
    found = discover([tmp_path / "a"], exclude=[store.path, store.parts_dir])
    assert [p.name for p in found] == ["run000.h5", "top.h5"]
    other_run = tmp_path / "a" / "deep" / "old.h5"
    run_batch(BatchJob(paths=[found[0]], analyze=tiny_analysis), other_run, SerialExecutor())
    again = discover([tmp_path / "a"], exclude=[store.path])  # old.h5 and its parts skipped
    assert [p.name for p in again] == ["run000.h5", "top.h5"]
    globbed = discover([str(tmp_path / "a" / "**" / "*.h5")], exclude=[store.path, store.parts_dir])
    assert sorted(p.name for p in globbed) == ["run000.h5", "top.h5"]
    explicit = discover([tmp_path / "a" / "notes.txt"])
    assert [p.name for p in explicit] == ["notes.txt"]
    with pytest.raises(GroanmeterError, match="no such file"):
        discover([tmp_path / "missing*.wav"])


def test_keys_follow_content_sidecar_and_settings(tmp_path):
    path = make_recording(tmp_path / "r.h5", 1.0)
    first = content_hash(path)
    path.with_suffix(".json").write_text('{"note": 1}')
    assert content_hash(path) != first
    base = settings_hash(AnalysisSettings(), tiny_analysis)
    assert settings_hash(AnalysisSettings(band_hz=(50, 250)), tiny_analysis) != base
    assert settings_hash(AnalysisSettings(), slow_tiny_analysis) != base
    assert settings_hash(AnalysisSettings(), tiny_analysis) == base
    with pytest.raises(GroanmeterError, match="band_hz"):
        AnalysisSettings(band_hz=(250, 50))
    with pytest.raises(GroanmeterError, match="unknown analysis setting"):
        AnalysisSettings.from_dict({"bnad_hz": [1, 2]})


def test_table_round_trip_keeps_types_and_none(tmp_path):
    rows = [
        {"i": 1, "f": 0.5, "s": "groan", "b": True, "n": None},
        {"i": None, "f": None, "s": None, "b": False, "n": None, "extra": 2.5},
        {"i": 3, "f": float("nan"), "s": "creak", "b": None, "n": None},
    ]
    with h5py.File(tmp_path / "t.h5", "w") as fh:
        write_table(fh, "t", rows)
        write_table(fh, "empty", [])
    with h5py.File(tmp_path / "t.h5", "r") as fh:
        back = read_table(fh["t"])
        assert read_table(fh["empty"]) == []
    assert back[0] == {"i": 1, "f": 0.5, "s": "groan", "b": True, "n": None, "extra": None}
    assert back[1]["i"] is None and back[1]["s"] is None and back[1]["extra"] == 2.5
    assert isinstance(back[2]["i"], int) and math.isnan(back[2]["f"]) and back[2]["b"] is None


# -- running, resuming, isolation ---------------------------------------------------
def test_serial_run_then_rerun_skips_done_and_reruns_changed(tmp_path):
    paths = make_campaign(tmp_path / "data", [1.0, 0.0, 2.0])
    job = BatchJob(paths=paths, analyze=tiny_analysis)
    store_path = tmp_path / "campaign.h5"
    run = run_batch(job, store_path, SerialExecutor())
    assert [e.status for e in run.entries] == ["ok"] * 3
    assert len(run.outcomes) == 3 and run.n_skipped == 0
    campaign = open_campaign(store_path)
    assert [Path(r.path).name for r in campaign.recordings] == [
        "run000.h5",
        "run001.h5",
        "run002.h5",
    ]
    assert len(campaign.recordings[0].table("events")) == 1
    assert campaign.recordings[1].table("events") == []
    snapshot = store_snapshot(store_path)

    skipped: list[int] = []
    again = run_batch(job, store_path, SerialExecutor(), on_skipped=skipped.append)
    assert again.outcomes == [] and again.n_skipped == 3 and skipped == [3]
    assert store_snapshot(store_path) == snapshot

    make_recording(paths[1], 3.0)
    changed = run_batch(job, store_path, SerialExecutor())
    assert [Path(o.path).name for o in changed.outcomes] == ["run001.h5"]
    assert len(open_campaign(store_path).recordings[1].table("events")) == 1

    other = BatchJob(
        paths=paths, settings=AnalysisSettings(band_hz=(50, 250)), analyze=tiny_analysis
    )
    assert len(run_batch(other, store_path, SerialExecutor()).outcomes) == 3


def test_bad_files_are_isolated_listed_and_retried(tmp_path):
    paths = make_campaign(tmp_path / "data", [1.0, 1.0])
    bad_wav = tmp_path / "data" / "broken.wav"
    bad_wav.write_bytes(b"RIFF....not a wav at all")
    empty_h5 = tmp_path / "data" / "empty.h5"
    with h5py.File(empty_h5, "w") as fh:
        fh.attrs["sample_rate"] = FS_HZ
    all_paths = discover([tmp_path / "data"])
    run = run_batch(
        BatchJob(paths=all_paths, analyze=tiny_analysis), tmp_path / "c.h5", SerialExecutor()
    )
    status = {Path(e.path).name: e for e in run.entries}
    assert status["run000.h5"].status == status["run001.h5"].status == "ok"
    for name in ("broken.wav", "empty.h5"):
        assert status[name].status == "failed"
        assert name in status[name].error and "\n" not in status[name].error
    campaign = open_campaign(tmp_path / "c.h5")
    assert {Path(r.path).name for r in campaign.failed} == {"broken.wav", "empty.h5"}
    rerun = run_batch(
        BatchJob(paths=all_paths, analyze=tiny_analysis), tmp_path / "c.h5", SerialExecutor()
    )
    assert sorted(Path(o.path).name for o in rerun.outcomes) == ["broken.wav", "empty.h5"]
    assert paths[0] in all_paths


def test_fail_fast_stops_and_lists_pending(tmp_path):
    paths = make_campaign(tmp_path / "data", [1.0, 1.0, 1.0])
    bad = tmp_path / "data" / "a_bad.wav"
    bad.write_bytes(b"junk")
    job = BatchJob(paths=[bad, *paths], analyze=tiny_analysis)
    run = run_batch(job, tmp_path / "c.h5", SerialExecutor(), fail_fast=True)
    assert run.stopped_early
    assert [e.status for e in run.entries] == ["failed", "pending", "pending", "pending"]
    assert open_campaign(tmp_path / "c.h5").attrs["n_pending"] == 3


def test_process_executor_matches_serial(tmp_path):
    paths = make_campaign(tmp_path / "data", [1.0, 0.0, 2.0, 0.7, 0.0, 1.5])
    job = BatchJob(paths=paths, analyze=tiny_analysis)
    run_batch(job, tmp_path / "serial.h5", SerialExecutor())
    with ProcessExecutor(2) as executor:
        run = run_batch(job, tmp_path / "procs.h5", executor)
    assert len({o.worker_pid for o in run.outcomes}) >= 1
    assert all(o.worker_peak_rss_bytes > 0 for o in run.outcomes)
    assert store_snapshot(tmp_path / "serial.h5") == store_snapshot(tmp_path / "procs.h5")


def test_make_executor_choices():
    assert isinstance(make_executor(1), SerialExecutor)
    with make_executor(3) as executor:
        assert isinstance(executor, ProcessExecutor) and executor.n_workers == 3
    with pytest.raises(GroanmeterError, match="jobs"):
        make_executor(0)


def test_store_write_is_atomic_when_a_part_is_missing(tmp_path):
    paths = make_campaign(tmp_path / "data", [1.0, 1.0])
    store_path = tmp_path / "c.h5"
    run_batch(BatchJob(paths=paths, analyze=tiny_analysis), store_path, SerialExecutor())
    before = store_snapshot(store_path)
    store = CampaignStore(store_path)
    part = next(store.parts_dir.iterdir())
    part.write_bytes(b"corrupted part")
    with pytest.raises(GroanmeterError, match="unreadable result part"):
        store.write(_entries(store_path), settings={}, settings_hash="")
    assert store_snapshot(store_path) == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]


def lock_is_free(store: CampaignStore) -> bool:
    """Whether a new open file description could take the store's flock now."""
    fd = os.open(store.lock_path, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


def lock_frees_within(store: CampaignStore, timeout_s: float) -> bool:
    """Whether the store's flock becomes free within ``timeout_s``.

    A worker forked while the lock was held closes its copy in its after-fork
    hook, which runs when the child is first scheduled; on a loaded machine
    that can come after the parent has left the lock (a CI run saw it).
    """
    deadline = time.monotonic() + timeout_s
    while not lock_is_free(store):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_store_lock_is_exclusive_and_not_kept_by_forked_workers(tmp_path):
    store = CampaignStore(tmp_path / "out" / "c.h5")
    with ProcessExecutor(2) as executor:
        with store.lock():
            assert not lock_is_free(store)
            with pytest.raises(GroanmeterError) as exc_info:
                with CampaignStore(store.path).lock():
                    pytest.fail("a second holder got the lock")
            message = str(exc_info.value)
            assert message.startswith(f"{store.path}: another groanmeter batch run holds")
            assert "\n" not in message
            # forks worker processes that outlive the lock, as a killed run's orphans do
            assert sorted(executor.map_unordered(abs, [-1, -2, -3])) == [1, 2, 3]
        assert lock_frees_within(store, timeout_s=10.0)  # the workers are still alive
    assert not store.path.exists() and not store.parts_dir.exists()


def test_store_lock_of_a_killed_process_does_not_block(tmp_path):
    store = CampaignStore(tmp_path / "c.h5")
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from groanmeter.batch.store import CampaignStore\n"
            "with CampaignStore(sys.argv[1]).lock():\n"
            "    print('locked', flush=True)\n"
            "    time.sleep(60)\n",
            str(store.path),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(GroanmeterError, match="another groanmeter batch run holds"):
            with store.lock():
                pass
    finally:
        holder.kill()
        holder.wait()
    with store.lock():
        assert not lock_is_free(store)


def _entries(store_path: Path):
    from groanmeter.batch.store import StoreEntry

    campaign = open_campaign(store_path)
    return [
        StoreEntry(r.path, r.attrs["key"], r.attrs["content_hash"], r.status)
        for r in campaign.recordings
    ]


def test_open_campaign_rejects_other_files(tmp_path):
    path = make_recording(tmp_path / "r.h5", 1.0)
    with pytest.raises(GroanmeterError, match="not a groanmeter campaign store"):
        open_campaign(path)


# -- gate -----------------------------------------------------------------------------
ROW = {"sqrt_Q4": 0.41, "Q1": 2.0, "kind": "groan", "fundamental_hz": None, "n_impulses": 12}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("sqrt_Q4 > 0.3", True),
        ("sqrt_Q4 <= 0.3", False),
        ("sqrt_Q4 > 0.3 and Q1 < 1", False),
        ("sqrt_Q4 > 0.3 and Q1 < 1 or kind == 'groan'", True),
        ("sqrt_Q4 > 0.5 or (Q1 >= 2 and not n_impulses != 12)", True),
        ('kind == "creak"', False),
        ("fundamental_hz > 0", False),
        ("not fundamental_hz > 0", True),
        ("Q1 > -1e-3", True),
        ("sqrt_Q4 > 3E-1 AND kind != 'creak'", True),
    ],
)
def test_gate_expressions(text, expected):
    assert Condition.parse(text)(ROW) is expected


@pytest.mark.parametrize(
    "text",
    [
        "",
        "sqrt_Q4 >",
        "sqrt_Q4",
        "__import__('os').system('true')",
        "sqrt_Q4 > 0.3 ;",
        "(Q1 > 1",
        "Q1 > 1 and 2",
        "a.b.c > 1",
        ".b > 1",
    ],
)
def test_gate_rejects_bad_expressions(text):
    # the library names the condition, not the CLI flag (the CLI adds --fail-if)
    with pytest.raises(GroanmeterError, match="^condition "):
        Condition.parse(text)


def test_gate_lists_offending_events_and_unknown_names():
    rows = [
        {"recording": "a.wav", "event_id": 1, "channel": "caliper", "sqrt_Q4": 0.2},
        {"recording": "a.wav", "event_id": 2, "channel": "caliper", "sqrt_Q4": 0.35},
        {"recording": "b.wav", "event_id": 1, "channel": "strut", "sqrt_Q4": None},
    ]
    violations = Gate(["sqrt_Q4 > 0.3"]).check(rows, known_names(rows))
    assert [(v.recording, v.event_id, v.channels) for v in violations] == [
        ("a.wav", 2, ("caliper",))
    ]
    assert violations[0].values == {"caliper": {"sqrt_Q4": 0.35}}
    assert "caliper sqrt_Q4=0.35" in violations[0].line()
    with pytest.raises(GroanmeterError, match="unknown name"):
        Gate(["sqrt_q4 > 0.3"]).check(rows, known_names(rows))
    assert Gate(["fundamental_hz > 100"]).check([], []) == []


def test_gate_channel_qualified_names_read_one_channel_of_the_event():
    """caliper.sqrt_Q4 holds the caliper (g) to a limit, not the microphone (Pa)."""
    rows = [
        {"recording": "a.wav", "event_id": 1, "channel": "caliper", "sqrt_Q4": 0.2},
        {"recording": "a.wav", "event_id": 1, "channel": "driver_ear", "sqrt_Q4": 5.0},
        {"recording": "a.wav", "event_id": 2, "channel": "Caliper", "sqrt_Q4": 0.4},
        {"recording": "a.wav", "event_id": 2, "channel": "driver_ear", "sqrt_Q4": 0.1},
        {"recording": "b.wav", "event_id": 2, "channel": "driver_ear", "sqrt_Q4": 9.0},
    ]
    known = known_names(rows)
    # a plain name mixes units: the microphone's 5 Pa s^0.5 and 9 trip a 0.3 g limit
    plain = Gate(["sqrt_Q4 > 0.3"]).check(rows, known)
    assert [(v.recording, v.event_id, v.channels) for v in plain] == [
        ("a.wav", 1, ("driver_ear",)),
        ("a.wav", 2, ("Caliper",)),
        ("b.wav", 2, ("driver_ear",)),
    ]
    # qualified: one verdict per event, on the caliper only (matched case-insensitively)
    (only,) = Gate(["CALIPER.sqrt_Q4 > 0.3"]).check(rows, known)
    assert (only.recording, only.event_id, only.channels) == ("a.wav", 2, ("CALIPER",))
    assert only.values == {"CALIPER": {"CALIPER.sqrt_Q4": 0.4}}
    assert "CALIPER.sqrt_Q4=0.4" in only.line()
    both = Gate(["caliper.sqrt_Q4 > 0.3 and driver_ear.sqrt_Q4 < 1"]).check(rows, known)
    assert [(v.event_id, v.channels) for v in both] == [(2, ("caliper+driver_ear",))]
    # mixed: per row, the qualified term read from the same event
    mixed = Gate(["sqrt_Q4 < 0.15 and caliper.sqrt_Q4 > 0.3"]).check(rows, known)
    assert [(v.event_id, v.channels) for v in mixed] == [(2, ("driver_ear",))]
    with pytest.raises(GroanmeterError, match="no channel 'calipr' in the campaign"):
        Gate(["calipr.sqrt_Q4 > 0.3"]).check(rows, known)
    with pytest.raises(GroanmeterError, match=r"unknown name\(s\) caliper.sqrtQ4"):
        Gate(["caliper.sqrtQ4 > 0.3"]).check(rows, known)
    assert Gate(["caliper.sqrt_Q4 > 0.3"]).check([], []) == []  # no events: nothing to read


def test_gate_reports_an_event_once_whichever_channels_trip():
    rows = [
        {"recording": "a.wav", "event_id": 3, "channel": c, "sqrt_Q4": v}
        for c, v in (("strut", 0.4), ("caliper", 0.6), ("wheel_arch", 0.1))
    ]
    (violation,) = Gate(["sqrt_Q4 > 0.3"]).check(rows, known_names(rows))
    assert violation.event_id == 3 and violation.channels == ("strut", "caliper")
    assert violation.line() == (
        "a.wav: event 3: strut sqrt_Q4=0.4; caliper sqrt_Q4=0.6 (fail-if sqrt_Q4 > 0.3)"
    )


# -- statistics -------------------------------------------------------------------------
def test_campaign_stats_occurrence_and_history(tmp_path):
    amplitudes = [1.0, 0.0, 2.0, 0.0]
    paths = make_campaign(tmp_path / "data", amplitudes)
    run_batch(BatchJob(paths=paths, analyze=tiny_analysis), tmp_path / "c.h5", SerialExecutor())
    campaign = open_campaign(tmp_path / "c.h5")
    rows = event_rows(campaign)
    assert [r["recording_index"] for r in rows] == [0, 2]
    assert all(r["kind"] == "groan" and r["channel"] == "caliper" for r in rows)
    stats = campaign_stats(campaign)
    assert stats.occurrence["fraction_of_recordings"] == pytest.approx(0.5)
    assert stats.occurrence["fraction_of_releases"] == pytest.approx(1.0)
    assert stats.severity == {"metric": "sqrt_Q4", "channel": "caliper", "unit": "g s^0.5"}
    assert [h["recording_index"] for h in stats.history] == [0, 2]
    assert stats.history[1]["severity"] > stats.history[0]["severity"]
    per_procedure = campaign_stats(campaign, releases_per_recording=10)
    assert per_procedure.occurrence["fraction_of_releases"] == pytest.approx(2 / 40)
    assert stats.distributions["severity"]["count"] == 2
    json.dumps(stats.to_dict(), allow_nan=False)
    with pytest.raises(GroanmeterError, match="unknown severity metric"):
        campaign_stats(campaign, metric="Q9")


def test_report_of_a_campaign_without_events_or_successes(tmp_path):
    from groanmeter.batch.report import render_html, write_summary

    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"junk")
    quiet = make_recording(tmp_path / "quiet.h5", 0.0)
    run_batch(
        BatchJob(paths=[bad, quiet], analyze=tiny_analysis), tmp_path / "c.h5", SerialExecutor()
    )
    stats = campaign_stats(open_campaign(tmp_path / "c.h5"))
    assert stats.totals["n_failed"] == 1 and stats.totals["n_events"] == 0
    assert stats.occurrence["fraction_of_recordings"] == 0.0
    assert stats.occurrence["fraction_of_releases"] is None
    document = render_html(stats, title="empty")
    assert document.count("data:image/png;base64,") == 3 and "bad.wav" in document
    write_summary(tmp_path / "s.json", stats, [])
    assert json.loads((tmp_path / "s.json").read_text())["totals"]["n_ok"] == 1


def test_dead_worker_is_one_error_and_finished_results_are_kept(tmp_path):
    paths = make_campaign(tmp_path / "data", [1.0, 1.0, 1.0])
    dying = make_recording(tmp_path / "data" / "die.h5", 1.0)
    job = BatchJob(paths=[*paths, dying], analyze=dying_analysis)
    with pytest.raises(GroanmeterError, match="worker process died.*rerun to resume"):
        with ProcessExecutor(1) as executor:
            run_batch(job, tmp_path / "c.h5", executor)
    stored = open_campaign(tmp_path / "c.h5")
    assert [r.status for r in stored.recordings] == ["ok", "ok", "ok", "pending"]


def test_default_analysis_handles_one_sample_events_at_the_record_end():
    from groanmeter.batch.analysis import analyze_recording, spectrum_window
    from groanmeter.io import ArrayRecording

    fs = 48000
    x = 0.001 * np.random.default_rng(1).standard_normal(3 * fs)
    x[100000], x[-1] = 0.9, 1.0  # two single-sample spikes, the last at the end
    rec = ArrayRecording(x, fs, [Channel("caliper", "acceleration", "g")])
    assert spectrum_window(rec, 2.99, 2.995) == (2.0, 3.0)
    result = analyze_recording(rec, AnalysisSettings())
    assert len(result.tables["events"]) == 2
    assert len(result.tables["spectrum"]) == 2
    assert result.arrays["events_impulse_offsets"].tolist()[0] == 0
