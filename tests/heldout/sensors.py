"""Sensor and rig paths: from the model's accelerations to the channels of a recording.

The model gives the caliper and rotor accelerations rb theta'' / g (g) at an
internal rate ``fs_int`` = 2-6 x the recording's rate, standing in for the
continuous signals. Each channel then goes the way a measurement does:

1. the physical quantity at the sensor: the structure- or air-borne groan (a
   path from the caliper and rotor accelerations) plus the engine's idle vibration
   or sound at that place (firing frequency 22-28 Hz with a slow wander, orders
   1-4 at random relative amplitudes; paper Table 1 levels);
2. the transducer: an accelerometer's mounted resonance (2-8 kHz, Q 10-30) and AC
   coupling, or a microphone's low-frequency roll-off;
3. the acquisition: an elliptic anti-alias low-pass (flat to 0.42 x the recording's
   rate, 80 dB down from 0.55 x), then sampling (every ``factor``-th internal sample);
4. an unknown sensitivity error 0.8-1.2 and broadband electrical noise (white,
   pink or brown) at a random signal-to-noise ratio against the channel's groan.

Paths (the ranges are drawn per recording, :func:`draw_sensors`):

- ``caliper``: the caliper acceleration itself (tangential accelerometer);
- ``strut``: the caliper and rotor accelerations mixed, through one or two
  structural modes (80-400 Hz, Q 3-15) plus a weak direct path, delayed;
- ``wheel_arch``: radiated sound: a band-pass acoustic path with a cavity
  resonance (150-500 Hz), mostly from the rotor, delayed by the air path;
- ``driver_ear``: body/cabin transfer: a band-pass with a cabin mode (40-120 Hz),
  delayed;
- optionally the brake input: the commanded normal force (N or kN) or the line
  pressure (bar, Fcmd / (N per bar)), through a first-order sensor lag 10-30 ms,
  a gain error within +-3 % and noise.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import bilinear, butter, ellip, ellipord, lfilter, sosfilt, tf2sos

from .model import G

#: Internal (continuous stand-in) rate the accelerations are computed at, Hz (about).
INTERNAL_RATE_HZ = 96000.0

#: Idle-only peak-to-peak levels at each sensor (paper Table 1), channel units (g or Pa).
IDLE_PP = {"strut": 0.101, "caliper": 0.127, "wheel_arch": 1.113, "driver_ear": 0.511}

NOISE_COLORS = ("white", "pink", "brown")


def oversampling(fs_out_hz: float) -> int:
    """Internal samples per output sample: round(96 kHz / fs), at least 2."""
    return max(2, int(round(INTERNAL_RATE_HZ / fs_out_hz)))


# -- filters (all designed at the internal rate) ---------------------------------------
def resonant_lowpass(f0_hz: float, q: float, fs_hz: float) -> np.ndarray:
    """sos of w0^2 / (s^2 + (w0/Q) s + w0^2), bilinear with w0 prewarped."""
    w0 = 2 * fs_hz * math.tan(math.pi * f0_hz / fs_hz)
    b, a = bilinear([w0 * w0], [1.0, w0 / q, w0 * w0], fs=fs_hz)
    return tf2sos(b, a)


def peaking(f0_hz: float, q: float, gain_db: float, fs_hz: float) -> np.ndarray:
    """sos of a peaking resonance of ``gain_db`` at f0 (RBJ audio-EQ biquad)."""
    amp = 10 ** (gain_db / 40)
    w = 2 * math.pi * f0_hz / fs_hz
    alpha = math.sin(w) / (2 * q)
    b = [1 + alpha * amp, -2 * math.cos(w), 1 - alpha * amp]
    a = [1 + alpha / amp, -2 * math.cos(w), 1 - alpha / amp]
    return tf2sos(b, a)


def anti_alias(fs_out_hz: float, fs_int_hz: float) -> np.ndarray:
    """Elliptic low-pass: flat (0.05 dB) to 0.42 fs_out, >= 80 dB down from 0.55 fs_out.

    What a delta-sigma converter's decimation filter does: only content between
    0.5 and 0.55 fs_out folds back, onto frequencies above the 0.42 fs_out passband.
    """
    order, edge = ellipord(0.42 * fs_out_hz, 0.55 * fs_out_hz, 0.05, 80.0, fs=fs_int_hz)
    return ellip(order, 0.05, 80.0, edge, fs=fs_int_hz, output="sos")


def delay(x: np.ndarray, delay_s: float, fs_hz: float) -> np.ndarray:
    """x delayed by round(delay_s fs) samples (zeros in front)."""
    shift = int(round(delay_s * fs_hz))
    if shift <= 0:
        return x
    return np.concatenate([np.zeros(shift), x[:-shift]])


def first_order_lag(x: np.ndarray, tau_s: float, fs_hz: float) -> np.ndarray:
    """dy/dt = (x - y)/tau, step invariant, starting at rest on x[0]."""
    a = math.exp(-1.0 / (fs_hz * tau_s))
    y, _ = lfilter([1 - a], [1, -a], x, zi=[a * x[0]])
    return y


def colored_noise(rng: np.random.Generator, n: int, fs_hz: float, color: str) -> np.ndarray:
    """Unit-RMS noise with power density ~ f^0 (white), f^-1 (pink), f^-2 (brown) above 1 Hz."""
    exponent = NOISE_COLORS.index(color)
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1 / fs_hz)
    spectrum *= np.maximum(f, 1.0) ** (-exponent / 2)
    spectrum[0] = 0.0
    x = np.fft.irfft(spectrum, n)
    return x / np.sqrt(np.mean(x * x))


def _uniform(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


# -- drawing the rig ---------------------------------------------------------------------
def draw_sensors(rng: np.random.Generator, *, brake_channel: str | None) -> dict:
    """Random sensor/rig parameters of one recording (JSON-able; units in the key names).

    Parameters
    ----------
    rng : numpy Generator (the recording's sensor stream)
    brake_channel : None, "force" or "pressure"
    """

    def accelerometer():
        return {
            "mount_resonance_hz": _uniform(rng, 2000.0, 8000.0),
            "mount_q": _uniform(rng, 10.0, 30.0),
            "ac_coupling_hz": _uniform(rng, 0.3, 2.0),
        }

    def microphone():
        return {"low_cut_hz": _uniform(rng, 5.0, 20.0)}

    def idle(name):
        return {
            "pp": IDLE_PP[name] * _log_uniform(rng, 0.6, 1.6),
            "order_phases_rad": [float(p) for p in rng.uniform(-math.pi, math.pi, 4)],
        }

    n_modes = int(rng.integers(1, 3))
    modes = [
        {"f_hz": _log_uniform(rng, 80.0, 400.0), "q": _uniform(rng, 3.0, 15.0)}
        for _ in range(n_modes)
    ]
    weights = rng.dirichlet(np.ones(n_modes))
    for mode, w in zip(modes, weights, strict=True):
        mode["weight"] = float(w)
    setup = {
        "idle_order_amplitudes": [1.0] + [_log_uniform(rng, 0.05, 0.7) for _ in range(3)],
        "caliper": {
            "path": "caliper acceleration",
            "sensor": accelerometer(),
            "idle": idle("caliper"),
        },
        "strut": {
            "path": "structural modes of (caliper_weight caliper + (1 - caliper_weight) rotor)",
            "caliper_weight": _uniform(rng, 0.5, 0.9),
            "gain_g_per_g": _uniform(rng, 0.3, 0.7),
            "modes": modes,
            "direct_fraction": _uniform(rng, 0.05, 0.2),
            "delay_s": _uniform(rng, 0.2e-3, 1.5e-3),
            "sensor": accelerometer(),
            "idle": idle("strut"),
        },
        "wheel_arch": {
            "path": "band-pass x cavity resonance of (caliper_weight caliper + (1-w) rotor)",
            "caliper_weight": _uniform(rng, 0.2, 0.5),
            "gain_pa_per_g": _uniform(rng, 0.3, 0.9),
            "band_hz": [_uniform(rng, 40.0, 80.0), _uniform(rng, 2000.0, 5000.0)],
            "resonance": {
                "f_hz": _log_uniform(rng, 150.0, 500.0),
                "q": _uniform(rng, 2.0, 6.0),
                "gain_db": _uniform(rng, 6.0, 12.0),
            },
            "delay_s": _uniform(rng, 0.7e-3, 3.0e-3),
            "sensor": microphone(),
            "idle": idle("wheel_arch"),
        },
        "driver_ear": {
            "path": "band-pass x cabin mode of (caliper_weight caliper + (1-w) rotor)",
            "caliper_weight": _uniform(rng, 0.3, 0.7),
            "gain_pa_per_g": _uniform(rng, 0.15, 0.5),
            "band_hz": [_uniform(rng, 30.0, 50.0), _uniform(rng, 400.0, 800.0)],
            "resonance": {
                "f_hz": _log_uniform(rng, 40.0, 120.0),
                "q": _uniform(rng, 3.0, 8.0),
                "gain_db": _uniform(rng, 6.0, 12.0),
            },
            "delay_s": _uniform(rng, 4e-3, 10e-3),
            "sensor": microphone(),
            "idle": idle("driver_ear"),
        },
    }
    for name in ("caliper", "strut", "wheel_arch", "driver_ear"):
        setup[name]["gain"] = _uniform(rng, 0.8, 1.2)
        setup[name]["noise"] = {
            "color": NOISE_COLORS[int(rng.integers(0, 3))],
            "snr_db": _uniform(rng, 20.0, 45.0),
        }
    if brake_channel == "force":
        setup["brake"] = {
            "quantity": "force",
            "unit": "kN" if rng.random() < 0.3 else "N",
            "gain": _uniform(rng, 0.97, 1.03),
            "lag_s": _uniform(rng, 0.010, 0.030),
            "noise_rms_n": _uniform(rng, 0.5, 4.0),
        }
    elif brake_channel == "pressure":
        setup["brake"] = {
            "quantity": "pressure",
            "unit": "bar",
            "n_per_bar": _uniform(rng, 300.0, 700.0),
            "gain": _uniform(rng, 0.97, 1.03),
            "lag_s": _uniform(rng, 0.010, 0.030),
            "noise_rms_bar": _uniform(rng, 0.002, 0.01),
        }
    elif brake_channel is not None:
        raise ValueError(f"brake_channel {brake_channel!r} is not None, 'force' or 'pressure'")
    return setup


# -- applying it -------------------------------------------------------------------------
CHANNEL_INFO = {
    "strut": ("acceleration", "suspension strut fore-aft accelerometer"),
    "caliper": ("acceleration", "brake caliper tangential accelerometer"),
    "wheel_arch": ("sound_pressure", "microphone atop the wheel arch, 100 mm from the body"),
    "driver_ear": ("sound_pressure", "microphone at the driver's right ear"),
}


def _groan_path(name: str, spec: dict, caliper_g, rotor_g, fs_int: float) -> np.ndarray:
    """The groan as it arrives at sensor ``name`` (g or Pa), before the transducer."""
    if name == "caliper":
        return caliper_g.copy()
    w = spec["caliper_weight"]
    mix = w * caliper_g + (1.0 - w) * rotor_g
    if name == "strut":
        modal = sum(
            m["weight"] * sosfilt(resonant_lowpass(m["f_hz"], m["q"], fs_int), mix)
            for m in spec["modes"]
        )
        out = spec["gain_g_per_g"] * (
            (1 - spec["direct_fraction"]) * modal + spec["direct_fraction"] * mix
        )
    else:
        lo, hi = spec["band_hz"]
        band = butter(2, [lo, hi], btype="bandpass", fs=fs_int, output="sos")
        res = spec["resonance"]
        sos = np.vstack([band, peaking(res["f_hz"], res["q"], res["gain_db"], fs_int)])
        out = spec["gain_pa_per_g"] * sosfilt(sos, mix)
    return delay(out, spec["delay_s"], fs_int)


def _idle(spec: dict, amplitudes, psi: np.ndarray) -> np.ndarray:
    """Idle vibration/sound at one sensor: orders 1-4 of the firing phase, at its p-p level."""
    wave = sum(
        a * np.sin(k * psi + phase)
        for k, (a, phase) in enumerate(zip(amplitudes, spec["order_phases_rad"], strict=True), 1)
    )
    return spec["pp"] * wave / (wave.max() - wave.min())


def _transducer(name: str, spec: dict, x: np.ndarray, fs_int: float) -> np.ndarray:
    sensor = spec["sensor"]
    if CHANNEL_INFO[name][0] == "acceleration":
        sos = np.vstack(
            [
                resonant_lowpass(sensor["mount_resonance_hz"], sensor["mount_q"], fs_int),
                butter(1, sensor["ac_coupling_hz"], btype="highpass", fs=fs_int, output="sos"),
            ]
        )
    else:
        sos = butter(2, sensor["low_cut_hz"], btype="highpass", fs=fs_int, output="sos")
    return sosfilt(sos, x)


def record_channels(
    setup: dict,
    *,
    caliper_g: np.ndarray,
    rotor_g: np.ndarray,
    fs_out_hz: float,
    factor: int,
    firing_phase_rad: np.ndarray,
    groan_mask: np.ndarray,
    brake_command_n: np.ndarray | None,
    accel_unit: str,
    noise_rng: np.random.Generator,
) -> tuple[np.ndarray, list[dict], dict]:
    """The recorded channels, their sidecar entries, and the measured noise levels.

    Parameters
    ----------
    setup : dict from :func:`draw_sensors`
    caliper_g, rotor_g : (N_int,) arrays, g
        rb theta_b'' / g and rb theta_r'' / g at the internal rate fs_out * factor.
    fs_out_hz : float
    factor : int
    firing_phase_rad : (N_int,) array, the engine's firing phase psi(t)
    groan_mask : (N_out,) bool array, True between each release's first slip and last stick
    brake_command_n : (N_out,) array or None, Fcmd on the output grid, N
    accel_unit : "g" or "m/s^2"
    noise_rng : numpy Generator (the recording's noise stream)

    Returns
    -------
    data : (N_out, n_channels) array, channel units
    channels : list of sidecar channel dicts
    levels : dict, per channel the groan RMS and the noise RMS actually added
    """
    if accel_unit not in ("g", "m/s^2"):
        raise ValueError(f"accel_unit {accel_unit!r} is not 'g' or 'm/s^2'")
    fs_int = fs_out_hz * factor
    aa = anti_alias(fs_out_hz, fs_int)
    amplitudes = setup["idle_order_amplitudes"]
    columns, channels, levels = [], [], {}
    for name in ("strut", "caliper", "wheel_arch", "driver_ear"):
        spec = setup[name]
        quantity, description = CHANNEL_INFO[name]
        groan = _groan_path(name, spec, caliper_g, rotor_g, fs_int)
        idle = _idle(spec["idle"], amplitudes, firing_phase_rad)
        clean = sosfilt(aa, _transducer(name, spec, groan, fs_int))[::factor]
        measured = sosfilt(aa, _transducer(name, spec, groan + idle, fs_int))[::factor]
        unit = "Pa"
        if quantity == "acceleration":
            unit = accel_unit
            if accel_unit == "m/s^2":
                clean, measured = clean * G, measured * G
        groan_rms = float(np.sqrt(np.mean(clean[groan_mask] ** 2)))
        noise_rms = groan_rms / 10 ** (spec["noise"]["snr_db"] / 20)
        noise = noise_rms * colored_noise(
            noise_rng, measured.size, fs_out_hz, spec["noise"]["color"]
        )
        columns.append(spec["gain"] * measured + noise)
        channels.append(
            {"name": name, "quantity": quantity, "unit": unit, "description": description}
        )
        levels[name] = {"unit": unit, "groan_rms": groan_rms, "noise_rms": noise_rms}
    brake = setup.get("brake")
    if brake is not None:
        if brake_command_n is None:
            raise ValueError("a brake channel needs the commanded force")
        if brake["quantity"] == "force":
            sensed = first_order_lag(brake_command_n, brake["lag_s"], fs_out_hz)
            values = brake["gain"] * sensed + brake["noise_rms_n"] * noise_rng.standard_normal(
                sensed.size
            )
            if brake["unit"] == "kN":
                values = values / 1000.0
            channels.append(
                {
                    "name": "brake_force",
                    "quantity": "force",
                    "unit": brake["unit"],
                    "description": "commanded brake normal force (master-cylinder side)",
                }
            )
        else:
            pressure_bar = brake_command_n / brake["n_per_bar"]
            sensed = first_order_lag(pressure_bar, brake["lag_s"], fs_out_hz)
            values = brake["gain"] * sensed + brake["noise_rms_bar"] * noise_rng.standard_normal(
                sensed.size
            )
            channels.append(
                {
                    "name": "line_pressure",
                    "quantity": "pressure",
                    "unit": "bar",
                    "description": "brake line pressure at the caliper",
                }
            )
        columns.append(values)
    return np.column_stack(columns), channels, levels
