"""SIGTERM mid-write leaves no output and no ``.part`` file, with one line and exit 143."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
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


class _Stopped(Exception):
    pass


@pytest.mark.parametrize("which", ["atomic_path", "atomic_outputs", "check_output_path"])
def test_a_signal_just_after_the_temporary_is_created_leaves_nothing(tmp_path, monkeypatch, which):
    """The race CI once hit: SIGTERM lands after mkstemp made the file, before it is recorded."""
    from groanmeter.io import atomic, outputs

    real_mkstemp = tempfile.mkstemp

    def mkstemp_then_signal(*args, **kwargs):
        made = real_mkstemp(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)  # pending until the signals are released
        return made

    def stop(signum, frame):
        raise _Stopped

    previous = signal.signal(signal.SIGTERM, stop)
    monkeypatch.setattr(tempfile, "mkstemp", mkstemp_then_signal)
    out = tmp_path / "out.png"
    try:
        with pytest.raises(_Stopped):
            if which == "check_output_path":
                outputs.check_output_path(out)
            else:
                opener = getattr(atomic, which)
                with opener(out) if which == "atomic_path" else opener(out, None):
                    pytest.fail("the signal must stop the command before it writes")
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert list(tmp_path.iterdir()) == []


def test_stop_signals_held_defers_the_signal_to_the_end_of_the_block():
    from groanmeter.signals import stop_signals_held

    seen = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with stop_signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert seen == []
        assert seen == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_loading_the_kernels_holds_the_stop_signals(monkeypatch):
    """A SIGTERM while numba loads machine code waits for the load (raised inside its
    ctypes callbacks it was lost and the process crashed with SIGSEGV)."""
    import contextlib
    import types

    from groanmeter.sim import fast

    order = []

    @contextlib.contextmanager
    def loading(*args):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        order.append("loaded")
        yield

    monkeypatch.setattr(fast, "_kernels", None)
    monkeypatch.setattr(fast, "event", types.SimpleNamespace(install_listener=loading))
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: order.append("signal"))
    try:
        fast.load_kernels()
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert order == ["loaded", "signal"]
