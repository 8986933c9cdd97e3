"""Time ``diagnose`` on a 15 s, 4-event synthetic recording (target < 60 s on 2 cores).

Usage::

    python benchmarks/diagnose_bench.py [--effect caliper_mode] [--seed 1] [--jobs 2]
    python benchmarks/diagnose_bench.py --noise-floor 1-8

The first form writes nothing and prints one JSON line: wall time of the
synthesis and of the diagnosis (baseline fit + every candidate in
``--jobs`` processes), the number of simulations, the verdict and the
machine's load average (other work on the machine slows it down). The
second form fits only the baseline to control recordings without any
hidden effect (synth seeds in the range) and prints their errors: the
noise-only variation that ``groanmeter.compare.diagnose.NOISE_FLOOR`` is
set above (docs/design/diagnose.md).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from groanmeter.compare.diagnose import BASELINE_FREE, BASELINE_SCAN, MAX_EVALUATIONS, diagnose
from groanmeter.compare.features import extract_features
from groanmeter.compare.fit import fit_model
from groanmeter.io import ArrayRecording
from groanmeter.synth import random_effect, synthesize


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--effect", default="caliper_mode", help="hidden effect ('none': none)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--noise-floor", metavar="A-B", help="baseline errors of control seeds")
    args = parser.parse_args()

    if args.noise_floor:
        errors = []
        for seed in _seeds(args.noise_floor):
            data, channels, truth = synthesize(seed=seed)
            rec = ArrayRecording(data, truth["sample_rate_hz"], channels)
            fit = fit_model(  # the same baseline fit as diagnose's
                extract_features(rec),
                free=list(BASELINE_FREE),
                max_evaluations=MAX_EVALUATIONS,
                n_scan=BASELINE_SCAN,
            )
            errors.append(fit.error_after)
            print(json.dumps({"seed": seed, "baseline_error": fit.error_after}), flush=True)
        print(json.dumps({"n": len(errors), "max": max(errors), "mean": float(np.mean(errors))}))
        return

    rng = np.random.default_rng(1000 + args.seed)
    effects = [] if args.effect == "none" else [random_effect(args.effect, rng)]
    started = time.perf_counter()
    data, channels, truth = synthesize(effects=effects, seed=args.seed, n_events=4, duration_s=15)
    synth_s = time.perf_counter() - started
    rec = ArrayRecording(data, truth["sample_rate_hz"], channels)
    started = time.perf_counter()
    result = diagnose(rec, jobs=args.jobs)
    diagnose_s = time.perf_counter() - started
    print(
        json.dumps(
            {
                "hidden": [repr(e) for e in effects],
                "seed": args.seed,
                "jobs": args.jobs,
                "cpu_count": os.cpu_count(),
                "load_average": os.getloadavg(),
                "synth_s": round(synth_s, 2),
                "diagnose_s": round(diagnose_s, 2),
                "baseline_evaluations": result.baseline.n_evaluations,
                "verdict": result.verdict,
                "baseline_error": result.baseline.error_after,
                "candidates": {c.effect: c.error for c in result.candidates},
            }
        )
    )


if __name__ == "__main__":
    main()
