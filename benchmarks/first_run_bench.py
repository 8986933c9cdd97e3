"""First run after a fresh install: ``groanmeter simulate`` with an empty numba cache.

Runs ``groanmeter simulate --case I --duration 0.02 --json`` in fresh
subprocesses with ``NUMBA_CACHE_DIR`` pointed at a new empty directory, so
the first run compiles the fast solver's kernels as after ``pip install``
and the second loads them from that cache. Prints, per round, the wall time
of each process, the simulation time the command reports (``wall_time_s``)
and the kernel set-up time it reports separately (``quality.kernel_setup_s``
when present), the CPU time of each process (less sensitive to a loaded
machine than wall time), the ratio first / second, and the load average
before and after (timings on a shared machine are noisy: compare the ratio).

    python benchmarks/first_run_bench.py [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

COMMAND = ["simulate", "--case", "I", "--duration", "0.02", "--json"]


def run_once(cache_dir: str) -> dict:
    """One fresh ``groanmeter simulate`` process; its wall time and what it reports."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "groanmeter", *COMMAND], env=env, capture_output=True, text=True
    )
    wall_s = time.perf_counter() - started
    cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (cpu_after.ru_utime + cpu_after.ru_stime) - (cpu_before.ru_utime + cpu_before.ru_stime)
    if done.returncode != 0:
        raise SystemExit(f"groanmeter simulate failed:\n{done.stderr}")
    summary = json.loads(done.stdout)
    return {
        "process_s": wall_s,
        "cpu_s": cpu_s,
        "reported_s": summary["wall_time_s"],
        "setup_s": summary.get("quality", {}).get("kernel_setup_s"),
        "said_compiling": "compil" in done.stderr.lower(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2, help="Fresh caches to try (default 2).")
    args = parser.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("round  run     process s  CPU s  reported s  setup s  said 'compiling'")
    ratios = []
    for k in range(args.rounds):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache_dir:
            first, second = run_once(cache_dir), run_once(cache_dir)
        for name, run in (("first", first), ("second", second)):
            setup = "-" if run["setup_s"] is None else f"{run['setup_s']:.2f}"
            print(
                f"{k + 1:5d}  {name:6s}  {run['process_s']:9.2f}  {run['cpu_s']:5.2f}  "
                f"{run['reported_s']:10.3f}  {setup:>7s}  {run['said_compiling']}"
            )
        ratios.append(first["process_s"] / second["process_s"])
    print(f"first / second process time: {', '.join(f'{r:.1f}' for r in ratios)}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
