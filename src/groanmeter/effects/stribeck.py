"""Velocity-weakening (Stribeck) friction: mu falls from mu_s to mu_k as the slip speeds up.

The paper's friction law (eq. 6) jumps from mu_s at breakaway to a constant
mu_k the instant slipping starts. Real pad/rotor pairs weaken gradually: the
sliding coefficient decays with slip speed |v| = |r' - b'| over a
characteristic speed vs,

    mu(|v|) = mu_k + (mu_s - mu_k) exp(-(|v| / vs)^delta),

so at |v| = 0 it equals mu_s (continuous with the static limit) and for
|v| >> vs it is the paper's mu_k. The negative slope d mu/d|v| near v = 0
feeds energy into the slip. Since mu is continuous at breakaway, the
caliper acceleration has no jump there (the paper's law gives one of
rb^2 (mu_s - mu_k) Fn / (Jb g), about 1.5 g), only a kink: the breakaway
share of the transition jumps (``compare.cycle.Cycle.breakaway_share``)
falls from its large value with the paper's law to a small one. The paper's
law is the limit vs -> 0 (the drop is instantaneous); a large vs keeps mu
near mu_s through the whole slip. The lower bound vs = 1e-6 rad/s is that
limit for diagnose's nested baseline: a larger floor still moves a model near
the slip line onto another orbit (docs/design/diagnose.md).
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam


class Stribeck(Effect):
    """mu(|v|) = mu_k + (mu_s - mu_k) exp(-(|v|/vs)^delta) while slipping (eq. 6 generalized).

    Parameters
    ----------
    vs : float
        Stribeck slip speed, rad/s of r' - b' (rb vs is the rubbing speed in m/s).
    delta : float
        Shape exponent (1 exponential, 2 Gaussian decay), dimensionless.
    """

    name = "stribeck"
    parameters = {
        "vs": EffectParam(0.05, 1e-6, 10.0, "rad/s", "Stribeck slip speed"),
        "delta": EffectParam(1.0, 0.25, 4.0, "-", "shape exponent of the decay"),
    }
    signature = (
        "velocity-weakening friction with mu(0) = mu_s: no caliper-acceleration jump at "
        "breakaway (the friction falls over the Stribeck speed instead of at once), so the "
        "breakaway's share of the two transition jumps drops from about 0.6 to below 0.1 "
        "while the re-stick jump stays; the slip onset is a kink, not a step"
    )
    kernel = "stribeck"

    def friction_coefficient(self, slip_speed, mu_k, mu_s):
        return mu_k + (mu_s - mu_k) * np.exp(-((np.abs(slip_speed) / self.vs) ** self.delta))

    def kernel_params(self, system) -> np.ndarray:
        p = system.params
        return np.array([p.rb, p.mu_s - p.mu_k, self.vs, self.delta])
