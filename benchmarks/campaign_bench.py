"""Campaign benchmark: throughput of ``groanmeter batch --diagnose`` on 1 and 2 workers and Dask.

The campaign is made by the independent held-out generator (``tests/heldout``,
a different solver and sensor path than groanmeter's), its ``campaign`` set:
10 recordings without a hidden effect and 10 with one (2 each of
``stribeck``, ``caliper_mode``, ``pad_viscous`` and ``torque_ripple`` with a
force channel, and ``hydraulic_lag`` with and without one), drawn like the
held-out ``controls`` and ``effects`` sets but from seeds of their own, so a
timing run never diagnoses the evaluated recordings; 12-20 s with 3-6
releases each. It is generated
once into ``--data`` (reused when there) and is not part of any timing.
``--n N`` takes the first N of them (for a quick check; the measurement
uses all 20).

Then, in this one process:

1. the calibration banks are built into ``--cache`` on 2 local workers
   (once per install; timed apart, skipped when cached);
2. the same campaign is run into a fresh store (analysis + diagnosis, with
   diagnose's default settings, :func:`groanmeter.batch.run.run_batch`, what
   the CLI calls) once per mode: ``local-2`` (2 forked worker processes),
   ``dask-2`` (a ``distributed.LocalCluster`` of 2 single-threaded worker
   processes) and ``serial`` (1 worker: this process).

Reported per mode: wall time, recordings per minute, seconds per
recording, the ratio of ``serial``'s seconds per recording to the mode's
(the speed-up against 1 worker, measured in the same process on the same
files), the workers' CPU time over the wall time (``cpus_used``: on a
machine shared with other jobs, how much CPU the workers actually got), the
median diagnose wall time per recording on its worker, and ``uptime``'s load
averages before and after. ``--serial-limit K`` runs the 1-worker baseline
on only K recordings (spread over the campaign) when the full serial run
takes too long; its seconds per recording are then those of that subset.

Verdicts are not looked at: this measures speed only.

Usage::

    python benchmarks/campaign_bench.py --data /tmp/campaign --json bench.json
    python benchmarks/campaign_bench.py --modes local-2 --serial-limit 6
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

# As groanmeter.cli.main does: parallel over recordings, one BLAS thread each.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

REPO = Path(__file__).resolve().parents[1]

MODES = ("local-2", "dask-2", "serial")


def load_average() -> list[float]:
    """``uptime``'s 1, 5 and 15 minute load averages."""
    return [round(v, 2) for v in os.getloadavg()]


def make_campaign(data: Path, *, jobs: int) -> list[Path]:
    """The held-out recordings of the campaign, generated into ``data`` unless there."""
    sys.path.insert(0, str(REPO))
    from tests.heldout.generator import SETS, generate_set

    have = {p.stem for p in data.glob("campaign-*.wav")}
    indices = range(len(SETS["campaign"]))
    missing = [i for i in indices if f"campaign-{i:02d}" not in have]
    if missing:
        print(f"generating campaign {missing} into {data}", file=sys.stderr)
        generate_set("campaign", data, jobs=jobs, indices=missing)
    paths = [data / f"campaign-{i:02d}.wav" for i in indices]
    absent = [str(p) for p in paths if not p.is_file()]
    if absent:
        raise SystemExit(f"not generated: {absent}")
    return paths


def build_banks(settings) -> dict:
    """Build the calibration banks on 2 local workers (skipped when cached)."""
    from groanmeter.batch.diagnosis import BANK_CHUNKSIZE, prepare_banks
    from groanmeter.executors import make_executor
    from groanmeter.sim.fast import load_kernels

    load_kernels()
    started, load_before = time.perf_counter(), load_average()
    with make_executor(2) as executor:
        built = prepare_banks(
            settings, lambda fn, items: executor.map(fn, items, chunksize=BANK_CHUNKSIZE)
        )
    return {
        "built": built,
        "wall_s": round(time.perf_counter() - started, 1),
        "load_before": load_before,
        "load_after": load_average(),
    }


def run_mode(mode: str, paths: list[Path], work: Path, settings) -> dict:
    """One run of the campaign into a fresh store; its timings."""
    from groanmeter.batch.job import BatchJob
    from groanmeter.batch.run import run_batch
    from groanmeter.executors import DaskExecutor, make_executor
    from groanmeter.sim.fast import load_kernels

    store = work / f"{mode}.h5"
    job = BatchJob(paths=list(paths))
    cluster = None
    if mode == "dask-2":
        from distributed import LocalCluster

        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        )
        executor = DaskExecutor(cluster.scheduler_address, initializer=load_kernels)
    else:
        executor = make_executor(2 if mode == "local-2" else 1)
    load_before = load_average()
    started = time.perf_counter()
    try:
        with executor:
            run = run_batch(job, store, executor, diagnose=settings)
    finally:
        if cluster is not None:
            cluster.close()
    wall_s = time.perf_counter() - started
    outcomes = run.diagnosis_outcomes
    worker_cpu_s = sum(o.cpu_s for o in outcomes) + sum(o.cpu_s for o in run.outcomes)
    elapsed = sorted(o.elapsed_s for o in outcomes)
    statuses = {s: sum(o.status == s for o in outcomes) for s in ("ok", "no groan", "failed")}
    return {
        "mode": mode,
        "executor": executor.description,
        "n_recordings": len(paths),
        "wall_s": round(wall_s, 1),
        "diagnose_stage_s": round(run.diagnose_elapsed_s, 1),
        "recordings_per_min": round(60.0 * len(paths) / wall_s, 3),
        "s_per_recording": round(wall_s / len(paths), 2),
        "cpus_used": round(worker_cpu_s / wall_s, 2),
        "median_diagnose_s_on_worker": round(elapsed[len(elapsed) // 2], 1) if elapsed else None,
        "diagnoses": statuses,
        "load_before": load_before,
        "load_after": load_average(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(tempfile.gettempdir()) / "campaign")
    parser.add_argument("--cache", type=Path, default=None, help="GROANMETER_CACHE for banks")
    parser.add_argument("--modes", default=",".join(MODES), help=f"of {', '.join(MODES)}")
    parser.add_argument("--serial-limit", type=int, default=None, metavar="K")
    parser.add_argument("--n", type=int, default=None, help="only the first N recordings")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    if args.cache is not None:
        os.environ["GROANMETER_CACHE"] = str(args.cache)
    from groanmeter.batch.diagnosis import DiagnoseSettings

    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = sorted(set(modes) - set(MODES))
    if unknown:
        raise SystemExit(f"unknown mode(s) {unknown}; known: {', '.join(MODES)}")
    paths = make_campaign(args.data, jobs=2)[: args.n]
    settings = DiagnoseSettings()
    results: dict = {
        "campaign": [str(p) for p in paths],
        "diagnose_settings": settings.to_dict(),
        "cpu_count": os.cpu_count(),
        "banks": build_banks(settings),
        "modes": [],
    }
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as work:
        for mode in modes:
            subset = paths
            if mode == "serial" and args.serial_limit:
                step = len(paths) / args.serial_limit
                subset = [paths[int(i * step)] for i in range(args.serial_limit)]
            print(f"{mode}: {len(subset)} recordings ...", file=sys.stderr, flush=True)
            result = run_mode(mode, subset, Path(work), settings)
            results["modes"].append(result)
            print(json.dumps(result), file=sys.stderr, flush=True)
            if args.json is not None:
                args.json.write_text(json.dumps(results, indent=1))
    by_mode = {r["mode"]: r for r in results["modes"]}
    if "serial" in by_mode:
        baseline = by_mode["serial"]["s_per_recording"]
        for r in results["modes"]:
            r["speedup_vs_1_worker"] = round(baseline / r["s_per_recording"], 2)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
