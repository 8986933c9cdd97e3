"""Simulator benchmark: the fast solver vs scipy's event-driven RK23 and the paper solver.

One run, all figures relative to baselines run in the same process:

(a) ``simulate_fast`` on the Case I sample (2.6 s, 48 kHz output): the first
    call in this process (numba compile or cache load) and the best of three
    warm calls;
(b) ``scipy.integrate.solve_ivp(method="RK23", max_step=2**-15)`` with the
    paper's settings: each phase integrated with terminal events for its
    guard (stick: rb mu_s Fn - |Tb_ST| = 0; slip: v = 0), restarted at each
    event, output on the 48 kHz grid;
(c) ``simulate_paper`` (RK23), the paper's algorithm in plain Python;
(ref) the same event-driven solve as (b) with DOP853, rtol 1e-12, atol 1e-15 and
      max_step 2^-15 s (without it the guard of a grazing breakaway can dip below
      zero and back inside one long step and the event is missed).

Accuracy: the largest pairwise difference of the transition times of (a),
(b), (c) from (ref). Throughput (d): Case II sweeps of 1 s simulated runs
with ``--jobs 1`` and ``--jobs 2``, in runs per minute.

    python benchmarks/sim_bench.py [--points 1200] [--skip-paper]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from groanmeter.model.forcing import CaseI
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem

DURATION_S = 2.6
FS_HZ = 48000.0


def case_i_system() -> ModelSystem:
    p = ModelParams()
    forcing = CaseI(p.slip_line_force_n, gamma=300, beta=50, length_s=2.0)
    return ModelSystem(p, forcing, duration_s=DURATION_S)


def event_driven_solve_ivp(system: ModelSystem, method: str, **options):
    """Event-located solve of the paper's model with scipy: (transition times, wall s).

    Each phase is linear, y' = A y + b Td + f Fn(t) (stick: eq. 14; slip: eq. 3
    with Tb = s rb mu_k Fn), so the right-hand side is two small mat-vecs.
    """
    p, n = system.params, system.n_dof
    jr, jb = system.inertia[ROTOR], system.inertia[CALIPER]
    ir, ib = n + ROTOR, n + CALIPER

    def phase(sticking, direction):
        L = np.diag(1.0 / system.inertia)
        if sticking:
            L[ROTOR] = L[CALIPER] = 0.0
            L[ROTOR, [ROTOR, CALIPER]] = L[CALIPER, [ROTOR, CALIPER]] = 1.0 / (jr + jb)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n], A[n:, n:] = -L @ system.K, -L @ system.C
        drive = np.zeros(2 * n)
        drive[n:] = L[:, 0] * p.Td
        friction = np.zeros(2 * n)
        if not sticking:
            friction[ir], friction[ib] = (
                -direction * p.rb * p.mu_k / jr,
                direction * p.rb * p.mu_k / jb,
            )
        return A, drive, friction

    # Tb_ST = (Jb F_r - Jr F_b)/(Jr + Jb), F = -K theta - C omega (+ Td on d only), eq. 16
    force_rows = -np.hstack([system.K, system.C])
    tb_row = (jb * force_rows[ROTOR] - jr * force_rows[CALIPER]) / (jr + jb)
    fn = system.forcing
    started = time.perf_counter()
    t, y = 0.0, system.initial_state()
    sticking, direction = True, 1.0
    times, samples = [], 0
    while t < system.duration_s:
        A, drive, friction = phase(sticking, direction)

        def rhs(ts, ys, A=A, drive=drive, friction=friction):
            return A @ ys + drive + friction * float(fn(ts))

        if sticking:

            def guard(ts, ys):
                return p.rb * p.mu_s * float(fn(ts)) - abs(tb_row @ ys)

            guard.direction = -1
        else:

            def guard(ts, ys):
                return ys[ir] - ys[ib]

            guard.direction = -direction
        guard.terminal = True
        grid = np.arange(np.ceil(t * FS_HZ), np.floor(system.duration_s * FS_HZ) + 1) / FS_HZ
        sol = solve_ivp(
            rhs, (t, system.duration_s), y, method=method, events=guard, t_eval=grid, **options
        )
        samples += sol.t.size
        if sol.status != 1:
            break
        t, y = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
        times.append(t)
        tb_st = tb_row @ y
        if sticking:
            sticking, direction = False, float(np.sign(tb_st))  # eq. 17
        elif abs(tb_st) <= p.rb * p.mu_s * float(fn(t)):  # eq. 9
            sticking = True
            y[ir] = y[ib] = (jr * y[ir] + jb * y[ib]) / (jr + jb)
        else:
            direction = float(np.sign(tb_st))
    return np.array(times), time.perf_counter() - started


def pairwise_error(times: np.ndarray, reference: np.ndarray) -> float:
    if len(times) != len(reference):
        return float("inf")
    return float(np.max(np.abs(times - reference)))


def sweep_rate(jobs: int, points: int) -> tuple[float, float]:
    """Case II runs (1 s simulated) per minute, and the wall time (s)."""
    from groanmeter.model.spec import ForcingSpec, ModelSpec
    from groanmeter.sim.sweep import run_sweep

    gammas = np.linspace(20.0, 700.0, points)
    spec = ModelSpec.load(forcing=ForcingSpec.create("case_II"), fs_hz=8000.0, duration_s=1.0)
    result = run_sweep(spec, {"gamma": gammas}, jobs=jobs)
    return 60.0 * points / result.wall_time_s, result.wall_time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1200, help="sweep points per job count")
    parser.add_argument("--skip-paper", action="store_true", help="skip the paper solver (c)")
    args = parser.parse_args()
    from groanmeter.sim.fast import simulate_fast
    from groanmeter.sim.paper import simulate_paper

    t0 = time.perf_counter()
    fast = simulate_fast(case_i_system(), fs_hz=FS_HZ)
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(3):
        t0 = time.perf_counter()
        fast = simulate_fast(case_i_system(), fs_hz=FS_HZ)
        warm.append(time.perf_counter() - t0)
    fast_s = min(warm)
    rk23_times, rk23_s = event_driven_solve_ivp(case_i_system(), "RK23", max_step=2.0**-15)
    ref_times, ref_s = event_driven_solve_ivp(
        case_i_system(), "DOP853", rtol=1e-12, atol=1e-15, max_step=2.0**-15
    )
    rows = [
        ("(a) fast, warm (best of 3)", fast_s, fast.transition_times()),
        ("(a) fast, first call", cold, fast.transition_times()),
        ("(b) solve_ivp RK23 + events", rk23_s, rk23_times),
    ]
    if not args.skip_paper:
        paper = simulate_paper(case_i_system(), fs_hz=FS_HZ)
        rows.append(("(c) paper solver RK23", paper.wall_time_s, paper.transition_times()))
    rows.append(("(ref) solve_ivp DOP853 1e-12", ref_s, ref_times))

    print(f"Case I sample, {DURATION_S} s simulated, {FS_HZ:g} Hz output")
    print(f"{'run':32s} {'wall s':>9s} {'(b)/run':>9s} {'n tr':>5s} {'max |dt - ref| s':>17s}")
    for name, wall, times in rows:
        err = pairwise_error(times, ref_times)
        print(f"{name:32s} {wall:9.4f} {rk23_s / wall:9.1f} {len(times):5d} {err:17.3e}")

    print(f"\nCase II sweep, gamma 20-700 N, {args.points} runs of 1 s simulated")
    base = None
    for jobs in (1, 2):
        rate, wall = sweep_rate(jobs, args.points)
        base = base or rate
        print(f"--jobs {jobs}: {rate:8.0f} runs/min ({wall:.2f} s), {rate / base:.2f}x jobs 1")


if __name__ == "__main__":
    main()
