"""Build the calibration banks shipped with groanmeter (src/groanmeter/compare/banks/).

Usage::

    python scripts/build_banks.py [--jobs 2] [--out src/groanmeter/compare/banks]

One bank without an effect and one per built-in effect that acceleration
channels can reveal (``groanmeter.compare.bank``); each is a scrambled Sobol
sample of the calibrated ranges (and the effect's search box), simulated
once. Run it whenever ``groanmeter.compare.bank.BANK_VERSION`` is bumped (a
change of the simulation or of the features); it replaces the old files.
Prints one line per bank: entries kept, seconds.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from groanmeter.compare import bank
from groanmeter.compare.starts import bank_spec
from groanmeter.effects.registry import available_effects


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=bank.SHIPPED_DIR)
    args = parser.parse_args()
    effects = [None] + [
        cls for _, cls in sorted(available_effects().items()) if cls.identifiable_from_acceleration
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob("bank-*.npz"):
        old.unlink()
    with ProcessPoolExecutor(args.jobs) as pool:
        for effect in effects:
            spec = bank_spec(effect)
            started = time.perf_counter()
            built = bank.build(spec, map_fn=lambda fn, items: pool.map(fn, items, chunksize=8))
            built.save(args.out / bank.file_name(spec))
            name = spec.effect or "baseline"
            seconds = time.perf_counter() - started
            print(f"{name}: {len(built)}/{spec.size} entries, {seconds:.0f} s")


if __name__ == "__main__":
    main()
