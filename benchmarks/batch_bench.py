"""Batch benchmark: throughput of ``groanmeter batch`` with 1 and 2 worker processes.

Writes a synthetic campaign to a temporary directory: ``--n`` recordings of
``--duration-s`` (default 100 x 60 s), 48 kHz, 16-bit PCM WAV with JSON
sidecar, strut and caliper accelerometers (g) and a wheel-arch microphone
(Pa): engine idle (24 Hz firing, orders 2-4, noise) everywhere, and in every
``--groan-every``-th recording three groan events (stick-slip impulses at
~76 Hz exciting a decaying 400 Hz resonance, 0.8-1.6 s) and one creak.

Then runs the real batch (detect + metrics + event spectra, the default
analysis) into a fresh store once per worker count, with
:func:`groanmeter.batch.run.run_batch` (what the CLI calls) on local worker
processes (also for 1 worker, so every run has the same overheads), and reports
recordings/min, the speed-up against 1 worker (the baseline, same process,
same files) and the peak RSS of each worker process (``ru_maxrss``, includes
the interpreter and imports). ``cpus_used`` is the workers' CPU time over
the wall time: on a machine shared with other jobs it shows how much CPU the
workers actually got (the speed-up cannot exceed it).

Usage::

    python benchmarks/batch_bench.py                    # 100 x 60 s, 1 and 2 workers
    python benchmarks/batch_bench.py --n 20 --duration-s 20 --json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

# As groanmeter.cli.batch does: parallel over recordings, one BLAS thread each.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from groanmeter.batch.executors import ProcessExecutor  # noqa: E402
from groanmeter.batch.job import BatchJob, discover  # noqa: E402
from groanmeter.batch.run import run_batch  # noqa: E402
from groanmeter.batch.store import open_campaign  # noqa: E402
from groanmeter.io.recording import Channel  # noqa: E402
from groanmeter.io.soundfile_reader import write_soundfile  # noqa: E402

FS_HZ = 48000
FIRING_HZ = 24.0
STICK_SLIP_HZ = 76.0
RESONANCE_HZ = 400.0
RESONANCE_DECAY_S = 0.004
IDLE_G = 0.02
NOISE_G = 0.004
GROAN_PEAK_G = 1.2
CREAK_PEAK_G = 0.9
MIC_PER_G = 0.4
CHANNELS = [
    Channel("strut", "acceleration", "g", scale=4.0),
    Channel("caliper", "acceleration", "g", scale=8.0),
    Channel("wheel_arch", "sound_pressure", "Pa", scale=4.0),
]
CHANNEL_GAIN = (0.6, 1.0, MIC_PER_G)


def _pulse(n: int) -> np.ndarray:
    t = np.arange(n) / FS_HZ
    return np.exp(-t / RESONANCE_DECAY_S) * np.sin(2 * np.pi * RESONANCE_HZ * t)


def synth_recording(index: int, duration_s: float, groan: bool) -> np.ndarray:
    """(n, 3) samples in physical units for recording ``index``."""
    rng = np.random.default_rng(index)
    n = int(duration_s * FS_HZ)
    t = np.arange(n) / FS_HZ
    idle = sum(IDLE_G / k * np.sin(2 * np.pi * k * FIRING_HZ * t + k) for k in range(1, 5))
    pulses = np.zeros(n)
    if groan:
        starts = np.sort(rng.uniform(1.0, duration_s - 3.0, size=4))
        for j, start in enumerate(starts):
            length = rng.uniform(0.8, 1.6) if j < 3 else 0.0
            rate = STICK_SLIP_HZ * rng.uniform(0.98, 1.02)
            times = np.arange(start, start + length + 1e-9, 1.0 / rate)
            peak = GROAN_PEAK_G if j < 3 else CREAK_PEAK_G
            for k in np.round(times * FS_HZ).astype(int):
                pulses[k] = peak * rng.uniform(0.9, 1.1)
    shape = _pulse(int(10 * RESONANCE_DECAY_S * FS_HZ))
    response = signal.fftconvolve(pulses, shape)[:n]
    columns = [gain * (idle + response) + NOISE_G * rng.standard_normal(n) for gain in CHANNEL_GAIN]
    return np.stack(columns, axis=1)


def write_campaign(folder: Path, n: int, duration_s: float, groan_every: int) -> None:
    for i in range(n):
        data = synth_recording(i, duration_s, groan=i % groan_every == 0)
        write_soundfile(folder / f"run{i:04d}.wav", data, FS_HZ, CHANNELS, subtype="PCM_16")


def run(folder: Path, workers: int, store: Path, own_sessions: bool) -> dict:
    job = BatchJob(paths=discover([folder]))
    started = time.perf_counter()
    with ProcessExecutor(workers, initializer=os.setsid if own_sessions else None) as executor:
        result = run_batch(job, store, executor)
    elapsed = time.perf_counter() - started
    peak_by_pid: dict[int, int] = {}
    for o in result.outcomes:
        peak_by_pid[o.worker_pid] = max(peak_by_pid.get(o.worker_pid, 0), o.worker_peak_rss_bytes)
    return {
        "workers": workers,
        "own_sessions": own_sessions,
        "recordings": len(result.entries),
        "failed": len(result.failed),
        "elapsed_s": elapsed,
        "recordings_per_min": 60.0 * len(result.entries) / elapsed,
        "worker_cpu_s": sum(o.cpu_s for o in result.outcomes),
        "cpus_used": sum(o.cpu_s for o in result.outcomes) / elapsed,
        "load_average_1min": os.getloadavg()[0],
        "peak_rss_mib_per_worker": [v / 2**20 for v in peak_by_pid.values()],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=100, help="recordings")
    parser.add_argument("--duration-s", type=float, default=60.0, help="length of each, s")
    parser.add_argument("--groan-every", type=int, default=5, help="every k-th has groan")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument(
        "--own-sessions",
        action="store_true",
        help="each worker in its own session (Linux autogroup scheduling gives CPU per "
        "session: on a machine shared with other sessions this is what a dedicated "
        "machine would give each worker)",
    )
    parser.add_argument(
        "--campaign-dir", type=Path, default=None, help="write/reuse the campaign here"
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="groanmeter-batch-bench-") as tmp:
        folder = args.campaign_dir or Path(tmp) / "campaign"
        folder.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        if len(list(folder.glob("run*.wav"))) != args.n:
            write_campaign(folder, args.n, args.duration_s, args.groan_every)
        write_s = time.perf_counter() - started
        stores = [Path(tmp) / f"store-{w}.h5" for w in args.workers]
        results = [
            run(folder, w, store, args.own_sessions)
            for w, store in zip(args.workers, stores, strict=True)
        ]
        base = results[0]["elapsed_s"]
        for r in results:
            r["speedup_vs_first"] = base / r["elapsed_s"]
        campaigns = [open_campaign(store) for store in stores]
        n_events = [sum(len(r.table("events")) for r in c.recordings) for c in campaigns]
        summary = {
            "n_recordings": args.n,
            "duration_s": args.duration_s,
            "cpus": os.cpu_count(),
            "write_campaign_s": write_s,
            "events_found": n_events,
            "runs": results,
        }
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(
        f"{args.n} recordings x {args.duration_s:g} s, {os.cpu_count()} CPUs, "
        f"events found per run {n_events}"
    )
    for r in results:
        peaks = ", ".join(f"{v:.0f}" for v in r["peak_rss_mib_per_worker"])
        print(
            f"{r['workers']} worker(s): {r['elapsed_s']:.1f} s, "
            f"{r['recordings_per_min']:.1f} recordings/min, x{r['speedup_vs_first']:.2f} "
            f"vs {args.workers[0]}, peak RSS per worker {peaks} MiB, failed {r['failed']}, "
            f"CPUs used {r['cpus_used']:.2f} (load average {r['load_average_1min']:.1f})"
        )


if __name__ == "__main__":
    main()
