"""Severity metrics Q1-Q4 of groan events and the paper's Table 1.

The paper (section 3, docs/model.md section 1.2) rates an event on a signal x(t)
(acceleration in g or sound pressure in Pa) over [ta, tb], T = tb - ta:

- Q1 = max(x) - min(x), the peak-to-peak range (g);
- Q2 = (1/T) integral of x^2 dt, the mean square (g^2);
- Q3 = tb - ta, the event length from the first to the last significant
  spike (s);
- Q4 = integral of x^2 dt over the event, the 'energy' (g^2 s), also
  reported as sqrt(Q4) (g s^0.5), by which the paper ranks events (Fig. 10).

On samples x_0..x_{N-1} at rate fs the window is ta = t_0, tb = t_{N-1}, so
T = (N - 1) / fs = Q3, the integral is the trapezoidal rule and Q2 = Q4 / T
(one sample: Q2 = x_0^2, Q3 = Q4 = 0). The paper suggests a zero-phase
band-pass (e.g. 50-250 Hz) before computing the metrics, to suppress engine
idle and background noise in the sound-pressure channels (``band_hz``).

Every event is measured on every requested channel over the same window, so
an event found on the caliper is also rated on the strut and microphones.
Every event row carries the event's stick-slip fundamental
``fundamental_hz`` (the impulse rate of a groan, the one ``detect`` prints;
None for a creak) and the ``dominant_line_hz``, the largest FFT line of that
channel over the event (for a groan often a harmonic: 152 Hz for 76 Hz).
Sound-pressure channels in Pa also get the level in dB re 20 uPa, the
A-weighted level L_Aeq in dB(A) and the noise class of the fundamental (of
the dominant line for a creak) (:mod:`groanmeter.analysis.levels`).
Whole-record metrics are accumulated block by block, so any record length
fits in memory.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy import signal

from groanmeter.analysis import levels
from groanmeter.analysis.events import Detection, Event, selected_channels
from groanmeter.analysis.filters import bandpass_blocks, read_filtered
from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import DEFAULT_BLOCK_SAMPLES, Recording

#: Pre-roll (s) filtered before a window so the A-weighting filter has settled.
A_WEIGHTING_PRE_ROLL_S = 0.2

#: Shortest stretch (s, from the event start) whose FFT gives the dominant
#: line: a creak's decay rings on after its last significant spike.
DOMINANT_MIN_S = 0.1

#: Longest stretch (samples) whose FFT gives an event's dominant line.
DOMINANT_MAX_SAMPLES = 1 << 21

METRIC_KEYS = ("Q1", "Q2", "Q3", "Q4", "sqrt_Q4")


def q_metrics(x: np.ndarray, fs_hz: float) -> dict[str, float]:
    """The paper's Q1-Q4 (and sqrt Q4) of samples ``x`` at ``fs_hz``.

    Parameters
    ----------
    x : array (N,)
        Signal over the event, physical units u (g or Pa).
    fs_hz : float
        Sample rate in Hz.

    Returns
    -------
    dict
        ``Q1`` (u), ``Q2`` (u^2), ``Q3`` (s), ``Q4`` (u^2 s), ``sqrt_Q4``
        (u s^0.5); see the module docstring for the discrete definitions.
    """
    acc = _QAccumulator(fs_hz)
    acc.feed(np.asarray(x, dtype=float))
    return acc.result()


class _QAccumulator:
    """Q1-Q4 fed block by block: running min/max and trapezoidal sum of x^2."""

    def __init__(self, fs_hz: float):
        self.fs = fs_hz
        self.n = 0
        self.lo = np.inf
        self.hi = -np.inf
        self.sum_sq = 0.0
        self.first_sq = 0.0
        self.last_sq = 0.0

    def feed(self, x: np.ndarray) -> None:
        if x.size == 0:
            return
        x = np.ascontiguousarray(x)  # a column of a block: strided dot/min/max are slow
        if self.n == 0:
            self.first_sq = float(x[0] ** 2)
        self.n += x.size
        self.lo = min(self.lo, float(x.min()))
        self.hi = max(self.hi, float(x.max()))
        self.sum_sq += float(np.sum(x * x))  # not np.dot: BLAS threads stall under load
        self.last_sq = float(x[-1] ** 2)

    def result(self) -> dict[str, float]:
        if self.n == 0:
            return {k: float("nan") for k in METRIC_KEYS}
        q3 = (self.n - 1) / self.fs
        q4 = (self.sum_sq - 0.5 * (self.first_sq + self.last_sq)) / self.fs
        q4 = max(q4, 0.0)
        q2 = q4 / q3 if self.n > 1 else self.first_sq
        return {
            "Q1": self.hi - self.lo,
            "Q2": q2,
            "Q3": q3,
            "Q4": q4,
            "sqrt_Q4": float(np.sqrt(q4)),
        }


def _is_pascal(recording: Recording, name: str) -> bool:
    ch = recording.channel(name)
    return ch.quantity == "sound_pressure" and ch.unit == "Pa"


def _a_weighting_ok(fs_hz: float) -> bool:
    return fs_hz > 2 * levels.A_WEIGHTING_POLES_HZ[3]


def measure_window(
    recording: Recording,
    start: int,
    stop: int,
    *,
    channels: Sequence[str] | None = None,
    band_hz: tuple[float, float] | None = None,
    fundamental_hz: float | None = None,
) -> list[dict]:
    """Q1-Q4 (and levels for sound pressure) of samples ``[start, stop)``.

    Parameters
    ----------
    recording : Recording
    start, stop : int
        Sample indices of the window (stop exclusive).
    channels : names, optional
        Default: the acceleration and sound-pressure channels.
    band_hz : (lo, hi), optional
        Zero-phase band-pass in Hz, filtered with context outside the window.
    fundamental_hz : float, optional
        The stick-slip fundamental of what the window holds (Hz), copied into
        every row and used for the noise class.

    Returns
    -------
    list of dict, one per channel
        ``channel``, ``quantity``, ``unit``, ``start_s``, ``end_s``, the Q
        metrics; ``dominant_line_hz`` (the largest FFT line, from at least
        :data:`DOMINANT_MIN_S` from the window start, the middle 2^21 samples
        of longer windows); for sound pressure in Pa ``level_db``,
        ``level_dba`` and ``noise_class`` of ``fundamental_hz`` when given,
        else of the dominant line (None otherwise).
    """
    names = selected_channels(recording, channels, "measure")
    fs = recording.sample_rate_hz
    pre = round(A_WEIGHTING_PRE_ROLL_S * fs)
    lo = max(start - pre, 0)
    dom_stop = min(max(stop, start + round(DOMINANT_MIN_S * fs)), recording.n_samples)
    data = read_filtered(recording, names, lo, dom_stop, band_hz)
    seg = data[start - lo :]
    if seg.shape[0] > DOMINANT_MAX_SAMPLES:
        mid = (seg.shape[0] - DOMINANT_MAX_SAMPLES) // 2
        seg = seg[mid : mid + DOMINANT_MAX_SAMPLES]
    min_hz = max(levels.DOMINANT_MIN_HZ, band_hz[0]) if band_hz else levels.DOMINANT_MIN_HZ
    dominant_hz = levels.dominant_frequency_hz(seg, fs, min_hz=min_hz)
    rows = []
    for j, name in enumerate(names):
        x = data[start - lo : stop - lo, j]
        row = _base_row(recording, name, start, stop)
        row.update(q_metrics(x, fs))
        row["fundamental_hz"] = fundamental_hz
        row["dominant_line_hz"] = float(dominant_hz[j])
        if _is_pascal(recording, name):
            row["level_db"] = levels.spl_db(row["Q2"])
            row["level_dba"] = (
                levels.laeq_db(x, fs, pre_roll=data[: start - lo, j])
                if _a_weighting_ok(fs)
                else None
            )
            row["noise_class"] = levels.noise_class(
                row["dominant_line_hz"] if fundamental_hz is None else fundamental_hz
            )
        rows.append(row)
    return rows


def _base_row(recording: Recording, name: str, start: int, stop: int) -> dict:
    ch = recording.channel(name)
    fs = recording.sample_rate_hz
    return {
        "channel": ch.name,
        "quantity": ch.quantity,
        "unit": ch.unit,
        "start_s": start / fs,
        "end_s": (stop - 1) / fs,
        "level_db": None,
        "level_dba": None,
        "noise_class": None,
    }


def event_window(recording: Recording, event: Event) -> tuple[int, int]:
    """Sample range ``[start, stop)`` of an event: first to last spike inclusive."""
    fs = recording.sample_rate_hz
    start = int(round(event.start_s * fs))
    stop = int(round(event.end_s * fs)) + 1
    if start < 0 or stop > recording.n_samples or stop <= start:
        raise GroanmeterError(
            f"{recording.label}: event {event.id} ({event.start_s:.3f}-{event.end_s:.3f} s) "
            f"lies outside the record (0-{recording.duration_s:.3f} s)"
        )
    return start, stop


def event_metrics(
    recording: Recording,
    detection_or_events: Detection | Iterable[Event],
    *,
    band_hz: tuple[float, float] | None = None,
    channels: Sequence[str | int] | None = None,
) -> list[dict]:
    """Q1-Q4 of every event on every channel, ranked by sqrt(Q4) per channel.

    Each event is measured on all requested channels (default: acceleration
    and sound pressure) over its own window [start_s, end_s], whichever
    channel it was detected on.

    Returns
    -------
    list of dict
        The rows of :func:`measure_window` (``fundamental_hz`` the event's
        impulse rate) plus ``event`` (id), ``kind``, ``detected_on`` and
        ``rank`` (1 = largest sqrt(Q4) on that channel, the paper's Fig. 10
        ranking), in event then channel order.
    """
    events = (
        detection_or_events.events
        if isinstance(detection_or_events, Detection)
        else list(detection_or_events)
    )
    names = selected_channels(recording, channels, "measure")
    rows = []
    for ev in events:
        start, stop = event_window(recording, ev)
        for row in measure_window(
            recording,
            start,
            stop,
            channels=names,
            band_hz=band_hz,
            fundamental_hz=ev.impulse_rate_hz,
        ):
            rows.append({"event": ev.id, "kind": ev.kind, "detected_on": ev.channel, **row})
    for name in names:
        mine = [r for r in rows if r["channel"] == name]
        for rank, row in enumerate(sorted(mine, key=lambda r: -r["sqrt_Q4"]), start=1):
            row["rank"] = rank
    return rows


def record_metrics(
    recording: Recording,
    *,
    band_hz: tuple[float, float] | None = None,
    channels: Sequence[str | int] | None = None,
    block_samples: int = DEFAULT_BLOCK_SAMPLES,
) -> list[dict]:
    """Q1-Q4 and levels of the whole record per channel, accumulated in blocks.

    ``fundamental_hz``, ``dominant_line_hz`` and ``noise_class`` are not
    computed for the whole record
    (they belong to events); ``level_dba`` streams the A-weighting filter
    across blocks with its state carried, so it is exact.
    """
    names = selected_channels(recording, channels, "measure")
    fs = recording.sample_rate_hz
    accs = [_QAccumulator(fs) for _ in names]
    pascal = [_is_pascal(recording, n) for n in names]
    sos = levels.a_weighting_sos(fs) if any(pascal) and _a_weighting_ok(fs) else None
    zi = [signal.sosfilt_zi(sos) * 0.0 if sos is not None else None for _ in names]
    a_sum = [0.0 for _ in names]
    blocks = (
        recording.blocks(names, block_samples=block_samples)
        if band_hz is None
        else bandpass_blocks(recording, names, band_hz, block_samples=block_samples)
    )
    for _, block in blocks:
        for j in range(len(names)):
            column = np.ascontiguousarray(block[:, j])
            accs[j].feed(column)
            if pascal[j] and sos is not None:
                y, zi[j] = signal.sosfilt(sos, column, zi=zi[j])
                a_sum[j] += float(np.sum(y * y))
    rows = []
    for j, name in enumerate(names):
        row = {"event": "record", "kind": None, "detected_on": None}
        row.update(_base_row(recording, name, 0, recording.n_samples))
        row.update(accs[j].result())
        row["fundamental_hz"] = None
        row["dominant_line_hz"] = None
        if pascal[j]:
            row["level_db"] = levels.spl_db(row["Q2"])
            if sos is not None:
                row["level_dba"] = levels.spl_db(a_sum[j] / recording.n_samples)
        rows.append(row)
    return rows


def table1(
    recording: Recording,
    groan_window: tuple[float, float],
    reference_recording_or_window: Recording | tuple[float, float],
    *,
    channels: Sequence[str | int] | None = None,
    band_hz: tuple[float, float] | None = None,
) -> list[dict]:
    """The paper's Table 1: Q1 and Q2 of a groan vs a no-groan record of equal length.

    Parameters
    ----------
    recording : Recording
        Holds the groan.
    groan_window : (start_s, end_s)
        The groan (e.g. a steady groan event), s.
    reference_recording_or_window : Recording or (start_s, end_s)
        A quiet (engine idle, no groan) recording, whose first T = end - start
        seconds are used, or a window of ``recording`` whose first T seconds
        are used. It must be at least T long.
    channels : names, optional
        Default: the acceleration and sound-pressure channels of ``recording``;
        a reference recording must have them (matched by name).
    band_hz : (lo, hi), optional
        Zero-phase band-pass in Hz applied to both.

    Returns
    -------
    list of dict, one per channel
        ``channel``, ``unit``, ``Q1_ref``, ``Q2_ref``, ``Q1_groan``,
        ``Q2_groan``, ``ratio_Q1`` = Q1_groan / Q1_ref, ``ratio_Q2``, and the
        windows used (``groan_start_s``, ``ref_start_s``, ``length_s``).
    """
    names = selected_channels(recording, channels, "measure")
    fs = recording.sample_rate_hz
    g0 = int(round(groan_window[0] * fs))
    g1 = int(round(groan_window[1] * fs)) + 1
    if not 0 <= g0 < g1 <= recording.n_samples:
        raise GroanmeterError(
            f"{recording.label}: groan window {groan_window[0]:g}-{groan_window[1]:g} s "
            f"is not inside the record (0-{recording.duration_s:.3f} s)"
        )
    n = g1 - g0
    if isinstance(reference_recording_or_window, Recording):
        ref = reference_recording_or_window
        if ref.sample_rate_hz != fs:
            raise GroanmeterError(
                f"{ref.label}: sample rate {ref.sample_rate_hz:g} Hz differs from "
                f"{recording.label} ({fs:g} Hz)"
            )
        for name in names:
            ref.channel_index(name)
        r0 = 0
    else:
        ref = recording
        r0 = int(round(reference_recording_or_window[0] * fs))
        r_end = int(round(reference_recording_or_window[1] * fs)) + 1
        if r_end - r0 < n:
            raise GroanmeterError(
                f"reference window {reference_recording_or_window[0]:g}-"
                f"{reference_recording_or_window[1]:g} s is shorter than the groan "
                f"({(n - 1) / fs:.3f} s); Table 1 compares records of equal length"
            )
    if r0 < 0 or r0 + n > ref.n_samples:
        raise GroanmeterError(
            f"{ref.label}: reference needs {(n - 1) / fs:.3f} s from {r0 / fs:g} s, "
            f"the record is {ref.duration_s:.3f} s long"
        )
    groan = read_filtered(recording, names, g0, g1, band_hz)
    quiet = read_filtered(ref, names, r0, r0 + n, band_hz)
    rows = []
    for j, name in enumerate(names):
        qg = q_metrics(groan[:, j], fs)
        qr = q_metrics(quiet[:, j], fs)
        rows.append(
            {
                "channel": recording.channel(name).name,
                "unit": recording.channel(name).unit,
                "Q1_ref": qr["Q1"],
                "Q2_ref": qr["Q2"],
                "Q1_groan": qg["Q1"],
                "Q2_groan": qg["Q2"],
                "ratio_Q1": qg["Q1"] / qr["Q1"] if qr["Q1"] > 0 else float("inf"),
                "ratio_Q2": qg["Q2"] / qr["Q2"] if qr["Q2"] > 0 else float("inf"),
                "groan_start_s": g0 / fs,
                "ref_start_s": r0 / fs,
                "length_s": (n - 1) / fs,
            }
        )
    return rows
