"""Write the bundled model-made sample ``data-samples/groan-stribeck.flac`` (synthetic).

Usage (from the repository root)::

    python scripts/make_model_sample.py [--out data-samples]

A 15 s test drive with four brake releases, made by the independent generator
of ``tests/heldout`` (its own 4-DOF model, event-located DOP853 solver,
sensor chain and engine idle; not groanmeter's simulator or ``synth``), with
velocity-weakening (Stribeck) friction hidden in the brake: the physics the
paper's model lacks here, so that ``compare``, ``diagnose`` and the fitted
model's ``compare`` show the loop on bundled data. The four channels are
resampled to 24 kHz (the features live below 1.5 kHz) and written as 16-bit
FLAC with a per-channel ``scale`` in the sidecar; the truth (every parameter
drawn, the effect, the releases) goes to ``groan-stribeck.truth.json``, never
into the sidecar. The seed is fixed: the same files every time.
"""

from __future__ import annotations

import argparse
import json
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
from scipy.signal import resample_poly

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from heldout.generator import RecordingSpec, generate_recording  # noqa: E402

from groanmeter.io.recording import Channel  # noqa: E402
from groanmeter.io.soundfile_reader import write_soundfile  # noqa: E402

#: The sample's seed: its own family, apart from the held-out test sets' seeds.
SEED = np.random.SeedSequence([20261217, 1])
#: Sample rate of the bundled file, Hz.
RATE_HZ = 24000
NAME = "groan-stribeck"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "data-samples")
    args = parser.parse_args()
    spec = RecordingSpec(("stribeck",), brake_channel=None, n_releases=4, duration_s=15.0)
    rec = generate_recording(spec, SEED)
    ratio = Fraction(RATE_HZ / rec.sample_rate_hz).limit_denominator(1000)
    data = resample_poly(rec.data, ratio.numerator, ratio.denominator, axis=0)
    channels = [
        Channel(c["name"], c["quantity"], c["unit"], description=c.get("description", ""))
        for c in rec.channels
    ]
    # 16-bit PCM with a per-channel scale (the physical value of full scale): 1.25 x the peak
    full_scale = np.max(np.abs(data), axis=0) * 1.25
    scaled = [
        Channel(c.name, c.quantity, c.unit, scale=float(fs), description=c.description)
        for c, fs in zip(channels, full_scale, strict=True)
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    write_soundfile(args.out / f"{NAME}.flac", data, float(RATE_HZ), scaled, "PCM_16")
    truth = {
        **rec.truth,
        "bundled": {"file": f"{NAME}.flac", "resampled_to_hz": RATE_HZ, "format": "FLAC PCM_16"},
    }
    (args.out / f"{NAME}.truth.json").write_text(json.dumps(truth, indent=1, default=str))
    print(f"wrote {args.out / NAME}.flac, .json and .truth.json")


if __name__ == "__main__":
    main()
