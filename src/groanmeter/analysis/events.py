"""Groan and creak events: significant spikes, impulses and their grouping.

The paper (section 3, Table 1 and the definition of Q3) calls an
acceleration sample a *significant spike* when its magnitude exceeds a cutoff
of about 12.5 % of the steady-groan peak-to-peak range (strut +-0.25 g,
caliper +-0.5 g); an event runs from its first to its last significant spike.
Short *creak* events are one or two impulses and a decay; sustained *groan*
events repeat the stick-slip impulse at a steady rate (about 75-76 Hz).

Detection, per channel (:func:`detect_events`):

1. **Cutoff.** ``cutoff`` given (physical units) is used as is. Otherwise
   ``cutoff = cutoff_fraction * reference_range`` (default fraction 0.125).
   The reference range is given, or found automatically: the record is cut
   into windows of :data:`WINDOW_S` (50 ms); the reference is the
   :data:`REFERENCE_RANK`-th largest window peak-to-peak range (a robust
   maximum: 0.25 s worth of windows must reach it), which for a record with
   groan is the steady-groan peak-to-peak. The automatic cutoff is guarded by
   the record's own background (:func:`noise_guard`): the largest |x| of
   each window is collected too, the background windows are found from the
   quietest ones up (so groan may fill up to 90 % of the record), the upper
   tail of their peaks is fitted (exponential above its 90th percentile) and
   the guard is the level the background alone exceeds less than once per
   :data:`FALSE_ALARM_INTERVAL_S` (10 h) of record; the cutoff is never
   below it. A record without groan (engine idle, white, pink or brown
   noise, an idling car's microphone) therefore gives no events
   (docs/design/analysis.md has the measured false alarms); a record that groans
   from start to end looks like background (give ``cutoff`` or
   ``reference_range`` for it).
2. **Spikes and events.** Samples with ``|x| > cutoff`` are spikes; spikes
   less than ``max_gap_s`` (default 0.15 s, about 11 stick-slip cycles at
   76 Hz) apart belong to one event. Start and end are the first and last
   spike (Q3 of the paper).
3. **Impulses** (one per stick-slip cycle). Candidates are the local extrema
   beyond the cutoff with the polarity of the event's largest spike. In time
   order a candidate closer than ``impulse_spacing_s`` (default 6 ms) to the
   last impulse replaces it when larger; a later one that follows a quiet
   gap (no candidate for ``impulse_spacing_s``) is a new impulse when it
   reaches ``impulse_ratio`` (default 0.7) of the previous such onset, so a
   breakaway slip larger than the rest does not hide them; a later one
   while the signal still rings is a new impulse when it reaches
   ``impulse_ratio`` of the last impulse, otherwise it is that impulse's
   decay (:func:`find_impulses`).
4. **Kind** by the stick-slip train (:func:`classify`): the train's
   fundamental period P is the best-scoring cycle length over the impulse
   times, a cycle being allowed one extra impulse of the same polarity (the
   model's caliper shows a re-stick jump in some cycles, docs/design/analysis.md);
   ``groan`` when the event holds a run of at least
   :data:`GROAN_SUSTAINED_CYCLES` consecutive cycles at P (within
   :data:`PERIOD_TOLERANCE`), or shorter runs of at least
   :data:`GROAN_MIN_CYCLES` cycles covering :data:`GROAN_MIN_COVERAGE` of
   its impulse span, and its impulses are not a free decay (each smaller
   than the last); otherwise ``creak`` (one or two impulses and a decay).
   A groan's ``impulse_rate_hz`` is the stick-slip fundamental, 1 / P fitted
   over its longest run of cycles.
5. **One event over channels.** Detections of different channels that
   overlap or come within ``max_gap_s`` of each other are one event with one
   id (:func:`merge_events`), holding each channel's detection.

Everything is computed block by block (``Recording.blocks``) in two passes
(statistics, then spikes), so a 1 h record is never loaded whole; the result
is identical to processing the whole array at once (block boundaries are
carried exactly).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np

from groanmeter.analysis.filters import bandpass_blocks
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import DEFAULT_BLOCK_SAMPLES, Recording

#: Quantities detected by default (sensors that see groan).
DETECT_QUANTITIES = ("acceleration", "sound_pressure")

#: Default cutoff as a fraction of the reference peak-to-peak range (paper: ~12.5 %).
CUTOFF_FRACTION = 0.125

#: Spikes closer than this (s) belong to one event.
MAX_GAP_S = 0.15

#: Extrema closer than this (s) to an impulse belong to it.
IMPULSE_SPACING_S = 0.006

#: A later extremum is a new impulse if it reaches this fraction of the last impulse.
IMPULSE_RATIO = 0.7

#: Window (s) for the peak-to-peak statistics behind the automatic cutoff.
WINDOW_S = 0.05

#: The reference range is the k-th largest window range, k = 0.25 s / WINDOW_S.
REFERENCE_RANK = 5

#: Record time per expected false alarm of the noise guard, s (1 per 10 h: far below 1 per
#: 10 min, so a 10 min noise record gives an event with probability below 2 %).
FALSE_ALARM_INTERVAL_S = 36000.0

#: The background starts with windows up to this many spreads (q10 - q02 of the window
#: peaks) above the quietest tenth.
BACKGROUND_SPREADS = 10.0

#: Smallest spread of the quietest windows, relative to q10 (quantized, narrow backgrounds).
MIN_SPREAD = 0.01

#: Share of the background windows, the largest, whose peaks give the tail's scale.
TAIL_FRACTION = 0.1

#: Fewest windows in the tail fit (short records).
TAIL_MIN_WINDOWS = 5

#: Relative tolerance of one stick-slip cycle about the train's period.
PERIOD_TOLERANCE = 0.12

#: Minimum number of consecutive cycles (3 impulses) of a groan's train.
GROAN_MIN_CYCLES = 2

#: Minimum share of the impulse span that the periodic runs cover for a groan.
GROAN_MIN_COVERAGE = 0.6

#: A run of this many consecutive cycles is a sustained train (a groan) on its own.
GROAN_SUSTAINED_CYCLES = 8

#: Longest stick-slip period searched, s (a longer one is split by max_gap_s anyway).
MAX_PERIOD_S = 0.15

#: Near-best periods: the shortest period scoring at least this share of the best
#: is the fundamental (a jittery train scores a little better at a slightly longer P).
PERIOD_SCORE_SHARE = 0.8

Kind = Literal["creak", "groan"]

#: Scalar fields of an event (``Event.to_dict`` keys without the impulse times),
#: the columns of event tables (``detect --csv`` adds ``unit``; batch's events table).
EVENT_FIELDS = (
    "id",
    "channel",
    "kind",
    "start_s",
    "end_s",
    "duration_s",
    "n_impulses",
    "impulse_rate_hz",
    "peak_abs",
)


@dataclass(frozen=True)
class Event:
    """One creak or groan event: one brake release, seen on one or more channels.

    An event of a :class:`Detection` is the union of the channel detections
    that overlap in time or come within ``max_gap_s`` of each other
    (:func:`merge_events`); its ``detections`` are those per-channel events,
    each carrying the same ``id``. Its kind, impulses, rate and peak are
    those of its :attr:`lead` detection (a groan before a creak, then the
    one with the most impulses).

    Attributes
    ----------
    id : int
        1-based number of the event over the whole record, in start order;
        the one id every command (detect, metrics, spectrum, waterfall, plot,
        compare, batch) uses for it.
    channel : str
        Channel it was detected on; for an event seen on several channels
        their names joined by ``+`` in detection order (``"strut+caliper"``).
    start_s, end_s : float
        Time of the first and last significant spike, s (paper Q3); the
        earliest start and latest end over the channels.
    n_impulses : int
        Stick-slip impulses counted in the event.
    kind : "creak" or "groan"
    impulse_times_s : tuple of float
        Time of each impulse peak, s.
    impulse_rate_hz : float or None
        Stick-slip repetition rate (Hz) for groans (see :func:`classify`),
        None for creaks.
    peak_abs : float
        Largest ``|x|`` in the event, physical units of the (lead) channel.
    detections : tuple of Event
        The per-channel events (empty for a per-channel event itself).
    """

    id: int
    channel: str
    start_s: float
    end_s: float
    n_impulses: int
    kind: Kind
    impulse_times_s: tuple[float, ...] = field(repr=False)
    impulse_rate_hz: float | None
    peak_abs: float
    detections: tuple[Event, ...] = field(default=(), repr=False)

    @property
    def duration_s(self) -> float:
        """Event length ``end_s - start_s`` in s (the paper's Q3)."""
        return self.end_s - self.start_s

    @property
    def channels(self) -> tuple[str, ...]:
        """Names of the channels the event was detected on, in detection order."""
        if self.detections:
            return tuple(dict.fromkeys(d.channel for d in self.detections))
        return tuple(self.channel.split("+"))

    @property
    def lead(self) -> Event:
        """The detection whose kind, impulses and rate the event carries (itself if none)."""
        if not self.detections:
            return self
        return max(self.detections, key=_lead_key)

    def on(self, channel: str) -> list[Event]:
        """The event's detections on ``channel`` (case-insensitive name), in time order.

        An event without per-channel detections (read from an older JSON)
        is its own detection on each of its channels.
        """
        name = channel.lower()
        return [d for d in self.detections or (self,) if name in d.channel.lower().split("+")]

    def to_dict(self) -> dict:
        """JSON-able dict: the fields, ``duration_s``, and ``detections`` (nested dicts)."""
        d = {
            "id": self.id,
            "channel": self.channel,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "n_impulses": self.n_impulses,
            "kind": self.kind,
            "impulse_times_s": list(self.impulse_times_s),
            "impulse_rate_hz": self.impulse_rate_hz,
            "peak_abs": self.peak_abs,
            "duration_s": self.duration_s,
        }
        if self.detections:
            d["detections"] = [x.to_dict() for x in self.detections]
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> Event:
        if not isinstance(d, Mapping) or d.get("kind") not in ("creak", "groan"):
            raise GroanmeterError(f"invalid event {d!r}: kind must be 'creak' or 'groan'")
        try:
            rate = d.get("impulse_rate_hz")
            return cls(
                id=int(d["id"]),
                channel=str(d["channel"]),
                start_s=float(d["start_s"]),
                end_s=float(d["end_s"]),
                n_impulses=int(d["n_impulses"]),
                kind=str(d["kind"]),
                impulse_times_s=tuple(float(t) for t in d.get("impulse_times_s", ())),
                impulse_rate_hz=None if rate is None else float(rate),
                peak_abs=float(d["peak_abs"]),
                detections=tuple(cls.from_dict(x) for x in d.get("detections", ())),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise GroanmeterError(f"invalid event {d!r}: {exc}") from None


@dataclass(frozen=True)
class ChannelDetection:
    """How one channel was detected.

    Attributes
    ----------
    name, quantity, unit : str
    cutoff : float
        Spike threshold on ``|x|`` in the channel's unit.
    cutoff_source : str
        ``"given"``, ``"fraction of given reference"``, ``"fraction of
        automatic reference"`` or ``"noise-floor guard"``.
    reference_range : float or None
        Reference peak-to-peak range (unit), None when the cutoff was given.
    reference_source : str or None
        ``"given"`` or ``"automatic"``.
    noise_floor : float or None
        Typical background peak (unit): the median largest |x| of the
        background's 50 ms windows (:func:`noise_guard`); None when no
        statistics pass was needed.
    noise_cutoff : float or None
        The noise guard (unit): the background alone exceeds it less than
        once per ``false_alarm_interval_s``; None without statistics.
    background_fraction : float or None
        Share of the 50 ms windows the guard took as background.
    n_events : int
        Detections on this channel.
    """

    name: str
    quantity: str
    unit: str
    cutoff: float
    cutoff_source: str
    reference_range: float | None
    reference_source: str | None
    noise_floor: float | None
    n_events: int
    noise_cutoff: float | None = None
    background_fraction: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping) -> ChannelDetection:
        optional = ("noise_cutoff", "background_fraction")
        try:
            return cls(
                **{k: d[k] for k in cls.__dataclass_fields__ if k not in optional},
                **{k: d.get(k) for k in optional},
            )
        except (KeyError, TypeError) as exc:
            raise GroanmeterError(f"invalid channel detection {d!r}: {exc}") from None


@dataclass
class Detection:
    """Everything :func:`detect_events` found; ``to_dict`` is ``detect --json``.

    Attributes
    ----------
    events : list of Event, in start order
        One per event (brake release), numbered 1, 2, ... over the record;
        each holds its per-channel ``detections`` (see :meth:`events_on`).
    channels : list of ChannelDetection
    settings : dict
        The detection parameters used.
    recording : str or None
        Absolute path of the recording (None for in-memory recordings).
    sample_rate_hz, duration_s : float
    """

    events: list[Event]
    channels: list[ChannelDetection]
    settings: dict
    recording: str | None = None
    sample_rate_hz: float = float("nan")
    duration_s: float = float("nan")

    def events_on(self, channel: str) -> list[Event]:
        """The detections on ``channel`` (case-insensitive), in time order.

        Each is that channel's view of an event of :attr:`events` (its own
        window, impulses and kind) and carries the event's ``id``.
        """
        return [d for e in self.events for d in e.on(channel)]

    def event(self, event_id: int) -> Event:
        for e in self.events:
            if e.id == event_id:
                return e
        ids = ", ".join(str(e.id) for e in self.events) or "none"
        raise GroanmeterError(f"no event {event_id}; events are {ids}")

    def to_dict(self) -> dict:
        return {
            "recording": self.recording,
            "sample_rate_hz": self.sample_rate_hz,
            "duration_s": self.duration_s,
            "settings": dict(self.settings),
            "channels": [c.to_dict() for c in self.channels],
            "events": [e.to_dict() for e in self.events],
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Detection:
        if not isinstance(d, Mapping) or "events" not in d:
            raise GroanmeterError("not a detection: expected a JSON object with 'events'")
        settings = dict(d.get("settings", {}))
        events = [Event.from_dict(e) for e in d["events"]]
        if events and not any(e.detections for e in events):
            # written before events were numbered once over all channels: one
            # event per channel detection; group them as detect_events does
            events = merge_events(events, max_gap_s=float(settings.get("max_gap_s", 0.0)))
        return cls(
            events=events,
            channels=[ChannelDetection.from_dict(c) for c in d.get("channels", [])],
            settings=settings,
            recording=d.get("recording"),
            sample_rate_hz=float(d.get("sample_rate_hz", float("nan"))),
            duration_s=float(d.get("duration_s", float("nan"))),
        )


# -- helpers ------------------------------------------------------------------
def default_channels(recording: Recording) -> list[str]:
    """Channels detected by default: quantity acceleration or sound_pressure.

    A recording whose channels all have quantity ``other`` (e.g. a WAV or FLAC
    without a sidecar: ``ch0, ch1, ...`` in file units) is analysed on every channel.
    """
    if all(c.quantity == "other" for c in recording.channels):
        return list(recording.channel_names)
    return [c.name for c in recording.channels if c.quantity in DETECT_QUANTITIES]


def _per_channel(value: float | Mapping[str, float] | None, name: str, what: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, Mapping):
        lowered = {str(k).lower(): v for k, v in value.items()}
        value = lowered.get(name.lower())
        if value is None:
            return None
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise GroanmeterError(f"{what} {value!r} for channel {name!r} must be finite and > 0")
    return value


def _blocks(
    recording: Recording,
    names: Sequence[str],
    band_hz: tuple[float, float] | None,
    block_samples: int,
) -> Iterator[tuple[int, np.ndarray]]:
    if band_hz is None:
        return recording.blocks(names, block_samples=block_samples)
    return bandpass_blocks(recording, names, band_hz, block_samples=block_samples)


class _WindowStats:
    """Peak-to-peak range and largest |x| of consecutive fixed windows, fed block by block."""

    def __init__(self, n_channels: int, window: int):
        self.window = window
        self.carry = np.zeros((0, n_channels))
        self.ranges: list[np.ndarray] = []
        self.peaks: list[np.ndarray] = []

    def feed(self, block: np.ndarray) -> None:
        data = np.concatenate([self.carry, block]) if len(self.carry) else block
        n_full = len(data) // self.window
        if n_full:
            win = data[: n_full * self.window].reshape(n_full, self.window, -1)
            hi, lo = win.max(axis=1), win.min(axis=1)
            self.ranges.append(hi - lo)
            self.peaks.append(np.maximum(hi, -lo))
        self.carry = data[n_full * self.window :]

    def finish(self) -> tuple[np.ndarray, np.ndarray]:
        """(n_windows, n_channels) ranges and peaks |x| of the full windows.

        A partial last window is left out (its statistics are biased low),
        unless the record is shorter than one window; then it is the only window.
        """
        if not self.ranges:
            tail = self.carry if len(self.carry) else np.zeros((1, self.carry.shape[1]))
            hi, lo = tail.max(axis=0), tail.min(axis=0)
            self.ranges.append((hi - lo)[None, :])
            self.peaks.append(np.maximum(hi, -lo)[None, :])
        return np.concatenate(self.ranges), np.concatenate(self.peaks)


@dataclass(frozen=True)
class NoiseGuard:
    """The cutoff that the background alone exceeds less than once per ``interval_s``.

    Attributes
    ----------
    cutoff : float
        Level (channel unit) that a background window's peak exceeds with
        probability ``window_s / interval_s`` under the fitted tail.
    typical_peak : float
        Median largest |x| of the background's windows (unit).
    tail_scale : float
        Mean excess of the background's largest window peaks over their
        90th percentile (unit): the scale of the exponential tail.
    background_fraction : float
        Share of the windows taken as background.
    """

    cutoff: float
    typical_peak: float
    tail_scale: float
    background_fraction: float


def noise_guard(
    window_peaks: np.ndarray,
    window_s: float,
    *,
    interval_s: float = FALSE_ALARM_INTERVAL_S,
) -> NoiseGuard:
    """Cutoff from a record's own background: below one false alarm per ``interval_s``.

    The largest |x| of the background's windows (noise, engine idle) has an
    upper tail of extreme-value type; above its 90th percentile u0 it is
    modelled as exponential (peaks over threshold, the generalized Pareto
    law of the Gumbel domain) with the mean excess sigma as scale:
    P(peak > u) = 0.1 exp(-(u - u0) / sigma). The cutoff is the level with
    P = p = window_s / interval_s, u0 + sigma ln(0.1 / p), so the expected
    number of background windows above it (hence of false events, which
    group neighbouring windows) is at most one per ``interval_s`` of record,
    whatever its length. The tail is fitted where it is, in the largest tenth
    of the background windows, so a background whose peaks are not one
    smooth population (idle firing peaks that fall once or twice into a
    window) is still covered; Gaussian noise and periodic idle have lighter
    tails than exponential, so their rate is lower still.

    The background windows are found from below, so groan may fill up to 90 %
    of the record: the quietest windows set the level q10 (10th percentile
    of the peaks) and spread s = q10 - q02 (at least 1 % of q10); windows up
    to q10 + :data:`BACKGROUND_SPREADS` s start the background (most of a
    stationary background, while groan stands far above), then every window
    whose peak is below the level that one of the record's n windows is
    expected to exceed under the fitted tail (u0 + sigma ln(0.1 n)) joins,
    until the set stops growing; the event windows and their decays above it
    do not lengthen the tail. The background is assumed stationary: a level that steps up
    for part of the record stands out of it.

    Parameters
    ----------
    window_peaks : (n,) array
        Largest |x| of each window, channel unit.
    window_s : float
        Window length, s.
    interval_s : float
        Record time per expected false alarm, s (default 600 s: below one per 10 min).
    """
    peaks = np.sort(np.asarray(window_peaks, dtype=float))
    n = peaks.size
    p_exceed = window_s / interval_s
    q02, q10 = (float(q) for q in np.quantile(peaks, [0.02, 0.10]))
    fence = q10 + BACKGROUND_SPREADS * max(q10 - q02, MIN_SPREAD * q10)
    k = min(n, max(TAIL_MIN_WINDOWS, int(np.searchsorted(peaks, fence, side="right"))))
    while True:
        background = peaks[:k]
        n_tail = min(k, max(TAIL_MIN_WINDOWS, math.ceil(TAIL_FRACTION * k)))
        u0 = float(background[k - n_tail])
        tail = background[k - n_tail :]
        scale = float(np.mean(tail - u0)) * n_tail / max(n_tail - 1, 1)
        share = n_tail / k
        cutoff = u0 + scale * max(math.log(share / p_exceed), 0.0)
        # background windows reach about the level one of the n exceeds; above it
        # lie events and their decays, which must not lengthen the tail
        highest = u0 + scale * max(math.log(share * n), 0.0)
        k_new = max(k, int(np.searchsorted(peaks, highest, side="right")))
        if k_new == k:
            break
        k = k_new
    return NoiseGuard(float(cutoff), float(np.median(peaks[:k])), scale, k / n)


class _ChannelDetector:
    """Streaming spike -> event grouping and impulse candidates for one channel.

    Extrema need both neighbours, so the last sample of a block is examined
    with the next block; extrema wait in ``pending`` until the event that
    contains them closes. Only the open event's extrema are ever held.
    """

    def __init__(self, cutoff: float, max_gap: int, spacing: int, ratio: float):
        self.cutoff = cutoff
        self.max_gap = max_gap
        self.spacing = spacing
        self.ratio = ratio
        self.tail = np.zeros(0)  # last two samples of the previous block
        self.open: list | None = None  # [start, end, peak] of the current event
        self.pending_idx: list[np.ndarray] = []
        self.pending_val: list[np.ndarray] = []
        self.done: list[tuple[int, int, float, np.ndarray, np.ndarray]] = []

    def feed(self, first: int, x: np.ndarray) -> None:
        c = self.cutoff
        buf = np.concatenate([self.tail, x])
        base = first - len(self.tail)
        if len(buf) >= 3:
            mid, left, right = buf[1:-1], buf[:-2], buf[2:]
            is_max = (mid > c) & (mid > left) & (mid >= right)
            is_min = (mid < -c) & (mid < left) & (mid <= right)
            ext = np.flatnonzero(is_max | is_min) + 1
            if ext.size:
                self.pending_idx.append(ext + base)
                self.pending_val.append(buf[ext])
        self.tail = buf[-2:]
        spikes = np.flatnonzero(np.abs(x) > c)
        if spikes.size == 0:
            return
        idx = spikes + first
        mag = np.abs(x[spikes])
        splits = np.flatnonzero(np.diff(idx) > self.max_gap) + 1
        for k, piece in enumerate(np.split(np.arange(idx.size), splits)):
            s, e = int(idx[piece[0]]), int(idx[piece[-1]])
            peak = float(mag[piece].max())
            if k == 0 and self.open is not None and s - self.open[1] <= self.max_gap:
                self.open[1] = e
                self.open[2] = max(self.open[2], peak)
                continue
            self._close()
            self.open = [s, e, peak]

    def _close(self) -> None:
        if self.open is None:
            return
        start, end, peak = self.open
        if self.pending_idx:
            cand_idx = np.concatenate(self.pending_idx)
            cand_val = np.concatenate(self.pending_val)
        else:
            cand_idx, cand_val = np.zeros(0, dtype=np.int64), np.zeros(0)
        mine = cand_idx <= end
        later = ~mine
        self.pending_idx = [cand_idx[later]] if later.any() else []
        self.pending_val = [cand_val[later]] if later.any() else []
        keep = mine & (cand_idx >= start)
        idx, val = cand_idx[keep], cand_val[keep]
        order = np.argsort(idx, kind="stable")
        idx, val = idx[order], val[order]
        impulses = find_impulses(idx, val, self.spacing, self.ratio)
        magnitudes = np.abs(val[np.searchsorted(idx, impulses)])
        self.done.append((start, end, peak, impulses, magnitudes))
        self.open = None

    def finish(self) -> list[tuple[int, int, float, np.ndarray, np.ndarray]]:
        """Close the last event; (start, end, peak_abs, impulse indices, |x| at them)."""
        self._close()
        return self.done


def find_impulses(
    index: np.ndarray, value: np.ndarray, spacing: int, ratio: float = IMPULSE_RATIO
) -> np.ndarray:
    """Impulse sample indices from the extrema of one event.

    Parameters
    ----------
    index : (n,) int array
        Sample index of each extremum beyond the cutoff, increasing.
    value : (n,) array
        Signed sample value at each extremum.
    spacing : int
        Samples within which an extremum belongs to the last impulse.
    ratio : float
        Fraction of the last impulse's magnitude a later extremum must reach to
        be a new impulse while the signal still rings beyond the cutoff (a
        smaller one is that impulse's decay).

    Returns
    -------
    (m,) int array of impulse peak indices.

    Notes
    -----
    An extremum within ``spacing`` of the last impulse is part of it (the
    larger one wins). A later one that follows a quiet gap (no extremum of
    that polarity beyond the cutoff for ``spacing`` samples: a new onset) is
    a new impulse when it reaches ``ratio`` of the previous onset, so a
    stick-slip train whose first slip is the largest (a breakaway at 1.6 g,
    then slips of 0.9 g) keeps its slips, while a smaller onset between two
    slips (a re-stick jump at half the slip's size) is not counted. A later
    extremum while the signal still rings beyond the cutoff is a new
    impulse when it reaches ``ratio`` of the last impulse, otherwise it is
    that impulse's decay.
    """
    if index.size == 0:
        return np.zeros(0, dtype=np.int64)
    sign = np.sign(value[np.argmax(np.abs(value))])
    mask = np.sign(value) == sign
    idx, mag = index[mask], np.abs(value[mask])
    out_idx: list[int] = [int(idx[0])]
    out_mag: list[float] = [float(mag[0])]
    previous, onset = int(idx[0]), float(mag[0])
    for i, m in zip(idx[1:].tolist(), mag[1:].tolist(), strict=True):
        if i - out_idx[-1] < spacing:
            if m > out_mag[-1]:
                out_idx[-1], out_mag[-1] = i, m
                onset = max(onset, m)
        elif i - previous >= spacing:
            if m >= ratio * onset:
                out_idx.append(i)
                out_mag.append(m)
            onset = m
        elif m >= ratio * out_mag[-1]:
            out_idx.append(i)
            out_mag.append(m)
        previous = i
    return np.asarray(out_idx, dtype=np.int64)


def train_period(
    impulse_times_s: Sequence[float], *, tolerance: float = PERIOD_TOLERANCE
) -> tuple[float | None, np.ndarray]:
    """Fundamental period of an impulse train and the cycles that follow it.

    A *cycle* of period P from impulse i ends at a later impulse j within
    ``tolerance`` * P of t_i + P with at most one impulse between them (a
    second impulse of the same polarity in some cycles: a caliper orbit that
    bounces, lags 11 + 19.5 ms in a 30.5 ms cycle). Candidate periods run
    over a geometric grid (2 % steps) from the shortest impulse interval to
    :data:`MAX_PERIOD_S`; the score of P is the number of impulses that
    start a cycle with no impulse at its middle (within ``tolerance`` of P / 2).
    Without that condition 2 P would score as well as P (it skips one
    impulse), and an event whose first cycles are long (two impulses in
    28 ms, then one every 12.5 ms: the bundled ``groan-stribeck.flac``) was
    rated at half its stick-slip rate. 3 P and longer cannot score (a cycle
    holds at most one extra impulse), so the fundamental is the best period of
    the first score peak that reaches :data:`PERIOD_SCORE_SHARE` of the best
    score, refined to the median length of its cycles.

    Returns
    -------
    period_s : float or None
        None for fewer than 2 impulses or no cycle.
    successor : (n,) int array
        For each impulse the end of its cycle (the impulse closest to t_i + P
        among those allowed), -1 if none.
    """
    t = np.asarray(impulse_times_s, dtype=float)
    n = t.size
    rows = np.arange(n)
    shortest = float(np.min(np.diff(t))) if n >= 2 else 0.0
    if n < 2 or not 0 < shortest <= MAX_PERIOD_S:
        return None, np.full(n, -1, dtype=np.int64)

    def cycles(period: float) -> np.ndarray:
        lo = np.searchsorted(t, t + (1 - tolerance) * period, side="left")
        hi = np.minimum(np.searchsorted(t, t + (1 + tolerance) * period, side="right"), rows + 3)
        successor = np.full(n, -1, dtype=np.int64)
        for i in np.flatnonzero(hi > lo):
            cands = np.arange(lo[i], hi[i])
            successor[i] = cands[np.argmin(np.abs(t[cands] - t[i] - period))]
        return successor

    def score(period: float) -> int:
        lo = np.searchsorted(t, t + (1 - tolerance) * period, side="left")
        hi = np.minimum(np.searchsorted(t, t + (1 + tolerance) * period, side="right"), rows + 3)
        mid_lo = np.searchsorted(t, t + (1 - tolerance) * period / 2, side="left")
        mid_hi = np.searchsorted(t, t + (1 + tolerance) * period / 2, side="right")
        return int(np.count_nonzero((hi > lo) & (mid_hi == mid_lo)))

    steps = int(np.log(MAX_PERIOD_S / shortest) / np.log(1.02)) + 1
    grid = shortest * 1.02 ** np.arange(steps)
    scores = np.array([score(p) for p in grid])
    if scores.max() == 0:
        return None, np.full(n, -1, dtype=np.int64)
    first = int(np.flatnonzero(scores >= PERIOD_SCORE_SHARE * scores.max())[0])
    peak = np.flatnonzero(grid <= grid[first] * (1 + 2 * tolerance))[first:]
    period = float(grid[peak[np.argmax(scores[peak])]])
    for _ in range(3):  # centre the period on its cycles
        successor = cycles(period)
        has = successor >= 0
        period = float(np.median(t[successor[has]] - t[has]))
    return period, cycles(period)


def _runs(successor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The longest run of cycles i -> successor[i] -> ... and the impulses on runs of
    >= :data:`GROAN_MIN_CYCLES` cycles.

    Returns the indices of the longest run (in time order) and a boolean mask.
    """
    n = successor.size
    length = np.zeros(n, dtype=np.int64)  # cycles of the run starting at i
    for i in range(n - 1, -1, -1):
        j = successor[i]
        length[i] = 0 if j < 0 else 1 + length[j]
    on_run = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(length >= GROAN_MIN_CYCLES):
        j = i
        while j >= 0 and not on_run[j]:
            on_run[j] = True
            j = successor[j]
    longest = [int(np.argmax(length))] if n else []
    while longest and successor[longest[-1]] >= 0:
        longest.append(int(successor[longest[-1]]))
    return np.asarray(longest, dtype=np.int64), on_run


def classify(
    impulse_times_s: Sequence[float], magnitudes: Sequence[float] | None = None
) -> tuple[Kind, float | None]:
    """Kind and stick-slip rate (Hz) of an event from its impulse times (s).

    The train's fundamental period P comes from :func:`train_period`. The
    event is a ``groan`` when its impulses hold a sustained train at P: a
    run of at least :data:`GROAN_SUSTAINED_CYCLES` consecutive cycles (each
    within :data:`PERIOD_TOLERANCE` of P; a cycle may hold a second
    impulse), or runs of at least :data:`GROAN_MIN_CYCLES` cycles covering
    at least :data:`GROAN_MIN_COVERAGE` of the time from the first to the
    last impulse (a short groan), and, when the impulse
    ``magnitudes`` are given, the impulses are not a free decay (each smaller
    than the one before: a slowly ringing creak). The rate is then 1 / the
    period of the longest run (least-squares slope of its impulse times on
    the cycle number, so that the jitter of single impulses averages out).
    Otherwise ``creak`` (one or two impulses and a decay, paper events A, B,
    E, G) with rate None.
    """
    t = np.asarray(impulse_times_s, dtype=float)
    if t.size < GROAN_MIN_CYCLES + 1:
        return "creak", None
    if magnitudes is not None and np.all(np.diff(np.asarray(magnitudes, dtype=float)) < 0):
        return "creak", None
    period, linked = train_period(t)
    if period is None:
        return "creak", None
    run, on_chain = _runs(linked)
    cycles = run.size - 1
    if cycles < GROAN_MIN_CYCLES:
        return "creak", None
    # the period over the longest run: least squares of time on cycle number, so that
    # the jitter of single impulse times averages out
    period = float(np.polyfit(np.arange(run.size), t[run], 1)[0])
    if cycles >= GROAN_SUSTAINED_CYCLES:
        return "groan", 1.0 / period
    covered = np.zeros(t.size - 1, dtype=bool)  # impulse intervals inside a run's cycles
    for i in np.flatnonzero(on_chain & (linked >= 0)):
        if on_chain[linked[i]]:
            covered[i : linked[i]] = True
    span = t[-1] - t[0]
    if span <= 0 or np.sum(np.diff(t)[covered]) < GROAN_MIN_COVERAGE * span:
        return "creak", None
    return "groan", 1.0 / period


# -- the detector -------------------------------------------------------------
def detect_events(
    recording: Recording,
    channels: Sequence[str | int] | None = None,
    *,
    cutoff: float | Mapping[str, float] | None = None,
    cutoff_fraction: float = CUTOFF_FRACTION,
    reference_range: float | Mapping[str, float] | None = None,
    max_gap_s: float = MAX_GAP_S,
    impulse_spacing_s: float = IMPULSE_SPACING_S,
    impulse_ratio: float = IMPULSE_RATIO,
    false_alarm_interval_s: float = FALSE_ALARM_INTERVAL_S,
    band_hz: tuple[float, float] | None = None,
    block_samples: int = DEFAULT_BLOCK_SAMPLES,
) -> Detection:
    """Find creak and groan events on each channel (see the module docstring).

    Parameters
    ----------
    recording : Recording
    channels : names or indices, optional
        Default: :func:`default_channels`.
    cutoff : float or {channel: float}, optional
        Spike threshold on ``|x|`` in physical units; overrides the fraction.
    cutoff_fraction : float
        Cutoff as a fraction of the reference peak-to-peak range (0.125).
    reference_range : float or {channel: float}, optional
        Reference (steady-groan) peak-to-peak range in physical units; default
        found automatically per channel (guarded by the noise floor).
    max_gap_s : float
        Spikes closer than this (s) are one event (0.15 s).
    impulse_spacing_s : float
        Extrema closer than this (s) to an impulse belong to it (6 ms).
    impulse_ratio : float
        A later extremum reaching this fraction of the last impulse is a new
        impulse (0.7).
    false_alarm_interval_s : float
        The automatic cutoff is at least the noise guard's (:func:`noise_guard`):
        the background alone exceeds it less than once per this many seconds
        of record (600 s).
    band_hz : (lo, hi), optional
        Zero-phase band-pass (Hz) before detection, e.g. (50, 250) for
        microphones, whose raw signal is dominated by engine idle.
    block_samples : int
        Samples read at a time.

    Returns
    -------
    Detection
    """
    _check_detection_settings(
        cutoff_fraction=cutoff_fraction,
        max_gap_s=max_gap_s,
        impulse_spacing_s=impulse_spacing_s,
        impulse_ratio=impulse_ratio,
        false_alarm_interval_s=false_alarm_interval_s,
        block_samples=block_samples,
    )
    names = selected_channels(recording, channels)
    fs = recording.sample_rate_hz
    given_cutoff = [_per_channel(cutoff, n, "cutoff") for n in names]
    given_ref = [_per_channel(reference_range, n, "reference range") for n in names]

    # pass 1: window statistics (skipped when every cutoff is given)
    guards: list[NoiseGuard | None] = [None] * len(names)
    auto_ref: list[float | None] = [None] * len(names)
    if any(c is None for c in given_cutoff):
        guards, auto_ref = _background(
            recording, names, band_hz, block_samples, false_alarm_interval_s
        )
    choices = [
        _channel_cutoff(given_cutoff[j], given_ref[j], guards[j], auto_ref[j], cutoff_fraction)
        for j in range(len(names))
    ]

    # pass 2: spikes, events, impulses
    detectors = [
        _ChannelDetector(
            choice.cutoff,
            max_gap=max(1, round(max_gap_s * fs)),
            spacing=max(1, round(impulse_spacing_s * fs)),
            ratio=impulse_ratio,
        )
        for choice in choices
    ]
    detections = _channel_events(recording, names, detectors, band_hz, block_samples)
    events = merge_events(detections, max_gap_s=max_gap_s, channel_order=names)

    channel_info = [
        _channel_detection(recording, name, choice, guard, events)
        for name, choice, guard in zip(names, choices, guards, strict=True)
    ]
    settings = {
        "cutoff": dict(cutoff) if isinstance(cutoff, Mapping) else cutoff,
        "cutoff_fraction": cutoff_fraction,
        "reference_range": (
            dict(reference_range) if isinstance(reference_range, Mapping) else reference_range
        ),
        "max_gap_s": max_gap_s,
        "impulse_spacing_s": impulse_spacing_s,
        "impulse_ratio": impulse_ratio,
        "false_alarm_interval_s": false_alarm_interval_s,
        "background_spreads": BACKGROUND_SPREADS,
        "window_s": WINDOW_S,
        "reference_rank": REFERENCE_RANK,
        "band_hz": None if band_hz is None else list(band_hz),
        "block_samples": block_samples,
    }
    path = None if recording.path is None else str(recording.path.resolve())
    return Detection(
        events=events,
        channels=channel_info,
        settings=settings,
        recording=path,
        sample_rate_hz=fs,
        duration_s=recording.duration_s,
    )


def _channel_events(
    recording: Recording,
    names: Sequence[str],
    detectors: Sequence[_ChannelDetector],
    band_hz: tuple[float, float] | None,
    block_samples: int,
) -> list[Event]:
    """Pass 2 over the record: each channel's events (spikes, impulses, kind)."""
    fs = recording.sample_rate_hz
    for first, block in _blocks(recording, names, band_hz, block_samples):
        for j, det in enumerate(detectors):
            det.feed(first, block[:, j])
    detections: list[Event] = []
    for name, det in zip(names, detectors, strict=True):
        for s, e, peak, impulses, magnitudes in det.finish():
            times = tuple(float(i) / fs for i in impulses)
            kind, rate = classify(times, magnitudes)
            detections.append(Event(0, name, s / fs, e / fs, len(times), kind, times, rate, peak))
    return detections


def _channel_detection(
    recording: Recording,
    name: str,
    choice: _CutoffChoice,
    guard: NoiseGuard | None,
    events: Sequence[Event],
) -> ChannelDetection:
    return ChannelDetection(
        name=name,
        quantity=recording.channel(name).quantity,
        unit=recording.channel(name).unit,
        cutoff=choice.cutoff,
        cutoff_source=choice.cutoff_source,
        reference_range=choice.reference_range,
        reference_source=choice.reference_source,
        noise_floor=None if guard is None else guard.typical_peak,
        noise_cutoff=None if guard is None else guard.cutoff,
        background_fraction=None if guard is None else guard.background_fraction,
        n_events=sum(len(e.on(name)) for e in events),
    )


def _check_detection_settings(
    *,
    cutoff_fraction,
    max_gap_s,
    impulse_spacing_s,
    impulse_ratio,
    false_alarm_interval_s,
    block_samples,
) -> None:
    if not 0 < cutoff_fraction <= 1:
        raise GroanmeterError(f"{cutoff_fraction=} must be in (0, 1]")
    for name, value in (("max_gap_s", max_gap_s), ("impulse_spacing_s", impulse_spacing_s)):
        if not value > 0:
            raise GroanmeterError(f"{name}={value!r} must be > 0 s")
    if not 0 < impulse_ratio <= 1:
        raise GroanmeterError(f"{impulse_ratio=} must be in (0, 1]")
    if not false_alarm_interval_s > 0:
        raise GroanmeterError(f"{false_alarm_interval_s=} must be > 0 s")
    if block_samples < 1:
        raise GroanmeterError(f"{block_samples=} must be >= 1")


def selected_channels(
    recording: Recording, channels: Sequence[str | int] | None, purpose: str = "detect on"
) -> list[str]:
    """The names of the channels to work on: ``channels``, else :func:`default_channels`
    (an error saying there is none to ``purpose`` when the recording has none)."""
    if channels:
        return [recording.channels[recording.channel_index(c)].name for c in channels]
    names = default_channels(recording)
    if not names:
        raise GroanmeterError(
            f"{recording.label}: no acceleration or sound_pressure channel to {purpose}; "
            f"name one (channels are {', '.join(recording.channel_names)})"
        )
    return names


def _background(
    recording: Recording,
    names: Sequence[str],
    band_hz: tuple[float, float] | None,
    block_samples: int,
    interval_s: float,
) -> tuple[list[NoiseGuard], list[float]]:
    """Pass 1 over the record: each channel's noise guard and automatic reference range.

    The reference range is the :data:`REFERENCE_RANK`-th largest window range
    (of :data:`WINDOW_S` windows); the guard is :func:`noise_guard` of the
    windows' peaks.
    """
    fs = recording.sample_rate_hz
    window = max(2, round(WINDOW_S * fs))
    stats = _WindowStats(len(names), window)
    for _, block in _blocks(recording, names, band_hz, block_samples):
        stats.feed(block)
    ranges, peaks = stats.finish()
    rank = min(REFERENCE_RANK, len(ranges))
    guards = [
        noise_guard(peaks[:, j], window / fs, interval_s=interval_s) for j in range(len(names))
    ]
    refs = [float(np.sort(ranges[:, j])[-rank]) for j in range(len(names))]
    return guards, refs


@dataclass(frozen=True)
class _CutoffChoice:
    cutoff: float
    cutoff_source: str
    reference_range: float | None
    reference_source: str | None


def _channel_cutoff(
    given_cutoff: float | None,
    given_ref: float | None,
    guard: NoiseGuard | None,
    auto_ref: float | None,
    fraction: float,
) -> _CutoffChoice:
    """One channel's spike cutoff and where it came from (module docstring).

    A given cutoff wins; else the fraction of a given reference range; else
    the larger of the fraction of the automatic reference and the noise guard.
    """
    if given_cutoff is not None:
        return _CutoffChoice(
            given_cutoff, "given", given_ref, "given" if given_ref is not None else None
        )
    if given_ref is not None:
        return _CutoffChoice(
            fraction * given_ref, "fraction of given reference", given_ref, "given"
        )
    from_ref = fraction * auto_ref
    if guard.cutoff > from_ref:
        cutoff, source = guard.cutoff, "noise-floor guard"
    else:
        cutoff, source = from_ref, "fraction of automatic reference"
    if cutoff <= 0:
        cutoff = math.ulp(1.0)  # an all-zero channel: any sample != 0 is a spike
    return _CutoffChoice(cutoff, source, auto_ref, "automatic")


def _lead_key(event: Event) -> tuple:
    """Order of detections for the lead of an event: groans first, then most impulses."""
    return (event.kind == "groan", event.n_impulses, event.peak_abs)


def _with_id(event: Event, new_id: int, detections: tuple[Event, ...] = ()) -> Event:
    return dataclasses.replace(event, id=new_id, detections=detections)


def merge_events(
    events: Iterable[Event],
    *,
    max_gap_s: float = 0.0,
    channel_order: Sequence[str] | None = None,
) -> list[Event]:
    """Group per-channel detections into events, one per brake release, numbered 1, 2, ...

    Detections (of any channels) whose windows overlap or lie at most
    ``max_gap_s`` apart belong to one event (:func:`detect_events` passes
    its ``max_gap_s``, the gap that also splits events on one channel, so a
    creak heard a few ms later by a microphone is the same event). The
    event spans the union of the windows; its channel is the detection
    channels joined by ``+``; kind, impulses, rate and ``peak_abs`` are
    those of its lead detection (:attr:`Event.lead`: a groan before a creak,
    then the most impulses; units differ between channels). Every detection
    gets the event's id.
    Events that already hold detections are split into them first, so
    merging again regroups the same detections.

    Parameters
    ----------
    events : iterable of Event
    max_gap_s : float
        Largest gap between windows of one event, s (0: they must overlap).
    channel_order : names, optional
        Order of the channels in the joined name (default: first seen).
    """
    flat = [d for e in events for d in (e.detections or (e,))]
    order = {name: k for k, name in enumerate(channel_order or ())}
    flat.sort(key=lambda e: (e.start_s, order.get(e.channel, len(order)), e.channel))
    groups: list[list[Event]] = []
    group_end = -math.inf
    for ev in flat:
        if groups and ev.start_s - group_end <= max_gap_s:
            groups[-1].append(ev)
            group_end = max(group_end, ev.end_s)
        else:
            groups.append([ev])
            group_end = ev.end_s
    merged = []
    for k, group in enumerate(groups, start=1):
        members = tuple(_with_id(d, k) for d in group)
        channels = sorted(
            dict.fromkeys(d.channel for d in group), key=lambda c: order.get(c, len(order))
        )
        lead = max(members, key=_lead_key)
        merged.append(
            Event(
                k,
                "+".join(channels),
                min(e.start_s for e in group),
                max(e.end_s for e in group),
                lead.n_impulses,
                lead.kind,
                lead.impulse_times_s,
                lead.impulse_rate_hz,
                lead.peak_abs,
                members,
            )
        )
    return merged
