"""Equations of motion of the sticking and slipping phases (paper eqs. 3-5, 14-16).

Slipping (4 DOF, theta = [d, r, b, t]): J theta'' + C theta' + K theta = T,
T = [Td, -Tb, +Tb, 0]. Sticking (3 DOF, r and b locked as one inertia): the
same with rows/columns of r and b merged. Rigid-body/eigen analysis of both
gives paper Table 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groanmeter.model.parameters import ModelParams

SLIP_COORDINATES = ("d", "r", "b", "t")
STICK_COORDINATES = ("d", "r=b", "t")


def slip_matrices(p: ModelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(J, C, K) of the slipping 4-DOF system (eq. 3)."""
    J = np.diag([p.Jd, p.Jr, p.Jb, p.Jt])
    K = np.array(
        [
            [p.kd, -p.kd, 0.0, 0.0],
            [-p.kd, p.kd + p.kt, 0.0, -p.kt],
            [0.0, 0.0, p.kb, 0.0],
            [0.0, -p.kt, 0.0, p.kt],
        ]
    )
    C = np.array(
        [
            [p.cd + p.dd, -p.cd, 0.0, 0.0],
            [-p.cd, p.cd + p.ct, 0.0, -p.ct],
            [0.0, 0.0, p.cb, 0.0],
            [0.0, -p.ct, 0.0, p.ct + p.dt],
        ]
    )
    return J, C, K


def stick_matrices(p: ModelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(J, C, K) of the sticking 3-DOF system, coordinates [d, r=b, t] (eq. 14)."""
    J = np.diag([p.Jd, p.Jr + p.Jb, p.Jt])
    K = np.array([[p.kd, -p.kd, 0.0], [-p.kd, p.kd + p.kt + p.kb, -p.kt], [0.0, -p.kt, p.kt]])
    C = np.array(
        [
            [p.cd + p.dd, -p.cd, 0.0],
            [-p.cd, p.cd + p.ct + p.cb, -p.ct],
            [0.0, -p.ct, p.ct + p.dt],
        ]
    )
    return J, C, K


def sticking_torque(p: ModelParams, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Friction torque needed to keep r and b locked, Tb_ST (eq. 16), N m.

    Tb_ST = (1-rho)[cd(d'-r') - ct(r'-t') + kd(d-r) - kt(r-t)] + rho [kb b + cb b'],
    rho = Jr/(Jr+Jb). ``theta``, ``omega``: (..., 4) arrays [d, r, b, t].
    """
    rho = p.Jr / (p.Jr + p.Jb)
    d, r, b, t = (theta[..., i] for i in range(4))
    dv, rv, bv, tv = (omega[..., i] for i in range(4))
    rotor_side = p.cd * (dv - rv) - p.ct * (rv - tv) + p.kd * (d - r) - p.kt * (r - t)
    caliper_side = p.kb * b + p.cb * bv
    return (1.0 - rho) * rotor_side + rho * caliper_side


def initial_state(p: ModelParams) -> np.ndarray:
    """Sticking at rest under the drive torque (eq. 13): [theta(4), omega(4)]."""
    _, _, K = stick_matrices(p)
    d, rb, t = np.linalg.solve(K, np.array([p.Td, 0.0, 0.0]))
    return np.array([d, rb, rb, t, 0.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Mode:
    """One mode: damped frequency (Hz), damping ratio (-), mode shape (normalized)."""

    damped_frequency_hz: float
    natural_frequency_hz: float
    damping_ratio: float
    shape: np.ndarray

    def to_dict(self, coordinates: tuple[str, ...]) -> dict:
        return {
            "damped_frequency_hz": self.damped_frequency_hz,
            "natural_frequency_hz": self.natural_frequency_hz,
            "damping_ratio": self.damping_ratio,
            "shape": {c: float(v) for c, v in zip(coordinates, self.shape, strict=True)},
        }


def modes(J: np.ndarray, C: np.ndarray, K: np.ndarray) -> list[Mode]:
    """Damped modes of J x'' + C x' + K x = 0, one per conjugate pair / real root.

    Eigenvalues of the first-order system [[0, I], [-J^-1 K, -J^-1 C]]; a
    complex pair lambda = -zeta wn +- i wd gives wd/2pi and zeta = -Re/|lambda|;
    real (overdamped or rigid-body) roots are listed with 0 Hz damped frequency.
    Shapes are real parts of the displacement eigenvector scaled to max |x| = 1.
    Sorted by natural frequency.
    """
    n = J.shape[0]
    Jinv = np.linalg.inv(J)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Jinv @ K, -Jinv @ C]])
    values, vectors = np.linalg.eig(A)
    out: list[Mode] = []
    used = np.zeros(len(values), bool)
    order = np.argsort(np.abs(values))
    for i in order:
        if used[i]:
            continue
        lam = values[i]
        used[i] = True
        if abs(lam.imag) > 1e-9 * max(abs(lam), 1.0):
            partner = np.argmin(np.abs(values - lam.conj()) + used * 1e300)
            used[partner] = True
            if lam.imag < 0:
                lam = lam.conj()
            wn = abs(lam)
            zeta = -lam.real / wn
            wd = lam.imag
        else:
            wn = abs(lam.real)
            zeta = 1.0 if wn > 0 else 0.0
            wd = 0.0
        vec = vectors[:n, i]
        vec = vec * np.exp(-1j * np.angle(vec[np.argmax(np.abs(vec))]))
        shape = vec.real / np.max(np.abs(vec.real)) if np.any(vec.real) else vec.real
        out.append(
            Mode(
                damped_frequency_hz=float(wd / (2 * np.pi)),
                natural_frequency_hz=float(wn / (2 * np.pi)),
                damping_ratio=float(zeta),
                shape=shape,
            )
        )
    return sorted(out, key=lambda m: m.natural_frequency_hz)
