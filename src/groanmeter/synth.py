"""Measured-like recordings with hidden physical effects (issues #4 and #12).

A synthetic test drive in the paper's protocol (section 3, docs/model.md section
1.1): the vehicle stands with the engine idling, and the driver releases the
brake slowly ``n_events`` times, the brake fully applied between events.
The model (with any hidden effects) is simulated event by event, and the
caliper and rotor accelerations (rb theta'' / g) are mapped through sensor
paths onto the four channels of the paper's measurement (``strut``,
``caliper`` in g; ``wheel_arch``, ``driver_ear`` in Pa), plus engine idle,
noise and optionally the brake input (``normal_force`` in N, or
``brake_pressure`` in bar): the commanded force as a line sensor sees it,
*before* any force-path effect (so a hidden hydraulic lag shows as a delay
between this channel and the groan).

Two presets (``variation``) say how much the vehicle and the rig vary:

``"vehicle"`` (the default) draws everything a real vehicle and test rig
vary, uniformly over the ranges of issue #12:

- model parameters (:func:`draw_vehicle_params`): mu_s 0.5-0.7, mu_k/mu_s
  0.6-0.75, kb kd kt within +-15 % and cb cd ct within +-25 % of the paper's,
  dt 150-700 N m s/rad, Td within +-10 %;
- releases (:func:`draw_forcing`, :data:`VEHICLE_RELEASES`): Case I-like
  (eqs. 11-12; gamma 150-350 N, beta 20-70 1/s, L 0.6-2 s), Case II-like
  (a fall to 20-350 N below the slip line over 0.1-0.6 s, a hold, a
  re-application) or driver-like (:class:`DriverRelease`: a smoothed random
  walk of the force 20-350 N below the slip line, then a re-application),
  each followed by the full application. Every release must groan (at least
  :data:`MIN_GROAN_CYCLES` stick-slip cycles, ending stuck); one that does
  not is redrawn, at most :data:`MAX_REDRAWS` times, and the redraws are
  counted in the truth;
- the rig (:func:`draw_rig`): an unknown gain 0.8-1.2 per channel; the
  caliper accelerometer's mounted resonance (2-8 kHz, Q 10-30); a strut path
  with one or two structural modes (80-400 Hz, Q 3-15); microphones behind
  band-passes and acoustic resonances; the recorder's anti-alias low-pass;
  engine idle at 22-28 Hz with orders 2-4 at random relative amplitudes and a
  slow wander; white, pink or brown noise at a random level per channel; the
  sample rate (48 kHz mostly, sometimes 44.1, 24 or 16 kHz); a brake sensor
  with a +-3 % gain error, noise and a 10-30 ms first-order lag.

``"nominal"`` is the generator diagnose was first tuned on, bit for bit: the
paper's parameters with dt = 200 (:data:`NOMINAL`), mu_k, kb, cb, Td, mu_s
perturbed by a few per cent (:data:`PARAM_SPREAD`), Case I- and Case II-like
releases (:data:`NOMINAL_RELEASES`), fixed sensor paths (:data:`SENSORS`),
idle at 23-25 Hz, white noise, +-3 % gains, 48 kHz.

The vehicle preset is simulated at an integer multiple of the sample rate
of at least :data:`RENDER_MIN_HZ`, passed through the sensor paths and the
anti-alias filter there, and decimated, as an analog chain before the
converter would be. Everything is drawn from ``seed`` (the vehicle preset
from four independent streams: model, releases, rig, noise), so a seed
gives the same recording bit for bit. The truth (every drawn value) is
returned separately and written to ``<name>.truth.json``, never into the
recording's sidecar.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.signal import bilinear, butter, lfilter, lfilter_zi, sosfilt, tf2sos

from groanmeter.effects.base import Effect
from groanmeter.effects.registry import parse_effect
from groanmeter.errors import ModelError
from groanmeter.io.atomic import atomic_path
from groanmeter.io.recording import Channel
from groanmeter.model.forcing import CaseI, Forcing
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.sim import simulate
from groanmeter.sim.result import SimResult

Variation = Literal["vehicle", "nominal"]
#: The presets of :func:`synthesize` (``variation``).
VARIATIONS: tuple[str, ...] = ("vehicle", "nominal")

#: The synthetic vehicle of the nominal preset before perturbation: the paper's parameters
#: with the Case II vehicle damping dt = 200 N m s/rad (a creeping vehicle, docs/model.md
#: section 2.1), which is also the start model of ``compare.fit``.
NOMINAL = ModelParams(dt=200.0)

#: Nominal preset: relative standard deviation of the base-parameter perturbation (-).
PARAM_SPREAD = {"mu_k": 0.03, "kb": 0.04, "cb": 0.10, "Td": 0.03, "mu_s": 0.015}

#: Nominal preset: relative standard deviation of each sensor's gain error (-).
GAIN_SPREAD = 0.03

#: The paper's model (docs/model.md section 2.1, the ModelParams defaults) around which the
#: vehicle preset draws; its dt (600, Case I) is replaced by a draw over the whole range.
PAPER = ModelParams()

#: Vehicle preset: parameters drawn uniformly in an absolute range (lo, hi), their units.
VEHICLE_PARAM_RANGES = {"mu_s": (0.5, 0.7), "dt": (150.0, 700.0)}

#: Vehicle preset: mu_k is a uniform fraction (lo, hi) of the drawn mu_s.
VEHICLE_MU_RATIO = (0.6, 0.75)

#: Vehicle preset: parameters drawn as a uniform factor (lo, hi) on the paper's value.
VEHICLE_PARAM_FACTORS = {
    "kb": (0.85, 1.15),
    "kd": (0.85, 1.15),
    "kt": (0.85, 1.15),
    "cb": (0.75, 1.25),
    "cd": (0.75, 1.25),
    "ct": (0.75, 1.25),
    "Td": (0.9, 1.1),
}

#: Simulated time after the re-application during which the motion rings down (s).
RING_DOWN_S = 0.25

#: Fade applied at the end of each simulated window so it joins the idle record (s).
FADE_S = 0.05

#: Minimum quiet time (brake applied) between events and at the record ends (s).
GAP_S = 0.4

#: Shortest slot (record length / events) per preset, s: room for the shortest release.
MIN_SLOT_S = {"nominal": 1.6 + GAP_S, "vehicle": 2.1 + GAP_S}

#: Vehicle preset: a release groans with at least this many stick-slip cycles.
MIN_GROAN_CYCLES = 15

#: Vehicle preset: redraws of one release that does not groan before giving up.
MAX_REDRAWS = 20


@dataclass(frozen=True)
class SensorPath:
    """Nominal preset: how one channel sees the brake (mix, band, delay, idle, noise).

    Attributes
    ----------
    name, quantity, unit, description : channel metadata (docs/format.md).
    caliper_weight, rotor_weight : float
        Physical units per g of caliper / rotor acceleration (g/g or Pa/g).
    band_hz : (float, float)
        Butterworth band-pass (order 2) of the path, Hz; lo = 0 means low-pass.
    delay_s : float
        Transport delay of the path, s.
    idle_amplitude : float
        Engine idle line amplitude at the firing frequency, channel unit.
    noise_rms : float
        White sensor/background noise, channel unit RMS.
    """

    name: str
    quantity: str
    unit: str
    description: str
    caliper_weight: float
    rotor_weight: float
    band_hz: tuple[float, float]
    delay_s: float
    idle_amplitude: float
    noise_rms: float


SENSORS = (
    SensorPath(
        "strut",
        "acceleration",
        "g",
        "suspension strut fore-aft accelerometer (synthetic)",
        0.45,
        0.15,
        (20.0, 1500.0),
        0.0005,
        0.035,
        0.003,
    ),
    SensorPath(
        "caliper",
        "acceleration",
        "g",
        "brake caliper tangential accelerometer (synthetic)",
        1.0,
        0.0,
        (0.0, 5000.0),
        0.0,
        0.045,
        0.003,
    ),
    SensorPath(
        "wheel_arch",
        "sound_pressure",
        "Pa",
        "microphone atop the wheel arch, 100 mm from the body (synthetic)",
        0.08,
        0.6,
        (60.0, 3000.0),
        0.0008,
        0.35,
        0.05,
    ),
    SensorPath(
        "driver_ear",
        "sound_pressure",
        "Pa",
        "microphone at the driver's right ear (synthetic)",
        0.12,
        0.25,
        (40.0, 400.0),
        0.006,
        0.15,
        0.02,
    ),
)

#: Nominal preset: relative amplitudes of the firing-frequency orders 1, 2, 3 of the idle.
IDLE_ORDERS = (1.0, 0.4, 0.15)

#: Nominal preset: normal-force sensor noise, N RMS.
FORCE_NOISE_N = 2.0

#: Nominal preset: normal force per bar of line pressure of a ``brake_pressure`` channel
#: (one 20 cm^2 piston of a floating caliper, both pad faces: 2 x 2e-3 m^2 x 1e5 Pa).
NOMINAL_N_PER_BAR = 400.0


@dataclass(frozen=True)
class ReleaseForcing(Forcing):
    """A Case II-like release: Fn falls through the slip line, settles, and is re-applied.

    Fn(t) = F_hi - (F_hi - F_lo) (tanh((t - t_fall)/w_fall) - tanh((t - t_rise)/w_rise)) / 2,
    F_lo = slip_line - gamma. The fall takes about ``fall_s`` (w_fall =
    fall_s / (2 atanh(0.99))), as the reconstructed Case II's tau; the
    settled force below the slip line is held until the re-application,
    which takes about ``rise_s``.

    Attributes
    ----------
    slip_line : float
        Fn_hat = Td / (rb mu_s) of the model, N.
    gamma : float
        Depth of the settled force below the slip line, N.
    applied_n : float
        Force with the brake fully applied (before and after), N.
    fall_s, rise_s : float
        Durations of the fall and the re-application, s.
    fall_at_s, rise_at_s : float
        Centres of the fall and of the re-application, s.
    """

    slip_line: float
    gamma: float
    applied_n: float
    fall_s: float
    rise_s: float
    fall_at_s: float
    rise_at_s: float
    kind: str = "case_II_release"

    def __post_init__(self) -> None:
        if not (self.gamma > 0 and self.fall_s > 0 and self.rise_s > 0):
            raise ModelError(f"release forcing needs gamma, fall_s, rise_s > 0 ({self})")
        if self.rise_at_s <= self.fall_at_s:
            raise ModelError("release forcing: the re-application must come after the fall")

    @property
    def end_s(self) -> float:
        """Time by which the force is back within 1 % of the applied level, s."""
        return self.rise_at_s + self.rise_s / 2

    def __call__(self, t_s):
        t = np.asarray(t_s, dtype=float)
        k = 2 * np.arctanh(0.99)
        low = self.slip_line - self.gamma
        dip = 0.5 * (
            np.tanh(k * (t - self.fall_at_s) / self.fall_s)
            - np.tanh(k * (t - self.rise_at_s) / self.rise_s)
        )
        return self.applied_n - (self.applied_n - low) * dip


@dataclass(frozen=True)
class DriverRelease(Forcing):
    """A driver-like release: the force falls below the slip line, wanders, is re-applied.

    Fn(t) is the monotone piecewise cubic (PCHIP, continuous slope, no
    overshoot between knots) through the knots (``knot_time_s``,
    ``knot_force_n``), held at the end values outside them. Drawn by
    :func:`draw_forcing`: the applied force, a fall, a random walk of the
    depth below the slip line at knots a fraction of a second apart (a
    driver's foot easing and firming), and the re-application.

    Attributes
    ----------
    slip_line : float
        Fn_hat = Td / (rb mu_s) of the model, N.
    knot_time_s : tuple of float
        Strictly increasing knot times, s.
    knot_force_n : tuple of float
        Normal force at the knots, N.
    """

    slip_line: float
    knot_time_s: tuple[float, ...]
    knot_force_n: tuple[float, ...]
    kind: str = "driver_release"

    def __post_init__(self) -> None:
        times = np.asarray(self.knot_time_s, dtype=float)
        if times.size < 2 or times.size != len(self.knot_force_n):
            raise ModelError("driver release needs >= 2 knots with one force each")
        if not np.all(np.diff(times) > 0):
            raise ModelError("driver release: knot times must increase strictly")

    @property
    def end_s(self) -> float:
        """Time of the last knot (the force re-applied), s."""
        return float(self.knot_time_s[-1])

    def __call__(self, t_s):
        t = np.clip(np.asarray(t_s, dtype=float), self.knot_time_s[0], self.knot_time_s[-1])
        return PchipInterpolator(self.knot_time_s, self.knot_force_n)(t)


def perturbed_params(rng: np.random.Generator, base: ModelParams | None = None) -> ModelParams:
    """``base`` (default :data:`NOMINAL`) with :data:`PARAM_SPREAD` relative Gaussian errors."""
    base = base or NOMINAL
    values = {
        name: getattr(base, name) * (1.0 + spread * rng.standard_normal())
        for name, spread in PARAM_SPREAD.items()
    }
    return base.replace(**values)


def draw_vehicle_params(rng: np.random.Generator) -> tuple[ModelParams, dict]:
    """Vehicle preset: model parameters drawn uniformly over the ranges of issue #12.

    mu_s and dt in :data:`VEHICLE_PARAM_RANGES`, mu_k = r mu_s with r in
    :data:`VEHICLE_MU_RATIO`, kb kd kt cb cd ct Td as factors in
    :data:`VEHICLE_PARAM_FACTORS` on the paper's values (:data:`PAPER`); the
    rest are the paper's.

    Returns
    -------
    params : ModelParams
    draws : dict
        ``mu_k_over_mu_s`` and the ``factors`` per parameter, for the truth.
    """
    values = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in VEHICLE_PARAM_RANGES.items()}
    ratio = float(rng.uniform(*VEHICLE_MU_RATIO))
    values["mu_k"] = ratio * values["mu_s"]
    factors = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in VEHICLE_PARAM_FACTORS.items()}
    values.update({name: getattr(PAPER, name) * factor for name, factor in factors.items()})
    return PAPER.replace(**values), {"mu_k_over_mu_s": ratio, "factors": factors}


@dataclass(frozen=True)
class FullApplication(Forcing):
    """A release followed by the driver applying the brake fully, as between events.

    Fn(t) = inner(t) + (full_n - inner(t)) s(t), s(t) = (1 + tanh(k (t - at_s - rise_s/2)
    / rise_s)) / 2, k = 2 atanh(0.99): the force leaves the release's end level at
    ``at_s`` and reaches ``full_n`` within ``rise_s``. A stick-slip orbit can persist
    somewhat above the slip line (the dynamic sticking torque exceeds rb mu_s Fn); only
    a force well above it ends the groan, as the paper's Case I does ("an abrupt end
    when Fn rises well above the slip line").
    """

    inner: Forcing
    full_n: float
    at_s: float
    rise_s: float
    kind: str = "full_application"

    @property
    def end_s(self) -> float:
        return self.at_s + self.rise_s

    def __call__(self, t_s):
        t = np.asarray(t_s, dtype=float)
        k = 2 * np.arctanh(0.99)
        s = 0.5 * (1 + np.tanh(k * (t - self.at_s - self.rise_s / 2) / self.rise_s))
        inner = self.inner(t)
        return inner + (self.full_n - inner) * s

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "release": self.inner.describe(),
            "full_n": self.full_n,
            "at_s": self.at_s,
            "rise_s": self.rise_s,
        }


@dataclass(frozen=True)
class ReleaseRanges:
    """Uniform ranges (lo, hi) from which :func:`draw_forcing` draws one release.

    Attributes
    ----------
    shape_weights : (float, float, float)
        Probabilities of a Case I-like, Case II-like and driver-like release.
    full_ratio : full application force / slip line (-).
    full_rise_s : duration of the full application, s.
    case_i_gamma_n, case_i_beta_per_s, case_i_length_s :
        Case I (eqs. 11-12): depth gamma (N), slope beta (1/s), length L (s).
    case_ii_gamma_n : depth of the settled force below the slip line, N.
    case_ii_fall_s, case_ii_hold_s, case_ii_rise_s :
        Case II-like fall, hold below the slip line and re-application, s.
    reapplied_above_n : Case II- and driver-like applied force above the slip line, N.
    driver_depth_n : driver-like depth below the slip line (the walk stays inside), N.
    driver_fall_s, driver_walk_s, driver_rise_s :
        Driver-like fall, random-walk time below the slip line, re-application, s.
    driver_knot_s : time between the random walk's knots, s.
    driver_step_n : standard deviation of the walk's step between knots, N.
    """

    shape_weights: tuple[float, float, float]
    full_ratio: tuple[float, float]
    full_rise_s: tuple[float, float]
    case_i_gamma_n: tuple[float, float]
    case_i_beta_per_s: tuple[float, float]
    case_i_length_s: tuple[float, float]
    case_ii_gamma_n: tuple[float, float]
    case_ii_fall_s: tuple[float, float]
    case_ii_hold_s: tuple[float, float]
    case_ii_rise_s: tuple[float, float]
    reapplied_above_n: tuple[float, float]
    driver_depth_n: tuple[float, float] = (20.0, 350.0)
    driver_fall_s: tuple[float, float] = (0.1, 0.6)
    driver_walk_s: tuple[float, float] = (0.6, 1.6)
    driver_rise_s: tuple[float, float] = (0.05, 0.3)
    driver_knot_s: tuple[float, float] = (0.05, 0.15)
    driver_step_n: tuple[float, float] = (10.0, 60.0)


#: Nominal preset's releases (no driver-like ones).
NOMINAL_RELEASES = ReleaseRanges(
    shape_weights=(0.5, 0.5, 0.0),
    full_ratio=(1.6, 2.0),
    full_rise_s=(0.1, 0.3),
    case_i_gamma_n=(120.0, 400.0),
    case_i_beta_per_s=(15.0, 50.0),
    case_i_length_s=(0.5, 1.6),
    case_ii_gamma_n=(100.0, 400.0),
    case_ii_fall_s=(0.15, 0.5),
    case_ii_hold_s=(0.5, 1.4),
    case_ii_rise_s=(0.05, 0.2),
    reapplied_above_n=(100.0, 300.0),
)

#: Vehicle preset's releases: issue #12's Case I and Case II ranges and the driver-like walk.
VEHICLE_RELEASES = replace(
    NOMINAL_RELEASES,
    shape_weights=(1 / 3, 1 / 3, 1 / 3),
    case_i_gamma_n=(150.0, 350.0),
    case_i_beta_per_s=(20.0, 70.0),
    case_i_length_s=(0.6, 2.0),
    case_ii_gamma_n=(20.0, 350.0),
    case_ii_fall_s=(0.1, 0.6),
    case_ii_hold_s=(0.5, 1.5),
)

RELEASES = {"nominal": NOMINAL_RELEASES, "vehicle": VEHICLE_RELEASES}


def _reflect(x: float, lo: float, hi: float) -> float:
    """``x`` folded back into [lo, hi] (a random walk reflected at the bounds)."""
    span = 2 * (hi - lo)
    x = (x - lo) % span
    return lo + (span - x if x > hi - lo else x)


def draw_forcing(
    rng: np.random.Generator,
    slip_line_n: float,
    max_window_s: float,
    *,
    variation: Variation = "vehicle",
) -> Forcing:
    """One random driver release that ends (with ring-down) within ``max_window_s`` s.

    Drawn from ``RELEASES[variation]`` (:class:`ReleaseRanges`): Case I-like
    (:class:`~groanmeter.model.forcing.CaseI`), Case II-like
    (:class:`ReleaseForcing`: fall, hold, re-application) or driver-like
    (:class:`DriverRelease`), followed by the full application
    (:class:`FullApplication`). A window too short for the drawn hold (or L,
    or walk) shortens it; the forcing in the truth has the value used.
    """
    ranges = RELEASES[variation]
    full_rise_s = rng.uniform(*ranges.full_rise_s)
    full_n = slip_line_n * rng.uniform(*ranges.full_ratio)
    budget = max_window_s - RING_DOWN_S - full_rise_s
    shape = rng.random()
    case_i_weight, case_ii_weight, _ = ranges.shape_weights
    if shape < case_i_weight:
        beta = rng.uniform(*ranges.case_i_beta_per_s)
        gamma = rng.uniform(*ranges.case_i_gamma_n)
        ramps_s = 4 * np.arctanh(0.99) / beta - np.arctanh(0.5) / beta
        length_s = min(rng.uniform(*ranges.case_i_length_s), budget - ramps_s)
        if length_s <= 0.2:
            raise ModelError(f"no room for a Case I event in a {max_window_s:.2f} s window")
        inner = CaseI(slip_line_n, gamma=gamma, beta=beta, length_s=length_s)
        return FullApplication(inner, full_n, inner.end_s, full_rise_s)
    if shape < case_i_weight + case_ii_weight:
        fall_s = rng.uniform(*ranges.case_ii_fall_s)
        rise_s = rng.uniform(*ranges.case_ii_rise_s)
        hold_s = min(rng.uniform(*ranges.case_ii_hold_s), budget - fall_s - rise_s - 0.05)
        if hold_s <= 0.2:
            raise ModelError(f"no room for a Case II event in a {max_window_s:.2f} s window")
        fall_at = 0.05 + fall_s / 2
        inner = ReleaseForcing(
            slip_line=slip_line_n,
            gamma=rng.uniform(*ranges.case_ii_gamma_n),
            applied_n=slip_line_n + rng.uniform(*ranges.reapplied_above_n),
            fall_s=fall_s,
            rise_s=rise_s,
            fall_at_s=fall_at,
            rise_at_s=fall_at + fall_s / 2 + hold_s + rise_s / 2,
        )
        return FullApplication(inner, full_n, inner.end_s, full_rise_s)
    fall_s = rng.uniform(*ranges.driver_fall_s)
    rise_s = rng.uniform(*ranges.driver_rise_s)
    walk_s = min(rng.uniform(*ranges.driver_walk_s), budget - fall_s - rise_s - 0.05)
    if walk_s <= 0.2:
        raise ModelError(f"no room for a driver-like event in a {max_window_s:.2f} s window")
    n_knots = max(2, int(round(walk_s / rng.uniform(*ranges.driver_knot_s))) + 1)
    step_n = rng.uniform(*ranges.driver_step_n)
    lo, hi = ranges.driver_depth_n
    depths = [float(rng.uniform(lo, hi))]
    for step in step_n * rng.standard_normal(n_knots - 1):
        depths.append(_reflect(depths[-1] + step, lo, hi))
    applied_n = slip_line_n + rng.uniform(*ranges.reapplied_above_n)
    reapplied_n = slip_line_n + rng.uniform(*ranges.reapplied_above_n)
    walk_t = 0.05 + fall_s + np.linspace(0.0, walk_s, n_knots)
    inner = DriverRelease(
        slip_line=slip_line_n,
        knot_time_s=(0.0, 0.05, *map(float, walk_t), float(walk_t[-1] + rise_s)),
        knot_force_n=(applied_n, applied_n, *(slip_line_n - d for d in depths), reapplied_n),
    )
    return FullApplication(inner, full_n, inner.end_s, full_rise_s)


#: Ranges (lo, hi, "log" or "lin") within which tests and benchmarks draw hidden effect
#: parameters: around each built-in's default, where its signature is physically
#: plausible for a passenger-car corner and stick-slip persists (the Effect bounds are
#: the wider limits of validity).
PLAUSIBLE_RANGES: dict[str, dict[str, tuple[float, float, str]]] = {
    "stribeck": {"vs": (0.02, 0.2, "log"), "delta": (0.7, 2.0, "lin")},
    "pad_viscous": {"c_v": (4.0, 15.0, "lin"), "slope": (0.0, 0.03, "lin")},
    "caliper_mode": {
        "Jc": (0.03, 0.12, "log"),
        "kc": (3.0e4, 1.0e5, "log"),
        "cc": (1.0, 5.0, "lin"),
    },
    "backlash": {"gap_rad": (0.002, 0.02, "log")},
    "hydraulic_lag": {"tau_h": (0.03, 0.15, "lin")},
    "torque_ripple": {
        "a": (0.15, 0.5, "lin"),
        "f_hz": (22.0, 26.0, "lin"),
        "phase_rad": (-np.pi, np.pi, "lin"),
    },
}


def random_effect(name: str, rng: np.random.Generator) -> Effect:
    """An instance of effect ``name`` with parameters drawn in :data:`PLAUSIBLE_RANGES`.

    Effects without an entry (plug-ins) draw uniformly from the middle half of
    each parameter's bounds.
    """
    from groanmeter.effects.registry import get_effect

    cls = get_effect(name)
    ranges = PLAUSIBLE_RANGES.get(cls.name, {})
    values = {}
    for key, spec in cls.parameters.items():
        lo, hi, scale = ranges.get(
            key, (spec.lo + 0.25 * (spec.hi - spec.lo), spec.hi - 0.25 * (spec.hi - spec.lo), "lin")
        )
        if scale == "log":
            values[key] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        else:
            values[key] = float(rng.uniform(lo, hi))
    return cls(**values)


def _resolve_effects(effects: Sequence[Effect | str]) -> tuple[Effect, ...]:
    return tuple(parse_effect(e) if isinstance(e, str) else e for e in effects)


# -- the vehicle preset's rig ------------------------------------------------------------
#: Sample rates (Hz) of the vehicle preset and their probabilities.
SAMPLE_RATES_HZ = (48000.0, 44100.0, 24000.0, 16000.0)
SAMPLE_RATE_WEIGHTS = (0.7, 0.1, 0.1, 0.1)

#: The vehicle preset simulates and filters at the smallest integer multiple of the sample
#: rate at or above this (Hz), then decimates after the anti-alias filter.
RENDER_MIN_HZ = 64000.0

#: Anti-alias low-pass of the recorder: Butterworth order and cutoff range / sample rate.
ANTI_ALIAS_ORDER = 8
ANTI_ALIAS_FRACTION = (0.40, 0.45)

#: Engine idle: firing frequency (Hz), relative amplitude of orders 2-4 to the firing line,
#: relative depth and rate (Hz) of the slow speed wander and of the amplitude modulation.
IDLE_FIRING_HZ = (22.0, 28.0)
IDLE_HIGHER_ORDERS = (0.05, 0.8)
IDLE_N_ORDERS = 4
IDLE_WANDER = (0.001, 0.01)
IDLE_WANDER_HZ = (0.05, 0.5)
IDLE_MODULATION = (0.02, 0.2)
IDLE_MODULATION_HZ = (0.05, 0.4)

#: Broadband noise colours (power spectral density ~ 1/f^0, 1/f, 1/f^2) and the frequency
#: below which the pink and brown spectra are held flat (Hz).
NOISE_COLORS = ("white", "pink", "brown")
NOISE_FLAT_BELOW_HZ = 1.0

#: Unknown gain of the four vibro-acoustic channels and of the brake sensor (-).
SENSOR_GAIN = (0.8, 1.2)
BRAKE_GAIN = (0.97, 1.03)
#: Brake sensor: first-order lag (s), noise of a force (N RMS) / pressure (bar RMS)
#: channel, and normal force per bar of line pressure (N/bar: both pad faces x piston
#: area x 1e5 Pa/bar, floating calipers with 12.5-30 cm^2 of piston).
BRAKE_LAG_S = (0.010, 0.030)
BRAKE_FORCE_NOISE_N = (0.5, 5.0)
BRAKE_PRESSURE_NOISE_BAR = (0.001, 0.012)
BRAKE_N_PER_BAR = (250.0, 600.0)

#: Level spread (log-uniform factor lo..hi) of each channel's idle and noise.
IDLE_LEVEL_FACTOR = (0.5, 2.0)
NOISE_LEVEL_FACTOR = (1 / 3, 3.0)


@dataclass(frozen=True)
class Resonance:
    """A second-order transmissibility T(s) = (wn/Q s + wn^2) / (s^2 + wn/Q s + wn^2).

    A mass on a spring and damper driven at its base: 1 well below
    ``frequency_hz``, sqrt(1 + Q^2) at it, falling 20 dB/decade above (an
    accelerometer's mounted resonance, a structural or acoustic mode in a
    transfer path).
    """

    frequency_hz: float
    q: float

    def magnitude(self, f_hz):
        """|T(j 2 pi f)| of the analog path (-)."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        wn = 2 * np.pi * self.frequency_hz
        return np.abs((wn / self.q * s + wn**2) / (s**2 + wn / self.q * s + wn**2))

    def sos(self, fs_hz: float) -> np.ndarray:
        """Digital sections at ``fs_hz``: bilinear, prewarped so the peak stays at fn."""
        wn = 2 * fs_hz * np.tan(np.pi * self.frequency_hz / fs_hz)
        b, a = bilinear([wn / self.q, wn**2], [1.0, wn / self.q, wn**2], fs=fs_hz)
        return tf2sos(b, a)


@dataclass(frozen=True)
class SensorRanges:
    """Vehicle preset: the ranges (lo, hi, uniform) one channel's :class:`Sensor` is drawn in.

    ``high_pass_hz`` / ``low_pass_hz`` None: no such filter. ``n_resonances``:
    the numbers of resonances to choose from. ``idle_amplitude`` and
    ``noise_rms`` are central levels (channel unit), spread by
    :data:`IDLE_LEVEL_FACTOR` and :data:`NOISE_LEVEL_FACTOR`.
    """

    name: str
    quantity: str
    unit: str
    description: str
    caliper_weight: tuple[float, float]
    rotor_weight: tuple[float, float]
    high_pass_hz: tuple[float, float] | None
    low_pass_hz: tuple[float, float] | None
    resonance_hz: tuple[float, float]
    resonance_q: tuple[float, float]
    n_resonances: tuple[int, ...]
    delay_s: tuple[float, float]
    idle_amplitude: float
    noise_rms: float


VEHICLE_SENSORS = (
    SensorRanges(
        "strut",
        "acceleration",
        "g",
        "suspension strut fore-aft accelerometer (synthetic)",
        caliper_weight=(0.1, 0.3),
        rotor_weight=(0.02, 0.1),
        high_pass_hz=(10.0, 30.0),
        low_pass_hz=(1000.0, 3000.0),
        resonance_hz=(80.0, 400.0),
        resonance_q=(3.0, 15.0),
        n_resonances=(1, 2),
        delay_s=(0.0002, 0.001),
        idle_amplitude=0.035,
        noise_rms=0.003,
    ),
    SensorRanges(
        "caliper",
        "acceleration",
        "g",
        "brake caliper tangential accelerometer (synthetic)",
        caliper_weight=(1.0, 1.0),
        rotor_weight=(0.0, 0.0),
        high_pass_hz=None,
        low_pass_hz=None,
        resonance_hz=(2000.0, 8000.0),
        resonance_q=(10.0, 30.0),
        n_resonances=(1,),
        delay_s=(0.0, 0.0),
        idle_amplitude=0.045,
        noise_rms=0.003,
    ),
    SensorRanges(
        "wheel_arch",
        "sound_pressure",
        "Pa",
        "microphone atop the wheel arch, 100 mm from the body (synthetic)",
        caliper_weight=(0.03, 0.15),
        rotor_weight=(0.3, 0.9),
        high_pass_hz=(40.0, 100.0),
        low_pass_hz=(2000.0, 5000.0),
        resonance_hz=(200.0, 1500.0),
        resonance_q=(2.0, 8.0),
        n_resonances=(1,),
        delay_s=(0.0003, 0.0015),
        idle_amplitude=0.35,
        noise_rms=0.05,
    ),
    SensorRanges(
        "driver_ear",
        "sound_pressure",
        "Pa",
        "microphone at the driver's right ear (synthetic)",
        caliper_weight=(0.05, 0.2),
        rotor_weight=(0.1, 0.4),
        high_pass_hz=(30.0, 60.0),
        low_pass_hz=(300.0, 600.0),
        resonance_hz=(40.0, 150.0),
        resonance_q=(3.0, 10.0),
        n_resonances=(1,),
        delay_s=(0.004, 0.010),
        idle_amplitude=0.15,
        noise_rms=0.02,
    ),
)


@dataclass(frozen=True)
class Sensor:
    """Vehicle preset: one drawn channel, from the model's accelerations to the recording.

    The path (:meth:`respond`): ``caliper_weight`` caliper + ``rotor_weight``
    rotor acceleration (channel unit per g), an order-2 Butterworth high-pass
    and low-pass, the ``resonances`` in series, a transport delay. The
    recorder (:meth:`Rig.record`) adds the anti-alias filter, the idle (its
    orders' relative amplitudes ``idle_orders``, order 1 first) and the
    noise, and multiplies all by the unknown ``gain``.
    """

    name: str
    quantity: str
    unit: str
    description: str
    gain: float
    caliper_weight: float
    rotor_weight: float
    high_pass_hz: float | None
    low_pass_hz: float | None
    resonances: tuple[Resonance, ...]
    delay_s: float
    idle_amplitude: float
    idle_orders: tuple[float, ...]
    idle_phases_rad: tuple[float, ...]
    noise_rms: float
    noise_color: str

    def respond(self, caliper_g: np.ndarray, rotor_g: np.ndarray, fs_hz: float) -> np.ndarray:
        """The path's output (channel unit, before the gain) at ``fs_hz``."""
        x = self.caliper_weight * caliper_g + self.rotor_weight * rotor_g
        if self.high_pass_hz is not None:
            x = sosfilt(butter(2, self.high_pass_hz, "highpass", fs=fs_hz, output="sos"), x)
        if self.low_pass_hz is not None:
            x = sosfilt(butter(2, self.low_pass_hz, "lowpass", fs=fs_hz, output="sos"), x)
        for resonance in self.resonances:
            x = sosfilt(resonance.sos(fs_hz), x)
        return _delay(x, self.delay_s, fs_hz)

    def channel(self) -> Channel:
        return Channel(self.name, self.quantity, self.unit, 1.0, self.description)


@dataclass(frozen=True)
class Idle:
    """Vehicle preset: the engine idle's firing line with a slow wander.

    Instantaneous firing frequency firing_hz (1 + wander sin(2 pi wander_hz t
    + wander_phase_rad)); envelope 1 + modulation sin(2 pi modulation_hz t +
    modulation_phase_rad). Each channel weights the orders itself.
    """

    firing_hz: float
    wander: float
    wander_hz: float
    wander_phase_rad: float
    modulation: float
    modulation_hz: float
    modulation_phase_rad: float

    def phase_and_envelope(self, n: int, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """Firing phase (rad) and envelope (-) at ``n`` samples of ``fs_hz``."""
        t = np.arange(n) / fs_hz
        inst_hz = self.firing_hz * (
            1 + self.wander * np.sin(2 * np.pi * self.wander_hz * t + self.wander_phase_rad)
        )
        phase = 2 * np.pi * np.cumsum(inst_hz) / fs_hz
        envelope = 1 + self.modulation * np.sin(
            2 * np.pi * self.modulation_hz * t + self.modulation_phase_rad
        )
        return phase, envelope


@dataclass(frozen=True)
class BrakeSensor:
    """Vehicle preset: the brake input's sensor (force in N or line pressure in bar).

    Reading = gain (lag(Fn) / n_per_bar + noise) for pressure, gain (lag(Fn) +
    noise) for force, lag = first order with time constant ``lag_s``, white
    noise. ``n_per_bar`` is the normal force per bar the user would know
    (``pressure_gain_n_per_bar`` of ``compare``); ``gain`` is the sensor's own
    error.
    """

    gain: float
    lag_s: float
    force_noise_n: float
    pressure_noise_bar: float
    n_per_bar: float

    def record(
        self, command_n: np.ndarray, fs_hz: float, rng: np.random.Generator, quantity: str
    ) -> np.ndarray:
        """The channel (N or bar) for the commanded force ``command_n`` (N) at ``fs_hz``."""
        a = math.exp(-1.0 / (fs_hz * self.lag_s))
        b, den = [1.0 - a], [1.0, -a]
        lagged, _ = lfilter(b, den, command_n, zi=lfilter_zi(b, den) * command_n[0])
        if quantity == "pressure":
            reading = lagged / self.n_per_bar + self.pressure_noise_bar * rng.standard_normal(
                lagged.size
            )
        else:
            reading = lagged + self.force_noise_n * rng.standard_normal(lagged.size)
        return self.gain * reading


@dataclass(frozen=True)
class Rig:
    """Vehicle preset: the drawn measurement chain (:func:`draw_rig`)."""

    sample_rate_hz: float
    drawn_sample_rate_hz: float
    anti_alias_hz: float
    idle: Idle
    sensors: tuple[Sensor, ...]
    brake: BrakeSensor

    @property
    def oversampling(self) -> int:
        """Render rate / sample rate: the smallest integer reaching :data:`RENDER_MIN_HZ`."""
        return max(1, math.ceil(RENDER_MIN_HZ / self.sample_rate_hz - 1e-9))

    @property
    def render_hz(self) -> float:
        """Rate at which the model is simulated and the paths filtered, Hz."""
        return self.sample_rate_hz * self.oversampling

    def anti_alias(self, x: np.ndarray) -> np.ndarray:
        """``x`` at :attr:`render_hz` through the anti-alias filter, at the sample rate."""
        sos = butter(ANTI_ALIAS_ORDER, self.anti_alias_hz, fs=self.render_hz, output="sos")
        return sosfilt(sos, x)[:: self.oversampling]

    def record(
        self, caliper_g: np.ndarray, rotor_g: np.ndarray, noise_rng: np.random.Generator
    ) -> np.ndarray:
        """The four channels (n_samples, 4) from the accelerations (g) at :attr:`render_hz`.

        Each: path, anti-alias filter, decimation, plus idle and noise, times the gain.
        """
        fs = self.sample_rate_hz
        n = math.ceil(caliper_g.size / self.oversampling)
        phase, envelope = self.idle.phase_and_envelope(n, fs)
        columns = []
        for sensor in self.sensors:
            signal = self.anti_alias(sensor.respond(caliper_g, rotor_g, self.render_hz))
            idle = sum(
                rel * np.sin(order * phase + phi)
                for order, (rel, phi) in enumerate(
                    zip(sensor.idle_orders, sensor.idle_phases_rad, strict=True), start=1
                )
            )
            noise = colored_noise(noise_rng, n, fs, sensor.noise_color)
            columns.append(
                sensor.gain
                * (signal + sensor.idle_amplitude * envelope * idle + sensor.noise_rms * noise)
            )
        return np.column_stack(columns)

    def describe(self, brake_quantity: str | None) -> dict:
        """Everything drawn, JSON-able; the brake sensor only when it is recorded."""
        brake = None
        if brake_quantity is not None:
            brake = {"quantity": brake_quantity, **asdict(self.brake)}
        return {
            "sample_rate_hz": self.sample_rate_hz,
            "drawn_sample_rate_hz": self.drawn_sample_rate_hz,
            "render_rate_hz": self.render_hz,
            "anti_alias": {"order": ANTI_ALIAS_ORDER, "cutoff_hz": self.anti_alias_hz},
            "idle": asdict(self.idle),
            "channels": [asdict(s) for s in self.sensors],
            "brake_sensor": brake,
        }


def colored_noise(rng: np.random.Generator, n: int, fs_hz: float, color: str) -> np.ndarray:
    """Unit-RMS noise of ``n`` samples: white, pink (PSD ~ 1/f) or brown (~ 1/f^2).

    White Gaussian noise shaped in the frequency domain; the pink and brown
    spectra are flat below :data:`NOISE_FLAT_BELOW_HZ` and have no DC.
    """
    white = rng.standard_normal(n)
    if color == "white":
        return white
    exponent = {"pink": 0.5, "brown": 1.0}[color]
    f = np.maximum(np.fft.rfftfreq(n, 1.0 / fs_hz), NOISE_FLAT_BELOW_HZ)
    spectrum = np.fft.rfft(white) * f**-exponent
    spectrum[0] = 0.0
    shaped = np.fft.irfft(spectrum, n)
    return shaped / np.sqrt(np.mean(shaped**2))


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _draw_sensor(rng: np.random.Generator, ranges: SensorRanges) -> Sensor:
    n_resonances = int(rng.choice(ranges.n_resonances))
    resonances = tuple(
        Resonance(float(rng.uniform(*ranges.resonance_hz)), float(rng.uniform(*ranges.resonance_q)))
        for _ in range(n_resonances)
    )
    return Sensor(
        name=ranges.name,
        quantity=ranges.quantity,
        unit=ranges.unit,
        description=ranges.description,
        gain=float(rng.uniform(*SENSOR_GAIN)),
        caliper_weight=float(rng.uniform(*ranges.caliper_weight)),
        rotor_weight=float(rng.uniform(*ranges.rotor_weight)),
        high_pass_hz=None
        if ranges.high_pass_hz is None
        else float(rng.uniform(*ranges.high_pass_hz)),
        low_pass_hz=None if ranges.low_pass_hz is None else float(rng.uniform(*ranges.low_pass_hz)),
        resonances=resonances,
        delay_s=float(rng.uniform(*ranges.delay_s)),
        idle_amplitude=ranges.idle_amplitude * _log_uniform(rng, *IDLE_LEVEL_FACTOR),
        idle_orders=(1.0, *map(float, rng.uniform(*IDLE_HIGHER_ORDERS, IDLE_N_ORDERS - 1))),
        idle_phases_rad=tuple(map(float, rng.uniform(0.0, 2 * np.pi, IDLE_N_ORDERS))),
        noise_rms=ranges.noise_rms * _log_uniform(rng, *NOISE_LEVEL_FACTOR),
        noise_color=str(rng.choice(NOISE_COLORS)),
    )


def draw_rig(
    rng: np.random.Generator, *, fs_hz: float | None = None, firing_hz: float | None = None
) -> Rig:
    """Vehicle preset: the sample rate, anti-alias filter, idle, sensors and brake sensor.

    Every value is drawn whatever the overrides, so ``fs_hz`` (the sample
    rate instead of the drawn one, Hz) and ``firing_hz`` (the idle's firing
    frequency, e.g. a hidden torque ripple's, Hz) change nothing else.
    """
    drawn_fs = float(rng.choice(SAMPLE_RATES_HZ, p=SAMPLE_RATE_WEIGHTS))
    fs = drawn_fs if fs_hz is None else float(fs_hz)
    anti_alias_hz = float(rng.uniform(*ANTI_ALIAS_FRACTION)) * fs
    idle = Idle(
        firing_hz=float(rng.uniform(*IDLE_FIRING_HZ)),
        wander=float(rng.uniform(*IDLE_WANDER)),
        wander_hz=float(rng.uniform(*IDLE_WANDER_HZ)),
        wander_phase_rad=float(rng.uniform(0.0, 2 * np.pi)),
        modulation=float(rng.uniform(*IDLE_MODULATION)),
        modulation_hz=float(rng.uniform(*IDLE_MODULATION_HZ)),
        modulation_phase_rad=float(rng.uniform(0.0, 2 * np.pi)),
    )
    if firing_hz is not None:
        idle = replace(idle, firing_hz=float(firing_hz))
    sensors = tuple(_draw_sensor(rng, ranges) for ranges in VEHICLE_SENSORS)
    brake = BrakeSensor(
        gain=float(rng.uniform(*BRAKE_GAIN)),
        lag_s=float(rng.uniform(*BRAKE_LAG_S)),
        force_noise_n=float(rng.uniform(*BRAKE_FORCE_NOISE_N)),
        pressure_noise_bar=float(rng.uniform(*BRAKE_PRESSURE_NOISE_BAR)),
        n_per_bar=float(rng.uniform(*BRAKE_N_PER_BAR)),
    )
    return Rig(fs, drawn_fs, anti_alias_hz, idle, sensors, brake)


# -- shared helpers ----------------------------------------------------------------------
def _band_filter(x: np.ndarray, band_hz: tuple[float, float], fs_hz: float) -> np.ndarray:
    lo, hi = band_hz
    nyquist = fs_hz / 2
    hi = min(hi, 0.45 * fs_hz)
    if lo > 0:
        sos = butter(2, [lo / nyquist, hi / nyquist], btype="bandpass", output="sos")
    else:
        sos = butter(2, hi / nyquist, btype="lowpass", output="sos")
    return sosfilt(sos, x)


def _delay(x: np.ndarray, delay_s: float, fs_hz: float) -> np.ndarray:
    shift = int(round(delay_s * fs_hz))
    if shift == 0:
        return x
    return np.concatenate([np.zeros(shift), x[:-shift]])


def _idle(
    rng: np.random.Generator, n: int, fs_hz: float, firing_hz: float
) -> tuple[np.ndarray, list]:
    """Nominal preset: unit-amplitude idle waveform (orders 1-3 with slow wander)."""
    t = np.arange(n) / fs_hz
    # slow speed wander: +-0.3 % at 0.2-0.5 Hz, slow amplitude modulation +-10 %
    wander_hz = rng.uniform(0.2, 0.5)
    phase_w = rng.uniform(0, 2 * np.pi)
    inst_hz = firing_hz * (1 + 0.003 * np.sin(2 * np.pi * wander_hz * t + phase_w))
    phase = 2 * np.pi * np.cumsum(inst_hz) / fs_hz
    amp = 1 + 0.1 * np.sin(2 * np.pi * rng.uniform(0.1, 0.3) * t + rng.uniform(0, 2 * np.pi))
    out = np.zeros(n)
    phases = []
    for order, rel in enumerate(IDLE_ORDERS, start=1):
        phi = rng.uniform(0, 2 * np.pi)
        phases.append(phi)
        out += rel * np.sin(order * phase + phi)
    return amp * out, phases


def groan_cycles(result: SimResult) -> int:
    """Stick-slip cycles in a simulation: slips that ended in a re-stick (transition log)."""
    kinds = [t.kind for t in result.transitions]
    return sum(1 for a, b in zip(kinds, kinds[1:], strict=False) if (a, b) == ("slip", "stick"))


def _simulate_events(
    rng: np.random.Generator,
    params: ModelParams,
    hidden: tuple[Effect, ...],
    *,
    variation: Variation,
    n_events: int,
    slot_s: float,
    n: int,
    sim_hz: float,
    solver: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """Draw and simulate the releases; caliper and rotor accelerations (g), commanded force
    (N) at ``sim_hz`` over ``n`` samples, and the events' truth.

    The vehicle preset redraws a release that does not groan (:data:`MIN_GROAN_CYCLES`
    cycles, ending stuck), at most :data:`MAX_REDRAWS` times.
    """
    caliper_g = np.zeros(n)
    rotor_g = np.zeros(n)
    command_n = np.zeros(n)
    events: list[dict] = []
    previous_end = 0
    for k in range(n_events):
        rejected: list[dict] = []
        while True:
            forcing = draw_forcing(
                rng, params.slip_line_force_n, slot_s - GAP_S, variation=variation
            )
            window_s = float(forcing.end_s) + RING_DOWN_S
            system = ModelSystem(params, forcing, hidden, duration_s=window_s)
            result = simulate(system, fs_hz=sim_hz, solver=solver)
            cycles = groan_cycles(result)
            ends_stuck = bool(result.sticking[-1])
            if variation == "nominal" or (cycles >= MIN_GROAN_CYCLES and ends_stuck):
                break
            rejected.append(
                {"forcing": forcing.describe(), "n_cycles": cycles, "ends_stuck": ends_stuck}
            )
            if len(rejected) > MAX_REDRAWS:
                raise ModelError(
                    f"release {k + 1}: no groaning release (>= {MIN_GROAN_CYCLES} stick-slip "
                    f"cycles, ending stuck) in {len(rejected)} draws with parameters "
                    f"{params.to_dict()} and effects {[e.describe() for e in hidden]}"
                )
        slack = max(slot_s - GAP_S - window_s, 0.0)
        start_s = k * slot_s + GAP_S / 2 + rng.uniform(0.0, slack)
        i0 = int(round(start_s * sim_hz))
        m = min(result.time_s.size, n - i0)
        fade = np.ones(m)
        n_fade = min(int(FADE_S * sim_hz), m)
        fade[m - n_fade :] = 0.5 * (1 + np.cos(np.linspace(0, np.pi, n_fade)))
        caliper_g[i0 : i0 + m] = result.accel_g(CALIPER)[:m] * fade
        rotor_g[i0 : i0 + m] = result.accel_g(ROTOR)[:m] * fade
        command = forcing(result.time_s[:m])
        command_n[i0 : i0 + m] = command
        # brake applied between events: hold the level, blending into the next event
        command_n[previous_end:i0] = np.linspace(
            command_n[previous_end - 1] if previous_end else command[0],
            command[0],
            i0 - previous_end,
        )
        previous_end = i0 + m
        slips = result.transition_times("slip")
        sticks = result.transition_times("stick")
        events.append(
            {
                "index": k,
                "start_s": start_s,
                "end_s": start_s + m / sim_hz,
                "forcing": forcing.describe(),
                "groan_onset_s": start_s + float(slips[0]) if slips.size else None,
                "groan_end_s": start_s + float(sticks[-1]) if sticks.size else None,
                "n_slips": int(slips.size),
                "n_cycles": cycles,
                "redraws": len(rejected),
                "rejected": rejected,
            }
        )
    command_n[previous_end:] = command_n[previous_end - 1]
    return caliper_g, rotor_g, command_n, events


BRAKE_CHANNELS = {
    "force": Channel(
        "normal_force",
        "force",
        "N",
        1.0,
        "brake normal force from the line-pressure sensor, before the pads (synthetic)",
    ),
    "pressure": Channel(
        "brake_pressure",
        "pressure",
        "bar",
        1.0,
        "brake line pressure, before the pads (synthetic)",
    ),
}


def synthesize(
    *,
    effects: Sequence[Effect | str] = (),
    seed: int = 0,
    n_events: int = 4,
    duration_s: float = 15.0,
    force_channel: bool = False,
    pressure_channel: bool = False,
    fs_hz: float | None = None,
    solver: str = "fast",
    variation: Variation = "vehicle",
) -> tuple[np.ndarray, list[Channel], dict]:
    """A measured-like multi-channel recording with ``effects`` hidden in the model.

    Parameters
    ----------
    effects : sequence of Effect or "name:key=value,..." str
        The hidden effects (the same values for every event).
    seed : int
        Seed of the random draws; the same seed gives the same recording.
    n_events : int
        Number of brake releases (>= 1), spread evenly with random offsets.
    duration_s : float
        Record length, s.
    force_channel : bool
        Add a ``normal_force`` channel (N): the commanded force before any
        force-path effect, through the brake sensor.
    pressure_channel : bool
        Add a ``brake_pressure`` channel (bar) instead: the same through a
        line-pressure sensor; its N/bar is in the truth
        (``sensors.pressure_gain_n_per_bar``).
    fs_hz : float, optional
        Sample rate, Hz. Default: drawn by the vehicle preset, 48000 for nominal.
    solver : str
        Simulator (``groanmeter.sim.simulate``).
    variation : "vehicle" or "nominal"
        What varies (module docstring): everything a vehicle and rig vary, or
        the first synth's narrow family (today's recordings bit for bit).

    Returns
    -------
    data : (n_samples, n_channels) array in physical units
    channels : list of Channel (strut, caliper, wheel_arch, driver_ear[, brake input])
    truth : dict
        Every drawn value: seed, variation, nominal and drawn parameters,
        effects with values, per event the window, forcing, groan onset and
        end (first slip, last stick, s), stick-slip cycles and the redrawn
        releases; the sensors (gains, paths, idle, noise, sample rate).
    """
    if variation not in VARIATIONS:
        raise ModelError(f"unknown variation {variation!r}; choose from {', '.join(VARIATIONS)}")
    if n_events < 1:
        raise ModelError(f"{n_events=} must be >= 1")
    if fs_hz is not None and not fs_hz > 0:
        raise ModelError(f"{fs_hz=} must be > 0")
    if force_channel and pressure_channel:
        raise ModelError(
            "force_channel and pressure_channel exclude each other: choose one brake input"
        )
    slot_s = duration_s / n_events
    if slot_s < MIN_SLOT_S[variation]:
        raise ModelError(
            f"{duration_s:g} s is too short for {n_events} events "
            f"(needs at least {n_events * MIN_SLOT_S[variation]:g} s)"
        )
    hidden = _resolve_effects(effects)
    brake = "force" if force_channel else "pressure" if pressure_channel else None
    ripple = next((float(e.f_hz) for e in hidden if e.name == "torque_ripple"), None)
    common = {
        "generator": "groanmeter.synth",
        "variation": variation,
        "seed": int(seed),
        "duration_s": duration_s,
        "solver": solver,
        "effects": [e.describe() for e in hidden],
    }
    kw = {"n_events": n_events, "slot_s": slot_s, "solver": solver}
    if variation == "nominal":
        return _synthesize_nominal(
            seed, hidden, duration_s, 48000.0 if fs_hz is None else fs_hz, brake, ripple, common, kw
        )
    return _synthesize_vehicle(seed, hidden, duration_s, fs_hz, brake, ripple, common, kw)


def _synthesize_vehicle(seed, hidden, duration_s, fs_hz, brake, ripple, common, kw):
    """The ``vehicle`` variation of :func:`synthesize`: drawn model, releases and rig."""
    model_seq, release_seq, rig_seq, noise_seq = np.random.SeedSequence(seed).spawn(4)
    params, param_draws = draw_vehicle_params(np.random.default_rng(model_seq))
    rig = draw_rig(np.random.default_rng(rig_seq), fs_hz=fs_hz, firing_hz=ripple)
    n = int(round(duration_s * rig.sample_rate_hz))
    caliper_g, rotor_g, command_n, events = _simulate_events(
        np.random.default_rng(release_seq),
        params,
        hidden,
        variation="vehicle",
        n=n * rig.oversampling,
        sim_hz=rig.render_hz,
        **kw,
    )
    noise_rng = np.random.default_rng(noise_seq)
    data = rig.record(caliper_g, rotor_g, noise_rng)
    channels = [s.channel() for s in rig.sensors]
    gains = {s.name: s.gain for s in rig.sensors}
    if brake is not None:
        column = rig.brake.record(
            command_n[:: rig.oversampling], rig.sample_rate_hz, noise_rng, brake
        )
        data = np.column_stack([data, column])
        channels.append(BRAKE_CHANNELS[brake])
        gains[BRAKE_CHANNELS[brake].name] = rig.brake.gain
    truth = {
        **common,
        "sample_rate_hz": rig.sample_rate_hz,
        "nominal_params": PAPER.to_dict(),
        "base_params": params.to_dict(),
        "param_draws": param_draws,
        "events": events,
        "redraws": sum(e["redraws"] for e in events),
        "sensors": {
            "gains": gains,
            "firing_hz": rig.idle.firing_hz,
            "pressure_gain_n_per_bar": rig.brake.n_per_bar if brake == "pressure" else None,
            **rig.describe(brake),
        },
    }
    return data, channels, truth


def _synthesize_nominal(seed, hidden, duration_s, fs_hz, brake, ripple, common, kw):
    """The nominal preset: one ``default_rng(seed)`` in the first synth's order of draws."""
    rng = np.random.default_rng(seed)
    params = perturbed_params(rng)
    n = int(round(duration_s * fs_hz))
    caliper_g, rotor_g, command_n, events = _simulate_events(
        rng, params, hidden, variation="nominal", n=n, sim_hz=fs_hz, **kw
    )
    firing_hz = ripple if ripple is not None else float(rng.uniform(23.0, 25.0))
    idle, idle_phases = _idle(rng, n, fs_hz, firing_hz)
    columns, channels, gains = [], [], {}
    for sensor in SENSORS:
        structure = sensor.caliper_weight * caliper_g + sensor.rotor_weight * rotor_g
        signal = _delay(_band_filter(structure, sensor.band_hz, fs_hz), sensor.delay_s, fs_hz)
        signal = signal + sensor.idle_amplitude * idle
        signal = signal + sensor.noise_rms * rng.standard_normal(n)
        gain = 1.0 + GAIN_SPREAD * rng.standard_normal()
        gains[sensor.name] = gain
        columns.append(gain * signal)
        channels.append(Channel(sensor.name, sensor.quantity, sensor.unit, 1.0, sensor.description))
    if brake is not None:
        gain = 1.0 + GAIN_SPREAD / 3 * rng.standard_normal()
        gains[BRAKE_CHANNELS[brake].name] = gain
        force = gain * (command_n + FORCE_NOISE_N * rng.standard_normal(n))
        columns.append(force / NOMINAL_N_PER_BAR if brake == "pressure" else force)
        channels.append(BRAKE_CHANNELS[brake])
    truth = {
        **common,
        "sample_rate_hz": fs_hz,
        "nominal_params": NOMINAL.to_dict(),
        "base_params": params.to_dict(),
        "events": events,
        "redraws": 0,
        "sensors": {
            "gains": gains,
            "firing_hz": firing_hz,
            "idle_phases_rad": idle_phases,
            "paths": [
                {
                    "name": s.name,
                    "caliper_weight": s.caliper_weight,
                    "rotor_weight": s.rotor_weight,
                    "band_hz": list(s.band_hz),
                    "delay_s": s.delay_s,
                    "idle_amplitude": s.idle_amplitude,
                    "noise_rms": s.noise_rms,
                }
                for s in SENSORS
            ],
            "force_noise_n": FORCE_NOISE_N if brake else None,
            "pressure_gain_n_per_bar": NOMINAL_N_PER_BAR if brake == "pressure" else None,
        },
    }
    return np.column_stack(columns), channels, truth


def truth_path(path: str | Path) -> Path:
    """Where the truth of a synthetic recording lives: ``rec.wav`` -> ``rec.truth.json``."""
    return Path(path).with_suffix(".truth.json")


def write_synth(
    path: str | Path,
    *,
    subtype: str = "FLOAT",
    **kwargs,
) -> dict:
    """Synthesize (:func:`synthesize` keyword arguments) and write WAV/FLAC + sidecar + truth.

    Parameters
    ----------
    path : str or Path
        ``.wav`` or ``.flac`` output; the sidecar ``<stem>.json`` and the
        truth ``<stem>.truth.json`` are written beside it, all atomically.
    subtype : str
        ``FLOAT`` (32-bit float, scale 1) or an integer PCM subtype such as
        ``PCM_24``: each channel then gets a ``scale`` (physical units per
        full scale) with 25 % headroom over its peak.

    Returns
    -------
    dict, the truth.
    """
    from groanmeter.io.soundfile_reader import write_soundfile

    path = Path(path)
    data, channels, truth = synthesize(**kwargs)
    if subtype.upper().startswith("PCM"):
        peaks = np.max(np.abs(data), axis=0)
        channels = [
            Channel(c.name, c.quantity, c.unit, float(1.25 * peak) or 1.0, c.description)
            for c, peak in zip(channels, peaks, strict=True)
        ]
    write_soundfile(path, data, truth["sample_rate_hz"], channels, subtype=subtype.upper())
    with atomic_path(truth_path(path)) as tmp:
        tmp.write_text(json.dumps(truth, indent=2) + "\n")
    return truth
