"""What ``compare``, ``fit`` and ``diagnose`` measure the same way on a measured and a
simulated recording.

Features must not depend on the brake input: the driver's pedal is not
measured, so the start, length and energy of an event say more about the
driver than about the brake. Every feature is therefore taken over the
*steady part* of each groan event: the longest run of stick-slip cycles
whose periods stay within 10 % of their median (:func:`groanmeter.compare.cycle.steady_run`).
Per segment:

- Q1-Q4 and sqrt(Q4) of the paper (docs/model.md section 1.2) over the steady part
  (Q3 and Q4 grow with its length: reported, not compared);
- the stick-slip frequency from the cycles (1 / mean period) and from the
  spectrum: the interpolated peak of the order-1 slot at the cycle frequency
  (``analysis.spectra.find_orders`` given that fundamental);
- the amplitudes of orders 1..6 relative to the fundamental (the paper's
  orders at 76, 152, 226, ... Hz), the harmonics of the phase-averaged cycle
  (:func:`cycle_order_ratios`);
- the band-limited spectrum psi_ms(n) (paper section 3, 10 Hz bands) over
  50-500 Hz, normalized to unit sum (engine idle lies below 50 Hz);
- the breakaway share of the transition jumps (the slip-onset jump over the
  slip-onset plus re-stick jumps, :attr:`groanmeter.compare.cycle.Cycle.breakaway_share`:
  ~0.6 with the paper's friction law, near 0 with a smooth breakaway);
- mean stick and slip durations, slip fraction, the cycle-to-cycle spread
  std/mean of the period and its drift-free part, the jitter
  std(P[i+1] - P[i]) / (sqrt(2) mean P);
- the phase-averaged cycle normalized by its RMS.

The ``overall`` features pool the events whose stick-slip frequency is
within 3 % of the event with the most steady cycles (the settled tolerance
of one orbit, ``compare.cycle.SETTLED_TOLERANCE``), weighted by their number
of cycles. Events on another orbit would blur the pooled cycle, and events on
the same orbit type at other brake-force levels (each release holds its own
level; 80-94 Hz for 100-400 N below the slip line) smear the pooled band
spectrum in a way no single steady model reproduces (docs/design/diagnose.md
has what a wider tolerance cost).

Each measured event also carries its groan onset (:func:`groan_onset_index`:
where the growing groan first reaches a quarter of its steady peak, chained
back from the steady run), so a simulated release can be compared at the
same time after its own onset (``compare.simulation.aligned_features``). It is a
time, not a feature: it says when the events' steady runs lie in their
release transients.

The brake input in newtons (:func:`brake_input`): a ``force`` channel in N,
daN, kN or lbf, converted to N; else a ``pressure`` channel (bar, mbar, hPa,
Pa, kPa, MPa, psi) times a pressure-to-force gain in N/bar given by the user
(the Fn of the model's torque rb mu Fn, which counts both pad faces: 2 x
the piston area on one side; it is not in the recording). A
pressure channel without a gain, or a force channel in an unknown or empty
unit, is not taken as a force: the :class:`BrakeInput` is returned with
``usable`` False and :attr:`BrakeInput.unusable_reason` naming the channel,
its unit and what to do. Only a caller that needs the force (``fit
--forcing measured``, ``compare --forcing measured``) turns that into an
error.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from groanmeter.analysis.events import Event, default_channels, detect_events
from groanmeter.analysis.metrics import METRIC_KEYS, q_metrics
from groanmeter.analysis.spectra import Spectrum, band_mean_square, find_orders, narrowband
from groanmeter.compare.cycle import SETTLED_TOLERANCE, Cycle, phase_averaged_cycle
from groanmeter.errors import GroanmeterError, RecordingError
from groanmeter.io.recording import Recording
from groanmeter.io.units import FORCE_UNITS_N, PRESSURE_UNITS_BAR  # the one unit table

#: Orders of the stick-slip fundamental whose relative amplitudes are features.
N_ORDERS = 6
#: Frequency range of the normalized band-limited spectrum, Hz.
BAND_RANGE_HZ = (50.0, 500.0)
#: Width of one band of the band-limited spectrum, Hz (paper: m df ~ 10 Hz).
BAND_WIDTH_HZ = 10.0
#: Points per phase-averaged cycle.
CYCLE_POINTS = 200
#: Events pooled into ``overall`` are within this fraction of the leading event's frequency
#: (the settled tolerance of one orbit, compare.cycle.SETTLED_TOLERANCE).
POOL_TOLERANCE = SETTLED_TOLERANCE
#: Quantities of a channel that measures the brake's normal force.
FORCE_QUANTITIES = ("force",)
#: Quantities of a channel that measures the brake line pressure (needs a gain to be a force).
PRESSURE_QUANTITIES = ("pressure",)
#: The force history kept per event starts this long before the event, s.
FORCE_PRE_ROLL_S = 0.5
#: Groan onset (:func:`groan_onset_index`): the earliest sample of the chain of
#: samples with |x| above this fraction of the steady run's peak |x| that reaches
#: back from the steady run without a gap longer than ONSET_GAP_PERIODS periods.
ONSET_FRACTION = 0.25
ONSET_GAP_PERIODS = 2.0
#: The onset of a measured event is searched this long before its detected start, s
#: (detection starts late: its cutoff waits for the growing groan).
ONSET_SEARCH_S = 1.0
#: The measured force drives the model low-passed at this cutoff, Hz (4th-order
#: zero-phase Butterworth, :func:`lowpassed_force_n`).
MODEL_FORCE_LOWPASS_HZ = 50.0
#: Every signal is resampled to this rate before its features are taken, Hz
#: (:func:`feature_signal`), so measured and simulated records at any rate meet on one
#: sample grid.
FEATURE_RATE_HZ = 8000
#: ... after a zero-phase low-pass at this cutoff, Hz (8th-order Butterworth): the
#: stick-slip physics lies below it (orbits 20-100 Hz, the brake and caliper modes while
#: slipping 80-300 Hz), while accelerometer mount resonances (kHz) lie above.
FEATURE_LOWPASS_HZ = 1500.0
#: The narrowband spectrum of the features spans at most this much of a steady run, s:
#: its spacing is then 1 / this for every segment, so band and order arrays of events of
#: any length pool and compare bin by bin.
FEATURE_SPECTRUM_S = 2.0


@dataclass
class SegmentFeatures:
    """Features of the steady part of one event (or of a window, or pooled).

    Attributes
    ----------
    label : str
        ``"event 3"``, ``"window"`` or ``"overall"``.
    event_id : int or None
    start_s, end_s : float
        Steady part used, s from the start of the recording.
    n_cycles : int
        Stick-slip cycles in the steady part.
    q : dict
        Q1 (g), Q2 (g^2), Q3 (s), Q4 (g^2 s), sqrt_Q4 (g s^0.5) over the steady part.
    frequency_hz : float
        Stick-slip frequency 1 / mean period, Hz.
    spectral_frequency_hz : float
        Peak of the narrowband spectrum's order-1 slot at ``frequency_hz``, Hz (NaN
        when that peak is not discernible).
    order_ratios : (N_ORDERS,) array
        Amplitude of order k / amplitude of order 1 (order 1 is 1; NaN when missing).
    band_centre_hz, band_share : arrays
        Centres of the 10 Hz bands in 50-500 Hz and each band's share of
        their summed mean square (sums to 1).
    stick_s, slip_s, slip_fraction, spread, jitter : float
        Mean sticking and slipping durations (s), slip / period (-),
        std / mean of the period (-) and the cycle-to-cycle jitter (-).
    breakaway_share : float
        The slip-onset jump's share of the slip-onset and re-stick jumps (-;
        NaN without re-stick impulses).
    cycle_phase, cycle_normalized, cycle_waveform, cycle_std : arrays
        The phase-averaged cycle (0 = slip onset): normalized by its RMS,
        in the channel's unit, and its cycle-to-cycle std (unit).
    cycle_rms : float
        RMS of ``cycle_waveform`` (unit).
    cycle : Cycle or None
        The full cycle analysis (per event; None when pooled).
    spectrum : Spectrum or None
        The narrowband spectrum of the steady part (per event; None when pooled).
    onset_s : float
        Estimated groan onset, s (:func:`groan_onset_index`; NaN for windows
        and pooled features).
    force_time_s, force_n : arrays or None
        Measured normal force (N) from ``FORCE_PRE_ROLL_S`` before the event to
        its end, time in s from the start of the recording, when the
        recording has a usable brake input (:func:`brake_input`).
    """

    label: str
    event_id: int | None
    start_s: float
    end_s: float
    n_cycles: int
    q: dict[str, float]
    frequency_hz: float
    spectral_frequency_hz: float
    order_ratios: np.ndarray
    band_centre_hz: np.ndarray
    band_share: np.ndarray
    stick_s: float
    slip_s: float
    slip_fraction: float
    breakaway_share: float
    spread: float
    jitter: float
    cycle_phase: np.ndarray
    cycle_normalized: np.ndarray
    cycle_waveform: np.ndarray
    cycle_std: np.ndarray
    cycle_rms: float
    cycle: Cycle | None = field(default=None, repr=False)
    spectrum: Spectrum | None = field(default=None, repr=False)
    onset_s: float = math.nan
    force_time_s: np.ndarray | None = field(default=None, repr=False)
    force_n: np.ndarray | None = field(default=None, repr=False)

    def scalars(self) -> dict[str, float]:
        """The scalar features by name (for tables and discrepancies)."""
        out = {
            "frequency_hz": self.frequency_hz,
            "spectral_frequency_hz": self.spectral_frequency_hz,
            "stick_s": self.stick_s,
            "slip_s": self.slip_s,
            "slip_fraction": self.slip_fraction,
            "breakaway_share": self.breakaway_share,
            "spread": self.spread,
            "jitter": self.jitter,
            "cycle_rms": self.cycle_rms,
            "crest_factor": self.crest_factor,
        }
        out.update(self.q)
        return out

    @property
    def crest_factor(self) -> float:
        """Q1 / sqrt(Q2): peak-to-peak range over RMS of the steady part (-), which an
        unknown sensor gain does not change (NaN when Q2 is 0)."""
        q2 = self.q.get("Q2", math.nan)
        return self.q["Q1"] / math.sqrt(q2) if q2 > 0 else math.nan

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "event_id": self.event_id,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "n_cycles": self.n_cycles,
            "onset_s": self.onset_s,
            **self.scalars(),
            "order_ratios": self.order_ratios.tolist(),
            "band_centre_hz": self.band_centre_hz.tolist(),
            "band_share": self.band_share.tolist(),
            "cycle_phase": self.cycle_phase.tolist(),
            "cycle_normalized": self.cycle_normalized.tolist(),
            "cycle_waveform": self.cycle_waveform.tolist(),
        }


@dataclass(frozen=True)
class EventEntry:
    """One event of the recording as the features saw it: with features, or why not.

    Attributes
    ----------
    event_id : int or None
        The detection's event id (None: a window or the whole record).
    label : str
        ``"event 3"``, ``"window"`` or ``"record"``.
    kind : str
        ``"groan"``, ``"creak"``, ``"window"`` or ``"record"``.
    start_s, end_s : float
        The event's span in the recording, s.
    compared : bool
        True when the event has features (a steady stick-slip run).
    reason : str
        Why it has none, or why it is not among the pooled events ("" otherwise).
    """

    event_id: int | None
    label: str
    kind: str
    start_s: float
    end_s: float
    compared: bool
    reason: str = ""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Features:
    """Features of a recording: one :class:`SegmentFeatures` per steady groan event + pooled.

    Attributes
    ----------
    source : str
        Recording label (path or ``<memory>``).
    channel : str
    unit : str
    sample_rate_hz : float
    events : list of SegmentFeatures
        The events with features.
    overall : SegmentFeatures
        The pooled events (:func:`pool`).
    accounting : list of EventEntry
        Every event of the recording on the channel, in time order, with or
        without features, and why not.
    pooled_ids : list
        Event ids of the events pooled into ``overall``.
    brake : BrakeInput or None
        The recording's brake input (:func:`brake_input`), also when it is a
        pressure channel without a gain and so gave no force.
    """

    source: str
    channel: str
    unit: str
    sample_rate_hz: float
    events: list[SegmentFeatures]
    overall: SegmentFeatures
    accounting: list[EventEntry] = field(default_factory=list)
    pooled_ids: list[int | None] = field(default_factory=list)
    brake: BrakeInput | None = field(default=None, repr=False)

    @property
    def has_force(self) -> bool:
        """True when every event carries a measured normal force."""
        return bool(self.events) and all(e.force_n is not None for e in self.events)

    @property
    def pooled_segments(self) -> list[SegmentFeatures]:
        return [e for e in self.events if e.event_id in self.pooled_ids]

    def event(self, event_id: int) -> SegmentFeatures:
        for e in self.events:
            if e.event_id == event_id:
                return e
        entry = next((a for a in self.accounting if a.event_id == event_id), None)
        if entry is not None:
            raise GroanmeterError(
                f"{self.source}: event {event_id} has no features ({entry.reason})"
            )
        ids = ", ".join(str(e.event_id) for e in self.events) or "none"
        raise GroanmeterError(f"{self.source}: no event {event_id}; events with features: {ids}")

    def only(self, event_id: int) -> Features:
        """These features restricted to one event (it is then the pooled one)."""
        chosen = self.event(event_id)
        return dataclasses.replace(
            self,
            events=[chosen],
            overall=dataclasses.replace(chosen, label="overall", onset_s=math.nan),
            accounting=[a for a in self.accounting if a.event_id == event_id],
            pooled_ids=[event_id],
        )

    def to_dict(self) -> dict:
        return {
            "source": self.source,
            "channel": self.channel,
            "unit": self.unit,
            "sample_rate_hz": self.sample_rate_hz,
            "overall": self.overall.to_dict(),
            "events": [e.to_dict() for e in self.events],
            "accounting": [a.to_dict() for a in self.accounting],
            "pooled_ids": list(self.pooled_ids),
        }


def band_shares(spectrum: Spectrum) -> tuple[np.ndarray, np.ndarray]:
    """Centres (Hz) and normalized shares of the 10 Hz bands within :data:`BAND_RANGE_HZ`.

    The band-limited mean square psi_ms(n) (paper section 3) with fb ~ 10 Hz;
    the bands whose centre lies in 50-500 Hz, each divided by their sum.
    """
    bands = band_mean_square(spectrum, band_hz=BAND_WIDTH_HZ)
    lo, hi = BAND_RANGE_HZ
    inside = (bands.centre_hz >= lo) & (bands.centre_hz < hi)
    share = bands.mean_square[inside]
    total = float(share.sum())
    return bands.centre_hz[inside], share / total if total > 0 else share


def groan_onset_index(x: np.ndarray, steady: slice, period_samples: float) -> int:
    """Index of the groan onset in ``x`` before the steady run ``x[steady]``.

    The chain of samples with |x| > :data:`ONSET_FRACTION` x max |x[steady]|
    reaching back from the steady run's start with no gap longer than
    :data:`ONSET_GAP_PERIODS` periods (``period_samples`` samples): its
    earliest sample. The same rule on a measured event and on a simulated
    release puts the steady runs at comparable times after the onset, where
    the growing groan first stands clear of the background (a quarter of
    its peak, above engine idle and noise).
    """
    first = steady.start
    peak = float(np.max(np.abs(x[steady])))
    chain = np.append(np.flatnonzero(np.abs(x[:first]) > ONSET_FRACTION * peak), first)
    breaks = np.flatnonzero(np.diff(chain) > ONSET_GAP_PERIODS * period_samples)
    return int(chain[breaks[-1] + 1] if breaks.size else chain[0])


def cycle_order_ratios(waveform: np.ndarray, n_orders: int = N_ORDERS) -> np.ndarray:
    """Amplitudes of orders 1..``n_orders`` over order 1: the harmonics of the
    phase-averaged cycle (NaN when order 1 vanishes).

    The average over the cycles is time-synchronous: what is not locked to the
    stick-slip period (engine idle at 22-28 Hz and its orders, noise) averages
    out, where a narrowband spectrum's peaks near k f0 would take an idle order
    lying within a bin or two for the groan's (a groan near idle, or near one of
    idle's orders, is common) and a search for the spectrum's own fundamental
    can lock onto idle's series.
    """
    harmonics = np.abs(np.fft.rfft(np.asarray(waveform, dtype=float)))[1 : n_orders + 1]
    if harmonics.size < n_orders or not harmonics[0] > 0:
        return np.full(n_orders, np.nan)
    return harmonics / harmonics[0]


def feature_signal(x: np.ndarray, fs_hz: float) -> np.ndarray:
    """``x`` resampled to :data:`FEATURE_RATE_HZ` and low-passed at :data:`FEATURE_LOWPASS_HZ`.

    Polyphase resampling (its FIR anti-alias filter, ``scipy.signal.resample_poly``,
    designed once per ratio: :func:`_resample_filter`), then an 8th-order zero-phase
    Butterworth: what the features see does not depend on the record's sample rate
    or on sensor content above the stick-slip band.
    """
    from fractions import Fraction

    from scipy.signal import resample_poly

    x = np.asarray(x, dtype=float)
    ratio = Fraction(FEATURE_RATE_HZ / float(fs_hz)).limit_denominator(2000)
    if ratio != 1:
        up, down = ratio.numerator, ratio.denominator
        x = resample_poly(x, up, down, window=_resample_filter(up, down))
    if x.size < 30:
        raise GroanmeterError(f"a segment of {x.size} samples at {FEATURE_RATE_HZ} Hz is too short")
    return zero_phase_lowpass(x, 8, FEATURE_LOWPASS_HZ, FEATURE_RATE_HZ)


def zero_phase_lowpass(x: np.ndarray, order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """``scipy.signal.sosfiltfilt`` of a Butterworth low-pass (odd padding of 3 x
    taps), its sections and initial state designed once per setting.

    ``sosfiltfilt`` solves for the initial state on every call, half of its time
    on the short segments a fit filters (2.6 s of a 55 s diagnose); the result is
    the same to the bit (tests/test_features.py).
    """
    from scipy.signal import sosfilt, sosfiltfilt

    sos, zi, edge = _butter_design(order, float(cutoff_hz), float(fs_hz))
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size <= edge:
        return sosfiltfilt(sos, x)  # scipy's own checks and errors
    ext = np.concatenate((2 * x[:1] - x[edge:0:-1], x, 2 * x[-1:] - x[-2 : -(edge + 2) : -1]))
    y, _ = sosfilt(sos, ext, zi=zi * ext[0])
    y, _ = sosfilt(sos, y[::-1], zi=zi * y[-1])
    return y[::-1][edge:-edge]


@functools.lru_cache(maxsize=32)
def _resample_filter(up: int, down: int) -> np.ndarray:
    """The anti-alias FIR that ``resample_poly(x, up, down)`` designs on every call
    (coprime ``up``/``down``; its default Kaiser window, beta 5): the same taps, so the
    same output to the bit (tests/test_features.py), without redesigning them for each
    segment of a fit (4.7 s of a 167 s diagnose on one core)."""
    from scipy.signal import firwin

    max_rate = max(up, down)
    taps = firwin(2 * 10 * max_rate + 1, 1.0 / max_rate, window=("kaiser", 5.0))
    taps.setflags(write=False)  # shared by every call: resample_poly copies it
    return taps


@functools.lru_cache(maxsize=32)
def _butter_design(order: int, cutoff_hz: float, fs_hz: float):
    """A Butterworth low-pass as second-order sections, their steady initial state
    per unit input and sosfiltfilt's default pad length."""
    from scipy.signal import butter, sosfilt_zi

    sos = butter(order, cutoff_hz, fs=fs_hz, output="sos")
    n_taps = 2 * sos.shape[0] + 1 - min(int(np.sum(sos[:, 2] == 0)), int(np.sum(sos[:, 5] == 0)))
    return sos, sosfilt_zi(sos), 3 * n_taps


def segment_features(
    x: np.ndarray,
    fs_hz: float,
    *,
    offset_s: float = 0.0,
    label: str = "window",
    event_id: int | None = None,
    unit: str = "g",
) -> SegmentFeatures:
    """Features of the steady part of one record ``x`` (see the module docstring).

    Parameters
    ----------
    x : (N,) array
        Caliper acceleration over an event or window, in ``unit``.
    fs_hz : float
        Sample rate, Hz.
    offset_s : float
        Time of ``x[0]`` in the recording, s.
    label, event_id :
        Carried into the result.
    unit : str
        The channel's unit (for the spectrum).

    Raises
    ------
    GroanmeterError
        Fewer than 3 steady stick-slip cycles.
    """
    x = feature_signal(x, fs_hz)
    fs_hz = float(FEATURE_RATE_HZ)
    cycle = phase_averaged_cycle(x, fs_hz, n_points=CYCLE_POINTS)
    first = int(round(cycle.start_s * fs_hz + 0.5))
    last = int(round(cycle.end_s * fs_hz + 0.5))
    steady = x[first:last]
    n_spectrum = int(round(FEATURE_SPECTRUM_S * fs_hz))
    middle = max(0, (steady.size - n_spectrum) // 2)
    spectrum = narrowband(
        steady[middle : middle + n_spectrum],
        fs_hz,
        resolution_hz=1.0 / FEATURE_SPECTRUM_S,
        unit=unit,
        channel=label,
        start_s=offset_s + (first + middle) / fs_hz,
    )
    f_cycle = cycle.frequency_hz
    order_1 = find_orders(spectrum, n_orders=1, n_score=1, fundamental_hz=f_cycle).orders[0]
    centres, shares = band_shares(spectrum)
    q = q_metrics(steady, fs_hz)
    return SegmentFeatures(
        label=label,
        event_id=event_id,
        start_s=offset_s + cycle.start_s,
        end_s=offset_s + cycle.end_s,
        n_cycles=cycle.n_cycles,
        q={k: float(q[k]) for k in METRIC_KEYS},
        frequency_hz=f_cycle,
        spectral_frequency_hz=float(order_1.frequency_hz) if order_1.discernible else math.nan,
        order_ratios=cycle_order_ratios(cycle.waveform),
        band_centre_hz=centres,
        band_share=shares,
        stick_s=cycle.mean_stick_s,
        slip_s=cycle.mean_slip_s,
        slip_fraction=cycle.slip_fraction,
        breakaway_share=cycle.breakaway_share,
        spread=cycle.spread,
        jitter=cycle.jitter,
        cycle_phase=cycle.phase,
        cycle_normalized=cycle.normalized,
        cycle_waveform=cycle.waveform,
        cycle_std=cycle.std,
        cycle_rms=cycle.rms,
        cycle=cycle,
        spectrum=spectrum,
    )


def _weighted(values: Sequence[float], weights: np.ndarray) -> float:
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    return float(np.sum(v[ok] * weights[ok]) / np.sum(weights[ok])) if ok.any() else float("nan")


def pool_members(segments: Sequence[SegmentFeatures]) -> list[SegmentFeatures]:
    """The segments :func:`pool` pools: those within :data:`POOL_TOLERANCE` of the
    frequency of the one with the most cycles (the leading orbit)."""
    if not segments:
        raise GroanmeterError("no steady groan events to pool")
    lead = max(segments, key=lambda s: s.n_cycles)
    return [
        s
        for s in segments
        if abs(s.frequency_hz - lead.frequency_hz) <= POOL_TOLERANCE * lead.frequency_hz
    ]


def pool(segments: Sequence[SegmentFeatures]) -> SegmentFeatures:
    """The ``overall`` features: events on the leading orbit, weighted by cycle count."""
    chosen = pool_members(segments)
    lead = max(chosen, key=lambda s: s.n_cycles)
    if len(chosen) == 1:
        return dataclasses.replace(chosen[0], label="overall", onset_s=math.nan)
    w = np.array([s.n_cycles for s in chosen], dtype=float)
    mean = lambda name: _weighted([getattr(s, name) for s in chosen], w)  # noqa: E731

    def mean_array(name: str) -> np.ndarray:
        stack = np.array([getattr(s, name) for s in chosen])
        ok = np.isfinite(stack)
        total = np.sum(np.where(ok, w[:, None], 0.0), axis=0)
        summed = np.sum(np.where(ok, stack * w[:, None], 0.0), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, summed / np.maximum(total, 1e-300), np.nan)

    waveform = mean_array("cycle_waveform")
    normalized = mean_array("cycle_normalized")
    normalized = normalized / np.sqrt(np.mean(normalized**2))
    shares = mean_array("band_share")
    return SegmentFeatures(
        label="overall",
        event_id=None,
        start_s=min(s.start_s for s in chosen),
        end_s=max(s.end_s for s in chosen),
        n_cycles=int(w.sum()),
        q={k: _weighted([s.q[k] for s in chosen], w) for k in METRIC_KEYS},
        frequency_hz=mean("frequency_hz"),
        spectral_frequency_hz=mean("spectral_frequency_hz"),
        order_ratios=mean_array("order_ratios"),
        band_centre_hz=lead.band_centre_hz,
        band_share=shares / shares.sum(),
        stick_s=mean("stick_s"),
        slip_s=mean("slip_s"),
        slip_fraction=mean("slip_fraction"),
        breakaway_share=mean("breakaway_share"),
        spread=mean("spread"),
        jitter=mean("jitter"),
        cycle_phase=lead.cycle_phase,
        cycle_normalized=normalized,
        cycle_waveform=waveform,
        cycle_std=mean_array("cycle_std"),
        cycle_rms=float(np.sqrt(np.mean(waveform**2))),
    )


def force_channel(recording: Recording, quantities: Sequence[str] = FORCE_QUANTITIES) -> str | None:
    """Name of the first channel whose quantity is one of ``quantities``, or None.

    The channel as stored, in its own unit: for the normal force in N use
    :func:`brake_input`.
    """
    for c in recording.channels:
        if c.quantity in quantities:
            return c.name
    return None


def _unit_key(unit: str) -> str:
    return unit.strip().replace(" ", "").lower()


def _known(table: dict[str, float]) -> str:
    spelled = {"n": "N", "dan": "daN", "kn": "kN", "hpa": "hPa", "pa": "Pa", "kpa": "kPa"}
    return ", ".join(spelled.get(k, "MPa" if k == "mpa" else k) for k in table)


def check_pressure_gain(pressure_gain_n_per_bar: float | None) -> float | None:
    """The gain as a float, None when not given; GroanmeterError unless finite and > 0."""
    if pressure_gain_n_per_bar is None:
        return None
    gain = float(pressure_gain_n_per_bar)
    if not (math.isfinite(gain) and gain > 0):
        raise GroanmeterError(f"{pressure_gain_n_per_bar=} must be a finite number > 0 (N/bar)")
    return gain


@dataclass(frozen=True)
class BrakeInput:
    """The channel that measures the brake input, and how it becomes the normal force in N.

    Attributes
    ----------
    channel : str
        Channel name.
    quantity : str
        ``"force"`` or ``"pressure"``.
    unit : str
        The channel's unit (``N``, ``kN``, ``bar``, ``kPa``...).
    n_per_unit : float or None
        Normal force in N per unit of the channel; None when the channel gives
        no force: a pressure channel without a pressure-to-force gain, or a
        force channel in a unit that is not a force unit (:attr:`unusable_reason`).
    pressure_gain_n_per_bar : float or None
        The pressure-to-force gain of a pressure channel, N/bar.
    """

    channel: str
    quantity: str
    unit: str
    n_per_unit: float | None
    pressure_gain_n_per_bar: float | None = None

    @property
    def usable(self) -> bool:
        """True when the channel gives a normal force (a force, or a pressure with a gain)."""
        return self.n_per_unit is not None

    def describe(self) -> str:
        """The brake input in words, e.g. ``brake-pressure channel 'p' (kPa, 400 N/bar)``."""
        what = "force" if self.quantity == "force" else "brake-pressure"
        gain = self.pressure_gain_n_per_bar
        per_bar = "" if gain is None else f", {gain:g} N/bar"
        return f"{what} channel {self.channel!r} ({self.unit or 'no unit'}{per_bar})"

    @property
    def unusable_reason(self) -> str:
        """Why the channel gave no force, naming channel and unit, with what to do; ""
        when usable.

        A pressure channel without a gain: pass ``--pressure-gain``. A force
        channel in an unknown or empty unit: it is not a force in N until its
        unit is one of :data:`FORCE_UNITS_N`.
        """
        if self.usable:
            return ""
        if self.quantity == "force":
            return (
                f"the recording's force channel {self.channel!r} has unit {self.unit!r}, "
                f"not a force unit ({_known(FORCE_UNITS_N)}), so it is not used as the "
                "normal force; give the channel one of these units to drive the model with it"
            )
        return (
            f"the recording has a brake-pressure channel {self.channel!r} "
            f"({self.unit or 'no unit'}) but no pressure-to-force gain: give the gain in N/bar "
            "to drive the model with it"
        )

    def read_force_n(
        self, recording: Recording, start: int = 0, stop: int | None = None
    ) -> np.ndarray:
        """Normal force in N over samples ``[start, stop)`` of ``recording``.

        Raises
        ------
        GroanmeterError
            The channel gives no force (:attr:`unusable_reason`).
        """
        if self.n_per_unit is None:
            raise GroanmeterError(self.unusable_reason)
        x = recording.read(self.channel, start, stop)
        return x if self.n_per_unit == 1.0 else x * self.n_per_unit

    def to_dict(self) -> dict:
        return {
            "channel": self.channel,
            "quantity": self.quantity,
            "unit": self.unit,
            "n_per_unit": self.n_per_unit,
            "pressure_gain_n_per_bar": self.pressure_gain_n_per_bar,
            "usable": self.usable,
        }


def lowpassed_force_n(
    force_n: np.ndarray, fs_hz: float, cutoff_hz: float = MODEL_FORCE_LOWPASS_HZ, order: int = 4
) -> np.ndarray:
    """The measured force low-passed (zero-phase Butterworth of ``order``) for the model.

    The driver's pedal moves the force within tens of milliseconds at the
    fastest (a re-application over 50 ms has little above 40 Hz), while the
    sensor adds broadband noise. Fed to the model unfiltered, that noise
    decides which of the coexisting stick-slip orbits a release reaches
    (measured in docs/design/compare.md).
    """
    return zero_phase_lowpass(np.asarray(force_n, dtype=float), order, cutoff_hz, fs_hz)


def brake_input(
    recording: Recording, *, pressure_gain_n_per_bar: float | None = None
) -> BrakeInput | None:
    """The recording's brake input: the one place that says how it becomes N.

    The first ``force`` channel, its unit converted to N (N, daN, kN, lbf);
    without one, the first ``pressure`` channel, its unit converted to bar
    (bar, mbar, hPa, Pa, kPa, MPa, psi) and multiplied by
    ``pressure_gain_n_per_bar``. A force channel in another (or no) unit, and
    a pressure channel without a gain, are returned with ``usable`` False
    (:attr:`BrakeInput.unusable_reason` says why): most uses do not need the
    force, so this is not an error. A gain is ignored when there is a force
    channel, usable or not.

    Parameters
    ----------
    recording : Recording
    pressure_gain_n_per_bar : float, optional
        The model's normal force per bar of line pressure, N/bar. The brake
        torque is rb mu Fn (eq. 6), so Fn counts both pad faces: 2 x the
        piston area on one side x 1e5 Pa/bar (one 20 cm^2 piston of a floating
        caliper: 2 x 2e-3 m^2 x 1e5 Pa = 400 N/bar).

    Returns
    -------
    BrakeInput or None
        None when the recording has neither a force nor a pressure channel.

    Raises
    ------
    GroanmeterError
        A gain that is not a finite number > 0.
    RecordingError
        A pressure channel with a gain in a unit not listed above (the user
        asked for it to be the force; the message names the channel and the
        unit).
    """
    gain = check_pressure_gain(pressure_gain_n_per_bar)
    name = force_channel(recording, FORCE_QUANTITIES)
    if name is not None:
        info = recording.channel(name)
        # None (not usable) for an unknown or empty unit: BrakeInput.unusable_reason
        return BrakeInput(info.name, "force", info.unit, FORCE_UNITS_N.get(_unit_key(info.unit)))
    name = force_channel(recording, PRESSURE_QUANTITIES)
    if name is None:
        return None
    info = recording.channel(name)
    if gain is None:
        return BrakeInput(info.name, "pressure", info.unit, None)
    bar_per_unit = PRESSURE_UNITS_BAR.get(_unit_key(info.unit))
    if bar_per_unit is None or info.unit.strip() == "mPa":
        raise RecordingError(
            recording.path,
            f"brake-pressure channel {info.name!r}: unit {info.unit!r} is not a pressure "
            f"unit ({_known(PRESSURE_UNITS_BAR)})",
        )
    return BrakeInput(info.name, "pressure", info.unit, gain * bar_per_unit, gain)


def brake_force_n(
    recording: Recording, *, pressure_gain_n_per_bar: float | None = None
) -> tuple[str, np.ndarray] | None:
    """``(channel, normal force in N over the whole record)`` of :func:`brake_input`, or
    None when the recording has no usable brake input (none, a pressure without a gain, or
    a force channel in an unknown unit)."""
    brake = brake_input(recording, pressure_gain_n_per_bar=pressure_gain_n_per_bar)
    if brake is None or not brake.usable:
        return None
    return brake.channel, brake.read_force_n(recording)


def _event_onset_s(
    recording: Recording, channel: str, seg: SegmentFeatures, earliest_s: float
) -> float:
    """Groan onset of a measured event (:func:`groan_onset_index`), searched from
    :data:`ONSET_SEARCH_S` before its steady run, not before ``earliest_s``."""
    fs = recording.sample_rate_hz
    first = recording.seconds_to_index(max(earliest_s, seg.start_s - ONSET_SEARCH_S))
    x = feature_signal(recording.read(channel, first, recording.seconds_to_index(seg.end_s)), fs)
    start = int(round((seg.start_s - first / fs) * FEATURE_RATE_HZ))
    index = groan_onset_index(x, slice(start, x.size), FEATURE_RATE_HZ / seg.frequency_hz)
    return first / fs + index / FEATURE_RATE_HZ


#: A record without detected events groans throughout (:func:`_groans_throughout`) when
#: its steady stick-slip run holds this many cycles, spans this share of the record, and
#: its jumps stand this many times above the noise of the signal's first difference.
THROUGHOUT_CYCLES, THROUGHOUT_SHARE, THROUGHOUT_JUMP_SNR = 10, 0.5, 8.0


def _groans_throughout(recording: Recording, channel: str) -> bool:
    """True when the whole record is one steady stick-slip train (a simulation, or a
    measurement started inside a groan): detection's noise-floor guard finds no event
    there, because there is no quiet reference. Engine idle and noise do not pass."""
    x = feature_signal(recording.read(channel), recording.sample_rate_hz)
    try:
        cycle = phase_averaged_cycle(x, float(FEATURE_RATE_HZ), n_points=CYCLE_POINTS)
    except GroanmeterError:
        return False
    if cycle.n_cycles < THROUGHOUT_CYCLES:
        return False
    if cycle.end_s - cycle.start_s < THROUGHOUT_SHARE * x.size / FEATURE_RATE_HZ:
        return False
    difference = np.diff(x)
    noise = 1.4826 * float(np.median(np.abs(difference - np.median(difference))))
    jumps = np.concatenate([cycle.impulses.jump_slip, cycle.impulses.jump_restick])
    jumps = jumps[np.isfinite(jumps)]
    return bool(jumps.size) and float(np.median(jumps)) > THROUGHOUT_JUMP_SNR * max(noise, 1e-300)


def extract_features(
    recording: Recording,
    *,
    channel: str = "caliper",
    events: Sequence[Event] | None = None,
    window: tuple[float, float] | None = None,
    simulated: bool = False,
    pressure_gain_n_per_bar: float | None = None,
) -> Features:
    """Features of the steady groan in ``recording`` (see the module docstring).

    Parameters
    ----------
    recording : Recording
        Measured or simulated (``SimResult.to_recording()``).
    channel : str
        The acceleration channel to analyse (caliper tangential, g).
    events : sequence of Event, optional
        Events to analyse; default ``detect_events`` on ``channel``: its groans
        get features, its creaks are accounted for (:class:`EventEntry`).
    window : (start_s, end_s), optional
        Analyse this one window instead of events (e.g. a simulation after
        its transient).
    simulated : bool
        The model's side: when detection finds no event at all, the whole
        record is one segment (a simulation that groans throughout has no
        quiet reference for detection's noise-floor guard); creaks alone are
        no groan. A measurement without detected groans is one segment only
        when it groans throughout (:func:`_groans_throughout`).
    pressure_gain_n_per_bar : float, optional
        Normal force per bar of a brake-pressure channel, N/bar
        (:func:`brake_input`); without it a pressure channel gives no force.

    Raises
    ------
    RecordingError
        Unknown channel; a pressure channel with a gain in an unknown unit
        (a force channel in an unknown unit gives ``brake.usable`` False).
    GroanmeterError
        No groan event, or none with at least 3 steady stick-slip cycles; a
        gain not > 0.
    """
    info = recording.channel(channel)
    brake = brake_input(recording, pressure_gain_n_per_bar=pressure_gain_n_per_bar)
    fs = recording.sample_rate_hz
    # (label, event id, kind, start s, end s, why it has no features or "")
    spans: list[tuple[str, int | None, str, float, float, str]] = []
    if window is not None:
        spans = [("window", None, "window", float(window[0]), float(window[1]), "")]
    else:
        if events is None:
            # the default channels, so the events carry detect's ids (one id per event)
            channels = default_channels(recording)
            if info.name not in channels:
                channels.append(info.name)
            events = detect_events(recording, channels).events_on(info.name)
        for e in sorted(events, key=lambda e: e.start_s):
            why = "" if e.kind == "groan" else "a creak (one or two impulses), not stick-slip"
            spans.append((f"event {e.id}", e.id, e.kind, e.start_s, e.end_s, why))
        if not any(kind == "groan" for _, _, kind, *_ in spans) and (
            (simulated and not spans) or _groans_throughout(recording, info.name)
        ):
            spans = [("record", None, "record", 0.0, recording.duration_s, "")]
    if not any(not why for *_, why in spans):
        found = f" (only {len(spans)} creak(s))" if spans else ""
        raise GroanmeterError(
            f"{recording.label}: no groan on channel {info.name!r}{found}: nothing to compare"
        )
    segments, accounting = [], []
    previous_end_s = 0.0
    for label, event_id, kind, start_s, end_s, why in spans:
        if why:
            accounting.append(EventEntry(event_id, label, kind, start_s, end_s, False, why))
            continue
        first, last = recording.seconds_to_index(start_s), recording.seconds_to_index(end_s)
        x = recording.read(info.name, first, last)
        try:
            seg = segment_features(
                x, fs, offset_s=first / fs, label=label, event_id=event_id, unit=info.unit
            )
        except GroanmeterError as exc:
            accounting.append(EventEntry(event_id, label, kind, start_s, end_s, False, str(exc)))
            continue
        if event_id is not None:
            seg.onset_s = _event_onset_s(recording, info.name, seg, previous_end_s)
        previous_end_s = end_s
        if brake is not None and brake.usable:
            f0 = recording.seconds_to_index(start_s - FORCE_PRE_ROLL_S)
            seg.force_n = brake.read_force_n(recording, f0, last)
            seg.force_time_s = (f0 + np.arange(seg.force_n.size)) / fs
        segments.append(seg)
        accounting.append(EventEntry(event_id, label, kind, start_s, end_s, True))
    if not segments:
        why = "; ".join(f"{a.label}: {a.reason}" for a in accounting)
        raise GroanmeterError(
            f"{recording.label}: no steady stick-slip cycles on {info.name!r} ({why})"
        )
    members = pool_members(segments)
    pooled_hz = members[0].frequency_hz if len(members) == 1 else pool(members).frequency_hz
    member_ids = {id(m) for m in members}
    for i, entry in enumerate(accounting):
        seg = next((s for s in segments if s.label == entry.label), None)
        if seg is not None and id(seg) not in member_ids:
            accounting[i] = dataclasses.replace(
                entry,
                reason=f"on another orbit ({seg.frequency_hz:.1f} Hz; the pooled events "
                f"are at {pooled_hz:.1f} Hz)",
            )
    return Features(
        source=recording.label,
        channel=info.name,
        unit=info.unit,
        sample_rate_hz=fs,
        events=segments,
        overall=pool(members),
        accounting=accounting,
        pooled_ids=[m.event_id for m in members],
        brake=brake,
    )
