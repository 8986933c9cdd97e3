"""A user-written physical effect that groanmeter's library lacks: a rotor-side mode.

Load it for one run with ``--effect-file`` (every command that takes a model):

    groanmeter diagnose rec.wav --effect-file examples/rotor_mode.py
    groanmeter simulate --case ii --effect-file examples/rotor_mode.py \\
        --effect rotor_mode:Je=0.1,ke=90000,ce=1.5

or from Python with ``groanmeter.effects.registry.load_effect_file(path)``.
docs/guide/unknown-effect.md walks through how such an effect is found from
``diagnose``'s residual signature and written.

Physics. The paper (Crowther & Singh 2008, Fig. 1) lumps rotor, hub and wheel
into one inertia Jr, held by the half-shaft kd towards the drive inertia Jd and
by the tyre kt towards the vehicle inertia Jt. A real wheel end has torsional
structure between the friction ring and the tyre: the rotor hat, the hub flange
and the wheel rim. This effect adds its lowest piece: a second rotor-side
inertia Je joined to the rotor coordinate r by a stiffness ke and damping ce,
through the ``extra_dofs`` plug-in point. The matrices of eq. (3) grow by one
coordinate ``e``:

    Je e'' + ce (e' - r') + ke (e - r) = 0,
    Jr r'' + ... + ce (r' - e') + ke (r - e) = -Tb.

While slipping, the rotor side meets the caliper only through the friction
torque (rb mu_k Fn, eq. 6, constant in magnitude), and Jd = 9.54 and
Jt = 73.1 kg m^2 are heavy against Jr = 0.652 kg m^2, so the pair (r, e) on
the rotor's springs kr = kd + kt (the paper's 34.75 Hz slipping mode of Table 3
is sqrt(kr / Jr) / 2 pi) has its undamped modes at the roots of

    Jr Je w^4 - (Je (kr + ke) + Jr ke) w^2 + kr ke = 0.

While sticking, r and b are locked (eq. 14) and Je hangs on the locked inertia
Jr + Jb: a mode near sqrt(ke (1/Je + 1/(Jr + Jb))) / 2 pi. Unlike an extra
caliper mode, the caliper accelerometer does not see the rotor ring while
slipping (b is then driven by the friction torque alone): the rotor's ringing
changes the slip velocity v = r' - b' and with it the moment of the re-stick,
and it rings on in the caliper signal through the sticking phase, when the
caliper moves with the rotor. So its residual lives in the sticking part of the
cycle and in the slip's end, not in the slip's ringing.

The vanishing limit (every parameter at its lower bound: Je = 1e-5 kg m^2 on
ke = 1e3 N m/rad, ce = 0) puts a 1.6 kHz mode of 1.5e-5 Jr outside the groan
band, so the candidate nests the paper's model as ``diagnose`` requires.

The effect has no state-dependent hook, so the fast solver keeps its exact
propagators (only the matrices grow): it costs what a built-in costs.
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam, ExtraDof

#: Second inertia of the search starts, as multiples of the rotor inertia Jr (log grid).
START_INERTIA_RATIOS = tuple(np.geomspace(0.03, 1.0, 8))
#: Where a calibration bank samples the pair (:meth:`RotorMode.search_sample`),
#: log-uniform: the mode of Je on a fixed rotor sqrt(ke / Je) / 2 pi (Hz), Je as a
#: multiple of Jr, and the joint's damping ratio ce / (2 sqrt(ke Je)).
SAMPLE_MODE_HZ = (40.0, 500.0)
SAMPLE_INERTIA_RATIO = (0.02, 1.0)
SAMPLE_DAMPING_RATIO = (0.002, 0.3)


class RotorMode(Effect):
    """A second rotor-side inertia ``Je`` on a spring ``ke`` and damper ``ce`` to the rotor r.

    Parameters
    ----------
    Je : float
        Rotor-side inertia beyond the friction ring (hat, hub flange, rim), kg m^2.
    ke : float
        Torsional stiffness joining it to the rotor coordinate r, N m/rad.
    ce : float
        Damping of that joint, N m s/rad.
    """

    # The name users type after --effect (case-insensitive).
    name = "rotor_mode"
    # Every parameter: default, lower and upper bound, unit, meaning.
    parameters = {
        "Je": EffectParam(0.1, 1e-5, 2.0, "kg m^2", "second rotor-side inertia"),
        "ke": EffectParam(1.0e5, 1e3, 1e7, "N m/rad", "stiffness from rotor r to Je"),
        "ce": EffectParam(2.0, 0.0, 200.0, "N m s/rad", "damping from rotor r to Je"),
    }
    # What the effect changes in a recording, in words (read by diagnose and users).
    signature = (
        "an extra rotor-side resonance: the rotor rings at the (r, e) pair's modes while "
        "slipping, which moves the re-stick (the slip velocity r' - b' returns to zero "
        "earlier or later), and the locked rotor and caliper ring at the pair's sticking "
        "mode; the residual lives in the sticking part of the cycle and around the re-stick, "
        "not in the caliper's ringing while slipping (that would be a caliper mode)"
    )
    identifiable_from_acceleration = True

    def extra_dofs(self, params) -> list[ExtraDof]:
        """One coordinate ``e`` of inertia Je joined to the rotor ``r`` by ke and ce."""
        return [ExtraDof("e", self.Je, "r", self.ke, self.ce)]

    @classmethod
    def search_starts(cls, params, slip_residual_hz: float) -> list[dict[str, float]]:
        """Je on a log grid, ke putting the upper slipping mode at the residual's peak.

        Solving the frequency equation of :meth:`slip_frequencies_hz` for ke at
        w = 2 pi f:

            ke = Je w^2 (Jr w^2 - kr) / ((Jr + Je) w^2 - kr),   kr = kd + kt,

        valid above the rotor's own mode sqrt(kr / Jr). Je spans
        :data:`START_INERTIA_RATIOS` x Jr; the damping takes its default.
        """
        if not np.isfinite(slip_residual_hz) or slip_residual_hz <= 0:
            return []
        w2 = (2 * np.pi * slip_residual_hz) ** 2
        jr, kr = params.Jr, params.kd + params.kt
        if jr * w2 <= kr:
            return []
        starts = []
        for je in jr * np.asarray(START_INERTIA_RATIOS):
            ke = je * w2 * (jr * w2 - kr) / ((jr + je) * w2 - kr)
            if cls.parameters["ke"].lo <= ke <= cls.parameters["ke"].hi:
                starts.append({"Je": float(je), "ke": float(ke), "ce": 2.0})
        return starts

    @classmethod
    def search_sample(cls, u: np.ndarray, params) -> dict[str, float]:
        """(Je, ke, ce) from a mode frequency, an inertia ratio and a damping ratio.

        The pair changes the groan when its mode lies in the groan band; a box in
        (Je, ke, ce) would put most samples on modes far outside it. ``u`` maps
        log-uniformly onto :data:`SAMPLE_INERTIA_RATIO` (x Jr), :data:`SAMPLE_MODE_HZ`
        and :data:`SAMPLE_DAMPING_RATIO`: Je = ratio Jr, ke = Je (2 pi f)^2,
        ce = 2 zeta sqrt(ke Je), each clipped to its bounds.
        """

        def log_between(x: float, bounds: tuple[float, float]) -> float:
            lo, hi = bounds
            return float(lo * (hi / lo) ** min(max(float(x), 0.0), 1.0))

        je = log_between(u[0], SAMPLE_INERTIA_RATIO) * params.Jr
        ke = je * (2 * np.pi * log_between(u[1], SAMPLE_MODE_HZ)) ** 2
        ce = 2 * log_between(u[2], SAMPLE_DAMPING_RATIO) * np.sqrt(ke * je)
        values = {"Je": je, "ke": ke, "ce": ce}
        return {
            k: min(max(v, cls.parameters[k].lo), cls.parameters[k].hi) for k, v in values.items()
        }

    def slip_frequencies_hz(self, params) -> tuple[float, float]:
        """Undamped frequencies (Hz) of the slipping rotor pair (r, e), lower first.

        Roots of Jr Je w^4 - (Je (kr + ke) + Jr ke) w^2 + kr ke = 0 with
        kr = kd + kt, the drive and vehicle inertias held (module docstring).
        """
        jr, kr = params.Jr, params.kd + params.kt
        a = jr * self.Je
        b = self.Je * (kr + self.ke) + jr * self.ke
        c = kr * self.ke
        root = np.sqrt(b * b - 4 * a * c)
        w2 = ((b - root) / (2 * a), (b + root) / (2 * a))
        return tuple(float(np.sqrt(w) / (2 * np.pi)) for w in w2)
