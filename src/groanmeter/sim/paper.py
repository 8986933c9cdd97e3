"""The paper's reference solver: adaptive embedded Runge-Kutta with stick/slip logic.

A plain-Python twin of the fast solver (paper section 6, Figs. 18-19,
MODEL.md section 2 "Numerics"). It is slow on purpose: every stage calls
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
    c, a, b, e, q = _tableau(method)
    if not fs_hz > 0:
        raise ModelError(f"{fs_hz=} must be > 0")
    if not (rtol > 0 and atol_rad > 0 and atol_rad_s > 0 and max_step_s > 0):
        raise ModelError(f"tolerances and {max_step_s=} must be > 0")
    started = time.perf_counter()
    n = system.n_dof
    end_s = system.duration_s
    n_stages = len(c)
    exponent = -1.0 / (q + 1)
    atol = np.concatenate([np.full(n, atol_rad), np.full(n, atol_rad_s)])
    ir, ib = n + ROTOR, n + CALIPER
    accel = system.acceleration
    evaluations = 0

    def rhs(t_s: float, y: np.ndarray, sticking: bool, direction: float, out: np.ndarray):
        nonlocal evaluations
        evaluations += 1
        out[:n] = y[n:]
        out[n:] = accel(t_s, y[:n], y[n:], sticking, direction)

    stages = np.empty((n_stages + 1, 2 * n))
    stage_y = np.empty(2 * n)

    t = 0.0
    y = system.initial_state()
    sticking, direction = True, 1.0
    f = np.empty(2 * n)
    rhs(t, y, sticking, direction, f)
    tolerance_on = False  # eps_v > 0 only after the switch S = -1 (section 6.2)
    rel_accel_prev = 0.0
    v_prev = y[ir] - y[ib]

    starts, sizes, y_start, f_start, y_end, f_end, phase = [], [], [], [], [], [], []
    transitions: list[Transition] = []
    overshoot: list[float] = []
    residual: list[float] = []
    accepted = rejected = 0
    h = max_step_s
    just_rejected = False
    while t < end_s * (1 - 1e-15):
        h = min(h, end_s - t)
        stages[0] = f
        for s in range(1, n_stages):
            np.dot(a[s, :s], stages[:s], out=stage_y)
            stage_y *= h
            stage_y += y
            rhs(t + c[s] * h, stage_y, sticking, direction, stages[s])
        y_new = y + h * (b @ stages[:n_stages])
        rhs(t + h, y_new, sticking, direction, stages[n_stages])
        error = h * (e @ stages)
        scale = atol + rtol * np.maximum(np.abs(y), np.abs(y_new))
        error_norm = float(np.sqrt(np.mean((error / scale) ** 2)))
        if error_norm > 1.0:
            h *= max(MIN_FACTOR, SAFETY * error_norm**exponent)
            rejected += 1
            just_rejected = True
            continue
        # -- accepted step [t, t + h] ------------------------------------------
        f_new = stages[n_stages].copy()
        starts.append(t)
        sizes.append(h)
        y_start.append(y)
        f_start.append(f)
        y_end.append(y_new)
        f_end.append(f_new)
        phase.append(sticking)
        accepted += 1
        factor = MAX_FACTOR if error_norm == 0 else min(MAX_FACTOR, SAFETY * error_norm**exponent)
        if just_rejected:
            factor = min(factor, 1.0)
        just_rejected = False
        t, y, f = t + h, y_new, f_new
        h = min(h * factor, max_step_s)

        # -- stick/slip logic on the accepted step end t_n (held to the next step)
        v = y[ir] - y[ib]
        if sticking:
            tb_st = system.sticking_torque(t, y[:n], y[n:])
            tb_b = float(system.breakaway_torque(t))
            if abs(tb_st) > tb_b:  # eq. 7
                sticking, direction = False, float(np.sign(tb_st))  # eq. 17
                overshoot.append(abs(tb_st) / tb_b - 1.0)
                transitions.append(Transition(t, "slip", int(direction)))
                tolerance_on = False
                f = np.empty(2 * n)
                rhs(t, y, sticking, direction, f)
                rel_accel_prev = f[ir] - f[ib]
        else:
            rel_accel = f[ir] - f[ib]
            if not tolerance_on:
                if rel_accel * rel_accel_prev < 0:  # S(t_n) = -1
                    tolerance_on = True
                rel_accel_prev = rel_accel
            if tolerance_on:
                if abs(v) <= 0.5 * abs(v_prev - v):  # |v| <= eps_v(t_n), eq. 9a
                    tb_st = system.sticking_torque(t, y[:n], y[n:])
                    if abs(tb_st) <= float(system.breakaway_torque(t)):  # eq. 9c
                        sticking = True
                        transitions.append(Transition(t, "stick", int(direction)))
                        residual.append(abs(v))
                        f = np.empty(2 * n)
                        rhs(t, y, sticking, direction, f)
                if not sticking and v != 0.0:
                    direction = float(np.sign(v))  # eq. 6
        v_prev = v

    result_time = np.arange(int(np.floor(end_s * fs_hz + 1e-9)) + 1) / fs_hz
    theta, omega, acc, stuck = _hermite_sample(
        result_time,
        np.array(starts),
        np.array(sizes),
        np.array(y_start),
        np.array(f_start),
        np.array(y_end),
        np.array(f_end),
        np.array(phase),
        n,
    )
    quality = {
        "method": method,
        "rtol": rtol,
        "atol_rad": atol_rad,
        "atol_rad_s": atol_rad_s,
        "max_step_s": max_step_s,
        "steps_accepted": accepted,
        "steps_rejected": rejected,
        "rhs_evaluations": evaluations,
        "min_step_s": float(min(sizes)) if sizes else 0.0,
        "breakaway_overshoot": overshoot,
        "breakaway_overshoot_max_percent": 100 * max(overshoot) if overshoot else 0.0,
        "breakaway_overshoot_mean_percent": 100 * float(np.mean(overshoot)) if overshoot else 0.0,
        "residual_slip_velocity_rad_s": residual,
        "residual_slip_velocity_max_rad_s": float(max(residual)) if residual else 0.0,
        "residual_slip_velocity_mean_rad_s": float(np.mean(residual)) if residual else 0.0,
    }
    return SimResult(
        system=system,
        time_s=result_time,
        theta=theta,
        omega=omega,
        accel=acc,
        sticking=stuck,
        normal_force_n=np.asarray(system.normal_force(result_time), dtype=float),
        transitions=transitions,
        solver=f"paper-{method.lower()}",
        wall_time_s=time.perf_counter() - started,
        quality=quality,
    )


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
