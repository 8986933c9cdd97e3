"""What the calibrated baseline's residual says about the physics it lacks.

When no registered effect explains the residual, ``diagnose`` says
``unexplained``; :func:`residual_signature` says where to look for the
missing physics. From the baseline's pooled discrepancy (the aligned,
RMS-normalized phase-averaged cycles, measured minus model: d(phi), phase 0
the slip onset) and a re-simulation of the calibrated model:

- **Where in the cycle.** The part (slip [0, s_m), stick [s_m, 1), s_m the
  measured slip fraction) whose residual energy density d^2 per unit phase is
  the largest (``Discrepancy.cycle_parts``); the energy-weighted mean position
  inside that part, u in [0, 1] (0 its start, 1 its end), and from it the
  transition the residual sits next to: the breakaway starts the slip and
  ends the stick, the re-stick ends the slip and starts the stick. u below
  :data:`EDGE_POSITION` is next to the part's start, above 1 - it next to its
  end, else in its middle. The shares of the residual energy within
  :data:`TRANSITION_WINDOW` of a cycle on either side of each transition are
  reported beside it (a uniform residual gives 2 x TRANSITION_WINDOW each).
- **Frequency and band.** The residual's dominant frequency inside that part
  (``cycle_parts[part]["peak_hz"]``) and the 10 Hz bands with the largest
  spectral difference (``Discrepancy.bands``).
- **Phase by phase.** The calibrated model is simulated again exactly as
  compared (:attr:`groanmeter.compare.simulation.ModelRun.spec`), and its slip
  velocity v = r' - b' (rad/s), caliper angle theta_b (rad) and normal force
  Fn (N) are phase-averaged over the very cycles the features averaged (the
  simulated segments' slip onsets and periods, on the features' sample grid)
  and shifted by the discrepancy's alignment, so that each phase point of a
  quantity q(phi) sits under d(phi) (``reconstruction_r``: the model's caliper
  acceleration averaged the same way against the compared model cycle, ~1).
  The Pearson correlations of d with v, |v|, theta_b, |theta_b - mean| (the
  caliper's excursion) and Fn over the part and over the cycle are reported
  (``correlations``; None for a quantity that does not vary there: v while
  sticking, Fn under a steady release), but they do not decide what the
  residual grows with: on constructed cases a friction growing with |v|
  (pad_viscous c_v = 3) left a residual following the caliper's excursion
  (r = -0.67) more than |v| (0.44), and one growing with theta_b a residual
  following v (-0.72). With a measured normal force per event, the events'
  errors are correlated with their mean force (``force_trend``).
- **What it grows with: which slipping friction term removes it.** The
  residual of an acceleration is not the shape of the force that causes it: the caliper is a
  95 Hz oscillator, so an extra friction that grows with theta_b shifts its
  ringing (a residual in quadrature with theta_b, following v), and the orbit
  moves. So each hypothesis is fitted: the calibrated model plus a slipping
  friction torque a (q - q_mean) against the slip, q = |v| (a viscous pad,
  a in N m s/rad) or q = theta_b (a normal force that grows with the caliper
  displacement, N m/rad), q_mean its phase-averaged mean over the slip (so the
  term leaves the friction level, which mu_k calibrates, alone), with a free
  and the baseline's free values recalibrated nearby (:func:`friction_terms`).
  Against the same fit without a term (the control, so that what a term removes
  is not what more calibration removes), the fraction of E it removes says
  whether the residual grows with that quantity; r is the correlation of the
  control's residual with the change the term makes in it (1: the term
  reproduces the residual's shape). A residual that neither term touches (e.g.
  one that lives while sticking) points away from the friction law: at a mode,
  the sticking phase or the force path.
- **Which features carry it.** The discrepancy's components by share of E^2.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groanmeter.compare.discrepancy import Discrepancy
from groanmeter.compare.features import (
    FEATURE_RATE_HZ,
    Features,
    SegmentFeatures,
    pool_members,
)
from groanmeter.compare.fit import FitResult, fit
from groanmeter.compare.simulation import Evaluation
from groanmeter.effects.base import Effect, EffectParam
from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.model.spec import ModelSpec
from groanmeter.model.system import CALIPER, ROTOR

#: Half-width of the window around each transition, fraction of a cycle.
TRANSITION_WINDOW = 0.05
#: A residual whose mean position inside its part is below this (above 1 - this) sits
#: next to the part's first (last) transition.
EDGE_POSITION = 1.0 / 3.0
#: Components carrying at least this share of E^2 are listed as carrying the residual.
MIN_COMPONENT_SHARE = 0.05
#: A quantity whose phase-averaged range inside the part is at most this fraction of its
#: largest magnitude over the cycle does not vary there (v while sticking, Fn under a
#: steady release): no correlation.
MIN_RELATIVE_SPREAD = 1e-6
#: Fewest events with a measured force for the error-versus-force correlation.
MIN_FORCE_EVENTS = 3
#: Friction-term fits: a_ref std(q) is this fraction of the slipping friction torque
#: rb mu_k Fn, and the amplitude is searched within +-a_ref 2^TERM_MAX_OCTAVE.
TERM_FRACTION = 0.05
TERM_MAX_OCTAVE = 3
#: ... with the baseline's free values within value / and * this (diagnose's
#: recalibration range), this many simulations and these refinement stages.
RECALIBRATION_RANGE = 1.3
TERM_BUDGET = 54
TERM_REFINE = (0.08,)
#: A friction term removing at least this fraction of E is what the residual grows with.
MIN_TERM_REDUCTION = 0.2
#: Slip speed (rad/s) above which the brake slips: the theta_b probe's Python hook, and the
#: phase points of the model's phase-averaged slip.
SLIP_SPEED_FLOOR = 1e-6
#: The probed quantities: name -> (code of the slip_friction_term kernel, unit of a).
TERM_QUANTITIES: dict[str, tuple[int, str]] = {
    "slip_speed": (0, "N m s/rad"),
    "caliper_displacement": (1, "N m/rad"),
}

#: The model quantities the residual is correlated with: name -> (words, unit).
QUANTITIES: dict[str, tuple[str, str]] = {
    "slip_velocity": ("the slip velocity v = r' - b'", "rad/s"),
    "slip_speed": ("the slip speed |v|", "rad/s"),
    "caliper_displacement": ("the caliper displacement theta_b", "rad"),
    "caliper_excursion": ("the caliper's excursion |theta_b - mean|", "rad"),
    "normal_force": ("the normal force Fn", "N"),
}


@dataclass(frozen=True)
class Correlation:
    """The cycle residual against one model quantity, per phase point.

    Attributes
    ----------
    quantity : str
        A key of :data:`QUANTITIES`.
    r_part : float or None
        Pearson r over the phase points of the part where the residual lives
        (None when the quantity does not vary there).
    r_cycle : float or None
        Pearson r over the whole cycle.
    """

    quantity: str
    r_part: float | None
    r_cycle: float | None

    def to_dict(self) -> dict:
        return {"quantity": self.quantity, "r_part": self.r_part, "r_cycle": self.r_cycle}


@dataclass(frozen=True)
class Carrier:
    """One feature carrying the residual: its share of E^2 and its values."""

    name: str
    share: float
    error: float
    measured: float | None
    simulated: float | None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "share": self.share,
            "error": self.error,
            "measured": self.measured,
            "simulated": self.simulated,
        }


@dataclass(frozen=True)
class FrictionTerm:
    """One probed slipping friction term a (q - q_mean) on the calibrated model.

    Attributes
    ----------
    quantity : str
        A key of :data:`TERM_QUANTITIES`.
    amplitude : float
        The best a (unit ``unit``): > 0 when the measurement has more friction
        where q is larger.
    unit : str
    error : float
        E of the calibrated model with the term, fitted together.
    control_error : float
        E of the same fit without the term.
    reduction : float
        1 - error / control_error (-).
    r : float or None
        Correlation of the control's cycle residual with the change the term makes
        in it (1: the term reproduces the residual's shape).
    per_mm : float or None
        For theta_b: a as the relative normal-force change per mm of caliper
        displacement at the friction radius, a / (rb mu_k Fn rb) / 1000 (1/mm).
    n_runs : int
        Simulations of its fit.
    """

    quantity: str
    amplitude: float
    unit: str
    error: float
    control_error: float
    reduction: float
    r: float | None
    per_mm: float | None
    n_runs: int

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class SlipFrictionTerm(Effect):
    """A probe, not a physical effect: an extra slipping friction torque a (q - q_mean).

    q = |v| (``quantity`` 0) or theta_b (``quantity`` 1), acting against the slip
    (eq. 6 plus a term); compiled as the ``slip_friction_term`` kernel. Its Python
    hooks are the reference of the paper solver: the |v| term is a friction
    torque, the theta_b term a force pair on r and b while |v| exceeds
    :data:`SLIP_SPEED_FLOOR` (the hook does not know the phase).
    """

    name = "slip_friction_term"
    parameters = {
        "a": EffectParam(0.0, -1e12, 1e12, "N m per unit of q", "amplitude"),
        "q_mean": EffectParam(0.0, -1e3, 1e3, "unit of q", "mean of q over the slip"),
        "quantity": EffectParam(0.0, 0.0, 1.0, "-", "0: |v|, 1: theta_b"),
    }
    signature = "a probe of diagnose's residual signature"
    kernel = "slip_friction_term"

    def kernel_params(self, system) -> np.ndarray:
        return np.array([self.a, self.q_mean, self.quantity])

    def friction_torque(self, slip_speed, normal_force, rb):
        if self.quantity != 0.0:
            return np.zeros(np.shape(slip_speed))
        return self.a * (np.abs(slip_speed) - self.q_mean)

    def nonlinear_force(self, theta, omega, params):
        force = np.zeros(theta.size)
        v = omega[ROTOR] - omega[CALIPER]
        if self.quantity == 1.0 and abs(v) > SLIP_SPEED_FLOOR:
            torque = np.sign(v) * self.a * (theta[CALIPER] - self.q_mean)
            force[ROTOR], force[CALIPER] = -torque, torque
        return force


@dataclass
class Signature:
    """Where the baseline's residual lives and what it follows (module docstring).

    Attributes
    ----------
    error : float
        The baseline's overall error E.
    cycle_residual : float
        RMS of the cycle residual / RMS of the measured cycle (-).
    slip_fraction : float
        The measured cycle's slip fraction s_m: the re-stick's phase (NaN when the
        measurement shows no re-stick impulse; then ``part`` is ``"cycle"``).
    period_s : float
        The measured stick-slip period, s.
    part : str
        ``"slip"``, ``"stick"`` or ``"cycle"`` (not split).
    part_share : float
        That part's share of the squared cycle residual (-).
    part_phase : tuple of float
        Its phase range (fraction of a cycle from the slip onset).
    position : float
        Energy-weighted mean position of the residual inside the part, 0 its
        start .. 1 its end (NaN when not split).
    near : str
        ``"breakaway"``, ``"re-stick"`` or ``""`` (the middle of the part, or not split).
    near_distance_ms : float
        Time from that transition to the residual's mean position, ms (NaN if none).
    breakaway_window_share, restick_window_share : float
        Share of the residual energy within :data:`TRANSITION_WINDOW` of a cycle of
        the slip onset and of the re-stick (NaN for the re-stick when not split).
    peak_hz : float
        Dominant frequency of the residual inside the part, Hz (NaN if unknown).
    bands : list of dict
        The 10 Hz bands with the largest spectral difference (``Discrepancy.bands``).
    carriers : list of Carrier
        Components with at least :data:`MIN_COMPONENT_SHARE` of E^2, largest first.
    correlations : list of Correlation
        One per :data:`QUANTITIES` key; empty when the model could not be
        phase-averaged (``note`` says why).
    reconstruction_r : float
        Pearson r of the re-simulated model's phase-averaged caliper acceleration
        with the compared model cycle (NaN without correlations).
    force_trend : dict or None
        ``{"r": ..., "n_events": ...}``: the events' errors against their mean
        measured normal force, with at least :data:`MIN_FORCE_EVENTS` events.
    terms : list of FrictionTerm
        The probed slipping friction terms, the one removing most of E first.
    note : str
        Why the correlations are missing ("" otherwise).
    """

    error: float
    cycle_residual: float
    slip_fraction: float
    period_s: float
    part: str
    part_share: float
    part_phase: tuple[float, float]
    position: float
    near: str
    near_distance_ms: float
    breakaway_window_share: float
    restick_window_share: float
    peak_hz: float
    bands: list[dict]
    carriers: list[Carrier]
    correlations: list[Correlation] = field(default_factory=list)
    reconstruction_r: float = math.nan
    force_trend: dict | None = None
    terms: list[FrictionTerm] = field(default_factory=list)
    note: str = ""

    @property
    def grows_with(self) -> FrictionTerm | None:
        """The friction term that removes at least :data:`MIN_TERM_REDUCTION` of E and
        the most of it, or None."""
        best = max(self.terms, key=lambda t: t.reduction, default=None)
        return best if best is not None and best.reduction >= MIN_TERM_REDUCTION else None

    @property
    def strongest(self) -> Correlation | None:
        """The correlation with the largest |r| over the residual's part (None if none)."""
        defined = [c for c in self.correlations if c.r_part is not None]
        return max(defined, key=lambda c: abs(c.r_part), default=None)

    def where(self) -> str:
        """Where in the cycle the residual lives, in words."""
        if self.part == "cycle":
            return (
                "over the whole cycle (the measurement shows no re-stick impulse, so slip and "
                "stick are not separated)"
            )
        gerund = {"slip": "slipping", "stick": "sticking"}[self.part]
        lo, hi = self.part_phase
        text = (
            f"while {gerund} ({100 * self.part_share:.0f} % of the cycle residual in "
            f"{100 * (hi - lo):.0f} % of the cycle)"
        )
        if self.near:
            after = (self.part == "slip") == (self.near == "breakaway")
            text += (
                f", {self.near_distance_ms:.1f} ms {'after' if after else 'before'} the {self.near}"
            )
        else:
            text += ", in the middle of the part"
        return text

    def lines(self) -> list[str]:
        """The signature in words, one finding per line."""
        out = [f"where: {self.where()}"]
        freq = (
            f"frequency: residual peak at {self.peak_hz:.0f} Hz"
            if np.isfinite(self.peak_hz)
            else ""
        )
        if self.bands:
            worst = ", ".join(
                f"{b['centre_hz']:.0f} Hz (model has {b['model']})" for b in self.bands
            )
            freq = (freq + "; " if freq else "frequency: ") + f"worst bands {worst}"
        if freq:
            out.append(freq)
        out.append(f"grows with: {self.growth()}")
        if self.force_trend is not None:
            out.append(
                f"normal force: the events' errors against their mean force r = "
                f"{self.force_trend['r']:+.2f} over {self.force_trend['n_events']} events"
            )
        if self.carriers:
            out.append(
                "carried by: " + ", ".join(f"{c.name} {100 * c.share:.0f} %" for c in self.carriers)
            )
        return out

    def growth(self) -> str:
        """What the residual grows with, from the friction-term probes, in words."""
        if not self.terms:
            return f"not probed ({self.note})" if self.note else "not probed"
        probed = ", ".join(
            f"{QUANTITIES[t.quantity][0].split(' ', 1)[1]} {100 * max(t.reduction, 0):.0f} %"
            for t in self.terms
        )
        best = self.grows_with
        if best is None:
            return (
                "no slipping friction term in |v| or theta_b explains it (error removed: "
                f"{probed}): look at a mode, the sticking phase or the force path"
            )
        words = QUANTITIES[best.quantity][0]
        extra = "" if best.per_mm is None else f", Fn changing {100 * best.per_mm:+.1f} % per mm"
        shape = (
            ""
            if best.r is None
            else f"; the change it makes follows the residual, r = {best.r:+.2f}"
        )
        return (
            f"a slipping friction term growing with {words} (a = {best.amplitude:+.3g} "
            f"{best.unit}{extra}) removes {100 * best.reduction:.0f} % of the error "
            f"({best.control_error:.3g} -> {best.error:.3g}){shape} (error removed: {probed})"
        )

    def to_dict(self) -> dict:
        best = self.strongest
        grows = self.grows_with
        return {
            "error": self.error,
            "cycle_residual": self.cycle_residual,
            "slip_fraction": self.slip_fraction,
            "period_s": self.period_s,
            "part": self.part,
            "part_share": self.part_share,
            "part_phase": list(self.part_phase),
            "position": self.position,
            "near": self.near,
            "near_distance_ms": self.near_distance_ms,
            "breakaway_window_share": self.breakaway_window_share,
            "restick_window_share": self.restick_window_share,
            "peak_hz": self.peak_hz,
            "bands": self.bands,
            "carriers": [c.to_dict() for c in self.carriers],
            "correlations": [c.to_dict() for c in self.correlations],
            "strongest": None if best is None else best.to_dict(),
            "reconstruction_r": self.reconstruction_r,
            "force_trend": self.force_trend,
            "terms": [t.to_dict() for t in self.terms],
            "grows_with": None if grows is None else grows.quantity,
            "note": self.note,
            "lines": self.lines(),
        }


def residual_signature(
    measured: Features, baseline: FitResult, *, map_fn: Callable = map
) -> Signature:
    """The signature of ``baseline``'s residual against ``measured`` (module docstring).

    Parameters
    ----------
    measured : Features
        What the baseline was calibrated to.
    baseline : FitResult
        The calibrated baseline (its ``evaluation`` holds the pooled discrepancy and
        the simulated specs); the model is simulated once more per compared run.
    map_fn : callable
        An ordered map (an executor's ``map``): the control fit's simulations, then one
        task per friction term's fit (:func:`friction_terms`); the same result as
        serial, sooner.

    Returns
    -------
    Signature
    """
    evaluation = baseline.evaluation
    disc = evaluation.pooled
    sig = _where(disc, measured.overall)
    try:
        quantities, reconstruction_r = phase_averaged_quantities(evaluation)
    except _NoCycles as exc:
        sig.note = str(exc)
    else:
        sig.correlations = _correlations(disc.cycle_difference, quantities, _part_mask(disc, sig))
        sig.reconstruction_r = reconstruction_r
        sig.terms = friction_terms(
            measured,
            baseline,
            quantities,
            quantities["slip_speed"] > SLIP_SPEED_FLOOR,
            map_fn=map_fn,
        )
    sig.force_trend = _force_trend(evaluation)
    return sig


# -- where ---------------------------------------------------------------------------------
def _where(disc: Discrepancy, measured: SegmentFeatures) -> Signature:
    phase = disc.cycle_phase
    energy = disc.cycle_difference**2
    total = float(energy.sum()) or 1.0
    s_m = float(measured.slip_fraction)
    period_s = 1.0 / float(measured.frequency_hz)
    split = bool(disc.cycle_parts["split"])
    part = disc.failing_part if split else "cycle"
    breakaway_share = float(energy[_circular_distance(phase, 0.0) <= TRANSITION_WINDOW].sum())
    restick_share = math.nan
    position, near, near_ms = math.nan, "", math.nan
    if split:
        restick_share = float(energy[_circular_distance(phase, s_m) <= TRANSITION_WINDOW].sum())
        restick_share /= total
        lo, hi = disc.cycle_parts[part]["phase"]
        mask = (phase >= lo) & (phase < hi)
        weights = energy[mask]
        if weights.sum() > 0:
            position = float(np.sum(weights * (phase[mask] - lo)) / weights.sum() / (hi - lo))
            start, end = ("breakaway", "re-stick") if part == "slip" else ("re-stick", "breakaway")
            if position < EDGE_POSITION:
                near, near_ms = start, 1e3 * position * (hi - lo) * period_s
            elif position > 1.0 - EDGE_POSITION:
                near, near_ms = end, 1e3 * (1.0 - position) * (hi - lo) * period_s
        info = disc.cycle_parts[part]
        share, span = float(info["share"]), (float(lo), float(hi))
    else:
        info = disc.cycle_parts["stick"]  # the whole cycle when not split
        share, span = 1.0, (0.0, 1.0)
    carriers = [
        Carrier(name, c.share, c.error, c.measured, c.simulated)
        for name in disc.worst
        if (c := disc.components[name]).share >= MIN_COMPONENT_SHARE
    ]
    return Signature(
        error=float(disc.error),
        cycle_residual=float(disc.cycle_residual),
        slip_fraction=s_m if split else math.nan,
        period_s=period_s,
        part=part,
        part_share=share,
        part_phase=span,
        position=position,
        near=near,
        near_distance_ms=near_ms,
        breakaway_window_share=breakaway_share / total,
        restick_window_share=restick_share,
        peak_hz=float(info["peak_hz"]),
        bands=list(disc.bands),
        carriers=carriers,
    )


def _circular_distance(phase: np.ndarray, at: float) -> np.ndarray:
    """Distance (fraction of a cycle) of each phase from ``at`` around the cycle."""
    d = np.mod(phase - at, 1.0)
    return np.minimum(d, 1.0 - d)


def _part_mask(disc: Discrepancy, sig: Signature) -> np.ndarray:
    lo, hi = sig.part_phase
    return (disc.cycle_phase >= lo) & (disc.cycle_phase < hi)


# -- what it grows with ------------------------------------------------------------------
class _NoCycles(Exception):
    """The compared model segments hold no cycles to phase-average (the message says why)."""


def _compared_segments(evaluation: Evaluation) -> list[tuple[SegmentFeatures, ModelSpec]]:
    """The simulated segments pooled into the compared model cycle, with the spec each
    was simulated from."""
    if evaluation.mode == "measured":
        pairs = [
            (r.simulated, r.run.spec)
            for r in evaluation.events
            if r.simulated is not None and r.run is not None
        ]
    else:
        (run,) = evaluation.runs
        pairs = [(s, run.spec) for s in evaluation.simulated.events]
    if not pairs:
        return []
    members = {id(s) for s in pool_members([s for s, _ in pairs])}
    return [(s, spec) for s, spec in pairs if id(s) in members]


def phase_averaged_quantities(evaluation: Evaluation) -> tuple[dict[str, np.ndarray], float]:
    """The model quantities of :data:`QUANTITIES` phase-averaged over the compared cycles
    and aligned with ``evaluation.pooled``'s cycle residual, and ``reconstruction_r``.

    Each compared segment's spec is simulated again; its cycles i (slip onset
    ``cycle_start_s[i]``, period ``periods_s[i]``, on the features' grid at
    ``FEATURE_RATE_HZ``, where sample k of a segment is at time offset + k / rate and
    the cycle runs from sample onset_i to onset_i+1) are sampled at the features'
    phase points; the cycles of all segments are averaged with equal weight, which is
    how the pooled cycle weights segments (by their cycle count).

    Raises
    ------
    _NoCycles
        No compared segment carries its cycle analysis.
    """
    from groanmeter.sim import simulate

    disc = evaluation.pooled
    segments = [(s, spec) for s, spec in _compared_segments(evaluation) if s.cycle is not None]
    if not segments:
        raise _NoCycles("the compared model segments carry no cycle analysis")
    n_points = disc.cycle_phase.size
    phase = np.arange(n_points) / n_points
    sums = {k: np.zeros(n_points) for k in (*QUANTITIES, "caliper_accel")}
    n_cycles = 0
    results: dict[int, object] = {}
    for segment, spec in segments:
        key = id(spec)
        if key not in results:
            options = {"substeps": spec.substeps} if spec.solver == "fast" else {}
            results[key] = simulate(spec.system(), fs_hz=spec.fs_hz, solver=spec.solver, **options)
        result = results[key]
        cycle = segment.cycle
        offset_s = segment.start_s - cycle.start_s
        signals = {
            "slip_velocity": result.slip_velocity,
            "caliper_displacement": result.theta[:, CALIPER],
            "normal_force": result.normal_force_n,
            "caliper_accel": result.accel_g(CALIPER),
        }
        half = 0.5 / FEATURE_RATE_HZ  # onset_s is half a sample before the onset sample
        for start_s, period_s in zip(cycle.cycle_start_s, cycle.periods_s, strict=True):
            times = offset_s + start_s + half + phase * period_s
            for name, values in signals.items():
                sums[name] += np.interp(times, result.time_s, values)
            n_cycles += 1
    if n_cycles == 0:
        raise _NoCycles("the compared model segments hold no cycles")
    mean = {k: v / n_cycles for k, v in sums.items()}
    shift = int(round(disc.alignment * n_points))
    aligned = {k: np.roll(v, shift) for k, v in mean.items()}
    aligned["slip_speed"] = np.abs(aligned["slip_velocity"])
    b = aligned["caliper_displacement"]
    aligned["caliper_excursion"] = np.abs(b - b.mean())
    reconstruction_r = _pearson(aligned.pop("caliper_accel"), disc.simulated_cycle)
    return {k: aligned[k] for k in QUANTITIES}, (
        math.nan if reconstruction_r is None else reconstruction_r
    )


def _pearson(x: np.ndarray, y: np.ndarray, spread_of: np.ndarray | None = None) -> float | None:
    """Pearson r of x and y; None when x (or y) does not vary: its range at most
    :data:`MIN_RELATIVE_SPREAD` of the largest |value| of ``spread_of`` (default x)."""
    scale = float(np.max(np.abs(x if spread_of is None else spread_of))) if x.size else 0.0
    if x.size < 3 or not np.ptp(x) > MIN_RELATIVE_SPREAD * scale or not np.ptp(y) > 0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


def _correlations(
    residual: np.ndarray, quantities: dict[str, np.ndarray], mask: np.ndarray
) -> list[Correlation]:
    out = []
    for name, q in quantities.items():
        out.append(
            Correlation(
                name,
                r_part=_pearson(q[mask], residual[mask], spread_of=q),
                r_cycle=_pearson(q, residual),
            )
        )
    return out


# -- friction-term probes ---------------------------------------------------------------
def friction_terms(
    measured: Features,
    baseline: FitResult,
    quantities: dict[str, np.ndarray],
    slip: np.ndarray,
    *,
    seed: int = 0,
    map_fn: Callable = map,
) -> list[FrictionTerm]:
    """Fit each slipping friction term of :data:`TERM_QUANTITIES` (module docstring).

    ``quantities`` are the phase-averaged model quantities
    (:func:`phase_averaged_quantities`), ``slip`` the phase points where the model
    slips (its own slip: the measured one can lie elsewhere when the orbits differ).
    The control is the same fit without a term: the baseline's free values
    within / and * :data:`RECALIBRATION_RANGE` of the calibrated ones,
    :data:`TERM_BUDGET` simulations and one refinement stage; each term is that
    fit with its amplitude free too (within +-a_ref 2^:data:`TERM_MAX_OCTAVE`),
    started from the control's optimum with a = 0 and first scanned along a line of
    amplitudes (+-a_ref 2^k, k from -:data:`TERM_MAX_OCTAVE` to :data:`TERM_MAX_OCTAVE`),
    so what the term removes is not what a further calibration would remove (and never
    less than nothing). ``map_fn`` runs the control's simulations, then the terms' fits
    (one task each, serial inside).
    """
    spec, mode = baseline.spec, baseline.mode
    p = spec.params
    fn = float(np.mean(quantities["normal_force"]))
    friction_nm = p.rb * p.mu_k * fn
    bounds = {
        k: (v / RECALIBRATION_RANGE, v * RECALIBRATION_RANGE)
        for k, v in baseline.values.items()
        if v > 0
    }
    options = dict(
        mode=mode,
        budget=TERM_BUDGET,
        refine=TERM_REFINE,
        seed=seed,
        level_line=False,
        map_fn=map_fn,
    )
    try:
        control = fit(
            measured,
            spec,
            free=list(bounds),
            bounds=bounds,
            start_values={k: baseline.values[k] for k in bounds},
            **options,
        )
    except (GroanmeterError, ModelError):
        return []
    d_control = control.evaluation.pooled.cycle_difference
    probes, tasks = [], []
    serial = {**options, "map_fn": map}  # each term's fit is one task on ``map_fn``
    for name, (code, unit) in TERM_QUANTITIES.items():
        q = quantities[name][slip] if slip.any() else quantities[name]
        spread = float(np.std(q))
        if not spread > 0:
            continue
        a_ref = TERM_FRACTION * friction_nm / spread
        limit = a_ref * 2.0**TERM_MAX_OCTAVE
        probe = SlipFrictionTerm(a=0.0, q_mean=float(q.mean()), quantity=code)
        amplitude = f"{SlipFrictionTerm.name}.a"
        # a line over the amplitude first (octaves of a_ref, both signs): the good fits
        # lie in a narrow band of a, which a Sobol scan of the whole box can miss
        line = [
            {amplitude: sign * a_ref * 2.0**k}
            for k in range(-TERM_MAX_OCTAVE, TERM_MAX_OCTAVE + 1)
            for sign in (1.0, -1.0)
        ]
        probes.append((name, code, unit, amplitude))
        tasks.append(
            (
                measured,
                dataclasses.replace(spec, effects=(*spec.effects, probe)),
                dict(
                    free=[*bounds, amplitude],
                    bounds={**bounds, amplitude: (-limit, limit)},
                    starts=line,
                    start_values={**{k: control.values[k] for k in bounds}, amplitude: 0.0},
                    **serial,
                ),
            )
        )
    terms = []
    for (name, code, unit, amplitude), result in zip(probes, map_fn(_term_fit, tasks), strict=True):
        if result is None:
            continue
        a = float(result.values[amplitude])
        change = d_control - result.evaluation.pooled.cycle_difference
        terms.append(
            FrictionTerm(
                quantity=name,
                amplitude=a,
                unit=unit,
                error=float(result.error),
                control_error=float(control.error),
                reduction=1.0 - float(result.error) / control.error if control.error > 0 else 0.0,
                r=_pearson(change, d_control),
                per_mm=a / (friction_nm * p.rb) / 1000.0 if code == 1 else None,
                n_runs=result.n_evaluations,
            )
        )
    return sorted(terms, key=lambda t: -t.reduction)


def _term_fit(task: tuple[Features, ModelSpec, dict]) -> FitResult | None:
    """One friction term's fit, (measured, spec with the term, fit keywords), or None when
    the model gives no steady stick-slip (top level, so worker processes can run it)."""
    measured, spec, options = task
    try:
        return fit(measured, spec, **options)
    except (GroanmeterError, ModelError):
        return None


def _force_trend(evaluation: Evaluation) -> dict | None:
    """The events' errors against their mean measured force over their steady parts."""
    pairs = []
    for r in evaluation.events:
        m = r.measured
        if m.force_n is None or m.force_time_s is None or r.discrepancy is None:
            continue
        steady = (m.force_time_s >= m.start_s) & (m.force_time_s <= m.end_s)
        if steady.any():
            pairs.append((float(np.mean(m.force_n[steady])), r.error))
    if len(pairs) < MIN_FORCE_EVENTS:
        return None
    force, error = np.array(pairs).T
    r = _pearson(force, error)
    return None if r is None else {"r": r, "n_events": len(pairs)}
