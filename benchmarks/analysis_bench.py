"""Analysis benchmark: detect + metrics + event spectra vs. merely reading the file.

Writes (to a temporary directory) a 4-channel 48 kHz PCM_16 WAV + JSON
sidecar of engine idle with groan and creak events, once 60 s and once 1 h
long (written block by block, never held whole in memory), then times in a
fresh subprocess per case, for honest peak memory:

- ``read``: reading the whole file in blocks with soundfile (the baseline);
- ``analyse``: what the CLI runs: ``detect_events`` on the recording,
  ``event_metrics`` of every event on all channels, and for every event the
  spectrum report (narrowband, bands, orders, 50-250 Hz area) of the channel
  it was detected on, over the event's window.

Each case reports wall time, its ratio to ``read`` of the same file, peak
RSS (``resource.getrusage`` ru_maxrss of the subprocess, includes the
interpreter and imports) and, in a second run, the tracemalloc peak of the
Python/numpy heap. ``imports`` is the RSS of a subprocess that only imports
the modules, so RSS growth can be read off.

Usage::

    python benchmarks/analysis_bench.py            # 60 s and 1 h
    python benchmarks/analysis_bench.py --long-s 600 --json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FS = 48000
CHANNELS = [
    # name, quantity, unit, scale (physical full scale of int16 PCM)
    ("strut", "acceleration", "g", 4.0),
    ("caliper", "acceleration", "g", 8.0),
    ("wheel_arch", "sound_pressure", "Pa", 4.0),
    ("driver_ear", "sound_pressure", "Pa", 4.0),
]
#: Per channel: groan impulse gain and idle/noise level (physical units).
GAINS = [(1.0, 0.03), (1.9, 0.04), (0.4, 0.3), (0.35, 0.15)]


def event_schedule(duration_s: float, seed: int = 1) -> list[tuple[float, float, float]]:
    """(start_s, end_s, rate_hz) of events: one every ~4 s, 0.05-2 s long."""
    import numpy as np

    rng = np.random.default_rng(seed)
    events, t = [], 1.0
    while t < duration_s - 3.0:
        length = float(rng.choice([0.05, 0.6, 1.2, 2.0]))
        events.append((t, t + length, float(rng.uniform(74.0, 77.0))))
        t += length + float(rng.uniform(1.5, 3.5))
    return events


def write_recording(path: Path, duration_s: float, block_s: float = 1.0) -> int:
    """Write the benchmark WAV + sidecar block by block; return the number of events."""
    import numpy as np
    import soundfile
    from scipy import signal

    events = event_schedule(duration_s)
    impulses = np.concatenate(
        [np.arange(a, b + 1e-9, 1.0 / rate) for a, b, rate in events] or [np.zeros(0)]
    )
    ring_t = np.arange(int(0.03 * FS)) / FS
    ring = np.exp(-2 * np.pi * 300 * 0.04 * ring_t) * np.sin(2 * np.pi * 300 * ring_t)
    rng = np.random.default_rng(7)
    n_total = int(round(duration_s * FS))
    n_block = int(round(block_s * FS))
    scales = np.array([c[3] for c in CHANNELS])
    tail = np.zeros(ring.size - 1)
    with soundfile.SoundFile(
        str(path), "w", samplerate=FS, channels=len(CHANNELS), subtype="PCM_16", format="WAV"
    ) as fh:
        for first in range(0, n_total, n_block):
            n = min(n_block, n_total - first)
            t = (first + np.arange(n)) / FS
            spikes = np.zeros(n)
            inside = impulses[(impulses >= first / FS) & (impulses < (first + n) / FS)]
            np.add.at(spikes, np.round(inside * FS).astype(int) - first, 1.0)
            groan = signal.oaconvolve(spikes, ring)
            groan[: tail.size] += tail
            tail = groan[n:].copy()
            groan = groan[:n]
            idle = np.sin(2 * np.pi * 24.0 * t) + 0.4 * np.sin(2 * np.pi * 48.0 * t)
            block = np.empty((n, len(CHANNELS)))
            for i, (gain, noise) in enumerate(GAINS):
                block[:, i] = gain * groan + noise * (idle + rng.standard_normal(n))
            fh.write(np.clip(block / scales, -1.0, 1.0 - 2**-15))
    meta = {
        "sample_rate": FS,
        "channels": [{"name": n, "quantity": q, "unit": u, "scale": s} for n, q, u, s in CHANNELS],
    }
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2))
    return len(events)


# -- cases, each run in a fresh interpreter -----------------------------------------
def case_imports(path: str) -> dict:
    import numpy  # noqa: F401
    import soundfile  # noqa: F401

    import groanmeter.analysis.events  # noqa: F401
    import groanmeter.analysis.metrics  # noqa: F401
    import groanmeter.analysis.spectra  # noqa: F401

    return {}


def case_read(path: str) -> dict:
    import soundfile

    total, n = 0.0, 0
    for block in soundfile.blocks(path, blocksize=65536, dtype="float64", always_2d=True):
        total += float(block[:1].sum())
        n += block.shape[0]
    return {"samples": n}


def case_analyse(path: str) -> dict:
    from groanmeter.analysis.events import detect_events
    from groanmeter.analysis.metrics import event_metrics
    from groanmeter.analysis.spectra import spectra_report
    from groanmeter.io import open_recording

    with open_recording(path) as rec:
        t0 = time.perf_counter()
        detection = detect_events(rec)
        t1 = time.perf_counter()
        rows = event_metrics(rec, detection)
        t2 = time.perf_counter()
        f0 = []
        for ev in detection.events:
            report = spectra_report(rec, channels=[ev.channel], start_s=ev.start_s, end_s=ev.end_s)
            f0.append(report.channels[0].orders.fundamental_hz)
        t3 = time.perf_counter()
    groans = [f for f in f0 if f is not None]
    return {
        "detect_s": t1 - t0,
        "metrics_s": t2 - t1,
        "spectra_s": t3 - t2,
        "events": len(detection.events),
        "metric_rows": len(rows),
        "spectra": len(f0),
        "median_f0_hz": float(sorted(groans)[len(groans) // 2]) if groans else None,
    }


CASES = {"imports": case_imports, "read": case_read, "analyse": case_analyse}


def run_case(case: str, path: str, trace: bool) -> dict:
    """Run one case here (the child side) and return its figures.

    The modules are imported before the clock starts, so wall times compare
    work, not import time (the ``imports`` case shows what imports cost in RSS).
    """
    import tracemalloc

    case_imports(path)
    if trace:
        tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    info = CASES[case](path)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {"case": case, "wall_s": wall, "cpu_s": cpu, "load_avg_1min": os.getloadavg()[0], **info}
    if trace:
        out["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def spawn(case: str, path: Path, trace: bool = False) -> dict:
    """Run a case in a fresh subprocess and parse its JSON line."""
    cmd = [sys.executable, __file__, "--case", case, "--file", str(path)]
    if trace:
        cmd.append("--trace")
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_file(label: str, path: Path, n_events: int) -> list[dict]:
    rows = []
    base = spawn("imports", path)
    read = spawn("read", path)
    for case in ("read", "analyse"):
        timed = read if case == "read" else spawn(case, path)
        traced = spawn(case, path, trace=True)
        rows.append(
            {
                "record": label,
                "scheduled_events": n_events,
                **timed,
                "ratio_to_read": timed["wall_s"] / read["wall_s"],
                "cpu_ratio_to_read": timed["cpu_s"] / read["cpu_s"],
                "tracemalloc_peak_mb": traced["tracemalloc_peak_mb"],
                "imports_rss_mb": base["maxrss_mb"],
                "file_mb": path.stat().st_size / 2**20,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--short-s", type=float, default=60.0, help="short record length, s")
    parser.add_argument(
        "--long-s", type=float, default=3600.0, help="long record length, s (0: skip)"
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--case", choices=sorted(CASES), help=argparse.SUPPRESS)
    parser.add_argument("--file", help=argparse.SUPPRESS)
    parser.add_argument("--trace", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case, args.file, args.trace)))
        return
    rows = []
    with tempfile.TemporaryDirectory(prefix="groanmeter-bench-") as tmp:
        for seconds in [s for s in (args.short_s, args.long_s) if s > 0]:
            label = f"{seconds / 60:g} min" if seconds < 3600 else f"{seconds / 3600:g} h"
            path = Path(tmp) / f"bench-{int(seconds)}s.wav"
            t0 = time.perf_counter()
            n_events = write_recording(path, seconds)
            print(
                f"wrote {path.name}: {path.stat().st_size / 2**20:.0f} MB, {n_events} events "
                f"in {time.perf_counter() - t0:.1f} s",
                file=sys.stderr,
            )
            rows.extend(bench_file(label, path, n_events))
            path.unlink()
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        "| record | case | wall (s) | x read | CPU (s) | x read (CPU) "
        "| detect / metrics / spectra wall (s) | peak RSS (MB) | imports RSS (MB) "
        "| tracemalloc peak (MB) | events found | load avg |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        split = "-"
        if "detect_s" in r:
            split = f"{r['detect_s']:.2f} / {r['metrics_s']:.2f} / {r['spectra_s']:.2f}"
        print(
            f"| {r['record']} ({r['file_mb']:.0f} MB) | {r['case']} | {r['wall_s']:.3f} "
            f"| {r['ratio_to_read']:.2f} | {r['cpu_s']:.3f} | {r['cpu_ratio_to_read']:.2f} "
            f"| {split} | {r['maxrss_mb']:.0f} | {r['imports_rss_mb']:.0f} "
            f"| {r['tracemalloc_peak_mb']:.1f} | {r.get('events', '-')} "
            f"| {r['load_avg_1min']:.1f} |"
        )
    if not all(math.isfinite(r["wall_s"]) for r in rows):
        sys.exit(1)


if __name__ == "__main__":
    main()
