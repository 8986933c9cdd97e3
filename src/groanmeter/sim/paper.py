"""The paper's reference solver: adaptive embedded Runge-Kutta with stick/slip logic.

A plain-Python twin of the fast solver (paper section 6, Figs. 18-19,
docs/model.md section 2.8). It is slow on purpose: every stage calls
:meth:`ModelSystem.acceleration`, every accepted step calls
:meth:`ModelSystem.sticking_torque` and :meth:`ModelSystem.breakaway_torque`,
so every effect that acts through those plug-in points works here too.

Algorithm
---------
- State: fixed size ``2 n`` vector ``[theta, omega]`` (8 for the paper's
  4 DOF); r and b stay separate states while sticking and share one
  acceleration (eq. 14), so the residual slip velocity is kept as it is.
- Stepper: Bogacki-Shampine 3(2) (``"RK23"``) or Dormand-Prince 5(4)
  (``"RK45"``), both FSAL, local extrapolation, error norm
  ``rms(err / (atol + rtol max(|y_n|, |y_n+1|)))`` with ``rtol = 1e-6`` and
  ``atol`` = 1e-9 rad on displacements, 1e-7 rad/s on velocities (1e-6 of
  the model's typical 1e-3 rad and 0.1 rad/s), step factor
  ``0.9 err^(-1/(q+1))`` clipped to [0.2, 5] (q = 2 or 4), no growth right
  after a rejection, maximum step 2^-15 s (the paper's dt_max).
- The phase (stick/slip) and the slip direction are constant over a step:
  every stage of a step is evaluated for the state the step began in; a
  transition is looked for only on the accepted step end t_n and applied
  from the next step on (paper Fig. 19(b)). Switches, tolerance and the
  previous values are updated on accepted steps only (section 6.4).
- stick -> slip when |Tb_ST(t_n)| > rb mu_s Fn(t_n) (eq. 7); the slip
  direction is sign(Tb_ST(t_n)) (eq. 17) until the zero-velocity tolerance
  is switched back on, then sign(v) (eq. 6).
- Right after stick -> slip the zero-velocity tolerance is eps_v = 0 (no
  chatter). The switch S(t_n) = sign(a(t_n-1) a(t_n)), a = relative
  acceleration, is watched; at the first S = -1 (v turns back toward zero)
  the time-varying tolerance eps_v(t_n) = 0.5 |v(t_n-1) - v(t_n)| is used
  from then on (section 6.3).
- slip -> stick when |v(t_n)| <= eps_v(t_n) and |Tb_ST(t_n)| <= rb mu_s Fn
  (eq. 9); the residual v is left as it is.
- Output: the paper writes every 2^-15 s. Here the cubic Hermite
  interpolant of each accepted step (its end values and end derivatives,
  both from the step's own phase) is sampled directly on the SimResult's
  uniform ``fs_hz`` grid; accelerations are the interpolant's derivative.
  For ``fs_hz = 2**15`` this is exactly the paper's output grid.

Quality indices (``SimResult.quality``), paper section 6.6:

- ``breakaway_overshoot``: |E_SL(r)| = |1 - Tb_ST / Tb_B| at the accepted
  step where each slip was detected (the step before the first slip step,
  t_r - dt), as fractions; with max and mean in percent;
- ``residual_slip_velocity_rad_s``: |v| left at each stick, with max and mean;
- step counts (accepted, rejected, right-hand-side evaluations).

Transition times in the log are the accepted step times t_n at which the
new phase begins, as the paper records them (they lag the exact crossing
by up to one step for slips and about half a step for sticks).
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np

from groanmeter.errors import ModelError
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.sim.result import SimResult, Transition

#: The paper's maximum time step and output interval dt_max (s).
PAPER_MAX_STEP_S = 2.0**-15

SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 5.0


def _tableau(method: str):
    """(c, A, b, e, error order q) of the embedded pair; e has one entry per stage + FSAL."""
    if method == "RK23":  # Bogacki & Shampine (1989)
        c = np.array([0.0, 1 / 2, 3 / 4])
        a = np.array([[0, 0, 0], [1 / 2, 0, 0], [0, 3 / 4, 0]], dtype=float)
        b = np.array([2 / 9, 1 / 3, 4 / 9])
        e = np.array([5 / 72, -1 / 12, -1 / 9, 1 / 8])
        return c, a, b, e, 2
    if method == "RK45":  # Dormand & Prince (1980)
        c = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
        a = np.array(
            [
                [0, 0, 0, 0, 0],
                [1 / 5, 0, 0, 0, 0],
                [3 / 40, 9 / 40, 0, 0, 0],
                [44 / 45, -56 / 15, 32 / 9, 0, 0],
                [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
                [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
            ]
        )
        b = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
        e = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
        return c, a, b, e, 4
    raise ModelError(f"{method=} is not a paper solver method; choose RK23 or RK45")


def simulate_paper(
    system: ModelSystem,
    *,
    fs_hz: float = 48000.0,
    method: Literal["RK23", "RK45"] = "RK23",
    rtol: float = 1e-6,
    atol_rad: float = 1e-9,
    atol_rad_s: float = 1e-7,
    max_step_s: float = PAPER_MAX_STEP_S,
) -> SimResult:
    """Integrate ``system`` over [0, system.duration_s] with the paper's algorithm.

    Parameters
    ----------
    system : ModelSystem
        Parameters, forcing and effects (eqs. 3-17).
    fs_hz : float
        Sample rate (Hz) of the returned uniform grid.
    method : {"RK23", "RK45"}
        Bogacki-Shampine 3(2) or Dormand-Prince 5(4) (paper section 6.1).
    rtol : float
        Relative tolerance of the local error control.
    atol_rad, atol_rad_s : float
        Absolute tolerances on displacements (rad) and velocities (rad/s).
    max_step_s : float
        Maximum step (s); the paper's 2^-15 s by default.

    Returns
    -------
    SimResult
        States on the ``fs_hz`` grid, transition log and the quality indices
        described in the module docstring.
    """
    method = method.upper()
    tableau = _tableau(method)
    if not fs_hz > 0:
        raise ModelError(f"{fs_hz=} must be > 0")
    if not (rtol > 0 and atol_rad > 0 and atol_rad_s > 0 and max_step_s > 0):
        raise ModelError(f"tolerances and {max_step_s=} must be > 0")
    started = time.perf_counter()
    march = _PaperMarch(
        system, tableau, rtol=rtol, atol_rad=atol_rad, atol_rad_s=atol_rad_s, max_step_s=max_step_s
    )
    march.run()
    result_time = np.arange(int(np.floor(system.duration_s * fs_hz + 1e-9)) + 1) / fs_hz
    theta, omega, acc, stuck = march.sample(result_time)
    quality = {
        "method": method,
        "rtol": rtol,
        "atol_rad": atol_rad,
        "atol_rad_s": atol_rad_s,
        "max_step_s": max_step_s,
        **march.quality(),
    }
    return SimResult(
        system=system,
        time_s=result_time,
        theta=theta,
        omega=omega,
        accel=acc,
        sticking=stuck,
        normal_force_n=np.asarray(system.normal_force(result_time), dtype=float),
        transitions=march.transitions,
        solver=f"paper-{method.lower()}",
        wall_time_s=time.perf_counter() - started,
        quality=quality,
    )


class _PaperMarch:
    """The adaptive embedded RK march with the paper's stick/slip logic (module docstring).

    State between accepted steps: time ``t``, state ``y = [theta, omega]``,
    its derivative ``f`` (FSAL), the phase (``sticking``, slip ``direction``)
    and the zero-velocity tolerance's switch. Every accepted step is logged
    for the Hermite output (:meth:`sample`).
    """

    def __init__(self, system, tableau, *, rtol, atol_rad, atol_rad_s, max_step_s):
        self.system = system
        self.c, self.a, self.b, self.e, q = tableau
        self.exponent = -1.0 / (q + 1)
        self.rtol, self.max_step_s = rtol, max_step_s
        n = self.n = system.n_dof
        self.atol = np.concatenate([np.full(n, atol_rad), np.full(n, atol_rad_s)])
        self.ir, self.ib = n + ROTOR, n + CALIPER
        self.evaluations = 0
        self.stages = np.empty((len(self.c) + 1, 2 * n))
        self.stage_y = np.empty(2 * n)
        self.t = 0.0
        self.y = system.initial_state()
        self.sticking, self.direction = True, 1.0
        self.f = np.empty(2 * n)
        self.rhs(self.t, self.y, self.f)
        self.tolerance_on = False  # eps_v > 0 only after the switch S = -1 (section 6.2)
        self.rel_accel_prev = 0.0
        self.v_prev = self.y[self.ir] - self.y[self.ib]
        #: accepted steps: start time, size, end states and derivatives, phase
        self.steps: dict[str, list] = {k: [] for k in ("t", "h", "y0", "f0", "y1", "f1", "stick")}
        self.transitions: list[Transition] = []
        self.overshoot: list[float] = []
        self.residual: list[float] = []
        self.accepted = self.rejected = 0

    def rhs(self, t_s: float, y: np.ndarray, out: np.ndarray) -> None:
        """``out`` = dy/dt at (t_s, y) in the current phase (eqs. 3-17)."""
        n = self.n
        self.evaluations += 1
        out[:n] = y[n:]
        out[n:] = self.system.acceleration(t_s, y[:n], y[n:], self.sticking, self.direction)

    def run(self) -> None:
        """March to the system's duration: trial steps, error control, switching."""
        end_s = self.system.duration_s
        h = self.max_step_s
        just_rejected = False
        while self.t < end_s * (1 - 1e-15):
            h = min(h, end_s - self.t)
            y_new, error_norm = self._trial_step(h)
            if error_norm > 1.0:
                h *= max(MIN_FACTOR, SAFETY * error_norm**self.exponent)
                self.rejected += 1
                just_rejected = True
                continue
            self._accept(h, y_new)
            factor = (
                MAX_FACTOR
                if error_norm == 0
                else min(MAX_FACTOR, SAFETY * error_norm**self.exponent)
            )
            if just_rejected:
                factor = min(factor, 1.0)
            just_rejected = False
            h = min(h * factor, self.max_step_s)
            self._switch()  # on the accepted step end t_n, held to the next step

    def _trial_step(self, h: float) -> tuple[np.ndarray, float]:
        """The step's new state and its error norm (rms of error / scale)."""
        stages, stage_y, t, y = self.stages, self.stage_y, self.t, self.y
        n_stages = len(self.c)
        stages[0] = self.f
        for s in range(1, n_stages):
            np.dot(self.a[s, :s], stages[:s], out=stage_y)
            stage_y *= h
            stage_y += y
            self.rhs(t + self.c[s] * h, stage_y, stages[s])
        y_new = y + h * (self.b @ stages[:n_stages])
        self.rhs(t + h, y_new, stages[n_stages])
        error = h * (self.e @ stages)
        scale = self.atol + self.rtol * np.maximum(np.abs(y), np.abs(y_new))
        return y_new, float(np.sqrt(np.mean((error / scale) ** 2)))

    def _accept(self, h: float, y_new: np.ndarray) -> None:
        f_new = self.stages[len(self.c)].copy()
        for key, value in zip(
            self.steps, (self.t, h, self.y, self.f, y_new, f_new, self.sticking), strict=True
        ):
            self.steps[key].append(value)
        self.accepted += 1
        self.t, self.y, self.f = self.t + h, y_new, f_new

    def _switch(self) -> None:
        """Stick -> slip (eq. 7) or slip -> stick (eq. 9) at t_n; the slip direction."""
        t, y, n, system = self.t, self.y, self.n, self.system
        v = y[self.ir] - y[self.ib]
        if self.sticking:
            tb_st = system.sticking_torque(t, y[:n], y[n:])
            tb_b = float(system.breakaway_torque(t))
            if abs(tb_st) > tb_b:  # eq. 7
                self.sticking, self.direction = False, float(np.sign(tb_st))  # eq. 17
                self.overshoot.append(abs(tb_st) / tb_b - 1.0)
                self.transitions.append(Transition(t, "slip", int(self.direction)))
                self.tolerance_on = False
                self._restart_phase()
                self.rel_accel_prev = self.f[self.ir] - self.f[self.ib]
        else:
            rel_accel = self.f[self.ir] - self.f[self.ib]
            if not self.tolerance_on:
                if rel_accel * self.rel_accel_prev < 0:  # S(t_n) = -1
                    self.tolerance_on = True
                self.rel_accel_prev = rel_accel
            if self.tolerance_on:
                if abs(v) <= 0.5 * abs(self.v_prev - v):  # |v| <= eps_v(t_n), eq. 9a
                    tb_st = system.sticking_torque(t, y[:n], y[n:])
                    if abs(tb_st) <= float(system.breakaway_torque(t)):  # eq. 9c
                        self.sticking = True
                        self.transitions.append(Transition(t, "stick", int(self.direction)))
                        self.residual.append(abs(v))
                        self._restart_phase()
                if not self.sticking and v != 0.0:
                    self.direction = float(np.sign(v))  # eq. 6
        self.v_prev = v

    def _restart_phase(self) -> None:
        """The derivative at t_n in the new phase (a new array: the log keeps the old)."""
        self.f = np.empty(2 * self.n)
        self.rhs(self.t, self.y, self.f)

    def sample(self, times: np.ndarray):
        """theta, omega, acceleration and sticking at ``times`` (:func:`_hermite_sample`)."""
        arrays = [np.array(self.steps[k]) for k in self.steps]
        return _hermite_sample(times, *arrays, self.n)

    def quality(self) -> dict:
        """Step counts and the paper's quality indices (section 6.6)."""
        overshoot, residual, sizes = self.overshoot, self.residual, self.steps["h"]
        return {
            "steps_accepted": self.accepted,
            "steps_rejected": self.rejected,
            "rhs_evaluations": self.evaluations,
            "min_step_s": float(min(sizes)) if sizes else 0.0,
            "breakaway_overshoot": overshoot,
            "breakaway_overshoot_max_percent": 100 * max(overshoot) if overshoot else 0.0,
            "breakaway_overshoot_mean_percent": (
                100 * float(np.mean(overshoot)) if overshoot else 0.0
            ),
            "residual_slip_velocity_rad_s": residual,
            "residual_slip_velocity_max_rad_s": float(max(residual)) if residual else 0.0,
            "residual_slip_velocity_mean_rad_s": float(np.mean(residual)) if residual else 0.0,
        }


def _hermite_sample(times, starts, sizes, y0, f0, y1, f1, phase, n):
    """Sample the accepted steps' cubic Hermite interpolants at ``times`` (s).

    Returns theta (rad), omega (rad/s), the interpolant's derivative of omega
    as acceleration (rad/s^2) and the sticking flag of the step holding each
    sample.
    """
    k = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(starts) - 1)
    h = sizes[k][:, None]
    s = np.clip((times - starts[k]) / sizes[k], 0.0, 1.0)[:, None]
    s2, s3 = s * s, s * s * s
    ya, yb, fa, fb = y0[k], y1[k], h * f0[k], h * f1[k]
    y = (
        (2 * s3 - 3 * s2 + 1) * ya
        + (s3 - 2 * s2 + s) * fa
        + (3 * s2 - 2 * s3) * yb
        + (s3 - s2) * fb
    )
    dy = ((6 * s2 - 6 * s) * (ya - yb) + (3 * s2 - 4 * s + 1) * fa + (3 * s2 - 2 * s) * fb) / h
    return y[:, :n], y[:, n:], dy[:, n:], phase[k].astype(bool)
