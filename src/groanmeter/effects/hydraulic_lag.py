"""A first-order lag between the commanded and the actual brake normal force.

The paper names "hydraulic system dynamics" among the conditions that shape
the stick-slip orbit (section 1) but drives its model with the normal force
Fn(t) directly (eqs. 11-12). Between the driver's pedal and the pads sit the
master cylinder, hoses, caliper seals and pad compliance; their dominant
behaviour is a first-order lag of time constant tau_h:

    dFn/dt = (Fcmd(t) - Fn) / tau_h,     Fn(t0) = Fcmd(t0),

where Fcmd is the forcing (Case I/II, constant or tabulated) and Fn is what
the friction law (eq. 6) and the breakaway threshold (eq. 7) see. This effect
acts on the ``normal_force`` plug-in point: ModelSystem tabulates Fcmd on its
uniform EFFECT_GRID_S grid and interpolates the returned Fn linearly, so the
lag is integrated *exactly* for an input that is linear between grid points
(first-order-hold discretization, no integration error).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from groanmeter.effects.base import Effect, EffectParam
from groanmeter.errors import ModelError


def first_order_lag(time_s: np.ndarray, command: np.ndarray, tau_s: float) -> np.ndarray:
    """Exact response of dy/dt = (u - y)/tau to u linear between uniform samples.

    With h the grid step, a = exp(-h/tau) and c = tau (1 - a)/h, the solution
    over one step of u(t) = u_k + (u_{k+1} - u_k)(t - t_k)/h is

        y_{k+1} = a y_k + (1 - c) u_{k+1} + (c - a) u_k,   y_0 = u_0,

    a first-order recursive filter (run with scipy.signal.lfilter).

    Parameters
    ----------
    time_s : (N,) array, s
        Uniform, increasing time grid.
    command : (N,) array
        Input u on that grid (any unit; the output has the same unit).
    tau_s : float
        Time constant, s (> 0).

    Returns
    -------
    (N,) array, the lagged signal y.
    """
    time_s = np.asarray(time_s, dtype=float)
    command = np.asarray(command, dtype=float)
    if time_s.size < 2:
        return command.copy()
    step = np.diff(time_s)
    h = float(step.mean())
    if not (h > 0 and np.allclose(step, h, rtol=1e-6, atol=0.0)):
        raise ModelError("first-order lag needs a uniform, increasing time grid")
    x = h / tau_s
    a = float(np.exp(-x))
    one_minus_a = float(-np.expm1(-x))
    c = one_minus_a / x
    b = np.array([1.0 - c, c - a])
    den = np.array([1.0, -a])
    # transposed direct-form state for y_{-1} = u_{-1} = u_0 (at rest): z = b1 u0 - a1 u0
    zi = np.array([c * command[0]])
    y, _ = lfilter(b, den, command, zi=zi)
    return y


class HydraulicLag(Effect):
    """First-order lag of the brake normal force, time constant ``tau_h`` (s).

    Parameters
    ----------
    tau_h : float
        Lag time constant of the brake hydraulics and pad compliance, s:
        the force reaches 63 % of a commanded step after tau_h.
    """

    name = "hydraulic_lag"
    parameters = {
        "tau_h": EffectParam(0.05, 0.005, 0.2, "s", "time constant of the normal-force lag"),
    }
    signature = (
        "delays the normal force by about tau_h: groan onset and groan end both come later "
        "relative to the commanded force, and a fast release is smoothed. Only identifiable "
        "with a measured normal-force or brake-pressure channel (onset AND end delayed "
        "relative to it, where a change of mu_s would move onset and end in opposite "
        "directions); from acceleration alone the driver's unknown pedal timing hides it"
    )
    identifiable_from_acceleration = False

    def normal_force(self, time_s: np.ndarray, force_n: np.ndarray) -> np.ndarray:
        """Actual normal force (N): ``force_n`` (the command) lagged by tau_h, exactly.

        Starts at the command's first value (the brake is at rest at t = 0).
        """
        return first_order_lag(time_s, force_n, self.tau_h)
