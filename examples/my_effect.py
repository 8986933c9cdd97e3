"""A user-written physical effect: pad-temperature dependent kinetic friction.

This file is a template for writing your own effect. It is not part of the
``groanmeter`` package; load it with

    groanmeter simulate --effect-file examples/my_effect.py \\
        --effect pad_temperature:temperature_c=150,fade_per_100c=0.08 ...

or, from Python, ``groanmeter.effects.registry.load_effect_file(path)``, or
ship it in your own package and declare an entry point in its pyproject.toml:

    [project.entry-points."groanmeter.effects"]
    pad_temperature = "my_package.my_effect:PadTemperature"

Physics. Organic and low-steel pad compounds lose friction as they heat
("fade"); over the range met in creep groan (a brake that is warm after a
drive, or cold in the morning) a linear law is a fair first model:

    mu_k(T) = mu_k (1 - fade (T - T_ref) / 100 K),   T_ref = 20 C,

capped at the static coefficient mu_s (the model needs mu_k <= mu_s, eq. 7)
and floored at 5 % of mu_k. The pad temperature is taken as constant over one
creep event (seconds), so it is a parameter, not a state. The effect acts on
the ``friction_coefficient`` plug-in point: it replaces the paper's constant
mu_k in the slipping friction torque Tb = rb mu Fn sign(v) (eq. 6). The
static coefficient and with it the breakaway threshold (eq. 7) are left as
they are, so a hot pad widens the mu_s - mu_k gap and strengthens the
stick-slip.
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam

#: Reference pad temperature (C) at which mu_k is the model's mu_k.
REFERENCE_TEMPERATURE_C = 20.0


class PadTemperature(Effect):
    """Kinetic friction that fades linearly with pad temperature.

    Parameters
    ----------
    temperature_c : float
        Pad temperature during the event, degrees C.
    fade_per_100c : float
        Fractional loss of mu_k per 100 K above 20 C (a gain below it), -.
    """

    # The name users type after --effect (case-insensitive).
    name = "pad_temperature"
    # Every parameter: default, lower and upper bound, unit, meaning.
    parameters = {
        "temperature_c": EffectParam(150.0, -40.0, 500.0, "C", "pad temperature"),
        "fade_per_100c": EffectParam(0.08, 0.0, 0.5, "-", "fractional mu_k loss per 100 K"),
    }
    # What the effect changes in a recording, in words (read by diagnose and users).
    signature = (
        "a lower kinetic friction level: larger stick-slip amplitude and a different "
        "stick/slip time split; in acceleration data alone it looks like a change of mu_k "
        "(not separable from calibrating mu_k unless the pad temperature is measured)"
    )
    # A constant mu_k change is absorbed by calibrating mu_k: say so honestly.
    identifiable_from_acceleration = False

    def kinetic_factor(self) -> float:
        """mu_k(T) / mu_k (-), before the cap at mu_s."""
        drop = self.fade_per_100c * (self.temperature_c - REFERENCE_TEMPERATURE_C) / 100.0
        return max(1.0 - drop, 0.05)

    def friction_coefficient(self, slip_speed, mu_k, mu_s):
        """Sliding friction coefficient (-) at slip speed |v| (rad/s): mu_k(T), <= mu_s."""
        mu = min(mu_k * self.kinetic_factor(), mu_s)
        return np.full(np.shape(slip_speed), mu)
