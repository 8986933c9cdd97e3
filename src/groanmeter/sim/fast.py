"""The fast event-located stick-slip solver (the default ``solver="fast"``).

Each phase of the paper's model is linear between events (eqs. 3-5 slipping,
eq. 14 sticking), x' = A x + B u(t), with time-only inputs u = [Td(t), Fn(t)]
(the slipping friction torque is direction * rb mu_k Fn, eq. 6). So instead
of a general-purpose integrator the solver

1. precomputes, per phase (stick, slip v > 0, slip v < 0), the exact discrete
   propagator of one internal step h for an input that is quadratic over the
   step (augmented matrix exponential: ``Phi``, ``E0``, ``E1``, ``E2``);
2. steps sample by sample in a numba-compiled loop
   (:func:`groanmeter.sim._kernels.march`), testing the guards at each
   sample: sticking breaks when |Tb_ST| > rb mu_s Fn (eqs. 7, 16); slipping
   ends when v = r' - b' crosses zero, and re-sticks if |Tb_ST| <= rb mu_s Fn
   there (eq. 9), else slips on in the direction of Tb_ST (eq. 17);
3. on a sign change re-solves that step from its start with the exact power
   series of the linear ODE, bisects the guard polynomial to ~1e-15 s, and
   restarts the new phase at the event time.

The input is the quadratic through Fn at t_k, t_k + h/2 and t_k + h; its
error (``quality["input_interp_error_n"]``, from third differences) is
~5e-9 N for the paper's tanh ramp at 48 kHz.

State-dependent effects (friction law, extra friction torque, nonlinear
forces) enter as an extra input linear over each step, by a
predictor-corrector (exact in the linear part, second order in the effect
forces). Built-in effects run compiled through the kernel protocol of
:class:`groanmeter.effects.base.Effect` (``kernel`` + ``kernel_params``); a
user effect whose ``kernel`` is a numba function runs compiled too
(:mod:`groanmeter.sim.user_kernels`); any other effect runs through its
Python hooks in the same march, uncompiled and so much slower
(docs/design/fast-solver.md has the measured times).

The kernels are compiled once after installing (:func:`load_kernels` says so
on the log) and loaded from numba's cache by later processes; that set-up
time is reported apart from the simulation's (``quality["kernel_setup_s"]``,
not in ``wall_time_s``).
"""

from __future__ import annotations

import logging
import math
import time
import types

import numpy as np
from numba.core import event
from scipy.linalg import matrix_balance

from groanmeter.effects.base import Effect
from groanmeter.errors import ModelError
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.signals import stop_signals_held
from groanmeter.sim.result import SimResult, Transition
from groanmeter.sim.user_kernels import march_for

log = logging.getLogger(__name__)

#: The compiled kernels module (groanmeter.sim._kernels) once :func:`load_kernels` ran.
_kernels = None

STICK, SLIP_POSITIVE, SLIP_NEGATIVE = 0, 1, 2
#: Longest internal step (s): below ~8 kHz output, samples are split into substeps.
MAX_STEP_S = 1.0 / 8000.0
#: Width of a compiled effect's parameter row.
KERNEL_PARAM_WIDTH = 4


def load_kernels() -> float:
    """Compile the solver's kernels, or load them from numba's cache; the seconds it took.

    Importing :mod:`groanmeter.sim._kernels` compiles its explicit signatures
    (first run after installing: says so once on the log) or loads the
    cached machine code. Returns 0.0 when the kernels are loaded already in
    this process. Call it before forking workers so none pays for it again.
    Ctrl-C and SIGTERM wait for the end of the load (:mod:`groanmeter.signals`).
    """
    global _kernels
    if _kernels is not None:
        return 0.0
    started = time.perf_counter()
    with stop_signals_held(), event.install_listener("numba:compile", _CompileNotice()):
        from groanmeter.sim import _kernels as module
    _kernels = module
    return time.perf_counter() - started


class _CompileNotice(event.Listener):
    """Logs once, when numba starts compiling a kernel (never when the cache has them all)."""

    def __init__(self):
        self.said = False

    def on_start(self, _event) -> None:
        if not self.said:
            self.said = True
            log.warning(
                "compiling the fast solver's kernels (once after installing, ~10 s; "
                "later runs load them from the cache)"
            )

    def on_end(self, _event) -> None:
        pass


def phase_matrices(system: ModelSystem) -> tuple[np.ndarray, np.ndarray]:
    """State and input matrices of the three phases, (3, 2n, 2n) and (3, 2n, 3 + n).

    Phase 0 sticking (r and b share one acceleration, eq. 14), 1 and 2
    slipping with v > 0 / v < 0 (eq. 3 with Tb = +-rb mu_k Fn, eq. 6).
    Inputs [Td (N m), Fn (N), dTb (N m), w_0..w_{n-1} (N m)].
    """
    n = system.n_dof
    p = system.params
    inertia = system.inertia
    A = np.zeros((3, 2 * n, 2 * n))
    B = np.zeros((3, 2 * n, 3 + n))
    friction = np.zeros(n)
    friction[ROTOR], friction[CALIPER] = -1.0, 1.0  # -Tb on the rotor, +Tb on the caliper
    for phase in (STICK, SLIP_POSITIVE, SLIP_NEGATIVE):
        L = np.diag(1.0 / inertia)
        if phase == STICK:
            locked = np.zeros(n)
            locked[[ROTOR, CALIPER]] = 1.0 / (inertia[ROTOR] + inertia[CALIPER])
            L[ROTOR] = L[CALIPER] = locked
        A[phase, :n, n:] = np.eye(n)
        A[phase, n:, :n] = -L @ system.K
        A[phase, n:, n:] = -L @ system.C
        B[phase, n:, 0] = L[:, 0]
        if phase != STICK:
            direction = 1.0 if phase == SLIP_POSITIVE else -1.0
            B[phase, n:, 1] = L @ friction * direction * p.rb * p.mu_k
            B[phase, n:, 2] = L @ friction
        B[phase, n:, 3:] = L
    return A, B


def propagators(A: np.ndarray, B: np.ndarray, h_s: float, order: int = 3) -> tuple:
    """Exact one-step propagators for inputs polynomial over a step of ``h_s`` s.

    x(h) = Phi x(0) + E0 u(0) + E1 u'(0) + E2 u''(0) (``order`` 3; order 2
    stops at E1), from the matrix exponential of
    [[A, B, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]] h
    (balanced, then :func:`groanmeter.sim._kernels.expm_small`, BLAS-free).
    """
    load_kernels()
    phases, dim, m = B.shape
    size = dim + order * m
    Phi = np.empty_like(A)
    E = np.empty((order, phases, dim, m))
    for k in range(phases):
        Z = np.zeros((size, size))
        Z[:dim, :dim] = A[k]
        Z[:dim, dim : dim + m] = B[k]
        for j in range(order - 1):
            rows = slice(dim + j * m, dim + (j + 1) * m)
            Z[rows, dim + (j + 1) * m : dim + (j + 2) * m] = np.eye(m)
        # balance first (T^-1 Z T, powers of 2: exact): the theta and omega rows differ by
        # ~omega^2 h, and squaring the unbalanced matrix accumulates rounding
        balanced, (scale, _) = matrix_balance(Z * h_s, permute=False, separate=True)
        work = np.empty((3, size, size))
        _kernels.expm_small(np.ascontiguousarray(balanced), work)
        M = work[2] * scale[:, None] / scale[None, :]
        Phi[k] = M[:dim, :dim]
        for j in range(order):
            E[j, k] = M[:dim, dim + j * m : dim + (j + 1) * m]
    return (Phi, *E)


def step_matrices(
    A: np.ndarray, B: np.ndarray, h_s: float, effects: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Per-phase step matrices G (3, 2n, 2n + 6) and Gw (3, 2n, 2 (1 + n)).

    x(t + h) = G [x, Td0, Fn0, Td_half, Fn_half, Td1, Fn1] + Gw [w, w'] with the
    time inputs sampled at t, t + h/2, t + h and interpolated by the quadratic
    through them: u' = (4 u_half - 3 u0 - u1)/h, u'' = 4 (u0 - 2 u_half + u1)/h^2
    (so the input weights Q0 + Qh + Q1 = E0 integrate like Simpson's rule).
    Without ``effects`` Gw is zero (never used).
    """
    Phi, E0, E1, E2 = propagators(A, B[:, :, :2], h_s)
    q0 = E0 - 3.0 / h_s * E1 + 4.0 / h_s**2 * E2
    qh = 4.0 / h_s * E1 - 8.0 / h_s**2 * E2
    q1 = -1.0 / h_s * E1 + 4.0 / h_s**2 * E2
    G = np.ascontiguousarray(np.concatenate([Phi, q0, qh, q1], axis=2))
    if effects:
        _, W0, W1 = propagators(A, B[:, :, 2:], h_s, order=2)
        Gw = np.ascontiguousarray(np.concatenate([W0, W1], axis=2))
    else:
        Gw = np.zeros((B.shape[0], B.shape[1], 2 * (B.shape[2] - 2)))
    return G, Gw


def sticking_torque_row(system: ModelSystem) -> np.ndarray:
    """Weights s with Tb_ST = s . x for the linear forces (eq. 16 generalized), N m."""
    jr, jb = system.inertia[ROTOR], system.inertia[CALIPER]
    rows = np.hstack([-system.K, -system.C])
    return (jb * rows[ROTOR] - jr * rows[CALIPER]) / (jr + jb)


def _compiled_effects(system: ModelSystem) -> tuple[np.ndarray, np.ndarray] | None:
    """(codes, parameter rows) when every state-dependent effect has a kernel, else None."""
    load_kernels()
    effects = system.state_effects
    codes = np.zeros(len(effects), dtype=np.int64)
    params = np.zeros((len(effects), KERNEL_PARAM_WIDTH))
    for i, effect in enumerate(effects):
        if effect.kernel is None or effect.kernel not in _kernels.KERNELS:
            return None
        codes[i] = _kernels.KERNELS[effect.kernel]
        row = np.asarray(effect.kernel_params(system), dtype=float)
        params[i, : row.size] = row
    return codes, params


def _python_effect_inputs(system: ModelSystem):
    """``_evaluate_w`` of the generic path: effect inputs [dTb, w] from Python hooks."""
    p = system.params
    law = system.friction_law
    extras = [e for e in system.state_effects if _overrides(e, "friction_torque")]
    forces = [e for e in system.state_effects if _overrides(e, "nonlinear_force")]

    def evaluate_w(has_effects, t, x, fn, phase, n, codes, params, out):
        out[:] = 0.0
        theta, omega = x[:n], x[n:]
        for effect in forces:
            out[1:] += np.asarray(effect.nonlinear_force(theta, omega, p), dtype=float)
        if phase != STICK:
            speed = abs(omega[ROTOR] - omega[CALIPER])
            mu = p.mu_k if law is None else float(law.friction_coefficient(speed, p.mu_k, p.mu_s))
            torque = p.rb * (mu - p.mu_k) * fn
            for effect in extras:
                torque += float(effect.friction_torque(speed, fn, p.rb))
            out[0] = torque if phase == SLIP_POSITIVE else -torque

    return evaluate_w


def _overrides(effect: Effect, hook: str) -> bool:
    return getattr(type(effect), hook) is not getattr(Effect, hook)


def _python_march(system: ModelSystem):
    """The same march, uncompiled, calling the effects' Python hooks for the effect inputs."""
    namespace = dict(vars(_kernels))
    namespace["_evaluate_w"] = _python_effect_inputs(system)
    return types.FunctionType(_kernels.march.py_func.__code__, namespace, "march")


def simulate_fast(system: ModelSystem, *, fs_hz: float = 48000.0, substeps: int = 1) -> SimResult:
    """Integrate ``system`` over [0, duration_s] with events located exactly.

    Parameters
    ----------
    system : ModelSystem
        Parameters, forcing and effects.
    fs_hz : float
        Output sample rate (Hz); samples at k / fs_hz, k = 0 .. round(duration fs).
    substeps : int
        Internal steps per output sample (default 1; raised so that the
        internal step is at most ``MAX_STEP_S`` = 1/8000 s). Only
        state-dependent effects gain from more; the linear phases are exact
        at any step.

    Returns
    -------
    SimResult
        States, accelerations, sticking flags and every transition; transitions
        are located to ~1e-12 s or better.
    """
    if substeps < 1 or int(substeps) != substeps:
        raise ModelError(f"{substeps=} must be a whole number >= 1")
    setup_s = load_kernels()
    start = time.perf_counter()
    n_out = int(round(system.duration_s * fs_hz))
    if n_out < 1:
        raise ModelError(f"duration {system.duration_s:g} s is shorter than one sample")
    # a coarse output grid still marches internally at <= MAX_STEP_S, so guard sign
    # changes are not missed (a slip lasts >= a few ms) and the input stays smooth
    substeps = max(int(substeps), math.ceil(1.0 / (fs_hz * MAX_STEP_S) - 1e-9))
    h = 1.0 / (fs_hz * substeps)
    fn_half, td_half = _half_step_inputs(system, h, n_out * substeps)
    has_effects = bool(system.state_effects)
    out, transitions, path = _march(system, h, n_out, substeps, fn_half, td_half)
    quality = {
        "internal_step_s": h,
        "substeps": int(substeps),
        "effects_path": path if has_effects else "none",
        "input_interp_error_n": _interp_error(fn_half),
        "kernel_setup_s": setup_s,
    }
    return SimResult(
        system=system,
        time_s=np.arange(n_out + 1) / fs_hz,
        theta=out["theta"],
        omega=out["omega"],
        accel=out["accel"],
        sticking=out["sticking"],
        normal_force_n=fn_half[:: 2 * substeps].copy(),
        transitions=transitions,
        solver="fast",
        wall_time_s=time.perf_counter() - start,
        quality=quality,
    )


def _half_step_inputs(system: ModelSystem, h: float, n_steps: int) -> tuple:
    """Normal force (N) and drive torque (N m) at every half internal step."""
    t_half = np.arange(2 * n_steps + 1) * (0.5 * h)
    fn_half = np.ascontiguousarray(system.normal_force(t_half), dtype=float)
    td_half = np.ascontiguousarray(system.drive_torque(t_half), dtype=float)
    if not (np.all(np.isfinite(fn_half)) and np.all(np.isfinite(td_half))):
        raise ModelError("the normal force or drive torque is not finite over the run")
    return fn_half, td_half


def _march(system, h, n_out, substeps, fn_half, td_half) -> tuple[dict, list[Transition], str]:
    """Run the compiled (or, for uncompiled effects, Python) march over the whole run.

    Returns the output arrays (``theta``, ``omega``, ``accel``, ``sticking``),
    the transitions and which effects path ran (``"compiled"``/``"python"``).
    """
    n = system.n_dof
    n_steps = n_out * substeps
    A, B = phase_matrices(system)
    G, Gw = step_matrices(A, B, h, effects=bool(system.state_effects))
    compiled = _compiled_effects(system)
    has_effects = bool(system.state_effects)
    if compiled is not None or not has_effects:
        codes, params = compiled or (np.zeros(0, np.int64), np.zeros((0, KERNEL_PARAM_WIDTH)))
        march, path = _kernels.march, "compiled"
    elif (user := march_for(system, _kernels)) is not None:
        (march, codes, params), path = user, "compiled-user"
    else:
        codes, params = np.zeros(0, np.int64), np.zeros((0, KERNEL_PARAM_WIDTH))
        march, path = _python_march(system), "python"
    out = {
        "theta": np.empty((n_out + 1, n)),
        "omega": np.empty((n_out + 1, n)),
        "accel": np.empty((n_out + 1, n)),
        "sticking": np.empty(n_out + 1, dtype=np.bool_),
    }
    capacity = n_steps + 64
    ev_time = np.empty(capacity)
    ev_kind = np.empty(capacity, dtype=np.int8)
    ev_dir = np.empty(capacity, dtype=np.int8)
    p = system.params
    terms, vectors = _kernels.workspace(n, B.shape[2] - 2)
    status, n_events = march(
        n,
        h,
        n_steps,
        substeps,
        A,
        B,
        G,
        Gw,
        td_half,
        fn_half,
        sticking_torque_row(system),
        system.inertia[ROTOR],
        system.inertia[CALIPER],
        p.rb * p.mu_s,
        np.ascontiguousarray(system.initial_state(), dtype=float),
        STICK,
        has_effects,
        codes,
        params,
        out["theta"],
        out["omega"],
        out["accel"],
        out["sticking"],
        ev_time,
        ev_kind,
        ev_dir,
        terms,
        vectors,
    )
    if status == _kernels.CHATTER:
        raise ModelError(
            f"stick-slip chatter: more than {_kernels.MAX_EVENTS_PER_STEP} transitions "
            f"within one step near t = {ev_time[n_events - 1]:.6f} s"
        )
    if status == _kernels.SERIES_DIVERGED:
        raise ModelError(
            "the exact sub-step series did not converge: a mode is too stiff for the "
            f"step {h:g} s; raise fs or substeps"
        )
    if status != _kernels.OK:
        raise ModelError(f"fast solver failed (status {status})")
    transitions = [
        Transition(float(ev_time[i]), "slip" if ev_kind[i] == 1 else "stick", int(ev_dir[i]))
        for i in range(n_events)
    ]
    return out, transitions, path


def _interp_error(fn_half: np.ndarray) -> float:
    """Largest error (N) of the quadratic input of any step, from third differences.

    Quadratic interpolation through samples h/2 apart errs by about
    d3Fn/dt3 (h/2)^3 / 16 at the quarter points, i.e. |third difference| / 16.
    A kink or jump in the forcing itself (Case I at 2 tau and 2 tau + alpha)
    dominates it; the estimate is then only indicative for that one step.
    """
    if fn_half.size < 4:
        return 0.0
    return float(np.max(np.abs(np.diff(fn_half, 3)))) / 16.0
