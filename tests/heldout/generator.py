"""Held-out recordings: generate one in memory, or a whole named set on disk.

Usage (from the repository root)::

    python -m tests.heldout.generator --set controls --out /tmp/heldout/controls --jobs 2

Each recording is a test drive in the paper's protocol: the vehicle stands with the
engine idling and the driver releases the brake 3-6 times (default 4 in 15 s), the
brake fully applied between releases. The model (:mod:`.model`: random parameters
across issue 12's ranges plus the hidden effects) is integrated over the whole
record by the event-located DOP853 solver (:mod:`.solver`), and its caliper and
rotor accelerations go through the sensor paths (:mod:`.sensors`). Every release
must groan: when one gives fewer than :data:`MIN_CYCLES` stick-slip cycles (or does
not end with the re-application) it is drawn again from the same random stream,
and the number of redraws is kept in the truth.

Files per recording ``<name>``: ``<name>.wav`` (32-bit float) or ``<name>.flac``
(24-bit, with a ``scale`` per channel), the sidecar ``<name>.json`` and the truth
``<name>.truth.json``; per set ``manifest.json``. Everything is reproducible bit
for bit from the set's fixed :data:`SET_ENTROPY` (README: the seed scheme).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
import soundfile

from .forcing import CaseIRelease, FallRelease, NoisyRelease, Pedal, Release
from .model import (
    EFFECT_RANGES,
    FEEDBACK_X_REF_M,
    PAPER_PARAMS,
    UNKNOWN_EFFECTS,
    B,
    EnginePhase,
    G,
    Model,
    R,
)
from .sensors import draw_sensors, oversampling, record_channels
from .solver import (
    COARSE_MAX_STEP_S,
    FINE_MAX_STEP_S,
    GUARD_SAMPLES,
    RTOL,
    STICK,
    SolverError,
    Trajectory,
    cycles,
    integrate,
)

GENERATOR_VERSION = "1.0"

#: A release must give at least this many stick-slip cycles (slip then re-stick).
MIN_CYCLES = 15
#: Draws of one release before the model parameters are drawn again.
MAX_RELEASE_DRAWS = 8
#: Draws of the model parameters before the recording is given up (4 in round 1; round 2
#: has a strong pad damping, effects-10, that needed more).
MAX_MODEL_DRAWS = 12
#: Quiet (applied) time before a release within its slot, s.
PRE_S = 0.3
#: Fine-step time after the re-application, s; the groan must have ended by then.
RING_S = 0.3
#: Quiet time after the fine-step window, before the slot ends, s.
POST_S = 0.15
#: Probability of each release shape.
RELEASE_KINDS = {"case_I": 0.4, "fall": 0.35, "noisy": 0.25}
#: Sample rates and their probabilities.
SAMPLE_RATES_HZ = {48000.0: 0.7, 44100.0: 0.1, 24000.0: 0.1, 16000.0: 0.1}
#: Applied brake force between releases, multiples of the slip line.
APPLIED_RANGE = (1.5, 2.5)
#: Random streams per recording, in spawn order.
STREAMS = ("layout", "model", "forcing", "sensors", "noise", "units")
#: Accelerometer unit choices; "mixed" draws g or m/s^2 per recording (50 %).
ACCEL_UNITS = ("g", "m/s^2", "mixed")

#: Fixed entropy of each set's numpy SeedSequence. The evaluation sets are in their twelfth
#: round (0x...0Bxx). Each earlier round was diagnosed once and then seen while a fix was
#: found: round 1 (0x...0001-0004, 2026-12-17) the cycle extraction; round 2
#: (0x...0101-0104, 2026-12-18) the engine-idle lock of the order ratios; round 3
#: (0x...0201-0204, 2026-12-18) a period-2 orbit read at half its slip rate; round 4
#: (0x...0301-0304, 2026-12-22) a drifting period taken for the slip's duration; round 5
#: (0x...0401-0404, 2026-12-22) the force sensor's lag in the force-timing test, and the
#: oracle; round 6 (0x...0501-0504, 2026-12-24) mu_k bounded to what vehicles do; round 7
#: (0x...0601-0604, 2026-12-24) the force-timing candidate's nesting; round 8
#: (0x...0701-0704, 2026-12-24) the below-floor reduction rule; round 9 (0x...0801-0804,
#: 2026-12-24) the effect scan; round 10 (0x...0901-0904, 2026-12-25) the caliper modes
#: the baseline absorbs (the recalibration search); round 11 (0x...0A01-0A04, 2026-12-25)
#: the controls that even the true model does not fit within the noise floor; round 12
#: (0x...0B01-0B04, 2026-12-25) the baseline's start on every orbit type. None of them
#: tests anything held out any more.
SET_ENTROPY = {
    "controls": 0x6E0D_C0A7_0C01,
    "effects": 0x6E0D_C0A7_0C02,
    "two_effects": 0x6E0D_C0A7_0C03,
    "unknown_effect": 0x6E0D_C0A7_0C04,
    "smoke": 0x6E0D_C0A7_0005,
    "campaign": 0x6E0D_C0A7_0006,
}
#: Retired rounds with today's set sizes, remade with ``--round`` (development data now):
#: round 8 holds the README's two-effect example, round 12 the previous evaluation.
RETIRED_ROUNDS = {
    12: {
        "controls": 0x6E0D_C0A7_0B01,
        "effects": 0x6E0D_C0A7_0B02,
        "two_effects": 0x6E0D_C0A7_0B03,
        "unknown_effect": 0x6E0D_C0A7_0B04,
    },
    11: {
        "controls": 0x6E0D_C0A7_0A01,
        "effects": 0x6E0D_C0A7_0A02,
        "two_effects": 0x6E0D_C0A7_0A03,
        "unknown_effect": 0x6E0D_C0A7_0A04,
    },
    10: {
        "controls": 0x6E0D_C0A7_0901,
        "effects": 0x6E0D_C0A7_0902,
        "two_effects": 0x6E0D_C0A7_0903,
        "unknown_effect": 0x6E0D_C0A7_0904,
    },
    9: {
        "controls": 0x6E0D_C0A7_0801,
        "effects": 0x6E0D_C0A7_0802,
        "two_effects": 0x6E0D_C0A7_0803,
        "unknown_effect": 0x6E0D_C0A7_0804,
    },
    8: {
        "controls": 0x6E0D_C0A7_0701,
        "effects": 0x6E0D_C0A7_0702,
        "two_effects": 0x6E0D_C0A7_0703,
        "unknown_effect": 0x6E0D_C0A7_0704,
    },
}


class GenerationError(RuntimeError):
    """A recording could not be made (no groaning release within the draws)."""


@dataclass(frozen=True)
class RecordingSpec:
    """What one recording of a set must have; everything else is drawn.

    Attributes
    ----------
    effects : tuple of str
        Hidden effects (names of :data:`.model.EFFECT_RANGES`).
    brake_channel : "draw", None, "force" or "pressure"
        The brake input channel; "draw": none 55 %, force 30 %, pressure 15 %.
    n_releases, duration_s : int, float or None
        None: 4 releases in 15 s with probability 0.75, else 3-6 in 12-20 s.
    """

    effects: tuple[str, ...] = ()
    brake_channel: str | None = "draw"
    n_releases: int | None = None
    duration_s: float | None = None


def _set_specs() -> dict[str, list[RecordingSpec]]:
    # round 8: 6 per identifiable effect and 30 controls (4 and 20 before: one recording
    # swung a criterion more than a fix did), 3 lags with a force channel (2 before)
    effects = (
        [RecordingSpec(("stribeck",))] * 6
        + [RecordingSpec(("caliper_mode",))] * 6
        + [RecordingSpec(("pad_viscous",))] * 6
        + [RecordingSpec(("torque_ripple",), brake_channel="force")] * 2
        + [RecordingSpec(("hydraulic_lag",), brake_channel="force")] * 3
        + [RecordingSpec(("hydraulic_lag",), brake_channel=None)]
    )
    return {
        "controls": [RecordingSpec()] * 30,
        "effects": effects,
        "two_effects": [
            RecordingSpec(("stribeck", "caliper_mode")),
            RecordingSpec(("pad_viscous", "caliper_mode")),
            RecordingSpec(("stribeck", "pad_viscous")),
            RecordingSpec(("caliper_mode", "hydraulic_lag"), brake_channel="force"),
        ],
        "unknown_effect": [
            RecordingSpec(("normal_force_feedback",)),
            RecordingSpec(("rotor_mode",)),
            RecordingSpec(("normal_force_feedback",), brake_channel="force"),
        ],
        # benchmarks/campaign_bench.py: the held-out kinds, drawn apart from the
        # evaluated sets so that timing runs never diagnose them
        "campaign": [RecordingSpec()] * 10
        + [effects[i] for i in (0, 1, 6, 7, 12, 13, 18, 19, 20, 23)],
        "smoke": [
            RecordingSpec((), brake_channel="force", n_releases=2, duration_s=8.0),
            RecordingSpec(("stribeck",), brake_channel=None, n_releases=2, duration_s=8.0),
            RecordingSpec(
                ("caliper_mode",), brake_channel="pressure", n_releases=2, duration_s=8.0
            ),
        ],
    }


#: The named sets: per recording its spec.
SETS: dict[str, list[RecordingSpec]] = _set_specs()


def set_entropy(set_name: str, round_: int | None = None) -> int:
    """The entropy of ``set_name``: today's (:data:`SET_ENTROPY`), or a retired round's."""
    if round_ is not None and round_ not in RETIRED_ROUNDS:
        raise KeyError(f"round {round_} cannot be remade; retired: {sorted(RETIRED_ROUNDS)}")
    entropies = SET_ENTROPY if round_ is None else RETIRED_ROUNDS[round_]
    if set_name not in entropies:
        raise KeyError(f"unknown set {set_name!r}; known: {', '.join(entropies)}")
    return entropies[set_name]


def recording_seed(set_name: str, index: int, round_: int | None = None) -> np.random.SeedSequence:
    """The SeedSequence of recording ``index`` of ``set_name``: child ``index`` of the set's
    (today's, or that of the retired round ``round_``)."""
    return np.random.SeedSequence(set_entropy(set_name, round_), spawn_key=(index,))


# -- draws -------------------------------------------------------------------------------
def _pick(rng: np.random.Generator, choices: dict):
    keys = list(choices)
    return keys[int(rng.choice(len(keys), p=np.array(list(choices.values()), dtype=float)))]


def draw_layout(rng: np.random.Generator, spec: RecordingSpec) -> dict:
    """Sample rate, record length, number of releases, brake channel of one recording."""
    fs = float(_pick(rng, SAMPLE_RATES_HZ))
    if spec.n_releases is not None:
        n, duration = spec.n_releases, float(spec.duration_s)
    elif rng.random() < 0.75:
        n, duration = 4, 15.0
    else:
        duration = float(rng.uniform(12.0, 20.0))
        n = int(rng.integers(3, min(6, int(duration // 2.6)) + 1))
    brake = spec.brake_channel
    if brake == "draw":
        brake = _pick(rng, {None: 0.55, "force": 0.30, "pressure": 0.15})
    return {"sample_rate_hz": fs, "duration_s": duration, "n_releases": n, "brake_channel": brake}


def draw_params(rng: np.random.Generator) -> dict[str, float]:
    """Model parameters across issue 12's ranges (uniform), the rest at the paper's values.

    mu_s 0.5-0.7, mu_k/mu_s 0.6-0.75; kb, kd, kt x 0.85-1.15; cb, cd, ct x 0.75-1.25;
    dt 150-700 N m s/rad; Td x 0.9-1.1; Jd, Jr, Jb, Jt x 0.95-1.05; dd, rb as the paper.
    """
    p = dict(PAPER_PARAMS)
    p["mu_s"] = float(rng.uniform(0.5, 0.7))
    p["mu_k"] = p["mu_s"] * float(rng.uniform(0.6, 0.75))
    for name in ("kb", "kd", "kt"):
        p[name] *= float(rng.uniform(0.85, 1.15))
    for name in ("cb", "cd", "ct"):
        p[name] *= float(rng.uniform(0.75, 1.25))
    p["dt"] = float(rng.uniform(150.0, 700.0))
    p["Td"] *= float(rng.uniform(0.9, 1.1))
    for name in ("Jd", "Jr", "Jb", "Jt"):
        p[name] *= float(rng.uniform(0.95, 1.05))
    return p


def draw_engine(rng: np.random.Generator) -> EnginePhase:
    """Idle firing frequency 22-28 Hz with two slow wander terms of at most 0.3 Hz together."""
    total = float(rng.uniform(0.1, 0.3))
    split = float(rng.uniform(0.2, 0.8))
    wander = [
        (total * split, float(rng.uniform(0.05, 0.2)), float(rng.uniform(-math.pi, math.pi))),
        (total * (1 - split), float(rng.uniform(0.2, 0.6)), float(rng.uniform(-math.pi, math.pi))),
    ]
    return EnginePhase(float(rng.uniform(22.0, 28.0)), wander)


def draw_effect(rng: np.random.Generator, name: str, engine: EnginePhase) -> dict:
    """Parameters of effect ``name`` drawn in :data:`.model.EFFECT_RANGES` (log or linear)."""
    if name not in EFFECT_RANGES:
        raise KeyError(f"unknown effect {name!r}; known: {', '.join(EFFECT_RANGES)}")
    effect: dict = {"name": name}
    for key, (lo, hi, scale) in EFFECT_RANGES[name].items():
        if scale == "log":
            effect[key] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        else:
            effect[key] = float(rng.uniform(lo, hi))
    if name == "torque_ripple":
        effect["f_hz"] = engine.f0_hz
        effect["follows_engine_wander"] = True
    if name == "normal_force_feedback":
        effect["x_ref_m"] = FEEDBACK_X_REF_M
    return effect


def draw_kinds(rng: np.random.Generator, n: int) -> list[str]:
    """Release shapes, at least two different ones when there are two releases or more."""
    while True:
        kinds = [_pick(rng, RELEASE_KINDS) for _ in range(n)]
        if n < 2 or len(set(kinds)) > 1:
            return kinds


def draw_release(
    rng: np.random.Generator,
    kind: str,
    *,
    slip_line_n: float,
    slot: tuple[float, float],
    applied_before_n: float,
) -> Release:
    """One release of ``kind`` that fits (with its ring-down) inside ``slot`` (s)."""
    budget = slot[1] - slot[0] - PRE_S - RING_S - POST_S
    ease = float(rng.uniform(0.2, 0.6))
    rise = float(rng.uniform(0.1, 0.3))
    after = slip_line_n * float(rng.uniform(*APPLIED_RANGE))
    common = {"applied_before_n": applied_before_n, "applied_after_n": after}
    common.update(ease_s=ease, rise_s=rise, slip_line_n=slip_line_n)

    def place(span_s: float) -> float:
        slack = budget - span_s
        if slack < 0:
            raise GenerationError(f"a {span_s:.2f} s release does not fit a {budget:.2f} s slot")
        return slot[0] + PRE_S + float(rng.uniform(0.0, slack))

    if kind == "case_I":
        gamma, beta = float(rng.uniform(150.0, 350.0)), float(rng.uniform(20.0, 70.0))
        tau = math.atanh(0.99) / beta
        extra = ease + rise + 2 * tau + math.atanh(0.5) / beta
        length = float(rng.uniform(0.6, max(0.6, min(2.0, budget - extra))))
        start = place(extra + length)
        return CaseIRelease(
            gamma_n=gamma, beta_per_s=beta, length_s=length, start_s=start, **common
        )
    if kind == "fall":
        fall = float(rng.uniform(0.1, 0.6))
        low = max(0.6, fall + 0.3)
        hold = float(rng.uniform(low, max(low, min(2.0, budget - ease - rise))))
        start = place(ease + hold + rise)
        return FallRelease(
            above_n=float(rng.uniform(10.0, 60.0)),
            depth_n=float(rng.uniform(20.0, 350.0)),
            fall_s=fall,
            hold_s=hold,
            start_s=start,
            **common,
        )
    if kind == "noisy":
        step = float(rng.uniform(0.03, 0.06))
        hold = float(rng.uniform(0.8, max(0.8, min(2.0, budget - ease))))
        n_knots = int(hold // step) + 1
        above = float(rng.uniform(10.0, 40.0))
        target = float(rng.uniform(40.0, 300.0))
        sigma = float(rng.uniform(60.0, 200.0))  # N / sqrt(s)
        ramp = np.clip(np.arange(n_knots) * step / float(rng.uniform(0.1, 0.4)), 0.0, 1.0)
        walk = np.cumsum(sigma * math.sqrt(step) * rng.standard_normal(n_knots))
        walk -= walk[0]
        depth = -above + (target + above) * ramp + walk * ramp
        low, high = 20.0, 350.0
        settled = ramp >= 1.0
        # reflect the settled part into [low, high]: the driver keeps it groaning
        d = depth[settled]
        d = np.where(d < low, 2 * low - d, d)
        d = np.where(d > high, 2 * high - d, d)
        depth[settled] = np.clip(d, low, high)
        start = place(ease + (n_knots - 1) * step)
        return NoisyRelease(
            above_n=above, knots_n=depth.tolist(), knot_step_s=step, start_s=start, **common
        )
    raise KeyError(f"unknown release kind {kind!r}")


# -- simulation --------------------------------------------------------------------------
def release_summary(transitions, release: Release, slot_end_s: float) -> dict:
    """Groan start/end, slip and cycle counts and the orbit of one release's transitions."""
    inside = [tr for tr in transitions if release.start_s <= tr.time_s < slot_end_s]
    slips = [tr.time_s for tr in inside if tr.kind == "slip"]
    sticks = [tr.time_s for tr in inside if tr.kind == "stick"]
    rows = cycles(inside)
    summary = {
        "groan_start_s": slips[0] if slips else None,
        "groan_end_s": sticks[-1] if sticks else None,
        "last_slip_s": slips[-1] if slips else None,
        "n_slips": len(slips),
        "n_cycles": len(sticks),
        "n_reversals": sum(
            1
            for a, b in zip(inside, inside[1:], strict=False)
            if (a.kind, b.kind) == ("slip", "slip")
        ),
    }
    if len(rows) >= 5:
        keep = rows[len(rows) // 5 : len(rows) - len(rows) // 5]
        period = keep[:, 2] - keep[:, 0]
        summary.update(
            orbit_hz=float(1.0 / np.median(period)),
            orbit_slip_s=float(np.median(keep[:, 1] - keep[:, 0])),
            orbit_stick_s=float(np.median(keep[:, 2] - keep[:, 1])),
            orbit_period_spread=float(
                (np.percentile(period, 90) - np.percentile(period, 10)) / np.median(period)
            ),
        )
    else:
        summary.update(
            orbit_hz=None, orbit_slip_s=None, orbit_stick_s=None, orbit_period_spread=None
        )
    return summary


def _step_limit(window: tuple[float, float]):
    """Fine steps inside ``window`` (s), coarse outside without stepping into it."""
    a, b = window

    def limit(t_s: float) -> float:
        if a <= t_s <= b:
            return FINE_MAX_STEP_S
        if t_s < a:
            return max(FINE_MAX_STEP_S, min(COARSE_MAX_STEP_S, a - t_s))
        return COARSE_MAX_STEP_S

    return limit


def simulate_record(model: Model, layout: dict, rng: np.random.Generator):
    """Integrate the whole record, drawing each release until it groans.

    Returns
    -------
    trajectory : Trajectory over [0, duration_s]
    pedal : Pedal, the commanded force
    releases : list of dict (forcing, redraws, groan summary)

    Raises
    ------
    GenerationError
        A release did not groan in :data:`MAX_RELEASE_DRAWS` draws.
    """
    n, duration = layout["n_releases"], layout["duration_s"]
    slip_line = model.command_slip_line_n
    pedal = Pedal(slip_line * float(rng.uniform(*APPLIED_RANGE)))
    kinds = draw_kinds(rng, n)
    trajectory = Trajectory()
    t, y, phase = 0.0, model.idle_state(pedal.first_applied_n), STICK
    releases = []
    for k in range(n):
        slot = (duration * k / n, duration * (k + 1) / n)
        failures = []
        for _ in range(MAX_RELEASE_DRAWS):
            release = draw_release(
                rng,
                kinds[k],
                slip_line_n=slip_line,
                slot=slot,
                applied_before_n=pedal.applied_before(k),
            )
            pedal.set_release(k, release)
            trajectory.truncate(slot[0])
            window = (release.start_s, release.end_s + RING_S)
            try:
                _, y_end, phase_end = integrate(
                    model,
                    pedal,
                    t,
                    y,
                    phase,
                    slot[1],
                    trajectory=trajectory,
                    max_step_s=_step_limit(window),
                )
            except SolverError as exc:  # a singular grazing case: draw the release again
                failures.append({"solver_error": str(exc)})
                continue
            summary = release_summary(trajectory.transitions, release, slot[1])
            early = [tr for tr in trajectory.transitions if slot[0] <= tr.time_s < release.start_s]
            # the groan must end inside the fine-step window (and so before the slot ends)
            late = summary["groan_end_s"] is not None and summary["groan_end_s"] > window[1]
            if summary["n_cycles"] >= MIN_CYCLES and phase_end == STICK and not early and not late:
                break
            failures.append(
                {
                    "n_cycles": summary["n_cycles"],
                    "ended_sticking": phase_end == STICK,
                    "late": late,
                }
            )
        else:
            raise GenerationError(
                f"release {k} ({kinds[k]}) gave no groan in {MAX_RELEASE_DRAWS} draws: {failures}"
            )
        releases.append(
            {"index": k, "kind": kinds[k], "redraws": len(failures), "failed_draws": failures}
            | summary
            | {"forcing": release.describe()}
        )
        t, y, phase = slot[1], y_end, phase_end
    return trajectory, pedal, releases


def sample_accelerations(
    model: Model, trajectory: Trajectory, pedal, t_s: np.ndarray, chunk: int = 1 << 17
):
    """Caliper and rotor accelerations rb theta'' / g (g) at times ``t_s``."""
    caliper = np.empty(t_s.size)
    rotor = np.empty(t_s.size)
    for a in range(0, t_s.size, chunk):
        tt = t_s[a : a + chunk]
        y, phase = trajectory.states(tt, model.n_state)
        acc = model.acceleration(tt, y, phase, pedal)
        caliper[a : a + chunk] = model.rb * acc[B] / G
        rotor[a : a + chunk] = model.rb * acc[R] / G
    return caliper, rotor


@dataclass
class Recording:
    """One generated recording in memory.

    Attributes
    ----------
    data : (n_samples, n_channels) float array, channel units
    sample_rate_hz : float
    channels : list of dict, the sidecar's channel entries
    truth : dict, everything that was drawn and what the model did
    """

    data: np.ndarray
    sample_rate_hz: float
    channels: list[dict]
    truth: dict


def generate_recording(
    spec: RecordingSpec,
    seed: np.random.SeedSequence | int,
    *,
    accel_unit: str = "g",
) -> Recording:
    """Draw, simulate and record one recording (in memory).

    Parameters
    ----------
    spec : RecordingSpec
        Hidden effects and brake channel (and optionally the layout).
    seed : SeedSequence or int
        The recording's seed; :data:`STREAMS` are spawned from it.
    accel_unit : "g", "m/s^2" or "mixed"
        Unit of the accelerometer channels ("mixed": drawn, g or m/s^2 at 50 %).
    """
    if accel_unit not in ACCEL_UNITS:
        raise ValueError(f"accel_unit {accel_unit!r} is not one of {', '.join(ACCEL_UNITS)}")
    start = time.perf_counter()
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    streams = dict(
        zip(STREAMS, (np.random.default_rng(s) for s in seq.spawn(len(STREAMS))), strict=True)
    )
    layout = draw_layout(streams["layout"], spec)
    if accel_unit == "mixed":
        accel_unit = "m/s^2" if streams["units"].random() < 0.5 else "g"
    model_failures = []
    for _ in range(MAX_MODEL_DRAWS):
        params = draw_params(streams["model"])
        engine = draw_engine(streams["model"])
        effects = [draw_effect(streams["model"], name, engine) for name in spec.effects]
        model = Model(params, effects, engine=engine)
        try:
            trajectory, pedal, releases = simulate_record(model, layout, streams["forcing"])
            break
        except GenerationError as exc:
            model_failures.append({"params": params, "effects": effects, "reason": str(exc)})
    else:
        raise GenerationError(f"no groaning model in {MAX_MODEL_DRAWS} draws: {model_failures[-1]}")
    simulated = time.perf_counter()

    fs = layout["sample_rate_hz"]
    factor = oversampling(fs)
    n_out = int(round(layout["duration_s"] * fs))
    # round() can put the last sample up to half a sample past the drawn duration, where
    # the integration ends: that sample takes the end state
    t_int = np.minimum(np.arange(n_out * factor) / (fs * factor), layout["duration_s"])
    caliper_g, rotor_g = sample_accelerations(model, trajectory, pedal, t_int)
    t_out = t_int[::factor]
    groan = np.zeros(n_out, dtype=bool)
    for rel in releases:
        groan |= (t_out >= rel["groan_start_s"]) & (t_out <= rel["groan_end_s"])
    setup = draw_sensors(streams["sensors"], brake_channel=layout["brake_channel"])
    data, channels, levels = record_channels(
        setup,
        caliper_g=caliper_g,
        rotor_g=rotor_g,
        fs_out_hz=fs,
        factor=factor,
        firing_phase_rad=engine(t_int),
        groan_mask=groan,
        brake_command_n=pedal(t_out) if layout["brake_channel"] else None,
        accel_unit=accel_unit,
        noise_rng=streams["noise"],
    )
    truth = {
        "generator": "tests.heldout.generator",
        "generator_version": GENERATOR_VERSION,
        "seed": {
            "entropy": int(seq.entropy) if isinstance(seq.entropy, int) else list(seq.entropy),
            "spawn_key": list(seq.spawn_key),
            "streams": list(STREAMS),
        },
        "spec": {"effects": list(spec.effects), "brake_channel": spec.brake_channel},
        **layout,
        "accel_unit": accel_unit,
        "params": model.params,
        "paper_params": dict(PAPER_PARAMS),
        "slip_line_n": model.slip_line_n,
        "command_slip_line_n": model.command_slip_line_n,
        "effects": effects,
        "engine": engine.describe(),
        "model_redraws": len(model_failures),
        "failed_models": model_failures,
        "releases": releases,
        "sensors": setup,
        "sensor_gains": {
            name: spec["gain"]
            for name, spec in setup.items()
            if isinstance(spec, dict) and "gain" in spec
        },
        "levels": levels,
        "solver": {
            "method": "scipy DOP853, event-located on the dense output",
            "rtol": RTOL,
            "guard_samples_per_step": GUARD_SAMPLES,
            "fine_max_step_s": FINE_MAX_STEP_S,
            "coarse_max_step_s": COARSE_MAX_STEP_S,
            "n_steps": trajectory.n_steps,
            "n_transitions": len(trajectory.transitions),
            "internal_rate_hz": fs * factor,
        },
        "timing_s": {"simulate": simulated - start, "total": time.perf_counter() - start},
    }
    return Recording(data, fs, channels, truth)


# -- files -------------------------------------------------------------------------------
def _replace_atomically(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _clear_peak_timestamp(path: Path) -> None:
    """Zero the write time libsndfile puts in a float WAV's PEAK chunk (bit-for-bit files).

    The chunk is "PEAK", its size (4 bytes), a version (4) and a time stamp (4,
    seconds since 1970; 0 means none) near the start of the file.
    """
    with open(path, "r+b") as f:
        head = f.read(256)
        at = head.find(b"PEAK")
        if at >= 0 and head[:4] == b"RIFF":
            f.seek(at + 12)
            f.write(bytes(4))


def write_recording(recording: Recording, path: str | Path) -> dict:
    """Write ``path`` (.wav: 32-bit float, .flac: 24-bit with per-channel scale), sidecar, truth.

    Returns the manifest entry of the recording.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".wav", ".flac"):
        raise ValueError(f"{path}: the recording must be .wav or .flac")
    channels = [dict(c) for c in recording.channels]
    data = recording.data
    if suffix == ".flac":
        subtype = "PCM_24"
        scales = 1.25 * np.max(np.abs(data), axis=0)
        scales[scales == 0] = 1.0
        for c, s in zip(channels, scales, strict=True):
            c["scale"] = float(s)
        data = data / scales
    else:
        subtype = "FLOAT"
        for c in channels:
            c["scale"] = 1.0
    fs = recording.sample_rate_hz
    sample_rate = int(fs) if float(fs).is_integer() else fs

    def write_audio(tmp: Path) -> None:
        soundfile.write(tmp, data, sample_rate, subtype=subtype, format=suffix[1:].upper())
        _clear_peak_timestamp(tmp)

    _replace_atomically(path, write_audio)
    sidecar = {"sample_rate": sample_rate, "channels": channels}
    for target, doc in (
        (path.with_suffix(".json"), sidecar),
        (path.with_suffix(".truth.json"), recording.truth),
    ):
        _replace_atomically(
            target, lambda tmp, doc=doc: tmp.write_text(json.dumps(doc, indent=2) + "\n")
        )
    truth = recording.truth
    return {
        "name": path.stem,
        "file": path.name,
        "sidecar": path.with_suffix(".json").name,
        "truth": path.with_suffix(".truth.json").name,
        "effects": [e["name"] for e in truth["effects"]],
        "not_in_groanmeter": [e["name"] for e in truth["effects"] if e["name"] in UNKNOWN_EFFECTS],
        "brake_channel": truth["brake_channel"],
        "sample_rate_hz": truth["sample_rate_hz"],
        "duration_s": truth["duration_s"],
        "n_releases": truth["n_releases"],
        "release_kinds": [r["kind"] for r in truth["releases"]],
        "orbit_hz": [r["orbit_hz"] for r in truth["releases"]],
        "release_redraws": [r["redraws"] for r in truth["releases"]],
        "model_redraws": truth["model_redraws"],
        "generate_s": truth["timing_s"]["total"],
    }


def _make_one(job: tuple) -> dict:
    set_name, index, out_dir, accel_unit, file_format, round_ = job
    spec = SETS[set_name][index]
    start = time.perf_counter()
    seed = recording_seed(set_name, index, round_)
    recording = generate_recording(spec, seed, accel_unit=accel_unit)
    entry = write_recording(recording, Path(out_dir) / f"{set_name}-{index:02d}.{file_format}")
    entry["wall_s"] = time.perf_counter() - start
    return entry


def generate_set(
    set_name: str,
    out_dir: str | Path,
    *,
    jobs: int = 1,
    accel_unit: str = "g",
    file_format: str = "wav",
    indices: Sequence[int] | None = None,
    progress=None,
    round_: int | None = None,
) -> dict:
    """Generate the recordings of ``set_name`` into ``out_dir`` and write its manifest.

    Parameters
    ----------
    set_name : str, a key of :data:`SETS`
    out_dir : path, created if missing
    jobs : int, worker processes
    accel_unit : "g", "m/s^2" or "mixed", unit of the accelerometer channels
    file_format : "wav" or "flac"
    indices : sequence of int, optional
        Only these recordings of the set (default all); the manifest lists what was made.
    progress : callable(str), optional, told about each finished recording
    round_ : int, optional
        A retired round (:data:`RETIRED_ROUNDS`) to remake instead of today's sets.

    Returns
    -------
    dict, the manifest (also written to ``out_dir/manifest.json``)
    """
    if set_name not in SETS:
        raise KeyError(f"unknown set {set_name!r}; known: {', '.join(SETS)}")
    entropy = set_entropy(set_name, round_)
    if file_format not in ("wav", "flac"):
        raise ValueError(f"file_format {file_format!r} is not 'wav' or 'flac'")
    size = len(SETS[set_name])
    indices = list(range(size)) if indices is None else [int(i) for i in indices]
    wrong = [i for i in indices if not 0 <= i < size]
    if wrong:
        raise ValueError(f"set {set_name!r} has recordings 0-{size - 1}, not index {wrong[0]}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs_list = [(set_name, i, str(out), accel_unit, file_format, round_) for i in indices]
    start = time.perf_counter()
    entries = []
    if jobs <= 1:
        results = map(_make_one, jobs_list)
        for entry in results:
            entries.append(entry)
            if progress:
                progress(f"{entry['name']}: {entry['wall_s']:.1f} s")
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for entry in pool.map(_make_one, jobs_list):
                entries.append(entry)
                if progress:
                    progress(f"{entry['name']}: {entry['wall_s']:.1f} s")
    manifest = {
        "set": set_name,
        "generator": "tests.heldout.generator",
        "generator_version": GENERATOR_VERSION,
        "seed": {
            "set_entropy": entropy,
            "round": round_,
            "recording": "SeedSequence(set_entropy, spawn_key=(index,))",
        },
        "accel_unit": accel_unit,
        "file_format": file_format,
        "complete": len(indices) == size,
        "jobs": jobs,
        "wall_s": time.perf_counter() - start,
        "cpu_s": sum(e["wall_s"] for e in entries),
        "recordings": entries,
    }
    target = out / "manifest.json"
    _replace_atomically(target, lambda tmp: tmp.write_text(json.dumps(manifest, indent=2) + "\n"))
    return manifest


@click.command()
@click.option(
    "--set", "set_name", required=True, type=click.Choice(sorted(SETS)), help="Set to make."
)
@click.option(
    "--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output folder."
)
@click.option(
    "--jobs", default=1, show_default=True, type=click.IntRange(1, 64), help="Worker processes."
)
@click.option(
    "--accel-unit",
    default="g",
    show_default=True,
    type=click.Choice(ACCEL_UNITS),
    help="Unit of the accelerometer channels; mixed: g or m/s^2 per recording.",
)
@click.option(
    "--format", "file_format", default="wav", show_default=True, type=click.Choice(["wav", "flac"])
)
@click.option(
    "--index",
    "indices",
    multiple=True,
    type=int,
    help="Make only recording INDEX of the set (repeat for several).",
)
@click.option(
    "--round",
    "round_",
    type=click.Choice([str(r) for r in sorted(RETIRED_ROUNDS)]),
    default=None,
    help="Remake a retired round's set (development data) instead of today's.",
)
def main(
    set_name: str,
    out_dir: str,
    jobs: int,
    accel_unit: str,
    file_format: str,
    indices: tuple,
    round_: str | None,
) -> None:
    """Generate the held-out set SET_NAME into OUT_DIR (recordings, truths, manifest.json)."""
    try:
        manifest = generate_set(
            set_name,
            out_dir,
            jobs=jobs,
            accel_unit=accel_unit,
            file_format=file_format,
            indices=indices or None,
            progress=lambda line: click.echo(line, err=True),
            round_=None if round_ is None else int(round_),
        )
    except (GenerationError, SolverError, OSError, ValueError) as exc:
        click.echo(f"Error: {out_dir}: {exc}", err=True)
        sys.exit(1)
    click.echo(
        f"{set_name}: {len(manifest['recordings'])} recordings in {out_dir} "
        f"({manifest['wall_s']:.1f} s wall, {manifest['cpu_s']:.1f} s in workers, jobs {jobs})"
    )


if __name__ == "__main__":
    main()
