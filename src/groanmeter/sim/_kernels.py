"""Compiled kernels of the fast event-located solver (numba, explicit signatures, ``cache=True``).

The march in :func:`march` advances the piecewise-linear model of
:mod:`groanmeter.sim.fast` sample by sample:

- a full step uses the exact discrete propagator of the current phase
  (``G`` from an augmented matrix exponential) with a quadratic input
  through the values at ``t_k``, ``t_k + h/2``, ``t_k + h``;
- a step in which a guard changes sign (stick: |Tb_ST| - rb mu_s Fn, eqs. 7
  and 16; slip: the slip velocity v, eq. 9) is re-solved from its start by
  the exact power series of the linear ODE (:func:`series`), whose guard
  polynomial is bisected to ~1e-15 s; the new phase restarts at the event
  time and the rest of the step is again a power series;
- state-dependent effect forces enter as an extra input, linear over each
  (sub-)step, by a predictor-corrector (exact linear part, second order in
  the nonlinear part).

State x = [theta (n), omega (n)]; phase 0 = sticking, 1 = slipping with v > 0,
2 = slipping with v < 0. Inputs u = [Td (N m), Fn (N), dTb (N m), w (n, N m)]:
drive torque, normal force, the effect's correction of the friction torque
(signed, acts -dTb on the rotor and +dTb on the caliper) and the effect's
generalized forces.

The effect kernels of the built-in effects are :func:`effect_forces` codes
(see ``KERNELS``); their parameter rows are built by each effect's
``kernel_params``. So one march serves every combination of effects.

Every kernel has one explicit signature and is compiled when this module is
imported (:func:`groanmeter.sim.fast.load_kernels` imports it at the first
simulation) once after installing; later processes load the machine code
from numba's cache (docs/design/fast-solver.md has both times). The kernels use
plain loops, not array expressions or slice assignments, whose numba
implementations (broadcasting checks with formatted error messages) cost
more to compile than the solver itself. A call with other argument types
fails loudly instead of compiling a second specialization.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import boolean as b1
from numba import float64 as f8
from numba import int8, int64, void
from numba import int64 as i8

ROTOR, CALIPER = 1, 2
#: Kernel name -> code understood by :func:`effect_forces`.
KERNELS = {"stribeck": 1, "pad_viscous": 2, "backlash": 3, "slip_friction_term": 4}
#: Power-series terms at most, and the relative size of the last term kept.
MAX_TERMS = 80
SERIES_TOL = 1e-18
#: Bisection halvings of a step when locating an event (h 2^-50 ~ 2e-20 s at 48 kHz).
BISECTIONS = 50
#: Events allowed inside one output step before the march reports chatter.
MAX_EVENTS_PER_STEP = 16

# march() status codes
OK, EVENT_OVERFLOW, CHATTER, SERIES_DIVERGED = 0, 1, 2, 3

# argument types: C-contiguous float64 arrays of 1-3 dimensions, int64 and bool vectors
A1, A2, A3 = f8[::1], f8[:, ::1], f8[:, :, ::1]
I1, B1 = int64[::1], b1[::1]

#: Scratch vectors of :func:`march`, in the order of its ``vectors`` argument, with their
#: lengths ("dim" = 2 n states, "mw" = effect inputs, else a number); see :func:`workspace`.
MARCH_VECTORS = (
    ("x", "dim"), ("gv", MAX_TERMS), ("gs", MAX_TERMS), ("v_row", "dim"),
    ("c0", 2), ("c1", 2), ("c2", 2), ("u", 2), ("du", 2), ("ddu", 2),
    ("w_a", "mw"), ("w_b", "mw"), ("dw", "mw"), ("y", "dim"), ("xp", "dim"),
)  # fmt: skip

#: march(n, h, n_steps, out_every, A, B, G, Gw, td_half, fn_half, st_row, jr, jb, rb_mu_s, x0,
#: phase0, has_effects, codes, params, theta, omega, accel, sticking, ev_time, ev_kind, ev_dir,
#: terms, vectors)
MARCH_SIGNATURE = numba.types.UniTuple(i8, 2)(
    i8, f8, i8, i8, A3, A3, A3, A3, A1, A1, A1, f8, f8, f8, A1,
    i8, b1, I1, A2, A2, A2, A2, B1, A1, int8[::1], int8[::1],
    A2, numba.types.UniTuple(A1, len(MARCH_VECTORS)),
)  # fmt: skip


def workspace(n: int, n_effect_inputs: int) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Zeroed scratch of :func:`march` for ``n`` DOFs: ``terms`` and the ``vectors`` tuple.

    Allocated here, in Python, so the compiled kernels allocate nothing
    (numba's array constructors cost more to compile than the march itself).
    """
    sizes = {"dim": 2 * n, "mw": n_effect_inputs}
    vectors = tuple(np.zeros(sizes.get(size, size)) for _, size in MARCH_VECTORS)
    return np.zeros((MAX_TERMS, 2 * n)), vectors


@numba.njit(void(f8, A1, f8, f8, b1, i8, I1, A2, A1), cache=True)
def effect_forces(t, x, fn, direction, sticking, n, codes, params, out):
    """Forces of compiled built-in effects at one state: out = [dTb, w_0..w_{n-1}].

    ``codes[i]`` selects the kernel of effect i, ``params[i]`` its parameter
    row. dTb (N m) is the signed change of the slipping friction torque from
    the paper's rb mu_k Fn (zero while sticking); w (N m) generalized forces.
    """
    for r in range(out.shape[0]):
        out[r] = 0.0
    v = x[n + ROTOR] - x[n + CALIPER]
    speed = abs(v)
    for i in range(codes.shape[0]):
        code = codes[i]
        p = params[i]
        if code == 1:  # stribeck: p = [rb, mu_s - mu_k, vs, delta]
            if not sticking:
                out[0] += direction * p[0] * fn * p[1] * np.exp(-((speed / p[2]) ** p[3]))
        elif code == 2:  # pad_viscous: p = [c_v, rb * slope]
            if not sticking:
                out[0] += direction * (p[0] + p[1] * fn) * speed
        elif code == 3:  # backlash: p = [kd, half gap, index d, index r]
            i_d, i_r = int(p[2]), int(p[3])
            wind = x[i_d] - x[i_r]
            if wind > p[1]:
                contact = wind - p[1]
            elif wind < -p[1]:
                contact = wind + p[1]
            else:
                contact = 0.0
            correction = p[0] * (wind - contact)  # the linear spring's excess force
            out[1 + i_d] += correction
            out[1 + i_r] -= correction
        elif code == 4:  # slip_friction_term: p = [a, q_mean, quantity (0 |v|, 1 theta_b)]
            if not sticking:
                q = speed if p[2] == 0.0 else x[CALIPER]
                out[0] += direction * p[0] * (q - p[1])


@numba.njit(i8(A2, A2, A1, A1, A1, A1, A1, A1, f8, A2), cache=True)
def series(A, B, x, u, du, ddu, w, dw, tau, terms):
    """Exact power series of x' = A x + B [u(s), w(s)] about s = 0, scaled to s = tau.

    u(s) = u + du s + ddu s^2 / 2 (time inputs), w(s) = w + dw s (effect
    inputs). Writes terms[j] = x^(j)(0) tau^j / j!, so x(sigma tau) =
    sum_j terms[j] sigma^j for sigma in [0, 1]. Returns the number of terms,
    or -1 if the series did not converge within ``MAX_TERMS``.
    """
    m_time = u.shape[0]
    dim = x.shape[0]
    scale = 0.0
    for r in range(dim):
        terms[0, r] = x[r]
        scale = max(scale, abs(x[r]))
    scale += 1e-300
    small = 0
    for j in range(1, MAX_TERMS):
        prev = terms[j - 1]
        f = tau / j
        size = 0.0
        for r in range(dim):
            acc = 0.0
            for c in range(dim):
                acc += A[r, c] * prev[c]
            # the input's (j-1)-th derivative, times tau^(j-1)/(j-1)!
            if j == 1:
                for c in range(m_time):
                    acc += B[r, c] * u[c]
                for c in range(w.shape[0]):
                    acc += B[r, m_time + c] * w[c]
            elif j == 2:
                for c in range(m_time):
                    acc += B[r, c] * du[c] * tau
                for c in range(w.shape[0]):
                    acc += B[r, m_time + c] * dw[c] * tau
            elif j == 3:
                for c in range(m_time):
                    acc += B[r, c] * ddu[c] * tau * tau / 2.0
            terms[j, r] = acc * f
            size = max(size, abs(terms[j, r]))
            scale = max(scale, abs(terms[j, r]))
        if j >= 4 and size <= SERIES_TOL * scale:
            small += 1
            if small == 2:
                return j + 1
        else:
            small = 0
    return -1


@numba.njit(void(A2, i8, f8, A1), cache=True)
def _eval(terms, nterms, sigma, out):
    for r in range(out.shape[0]):
        out[r] = terms[nterms - 1, r]
    for j in range(nterms - 2, -1, -1):
        for r in range(out.shape[0]):
            out[r] = out[r] * sigma + terms[j, r]


@numba.njit(void(A2, i8, A1, A1), cache=True)
def _scalar_poly(terms, nterms, weights, coeffs):
    for j in range(nterms):
        acc = 0.0
        for r in range(weights.shape[0]):
            acc += weights[r] * terms[j, r]
        coeffs[j] = acc


@numba.njit(f8(A1, i8, f8), cache=True)
def _horner(coeffs, nterms, sigma):
    acc = coeffs[nterms - 1]
    for j in range(nterms - 2, -1, -1):
        acc = acc * sigma + coeffs[j]
    return acc


@numba.njit(b1(i8, f8, A1, A1, i8, f8, f8, f8, f8, f8), cache=True)
def _triggered(phase, sigma, gv, gs, nterms, st_w0, st_w1, b0, b1, b2):
    """Guard of ``phase`` at sigma: slip -> v has crossed zero; stick -> breakaway (eq. 7)."""
    if phase == 0:
        tb_st = _horner(gs, nterms, sigma) + st_w0 + st_w1 * sigma
        return abs(tb_st) - (b0 + sigma * (b1 + sigma * b2)) > 0.0
    direction = 1.0 if phase == 1 else -1.0
    return direction * _horner(gv, nterms, sigma) < 0.0


@numba.njit(void(A1, A1, A1, f8, A1, A1, A1), cache=True)
def _time_inputs(c0, c1, c2, s, u, du, ddu):
    """Quadratic time input c0 + c1 s + c2 s^2 and its derivatives at s."""
    for i in range(c0.shape[0]):
        u[i] = c0[i] + s * (c1[i] + s * c2[i])
        du[i] = c1[i] + 2.0 * s * c2[i]
        ddu[i] = 2.0 * c2[i]


@numba.njit(void(b1, f8, A1, f8, i8, i8, I1, A2, A1), cache=True)
def _evaluate_w(has_effects, t, x, fn, phase, n, codes, params, w):
    """Effect inputs [dTb, w] at one state (zero without effects).

    The uncompiled march of the generic Python-effect path replaces this
    function by one calling the effects' Python hooks.
    """
    if has_effects:
        direction = 0.0 if phase == 0 else (1.0 if phase == 1 else -1.0)
        effect_forces(t, x, fn, direction, phase == 0, n, codes, params, w)
    else:
        for r in range(w.shape[0]):
            w[r] = 0.0


@numba.njit(void(A1, i8, f8, f8), cache=True)
def _lock(x, n, jr, jb):
    """Sticking: r and b share the momentum-weighted common velocity (eq. 14)."""
    common = (jr * x[n + ROTOR] + jb * x[n + CALIPER]) / (jr + jb)
    x[n + ROTOR] = common
    x[n + CALIPER] = common


@numba.njit(void(A1, i8, A3, A3, A1, A1, i8, A1, A1, A1, i8, i8, b1), cache=True)
def _full_step(x, phase, G, Gw, td_half, fn_half, k, w_a, dw, y, dim, mw, with_w):
    """One exact step: y = G [x, u(t_k), u(t_k + h/2), u(t_k + h)] (+ Gw [w_a, dw]).

    G = [Phi | Q0 | Qh | Q1] folds the quadratic input through the three
    samples into the propagator columns (see ``groanmeter.sim.fast.step_matrices``).
    """
    j = 2 * k
    u0, u1, u2 = td_half[j], td_half[j + 1], td_half[j + 2]
    f0, f1, f2 = fn_half[j], fn_half[j + 1], fn_half[j + 2]
    p = phase
    for r in range(dim):
        acc = 0.0
        for c in range(dim):
            acc += G[p, r, c] * x[c]
        acc += G[p, r, dim] * u0 + G[p, r, dim + 1] * f0
        acc += G[p, r, dim + 2] * u1 + G[p, r, dim + 3] * f1
        acc += G[p, r, dim + 4] * u2 + G[p, r, dim + 5] * f2
        if with_w:
            for c in range(mw):
                acc += Gw[p, r, c] * w_a[c] + Gw[p, r, mw + c] * dw[c]
        y[r] = acc


@numba.njit(b1(i8, A1, A1, f8, f8, A1, A1, f8, i8, f8, f8), cache=True)
def _end_triggered(phase, y, st_row, st_wr, st_wb, w_a, dw, h, n, fn_end, rb_mu_s):
    if phase == 0:
        tb_st = 0.0
        for r in range(y.shape[0]):
            tb_st += st_row[r] * y[r]
        tb_st += st_wr * (w_a[1 + ROTOR] + dw[1 + ROTOR] * h)
        tb_st += st_wb * (w_a[1 + CALIPER] + dw[1 + CALIPER] * h)
        return abs(tb_st) - rb_mu_s * fn_end > 0.0
    v = y[n + ROTOR] - y[n + CALIPER]
    return (v if phase == 1 else -v) < 0.0


@numba.njit(void(i8, A1, i8, A3, A3, f8, f8, A1, i8, A2, A2, A2, B1), cache=True)
def _write(i, x, phase, A, B, td, fn, w, n, theta, omega, accel, sticking):
    """Sample i: states, and the acceleration x' = A x + B u of the current phase."""
    dim = 2 * n
    p = phase
    for r in range(n):
        theta[i, r] = x[r]
        omega[i, r] = x[n + r]
        acc = B[p, n + r, 0] * td + B[p, n + r, 1] * fn
        for c in range(dim):
            acc += A[p, n + r, c] * x[c]
        for c in range(w.shape[0]):
            acc += B[p, n + r, 2 + c] * w[c]
        accel[i, r] = acc
    sticking[i] = phase == 0


@numba.njit(MARCH_SIGNATURE, cache=True)
def march(
    n,
    h,
    n_steps,
    out_every,
    A,
    B,
    G,
    Gw,
    td_half,
    fn_half,
    st_row,
    jr,
    jb,
    rb_mu_s,
    x0,
    phase0,
    has_effects,
    codes,
    params,
    theta,
    omega,
    accel,
    sticking,
    ev_time,
    ev_kind,
    ev_dir,
    terms,
    vectors,
):
    """Advance the model over ``n_steps`` internal steps of ``h`` s, writing every ``out_every``.

    Returns (status, number of events). Events: ``ev_time`` (s), ``ev_kind``
    (1 slip, 0 stick), ``ev_dir`` (+1/-1). ``terms`` and ``vectors`` are the
    zeroed scratch of :func:`workspace`.
    """
    dim = 2 * n
    mw = B.shape[2] - 2  # effect inputs: dTb and w
    x, gv, gs, v_row, c0, c1, c2, u, du, ddu, w_a, w_b, dw, y, xp = vectors
    for r in range(dim):
        x[r] = x0[r]
    phase = phase0
    n_events = 0
    v_row[n + ROTOR] = 1.0
    v_row[n + CALIPER] = -1.0
    # Tb_ST weights of the effect inputs (eq. 16 generalized): (Jb w_r - Jr w_b)/(Jr+Jb)
    st_wr = jb / (jr + jb)
    st_wb = -jr / (jr + jb)

    _evaluate_w(has_effects, 0.0, x, fn_half[0], phase, n, codes, params, w_a)
    _write(0, x, phase, A, B, td_half[0], fn_half[0], w_a, n, theta, omega, accel, sticking)

    for k in range(n_steps):
        t_k = k * h
        # -- try the full step with the exact propagator (predictor: w held at w_a)
        for i in range(mw):
            dw[i] = 0.0
        _full_step(x, phase, G, Gw, td_half, fn_half, k, w_a, dw, y, dim, mw, has_effects)
        if has_effects:  # corrector: w linear from w_a to w at the predicted end
            fn1 = fn_half[2 * k + 2]
            _evaluate_w(has_effects, t_k + h, y, fn1, phase, n, codes, params, w_b)
            for i in range(mw):
                dw[i] = (w_b[i] - w_a[i]) / h
            _full_step(x, phase, G, Gw, td_half, fn_half, k, w_a, dw, y, dim, mw, has_effects)
        fn_end = fn_half[2 * k + 2]
        if not _end_triggered(phase, y, st_row, st_wr, st_wb, w_a, dw, h, n, fn_end, rb_mu_s):
            for r in range(dim):
                x[r] = y[r]
        else:
            for i in range(2):
                src = td_half if i == 0 else fn_half
                a, mid, b = src[2 * k], src[2 * k + 1], src[2 * k + 2]
                c0[i] = a
                c1[i] = (4.0 * mid - 3.0 * a - b) / h
                c2[i] = 2.0 * (a - 2.0 * mid + b) / (h * h)
            # -- a guard changed sign: march the step by power series, event by event
            s = 0.0
            n_here = 0
            while True:
                tau = h - s
                _time_inputs(c0, c1, c2, s, u, du, ddu)
                if n_here > 0:
                    fn_s = u[1]
                    _evaluate_w(has_effects, t_k + s, x, fn_s, phase, n, codes, params, w_a)
                for i in range(mw):
                    dw[i] = 0.0
                nterms = series(A[phase], B[phase], x, u, du, ddu, w_a, dw, tau, terms)
                if nterms < 0:
                    return SERIES_DIVERGED, n_events
                if has_effects:
                    _eval(terms, nterms, 1.0, xp)
                    fn1 = fn_half[2 * k + 2]
                    _evaluate_w(has_effects, t_k + h, xp, fn1, phase, n, codes, params, w_b)
                    for i in range(mw):
                        dw[i] = (w_b[i] - w_a[i]) / tau
                    nterms = series(A[phase], B[phase], x, u, du, ddu, w_a, dw, tau, terms)
                    if nterms < 0:
                        return SERIES_DIVERGED, n_events
                _scalar_poly(terms, nterms, v_row, gv)
                _scalar_poly(terms, nterms, st_row, gs)
                st_w0 = st_wr * w_a[1 + ROTOR] + st_wb * w_a[1 + CALIPER]
                st_w1 = (st_wr * dw[1 + ROTOR] + st_wb * dw[1 + CALIPER]) * tau
                b0 = rb_mu_s * u[1]
                b1 = rb_mu_s * du[1] * tau
                b2 = rb_mu_s * ddu[1] * tau * tau / 2.0
                if not _triggered(phase, 1.0, gv, gs, nterms, st_w0, st_w1, b0, b1, b2):
                    _eval(terms, nterms, 1.0, x)
                    break
                lo, hi = 0.0, 1.0
                for _ in range(BISECTIONS):
                    mid_s = 0.5 * (lo + hi)
                    if _triggered(phase, mid_s, gv, gs, nterms, st_w0, st_w1, b0, b1, b2):
                        hi = mid_s
                    else:
                        lo = mid_s
                sigma = hi
                _eval(terms, nterms, sigma, x)
                s_event = s + sigma * tau
                tb_st = _horner(gs, nterms, sigma) + st_w0 + st_w1 * sigma
                breakaway = b0 + sigma * (b1 + sigma * b2)
                if n_events >= ev_time.shape[0]:
                    return EVENT_OVERFLOW, n_events
                ev_time[n_events] = t_k + s_event
                if phase == 0 or abs(tb_st) > breakaway:
                    # stick -> slip, or v reverses without sticking: slip in the
                    # direction of Tb_ST (eq. 17)
                    phase = 1 if tb_st > 0.0 else 2
                    ev_kind[n_events] = 1
                    ev_dir[n_events] = 1 if phase == 1 else -1
                    _lock(x, n, jr, jb)  # v = 0 exactly at the start of the slip
                else:
                    ev_kind[n_events] = 0
                    ev_dir[n_events] = 1 if phase == 1 else -1
                    phase = 0
                    _lock(x, n, jr, jb)
                n_events += 1
                n_here += 1
                if n_here > MAX_EVENTS_PER_STEP:
                    return CHATTER, n_events
                s = s_event
                if s >= h:
                    break
        if phase == 0:
            _lock(x, n, jr, jb)
        if has_effects:  # effect inputs at the new sample (zero without effects)
            _evaluate_w(has_effects, t_k + h, x, fn_half[2 * k + 2], phase, n, codes, params, w_a)
        if (k + 1) % out_every == 0:
            _write(
                (k + 1) // out_every,
                x,
                phase,
                A,
                B,
                td_half[2 * k + 2],
                fn_half[2 * k + 2],
                w_a,
                n,
                theta,
                omega,
                accel,
                sticking,
            )
    return OK, n_events


#: Taylor degree of :func:`expm_small` after scaling to ||M||_inf <= 1/2 (error < 1e-22).
EXPM_DEGREE = 18


@numba.njit(void(A2, A2, A2), cache=True)
def _matmul(A, B, out):
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    for i in range(n):
        for j in range(p):
            acc = 0.0
            for k in range(m):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc


@numba.njit(void(A2, A3), cache=True)
def expm_small(M, work):
    """Matrix exponential of a small dense matrix: Taylor series with scaling and squaring.

    Plain loops (no BLAS), so dozens of 10-30 square matrices cost tens of
    microseconds even where a multi-threaded BLAS makes ``scipy.linalg.expm``
    take milliseconds. Scales by 2^-s to ||M||_inf <= 1/2, sums the series to
    degree 18 by Horner's rule, then squares s times. ``work`` (3, n, n) is
    scratch; the exponential is left in ``work[2]``.
    """
    n = M.shape[0]
    norm = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(M[i, j])
        norm = max(norm, row)
    s = 0
    while norm > 0.5:
        norm *= 0.5
        s += 1
    scale = 0.5**s
    X, T, E = work[0], work[1], work[2]
    for i in range(n):
        for j in range(n):
            X[i, j] = M[i, j] * scale
            E[i, j] = 1.0 if i == j else 0.0
    for k in range(EXPM_DEGREE, 0, -1):
        _matmul(X, E, T)
        for i in range(n):
            for j in range(n):
                E[i, j] = T[i, j] / k + (1.0 if i == j else 0.0)
    for _ in range(s):
        _matmul(E, E, T)
        for i in range(n):
            for j in range(n):
                E[i, j] = T[i, j]
