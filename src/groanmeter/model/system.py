"""The model both solvers integrate: parameters + forcing + effects (paper eqs. 3-17).

:class:`ModelSystem` assembles the slipping equations J theta'' + C theta' +
K theta = F over coordinates [d, r, b, t] plus any extra DOFs an effect adds,
and exposes the pieces a solver needs:

- ``applied_force(t, theta, omega)``: all generalized forces except brake friction;
- ``slip_friction_torque(t, v, direction)``: Tb while slipping (eq. 6), N m;
- ``sticking_torque(t, theta, omega)``: Tb_ST that keeps r and b locked (eq. 16);
- ``breakaway_torque(t)``: rb mu_s Fn(t), the stick -> slip threshold (eq. 7);
- ``acceleration(t, theta, omega, sticking, direction)``: theta'' in either phase.

The brake friction acts as -Tb on the rotor and +Tb on the caliper. With no
effects every quantity is computed exactly as the paper's 4-DOF model.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from groanmeter.effects.base import Effect
from groanmeter.errors import ModelError
from groanmeter.model.forcing import Forcing
from groanmeter.model.matrices import SLIP_COORDINATES, slip_matrices
from groanmeter.model.parameters import ModelParams

ROTOR, CALIPER = 1, 2

#: Time step (s) of the grid on which force-path and drive-torque effects are tabulated.
EFFECT_GRID_S = 2.0**-17


class ModelSystem:
    """The assembled model for one simulation over ``[0, duration_s]``."""

    def __init__(
        self,
        params: ModelParams,
        forcing: Forcing,
        effects: Sequence[Effect] = (),
        duration_s: float = 2.0,
    ):
        self.params = params
        self.forcing = forcing
        self.effects = tuple(effects)
        self.duration_s = float(duration_s)
        self.coordinates: tuple[str, ...] = SLIP_COORDINATES
        J, C, K = slip_matrices(params)
        for effect in self.effects:
            for dof in effect.extra_dofs(params):
                J, C, K = _attach(J, C, K, self.coordinates, dof)
                self.coordinates = (*self.coordinates, dof.name)
        self.J, self.C, self.K = J, C, K
        self.inertia = np.diag(J).copy()
        self.n_dof = len(self.coordinates)
        law = [
            e
            for e in self.effects
            if type(e).friction_coefficient is not Effect.friction_coefficient
        ]
        if len(law) > 1:
            raise ModelError(f"two effects set the friction law: {', '.join(e.name for e in law)}")
        self._friction_law = law[0] if law else None
        self._friction_extra = [
            e for e in self.effects if type(e).friction_torque is not Effect.friction_torque
        ]
        self._nonlinear = [
            e for e in self.effects if type(e).nonlinear_force is not Effect.nonlinear_force
        ]
        self._force_table = self._tabulate(
            [e for e in self.effects if type(e).normal_force is not Effect.normal_force],
            lambda t: forcing(t),
            "normal_force",
        )
        self._torque_table = self._tabulate(
            [e for e in self.effects if type(e).drive_torque is not Effect.drive_torque],
            lambda t: np.full_like(t, params.Td),
            "drive_torque",
        )

    # -- what kind of system ------------------------------------------------
    @property
    def linear_phases(self) -> bool:
        """True when each phase is linear with time-only inputs (exact fast path)."""
        return self._friction_law is None and not self._friction_extra and not self._nonlinear

    @property
    def state_effects(self) -> tuple[Effect, ...]:
        """Effects whose hooks depend on the state (friction law/torque, nonlinear force)."""
        law = () if self._friction_law is None else (self._friction_law,)
        chosen = {id(e) for e in (*law, *self._friction_extra, *self._nonlinear)}
        return tuple(e for e in self.effects if id(e) in chosen)

    @property
    def friction_law(self) -> Effect | None:
        """The effect that sets mu(|v|), or None for the paper's constant mu_k."""
        return self._friction_law

    def _tabulate(self, effects, nominal, hook):
        if not effects:
            return None
        time_s = np.arange(0.0, self.duration_s + 4 * EFFECT_GRID_S, EFFECT_GRID_S)
        values = nominal(time_s)
        for effect in effects:
            values = np.asarray(getattr(effect, hook)(time_s, values), dtype=float)
        return time_s, values

    # -- inputs ---------------------------------------------------------------
    def normal_force(self, t_s):
        """Actual normal force Fn(t) (N), after any force-path effect."""
        if self._force_table is None:
            return self.forcing(t_s)
        return np.interp(t_s, *self._force_table)

    def drive_torque(self, t_s):
        """Drive torque Td(t) (N m), after any drive-torque effect."""
        if self._torque_table is None:
            return np.full_like(np.asarray(t_s, dtype=float), self.params.Td)
        return np.interp(t_s, *self._torque_table)

    def breakaway_torque(self, t_s):
        """rb mu_s Fn(t) (N m): sticking breaks when |Tb_ST| exceeds it (eq. 7)."""
        return self.params.rb * self.params.mu_s * self.normal_force(t_s)

    # -- forces ---------------------------------------------------------------
    def applied_force(self, t_s: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Generalized forces (N m) on every coordinate except brake friction."""
        force = -self.C @ omega - self.K @ theta
        force[0] += float(self.drive_torque(t_s))
        for effect in self._nonlinear:
            force = force + np.asarray(effect.nonlinear_force(theta, omega, self.params))
        return force

    def slip_friction_torque(self, t_s: float, slip_velocity: float, direction: float) -> float:
        """Tb while slipping (eq. 6), N m: direction * (rb mu(|v|) Fn + extra(|v|, Fn)).

        ``direction`` (+1/-1) is sign(v), or the sign of Tb_ST on the first slip
        step where v is still zero (eq. 17).
        """
        p = self.params
        speed = abs(slip_velocity)
        fn = float(self.normal_force(t_s))
        mu = (
            p.mu_k
            if self._friction_law is None
            else float(self._friction_law.friction_coefficient(speed, p.mu_k, p.mu_s))
        )
        torque = p.rb * mu * fn
        for effect in self._friction_extra:
            torque += float(effect.friction_torque(speed, fn, p.rb))
        return direction * torque

    def sticking_torque(self, t_s: float, theta: np.ndarray, omega: np.ndarray) -> float:
        """Tb_ST (eq. 16): (Jb F_r - Jr F_b)/(Jr + Jb), F = forces other than friction."""
        force = self.applied_force(t_s, theta, omega)
        jr, jb = self.inertia[ROTOR], self.inertia[CALIPER]
        return float((jb * force[ROTOR] - jr * force[CALIPER]) / (jr + jb))

    def acceleration(
        self,
        t_s: float,
        theta: np.ndarray,
        omega: np.ndarray,
        sticking: bool,
        direction: float = 1.0,
    ) -> np.ndarray:
        """theta'' (rad/s^2). Sticking: r and b share one acceleration (eq. 14)."""
        force = self.applied_force(t_s, theta, omega)
        accel = force / self.inertia
        jr, jb = self.inertia[ROTOR], self.inertia[CALIPER]
        if sticking:
            accel[ROTOR] = accel[CALIPER] = (force[ROTOR] + force[CALIPER]) / (jr + jb)
        else:
            tb = self.slip_friction_torque(t_s, omega[ROTOR] - omega[CALIPER], direction)
            accel[ROTOR] -= tb / jr
            accel[CALIPER] += tb / jb
        return accel

    def lock_matrix(self) -> np.ndarray:
        """(n, n-1) map from the sticking coordinates to theta: b follows r (eq. 14)."""
        lock = np.delete(np.eye(self.n_dof), CALIPER, axis=1)
        lock[CALIPER, ROTOR] = 1.0
        return lock

    def stick_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J, C, K) of the sticking phase over ``stick_coordinates`` (eq. 14, any extra DOFs).

        r and b locked as one coordinate "r=b": L^T M L with the lock map L.
        """
        lock = self.lock_matrix()
        return tuple(lock.T @ M @ lock for M in (self.J, self.C, self.K))

    @property
    def stick_coordinates(self) -> tuple[str, ...]:
        """Coordinates of the sticking phase: d, r=b, t and any extra DOFs."""
        names = list(self.coordinates)
        names[ROTOR] = "r=b"
        del names[CALIPER]
        return tuple(names)

    def initial_state(self) -> np.ndarray:
        """Sticking at rest under Td(0) (eq. 13): [theta (n), omega (n)]."""
        n = self.n_dof
        lock = self.lock_matrix()  # theta = lock @ q, b follows r
        load = np.zeros(n)
        load[0] = float(self.drive_torque(0.0))
        q = np.linalg.solve(lock.T @ self.K @ lock, lock.T @ load)
        theta = lock @ q
        if self._nonlinear:
            from scipy.optimize import root

            def residual(qq):
                th = lock @ qq
                return lock.T @ self.applied_force(0.0, th, np.zeros(n))

            # a nonlinear force that vanishes at the linear equilibrium leaves it as is;
            # else Powell's hybrid method from the linear equilibrium scaled up by 2^k
            # (a dead zone has no gradient to follow out of it)
            tolerance = 1e-9 * max(abs(load[0]), 1.0)
            if np.max(np.abs(residual(q))) > tolerance:
                for k in range(16):
                    solution = root(residual, q * 2.0**k, method="hybr", tol=1e-14)
                    if np.max(np.abs(residual(solution.x))) <= tolerance:
                        break
                else:
                    raise ModelError(
                        "no static equilibrium under the drive torque with these effects "
                        f"(residual {np.max(np.abs(residual(solution.x))):.3g} N m)"
                    )
                theta = lock @ solution.x
        return np.concatenate([theta, np.zeros(n)])

    # -- energy -----------------------------------------------------------------
    def kinetic_energy(self, omega: np.ndarray) -> np.ndarray:
        """0.5 omega^T J omega (J), for (..., n) arrays."""
        return 0.5 * np.einsum("...i,i,...i->...", omega, self.inertia, omega)

    def linear_potential_energy(self, theta: np.ndarray) -> np.ndarray:
        """0.5 theta^T K theta (J) of the linear springs, for (..., n) arrays."""
        return 0.5 * np.einsum("...i,ij,...j->...", theta, self.K, theta)

    def damping_power(self, omega: np.ndarray) -> np.ndarray:
        """omega^T C omega (W) dissipated by the linear dampers."""
        return np.einsum("...i,ij,...j->...", omega, self.C, omega)

    def describe(self) -> dict:
        return {
            "params": self.params.to_dict(),
            "forcing": self.forcing.describe(),
            "effects": [e.describe() for e in self.effects],
            "coordinates": list(self.coordinates),
        }


def _attach(J, C, K, coordinates, dof):
    """Grow (J, C, K) by one coordinate joined to ``dof.attach`` by a spring-damper."""
    if dof.attach not in coordinates:
        raise ModelError(f"extra DOF {dof.name!r} attaches to unknown coordinate {dof.attach!r}")
    if dof.inertia <= 0 or dof.stiffness < 0 or dof.damping < 0:
        raise ModelError(f"extra DOF {dof.name!r} needs inertia > 0 and stiffness, damping >= 0")
    a, n = coordinates.index(dof.attach), J.shape[0]
    grow = lambda m: np.pad(m, ((0, 1), (0, 1)))  # noqa: E731
    J, C, K = grow(J), grow(C), grow(K)
    J[n, n] = dof.inertia
    for M, link, ground in (
        (K, dof.stiffness, dof.ground_stiffness),
        (C, dof.damping, dof.ground_damping),
    ):
        M[a, a] += link
        M[n, n] += link + ground
        M[a, n] -= link
        M[n, a] -= link
    return J, C, K
