"""Measured-like recordings with a hidden physical effect (issue #4).

A synthetic test drive in the paper's protocol (section 3, MODEL.md section
1): the vehicle stands with the engine idling, and the driver releases the
brake slowly ``n_events`` times, the brake fully applied between events.
Each release is drawn at random: Case I-like (eqs. 11-12: fast tanh
release, hold, re-apply; random depth gamma, slope beta and hold L) or
Case II-like (a slow fall through the slip line as in the reconstructed
Case II, a settled hold below it, then a re-application), followed by the
driver applying the brake fully (1.6-2 times the slip line), which ends the
groan. The base
parameters (mu_k, kb, cb, Td, mu_s) are perturbed by a few per cent, the
model (with any hidden effects) is simulated event by event, and the caliper
and rotor accelerations (rb theta'' / g) are mapped through plausible sensor
paths onto the four channels of the paper's measurement:

- ``caliper`` (g): the caliper acceleration through an accelerometer with
  a 5 kHz low-pass;
- ``strut`` (g): the structure-borne response, caliper plus some rotor
  content, band-passed 20-1500 Hz, attenuated and delayed 0.5 ms;
- ``wheel_arch`` (Pa): radiation, mostly from the rotor disc, band-passed
  60-3000 Hz, delayed by the acoustic path;
- ``driver_ear`` (Pa): the body/cabin transfer, band-passed 40-400 Hz,
  delayed 6 ms;

plus engine idle vibration at the firing frequency (about 24 Hz, the
torque_ripple frequency when that effect is hidden) and its 2nd and 3rd
orders on every channel, a random gain error per sensor, white sensor noise,
and optionally a ``normal_force`` channel (N): the commanded force as a
pressure-line sensor sees it, *before* any force-path effect (so a hidden
hydraulic lag shows as a delay between this channel and the groan).

Amplitudes follow the paper's Table 1 in order of magnitude (idle-only
strut/caliper about 0.1 g peak-to-peak, wheel arch about 1 Pa). Everything
is drawn from one ``numpy.random.default_rng(seed)``: a seed gives the same
recording bit for bit. The truth (seed, parameters, effects, event times,
forcing per event, sensor gains) is returned separately and written to
``<name>.truth.json``, never into the recording's sidecar.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfilt

from groanmeter.effects.base import Effect
from groanmeter.effects.registry import parse_effect
from groanmeter.errors import ModelError
from groanmeter.io.atomic import atomic_path
from groanmeter.io.recording import Channel
from groanmeter.model.forcing import CaseI, Forcing
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.sim import simulate

#: The synthetic vehicle before perturbation: the paper's parameters with the Case II
#: vehicle damping dt = 200 N m s/rad (a creeping vehicle, MODEL.md section 2), which is
#: also the start model of ``compare.fit``.
NOMINAL = ModelParams(dt=200.0)

#: Relative standard deviation of the base-parameter perturbation per parameter (-).
PARAM_SPREAD = {"mu_k": 0.03, "kb": 0.04, "cb": 0.10, "Td": 0.03, "mu_s": 0.015}

#: Relative standard deviation of each sensor's gain error (-).
GAIN_SPREAD = 0.03

#: Simulated time after the re-application during which the motion rings down (s).
RING_DOWN_S = 0.25

#: Fade applied at the end of each simulated window so it joins the idle record (s).
FADE_S = 0.05

#: Minimum quiet time (brake applied) between events and at the record ends (s).
GAP_S = 0.4


@dataclass(frozen=True)
class SensorPath:
    """How one channel sees the brake: mix of caliper/rotor, band, gain, delay, idle, noise.

    Attributes
    ----------
    name, quantity, unit, description : channel metadata (DATA-FORMAT.md).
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

#: Relative amplitudes of the firing-frequency orders 1, 2, 3 of the idle vibration.
IDLE_ORDERS = (1.0, 0.4, 0.15)

#: Normal-force sensor noise, N RMS.
FORCE_NOISE_N = 2.0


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


def perturbed_params(rng: np.random.Generator, base: ModelParams | None = None) -> ModelParams:
    """``base`` (default :data:`NOMINAL`) with :data:`PARAM_SPREAD` relative Gaussian errors."""
    base = base or NOMINAL
    values = {
        name: getattr(base, name) * (1.0 + spread * rng.standard_normal())
        for name, spread in PARAM_SPREAD.items()
    }
    return base.replace(**values)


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


def draw_forcing(rng: np.random.Generator, slip_line_n: float, max_window_s: float) -> Forcing:
    """One random driver release that ends (with ring-down) within ``max_window_s`` s.

    Case I-like: gamma 120-400 N, beta 15-50 1/s, hold L 0.5-1.6 s.
    Case II-like: depth 100-400 N, fall 0.15-0.5 s, hold 0.5-1.4 s, re-application
    0.05-0.2 s to 100-300 N above the slip line.
    Either is followed by the full application (:class:`FullApplication`) to
    1.6-2.0 times the slip line within 0.1-0.3 s.
    """
    full_rise_s = rng.uniform(0.1, 0.3)
    full_n = slip_line_n * rng.uniform(1.6, 2.0)
    budget = max_window_s - RING_DOWN_S - full_rise_s
    if rng.random() < 0.5:
        beta = rng.uniform(15.0, 50.0)
        gamma = rng.uniform(120.0, 400.0)
        ramps_s = 4 * np.arctanh(0.99) / beta - np.arctanh(0.5) / beta
        length_s = min(rng.uniform(0.5, 1.6), budget - ramps_s)
        if length_s <= 0.2:
            raise ModelError(f"no room for a Case I event in a {max_window_s:.2f} s window")
        inner = CaseI(slip_line_n, gamma=gamma, beta=beta, length_s=length_s)
        return FullApplication(inner, full_n, inner.end_s, full_rise_s)
    fall_s = rng.uniform(0.15, 0.5)
    rise_s = rng.uniform(0.05, 0.2)
    hold_s = min(rng.uniform(0.5, 1.4), budget - fall_s - rise_s - 0.05)
    if hold_s <= 0.2:
        raise ModelError(f"no room for a Case II event in a {max_window_s:.2f} s window")
    fall_at = 0.05 + fall_s / 2
    inner = ReleaseForcing(
        slip_line=slip_line_n,
        gamma=rng.uniform(100.0, 400.0),
        applied_n=slip_line_n + rng.uniform(100.0, 300.0),
        fall_s=fall_s,
        rise_s=rise_s,
        fall_at_s=fall_at,
        rise_at_s=fall_at + fall_s / 2 + hold_s + rise_s / 2,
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
    """Unit-amplitude idle waveform (orders of the firing frequency with slow wander)."""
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


def synthesize(
    *,
    effects: Sequence[Effect | str] = (),
    seed: int = 0,
    n_events: int = 4,
    duration_s: float = 15.0,
    force_channel: bool = False,
    fs_hz: float = 48000.0,
    solver: str = "fast",
) -> tuple[np.ndarray, list[Channel], dict]:
    """A measured-like multi-channel recording with ``effects`` hidden in the model.

    Parameters
    ----------
    effects : sequence of Effect or "name:key=value,..." str
        The hidden effects (the same values for every event).
    seed : int
        Seed of the one random generator; the same seed gives the same recording.
    n_events : int
        Number of brake releases (>= 1), spread evenly with random offsets.
    duration_s : float
        Record length, s.
    force_channel : bool
        Add a ``normal_force`` channel (N): the commanded force before any
        force-path effect, with sensor noise.
    fs_hz : float
        Sample rate, Hz.
    solver : str
        Simulator (``groanmeter.sim.simulate``).

    Returns
    -------
    data : (n_samples, n_channels) array in physical units
    channels : list of Channel (strut, caliper, wheel_arch, driver_ear[, normal_force])
    truth : dict
        seed, base and perturbed parameters, effects with values, per event
        the window, forcing and the simulated groan onset/end (first slip and
        last stick, s), sensor gains, firing frequency and noise levels.
    """
    if n_events < 1:
        raise ModelError(f"{n_events=} must be >= 1")
    if not fs_hz > 0:
        raise ModelError(f"{fs_hz=} must be > 0")
    slot_s = duration_s / n_events
    if slot_s < 1.6 + GAP_S:
        raise ModelError(
            f"{duration_s:g} s is too short for {n_events} events "
            f"(needs at least {n_events * (1.6 + GAP_S):g} s)"
        )
    hidden = _resolve_effects(effects)
    rng = np.random.default_rng(seed)
    params = perturbed_params(rng)
    n = int(round(duration_s * fs_hz))
    caliper_g = np.zeros(n)
    rotor_g = np.zeros(n)
    command_n = np.zeros(n)
    events: list[dict] = []
    previous_end = 0
    for k in range(n_events):
        max_window = slot_s - GAP_S
        forcing = draw_forcing(rng, params.slip_line_force_n, max_window)
        window_s = float(forcing.end_s) + RING_DOWN_S
        slack = max(slot_s - GAP_S - window_s, 0.0)
        start_s = k * slot_s + GAP_S / 2 + rng.uniform(0.0, slack)
        system = ModelSystem(params, forcing, hidden, duration_s=window_s)
        result = simulate(system, fs_hz=fs_hz, solver=solver)
        i0 = int(round(start_s * fs_hz))
        m = min(result.time_s.size, n - i0)
        fade = np.ones(m)
        n_fade = min(int(FADE_S * fs_hz), m)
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
                "end_s": start_s + m / fs_hz,
                "forcing": forcing.describe(),
                "groan_onset_s": start_s + float(slips[0]) if slips.size else None,
                "groan_end_s": start_s + float(sticks[-1]) if sticks.size else None,
                "n_slips": int(slips.size),
            }
        )
    command_n[previous_end:] = command_n[previous_end - 1]

    firing = next((e.f_hz for e in hidden if e.name == "torque_ripple"), None)
    firing_hz = float(firing) if firing is not None else float(rng.uniform(23.0, 25.0))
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
    if force_channel:
        gain = 1.0 + GAIN_SPREAD / 3 * rng.standard_normal()
        gains["normal_force"] = gain
        columns.append(gain * (command_n + FORCE_NOISE_N * rng.standard_normal(n)))
        channels.append(
            Channel(
                "normal_force",
                "force",
                "N",
                1.0,
                "brake normal force from the line-pressure sensor, before the pads (synthetic)",
            )
        )
    truth = {
        "generator": "groanmeter.synth",
        "seed": int(seed),
        "sample_rate_hz": fs_hz,
        "duration_s": duration_s,
        "solver": solver,
        "nominal_params": NOMINAL.to_dict(),
        "base_params": params.to_dict(),
        "effects": [e.describe() for e in hidden],
        "events": events,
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
            "force_noise_n": FORCE_NOISE_N if force_channel else None,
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
