"""A user effect with its own compiled kernel: logarithmic rate-dependent friction.

Load it like any effect file (``--effect-file examples/compiled_effect.py``).
An effect whose hooks depend on the state (here ``friction_coefficient``) is
evaluated at every step of the fast solver; through its Python hooks alone the
whole step loop runs uncompiled, about 15x slower than a built-in. The
``kernel`` below is the compiled twin of the hook (the protocol is in
``groanmeter.sim.user_kernels``): with it the effect runs as fast as a built-in
once its march is compiled (a few seconds, once per process).

Physics. Rate-and-state friction (Dieterich, Ruina) gives a steady-state sliding
friction that changes with the logarithm of the sliding speed,
mu_ss = mu_0 + (a - b) ln(V / V_0): rate-strengthening for a - b > 0 (most
pad materials when warm), rate-weakening for a - b < 0 (a source of stick-slip).
Regularized so that it starts from the paper's mu_k at the onset of the slip,

    mu(|v|) = mu_k + (a - b) ln(1 + |v| / v0),

kept within [0.05 mu_k, mu_s] (the model needs mu <= mu_s, eq. 7). It replaces
the paper's constant mu_k in Tb = rb mu Fn sign(v) (eq. 6) through the
``friction_coefficient`` plug-in point; the breakaway threshold rb mu_s Fn is
left as it is. Unlike the library's Stribeck law it does not start from mu_s
(the breakaway jump stays), and unlike the viscous pad it grows with ln |v|,
not |v|.
"""

from __future__ import annotations

import numba
import numpy as np

from groanmeter.effects.base import Effect, EffectParam
from groanmeter.sim.user_kernels import KERNEL_SIGNATURE


def rate_law(speed, mu_k, mu_s, a_minus_b, v0):
    """mu(|v|) of the module docstring (-) at slip speed ``speed`` (rad/s)."""
    mu = mu_k + a_minus_b * np.log(1.0 + speed / v0)
    return min(max(mu, 0.05 * mu_k), mu_s)


#: The law compiled for the kernel (the same Python function, so the same arithmetic).
compiled_rate_law = numba.njit(cache=True)(rate_law)


@numba.njit(KERNEL_SIGNATURE, cache=True)
def rate_friction_forces(t, x, fn, direction, sticking, n, p, out):
    """Kernel of :class:`RateFriction`: p = [rb, mu_k, mu_s, a_minus_b, v0].

    Adds the signed change of the slipping friction torque from rb mu_k Fn to
    out[0] (N m), nothing while sticking: what the Python hook gives.
    """
    if not sticking:
        speed = abs(x[n + 1] - x[n + 2])  # |v| = |r' - b'|, coordinates d, r, b, t
        mu = compiled_rate_law(speed, p[1], p[2], p[3], p[4])
        out[0] += direction * (p[0] * (mu - p[1]) * fn)


class RateFriction(Effect):
    """Sliding friction mu_k + (a - b) ln(1 + |v|/v0) (eq. 6 generalized).

    Parameters
    ----------
    a_minus_b : float
        Rate sensitivity a - b of the friction coefficient (-): > 0 strengthening.
    v0 : float
        Reference slip speed of the logarithm, rad/s of r' - b'.
    """

    name = "rate_friction"
    parameters = {
        "a_minus_b": EffectParam(0.02, -0.1, 0.1, "-", "rate sensitivity of mu"),
        "v0": EffectParam(0.01, 1e-4, 1.0, "rad/s", "reference slip speed"),
    }
    signature = (
        "friction that grows (a - b > 0) or falls (< 0) with the logarithm of the slip "
        "speed: stronger (or weaker) damping of the slip than the paper's constant mu_k, "
        "with the breakaway jump kept; the slip fraction and the slip's waveform change"
    )
    # the compiled twin of friction_coefficient (groanmeter.sim.user_kernels)
    kernel = rate_friction_forces

    def kernel_params(self, system) -> np.ndarray:
        """The kernel's parameter row [rb, mu_k, mu_s, a_minus_b, v0]."""
        p = system.params
        return np.array([p.rb, p.mu_k, p.mu_s, self.a_minus_b, self.v0])

    def friction_coefficient(self, slip_speed, mu_k, mu_s):
        """mu(|v|) (-) at slip speed |v| (rad/s); the reference the kernel is checked against."""
        speeds = np.atleast_1d(np.abs(np.asarray(slip_speed, dtype=float)))
        mu = np.array([rate_law(s, mu_k, mu_s, self.a_minus_b, self.v0) for s in speeds])
        return mu.reshape(np.shape(slip_speed))
