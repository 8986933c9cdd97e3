"""Ctrl-C and SIGTERM stop a parallel command at once, with no worker left and no partial output.

``groanmeter sweep`` and ``groanmeter batch`` run in a subprocess with two
worker processes on work that takes well over 10 s; once both workers have
burnt CPU time, the test sends SIGINT to the whole process group (what a
terminal's Ctrl-C does) or SIGTERM to the parent only (what ``kill`` does) and
measures how long the command takes to exit.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groanmeter.batch.store import open_campaign

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")

SAMPLES = Path(__file__).resolve().parents[1] / "data-samples"
CLI = [sys.executable, "-c", "from groanmeter.cli.main import cli; cli()", "-q"]
#: The promise is 2 s; a 2-core machine shared with other jobs gets 1 s more before we fail.
STOP_LIMIT_S = 3.0
#: CPU seconds each worker must have used before the signal: it is inside a task.
BUSY_CPU_S = 0.5


def _stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return text[text.rindex(")") + 2 :].split()  # fields from 3 (state) on


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields is not None and int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _cpu_s(pid: int) -> float:
    fields = _stat(pid)
    if fields is None:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _alive(pid: int) -> bool:
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt_when_busy(command: list[str], how: str, log: Path, n_workers: int = 2) -> float:
    """Start ``command``, signal it once its workers are busy; the seconds it took to exit.

    stderr goes to the file ``log``, not a pipe: orphaned workers would hold a pipe open.
    """
    with log.open("wb") as stderr:
        proc = subprocess.Popen(
            command,
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            # a job started in the background of a non-interactive shell (nohup ... &)
            # inherits SIGINT ignored, and Python then never raises KeyboardInterrupt
            preexec_fn=_default_sigint,
        )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            workers = _children(proc.pid)
            if len(workers) >= n_workers and all(_cpu_s(w) > BUSY_CPU_S for w in workers):
                break
            time.sleep(0.05)
        assert proc.poll() is None, f"finished before the signal: {log.read_text()}"
        assert len(workers) >= n_workers, "the worker processes never got busy"
        sent = time.monotonic()
        if how == "SIGINT":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        proc.wait(timeout=60)
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        survivors = [pid for pid in workers if _alive(pid)]
        for pid in survivors:  # orphans the command left: do not let them run on
            os.kill(pid, signal.SIGKILL)
    print(f"{how}: exited {elapsed:.2f} s after the signal, load {os.getloadavg()[0]:.2f}")
    assert survivors == [], "worker processes outlived the command"
    assert proc.returncode != 0
    assert "Traceback" not in log.read_text()
    return elapsed


def _leftovers(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".part")]


@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM"])
def test_sweep_stops_within_2_s(tmp_path, how):
    # 301 points of 40 s simulated (about 0.1 s of CPU each: 29 CPU-s in all, measured),
    # so the workers are still busy when the signal comes
    out = tmp_path / "out"
    out.mkdir()
    command = [
        *CLI, "sweep", "--case", "II", "--duration", "40", "--vary", "gamma=100:400:1",
        "--jobs", "2", "-o", str(out / "map.png"), "--data", str(out / "map.h5"),
    ]  # fmt: skip
    assert _interrupt_when_busy(command, how, tmp_path / "stderr.txt") < STOP_LIMIT_S
    assert list(out.iterdir()) == []


def _campaign(folder: Path, n: int) -> None:
    """``n`` copies of the groan sample with different sidecars (different keys), ~2 s each."""
    folder.mkdir()
    sidecar = (SAMPLES / "groan-run.json").read_text()
    for i in range(n):
        shutil.copy(SAMPLES / "groan-run.wav", folder / f"run{i}.wav")
        (folder / f"run{i}.json").write_text(sidecar.replace('"scale": 4.0', f'"scale": {4 + i}.0'))


@pytest.mark.parametrize("how", ["SIGINT", pytest.param("SIGTERM", marks=pytest.mark.slow)])
def test_batch_stops_within_2_s(tmp_path, how):
    data = tmp_path / "data"
    _campaign(data, 12)
    store = tmp_path / "out" / "campaign.h5"
    summary = tmp_path / "out" / "summary.json"
    command = [*CLI, "batch", str(data), "-j", "2", "-o", str(store), "--summary", str(summary)]
    assert _interrupt_when_busy(command, how, tmp_path / "stderr.txt") < STOP_LIMIT_S
    assert not summary.exists()
    assert _leftovers(tmp_path) == []
    if store.exists():  # the finished recordings are kept, the rest pending: a rerun resumes
        statuses = [r.status for r in open_campaign(store).recordings]
        assert len(statuses) == 12 and "pending" in statuses
