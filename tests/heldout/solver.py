"""Event-located integration of the held-out model: DOP853 phase by phase.

A different algorithm from groanmeter's fast solver (exact per-phase propagators):
each phase (sticking, slipping v > 0, slipping v < 0) is integrated by scipy's
adaptive 8th-order Dormand-Prince method (``scipy.integrate.DOP853``, rtol 1e-9),
one step at a time. After every accepted step the phase's guard is evaluated on
the step's dense output at :data:`GUARD_SAMPLES` points, not only at the step's
end, and a sign change is located by Brent's method on the dense output to
~1e-13 s:

- sticking ends when |Tb_ST| reaches rb mu_s Fn (eqs. 7, 16); the slip takes the
  sign of Tb_ST (eq. 17);
- slipping ends when v = r' - b' reaches zero; r and b then stick with their common
  (momentum-conserving) velocity if |Tb_ST| <= rb mu_s Fn (eq. 9), else the slip
  goes on in the sign of Tb_ST (eq. 17). A slip starts at v = 0, so its guard is
  armed only once |v| has exceeded :data:`ARM_SLIP_V` (the paper's eps_v = 0 right
  after a breakaway, section 6, against "chatter").

A grazing breakaway (the guard touching zero for less than a step) can still hide
between guard samples; the step limit ``max_step_s`` bounds that. The largest
step limit that reproduces the paper's Case I sample to its stated digits was
measured (README): :data:`FINE_MAX_STEP_S` is used where the brake is released
and :data:`COARSE_MAX_STEP_S` where it is fully applied.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import DOP853
from scipy.optimize import brentq

from .model import B, Model, R

STICK = 0
#: Relative tolerance of the integrator.
RTOL = 1e-9
#: Guard evaluations per accepted step (on the dense output).
GUARD_SAMPLES = 8
#: Step limit while the brake is released (s): see the module docstring.
FINE_MAX_STEP_S = 2e-3
#: Step limit while the brake is fully applied (s).
COARSE_MAX_STEP_S = 2e-2
#: Event times are located to this, s.
EVENT_XTOL_S = 1e-13
#: A slip's end (v back to zero) counts once |v| has exceeded this, rad/s: with a
#: Stribeck exponent delta < 1 the friction law is not Lipschitz at v = 0 and the
#: first samples of a slip may sit at |v| ~ 1e-6 on either side of zero.
ARM_SLIP_V = 1e-6
#: Before that, a slip velocity this far against the slip direction is an error, rad/s.
DEPART_SLIP_V = 1e-4


class SolverError(RuntimeError):
    """The integration failed (step size underflow, chatter)."""


@dataclass(frozen=True)
class Transition:
    """One stick/slip switch: time (s), what began, slip direction (+1 / -1)."""

    time_s: float
    kind: str
    direction: int


@dataclass
class Trajectory:
    """Piecewise dense solution: per accepted step its interval, phase and interpolant."""

    starts: list[float] = field(default_factory=list)
    ends: list[float] = field(default_factory=list)
    phases: list[int] = field(default_factory=list)
    interpolants: list[Callable] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    n_steps: int = 0

    def add(self, t0: float, t1: float, phase: int, interpolant: Callable) -> None:
        if t1 > t0:
            self.starts.append(t0)
            self.ends.append(t1)
            self.phases.append(phase)
            self.interpolants.append(interpolant)

    def truncate(self, t_s: float) -> None:
        """Drop everything from ``t_s`` on (to redo a part with another forcing)."""
        k = bisect.bisect_left(self.starts, t_s)
        del self.starts[k:], self.ends[k:], self.phases[k:], self.interpolants[k:]
        if self.ends:
            self.ends[-1] = min(self.ends[-1], t_s)
        self.transitions = [tr for tr in self.transitions if tr.time_s < t_s]

    def states(self, t_s: np.ndarray, n_state: int) -> tuple[np.ndarray, np.ndarray]:
        """(n_state, m) states and (m,) phases at increasing times ``t_s``."""
        t_s = np.asarray(t_s, dtype=float)
        y = np.empty((n_state, t_s.size))
        phase = np.empty(t_s.size, dtype=np.int8)
        bounds = np.searchsorted(t_s, np.asarray(self.starts), side="left")
        bounds = np.append(bounds, t_s.size)
        if bounds[0] > 0 or (self.ends and t_s.size and t_s[-1] > self.ends[-1] + 1e-12):
            raise SolverError("sampling outside the integrated interval")
        for k, interpolant in enumerate(self.interpolants):
            a, b = bounds[k], bounds[k + 1]
            if b > a:
                y[:, a:b] = interpolant(t_s[a:b])
                phase[a:b] = self.phases[k]
        return y, phase


def _guard(model: Model, phase: int, command: Callable) -> Callable:
    """g(t, y) > 0 while the phase lasts (vectorized over columns of y)."""
    n = model.n
    if phase == STICK:

        def stuck(t_s, y):
            return model.breakaway_torque(t_s, y, command) - np.abs(model.sticking_torque(t_s, y))

        return stuck

    def slipping(t_s, y):
        return phase * (y[n + R] - y[n + B])

    return slipping


def _next_phase(model: Model, t_s: float, y: np.ndarray, phase: int, command):
    """Phase after the guard of ``phase`` hit zero at (t_s, y); y may be modified (re-stick)."""
    n = model.n
    if phase == STICK:
        tb = float(model.sticking_torque(t_s, y))
        direction = 1 if tb > 0 else -1
        return direction, Transition(t_s, "slip", direction)
    jr, jb = model.inertia[R], model.inertia[B]
    common = (jr * y[n + R] + jb * y[n + B]) / (jr + jb)
    y[n + R] = y[n + B] = common
    tb = float(model.sticking_torque(t_s, y))
    if abs(tb) <= float(model.breakaway_torque(t_s, y, command)):
        return STICK, Transition(t_s, "stick", phase)
    direction = 1 if tb > 0 else -1
    return direction, Transition(t_s, "slip", direction)


def integrate(
    model: Model,
    command: Callable,
    t0_s: float,
    y0: np.ndarray,
    phase0: int,
    t_end_s: float,
    *,
    trajectory: Trajectory | None = None,
    max_step_s: float | Callable[[float], float] = FINE_MAX_STEP_S,
    rtol: float = RTOL,
    guard_samples: int = GUARD_SAMPLES,
) -> tuple[Trajectory, np.ndarray, int]:
    """Integrate from (t0_s, y0, phase0) to t_end_s, locating every transition.

    Parameters
    ----------
    model : Model
    command : callable
        Commanded normal force Fcmd(t), N (scalar and array t).
    t0_s, y0, phase0 : start time (s), state, phase (0 stick, +-1 slip)
    t_end_s : float
        End time, s.
    trajectory : Trajectory, optional
        Appended to (a new one by default).
    max_step_s : float or callable t -> float
        DOP853 step limit, s (a callable is asked before every step).
    rtol : float
        Relative tolerance (absolute: 1e-12 rad, 1e-9 rad/s, 1e-6 N).
    guard_samples : int
        Guard evaluations per step on the dense output.

    Returns
    -------
    (trajectory, state at t_end_s, phase at t_end_s)
    """
    trajectory = trajectory if trajectory is not None else Trajectory()
    n = model.n
    atol = np.concatenate(
        [np.full(n, 1e-12), np.full(n, 1e-9), np.full(model.n_state - 2 * n, 1e-6)]
    )
    limit = max_step_s if callable(max_step_s) else (lambda _t, s=float(max_step_s): s)
    fractions = np.arange(1, guard_samples + 1) / guard_samples
    t, y, phase = float(t0_s), np.array(y0, dtype=float), int(phase0)
    while t < t_end_s:
        guard = _guard(model, phase, command)

        def fun(tt, yy, phase=phase):
            return model.derivative(tt, yy, phase, command)

        solver = DOP853(fun, t, y, t_end_s, rtol=rtol, atol=atol, max_step=limit(t))
        g_prev = float(guard(t, y)) if phase == STICK else 0.0
        if phase == STICK and g_prev <= 0:
            raise SolverError(f"a stick phase starts beyond breakaway at t = {t:.9f} s")
        # a slip starts at v = 0: its guard counts only once |v| has left zero (armed)
        armed = phase == STICK
        event = None
        while solver.status == "running":
            solver.max_step = limit(solver.t)
            message = solver.step()
            if solver.status == "failed":
                raise SolverError(f"DOP853 failed at t = {solver.t:.9f} s: {message}")
            trajectory.n_steps += 1
            t_old, t_new = solver.t_old, solver.t
            dense = solver.dense_output()
            ts = t_old + (t_new - t_old) * fractions
            g = guard(ts, dense(ts))
            first = 0
            if not armed:
                departed = np.flatnonzero(g > ARM_SLIP_V)
                if not departed.size or np.any(g[: departed[0]] < -DEPART_SLIP_V):
                    if np.any(g < -DEPART_SLIP_V):
                        raise SolverError(
                            f"the slip from t = {t:.9f} s runs backwards at once: chatter"
                        )
                    trajectory.add(t_old, t_new, phase, dense)
                    continue
                armed, first = True, int(departed[0])
                g_prev = float(g[first])
            hit = first + np.flatnonzero(g[first:] <= 0)
            if hit.size:
                j = int(hit[0])
                ta = t_old if j == 0 else float(ts[j - 1])
                t_ev = brentq(
                    lambda tt, dense=dense, guard=guard: float(guard(tt, dense(tt))),
                    ta,
                    float(ts[j]),
                    xtol=EVENT_XTOL_S,
                    rtol=4 * np.finfo(float).eps,
                )
                trajectory.add(t_old, t_ev, phase, dense)
                event = (t_ev, np.array(dense(t_ev), dtype=float))
                break
            trajectory.add(t_old, t_new, phase, dense)
            g_prev = float(g[-1])
        if event is None:
            t, y = t_end_s, np.array(solver.y, dtype=float)
            break
        t, y = event
        phase, transition = _next_phase(model, t, y, phase, command)
        trajectory.transitions.append(transition)
    return trajectory, y, phase


def cycles(transitions: Sequence[Transition], start_s: float = -np.inf, end_s: float = np.inf):
    """(slip onset, re-stick, next slip onset) rows of the complete cycles in [start_s, end_s]."""
    rows = [
        (a.time_s, b.time_s, c.time_s)
        for a, b, c in zip(transitions, transitions[1:], transitions[2:], strict=False)
        if (a.kind, b.kind, c.kind) == ("slip", "stick", "slip")
        and start_s <= a.time_s
        and c.time_s <= end_s
    ]
    return np.array(rows, dtype=float).reshape(-1, 3)
