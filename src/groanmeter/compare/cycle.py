"""The phase-averaged stick-slip cycle of an acceleration record (paper sections 5-7).

In the paper's model the caliper is locked to the rotor while sticking and
released at breakaway (eq. 7): the friction torque on the caliper drops from
the sticking torque Tb_ST ~ rb mu_s Fn to rb mu_k Fn (eq. 6), so the caliper
acceleration rb theta_b'' / g *jumps* by about rb^2 (mu_s - mu_k) Fn / (Jb g)
(~1.5 g with the paper's values) at every stick -> slip transition. At the
re-stick (eq. 9) the caliper joins the rotor's acceleration again: a second,
smaller jump. A measured caliper accelerometer shows both as impulses in the
first difference of the signal (the paper's Figs. 6-9: "impulses repeating at
the stick-slip frequency").

With a smooth breakaway (Stribeck friction, mu(0) = mu_s) the slip-onset
jump is missing and only the re-stick jumps remain; :func:`find_impulses`
then takes each slip onset as the sharpest kink (second difference) between
two re-stick jumps (:func:`_kink_onsets`), so the phase convention stays the
same. How much of the two transitions' jumps the breakaway carries,
``jump_slip / (jump_slip + jump_restick)`` per cycle
(:attr:`Cycle.breakaway_share`), tells the two friction laws apart: large
with the paper's law, small with a Stribeck decay (docs/design/compare.md has
the measured values), while the phase-averaged cycle carries the missing
step only as a few of its 200 points.

:func:`phase_averaged_cycle` finds those impulses, cuts the record at the
slip-onset impulses, resamples every cycle to a fixed number of points over
the phase 0..1 (0 = slip onset) and averages them. The average, normalized by
its RMS, is a signature of the orbit that does not depend on the gain or on
the phase drift between two records (docs/model.md section 4.3: comparing
cycles, not raw time series); per-cycle period, stick and slip durations and the
cycle-to-cycle spread come with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from groanmeter.errors import GroanmeterError

#: Slip-onset and re-stick impulses are at least this far apart, s.
MIN_IMPULSE_SPACING_S = 0.0008
#: A train's period stands out of its autocorrelation by at least this factor over the
#: median of the lags searched (:func:`train_period_s`): white noise gives about 1.1, engine
#: idle 1.4, a growing groan whose period still drifts 4, a steady orbit far more.
PERIOD_CONTRAST = 2.0
#: The chain of slip onsets (:func:`_chain`) bridges at most this many periods.
CHAIN_MAX_SKIP = 3
#: Lowest and highest stick-slip frequency the impulse search assumes, Hz (paper: 25-95 Hz
#: orbits).
MIN_STICK_SLIP_HZ = 15.0
MAX_STICK_SLIP_HZ = 200.0
#: A candidate impulse is at least this fraction of the typical slip-onset jump.
CANDIDATE_FRACTION = 0.3
#: Cycles whose period is within this fraction of the median belong to the orbit.
STEADY_TOLERANCE = 0.1
#: ... and within this fraction of the orbit's median period have settled.
SETTLED_TOLERANCE = 0.03
#: Fewest cycles a phase average is made of.
MIN_CYCLES = 3
#: Fewer slip-onset than this fraction of re-stick jumps: the breakaway is smooth.
SMOOTH_ONSET_RATIO = 0.5
#: The jumps between the chain's members are a class of their own (the other transition)
#: when they lie between at least this fraction of its members (:func:`_classify_jumps`).
MIN_CLASS_SHARE = 0.25
#: Where in its period the second transition of a period-2 orbit lies for the orbit to be
#: read one cycle per slip (:func:`_period_two`): the alternation moves it from the middle,
#: and within 0.5 +- STEADY_TOLERANCE / 2 every slip's cycle stays within STEADY_TOLERANCE of
#: the median (:func:`steady_run`); a stronger alternation is read one cycle per period.
SECOND_SLIP_PHASE = (0.5 - STEADY_TOLERANCE / 2, 0.5 + STEADY_TOLERANCE / 2)
#: Distance in samples of the samples that measure a jump's step from it
#: (:func:`step_sizes`): a jump of the features' 1.5 kHz band-limited signal at 8 kHz
#: spreads over about one sample each side.
STEP_SPAN = 2
#: Lag of the second difference that finds a smooth breakaway's kink, s.
KINK_LAG_S = 0.0003


@dataclass(frozen=True)
class Impulses:
    """Stick-slip transitions estimated from the acceleration jumps.

    Attributes
    ----------
    slip_onset_s : array
        Estimated stick -> slip times, s from the record's first sample
        (midway between the two samples that straddle the jump).
    restick_s : array
        Estimated slip -> stick times, s; NaN for a cycle without a
        distinguishable re-stick jump. ``restick_s[i]`` lies between
        ``slip_onset_s[i]`` and ``slip_onset_s[i + 1]``.
    slip_onset_index : array of int
        Index of the first sample after each slip-onset jump.
    jump_slip, jump_restick : arrays
        Size of the jumps, in the signal's unit per sample.
    """

    slip_onset_s: np.ndarray
    restick_s: np.ndarray
    slip_onset_index: np.ndarray
    jump_slip: np.ndarray
    jump_restick: np.ndarray


@dataclass(frozen=True)
class Cycle:
    """A phase-averaged steady stick-slip cycle and its per-cycle statistics.

    Attributes
    ----------
    phase : (n_points,) array
        Phase 0 .. 1 (exclusive); 0 is the slip onset, the slip phase is
        [0, ``slip_fraction``) and the stick phase [``slip_fraction``, 1).
    waveform : (n_points,) array
        Mean of the resampled cycles, in the signal's unit (g).
    std : (n_points,) array
        Cycle-to-cycle standard deviation at each phase, same unit.
    normalized : (n_points,) array
        ``waveform`` divided by its RMS (unit-free), so that an unknown
        sensor gain or forcing level matters less.
    rms : float
        RMS of ``waveform``, signal unit.
    periods_s, stick_s, slip_s : arrays
        Per-cycle stick-slip period, sticking and slipping durations (s) of
        the cycles averaged; ``stick_s``/``slip_s`` are NaN where no re-stick
        impulse was found.
    cycle_start_s : array
        Slip-onset time of each averaged cycle, s from the record start.
    breakaway_shares : array
        Per averaged cycle, the slip-onset jump's share of the slip-onset and
        re-stick jumps, ``jump_slip / (jump_slip + jump_restick)`` (-); NaN
        where no re-stick impulse was found.
    impulses : Impulses
        Every transition found in the record (also outside the steady run).
    """

    phase: np.ndarray
    waveform: np.ndarray
    std: np.ndarray
    normalized: np.ndarray
    rms: float
    periods_s: np.ndarray
    stick_s: np.ndarray
    slip_s: np.ndarray
    cycle_start_s: np.ndarray
    breakaway_shares: np.ndarray
    impulses: Impulses

    @property
    def n_cycles(self) -> int:
        return int(self.periods_s.size)

    @property
    def period_s(self) -> float:
        """Mean stick-slip period, s."""
        return float(np.mean(self.periods_s))

    @property
    def frequency_hz(self) -> float:
        """Stick-slip frequency 1 / mean period, Hz."""
        return 1.0 / self.period_s

    @property
    def spread(self) -> float:
        """Cycle-to-cycle spread std / mean of the period (-)."""
        return float(np.std(self.periods_s) / np.mean(self.periods_s))

    @property
    def jitter(self) -> float:
        """Cycle-to-cycle jitter std(P[i+1] - P[i]) / (sqrt(2) mean P) (-).

        Equals :attr:`spread` for independent period fluctuations but ignores a
        slow drift of the period (the settling orbit, a slowly changing
        brake force), which depends on the unmeasured pedal.
        """
        if self.periods_s.size < 3:
            return float("nan")
        return float(np.std(np.diff(self.periods_s)) / (np.sqrt(2.0) * np.mean(self.periods_s)))

    @property
    def mean_stick_s(self) -> float:
        """Mean sticking duration, s (NaN without re-stick impulses)."""
        return _nanmean(self.stick_s)

    @property
    def mean_slip_s(self) -> float:
        """Mean slipping duration, s (NaN without re-stick impulses)."""
        return _nanmean(self.slip_s)

    @property
    def slip_fraction(self) -> float:
        """Mean slip duration / mean period (-): where the slip phase ends."""
        return self.mean_slip_s / self.period_s

    @property
    def breakaway_share(self) -> float:
        """Median share of the breakaway in the cycle's two jumps (-, NaN without re-sticks).

        About 0.6 with the paper's instantaneous mu_s -> mu_k drop (eq. 6), near 0
        with a smooth (Stribeck) breakaway (module docstring).
        """
        finite = self.breakaway_shares[np.isfinite(self.breakaway_shares)]
        return float(np.median(finite)) if finite.size else float("nan")

    @property
    def start_s(self) -> float:
        """Start of the steady run (first averaged slip onset), s."""
        return float(self.cycle_start_s[0])

    @property
    def end_s(self) -> float:
        """End of the steady run (slip onset after the last averaged cycle), s."""
        return float(self.cycle_start_s[-1] + self.periods_s[-1])

    def to_dict(self) -> dict:
        return {
            "n_cycles": self.n_cycles,
            "frequency_hz": self.frequency_hz,
            "period_s": self.period_s,
            "stick_s": self.mean_stick_s,
            "slip_s": self.mean_slip_s,
            "slip_fraction": self.slip_fraction,
            "breakaway_share": self.breakaway_share,
            "spread": self.spread,
            "jitter": self.jitter,
            "rms": self.rms,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "phase": self.phase.tolist(),
            "waveform": self.waveform.tolist(),
            "normalized": self.normalized.tolist(),
        }


def _nanmean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.mean(finite)) if finite.size else float("nan")


def _jump_side(x: np.ndarray, peaks: np.ndarray, fs_hz: float) -> np.ndarray:
    """Which side of the local mean each jump lands on: > 0 slip onset, < 0 re-stick.

    At a slip onset the caliper leaves the small sticking acceleration and
    lands on its extreme slipping value in the direction of the jump, so
    the jump's midpoint lies on the jump's side of the local mean; at a
    re-stick it leaves the opposite extreme and lands near the sticking
    value, so the midpoint lies on the other side. Returns
    (midpoint - local mean) * sign(jump) / |jump| for each jump at
    ``peaks`` (the jump is x[p + 1] - x[p]).
    """
    window = max(3, int(round(fs_hz / MIN_STICK_SLIP_HZ)))
    local_mean = ndimage.uniform_filter1d(x, size=window, mode="nearest")
    before = x[np.clip(peaks - 1, 0, x.size - 1)]
    after = x[np.clip(peaks + 2, 0, x.size - 1)]
    step = after - before
    midpoint = 0.5 * (before + after) - local_mean[peaks]
    return midpoint * np.sign(step) / np.maximum(np.abs(step), 1e-300)


def _kink_onsets(x: np.ndarray, restick_peaks: np.ndarray, fs_hz: float) -> np.ndarray:
    """Slip onsets of a smooth breakaway: the sharpest kink between two re-stick jumps.

    With mu(0) = mu_s the caliper acceleration is continuous at breakaway, but
    its slope changes abruptly there (the friction torque starts to fall, over
    the Stribeck speed): the second difference at lag :data:`KINK_LAG_S`,
    ``x[k + L] - 2 x[k] + x[k - L]``, peaks at the onset, with the sign of the
    re-stick jump (both transitions lower the friction torque's pull on the
    caliper in the same direction). For each re-stick jump after the first,
    the onset is that peak within the preceding inter-re-stick interval, away
    from the jumps by ``L`` + 2 samples (returned as the index of the first
    sample after the onset, like a jump's).
    """
    lag = max(1, int(round(KINK_LAG_S * fs_hz)))
    curvature = np.zeros(x.size)
    curvature[lag:-lag] = x[2 * lag :] - 2.0 * x[lag:-lag] + x[: -2 * lag]
    onsets = []
    guard = lag + 2
    for a, b in zip(restick_peaks[:-1], restick_peaks[1:], strict=True):
        lo, hi = a + 1 + guard, b - guard
        if hi - lo < 3:
            continue
        direction = np.sign(x[b + 1] - x[b])
        k = lo + int(np.argmax(direction * curvature[lo:hi]))
        onsets.append(k + 1)
    return np.asarray(onsets, dtype=int)


def step_sizes(x: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """|step| of ``x`` between samples ``p`` and ``p + 1`` for each ``p`` in ``peaks``.

    The difference of straight lines through the two sides, extrapolated to the
    step: each line through two samples :data:`STEP_SPAN_S` and twice that away.
    A band-limited record spreads a jump over a few samples, which the lines
    step over; a kink (a change of slope, no jump: a smooth breakaway) gives 0,
    where a first difference would give the slope. Each line runs through the
    samples :data:`STEP_SPAN` and 2 :data:`STEP_SPAN` from the step.
    """
    span = STEP_SPAN
    p = np.asarray(peaks, dtype=int)
    index = np.clip(
        p[:, None] + np.array([-2 * span, -span, 1 + span, 1 + 2 * span]), 0, x.size - 1
    )
    far_left, near_left, near_right, far_right = x[index].T
    left = near_left + (near_left - far_left) * (span + 0.5) / span
    right = near_right - (far_right - near_right) * (span + 0.5) / span
    return np.abs(right - left)


def pulse_autocorrelation(index: np.ndarray, weights: np.ndarray, n_lags: int) -> np.ndarray:
    """``corr[k] = sum_n p[n] p[n + k]`` for k < ``n_lags``, where ``p`` holds
    ``weights`` at the bins ``index`` (sorted; pulses in one bin add up).

    The sum over the pairs of pulses less than ``n_lags`` bins apart: a few
    thousand products for a groan event, where the FFT of the whole binned train
    (tens of thousands of bins) cost a tenth of a fit's time. Equal to the FFT's
    autocorrelation to rounding (tests/test_features.py).
    """
    bins, first = np.unique(index, return_index=True)
    value = np.add.reduceat(np.asarray(weights, dtype=float), first)
    ends = np.searchsorted(bins, bins + n_lags)  # the pulses within n_lags after each
    counts = ends - np.arange(bins.size)
    a = np.repeat(np.arange(bins.size), counts)
    b = a + np.arange(a.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.bincount(bins[b] - bins[a], weights=value[a] * value[b], minlength=n_lags)


def train_period_s(
    times_s: np.ndarray, weights: np.ndarray, classes: np.ndarray | None = None
) -> float:
    """The repetition period (s) of a weighted pulse train, NaN when there is none.

    The autocorrelation of the pulses (on a 0.1 ms grid, each pulse weighted
    by ``weights``) over lags 1/:data:`MAX_STICK_SLIP_HZ` .. 1/:data:`MIN_STICK_SLIP_HZ`:
    the shortest lag within 80 % of the largest peak, when that peak stands
    :data:`PERIOD_CONTRAST` times above the median over the lags. A cycle of two jumps of
    sizes a and b correlates a^2 + b^2 with itself at the period and only ab
    at the jump spacings, so the period wins; a multiple of the period
    overlaps fewer pulses and loses.

    ``classes`` (one label per pulse, e.g. the side each jump lands on) drops
    the products between pulses of different classes: then the spacing of
    the two transitions, the slip's duration, correlates nothing. That matters
    when the period drifts (a release whose level still moves): the slip
    lasts the same, the stick does not, so the spacing stays sharp while the
    period's peak spreads over the lags, and the spacing was taken for the
    period (both transitions read as slip onsets, no steady cycle left).
    """
    if times_s.size < 3:
        return float("nan")
    peak = float(np.max(weights))
    if not (np.isfinite(peak) and peak > 0):
        return float("nan")  # a diverged record's infinite jumps
    weights = weights / peak  # the period does not depend on the scale; no overflow
    step = 1e-4
    index = np.round((times_s - times_s[0]) / step).astype(int)
    lo, hi = int(1.0 / (MAX_STICK_SLIP_HZ * step)), int(1.0 / (MIN_STICK_SLIP_HZ * step))
    # the lags up to hi + 4 are all that the smoothing and the peak's refinement read
    n_lags = min(index[-1] + 1, hi + 5)
    if classes is None:
        corr = pulse_autocorrelation(index, weights, n_lags)
    else:
        masks = (classes == c for c in np.unique(classes))
        corr = sum(pulse_autocorrelation(index[m], weights[m], n_lags) for m in masks)
    window = ndimage.uniform_filter1d(corr, size=9)  # pulses jitter by a bin: sum neighbours
    lags = window[lo : min(hi, corr.size)]
    if lags.size == 0 or not lags.max() > PERIOD_CONTRAST * max(float(np.median(lags)), 1e-300):
        return float("nan")  # no lag stands out: not a train (noise, a few random jumps)
    first = int(np.flatnonzero(lags >= 0.8 * lags.max())[0])
    lag = lo + first
    around = slice(max(0, lag - 4), lag + 5)
    return (around.start + int(np.argmax(corr[around]))) * step


def _classify_jumps(x: np.ndarray, peaks: np.ndarray, heights: np.ndarray, fs_hz: float):
    """``(is_slip, by_train)``: True for the jumps that are slip onsets, and whether the
    train's period decided it (module docstring).

    The train's period P (:func:`train_period_s`) and the chain of the largest
    jumps one period apart (from the largest jump, each next one the largest
    within 20 % of P of where it is due) give one class of transitions; the
    largest other jump between two chain members gives the other. Which class
    breaks away is decided by a vote of :func:`_jump_side` over all cycles
    (the slip-onset jump lands on its own side of the local mean, the
    re-stick leaves from it): a per-jump vote fails when both jumps have the
    same sign (the re-stick may land beyond the mean), a class vote does not.
    Other jumps between fewer than :data:`MIN_CLASS_SHARE` of the chain's
    members are no class (ringing in a few cycles of a smooth breakaway, or a
    chain of both transitions at half the period): then each jump votes, as
    without a period. Other jumps below a quarter of the chain's are no class
    either (a smooth breakaway's kinks): then the chain alone is voted on, and a chain
    of re-sticks leaves no slip-onset jump at all (a smooth breakaway: its
    onsets are kinks, :func:`_kink_onsets`). An orbit with two slips per period
    (period 2, :func:`_period_two`) gets both as onsets, one cycle per slip.
    Without a period (fewer than 3 jumps, no train) the per-jump vote is kept.
    """
    side = _jump_side(x, peaks, fs_hz)
    times = peaks / fs_hz
    period = train_period_s(times, heights, side > 0)
    if not np.isfinite(period):
        return side > 0, False
    chain = _chain(times, heights, period)
    others = np.zeros(peaks.size, dtype=bool)
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        if b - a > 1:
            others[a + 1 + int(np.argmax(heights[a + 1 : b]))] = True
    in_chain = np.zeros(peaks.size, dtype=bool)
    in_chain[chain] = True
    if others.any() and others.sum() < MIN_CLASS_SHARE * chain.size:
        # between too few members to be one jump per cycle (ringing in a few cycles of a
        # smooth breakaway, or a chain of both transitions at half the period): no class
        return side > 0, False
    if others.any() and np.median(heights[others]) < 0.25 * np.median(heights[in_chain]):
        others[:] = False
    if not others.any():
        slips = in_chain if np.median(side[in_chain]) > 0 else np.zeros(peaks.size, dtype=bool)
        return slips, True
    twice = _period_two(times, side, chain, others)
    if twice > 0:
        slips = in_chain | others  # period 2: both classes break away, one cycle per slip
    elif twice < 0:
        return np.zeros(peaks.size, dtype=bool), True  # period 2, both re-stick: smooth onsets
    else:
        slips = in_chain if np.median(side[in_chain]) >= np.median(side[others]) else others
    # before and after the chain (a release's irregular start and end) each jump votes
    outside = (times < times[chain[0]] - 0.5 * period) | (times > times[chain[-1]] + 0.5 * period)
    return np.where(outside, side > 0, slips), True


def _period_two(times: np.ndarray, side: np.ndarray, chain: np.ndarray, others: np.ndarray) -> int:
    """+1 when the other class is a second slip onset per period, -1 a second re-stick
    of a smooth breakaway, 0 neither (a period-1 orbit: the classes are the two transitions).

    Near a period doubling the slips alternate (e.g. 34 and 30.5 ms apart), the
    train's period spans two slips, and the chain takes every other one. Read
    as one cycle per period, the orbit's frequency would halve at a threshold of
    the alternation that the physics crosses smoothly, and features that jump by
    a factor 2 make calibration basins needles. The other class is the chain's
    own transition again when it votes on the chain's side (:func:`_jump_side`)
    and lies mid-period (:data:`SECOND_SLIP_PHASE`) in most periods; second slip
    onsets also need a re-stick (a jump leaving from the mean) after each slip,
    which a re-stick landing beyond the mean, the other reading of a positive
    vote, does not leave.
    """
    chain_side, other_side = np.median(side[chain]), np.median(side[others])
    if np.sign(chain_side) != np.sign(other_side) or chain_side == 0:
        return 0
    slipping = chain_side > 0
    lo, hi = SECOND_SLIP_PHASE
    restick = side < 0
    periods = 0
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        middle = np.flatnonzero(others[a + 1 : b])  # at most one: the interval's largest
        if middle.size == 0:
            continue
        m = a + 1 + int(middle[0])
        if not lo <= (times[m] - times[a]) / (times[b] - times[a]) <= hi:
            continue
        if not slipping or (restick[a + 1 : m].any() and restick[m + 1 : b].any()):
            periods += 1
    if periods < 0.5 * (chain.size - 1):
        return 0
    return 1 if slipping else -1


def _chain(times: np.ndarray, heights: np.ndarray, period: float) -> np.ndarray:
    """Indices of the largest jumps one ``period`` apart through the train (time order).

    It starts from the strong jump nearest the middle of the record (a breakaway
    at the start of an event can be several times the steady jumps) and walks
    both ways: the next member is the largest jump within 20 % of a period of
    where it is due; across a missed cycle (up to :data:`CHAIN_MAX_SKIP`
    periods) it resumes at a jump of at least half the chain's typical size.
    """
    strong = np.flatnonzero(heights >= 0.7 * np.median(heights[heights >= np.median(heights)]))
    start = int(strong[np.argmin(np.abs(times[strong] - 0.5 * (times[0] + times[-1])))])
    chain = [start]
    for direction in (1, -1):
        current = start
        while True:
            found = None
            for skip in range(1, CHAIN_MAX_SKIP + 1):
                due = times[current] + direction * skip * period
                # the jumps within 20 % of a period of ``due``, among those a quarter
                # period around it (times are sorted: no pass over the whole train)
                lo, hi = np.searchsorted(times, (due - 0.25 * period, due + 0.25 * period))
                near = lo + np.flatnonzero(np.abs(times[lo:hi] - due) <= 0.2 * period)
                if skip > 1:
                    near = near[heights[near] >= 0.5 * np.median(heights[chain])]
                if near.size:
                    found = int(near[np.argmax(heights[near])])
                    break
            if found is None:
                break
            current = found
            chain.append(current)
    return np.array(sorted(set(chain)), dtype=int)


def find_impulses(x: np.ndarray, fs_hz: float, slip_onset_s: np.ndarray | None = None) -> Impulses:
    """Slip-onset and re-stick times from the jumps of an acceleration record.

    Method: the first difference |x[k] - x[k-1]| holds one spike per
    transition (module docstring). Its peaks at least
    :data:`MIN_IMPULSE_SPACING_S` apart and above :data:`CANDIDATE_FRACTION`
    of the typical largest jump (the median of the ``15 Hz * T`` largest
    peaks, at least 3) are candidates. A candidate is a slip onset when the
    jump lands on its own side of the local mean and a re-stick when it
    leaves from it (:func:`_jump_side`): the slip jump starts from the small
    sticking acceleration, the re-stick jump ends on it. The largest
    re-stick candidate between two slip onsets is that cycle's re-stick.

    Parameters
    ----------
    x : (N,) array
        Caliper (or rotor) acceleration, any unit.
    fs_hz : float
        Sample rate, Hz.
    slip_onset_s : array, optional
        Known slip-onset times, s; then only the re-sticks are searched.

    Returns
    -------
    Impulses
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 8:
        raise GroanmeterError(f"a stick-slip cycle needs a 1-D record of >= 8 samples, {x.shape=}")
    jump = np.abs(np.diff(x))
    spacing = max(2, int(round(MIN_IMPULSE_SPACING_S * fs_hz)))
    peaks, props = signal.find_peaks(jump, distance=spacing, height=0.0)
    heights = props["peak_heights"]
    if peaks.size < 2:
        raise GroanmeterError("no stick-slip impulses in the record")
    n_top = max(3, math.ceil(MIN_STICK_SLIP_HZ * x.size / fs_hz))
    typical = float(np.median(np.sort(heights)[-n_top:]))
    keep = heights >= CANDIDATE_FRACTION * typical
    peaks, heights = peaks[keep], heights[keep]
    if slip_onset_s is not None:
        onset_index = np.round(np.asarray(slip_onset_s, dtype=float) * fs_hz + 0.5).astype(int)
        onset_index = onset_index[(onset_index >= 1) & (onset_index < x.size)]
        if onset_index.size == 0:
            raise GroanmeterError("no slip onset inside the record")
        near = np.abs(peaks[:, None] + 1 - onset_index[None, :]).min(axis=1) <= spacing // 2
        is_slip = near
    else:
        is_slip, by_train = _classify_jumps(x, peaks, heights, fs_hz)
        onset_index = peaks[is_slip] + 1
        n_restick = int(np.count_nonzero(~is_slip))
        # a train whose slip class is empty, or (no train) too few slip-onset jumps
        smooth = not is_slip.any() if by_train else is_slip.sum() < SMOOTH_ONSET_RATIO * n_restick
        if smooth and n_restick > MIN_CYCLES:
            # smooth breakaway (mu(0) = mu_s, e.g. Stribeck friction): no slip-onset jump,
            # only the re-stick jumps; the onset is the kink before each re-stick
            restick_peaks = peaks[~is_slip]
            onset_index = _kink_onsets(x, restick_peaks, fs_hz)
            is_slip = np.zeros(peaks.size, dtype=bool)
    restick_peaks, restick_heights = peaks[~is_slip], heights[~is_slip]
    onset_index = np.asarray(onset_index, dtype=int)
    if onset_index.size == 0:
        raise GroanmeterError(f"no slip-onset jump among the record's {peaks.size} impulses")
    restick = np.full(onset_index.size, np.nan)
    jump_restick = np.full(onset_index.size, np.nan)
    restick_steps = step_sizes(x, restick_peaks)
    # each cycle's re-stick: the largest re-stick jump between its slip onset and the next
    cycle_of = np.searchsorted(onset_index, restick_peaks + 1, side="right") - 1
    inside = (cycle_of >= 0) & (cycle_of < onset_index.size)
    inside &= restick_peaks + 1 > onset_index[np.clip(cycle_of, 0, None)]
    for j in np.flatnonzero(inside)[np.argsort(restick_heights[inside], kind="stable")]:
        i = cycle_of[j]  # ascending heights: the largest of a cycle is written last
        restick[i] = (restick_peaks[j] + 0.5) / fs_hz
        jump_restick[i] = restick_steps[j]
    return Impulses(
        slip_onset_s=(onset_index - 0.5) / fs_hz,
        restick_s=restick,
        slip_onset_index=onset_index,
        jump_slip=step_sizes(x, np.clip(onset_index - 1, 0, jump.size - 1)),
        jump_restick=jump_restick,
    )


def _longest_run(ok: np.ndarray) -> slice:
    best, start = (0, 0), None
    for i, flag in enumerate(np.append(ok, False)):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    return slice(*best)


def steady_run(
    periods_s: np.ndarray,
    tolerance: float = STEADY_TOLERANCE,
    settled_tolerance: float = SETTLED_TOLERANCE,
) -> slice:
    """The steady orbit: a run of consecutive cycles with nearly the same period.

    First the longest run within ``tolerance`` of the median period (the
    orbit, not the onset or the end of the event); then, inside it, the
    longest run within ``settled_tolerance`` of that run's median, which
    drops the cycles still settling after the onset (the lightly damped
    driveline modes, paper Table 3, take about a second). The second stage is
    used when it keeps at least :data:`MIN_CYCLES` cycles.
    """
    if periods_s.size == 0:
        return slice(0, 0)
    median = float(np.median(periods_s))
    run = _longest_run(np.abs(periods_s - median) <= tolerance * median)
    inner = periods_s[run]
    if inner.size == 0:
        return run
    centre = float(np.median(inner))
    settled = _longest_run(np.abs(inner - centre) <= settled_tolerance * centre)
    if settled.stop - settled.start < MIN_CYCLES:
        return run
    return slice(run.start + settled.start, run.start + settled.stop)


def phase_averaged_cycle(
    x: np.ndarray,
    fs_hz: float,
    impulse_times_s: np.ndarray | None = None,
    *,
    n_points: int = 200,
    steady: bool = True,
) -> Cycle:
    """Cut at the slip-onset impulses, resample each cycle to ``n_points``, average.

    Parameters
    ----------
    x : (N,) array
        Caliper acceleration (g), the steady part of a groan event or more.
    fs_hz : float
        Sample rate, Hz.
    impulse_times_s : array, optional
        Slip-onset times (s from ``x[0]``); found by :func:`find_impulses`
        when not given.
    n_points : int
        Points per resampled cycle.
    steady : bool
        Average only the steady orbit (:func:`steady_run`); else every
        complete cycle.

    Returns
    -------
    Cycle

    Raises
    ------
    GroanmeterError
        Fewer than :data:`MIN_CYCLES` complete (steady) cycles.
    """
    if n_points < 8:
        raise ValueError(f"{n_points=} must be >= 8")
    x = np.asarray(x, dtype=float)
    impulses = find_impulses(x, fs_hz, impulse_times_s)
    onsets = impulses.slip_onset_index
    if onsets.size < MIN_CYCLES + 1:
        raise GroanmeterError(
            f"only {max(onsets.size - 1, 0)} stick-slip cycles found; need >= {MIN_CYCLES}"
        )
    periods = np.diff(impulses.slip_onset_s)
    run = steady_run(periods) if steady else slice(0, periods.size)
    if run.stop - run.start < MIN_CYCLES:
        raise GroanmeterError(
            f"only {run.stop - run.start} steady stick-slip cycles found; need >= {MIN_CYCLES}"
        )
    phase = np.arange(n_points) / n_points
    starts, ends = onsets[run.start : run.stop], onsets[run.start + 1 : run.stop + 1]
    where = starts[:, None] + phase[None, :] * (ends - starts)[:, None]
    cycles = np.interp(where.ravel(), np.arange(x.size), x).reshape(where.shape)
    waveform = cycles.mean(axis=0)
    rms = float(np.sqrt(np.mean(waveform**2)))
    if not rms > 0:
        raise GroanmeterError("the phase-averaged cycle is zero")
    slip = impulses.restick_s[run] - impulses.slip_onset_s[run]
    per = periods[run]
    jump_slip, jump_restick = impulses.jump_slip[run], impulses.jump_restick[run]
    with np.errstate(invalid="ignore"):
        breakaway = jump_slip / (jump_slip + jump_restick)
    return Cycle(
        phase=phase,
        waveform=waveform,
        std=cycles.std(axis=0),
        normalized=waveform / rms,
        rms=rms,
        periods_s=per,
        stick_s=per - slip,
        slip_s=slip,
        cycle_start_s=impulses.slip_onset_s[run],
        breakaway_shares=breakaway,
        impulses=impulses,
    )
