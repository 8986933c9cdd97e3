"""A second brake-side inertia on the caliper: an extra mode the paper's 4-DOF model lacks.

The paper lumps caliper, knuckle and strut into one inertia Jb on the
stiffness kb (paper Fig. 1, slipping mode sqrt(kb/Jb)/2pi = 95.4 Hz, Table 3).
A real corner has more structure: the knuckle/strut (or the caliper
bracket) is a second inertia Jc joined to the caliper b by a stiffness kc
and damping cc. This effect adds that coordinate ``c`` through the
``extra_dofs`` plug-in point, so the matrices of eq. (3) grow by one row:

    Jc c'' + cc (c' - b') + kc (c - b) = 0,
    Jb b'' + cb b' + kb b + cc (b' - c') + kc (b - c) = +Tb.

While slipping, b and c form a two-inertia subsystem grounded through kb;
its undamped frequencies are the roots of

    Jb Jc w^4 - (Jc (kb + kc) + Jb kc) w^2 + kb kc = 0,

The two uncoupled frequencies, sqrt(kb / Jb)/2pi (the paper's brake mode) and
sqrt(kc / Jc)/2pi (Jc on a fixed caliper), repel each other; for a weakly
grounded caliper (kb << kc) the upper root tends to sqrt(kc / Jc_eff)/2pi with
Jc_eff = Jb Jc / (Jb + Jc). With the defaults (Jc = 0.06 kg m^2, kc = 52 kN m/rad:
95.4 Hz and 148 Hz uncoupled) the slipping system has modes near 79 Hz and 178 Hz.

The vanishing limit is Jc -> 0 at the lower bounds (Jc 1e-5 kg m^2, kc 1e3 N m/rad,
cc 0): 5e-5 of Jb, on a 1.6 kHz mode. A larger floor is not a vanishing limit:
Jc = 1e-3 with kc = 1e3 puts an undamped 159 Hz mode inside the groan band, and at
some forcing levels it moves the model to another orbit (83 -> 31 Hz).
"""

from __future__ import annotations

import numpy as np

from groanmeter.effects.base import Effect, EffectParam, ExtraDof

#: Second inertia of the search starts, as multiples of the brake inertia Jb (log grid).
START_INERTIA_RATIOS = tuple(np.geomspace(0.05, 2.0, 8))
#: Where the bank samples the pair (:meth:`CaliperMode.search_sample`), log-uniform: the
#: mode of Jc on a fixed caliper sqrt(kc/Jc)/2pi (Hz), Jc as a multiple of Jb, and the
#: joint's damping ratio cc / (2 sqrt(kc Jc)).
SAMPLE_MODE_HZ = (40.0, 500.0)
SAMPLE_INERTIA_RATIO = (0.05, 1.5)
SAMPLE_DAMPING_RATIO = (0.002, 0.3)


class CaliperMode(Effect):
    """Extra caliper-side inertia ``Jc`` on a spring ``kc`` and damper ``cc`` to the caliper b.

    Parameters
    ----------
    Jc : float
        Second brake-side inertia (knuckle, strut or bracket), kg m^2.
    kc : float
        Stiffness joining it to the caliper coordinate b, N m/rad.
    cc : float
        Damping of that joint, N m s/rad.
    """

    name = "caliper_mode"
    parameters = {
        "Jc": EffectParam(0.06, 1e-5, 1.0, "kg m^2", "second brake-side inertia"),
        "kc": EffectParam(52000.0, 1e3, 1e7, "N m/rad", "stiffness from caliper b to Jc"),
        "cc": EffectParam(2.0, 0.0, 200.0, "N m s/rad", "damping from caliper b to Jc"),
    }
    signature = (
        "an extra resonance in the caliper acceleration: while slipping the caliper rings "
        "at the two modes of the (b, c) pair instead of the paper's 95.4 Hz brake mode "
        "(about 79 and 178 Hz with the defaults), which reshapes the phase-averaged "
        "stick-slip cycle; on the fast, brake-mode orbit the stick-slip frequency follows "
        "the lowered brake mode (about 90 -> 76 Hz at gamma = 300-450 N in Case II), on "
        "the slow, driveline orbit near 35 Hz it moves by less than 15 %"
    )
    identifiable_from_acceleration = True

    def extra_dofs(self, params) -> list[ExtraDof]:
        """One coordinate ``c`` of inertia Jc joined to the caliper ``b`` by kc and cc."""
        return [ExtraDof("c", self.Jc, "b", self.kc, self.cc)]

    @classmethod
    def search_starts(cls, params, slip_residual_hz: float) -> list[dict[str, float]]:
        """Jc on a log grid, kc putting the upper slipping mode at the residual's peak.

        While slipping the caliper rings at the (b, c) pair's modes; the baseline
        (one brake mode) leaves that ringing in its residual, whose slipping-phase
        peak lies near the upper mode (docs/design/diagnose.md). Solving the
        frequency equation of
        :meth:`slip_frequencies_hz` for kc at w = 2 pi f:

            kc = Jc w^2 (Jb w^2 - kb) / ((Jb + Jc) w^2 - kb),

        valid above the brake mode sqrt(kb/Jb). Jc spans
        :data:`START_INERTIA_RATIOS` x Jb.
        """
        if not np.isfinite(slip_residual_hz) or slip_residual_hz <= 0:
            return []
        w2 = (2 * np.pi * slip_residual_hz) ** 2
        jb, kb = params.Jb, params.kb
        if jb * w2 <= kb:
            return []
        starts = []
        for jc in jb * np.asarray(START_INERTIA_RATIOS):
            kc = jc * w2 * (jb * w2 - kb) / ((jb + jc) * w2 - kb)
            starts.append({"Jc": float(jc), "kc": float(kc), "cc": cls.parameters["cc"].default})
        return starts

    @classmethod
    def search_sample(cls, u: np.ndarray, params) -> dict[str, float]:
        """(Jc, kc, cc) from a mode frequency, an inertia ratio and a damping ratio.

        The pair changes the groan when its mode lies in the groan band; a box in
        (Jc, kc, cc) puts most points on modes far above or below it. So ``u``
        maps log-uniformly onto :data:`SAMPLE_MODE_HZ`, :data:`SAMPLE_INERTIA_RATIO`
        (x Jb) and :data:`SAMPLE_DAMPING_RATIO`: Jc = ratio Jb, kc = Jc (2 pi f)^2,
        cc = 2 zeta sqrt(kc Jc), each clipped to its bounds.
        """

        def log_between(x: float, bounds: tuple[float, float]) -> float:
            lo, hi = bounds
            return float(lo * (hi / lo) ** min(max(float(x), 0.0), 1.0))

        jc = log_between(u[0], SAMPLE_INERTIA_RATIO) * params.Jb
        kc = jc * (2 * np.pi * log_between(u[1], SAMPLE_MODE_HZ)) ** 2
        cc = 2 * log_between(u[2], SAMPLE_DAMPING_RATIO) * np.sqrt(kc * jc)
        values = {"Jc": jc, "kc": kc, "cc": cc}
        return {
            k: min(max(v, cls.parameters[k].lo), cls.parameters[k].hi) for k, v in values.items()
        }

    def slip_frequencies_hz(self, params) -> tuple[float, float]:
        """Undamped frequencies (Hz) of the slipping caliper pair (b, c), lower first.

        Roots of Jb Jc w^4 - (Jc (kb + kc) + Jb kc) w^2 + kb kc = 0 (module
        docstring); while slipping, b couples to the driveline only through
        friction, so these are modes of the whole slipping system.
        """
        jb, kb = params.Jb, params.kb
        a = jb * self.Jc
        b = self.Jc * (kb + self.kc) + jb * self.kc
        c = kb * self.kc
        root = np.sqrt(b * b - 4 * a * c)
        w2 = ((b - root) / (2 * a), (b + root) / (2 * a))
        return tuple(float(np.sqrt(w) / (2 * np.pi)) for w in w2)
