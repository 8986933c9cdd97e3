"""The held-out generator's own stick-slip model: the paper's 4-DOF equations plus effects.

Written from the paper's equations (Crowther & Singh 2008, section 4-5) without any
of groanmeter's model code, so that recordings made with it test groanmeter against
a second implementation. Coordinates theta = [d, r, b, t] (drive, rotor, caliper,
tire/vehicle), slip velocity v = r' - b'.

- Slipping (eqs. 3-5): J theta'' + C theta' + K theta = [Td, -Tb, +Tb, 0], the
  matrices assembled here from the springs and dampers of paper Fig. 1
  (:func:`assemble`), with Tb = sign(v) rb mu_k Fn (eq. 6).
- Sticking (eq. 14): r and b share one acceleration; the state keeps r and b
  apart (the paper's fixed 8-state vector) and the torque holding them together
  is Tb_ST = (Jb F_r - Jr F_b) / (Jr + Jb) (eq. 16, F_r and F_b the forces on r
  and b other than friction), the breakaway threshold rb mu_s Fn (eq. 7).
- Initial state (eq. 13): sticking at rest in static equilibrium.

The effects (:data:`EFFECT_RANGES` lists them with the ranges the generator draws)
change one piece of that physics each:

- ``stribeck``: mu(|v|) = mu_k + (mu_s - mu_k) exp(-(|v|/vs)^delta) while slipping;
- ``pad_viscous``: an extra slipping torque (c_v + rb slope Fn) |v| against the slip;
- ``caliper_mode``: a coordinate c of inertia Jc joined to b by kc, cc;
- ``rotor_mode``: a coordinate e of inertia Je joined to r by ke, ce (not in
  groanmeter's library);
- ``torque_ripple``: Td(t) = Td (1 + a sin(psi(t) + phi)), psi the engine's firing
  phase (the same engine whose idle vibration the sensors see);
- ``hydraulic_lag``: the normal force obeys dFn/dt = (Fcmd - Fn) / tau_h, an extra
  state;
- ``normal_force_feedback``: Fn = Fn_cmd (1 + k_fb rb theta_b / x_ref), a pad-to-disc
  geometric coupling of the normal force to the caliper displacement (not in
  groanmeter's library).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

#: Standard gravity, m/s^2: accelerations in g are rb theta'' / G.
G = 9.80665

#: The paper's parameters (Fig. 1; kd, rb, mu_s, mu_k reconstructed), Case I dt = 600.
PAPER_PARAMS: dict[str, float] = {
    "Jd": 9.54,
    "Jr": 0.652,
    "Jb": 0.189,
    "Jt": 73.1,
    "kd": 8790.0,
    "kt": 22000.0,
    "kb": 68000.0,
    "cd": 1.15,
    "dd": 23.9,
    "ct": 13.0,
    "cb": 4.53,
    "dt": 600.0,
    "Td": 76.8,
    "rb": 0.12,
    "mu_s": 0.6,
    "mu_k": 0.4,
}

#: Base coordinates and their indices.
D, R, B, T = 0, 1, 2, 3
BASE_COORDINATES = ("d", "r", "b", "t")

#: Reference displacement of ``normal_force_feedback``, m (about the static caliper
#: deflection rb Td / kb = 0.14 mm at the paper's values).
FEEDBACK_X_REF_M = 1.0e-4

#: Effects the model knows, with the (lo, hi, scale) ranges the generator draws from.
EFFECT_RANGES: dict[str, dict[str, tuple[float, float, str]]] = {
    "stribeck": {"vs": (0.01, 0.2, "log"), "delta": (0.5, 2.0, "lin")},
    "caliper_mode": {
        "Jc": (0.02, 0.15, "log"),
        "kc": (2.0e4, 1.5e5, "log"),
        "cc": (0.5, 10.0, "log"),
    },
    "pad_viscous": {"c_v": (5.0, 60.0, "log"), "slope": (0.0, 0.2, "lin")},
    "torque_ripple": {"a": (0.1, 0.4, "lin"), "phase_rad": (-math.pi, math.pi, "lin")},
    "hydraulic_lag": {"tau_h": (0.02, 0.15, "lin")},
    "rotor_mode": {
        "Je": (0.05, 0.3, "log"),
        "ke": (3.0e4, 2.0e5, "log"),
        "ce": (1.0, 10.0, "log"),
    },
    "normal_force_feedback": {"k_fb": (0.15, 0.5, "lin")},
}

#: Effects that are not in groanmeter's library (issue 14's "unknown" effect).
UNKNOWN_EFFECTS = ("rotor_mode", "normal_force_feedback")


class ModelSetupError(ValueError):
    """Parameters or effects the model cannot be built from."""


def assemble(
    inertias: Sequence[float],
    springs: Sequence[tuple[float, int, int | None]],
    dampers: Sequence[tuple[float, int, int | None]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(J, C, K) from lumped elements: (value, i, j) joins coordinates i and j, j None = ground."""
    n = len(inertias)
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    for matrix, elements in ((K, springs), (C, dampers)):
        for value, i, j in elements:
            matrix[i, i] += value
            if j is not None:
                matrix[j, j] += value
                matrix[i, j] -= value
                matrix[j, i] -= value
    return np.diag(np.asarray(inertias, dtype=float)), C, K


class EnginePhase:
    """Firing phase psi(t) = 2 pi int f(t) dt of an idling engine, closed form.

    f(t) = f0 + sum_k dk sin(2 pi fk t + phik): a slow wander of the idle speed.

    Parameters
    ----------
    f0_hz : float
        Mean firing frequency, Hz.
    wander : sequence of (dk_hz, fk_hz, phik_rad)
        Wander terms: amplitude (Hz), rate (Hz), phase (rad).
    """

    def __init__(self, f0_hz: float, wander: Sequence[tuple[float, float, float]] = ()):
        self.f0_hz = float(f0_hz)
        self.wander = [tuple(map(float, w)) for w in wander]

    def __call__(self, t_s):
        """psi(t) in rad (scalar or array)."""
        psi = 2 * np.pi * self.f0_hz * np.asarray(t_s, dtype=float)
        for dk, fk, phik in self.wander:
            psi = psi + (dk / fk) * (np.cos(phik) - np.cos(2 * np.pi * fk * np.asarray(t_s) + phik))
        return psi

    def frequency_hz(self, t_s):
        """Instantaneous firing frequency f(t), Hz."""
        f = np.full_like(np.asarray(t_s, dtype=float), self.f0_hz)
        for dk, fk, phik in self.wander:
            f = f + dk * np.sin(2 * np.pi * fk * np.asarray(t_s) + phik)
        return f

    def describe(self) -> dict:
        return {
            "f0_hz": self.f0_hz,
            "wander": [
                {"amplitude_hz": d, "rate_hz": f, "phase_rad": p} for d, f, p in self.wander
            ],
        }


class Model:
    """The assembled model with its effects, for one recording.

    Parameters
    ----------
    params : mapping
        The 16 parameters of :data:`PAPER_PARAMS` (missing ones take the paper's values).
    effects : sequence of mapping
        ``{"name": ..., <parameter>: value, ...}`` for each effect (module docstring).
    engine : EnginePhase, optional
        The engine's firing phase; needed by ``torque_ripple``.

    Attributes
    ----------
    coordinates : tuple of str
    n : int, number of coordinates
    n_state : int, 2 n (+1 with ``hydraulic_lag``: the actual normal force, N)
    """

    def __init__(
        self,
        params: Mapping[str, float],
        effects: Sequence[Mapping] = (),
        *,
        engine: EnginePhase | None = None,
    ):
        unknown = set(params) - set(PAPER_PARAMS)
        if unknown:
            raise ModelSetupError(f"unknown parameters {sorted(unknown)}")
        p = {**PAPER_PARAMS, **{k: float(v) for k, v in params.items()}}
        if not 0 < p["mu_k"] <= p["mu_s"]:
            raise ModelSetupError(f"need 0 < mu_k <= mu_s (mu_k={p['mu_k']}, mu_s={p['mu_s']})")
        self.params = p
        self.effects = [dict(e) for e in effects]
        names = [e["name"] for e in self.effects]
        for name in names:
            if name not in EFFECT_RANGES:
                raise ModelSetupError(f"unknown effect {name!r}; known: {sorted(EFFECT_RANGES)}")
        if len(set(names)) != len(names):
            raise ModelSetupError(f"an effect appears twice: {names}")
        by_name = {e["name"]: e for e in self.effects}

        inertias = [p["Jd"], p["Jr"], p["Jb"], p["Jt"]]
        springs = [(p["kd"], D, R), (p["kt"], R, T), (p["kb"], B, None)]
        dampers = [(p["cd"], D, R), (p["dd"], D, None), (p["ct"], R, T), (p["cb"], B, None)]
        dampers.append((p["dt"], T, None))
        coordinates = list(BASE_COORDINATES)
        if "caliper_mode" in by_name:
            e = by_name["caliper_mode"]
            coordinates.append("c")
            inertias.append(e["Jc"])
            springs.append((e["kc"], B, len(coordinates) - 1))
            dampers.append((e["cc"], B, len(coordinates) - 1))
        if "rotor_mode" in by_name:
            e = by_name["rotor_mode"]
            coordinates.append("e")
            inertias.append(e["Je"])
            springs.append((e["ke"], R, len(coordinates) - 1))
            dampers.append((e["ce"], R, len(coordinates) - 1))
        self.coordinates = tuple(coordinates)
        self.n = len(coordinates)
        self.J, self.C, self.K = assemble(inertias, springs, dampers)
        self.inertia = np.diag(self.J).copy()
        self.inv_inertia = 1.0 / self.inertia
        self.locked_inertia = self.inertia[R] + self.inertia[B]

        self.rb, self.mu_s, self.mu_k = p["rb"], p["mu_s"], p["mu_k"]
        stribeck = by_name.get("stribeck")
        self.stribeck = None if stribeck is None else (stribeck["vs"], stribeck["delta"])
        viscous = by_name.get("pad_viscous")
        self.viscous = None if viscous is None else (viscous["c_v"], viscous["slope"])
        ripple = by_name.get("torque_ripple")
        if ripple is not None and engine is None:
            raise ModelSetupError("torque_ripple needs the engine's firing phase")
        if ripple is not None and ripple.get("f_hz", engine.f0_hz) != engine.f0_hz:
            raise ModelSetupError(
                f"torque_ripple f_hz={ripple['f_hz']} is not the engine's {engine.f0_hz} Hz"
            )
        self.ripple = None if ripple is None else (ripple["a"], ripple["phase_rad"], engine)
        lag = by_name.get("hydraulic_lag")
        self.tau_h = None if lag is None else float(lag["tau_h"])
        feedback = by_name.get("normal_force_feedback")
        self.feedback = (
            None
            if feedback is None
            else float(feedback["k_fb"]) * self.rb / feedback.get("x_ref_m", FEEDBACK_X_REF_M)
        )
        self.n_state = 2 * self.n + (1 if self.tau_h is not None else 0)
        self._build_phase_matrices()

    # -- inputs -------------------------------------------------------------------
    @property
    def slip_line_n(self) -> float:
        """Fn_hat = Td / (rb mu_s), N: below it the static brake cannot hold Td."""
        return self.params["Td"] / (self.rb * self.mu_s)

    @property
    def command_slip_line_n(self) -> float:
        """Commanded force at which the brake at rest just holds Td, N.

        Fn_hat itself, unless ``normal_force_feedback`` scales the actual force at the
        rest deflection of the caliper (theta_b = Td / kb): then Fn_hat / (1 + k theta_b).
        """
        if self.feedback is None:
            return self.slip_line_n
        return self.slip_line_n / (1.0 + self.feedback * self.rest_state(1.0)[B])

    def drive_torque(self, t_s):
        """Td(t), N m (scalar or array)."""
        td = self.params["Td"]
        if self.ripple is None:
            return td
        a, phi, engine = self.ripple
        return td * (1.0 + a * np.sin(engine(t_s) + phi))

    def normal_force(self, t_s, y, command: Callable):
        """Actual normal force Fn (N) at state y: the lag state or the command, times feedback."""
        fn = y[2 * self.n] if self.tau_h is not None else command(t_s)
        if self.feedback is not None:
            fn = fn * (1.0 + self.feedback * y[B])
        return fn

    # -- forces -------------------------------------------------------------------
    def _build_phase_matrices(self) -> None:
        """Linear part of dy/dt per phase, the sticking-torque row and the input columns.

        Slipping: theta'' = J^-1 (-K theta - C theta' + [Td, -Tb, +Tb, 0, ...]).
        Sticking: the same with the r and b accelerations replaced by their common
        one, (F_r + F_b) / (Jr + Jb) (eq. 14).
        """
        n = self.n
        forces = np.hstack([-self.K, -self.C])  # F = forces @ [theta, omega]
        slip = forces * self.inv_inertia[:, None]
        stick = slip.copy()
        stick[R] = stick[B] = (forces[R] + forces[B]) / self.locked_inertia
        self.linear = {}
        for phase, accel in ((0, stick), (1, slip), (-1, slip)):
            A = np.zeros((2 * n, 2 * n))
            A[:n, n:] = np.eye(n)
            A[n:] = accel
            self.linear[phase] = A
        jr, jb = self.inertia[R], self.inertia[B]
        self.sticking_row = (jb * forces[R] - jr * forces[B]) / self.locked_inertia

    def sticking_torque(self, t_s, y):
        """Tb_ST (eq. 16), N m: the friction torque that keeps r and b locked.

        Tb_ST = (Jb F_r - Jr F_b) / (Jr + Jb), F_r, F_b the non-friction forces on r
        and b; Td acts on d only, so it is linear in the state alone.
        """
        return self.sticking_row @ y[: 2 * self.n]

    def breakaway_torque(self, t_s, y, command):
        """rb mu_s Fn (eq. 7), N m."""
        return self.rb * self.mu_s * self.normal_force(t_s, y, command)

    def slip_friction_torque(self, t_s, y, direction: int, command):
        """Tb while slipping in ``direction`` (eq. 6 with the friction effects), N m."""
        fn = self.normal_force(t_s, y, command)
        speed = np.abs(y[self.n + R] - y[self.n + B])
        mu = self.mu_k
        if self.stribeck is not None:
            vs, delta = self.stribeck
            mu = mu + (self.mu_s - self.mu_k) * np.exp(-((speed / vs) ** delta))
        torque = self.rb * mu * fn
        if self.viscous is not None:
            c_v, slope = self.viscous
            torque = torque + (c_v + self.rb * slope * fn) * speed
        return direction * torque

    def derivative(self, t_s, y, phase: int, command):
        """dy/dt in ``phase`` (0 sticking, +1 / -1 slipping with v > 0 / v < 0).

        ``y`` is (n_state,) or (n_state, m) with ``t_s`` scalar or (m,).
        """
        n = self.n
        dy = self.linear[phase] @ y[: 2 * n]
        dy[n + D] += self.drive_torque(t_s) * self.inv_inertia[D]
        if phase != 0:
            tb = self.slip_friction_torque(t_s, y, phase, command)
            dy[n + R] -= tb * self.inv_inertia[R]
            dy[n + B] += tb * self.inv_inertia[B]
        if self.tau_h is None:
            return dy
        lag = (command(t_s) - y[2 * n]) / self.tau_h
        return np.concatenate([dy, np.reshape(lag, (1, *np.shape(y[2 * n])))])

    def acceleration(self, t_s, y, phase, command) -> np.ndarray:
        """theta'' (n, m) at states y (n_state, m) with per-column phases (m,), rad/s^2."""
        n = self.n
        acc = np.empty((n, y.shape[1]))
        t_s = np.asarray(t_s, dtype=float)
        for ph in (0, 1, -1):
            cols = np.flatnonzero(phase == ph)
            if cols.size:
                acc[:, cols] = self.derivative(t_s[cols], y[:, cols], ph, command)[n : 2 * n]
        return acc

    # -- initial state (eq. 13) -----------------------------------------------------
    def rest_state(self, command_n: float, *, drive_torque_nm: float | None = None) -> np.ndarray:
        """Sticking at rest in static equilibrium (eq. 13), with Fn = ``command_n``.

        With r = b the static forces balance: K theta = [Td, 0, ...] with the r and b
        rows summed (the friction holds the difference); extra coordinates rest on
        their joints. ``drive_torque_nm`` defaults to the mean Td.
        """
        n = self.n
        keep = [i for i in range(n) if i != B]
        # theta_b = theta_r: column b folds into column r; rows r and b add up
        K = self.K.copy()
        K[:, R] += K[:, B]
        K[R, :] += K[B, :]
        reduced = K[np.ix_(keep, keep)]
        rhs = np.zeros(n)
        rhs[D] = self.params["Td"] if drive_torque_nm is None else drive_torque_nm
        q = np.linalg.solve(reduced, rhs[keep])
        theta = np.zeros(n)
        theta[keep] = q
        theta[B] = theta[R]
        y = np.zeros(self.n_state)
        y[:n] = theta
        if self.tau_h is not None:
            y[2 * n] = command_n
        return y

    def idle_state(self, command_n: float) -> np.ndarray:
        """The stuck brake at t = 0 after a long idle: eq. 13 plus the ripple's forced motion.

        Without ``torque_ripple`` this is :meth:`rest_state`. With it, the sticking
        system (linear, eq. 14) has been driven by Td a sin(2 pi f0 t + phi) for long
        enough to be in its periodic steady state: x = x_rest + Im(X exp(i phi)),
        X = (i w - A_stick)^-1 b, b the ripple's unit input on theta_d''.
        """
        y = self.rest_state(command_n)
        if self.ripple is None:
            return y
        a, phi, engine = self.ripple
        n = self.n
        w = 2 * np.pi * engine.f0_hz
        b = np.zeros(2 * n)
        b[n + D] = self.params["Td"] * a * self.inv_inertia[D]
        X = np.linalg.solve(1j * w * np.eye(2 * n) - self.linear[0], b)
        y[: 2 * n] += np.imag(X * np.exp(1j * phi))
        return y
