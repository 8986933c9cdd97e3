"""The driver's pedal: commanded brake normal force Fcmd(t) over a whole recording, N.

The brake is fully applied (1.5-2.5 x the slip line Fn_hat = Td / (rb mu_s)) at the
start, between releases and at the end. Each release eases the pedal from the
applied level towards the slip line, groans through one of three shapes, and is
re-applied to the next applied level:

- :class:`CaseIRelease`: the paper's Case I (eqs. 11-12, eps = 0.99) from its
  start Fn_hat + gamma eps, then a blend to the applied level;
- :class:`FallRelease`: Case II-like, a tanh fall from just above the slip line to
  ``depth`` below it over ``fall_s`` (the reconstructed Case II's
  F0 - (F0 - F_low) tanh(k t / fall_s), k = atanh(0.995)), a hold, a re-application;
- :class:`NoisyRelease`: a driver holding the pedal unsteadily: the depth below the
  slip line is a smoothed (cubic-spline) reflected random walk.

Every force is a function of time only (the pedal does not see the brake). Each
release evaluates fast for a scalar t (the integrator calls it at every stage)
and vectorized for arrays.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline

#: k of a tanh that covers 99.5 % of its swing within the stated duration.
TANH_995 = math.atanh(0.995)


def blend(u):
    """Raised-cosine step: 0 for u <= 0, 1 for u >= 1, (1 - cos(pi u)) / 2 between."""
    if isinstance(u, float):
        if u <= 0.0:
            return 0.0
        if u >= 1.0:
            return 1.0
        return 0.5 * (1.0 - math.cos(math.pi * u))
    u = np.clip(u, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * u))


def case_i_force(slip_line_n: float, gamma_n: float, beta_per_s: float, length_s: float, eps=0.99):
    """The paper's Case I normal force Fn(t) (eqs. 11-12), N, as a function of t >= 0 (s).

    tau = atanh(eps)/beta, alpha = L - 2 tau + atanh(0.5)/beta (L: time between the
    slip-line crossings):
    Fn1 = Fn_hat - gamma tanh(beta (t - tau))                    0 <= t < 2 tau,
    Fn2 = Fn_hat - gamma eps                                      2 tau <= t < 2 tau + alpha,
    Fn3 = Fn_hat + gamma - 2 gamma tanh(beta (3 tau + alpha - t))  t >= 2 tau + alpha.
    """
    fh, g, b = float(slip_line_n), float(gamma_n), float(beta_per_s)
    tau = math.atanh(eps) / b
    alpha = length_s - 2 * tau + math.atanh(0.5) / b
    if alpha < 0:
        raise ValueError(f"Case I length {length_s} s is too short for beta {beta_per_s} 1/s")
    hold = fh - g * eps

    def force(t_s):
        if isinstance(t_s, float):
            if t_s < 2 * tau:
                return fh - g * math.tanh(b * (t_s - tau))
            if t_s < 2 * tau + alpha:
                return hold
            return fh + g - 2 * g * math.tanh(b * (3 * tau + alpha - t_s))
        t = np.asarray(t_s, dtype=float)
        fn1 = fh - g * np.tanh(b * (t - tau))
        fn3 = fh + g - 2 * g * np.tanh(b * (3 * tau + alpha - t))
        return np.where(t < 2 * tau, fn1, np.where(t < 2 * tau + alpha, hold, fn3))

    return force


class Release:
    """One release between two applied levels; subclasses define :meth:`_shape`.

    Fcmd(t) = applied_before + (shape(t) - applied_before) blend((t - start_s) / ease_s)
    until the re-application at ``rise_at_s``, then
    shape(t) + (applied_after - shape(t)) blend((t - rise_at_s) / rise_s).

    Attributes
    ----------
    start_s, end_s : float
        The command leaves ``applied_before`` at start_s and is at ``applied_after``
        from end_s on, s.
    """

    kind = "release"

    def __init__(
        self,
        *,
        start_s: float,
        applied_before_n: float,
        applied_after_n: float,
        ease_s: float,
        rise_at_s: float,
        rise_s: float,
    ):
        self.start_s = float(start_s)
        self.applied_before_n = float(applied_before_n)
        self.applied_after_n = float(applied_after_n)
        self.ease_s = float(ease_s)
        self.rise_at_s = float(rise_at_s)
        self.rise_s = float(rise_s)
        self.end_s = self.rise_at_s + self.rise_s
        if not (self.ease_s > 0 and self.rise_s > 0 and self.rise_at_s > self.start_s):
            raise ValueError(f"bad release timing {self.describe()}")

    def _shape(self, t_s):
        raise NotImplementedError

    def __call__(self, t_s):
        shape = self._shape(t_s)
        eased = shape + (self.applied_before_n - shape) * (
            1.0 - blend((t_s - self.start_s) / self.ease_s)
        )
        return eased + (self.applied_after_n - eased) * blend((t_s - self.rise_at_s) / self.rise_s)

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "applied_before_n": self.applied_before_n,
            "applied_after_n": self.applied_after_n,
            "ease_s": self.ease_s,
            "rise_at_s": self.rise_at_s,
            "rise_s": self.rise_s,
        }


class CaseIRelease(Release):
    """The paper's Case I (eqs. 11-12) starting at ``case_start_s`` after the ease.

    With tau = atanh(eps)/beta and alpha = L - 2 tau + atanh(0.5)/beta (L the time
    between slip-line crossings), local time u = t - case_start_s:
    Fn1 = Fn_hat - gamma tanh(beta (u - tau)) for u < 2 tau,
    Fn2 = Fn_hat - gamma eps for u < 2 tau + alpha,
    Fn3 = Fn_hat + gamma - 2 gamma tanh(beta (3 tau + alpha - u)) after. The blend to
    the applied level starts at u = 4 tau + alpha, where Fn3 is Fn_hat + gamma (1 + 2 eps).
    """

    kind = "case_I"

    def __init__(
        self,
        *,
        slip_line_n: float,
        gamma_n: float,
        beta_per_s: float,
        length_s: float,
        eps: float = 0.99,
        start_s: float,
        applied_before_n: float,
        applied_after_n: float,
        ease_s: float,
        rise_s: float,
    ):
        self.slip_line_n, self.gamma_n, self.beta_per_s = slip_line_n, gamma_n, beta_per_s
        self.length_s, self.eps = length_s, eps
        self.tau_s = math.atanh(eps) / beta_per_s
        self.alpha_s = length_s - 2 * self.tau_s + math.atanh(0.5) / beta_per_s
        self.case_start_s = start_s + ease_s
        self._case = case_i_force(slip_line_n, gamma_n, beta_per_s, length_s, eps)
        super().__init__(
            start_s=start_s,
            applied_before_n=applied_before_n,
            applied_after_n=applied_after_n,
            ease_s=ease_s,
            rise_at_s=self.case_start_s + 4 * self.tau_s + self.alpha_s,
            rise_s=rise_s,
        )

    def _shape(self, t_s):
        return self._case(t_s - self.case_start_s)

    def describe(self) -> dict:
        return {
            **super().describe(),
            "slip_line_n": self.slip_line_n,
            "gamma_n": self.gamma_n,
            "beta_per_s": self.beta_per_s,
            "length_s": self.length_s,
            "eps": self.eps,
            "tau_s": self.tau_s,
            "alpha_s": self.alpha_s,
            "case_start_s": self.case_start_s,
        }


class FallRelease(Release):
    """Case II-like: F0 - (F0 - F_low) tanh(k (t - fall_at_s) / fall_s), then re-applied.

    F0 = Fn_hat + ``above_n`` (where the ease ends), F_low = Fn_hat - ``depth_n``;
    k = atanh(0.995), so the fall covers 99.5 % within ``fall_s``; held until
    fall_at_s + hold_s.
    """

    kind = "fall"

    def __init__(
        self,
        *,
        slip_line_n: float,
        above_n: float,
        depth_n: float,
        fall_s: float,
        hold_s: float,
        start_s: float,
        applied_before_n: float,
        applied_after_n: float,
        ease_s: float,
        rise_s: float,
    ):
        self.slip_line_n, self.above_n, self.depth_n = slip_line_n, above_n, depth_n
        self.fall_s, self.hold_s = fall_s, hold_s
        self.fall_at_s = start_s + ease_s
        self.f0_n = slip_line_n + above_n
        self.low_n = slip_line_n - depth_n
        super().__init__(
            start_s=start_s,
            applied_before_n=applied_before_n,
            applied_after_n=applied_after_n,
            ease_s=ease_s,
            rise_at_s=self.fall_at_s + hold_s,
            rise_s=rise_s,
        )

    def _shape(self, t_s):
        k = TANH_995 / self.fall_s
        if isinstance(t_s, float):
            u = max(t_s - self.fall_at_s, 0.0)
            return self.f0_n - (self.f0_n - self.low_n) * math.tanh(k * u)
        u = np.maximum(np.asarray(t_s, dtype=float) - self.fall_at_s, 0.0)
        return self.f0_n - (self.f0_n - self.low_n) * np.tanh(k * u)

    def describe(self) -> dict:
        return {
            **super().describe(),
            "slip_line_n": self.slip_line_n,
            "above_n": self.above_n,
            "depth_n": self.depth_n,
            "fall_s": self.fall_s,
            "hold_s": self.hold_s,
            "fall_at_s": self.fall_at_s,
        }


class NoisyRelease(Release):
    """A driver's unsteady hold: the depth below the slip line is a smoothed random walk.

    depth(t) = knots of a reflected random walk (``knots_n`` at ``knot_step_s``,
    starting at -``above_n``, i.e. above the slip line) joined by a natural cubic
    spline; Fcmd = Fn_hat - depth(t) from the end of the ease to the re-application.
    """

    kind = "noisy"

    def __init__(
        self,
        *,
        slip_line_n: float,
        above_n: float,
        knots_n: Sequence[float],
        knot_step_s: float,
        start_s: float,
        applied_before_n: float,
        applied_after_n: float,
        ease_s: float,
        rise_s: float,
    ):
        self.slip_line_n, self.above_n = slip_line_n, above_n
        self.knots_n = [float(k) for k in knots_n]
        self.knot_step_s = float(knot_step_s)
        self.walk_at_s = start_s + ease_s
        times = self.walk_at_s + self.knot_step_s * np.arange(len(self.knots_n))
        self._spline = CubicSpline(times, slip_line_n - np.asarray(self.knots_n), bc_type="natural")
        self._breaks = list(self._spline.x)
        self._coef = self._spline.c.T.tolist()
        super().__init__(
            start_s=start_s,
            applied_before_n=applied_before_n,
            applied_after_n=applied_after_n,
            ease_s=ease_s,
            rise_at_s=float(times[-1]) - rise_s,
            rise_s=rise_s,
        )

    def _shape(self, t_s):
        if isinstance(t_s, float):
            x = min(max(t_s, self._breaks[0]), self._breaks[-1])
            i = min(bisect.bisect_right(self._breaks, x) - 1, len(self._coef) - 1)
            c3, c2, c1, c0 = self._coef[i]
            dx = x - self._breaks[i]
            return ((c3 * dx + c2) * dx + c1) * dx + c0
        t = np.clip(np.asarray(t_s, dtype=float), self._breaks[0], self._breaks[-1])
        return self._spline(t)

    def describe(self) -> dict:
        return {
            **super().describe(),
            "slip_line_n": self.slip_line_n,
            "above_n": self.above_n,
            "knot_step_s": self.knot_step_s,
            "walk_at_s": self.walk_at_s,
            "depth_knots_n": self.knots_n,
        }


class Pedal:
    """Fcmd(t) over the record: applied levels between the releases, N.

    Parameters
    ----------
    first_applied_n : float
        The applied level before the first release, N.
    """

    def __init__(self, first_applied_n: float):
        self.first_applied_n = float(first_applied_n)
        self.releases: list[Release] = []
        self._starts: list[float] = []

    def set_release(self, index: int, release: Release) -> None:
        """Put ``release`` at position ``index`` (replacing one there: a redraw)."""
        if index < len(self.releases):
            self.releases[index] = release
            del self.releases[index + 1 :]
        elif index == len(self.releases):
            self.releases.append(release)
        else:
            raise IndexError(f"release {index} before release {len(self.releases)}")
        self._starts = [r.start_s for r in self.releases]
        if self._starts != sorted(self._starts) or any(
            a.end_s > b.start_s for a, b in zip(self.releases, self.releases[1:], strict=False)
        ):
            raise ValueError("releases overlap")

    def applied_before(self, index: int) -> float:
        return self.first_applied_n if index == 0 else self.releases[index - 1].applied_after_n

    def __call__(self, t_s):
        if isinstance(t_s, float):
            k = bisect.bisect_right(self._starts, t_s) - 1
            if k < 0:
                return self.first_applied_n
            release = self.releases[k]
            return release(t_s) if t_s < release.end_s else release.applied_after_n
        t = np.asarray(t_s, dtype=float)
        if t.ndim == 1 and t.size and self.releases:
            # the common case (guard samples within one step): one release or none
            first = bisect.bisect_right(self._starts, t[0]) - 1
            if first == bisect.bisect_right(self._starts, t[-1]) - 1 and t[0] <= t[-1]:
                if first < 0:
                    return np.full(t.shape, self.first_applied_n)
                release = self.releases[first]
                if t[-1] < release.end_s:
                    return release(t)
        out = np.full(t.shape, self.first_applied_n)
        which = np.searchsorted(self._starts, t, side="right") - 1
        for k in np.unique(which[which >= 0]):
            release = self.releases[k]
            mine = which == k
            tt = t[mine]
            out[mine] = np.where(tt < release.end_s, release(tt), release.applied_after_n)
        return out
