"""Velocity-strengthening pad friction: an extra torque growing with the slip speed.

Pad materials with a positive friction-velocity slope (or a viscous film at
the interface) add, while slipping, a torque that opposes the slip and grows
with its speed |v| = |r' - b'|:

    Tb = sign(v) [rb mu_k Fn + (c_v + rb s_mu Fn) |v|],

with a viscous coefficient c_v (N m s/rad) and/or a friction-coefficient
slope s_mu = d mu / d|v| (s/rad). It acts as a damper between rotor and
caliper during the slip only, dissipating energy in every cycle; positive
slopes are the classic cure of stick-slip.

What it does to the paper's Case I orbit (36.8 Hz, measured with the fast
solver): c_v = 10 N m s/rad lowers the stick-slip frequency to 26.8 Hz and
s_mu = 0.05 s/rad to 31.6 Hz (the damped slip takes longer to return to
v = 0 and the orbit settles on a longer cycle); a weak c_v <= 2 N m s/rad
shortens the slip and raises it slightly (36.9 Hz at 2).
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam


class PadViscous(Effect):
    """Extra slipping friction torque (c_v + rb s_mu Fn) |v| (N m), eq. 6 plus a viscous term.

    Parameters
    ----------
    c_v : float
        Viscous coefficient, N m s/rad of slip velocity.
    slope : float
        Friction-coefficient slope d mu/d|v|, s/rad (torque rb slope Fn |v|).
    """

    name = "pad_viscous"
    parameters = {
        "c_v": EffectParam(10.0, 0.0, 200.0, "N m s/rad", "viscous friction coefficient"),
        "slope": EffectParam(0.0, 0.0, 1.0, "s/rad", "friction-coefficient slope d mu/d|v|"),
    }
    signature = (
        "velocity-strengthening friction: extra damping during slip, shorter and weaker "
        "slips, lower caliper spike amplitude; stick-slip dies out when strong"
    )
    kernel = "pad_viscous"

    def friction_torque(self, slip_speed, normal_force, rb):
        return (self.c_v + rb * self.slope * normal_force) * np.abs(slip_speed)

    def kernel_params(self, system) -> np.ndarray:
        return np.array([self.c_v, system.params.rb * self.slope])
