"""SIGTERM mid-write leaves no output and no ``.part`` file, with one line and exit 143."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import soundfile

from groanmeter.cli.main import EXIT_TERMINATED


def _wait_for(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_sigterm_while_a_figure_is_written_removes_the_temporary(tmp_path):
    path = tmp_path / "long.wav"
    rng = np.random.default_rng(0)
    soundfile.write(str(path), 0.1 * rng.standard_normal((16000 * 20, 16)), 16000, "FLOAT")
    out = tmp_path / "long.png"
    proc = subprocess.Popen(
        [sys.executable, "-m", "groanmeter", "plot", str(path), "-o", str(out), "--no-events"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # the figure is being saved into its temporary file: terminate now
        assert _wait_for(lambda: list(tmp_path.glob(".long.png.*.part")), 120.0)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == EXIT_TERMINATED == 143
    lines = [line for line in stderr.splitlines() if not line.startswith("groanmeter:")]
    assert lines == ["Error: terminated by SIGTERM; no partial output left"], stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.wav"]


def test_sigterm_during_a_simulation_writes_nothing(tmp_path):
    out = tmp_path / "sim.h5"
    wav = tmp_path / "sim.wav"
    proc = subprocess.Popen(
        [
            *(sys.executable, "-m", "groanmeter", "-v", "simulate", "--duration", "60"),
            *("-o", str(out), "--wav", str(wav)),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stderr.readline()  # "simulating 60 s ...": the command has started
        assert "simulating" in first, first
        time.sleep(0.5)  # compiling or simulating: 60 s of model time takes far longer
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == EXIT_TERMINATED, stderr
    assert "terminated by SIGTERM" in stderr and "Traceback" not in stderr
    assert list(tmp_path.iterdir()) == []
