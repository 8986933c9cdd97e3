"""Write the bundled synthetic sample recordings into ``data-samples/``.

Usage::

    python scripts/make_samples.py [--out data-samples] [--seed 2008]

``groan-run.wav`` (+ ``groan-run.json`` sidecar): 10 s, 48 kHz, 4 channels
(strut and caliper accelerations in g, wheel-arch and driver's-ear sound
pressure in Pa), PCM_16 with a per-channel ``scale``. Engine idle runs
throughout: the ~24 Hz firing frequency and its orders plus broadband noise,
scaled to the no-groan Q2 of the paper's Table 1. On top: two creak events
(one or two impulses and a decay) and three groan events: stick-slip
impulses repeating at 75.5-76.5 Hz, each exciting decaying resonances of the
structure, so the spectrum has the orders 152, 228, 304, ... Hz. The impulse
responses are scaled so that a steady groan has the Q1 and Q2 of Table 1
(strut 2.038 g / 0.200 g^2, caliper 3.801 g / 0.113 g^2, driver's ear
1.264 Pa / 0.094 Pa^2); the wheel-arch groan is scaled to Table 1's Q1 only
(the paper's groan Q2 there, 0.044 Pa^2, is below its own idle Q2, which no
additive signal can reproduce).

``idle.wav`` (+ ``idle.json``): 3 s of engine idle alone (no groan), another
noise seed.

``README.md`` lists the true event times written by this script.
Deterministic: the same seed gives byte-identical files.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from groanmeter.analysis.metrics import q_metrics
from groanmeter.io.recording import Channel
from groanmeter.io.soundfile_reader import write_soundfile

FS_HZ = 48000
DURATION_S = 10.0
IDLE_DURATION_S = 3.0
FIRING_HZ = 24.0

CHANNELS = [
    Channel("strut", "acceleration", "g", 4.0, "suspension strut fore-aft accelerometer"),
    Channel("caliper", "acceleration", "g", 8.0, "brake caliper tangential accelerometer"),
    Channel("wheel_arch", "sound_pressure", "Pa", 4.0, "microphone atop the wheel arch"),
    Channel("driver_ear", "sound_pressure", "Pa", 4.0, "microphone at the driver's right ear"),
]

#: Table 1 of the paper: (Q1 no groan, Q2 no groan, Q1 groan, Q2 groan) per channel.
TABLE1 = {
    "strut": (0.101, 4.65e-4, 2.038, 0.200),
    "caliper": (0.127, 6.94e-4, 3.801, 0.113),
    "wheel_arch": (1.113, 0.199, 1.569, 0.044),
    "driver_ear": (0.511, 0.034, 1.264, 0.094),
}

#: Engine idle: relative amplitude of firing orders 1..4 and of the noise (per channel).
IDLE_SHAPE = {
    "strut": ((1.0, 0.6, 0.35, 0.2), 0.2),
    "caliper": ((1.0, 0.5, 0.4, 0.25), 0.25),
    "wheel_arch": ((1.0, 0.05, 0.02, 0.01), 0.015),
    "driver_ear": ((1.0, 0.05, 0.02, 0.01), 0.015),
}

#: Impulse response components per channel: (frequency Hz, decay time s, weight).
#: The fit (``fit_response``) scales all weights and all decay times together.
RESPONSE = {
    "strut": ((76.0, 0.012, 0.1), (152.0, 0.004, 0.2), (228.0, 0.003, 0.3), (600.0, 0.001, 1.0)),
    "caliper": ((2000.0, 0.0006, 1.0), (450.0, 0.0009, 0.2), (230.0, 0.002, 0.1)),
    "wheel_arch": ((76.0, 0.010, 1.0), (152.0, 0.004, 0.5)),
    "driver_ear": ((76.0, 0.012, 1.0), (228.0, 0.004, 0.5)),
}

#: Acoustic delay of the microphones behind the structure, s.
DELAY_S = {"strut": 0.0, "caliper": 0.0, "wheel_arch": 0.0008, "driver_ear": 0.004}

#: Creak decay: the impulse response decays this many times slower than in groan.
CREAK_DECAY_FACTOR = 1.5


@dataclass(frozen=True)
class TrueEvent:
    """One synthetic event: kind, impulse times (s) and relative amplitude."""

    label: str
    kind: str
    impulse_times_s: tuple[float, ...]
    amplitude: float
    rate_hz: float | None

    @property
    def start_s(self) -> float:
        return self.impulse_times_s[0]

    @property
    def end_s(self) -> float:
        return self.impulse_times_s[-1]


def groan_impulses(
    rng: np.random.Generator, start_s: float, length_s: float, rate_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """Impulse times (s, 0.5 % interval jitter) and amplitudes of one groan.

    The amplitude builds up from 0.5 to 1 over the first 0.12 s (the
    transient of paper Fig. 7), stays steady, and the groan dies abruptly.
    """
    n = int(length_s * rate_hz) + 1
    intervals = (1.0 / rate_hz) * (1.0 + 0.005 * rng.standard_normal(n - 1))
    times = start_s + np.concatenate([[0.0], np.cumsum(intervals)])
    return times, groan_amplitudes(times)


def groan_amplitudes(times_s: np.ndarray) -> np.ndarray:
    """Relative impulse amplitudes of a groan: 0.5 -> 1 over the first 0.12 s."""
    return np.minimum(1.0, 0.5 + 0.5 * (times_s - times_s[0]) / 0.12)


def impulse_response(name: str, gain: float, decay_factor: float) -> np.ndarray:
    """Sum of the decaying sines of ``RESPONSE[name]``, scaled in level and decay."""
    comps = RESPONSE[name]
    longest = max(tau for _, tau, _ in comps) * decay_factor
    t = np.arange(int(10 * longest * FS_HZ)) / FS_HZ
    h = np.zeros_like(t)
    for f, tau, w in comps:
        h += gain * w * np.exp(-t / (tau * decay_factor)) * np.sin(2 * np.pi * f * t)
    return h


def train(times_s: np.ndarray, amps: np.ndarray, n: int, delay_s: float) -> np.ndarray:
    """Unit impulses at the given times (nearest sample), weighted."""
    x = np.zeros(n)
    idx = np.round((np.asarray(times_s) + delay_s) * FS_HZ).astype(int)
    ok = (idx >= 0) & (idx < n)
    np.add.at(x, idx[ok], np.asarray(amps)[ok])
    return x


def idle(name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Engine idle: firing orders with random phases plus noise, at Table 1's Q2."""
    orders, noise = IDLE_SHAPE[name]
    t = np.arange(n) / FS_HZ
    x = sum(
        a * np.sin(2 * np.pi * FIRING_HZ * (k + 1) * t + rng.uniform(0, 2 * np.pi))
        for k, a in enumerate(orders)
    )
    x = x + noise * rng.standard_normal(n)
    target_q2 = TABLE1[name][1]
    return x * np.sqrt(target_q2 / np.mean(x**2))


def fit_response(name: str, idle_x: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """(gain, decay factor) of the impulse response so a steady groan meets Table 1.

    Fits Q1 and Q2 of idle + a 76 Hz groan over 1 s (the gain to Q1 alone
    for the wheel arch, decay factor 1).
    """
    n = FS_HZ
    times, _ = groan_impulses(rng, 0.0, 1.2, 76.0)
    steady = train(times, np.ones_like(times), n + FS_HZ // 5, 0.0)
    q1_target, q2_target = TABLE1[name][2], TABLE1[name][3]
    fit_q2 = name != "wheel_arch"

    def groan(gain: float, decay: float) -> np.ndarray:
        y = signal.fftconvolve(steady, impulse_response(name, gain, decay))[: len(steady)]
        return y[FS_HZ // 10 : FS_HZ // 10 + n] + idle_x[:n]

    def residual(log_p: np.ndarray) -> np.ndarray:
        decay = float(np.exp(log_p[1])) if fit_q2 else 1.0
        q = q_metrics(groan(float(np.exp(log_p[0])), decay), FS_HZ)
        res = [np.log(q["Q1"] / q1_target)]
        if fit_q2:
            res.append(np.log(q["Q2"] / q2_target))
        return np.array(res)

    start = np.zeros(2 if fit_q2 else 1)
    sol = optimize.least_squares(residual, start, bounds=(np.log(0.05), np.log(20.0)))
    return float(np.exp(sol.x[0])), float(np.exp(sol.x[1])) if fit_q2 else 1.0


def make_events(rng: np.random.Generator) -> list[TrueEvent]:
    """The events of ``groan-run.wav`` in time order (labels as in paper Fig. 5)."""
    events = [TrueEvent("A", "creak", (0.80,), 0.9, None)]
    for label, start, length, rate in (
        ("C", 1.80, 1.10, 76.0),
        ("F", 5.00, 1.60, 75.5),
        ("H", 8.00, 0.70, 76.5),
    ):
        times, _ = groan_impulses(rng, start, length, rate)
        events.append(TrueEvent(label, "groan", tuple(np.round(times, 6)), 1.0, rate))
    events.append(TrueEvent("B", "creak", (3.90, 3.9135), 0.8, None))
    return sorted(events, key=lambda e: e.start_s)


def synthesize(events: list[TrueEvent], duration_s: float, rng: np.random.Generator):
    """(n, 4) physical samples: idle on every channel plus every event."""
    n = int(duration_s * FS_HZ)
    data = np.zeros((n, len(CHANNELS)))
    for j, ch in enumerate(CHANNELS):
        base = idle(ch.name, n, rng)
        data[:, j] = base
        if not events:
            continue
        gain, decay = fit_response(ch.name, base, rng)
        for ev in events:
            times = np.asarray(ev.impulse_times_s)
            if ev.kind == "groan":
                amps = groan_amplitudes(times) * ev.amplitude
                h = impulse_response(ch.name, gain, decay)
            else:
                amps = np.full(len(times), ev.amplitude)
                h = impulse_response(ch.name, gain, decay * CREAK_DECAY_FACTOR)
            pulses = train(times, amps, n, DELAY_S[ch.name])
            data[:, j] += signal.oaconvolve(pulses, h)[:n]
    return data


def write_readme(path: Path, events: list[TrueEvent], data: np.ndarray, seed: int) -> None:
    rows = []
    for ev in events:
        rate = f"{ev.rate_hz:.1f}" if ev.rate_hz else "-"
        rows.append(
            f"| {ev.label} | {ev.kind} | {ev.start_s:.4f} | {ev.end_s:.4f} | "
            f"{len(ev.impulse_times_s)} | {rate} |"
        )
    peaks = ", ".join(
        f"{ch.name} {np.abs(data[:, j]).max():.3g} {ch.unit}" for j, ch in enumerate(CHANNELS)
    )
    text = f"""# Sample recordings (synthetic)

These recordings are **synthetic**, written by `scripts/make_samples.py`
(seed {seed}); they are not measurements. They imitate the vehicle test of
Crowther & Singh (2008), section 3: 48 kHz, strut and caliper accelerometers
(g), wheel-arch and driver's-ear microphones (Pa), 16-bit PCM with a per-channel
`scale` in the JSON sidecar.

- `groan-run.wav` / `groan-run.json`: {DURATION_S:g} s. Engine idle throughout
  (firing frequency {FIRING_HZ:g} Hz and orders 2-4 plus noise, at the
  no-groan Q2 of the paper's Table 1), two creak events (one or two impulses
  and a slower decay) and three groan events: stick-slip impulses repeating at
  the rate below, each exciting decaying resonances, so the orders 2x, 3x, 4x
  ... of the rate appear in the spectrum. A steady groan is scaled to the
  paper's Table 1 groan Q1 and Q2 (wheel arch: Q1 only). Peak |x|: {peaks}.
- `idle.wav` / `idle.json`: {IDLE_DURATION_S:g} s of engine idle alone; `groanmeter
  detect` finds no event in it, and it is the no-groan reference of Table 1
  (`groanmeter metrics data-samples/groan-run.wav --reference data-samples/idle.wav`).

True events of `groan-run.wav` (times of the first and last stick-slip
impulse, s; the microphones hear them 0.8 ms and 4 ms later; a creak's decay
lasts beyond its last impulse):

| label | kind | first impulse (s) | last impulse (s) | impulses | rate (Hz) |
|---|---|---|---|---|---|
{chr(10).join(rows)}

Regenerate with `python scripts/make_samples.py` (byte-identical for the same seed).
"""
    path.write_text(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent.parent / "data-samples")
    parser.add_argument("--seed", type=int, default=2008)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    rng = np.random.default_rng(args.seed)
    events = make_events(rng)
    data = synthesize(events, DURATION_S, rng)
    write_soundfile(args.out / "groan-run.wav", data, FS_HZ, CHANNELS, subtype="PCM_16")

    idle_rng = np.random.default_rng(args.seed + 1)
    idle_data = synthesize([], IDLE_DURATION_S, idle_rng)
    write_soundfile(args.out / "idle.wav", idle_data, FS_HZ, CHANNELS, subtype="PCM_16")
    write_readme(args.out / "README.md", events, data, args.seed)


if __name__ == "__main__":
    main()
