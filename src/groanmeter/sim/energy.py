"""Energy balance of a simulated trajectory: a physics check of any solver.

Multiplying the equations of motion J theta'' = F(t, theta, omega) + Tb (-e_r + e_b)
(eqs. 3-6, 14) by omega^T and integrating over [0, T] gives

    W_drive + W_effects = D_damping + D_friction + Delta(KE + PE)

- W_drive = integral of Td(t) d' dt, the drive torque's work (J);
- W_effects = integral of F_nl . omega dt, the work of effects' state-dependent
  forces (``Effect.nonlinear_force``; zero for the paper's model);
- D_damping = integral of omega^T C omega dt, the linear dampers' dissipation
  (extra DOFs of effects included, they are part of C);
- D_friction = integral of Tb v dt with Tb = the solver's friction law while
  slipping (``slip_friction_torque``, eq. 6) and Tb_ST (eq. 16) while sticking
  (where v is zero, or the paper solver's residual slip velocity);
- KE = 0.5 omega^T J omega, PE = 0.5 theta^T K theta.

The friction torque is recomputed from the model, not from the solver's
accelerations, so the balance tests that the trajectory obeys the equations.

Quadrature: the powers are smooth within each stick or slip phase but have
kinks at transitions, so each phase is integrated with composite Simpson on
the samples it holds, and each sample interval that contains a logged
transition is split there: each side is integrated exactly on the quadratic
through the nearest three samples of its own phase. The error then falls as
``h^3`` per transition instead of ``h^2`` for a plain trapezoid.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import simpson

from groanmeter.model.system import CALIPER, ROTOR
from groanmeter.sim.result import SimResult


def power_terms(result: SimResult) -> dict[str, np.ndarray]:
    """Instantaneous powers (W) on the result's time grid.

    Returns
    -------
    dict
        ``drive`` Td d', ``effects`` F_nl . omega, ``damping`` omega^T C omega,
        ``friction`` Tb v (all W, arrays of the result's length).
    """
    system = result.system
    t, theta, omega = result.time_s, result.theta, result.omega
    td = np.asarray(system.drive_torque(t), dtype=float)
    linear = -(omega @ system.C.T) - theta @ system.K.T
    linear[:, 0] += td
    v = result.slip_velocity
    direction = _slip_directions(result)
    if system.linear_phases:  # no state-dependent effect: the same formulas, vectorized
        jr, jb = system.inertia[ROTOR], system.inertia[CALIPER]
        p = system.params
        tb_stick = (jb * linear[:, ROTOR] - jr * linear[:, CALIPER]) / (jr + jb)  # eq. 16
        tb_slip = direction * p.rb * p.mu_k * np.asarray(system.normal_force(t))  # eq. 6
        return {
            "drive": td * omega[:, 0],
            "effects": np.zeros(len(t)),
            "damping": system.damping_power(omega),
            "friction": np.where(result.sticking, tb_stick, tb_slip) * v,
        }
    effects = np.empty(len(t))
    friction = np.empty(len(t))
    for i in range(len(t)):
        force = system.applied_force(t[i], theta[i], omega[i])
        effects[i] = (force - linear[i]) @ omega[i]
        if result.sticking[i]:
            tb = system.sticking_torque(t[i], theta[i], omega[i])
        else:
            tb = system.slip_friction_torque(t[i], v[i], direction[i])
        friction[i] = tb * v[i]
    return {
        "drive": td * omega[:, 0],
        "effects": effects,
        "damping": system.damping_power(omega),
        "friction": friction,
    }


def _slip_directions(result: SimResult) -> np.ndarray:
    """Slip direction (+1/-1) per sample: breakaway sign (eq. 17) until v takes it, then sign(v)."""
    v = result.slip_velocity
    direction = np.where(v < 0, -1.0, 1.0)
    slips = [tr for tr in result.transitions if tr.kind == "slip"]
    starts = np.searchsorted(result.time_s, [tr.time_s for tr in slips], side="left")
    for tr, start in zip(slips, starts, strict=True):
        stop = start
        while stop < len(v) and not result.sticking[stop] and np.sign(v[stop]) != tr.direction:
            stop += 1
        direction[start:stop] = tr.direction
    return direction


def integrate_phases(result: SimResult, power: np.ndarray) -> float:
    """Integral of ``power`` (W) over the record (J), phase by phase (see module docstring)."""
    t, stuck = result.time_s, result.sticking
    if len(t) < 2:
        return 0.0
    edges = np.flatnonzero(stuck[1:] != stuck[:-1]) + 1  # first sample of each new phase
    bounds = np.concatenate([[0], edges, [len(t)]])
    total = 0.0
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        if hi - lo >= 3:
            total += simpson(power[lo:hi], x=t[lo:hi])
        elif hi - lo == 2:
            total += 0.5 * (power[lo] + power[lo + 1]) * (t[lo + 1] - t[lo])
    times = result.transition_times()
    for edge, prev_lo, next_hi in zip(edges, bounds[:-2], bounds[2:], strict=True):
        ta, tb = t[edge - 1], t[edge]
        inside = times[(times > ta) & (times <= tb)]
        if len(inside) != 1:
            total += 0.5 * (power[edge - 1] + power[edge]) * (tb - ta)
            continue
        split = float(inside[0])
        left = slice(max(prev_lo, edge - 3), edge)
        right = slice(edge, min(next_hi, edge + 3))
        total += _poly_integral(t[left], power[left], ta, split)
        total += _poly_integral(t[right], power[right], split, tb)
    return float(total)


def _poly_integral(x: np.ndarray, y: np.ndarray, a: float, b: float) -> float:
    """Exact integral over [a, b] of the polynomial through (x, y) (degree len(x) - 1)."""
    origin = x[-1]
    coeffs = np.polyfit(x - origin, y, len(x) - 1)
    antiderivative = np.polyint(coeffs)
    return float(np.polyval(antiderivative, b - origin) - np.polyval(antiderivative, a - origin))


def energy_balance(result: SimResult) -> dict[str, float]:
    """Work, dissipation and stored-energy change along a simulated trajectory (J).

    Parameters
    ----------
    result : SimResult
        From any solver.

    Returns
    -------
    dict
        ``drive_work_j``, ``effect_work_j``, ``damping_dissipation_j``,
        ``friction_dissipation_j``, ``kinetic_energy_change_j``,
        ``potential_energy_change_j``, ``residual_j`` (input minus dissipated
        minus stored) and ``relative_residual`` = residual / (|W_drive| +
        |W_effects|) (falls back to the largest term when no work is done).
    """
    system = result.system
    powers = power_terms(result)
    work = {name: integrate_phases(result, p) for name, p in powers.items()}
    kinetic = system.kinetic_energy(result.omega[[0, -1]])
    potential = system.linear_potential_energy(result.theta[[0, -1]])
    d_kinetic = float(kinetic[1] - kinetic[0])
    d_potential = float(potential[1] - potential[0])
    residual = (
        work["drive"]
        + work["effects"]
        - work["damping"]
        - work["friction"]
        - d_kinetic
        - d_potential
    )
    terms = [work["drive"], work["effects"], work["damping"], work["friction"], d_kinetic]
    scale = abs(work["drive"]) + abs(work["effects"]) or max(abs(x) for x in [*terms, d_potential])
    return {
        "drive_work_j": work["drive"],
        "effect_work_j": work["effects"],
        "damping_dissipation_j": work["damping"],
        "friction_dissipation_j": work["friction"],
        "kinetic_energy_change_j": d_kinetic,
        "potential_energy_change_j": d_potential,
        "residual_j": float(residual),
        "relative_residual": float(residual / scale) if scale else 0.0,
    }


__all__ = ["energy_balance", "integrate_phases", "power_terms"]
