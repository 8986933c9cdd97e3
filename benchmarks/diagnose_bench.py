"""Time ``diagnose`` (target < 60 s on 2 cores) and derive its thresholds by rule.

Usage::

    python benchmarks/diagnose_bench.py --recording REC.wav [--jobs 2]
    python benchmarks/diagnose_bench.py [--effect caliper_mode] [--seed 1] [--jobs 2]
    python benchmarks/diagnose_bench.py --controls 1-20 [--effects 1-5] [--jobs 2] [--out dev.jsonl]
    python benchmarks/diagnose_bench.py --force-controls 1-20 [--jobs 2] [--out dev.jsonl]

The first two forms print one JSON line: the wall time of the diagnosis
(baseline, banks, every candidate on ``--jobs`` processes), the time of one
comparison simulation measured in the same process just before (so the
figure can be read as a ratio on a loaded machine), the simulations used,
the verdict, each candidate's error, score and reduction, and the load
average. ``--recording`` times any file (e.g. one made outside the
development family); otherwise a synth recording (``--variation``, default
``vehicle``) with the hidden effect drawn from ``--seed``.

The third form diagnoses the development family: controls without a hidden
effect (synth seeds in the range) and, with ``--effects``, the seeds of every
feature-identifiable built-in effect; one JSON line each (also appended to
``--out``), then the thresholds of ``groanmeter.compare.diagnose.Settings``
by their rules (docs/design/diagnose.md): ``noise_floor``, the largest
control baseline error rounded up to the next 0.01 (of this family alone: the
shipped floor also counts the retired held-out controls,
``benchmarks/retired_controls.py``); ``min_reduction``, the
largest fraction of a control's baseline error any candidate removed,
rounded up to the next 0.05; ``score_margin``, the most negative score any
candidate reached on a control, rounded away from zero to a whole number
(at least 6, "strong" on the Kass-Raftery scale). Each threshold alone then
keeps every control from being named.

The fourth form diagnoses controls drawn with a force channel, testing only
the force-path effects (the force-timing test), and prints ``timing_margin``
by the same rule over the timing scores that are evidence (a baseline within
``TIMING_VALID_S``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from groanmeter.compare.diagnose import acts_on_force_path, diagnose
from groanmeter.compare.simulation import COMPARE_FS_HZ, run_release
from groanmeter.compare.timing import TIMING_VALID_S
from groanmeter.effects.registry import available_effects
from groanmeter.executors import make_executor
from groanmeter.io import ArrayRecording, open_recording
from groanmeter.model.spec import ModelSpec
from groanmeter.sim.fast import load_kernels
from groanmeter.synth import random_effect, synthesize

FEATURE_EFFECTS = ("caliper_mode", "pad_viscous", "stribeck")


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _unit_s(n: int = 10) -> float:
    """Seconds of one comparison simulation (a steady release and its features)."""
    spec = ModelSpec(fs_hz=COMPARE_FS_HZ)
    run_release(spec, 100.0)
    started = time.perf_counter()
    for _ in range(n):
        run_release(spec, 100.0)
    return (time.perf_counter() - started) / n


def _summary(result, wall_s: float, unit_s: float, **extra) -> dict:
    scored = [c for c in result.candidates if c.score is not None]
    return {
        **extra,
        "verdict": result.verdict,
        "path": result.path,
        "baseline_error": result.baseline.error,
        "fitted_error": result.fitted_error,
        "diagnose_s": round(wall_s, 2),
        "simulation_s": round(unit_s, 4),
        "diagnose_in_simulations": round(wall_s / unit_s),
        "simulations": result.baseline.n_evaluations + sum(c.n_evaluations for c in scored),
        "candidates": {
            c.effect: {"error": c.error, "score": c.score, "reduction": c.reduction} for c in scored
        },
        "best_reduction": max((c.reduction or 0.0 for c in scored), default=0.0),
        "best_score": min((c.score for c in scored), default=0.0),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
    }


def _run(rec, jobs: int, candidates=None, **extra) -> dict:
    load_kernels()
    unit_s = _unit_s()
    started = time.perf_counter()
    with make_executor(jobs) as executor:
        result = diagnose(
            rec, candidates=candidates, map_fn=lambda fn, items: executor.map(fn, items)
        )
    summary = _summary(result, time.perf_counter() - started, unit_s, jobs=jobs, **extra)
    timed = [c for c in result.candidates if c.tested == "force timing"]
    summary["timing"] = {
        c.effect: {"score": c.score, "baseline_s": c.baseline_error, "error_s": c.error}
        for c in timed
    }
    return summary


def _synth(effect: str, seed: int, variation: str, force: bool = False):
    rng = np.random.default_rng(1000 + seed)
    effects = [] if effect == "none" else [random_effect(effect, rng)]
    data, channels, truth = synthesize(
        effects=effects,
        seed=seed,
        n_events=4,
        duration_s=15,
        variation=variation,
        force_channel=force,
    )
    return ArrayRecording(data, truth["sample_rate_hz"], channels), [repr(e) for e in effects]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recording", type=Path, help="diagnose this file")
    parser.add_argument("--effect", default="caliper_mode", help="hidden effect ('none': none)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--variation", choices=("nominal", "vehicle"), default="vehicle")
    parser.add_argument("--controls", metavar="A-B", help="diagnose control seeds A..B")
    parser.add_argument("--effects", metavar="A-B", help="... and effect seeds A..B")
    parser.add_argument(
        "--force-controls", metavar="A-B", help="control seeds A..B with a force channel"
    )
    parser.add_argument("--out", type=Path, help="append the JSON lines here")
    args = parser.parse_args()

    if args.recording is not None:
        with open_recording(args.recording) as rec:
            print(json.dumps(_run(rec, args.jobs, recording=str(args.recording))))
        return
    if args.force_controls:
        _force_controls(args)
        return
    if not args.controls:
        rec, hidden = _synth(args.effect, args.seed, args.variation)
        print(json.dumps(_run(rec, args.jobs, hidden=hidden, seed=args.seed)))
        return
    jobs = [("none", s) for s in _seeds(args.controls)]
    if args.effects:
        jobs += [(e, s) for e in FEATURE_EFFECTS for s in _seeds(args.effects)]
    runs = []
    for effect, seed in jobs:
        rec, hidden = _synth(effect, seed, args.variation)
        run = _run(rec, args.jobs, effect=effect, hidden=hidden, seed=seed)
        runs.append(run)
        line = json.dumps(run)
        print(line, flush=True)
        if args.out is not None:
            with open(args.out, "a") as handle:
                handle.write(line + "\n")
    controls = [r for r in runs if r["effect"] == "none"]
    largest_error = max(r["baseline_error"] for r in controls)
    largest_reduction = max(r["best_reduction"] for r in controls)
    most_negative_score = min(r["best_score"] for r in controls)
    print(
        json.dumps(
            {
                "n_controls": len(controls),
                "largest_baseline_error": largest_error,
                "largest_best_reduction": largest_reduction,
                "most_negative_score": most_negative_score,
                "noise_floor": math.ceil(largest_error * 100 - 1e-9) / 100,
                "min_reduction": math.ceil(largest_reduction * 20 - 1e-9) / 20,
                "score_margin": max(6.0, float(math.ceil(-most_negative_score))),
                "verdicts": {f"{r['effect']} {r['seed']}": r["verdict"] for r in runs},
            }
        )
    )


def _force_controls(args) -> None:
    """Controls with a force channel, the force-path effects only: ``timing_margin``."""
    force_path = [n for n, cls in available_effects().items() if acts_on_force_path(cls)]
    scores = []
    for seed in _seeds(args.force_controls):
        rec, _ = _synth("none", seed, args.variation, force=True)
        run = _run(rec, args.jobs, candidates=force_path, effect="none", seed=seed, force=True)
        scores += [
            t["score"]
            for t in run["timing"].values()
            if t["score"] is not None and t["baseline_s"] <= TIMING_VALID_S
        ]
        line = json.dumps(run)
        print(line, flush=True)
        if args.out is not None:
            with open(args.out, "a") as handle:
                handle.write(line + "\n")
    most_negative = min(scores, default=0.0)
    print(
        json.dumps(
            {
                "n_force_controls": len(_seeds(args.force_controls)),
                "n_timing_evidence": len(scores),
                "most_negative_timing_score": most_negative,
                "timing_margin": max(6.0, float(math.ceil(-most_negative))),
            }
        )
    )


if __name__ == "__main__":
    main()
