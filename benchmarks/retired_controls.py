"""Diagnose retired held-out controls and derive the thresholds that need them, by rule.

Usage (from the repository root)::

    python -m tests.heldout.generator --set controls --round 8 --out r8/controls --jobs 2
    python -m tests.heldout.generator --set controls --round 9 --out r9/controls --jobs 2
    python benchmarks/retired_controls.py r8/controls r9/controls --dev dev.jsonl \\
        [--jobs 2] [--out retired.jsonl]
    python benchmarks/retired_controls.py --results retired.jsonl --dev dev.jsonl

The retired rounds of ``tests/heldout`` (``RETIRED_ROUNDS``: evaluated once, so
development data now) were made by the independent generator, outside synth's
family: their controls show what a calibrated baseline leaves on recordings
without a missing effect that the development family does not. Each recording is
diagnosed with groanmeter's defaults, two at a time, one process each; one JSON
line per recording (the calibrated baseline's error, every first-round candidate's
error, score and reduction; also appended to ``--out``; ``--results`` reads such lines
instead of diagnosing). Then, with the synth
controls of ``--dev`` (the JSON lines of ``diagnose_bench.py --controls``):

- ``noise_floor``: the baseline error that 95 % of all these controls reach
  (issue 12's target share of controls given ``none``; the ceil(0.95 n)-th
  smallest), rounded up to the next 0.01;
- ``floor_reduction``: the largest fraction of the error any feature candidate removed
  on a retired control whose baseline is within that floor, rounded up to the next 0.05
  (at least ``min_reduction``; a force-timing candidate's reduction is of its timing
  residual, which the floor does not measure);
- ``timing_margin``: the most negative force-timing score that is evidence (its
  baseline within ``TIMING_VALID_S``) on a retired control, rounded away from zero to a
  whole number (at least the shipped margin, from ``diagnose_bench.py
  --force-controls``).

docs/design/diagnose.md (Thresholds) has the runs.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

#: Share of the controls whose calibrated baseline lies within the noise floor.
CONTROL_SHARE = 0.95


def diagnose_control(path: Path) -> dict:
    """One recording's calibrated baseline and first-round candidates (one process)."""
    from groanmeter.compare.diagnose import diagnose
    from groanmeter.errors import GroanmeterError
    from groanmeter.io import open_recording

    started = time.perf_counter()
    where = {"recording": path.stem, "set": str(path.parent)}
    try:
        result = diagnose(open_recording(path))
    except GroanmeterError as exc:
        return {**where, "error": str(exc)}
    first = result.rounds[0]
    return {
        **where,
        "verdict": result.verdict,
        "path": result.path,
        "baseline_error": first.baseline.error,
        "candidates": {
            c.effect: {
                "error": c.error,
                "score": c.score,
                "reduction": c.reduction,
                "tested": c.tested,
                "baseline_error": c.baseline_error,
            }
            for c in first.candidates
            if c.score is not None
        },
        "diagnose_s": round(time.perf_counter() - started, 2),
    }


def _timed(name: str, candidate: dict) -> bool:
    """Whether a logged candidate is a force-timing one (lines before its ``tested`` was
    logged: a force-path effect's)."""
    from groanmeter.compare.diagnose import acts_on_force_path
    from groanmeter.effects.registry import get_effect

    if "tested" in candidate:
        return candidate["tested"] == "force timing"
    return acts_on_force_path(get_effect(name))


def _timing_evidence(candidate: dict) -> bool:
    """Whether a force-timing candidate's baseline timed the groans within
    ``TIMING_VALID_S`` (its baseline RMS logged, or error / (1 - reduction))."""
    from groanmeter.compare.timing import TIMING_VALID_S

    base = candidate.get("baseline_error")
    if base is None:
        reduction = candidate["reduction"] or 0.0
        base = candidate["error"] / (1.0 - reduction) if reduction < 1.0 else math.inf
    return base <= TIMING_VALID_S


def thresholds(retired: list[dict], dev: list[dict], settings) -> dict:
    """``noise_floor``, ``floor_reduction`` and ``timing_margin`` by their rules (module
    docstring); ``settings``: the shipped ones (their ``min_reduction`` and
    ``timing_margin`` are the least these rules give)."""
    errors = sorted(
        [r["baseline_error"] for r in retired if "baseline_error" in r]
        + [r["baseline_error"] for r in dev if r.get("effect") == "none"]
    )
    at = math.ceil(CONTROL_SHARE * len(errors)) - 1
    floor = math.ceil(errors[at] * 100 - 1e-9) / 100
    within = [r for r in retired if r.get("baseline_error", math.inf) <= floor]
    largest = max(
        (
            c["reduction"] or 0.0
            for r in within
            for name, c in r["candidates"].items()
            if not _timed(name, c)
        ),
        default=0.0,
    )
    timing = [
        c["score"]
        for r in retired
        for name, c in r.get("candidates", {}).items()
        if _timed(name, c) and _timing_evidence(c)
    ]
    most_negative = min(timing, default=0.0)
    return {
        "n_controls": len(errors),
        "n_retired": len(retired),
        "control_error_at_share": errors[at],
        "largest_control_error": errors[-1],
        "noise_floor": floor,
        "n_retired_within_floor": len(within),
        "largest_reduction_within_floor": largest,
        "floor_reduction": max(settings.min_reduction, math.ceil(largest * 20 - 1e-9) / 20),
        "n_timing_evidence": len(timing),
        "most_negative_timing_score": most_negative,
        "timing_margin": max(settings.timing_margin, float(math.ceil(-most_negative))),
    }


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="*", type=Path, help="retired control set directories")
    parser.add_argument("--results", type=Path, help="JSON lines of an earlier run")
    parser.add_argument("--dev", type=Path, required=True, help="diagnose_bench.py --out lines")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, help="append the JSON lines here")
    args = parser.parse_args()
    if not args.sets and not args.results:
        parser.error("give the retired control sets, or --results")

    from groanmeter.compare.diagnose import Settings
    from groanmeter.executors import make_executor
    from groanmeter.sim.fast import load_kernels

    paths = []
    for directory in args.sets:
        manifest = json.loads((directory / "manifest.json").read_text())
        paths += [directory / entry["file"] for entry in manifest["recordings"]]
    dev = _lines(args.dev)
    retired = _lines(args.results) if args.results else []
    if paths:
        load_kernels()  # before forking: no worker compiles them again
        with make_executor(args.jobs, n_tasks=len(paths)) as executor:
            for line in executor.map(diagnose_control, paths):
                retired.append(line)
                text = json.dumps(line)
                print(text, flush=True)
                if args.out:
                    with args.out.open("a") as out:
                        out.write(text + "\n")
    print(json.dumps(thresholds(retired, dev, Settings())), flush=True)


if __name__ == "__main__":
    main()
