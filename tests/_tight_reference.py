"""A tight-tolerance event-located reference: scipy DOP853 (rtol 1e-12) with stick/slip events.

Integrates the ModelSystem phase by phase with its own Python hooks
(``acceleration``, ``sticking_torque``, ``breakaway_torque``), switching at
terminal events exactly as eqs. 7, 9 and 17 say. Slow; for tests only.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from groanmeter.model.system import CALIPER, ROTOR


def reference_transitions(
    system, t_end_s, *, method="DOP853", rtol=1e-12, atol=1e-14, max_step=np.inf
):
    """[(time_s, kind, direction)] of every transition up to ``t_end_s``."""
    n = system.n_dof
    x = system.initial_state()
    t, sticking, direction = 0.0, True, 1.0
    out = []

    def rhs(tt, xx):
        acc = system.acceleration(tt, xx[:n], xx[n:], sticking, direction)
        return np.concatenate([xx[n:], acc])

    def breakaway(sign):
        def ev(tt, xx):
            return sign * system.sticking_torque(tt, xx[:n], xx[n:]) - float(
                system.breakaway_torque(tt)
            )

        ev.terminal, ev.direction = True, 1
        return ev

    def zero_slip(tt, xx):
        return direction * (xx[n + ROTOR] - xx[n + CALIPER])

    zero_slip.terminal, zero_slip.direction = True, -1
    while t < t_end_s:
        events = [breakaway(1.0), breakaway(-1.0)] if sticking else [zero_slip]
        sol = solve_ivp(
            rhs,
            (t, t_end_s),
            x,
            method=method,
            rtol=rtol,
            atol=atol,
            events=events,
            max_step=max_step,
        )
        if sol.status != 1:
            break
        hit = [e for e in sol.t_events if e.size]
        t = float(hit[0][0])
        x = sol.y[:, -1].copy()
        if sticking:
            tb = system.sticking_torque(t, x[:n], x[n:])
            sticking, direction = False, float(np.sign(tb))
            out.append((t, "slip", int(direction)))
        else:
            tb = system.sticking_torque(t, x[:n], x[n:])
            if abs(tb) <= float(system.breakaway_torque(t)):
                out.append((t, "stick", int(direction)))
                sticking = True
                jr, jb = system.inertia[ROTOR], system.inertia[CALIPER]
                common = (jr * x[n + ROTOR] + jb * x[n + CALIPER]) / (jr + jb)
                x[n + ROTOR] = x[n + CALIPER] = common
            else:
                direction = float(np.sign(tb))
                out.append((t, "slip", int(direction)))
    return out
