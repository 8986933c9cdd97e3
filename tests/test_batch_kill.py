"""A batch killed with SIGKILL at random moments, then rerun, ends identical to a clean run.

The killed process is the store's single writer, with campaign.h5 rebuilt
as often as allowed (``checkpoint_s=0``: every ~10 rebuild durations) so
kills land inside part and store writes; after every kill the store that
exists must open cleanly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_batch import make_campaign, slow_tiny_analysis, store_snapshot

from groanmeter.batch.executors import SerialExecutor
from groanmeter.batch.job import BatchJob, discover
from groanmeter.batch.run import run_batch
from groanmeter.batch.store import CampaignStore, open_campaign

TESTS_DIR = Path(__file__).parent
N_RECORDINGS = 16
SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_batch import slow_tiny_analysis
from groanmeter.batch.executors import make_executor
from groanmeter.batch.job import BatchJob, discover
from groanmeter.batch.run import run_batch
job = BatchJob(paths=discover([{data!r}]), analyze=slow_tiny_analysis)
with make_executor({jobs}) as executor:
    run_batch(job, {store!r}, executor, checkpoint_s=0.0)
"""


def _start(data: Path, store: Path, jobs: int) -> subprocess.Popen:
    code = SCRIPT.format(tests=str(TESTS_DIR), data=str(data), store=str(store), jobs=jobs)
    return subprocess.Popen(
        [sys.executable, "-c", code],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def _n_parts(store: CampaignStore) -> int:
    if not store.parts_dir.is_dir():
        return 0
    return sum(
        1 for p in store.parts_dir.iterdir() if p.suffix == ".h5" and not p.name.startswith(".")
    )


@pytest.mark.parametrize("jobs", [2, pytest.param(1, marks=pytest.mark.slow)])
def test_sigkill_then_rerun_equals_clean_run(tmp_path, jobs):
    data = tmp_path / "data"
    make_campaign(data, [1.0 if i % 3 else 0.0 for i in range(N_RECORDINGS)])
    clean = tmp_path / "clean.h5"
    run_batch(BatchJob(paths=discover([data]), analyze=slow_tiny_analysis), clean, SerialExecutor())

    store = CampaignStore(tmp_path / "killed" / "campaign.h5")
    kills = 0
    for target in (2, 6, 10):
        proc = _start(data, store.path, jobs)
        deadline = time.monotonic() + 60
        while _n_parts(store) < target and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        assert _n_parts(store) < N_RECORDINGS or proc.returncode == 0
        if store.path.exists():
            open_campaign(store.path)  # never corrupt, whatever the moment of the kill
    assert kills >= 2

    final = _start(data, store.path, jobs)
    _, stderr = final.communicate(timeout=120)
    assert final.returncode == 0, stderr.decode()
    assert store_snapshot(store.path) == store_snapshot(clean)
    leftovers = [p for p in store.path.parent.rglob(".*") if p.name.endswith(".part")]
    assert leftovers == []


@pytest.mark.slow
def test_cli_sigkill_then_rerun_equals_clean_run(tmp_path):
    """``groanmeter batch`` itself, real analysis, killed mid-way with SIGKILL, then rerun."""
    import shutil

    samples = Path(__file__).resolve().parents[1] / "data-samples"
    data = tmp_path / "data"
    data.mkdir()
    for i in range(8):
        stem = f"run{i}" if i % 2 else f"idle{i}"
        source = "groan-run" if i % 2 else "idle"
        shutil.copy(samples / f"{source}.wav", data / f"{stem}.wav")
        # a different sidecar per copy: different content hash, different results
        meta = (
            (samples / f"{source}.json").read_text().replace('"scale": 4.0', f'"scale": {4 + i}.0')
        )
        (data / f"{stem}.json").write_text(meta)
    cli = "from groanmeter.cli.main import cli; cli()"
    command = [sys.executable, "-c", cli, "-q", "batch", str(data), "-j", "2"]
    clean = subprocess.run([*command, "-o", str(tmp_path / "clean.h5")], capture_output=True)
    assert clean.returncode == 0, clean.stderr.decode()

    store = CampaignStore(tmp_path / "killed.h5")
    proc = subprocess.Popen(
        [*command, "-o", str(store.path)], start_new_session=True, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    while _n_parts(store) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "batch finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 3 <= _n_parts(store) < 8
    rerun = subprocess.run([*command, "-o", str(store.path), "--json"], capture_output=True)
    assert rerun.returncode == 0, rerun.stderr.decode()
    assert store_snapshot(store.path) == store_snapshot(tmp_path / "clean.h5")
