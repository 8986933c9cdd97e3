"""User effects in the fast solver: Python hooks against a compiled user kernel and a built-in.

All in one process, ratios against the built-in measured in the same run:

(a) ``simulate_fast`` on the Case I sample (gamma 300 N, beta 50, L 2 s), 1 s at
    48 kHz, best of 3 warm calls: no effect; the built-in ``stribeck`` (compiled
    kernel); the same Stribeck law through its Python hooks; the user effect of
    ``examples/compiled_effect.py`` (``rate_friction``) with its kernel, and through
    its Python hooks (``kernel = None``). The first call with the user kernel (its
    march compiled, once per process) is reported apart.
(b) With ``--diagnose REC``: ``groanmeter diagnose REC --effect-file F --candidate
    rate_friction`` with F the example file, with its kernel and without, each in a
    fresh copy of the bank cache (so the user effect's bank is built in the run, as
    on a user's first diagnosis), ``--jobs 2``; then once more with the bank cached.
    A run longer than ``--timeout`` (default 600 s) is stopped and reported as such.

    python benchmarks/user_effect_bench.py [--diagnose rec.wav] [--cache DIR] [--timeout S]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from groanmeter.effects.registry import load_effect_file
from groanmeter.effects.stribeck import Stribeck
from groanmeter.model.forcing import CaseI
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "compiled_effect.py"
FS_HZ = 48000.0
DURATION_S = 1.0


class PlainStribeck(Stribeck):
    """The built-in Stribeck law through its Python hooks."""

    name = "plain_stribeck"
    kernel = None


def case_i(effects) -> ModelSystem:
    p = ModelParams()
    forcing = CaseI(p.slip_line_force_n, gamma=300, beta=50, length_s=2.0)
    return ModelSystem(p, forcing, effects, duration_s=DURATION_S)


def best_of(effects, repeats: int = 3) -> tuple[float, str]:
    from groanmeter.sim.fast import simulate_fast

    times, path = [], ""
    for _ in range(repeats):
        started = time.process_time()
        result = simulate_fast(case_i(effects), fs_hz=FS_HZ)
        times.append(time.process_time() - started)
        path = result.quality["effects_path"]
    return min(times), path


def simulations() -> None:
    from groanmeter.sim.fast import load_kernels, simulate_fast

    load_kernels()
    (rate,) = load_effect_file(EXAMPLE)
    python_rate = type("RateFrictionPython", (rate,), {"name": "rate_friction_py", "kernel": None})
    started = time.process_time()
    simulate_fast(case_i([rate()]), fs_hz=FS_HZ)
    first = time.process_time() - started
    rows = [
        ("no effect", []),
        ("stribeck, built-in kernel", [Stribeck()]),
        ("stribeck, Python hooks", [PlainStribeck()]),
        ("rate_friction, user kernel", [rate()]),
        ("rate_friction, Python hooks", [python_rate()]),
    ]
    measured = [(name, *best_of(effects)) for name, effects in rows]
    builtin = measured[1][1]
    print(f"Case I, {DURATION_S:g} s simulated at {FS_HZ:g} Hz; CPU s, best of 3 warm calls")
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'run':32s} {'CPU s':>8s} {'/ built-in':>10s}  path")
    for name, cpu, path in measured:
        print(f"{name:32s} {cpu:8.4f} {cpu / builtin:10.2f}  {path}")
    print(f"first call with the user kernel (march compiled): {first:.2f} CPU s")


def diagnose_runs(recording: Path, cache: Path, timeout_s: float) -> None:
    source = EXAMPLE.read_text()
    python_source = source.replace("\n    kernel = rate_friction_forces\n", "\n    kernel = None\n")
    assert python_source != source, "the example no longer sets kernel = rate_friction_forces"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "python").mkdir()
        files = {
            "user kernel": EXAMPLE,
            "Python hooks": tmp / "python" / "compiled_effect.py",
        }
        files["Python hooks"].write_text(python_source)
        print(f"\ndiagnose {recording} --candidate rate_friction --jobs 2 (wall s)")
        for label, path in files.items():
            fresh = tmp / f"cache-{label.replace(' ', '-')}"
            shutil.copytree(cache, fresh)
            for run in ("bank built", "bank cached"):
                load = os.getloadavg()[0]
                started = time.perf_counter()
                process = subprocess.Popen(
                    [sys.executable, "-m", "groanmeter", "diagnose", str(recording),
                     "--effect-file", str(path), "--candidate", "rate_friction", "--json"],
                    stdout=subprocess.DEVNULL,
                    env={**os.environ, "GROANMETER_CACHE": str(fresh)},
                    start_new_session=True,
                )  # fmt: skip
                try:
                    status = process.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    os.killpg(process.pid, signal.SIGTERM)  # diagnose and its workers
                    process.wait()
                    print(f"{label:14s} {run:12s} > {timeout_s:.0f} s (stopped; load {load:.2f})")
                    break
                if status != 0:
                    raise SystemExit(f"diagnose failed with status {status}")
                wall = time.perf_counter() - started
                print(f"{label:14s} {run:12s} {wall:8.1f} s (load average {load:.2f} at start)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diagnose", type=Path, help="also time diagnose on this recording")
    parser.add_argument(
        "--cache",
        type=Path,
        default=Path(os.environ.get("GROANMETER_CACHE", Path.home() / ".cache" / "groanmeter")),
        help="bank cache to copy for the diagnose runs (its built-in banks are reused)",
    )
    parser.add_argument(
        "--timeout", type=float, default=600.0, help="stop a diagnose run after this many s"
    )
    args = parser.parse_args()
    simulations()
    if args.diagnose is not None:
        diagnose_runs(args.diagnose, args.cache, args.timeout)


if __name__ == "__main__":
    main()
