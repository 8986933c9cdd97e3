"""Driveline backlash: the drive spring kd transmits torque only outside a clearance.

Gear lash and spline clearance between the powertrain (coordinate d) and
the wheel hub/rotor (r) form a dead zone: over a total angular width
``gap_rad`` of the wind-up d - r no torque is transmitted, outside it the
spring kd acts on the excess (paper Fig. 1 has kd linear):

    T_kd = kd * dz(d - r),  dz(x) = sign(x) max(|x| - gap/2, 0).

As a correction to the linear spring this is the nonlinear generalized
force kd (x - dz(x)) on d and its negative on r (``nonlinear_force``). The
static wind-up under Td grows by gap/2; each slip that unloads the driveline
can open the clearance, and the impact when it closes again shows as a
low-frequency (drive-mode) disturbance between stick-slip impulses.
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam

DRIVE, ROTOR = 0, 1


class Backlash(Effect):
    """Dead zone of total width ``gap_rad`` (rad) in the kd spring between d and r.

    Parameters
    ----------
    gap_rad : float
        Total clearance, rad of d - r (at the ring gear reduced to the wheel).
    """

    name = "backlash"
    parameters = {
        "gap_rad": EffectParam(0.005, 0.0, 0.1, "rad", "total driveline clearance"),
    }
    signature = (
        "driveline clearance: low-frequency (drive-mode) content and irregular spacing "
        "of stick-slip impulses when the slip unloads the driveline; larger static wind-up. "
        "Not identifiable from caliper/strut acceleration under creep torque: the idle drive "
        "torque (~77 N m) keeps the driveline wound up far beyond plausible clearances "
        "(0.002-0.02 rad), the clearance never opens during stick-slip and the recording "
        "equals one without backlash"
    )
    identifiable_from_acceleration = False
    identifiable_with = (
        "a manoeuvre that unloads the driveline (drive torque near zero or reversing, e.g. "
        "neutral or a tip-in/tip-out) or a channel across the clearance (wheel and "
        "transmission output speed, or drive-shaft torque)"
    )
    kernel = "backlash"

    def nonlinear_force(self, theta, omega, params):
        wind = theta[DRIVE] - theta[ROTOR]
        half = 0.5 * self.gap_rad
        contact = np.sign(wind) * max(abs(wind) - half, 0.0)
        force = np.zeros(len(theta))
        force[DRIVE] = params.kd * (wind - contact)
        force[ROTOR] = -force[DRIVE]
        return force

    def kernel_params(self, system) -> np.ndarray:
        return np.array([system.params.kd, 0.5 * self.gap_rad, DRIVE, ROTOR])
