"""Time ``diagnose`` on a 15 s, 4-event synthetic recording (target < 60 s on 2 cores).

Usage::

    python benchmarks/diagnose_bench.py [--effect caliper_mode] [--seed 1] [--jobs 2]
    python benchmarks/diagnose_bench.py --controls 1-20 [--jobs 2]

``--variation`` picks synth's preset (default ``nominal``, the family the
thresholds below were derived on; ``vehicle`` draws what real vehicles vary).

The first form writes nothing and prints one JSON line: wall time of the
synthesis and of the diagnosis (baseline fit + every candidate in
``--jobs`` processes), the number of simulations, the verdict, every
candidate's error, score and reduction, and the machine's load average
(other work on the machine slows it down). The second form diagnoses the
control recordings without any hidden effect (synth seeds in the range, the
development seeds) and prints, per recording, the fitted baseline error and
the best candidate, then the two thresholds of
``groanmeter.compare.diagnose`` by their rules (docs/design/diagnose.md):
``NOISE_FLOOR``, the largest baseline error rounded up to the next 0.01, and
``MIN_REDUCTION``, the largest fraction of the baseline error any candidate
removed, rounded up to the next 0.05.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from groanmeter.compare.diagnose import diagnose
from groanmeter.io import ArrayRecording
from groanmeter.synth import random_effect, synthesize


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _diagnose(effect: str, seed: int, jobs: int, variation: str) -> dict:
    rng = np.random.default_rng(1000 + seed)
    effects = [] if effect == "none" else [random_effect(effect, rng)]
    started = time.perf_counter()
    data, channels, truth = synthesize(
        effects=effects, seed=seed, n_events=4, duration_s=15, variation=variation
    )
    synth_s = time.perf_counter() - started
    rec = ArrayRecording(data, truth["sample_rate_hz"], channels)
    started = time.perf_counter()
    result = diagnose(rec, jobs=jobs)
    diagnose_s = time.perf_counter() - started
    scored = [c for c in result.candidates if c.score is not None]
    return {
        "hidden": [repr(e) for e in effects],
        "seed": seed,
        "variation": variation,
        "jobs": jobs,
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "synth_s": round(synth_s, 2),
        "diagnose_s": round(diagnose_s, 2),
        "baseline_evaluations": result.baseline.n_evaluations,
        "verdict": result.verdict,
        "baseline_error": result.baseline.error_after,
        "candidates": {
            c.effect: {"error": c.error, "score": c.score, "reduction": c.reduction} for c in scored
        },
        "best_reduction": max((c.reduction for c in scored), default=0.0),
        "best_score": min((c.score for c in scored), default=0.0),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--effect", default="caliper_mode", help="hidden effect ('none': none)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--controls", metavar="A-B", help="diagnose control seeds A..B")
    parser.add_argument("--variation", choices=("nominal", "vehicle"), default="nominal")
    args = parser.parse_args()

    if not args.controls:
        print(json.dumps(_diagnose(args.effect, args.seed, args.jobs, args.variation)))
        return
    runs = []
    for seed in _seeds(args.controls):
        run = _diagnose("none", seed, args.jobs, args.variation)
        runs.append(run)
        print(json.dumps(run), flush=True)
    largest_error = max(r["baseline_error"] for r in runs)
    largest_reduction = max(r["best_reduction"] for r in runs)
    print(
        json.dumps(
            {
                "n": len(runs),
                "largest_baseline_error": largest_error,
                "largest_best_reduction": largest_reduction,
                "most_negative_score": min(r["best_score"] for r in runs),
                "NOISE_FLOOR": math.ceil(largest_error * 100 - 1e-9) / 100,
                "MIN_REDUCTION": math.ceil(largest_reduction * 20 - 1e-9) / 20,
                "verdicts": sorted({r["verdict"] for r in runs}),
            }
        )
    )


if __name__ == "__main__":
    main()
