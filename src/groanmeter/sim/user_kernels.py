"""Compiled kernels for user effects: the fast solver's march at compiled speed.

An effect with state-dependent hooks (``friction_coefficient``,
``friction_torque``, ``nonlinear_force``) is evaluated at every step of the
fast solver. The built-ins do that in compiled code
(:func:`groanmeter.sim._kernels.effect_forces`); a user effect's Python hooks
run the whole march uncompiled, about 15-18x slower. A user effect can supply
the compiled twin of its hooks itself:

.. code-block:: python

    import numba
    from groanmeter.sim.user_kernels import KERNEL_SIGNATURE

    @numba.njit(KERNEL_SIGNATURE, cache=True)
    def my_forces(t, x, fn, direction, sticking, n, p, out):
        if not sticking:
            speed = abs(x[n + 1] - x[n + 2])  # |v| = |r' - b'|
            out[0] += direction * p[0] * speed  # a friction torque c_v |v| (N m)

    class MyEffect(Effect):
        kernel = my_forces
        def kernel_params(self, system):
            return np.array([self.c_v])
        def friction_torque(self, slip_speed, normal_force, rb):
            return self.c_v * slip_speed  # the Python hook stays: it is the reference

The protocol (:data:`KERNEL_SIGNATURE`): ``kernel(t, x, fn, direction,
sticking, n, p, out)`` with the time t (s), the state x = [theta (n), omega
(n)] (rad, rad/s; coordinates d, r, b, t and any extra DOFs), the actual
normal force fn (N), direction = sign of the slip (+1/-1 while slipping, 0
while sticking), ``sticking``, the number of coordinates n and the effect's
parameter row p = ``kernel_params(system)`` (1-D floats, any length). It
*adds* to ``out`` (never overwrites): ``out[0]`` the signed change of the
slipping friction torque from the paper's rb mu_k Fn (acts -out[0] on the
rotor and +out[0] on the caliper; leave it alone while sticking), ``out[1 + i]``
the generalized force on coordinate i (N m). That is exactly what the Python
hooks give: out[0] = direction (rb (mu(|v|) - mu_k) Fn + friction_torque(|v|,
Fn, rb)) while slipping, out[1:] = nonlinear_force(theta, omega, params).

The effect keeps its Python hooks: ``ModelSystem``, the paper solver and the
initial state use them, and before the first run :func:`march_for` checks the
kernel against them at a set of states (:data:`CHECK_STATES`); a kernel that
disagrees by more than :data:`CHECK_RTOL` is an error naming the effect.

The fast solver's march calls the effect kernels through one function,
``_evaluate_w``; :func:`march_for` compiles a march whose ``_evaluate_w``
calls the built-in kernels and then each user kernel (once per process and
set of kernels: about 1-3 s, not cached on disk).
"""

from __future__ import annotations

import functools
import logging
import time
import types

import numba
import numpy as np
from numba import boolean as b1
from numba import float64 as f8
from numba import int64 as i8
from numba import void

from groanmeter.effects.base import Effect
from groanmeter.errors import ModelError
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem
from groanmeter.signals import stop_signals_held

log = logging.getLogger(__name__)

#: The one signature of a user kernel: (t, x, fn, direction, sticking, n, p, out).
KERNEL_SIGNATURE = void(f8, f8[::1], f8, f8, b1, i8, f8[::1], f8[::1])
#: States at which a user kernel is checked against the effect's Python hooks.
CHECK_STATES = 12
#: Largest relative disagreement (of the largest force) allowed by that check.
CHECK_RTOL = 1e-9
#: Width of a built-in kernel's parameter row (``groanmeter.sim.fast.KERNEL_PARAM_WIDTH``).
BUILTIN_PARAM_WIDTH = 4


def user_kernel(effect: Effect):
    """The effect's compiled kernel when it supplies one (a numba function), else None."""
    kernel = type(effect).kernel
    return kernel if isinstance(kernel, numba.core.registry.CPUDispatcher) else None


def march_for(system: ModelSystem, kernels_module: types.ModuleType):
    """``(march, codes, params)`` running every state effect compiled, or None.

    ``kernels_module`` is the loaded built-in kernels module
    (:data:`groanmeter.sim.fast._kernels`), whose march is recompiled.

    None when some state-dependent effect has neither a built-in kernel nor a
    user kernel (the march then runs uncompiled). ``codes`` and ``params`` are
    the built-in kernels' codes and the parameter rows of all state effects in
    order (a user effect's row has code 0, which the built-in kernels skip).

    Raises
    ------
    ModelError
        A user kernel disagrees with its effect's Python hooks, or its parameter
        row is not a finite 1-D float array.
    """
    effects = system.state_effects
    user = [user_kernel(e) for e in effects]
    if not any(k is not None for k in user):
        return None
    rows = []
    codes = np.zeros(len(effects), dtype=np.int64)
    for i, (effect, kernel) in enumerate(zip(effects, user, strict=True)):
        if kernel is None:
            if effect.kernel is None or effect.kernel not in kernels_module.KERNELS:
                return None
            codes[i] = kernels_module.KERNELS[effect.kernel]
        rows.append(_row(effect, system))
    width = max(BUILTIN_PARAM_WIDTH, *(r.size for r in rows))
    params = np.zeros((len(effects), width))
    for i, row in enumerate(rows):
        params[i, : row.size] = row
    slots = tuple((i, k) for i, k in enumerate(user) if k is not None)
    for i, kernel in slots:
        check_kernel(effects[i], system, kernel, params[i])
    return compiled_march(slots, kernels_module), codes, params


def _row(effect: Effect, system: ModelSystem) -> np.ndarray:
    row = np.ascontiguousarray(effect.kernel_params(system), dtype=float)
    if row.ndim != 1 or not np.all(np.isfinite(row)):
        raise ModelError(
            f"effect {effect.name!r}: kernel_params must give a finite 1-D row, got {row!r}"
        )
    return row


@functools.cache
def compiled_march(slots: tuple[tuple[int, object], ...], kernels_module: types.ModuleType):
    """The march with user kernels ``slots`` ((row, kernel), ...) after the built-ins.

    Compiled once per process and set of kernels (numba's dispatchers compare by
    identity, so one loaded effect file gives one march); Ctrl-C and SIGTERM wait
    for the compilation's end (:mod:`groanmeter.signals`).
    """
    with stop_signals_held():
        return _compile_march(slots, kernels_module)


def _compile_march(slots: tuple[tuple[int, object], ...], kernels_module: types.ModuleType):
    """:func:`compiled_march`'s compilation (its source built, then numba's njit)."""
    started = time.perf_counter()
    names = {f"_user_kernel_{j}": kernel for j, (_, kernel) in enumerate(slots)}
    calls = "".join(
        f"    _user_kernel_{j}(t, x, fn, direction, sticking, n, params[{row}], w)\n"
        for j, (row, _) in enumerate(slots)
    )
    source = (
        "def _evaluate_w(has_effects, t, x, fn, phase, n, codes, params, w):\n"
        "    direction = 0.0 if phase == 0 else (1.0 if phase == 1 else -1.0)\n"
        "    sticking = phase == 0\n"
        "    effect_forces(t, x, fn, direction, sticking, n, codes, params, w)\n" + calls
    )
    namespace = {"effect_forces": kernels_module.effect_forces, **names}
    exec(compile(source, "<groanmeter user kernels>", "exec"), namespace)
    signature = kernels_module._evaluate_w.nopython_signatures[0]
    evaluate_w = numba.njit(signature)(namespace["_evaluate_w"])
    march_namespace = dict(vars(kernels_module))
    march_namespace["_evaluate_w"] = evaluate_w
    source_march = types.FunctionType(
        kernels_module.march.py_func.__code__, march_namespace, "march"
    )
    march = numba.njit(kernels_module.MARCH_SIGNATURE)(source_march)
    log.info(
        "compiled the fast solver's march for %d user kernel(s) in %.1f s",
        len(slots),
        time.perf_counter() - started,
    )
    return march


def check_kernel(effect: Effect, system: ModelSystem, kernel, row: np.ndarray) -> None:
    """Compare ``kernel`` with ``effect``'s Python hooks at :data:`CHECK_STATES` states.

    The states spread around the initial state: displacements and velocities
    of typical stick-slip size, slipping both ways and sticking, at the
    normal force of t = 0 and of the end of the run.

    Raises
    ------
    ModelError
        The largest difference exceeds :data:`CHECK_RTOL` of the largest force.
    """
    n = system.n_dof
    p = system.params
    rng = np.random.default_rng(20240607)
    x0 = system.initial_state()
    scale_theta = np.maximum(np.abs(x0[:n]), 1e-4)
    fn_values = (float(system.normal_force(0.0)), float(system.normal_force(system.duration_s)))
    law = system.friction_law
    for k in range(CHECK_STATES):
        x = x0.copy()
        x[:n] += scale_theta * rng.uniform(-0.5, 0.5, n)
        x[n:] = rng.uniform(-0.5, 0.5, n)
        direction = (1.0, -1.0, 0.0)[k % 3]
        if direction == 0.0:
            x[n + CALIPER] = x[n + ROTOR]
        fn = fn_values[k % 2]
        got = np.zeros(1 + n)
        kernel(0.0, x, fn, direction, direction == 0.0, n, row, got)
        want = np.zeros(1 + n)
        theta, omega = x[:n], x[n:]
        forces = effect.nonlinear_force(theta, omega, p)
        if forces is not None:
            want[1:] = np.asarray(forces, dtype=float)
        if direction != 0.0:
            speed = abs(omega[ROTOR] - omega[CALIPER])
            torque = 0.0
            if law is effect:
                mu = float(effect.friction_coefficient(speed, p.mu_k, p.mu_s))
                torque += p.rb * (mu - p.mu_k) * fn
            extra = effect.friction_torque(speed, fn, p.rb)
            torque += 0.0 if extra is None else float(extra)
            want[0] = direction * torque
        scale = max(float(np.max(np.abs(want))), 1e-12)
        if np.max(np.abs(got - want)) > CHECK_RTOL * scale:
            raise ModelError(
                f"effect {effect.name!r}: its compiled kernel gives {got.tolist()} where its "
                f"Python hooks give {want.tolist()} (state {x.tolist()}, Fn {fn:g} N, "
                f"direction {direction:+g}); they must compute the same forces"
            )
