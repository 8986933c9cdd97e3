"""Engine firing ripple on the creep drive torque.

The paper drives its model with a constant creep torque Td = 0.5 ntr nfd Te
= 76.8 N m (section 4, eqs. 1-2), while its measurements show the engine
idle dominating below 50 Hz (section 3). A 4-stroke engine fires
n_cyl / 2 times per crankshaft revolution, so its torque carries a line at
f = n_cyl rpm / 120 Hz: 24 Hz for a 4-cylinder engine idling at 720 rpm (the
default here; a 6-cylinder at 720 rpm gives 36 Hz). Through the torque
converter this arrives at the ring gear as a fractional ripple on Td. This
effect acts on the ``drive_torque`` plug-in point:

    Td(t) = Td (1 + a sin(2 pi f t + phi)).

The drive inertia Jd on the driveline stiffness kd forms the 4.6 Hz sticking
mode (Table 3) that low-passes the ripple before it reaches the brake, which
is why it barely shows in the caliper acceleration (docs/model.md section 4.4).
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam


class TorqueRipple(Effect):
    """Sinusoidal firing ripple of relative amplitude ``a`` at ``f_hz`` on the drive torque.

    Parameters
    ----------
    a : float
        Ripple amplitude as a fraction of the mean drive torque Td (-).
    f_hz : float
        Firing frequency, Hz (n_cyl * rpm / 120 for a 4-stroke engine).
    phase_rad : float
        Phase phi of the ripple at t = 0, rad.
    """

    name = "torque_ripple"
    parameters = {
        "a": EffectParam(0.35, 0.0, 1.0, "-", "ripple amplitude as a fraction of Td"),
        "f_hz": EffectParam(24.0, 1.0, 200.0, "Hz", "firing frequency, n_cyl rpm / 120"),
        "phase_rad": EffectParam(0.0, -np.pi, np.pi, "rad", "ripple phase at t = 0"),
    }
    signature = (
        "a line at the firing frequency f_hz on the drive side (rotor, wheel speed, drive "
        "torque), but only a few tenths of a percent of the stick-slip peak in the caliper "
        "acceleration, where engine idle vibration sits anyway; a slightly wider spread of "
        "the stick-slip period; a ripple close to the stick-slip frequency can entrain it, "
        "and the ripple can decide which of coexisting orbits is reached. Not identifiable "
        "from caliper/strut acceleration alone (a drive-torque or engine-speed channel may)"
    )
    identifiable_from_acceleration = False

    def drive_torque(self, time_s: np.ndarray, torque_nm: np.ndarray) -> np.ndarray:
        """Td(t) (N m) = nominal torque * (1 + a sin(2 pi f t + phi))."""
        time_s = np.asarray(time_s, dtype=float)
        ripple = self.a * np.sin(2 * np.pi * self.f_hz * time_s + self.phase_rad)
        return np.asarray(torque_nm, dtype=float) * (1.0 + ripple)
