"""How far a model is from a measurement, feature by feature, and where it fails.

Point-by-point waveform error over many stick-slip cycles is the wrong
measure: a tiny change of a parameter shifts the phase of the orbit and,
after a few cycles, two nearly equal models differ by the full signal
amplitude (docs/model.md section 4.1). The discrepancy is therefore built from the
pedal-independent features of :mod:`groanmeter.compare.features`. Each
component k has a dimensionless error e_k and a weight w_k:

==================== ======================================================= =====
component            e_k                                                     w_k
==================== ======================================================= =====
cycle                RMS(c_m - c_s) / RMS(c_m) of the RMS-normalized         4
                     phase-averaged cycles, best circular alignment
frequency_hz         (f_s - f_m) / f_m, stick-slip frequency from cycles     4
slip_fraction        s_s - s_m (slip duration / period)                      1
breakaway_share      b_s - b_m (slip-onset jump / (slip-onset + re-stick     1
                     jump), ~0.6 for the paper's friction law, ~0 for a
                     smooth breakaway)
band_share           Hellinger distance of the normalized 10 Hz band         1
                     spectra over 50-500 Hz, sqrt(0.5 sum (sqrt p - sqrt q)^2)
order_ratios         RMS over k = 2..6 of ln(a_k,s / a_k,m) (a_k = order k   0.5
                     amplitude / order 1)
spectral_frequency   (f_s - f_m) / f_m of the spectral fundamental           0.5
crest_factor         ln(C_s / C_m), C = Q1 / sqrt(Q2) (peak-to-peak over     0.5
                     RMS: independent of the unknown sensor gain)
jitter               (jitter_s - jitter_m) / max(jitter_m, 0.01), the        0.25
                     drift-free cycle-to-cycle spread
==================== ======================================================= =====

Q3, Q4 and sqrt(Q4) grow with the length of the steady part, i.e. with the
driver's pedal, the period spread std/mean includes the slow drift of a
settling orbit under a changing force, and Q1, Q2 and the cycle RMS scale
with the accelerometer's gain, which is not known to better than 10-20 % on
a vehicle: they are reported but not weighted (the fitted model's
amplitude ratio is reported as the sensor gain estimate,
:attr:`Discrepancy.gain_ratio`). The overall error is

    E = sqrt( sum_k w_k e_k^2 / sum_k w_k ),

over the components the measurement has (a component the simulation lacks
while the measurement has it, e.g. no spectral fundamental, counts e_k = 1).
The cycle residual and the frequency carry 8 of the 12.75 weight units, so
they dominate. The residual vectors of many simulated segments against one
measured one are computed at once (:func:`residual_matrix` over a
:class:`FeatureStack`, e.g. a calibration bank); :func:`compare_features`
is that for one simulated segment, plus where it fails.
:attr:`Discrepancy.residual_vector` r holds every component's elements
scaled by sqrt(w_k / sum w) so that sum(r^2) = E^2 (the cycle gives its
n_points differences, the bands their sqrt-share differences, the orders
their five log ratios): least-squares fitting of r minimizes E, and
:attr:`Discrepancy.n_observations` (the number of elements) feeds
information criteria.

Where the model fails: the worst components by share of E^2; the part of the
cycle (slip phase [0, s_m), stick phase [s_m, 1) of the measured cycle) that
holds the cycle residual, with the dominant frequency of the residual in
each part; and the 10 Hz bands with the largest spectral difference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groanmeter.compare.features import Features, SegmentFeatures
from groanmeter.errors import GroanmeterError

#: Weight of each discrepancy component (module docstring).
WEIGHTS: dict[str, float] = {
    "cycle": 4.0,
    "frequency_hz": 4.0,
    "slip_fraction": 1.0,
    "breakaway_share": 1.0,
    "band_share": 1.0,
    "order_ratios": 0.5,
    "spectral_frequency_hz": 0.5,
    "crest_factor": 0.5,
    "jitter": 0.25,
}
#: Reported but not weighted: they depend on the unknown pedal (Q3, Q4, the durations,
#: the spread) or on the unknown sensor gain (Q1, Q2, the cycle RMS).
UNWEIGHTED = ("Q1", "Q2", "Q3", "Q4", "sqrt_Q4", "stick_s", "slip_s", "cycle_rms", "spread")
#: Error of a component the measurement has and the simulation lacks.
MISSING_ERROR = 1.0
#: Smallest spread/jitter used as the scale of their difference (-).
SPREAD_FLOOR = 0.01
#: Bands reported under "where it fails".
N_WORST_BANDS = 3


@dataclass(frozen=True)
class Component:
    """One feature's discrepancy.

    Attributes
    ----------
    name : str
    error : float
        e_k (dimensionless, signed for scalar features).
    weight : float
        w_k (0 for reported-only features).
    measured, simulated : float or None
        The feature values (None for vector features).
    share : float
        w_k e_k^2 / sum(w e^2): the part of E^2 this component holds.
    """

    name: str
    error: float
    weight: float
    measured: float | None
    simulated: float | None
    share: float = 0.0

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "error": self.error,
            "weight": self.weight,
            "measured": self.measured,
            "simulated": self.simulated,
            "share": self.share,
        }


@dataclass
class Discrepancy:
    """Measured vs simulated features: per component, overall, and where it fails.

    Attributes
    ----------
    components : dict name -> Component
    error : float
        The overall error E (module docstring).
    cycle_residual : float
        RMS of the difference of the aligned normalized cycles / RMS of the
        measured normalized cycle (-).
    alignment : float
        Circular shift applied to the simulated cycle, fraction of a cycle.
    residual_vector : array
        r with sum(r^2) = E^2.
    n_observations : int
        Elements of ``residual_vector`` that the measurement defines.
    cycle_phase, measured_cycle, simulated_cycle, cycle_difference : arrays
        Normalized cycles (simulated aligned) and their difference c_m - c_s.
    cycle_parts : dict
        ``slip`` and ``stick``: phase range, share of the squared residual,
        share per unit phase (``density``) and the residual's dominant
        frequency (Hz) in that part; ``split``: False when the measured cycle
        has no re-stick impulse (then ``stick`` is the whole cycle).
    bands : list of dict
        The bands with the largest spectral difference: centre_hz,
        measured and simulated share, ``model`` "too much"/"too little".
    gain_ratio : float
        Measured over modelled RMS of the steady parts: the sensor gain the
        model implies (the amplitude is not compared, module docstring).
    """

    components: dict[str, Component]
    error: float
    cycle_residual: float
    alignment: float
    residual_vector: np.ndarray
    n_observations: int
    cycle_phase: np.ndarray
    measured_cycle: np.ndarray
    simulated_cycle: np.ndarray
    cycle_difference: np.ndarray
    cycle_parts: dict
    bands: list[dict] = field(default_factory=list)
    gain_ratio: float = float("nan")

    @property
    def worst(self) -> list[str]:
        """Weighted components, largest share of E^2 first."""
        ranked = sorted(
            (c for c in self.components.values() if c.weight > 0),
            key=lambda c: c.share,
            reverse=True,
        )
        return [c.name for c in ranked]

    @property
    def failing_part(self) -> str:
        """``"slip"`` or ``"stick"``: the phase where the cycle residual is densest;
        ``"unknown"`` when the measured cycle has no re-stick impulse to split it."""
        parts = self.cycle_parts
        if not parts["split"]:
            return "unknown"
        return max(("slip", "stick"), key=lambda k: parts[k]["density"])

    @property
    def slip_residual_hz(self) -> float:
        """Dominant frequency (Hz) of the cycle residual while slipping (NaN if unknown)."""
        slip = self.cycle_parts.get("slip") or {}
        return float(slip.get("peak_hz", float("nan")))

    def where_it_fails(self) -> list[str]:
        """Plain-language findings: worst features, cycle part, spectral bands."""
        lines = []
        for name in self.worst[:3]:
            c = self.components[name]
            if c.share < 0.05:
                break
            detail = ""
            if c.measured is not None and c.simulated is not None:
                detail = f" (measured {c.measured:.4g}, model {c.simulated:.4g})"
            lines.append(f"{name}: {100 * c.share:.0f} % of the error{detail}")
        part = self.failing_part
        if part == "unknown":
            peak = self.cycle_parts["stick"]["peak_hz"]
            lines.append(
                f"cycle residual {100 * self.cycle_residual:.1f} % of the cycle RMS; no "
                "re-stick impulse in the measurement, so stick and slip phases are not "
                "separated" + (f"; residual peak at {peak:.0f} Hz" if np.isfinite(peak) else "")
            )
        else:
            info = self.cycle_parts[part]
            lines.append(
                f"cycle residual {100 * self.cycle_residual:.1f} % of the cycle RMS, "
                f"{100 * info['share']:.0f} % of it while {_gerund(part)} "
                f"({100 * (info['phase'][1] - info['phase'][0]):.0f} % of the cycle)"
                + (
                    f", residual peak at {info['peak_hz']:.0f} Hz while {_gerund(part)}"
                    if np.isfinite(info["peak_hz"])
                    else ""
                )
            )
        for band in self.bands:
            lines.append(
                f"{band['centre_hz']:.0f} Hz band: model has {band['model']} "
                f"({100 * band['simulated']:.1f} % vs measured {100 * band['measured']:.1f} %)"
            )
        return lines

    def to_dict(self) -> dict:
        return {
            "error": self.error,
            "cycle_residual": self.cycle_residual,
            "alignment": self.alignment,
            "n_observations": self.n_observations,
            "components": {k: c.to_dict() for k, c in self.components.items()},
            "worst": self.worst,
            "failing_part": self.failing_part,
            "cycle_parts": self.cycle_parts,
            "bands": self.bands,
            "gain_ratio": self.gain_ratio,
            "where_it_fails": self.where_it_fails(),
        }


def _gerund(part: str) -> str:
    return {"slip": "slipping", "stick": "sticking"}[part]


def _segment(features: Features | SegmentFeatures) -> SegmentFeatures:
    return features.overall if isinstance(features, Features) else features


#: Scalar components of the residual, in order (module docstring).
SCALAR_COMPONENTS = (
    "frequency_hz",
    "spectral_frequency_hz",
    "slip_fraction",
    "breakaway_share",
    "jitter",
    "crest_factor",
)
#: Scalars that are compared as log ratios and must be > 0.
_POSITIVE = ("crest_factor", "Q1", "Q2", "Q3", "Q4", "sqrt_Q4")


@dataclass(frozen=True)
class FeatureStack:
    """The compared features of N simulated segments, as arrays with a leading N axis.

    Attributes
    ----------
    cycle : (N, P) array
        RMS-normalized phase-averaged cycles.
    scalars : dict name -> (N,) array
        :data:`SCALAR_COMPONENTS`.
    band_centre_hz : (B,) array
    band_share : (N, B) array
    order_ratios : (N, 6) array
    """

    cycle: np.ndarray
    scalars: dict[str, np.ndarray]
    band_centre_hz: np.ndarray
    band_share: np.ndarray
    order_ratios: np.ndarray

    @classmethod
    def of(cls, segments: list[SegmentFeatures]) -> FeatureStack:
        values = [s.scalars() for s in segments]
        return cls(
            cycle=np.array([s.cycle_normalized for s in segments], dtype=float),
            scalars={k: np.array([v[k] for v in values], dtype=float) for k in SCALAR_COMPONENTS},
            band_centre_hz=np.asarray(segments[0].band_centre_hz, dtype=float),
            band_share=np.array([s.band_share for s in segments], dtype=float),
            order_ratios=np.array([s.order_ratios for s in segments], dtype=float),
        )

    def __len__(self) -> int:
        return self.cycle.shape[0]

    def take(self, rows) -> FeatureStack:
        return FeatureStack(
            self.cycle[rows],
            {k: v[rows] for k, v in self.scalars.items()},
            self.band_centre_hz,
            self.band_share[rows],
            self.order_ratios[rows],
        )


def align_cycles(measured: np.ndarray, simulated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``simulated`` (N, P) circularly shifted to best match ``measured`` (P,)
    (max cross-correlation), and the shifts (N,)."""
    simulated = np.atleast_2d(simulated)
    spectrum = np.fft.rfft(measured)[None, :] * np.conj(np.fft.rfft(simulated, axis=1))
    shifts = np.argmax(np.fft.irfft(spectrum, n=measured.size, axis=1), axis=1)
    index = (np.arange(measured.size)[None, :] - shifts[:, None]) % measured.size
    return np.take_along_axis(simulated, index, axis=1), shifts


def _peak_hz(difference: np.ndarray, mask: np.ndarray, period_s: float) -> float:
    """Dominant frequency (Hz) of the residual inside one phase part (zero elsewhere)."""
    part = np.where(mask, difference, 0.0)
    if not np.any(part):
        return float("nan")
    n_fft = 16 * part.size
    spec = np.abs(np.fft.rfft(part - part[mask].mean() * mask, n=n_fft))
    freqs = np.fft.rfftfreq(n_fft, d=period_s / part.size)
    above = freqs >= 1.0 / period_s  # below the stick-slip fundamental is the part's length
    return float(freqs[above][np.argmax(spec[above])]) if above.any() else float("nan")


def _scalar_error(name: str, m: float, s: np.ndarray) -> np.ndarray:
    """e_k of scalar feature ``name`` for simulated values ``s`` (module docstring)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if name in ("frequency_hz", "spectral_frequency_hz", "stick_s", "slip_s", "cycle_rms"):
            return (s - m) / m
        if name in ("slip_fraction", "breakaway_share"):
            return s - m
        if name in ("Q1", "Q3", "sqrt_Q4", "crest_factor"):
            return np.log(s / m)
        if name in ("Q2", "Q4"):
            return 0.5 * np.log(s / m)
        if name in ("spread", "jitter"):
            return (s - m) / max(m, SPREAD_FLOOR)
    raise KeyError(name)


@dataclass(frozen=True)
class Residuals:
    """The residual vectors of N simulated segments against one measured segment.

    Attributes
    ----------
    matrix : (N, n) array
        Row i: r_i with sum(r_i^2) = E_i^2.
    errors : dict name -> (N,) array
        Each component's e_k per row.
    layout : dict name -> slice
        Where each component's elements sit in a row.
    weights : dict name -> float
        w_k / sum w of the components present.
    cycle_aligned : (N, P) array
        The simulated cycles aligned to the measured one.
    shifts : (N,) array
        Their circular shifts, samples.
    band_simulated : (N, B) array
        Simulated band shares on the measured band centres.
    """

    matrix: np.ndarray
    errors: dict[str, np.ndarray]
    layout: dict[str, slice]
    weights: dict[str, float]
    cycle_aligned: np.ndarray
    shifts: np.ndarray
    band_simulated: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """E per row."""
        return np.sqrt(np.sum(self.matrix**2, axis=1))


def residual_matrix(measured: SegmentFeatures, stack: FeatureStack) -> Residuals:
    """Every row of ``stack`` against ``measured`` (module docstring): the one formula of E.

    Components the measurement lacks are left out (for every row alike, so the
    rows have one length); a component a row lacks counts :data:`MISSING_ERROR`.
    """
    m = measured
    n_rows = len(stack)
    if stack.cycle.shape[1] != m.cycle_normalized.size:
        raise GroanmeterError(
            f"cycles of different length ({m.cycle_normalized.size} vs {stack.cycle.shape[1]})"
        )
    elements: dict[str, np.ndarray] = {}
    errors: dict[str, np.ndarray] = {}
    aligned, shifts = align_cycles(m.cycle_normalized, stack.cycle)
    difference = m.cycle_normalized[None, :] - aligned
    rms_m = np.sqrt(np.mean(m.cycle_normalized**2))
    errors["cycle"] = np.sqrt(np.mean(difference**2, axis=1)) / rms_m
    elements["cycle"] = difference / np.sqrt(difference.shape[1])
    measured_scalars = m.scalars()
    for name in SCALAR_COMPONENTS:
        value_m = measured_scalars[name]
        if not np.isfinite(value_m) or (name in _POSITIVE and value_m <= 0):
            continue
        value_s = stack.scalars[name]
        ok = np.isfinite(value_s) & ((value_s > 0) if name in _POSITIVE else True)
        e = np.where(ok, _scalar_error(name, value_m, np.where(ok, value_s, 1.0)), MISSING_ERROR)
        errors[name] = e
        elements[name] = e[:, None]
    p = m.band_share
    q = stack.band_share
    if q.shape[1] != p.size or (
        p.size and np.max(np.abs(stack.band_centre_hz - m.band_centre_hz)) > 1.0
    ):
        q = np.array([np.interp(m.band_centre_hz, stack.band_centre_hz, row) for row in q])
        q = q / q.sum(axis=1, keepdims=True)
    if p.size and np.all(np.isfinite(p)):
        d = (np.sqrt(p)[None, :] - np.sqrt(np.nan_to_num(q))) / np.sqrt(2.0)
        elements["band_share"] = d
        errors["band_share"] = np.sqrt(np.sum(d**2, axis=1))
    rm, rs = m.order_ratios[1:], stack.order_ratios[:, 1:]
    have = np.isfinite(rm) & (rm > 0)
    if have.any():
        both = have[None, :] & np.isfinite(rs) & (rs > 0)
        ratio = np.where(both, rs, 1.0) / np.where(have, rm, 1.0)[None, :]
        logs = np.where(both, np.log(ratio), MISSING_ERROR)[:, have]
        elements["order_ratios"] = logs / np.sqrt(logs.shape[1])
        errors["order_ratios"] = np.sqrt(np.mean(logs**2, axis=1))
    present = [k for k in WEIGHTS if k in elements]
    total = sum(WEIGHTS[k] for k in present)
    weights = {k: WEIGHTS[k] / total for k in present}
    blocks, layout, at = [], {}, 0
    for k in present:
        block = np.sqrt(weights[k]) * elements[k]
        layout[k] = slice(at, at + block.shape[1])
        at += block.shape[1]
        blocks.append(block)
    matrix = np.concatenate(blocks, axis=1) if blocks else np.zeros((n_rows, 0))
    return Residuals(matrix, errors, layout, weights, aligned, shifts, q)


def compare_features(
    measured: Features | SegmentFeatures, simulated: Features | SegmentFeatures
) -> Discrepancy:
    """The discrepancy of ``simulated`` from ``measured`` (module docstring).

    Parameters
    ----------
    measured, simulated : Features (their ``overall``) or SegmentFeatures (one event)
    """
    m, s = _segment(measured), _segment(simulated)
    res = residual_matrix(m, FeatureStack.of([s]))
    residual = res.matrix[0]
    error_sq = float(np.sum(residual**2))
    ms, ss = m.scalars(), s.scalars()
    components = {}
    for name, e in res.errors.items():
        vm = ms.get(name)
        vs = ss.get(name)
        share = res.weights[name] * float(e[0]) ** 2 / error_sq if error_sq > 0 else 0.0
        scalar = name in SCALAR_COMPONENTS
        components[name] = Component(
            name=name,
            error=float(e[0]),
            weight=WEIGHTS[name],
            measured=float(vm) if scalar else None,
            simulated=float(vs) if scalar and np.isfinite(vs) else None,
            share=share,
        )
    for name in UNWEIGHTED:
        value_m, value_s = ms[name], ss[name]
        if np.isfinite(value_m) and np.isfinite(value_s) and value_m > 0 and value_s >= 0:
            e = float(_scalar_error(name, value_m, np.array([value_s]))[0])
            components[name] = Component(name, e, 0.0, float(value_m), float(value_s))

    aligned = res.cycle_aligned[0]
    difference = m.cycle_normalized - aligned
    split = bool(np.isfinite(m.slip_fraction))
    slip_end = m.slip_fraction if split else 0.0
    slip_mask = m.cycle_phase < slip_end
    total_sq = float(np.sum(difference**2)) or 1.0
    period_s = 1.0 / m.frequency_hz
    parts: dict = {"split": split}
    for part, mask, span in (
        ("slip", slip_mask, (0.0, slip_end)),
        ("stick", ~slip_mask, (slip_end, 1.0)),
    ):
        share = float(np.sum(difference[mask] ** 2) / total_sq)
        width = span[1] - span[0]
        parts[part] = {
            "phase": [float(span[0]), float(span[1])],
            "share": share,
            "density": share / width if width > 0 else 0.0,
            "peak_hz": _peak_hz(difference, mask, period_s),
        }
    bands = []
    if "band_share" in res.layout:
        d = residual[res.layout["band_share"]]
        p, q = m.band_share, res.band_simulated[0]
        for i in np.argsort(-np.abs(d))[:N_WORST_BANDS]:
            bands.append(
                {
                    "centre_hz": float(m.band_centre_hz[i]),
                    "measured": float(p[i]),
                    "simulated": float(q[i]),
                    "model": "too much" if q[i] > p[i] else "too little",
                }
            )
    return Discrepancy(
        components=components,
        error=float(np.sqrt(error_sq)),
        cycle_residual=float(res.errors["cycle"][0]),
        alignment=float(res.shifts[0]) / difference.size,
        residual_vector=residual,
        n_observations=int(residual.size),
        cycle_phase=m.cycle_phase,
        measured_cycle=m.cycle_normalized,
        simulated_cycle=aligned,
        cycle_difference=difference,
        cycle_parts=parts,
        bands=bands,
        gain_ratio=_gain_ratio(m, s),
    )


def _gain_ratio(m: SegmentFeatures, s: SegmentFeatures) -> float:
    """sqrt(Q2_m / Q2_s): measured over modelled RMS, the sensor gain (times any force
    scale) the model would need; NaN when unknown."""
    q2m, q2s = m.q.get("Q2", np.nan), s.q.get("Q2", np.nan)
    if not (np.isfinite(q2m) and np.isfinite(q2s) and q2m > 0 and q2s > 0):
        return float("nan")
    return float(np.sqrt(q2m / q2s))
