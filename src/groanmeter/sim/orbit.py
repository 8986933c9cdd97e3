"""Steady-orbit summary and motion-type classification of a simulated record.

Reads only the transition log and the accelerations of a
:class:`~groanmeter.sim.result.SimResult` (either solver), so it applies to
any solver's output. A *cycle* runs from one slip onset to the next: its
slipping part ends at the re-stick (eq. 9), its sticking part at the next
breakaway (eq. 7). Motion types follow the paper's Case II discussion
(docs/model.md section 2.6): stuck, stick-slip orbits with one or more stick phases
per period (the paper's Types I-III of growing complexity), steady sliding
(Type IV), or irregular.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from groanmeter.model.system import CALIPER, ROTOR

MotionType = Literal["stuck", "steady sliding", "stick-slip", "irregular"]
#: Longest orbit (stick phases per period) that classify_motion looks for.
MAX_STICK_PHASES = 8


def cycles(result, *, start_s: float = 0.0, end_s: float | None = None) -> np.ndarray:
    """Complete stick-slip cycles as rows (slip onset s, re-stick s, next slip onset s).

    Only cycles lying wholly in [start_s, end_s] and whose slip ends in a
    stick (not a reversal) are returned; shape (m, 3).
    """
    end_s = np.inf if end_s is None else end_s
    rows = []
    trans = result.transitions
    for a, b, c in zip(trans, trans[1:], trans[2:], strict=False):
        if (a.kind, b.kind, c.kind) == ("slip", "stick", "slip") and (
            a.time_s >= start_s and c.time_s <= end_s
        ):
            rows.append((a.time_s, b.time_s, c.time_s))
    return np.array(rows, dtype=float).reshape(-1, 3)


def _steadiest(periods: np.ndarray, tolerance: float) -> tuple[int, int]:
    """(start, stop) of the longest, then latest, run whose periods agree to ``tolerance``.

    Agreement: (max - min) <= tolerance * min over the run.
    """
    values = [float(p) for p in periods]
    best = (0, 0)
    for start in range(len(values)):
        lo = hi = values[start]
        stop = start + 1
        while stop < len(values):
            lo, hi = min(lo, values[stop]), max(hi, values[stop])
            if hi - lo > tolerance * lo:
                break
            stop += 1
        if stop - start >= best[1] - best[0]:
            best = (start, stop)
    return best


def summarize(result, *, steady_from_s: float | None = None, tolerance: float = 0.01) -> dict:
    """Transition counts, the steady orbit and peak accelerations of a run (paper sec. 7).

    Parameters
    ----------
    result : SimResult
    steady_from_s : float, optional
        Look for the steady orbit only after this time (s); default: anywhere.
    tolerance : float
        Relative agreement of orbit periods that counts as steady (default 1 %).

    Returns
    -------
    dict
        ``n_transitions``, ``first_slip_s``, ``first_stick_s`` (first re-stick),
        the steady orbit over its steadiest window of cycles (or of groups of
        k cycles for an orbit with k stick phases per period):
        ``steady_sticking_s`` and ``steady_slipping_s`` (per period),
        ``stick_slip_period_s``, ``stick_slip_frequency_hz``,
        ``stick_phases_per_period``, ``steady_window_s`` [start, end],
        ``steady_cycles``; peak |accelerations| ``peak_rotor_g``,
        ``peak_caliper_g`` (rb theta''/g) over the run and
        ``steady_peak_rotor_g``, ``steady_peak_caliper_g`` over the steady
        window; ``stick_slip_end_s``, the last re-stick when the run ends in
        a stick held longer than three of its stick phases (the stick-slip has
        ended; else None).
        Values that do not exist (no slip, no orbit) are None.
    """
    slips = result.transition_times("slip")
    sticks = result.transition_times("stick")
    out: dict = {
        "n_transitions": len(result.transitions),
        "first_slip_s": float(slips[0]) if slips.size else None,
        "first_stick_s": float(sticks[0]) if sticks.size else None,
        "peak_rotor_g": float(np.max(np.abs(result.accel_g(ROTOR)))),
        "peak_caliper_g": float(np.max(np.abs(result.accel_g(CALIPER)))),
        "steady_sticking_s": None,
        "steady_slipping_s": None,
        "stick_slip_period_s": None,
        "stick_slip_frequency_hz": None,
        "stick_phases_per_period": None,
        "steady_window_s": None,
        "steady_peak_rotor_g": None,
        "steady_peak_caliper_g": None,
        "steady_cycles": 0,
        "stick_slip_end_s": None,
    }
    table = cycles(result, start_s=steady_from_s or 0.0)
    if result.sticking[-1] and sticks.size and result.transitions[-1].kind == "stick":
        # ended: the last stick is held longer than three of the run's stick phases
        longest = float(np.max(table[:, 2] - table[:, 1], initial=0.0))
        if float(result.time_s[-1]) - sticks[-1] > 3.0 * longest:
            out["stick_slip_end_s"] = float(sticks[-1])
    for k in range(1, MAX_STICK_PHASES + 1):
        m = table.shape[0] // k
        if m < 3:
            break
        # groups of k consecutive cycles, ending with the last complete one
        groups = table[table.shape[0] - m * k :].reshape(m, k, 3)
        periods = groups[:, -1, 2] - groups[:, 0, 0]
        start, stop = _steadiest(periods, tolerance)
        if stop - start < 3:
            continue
        chosen = groups[start:stop]
        slipping = (chosen[:, :, 1] - chosen[:, :, 0]).sum(axis=1)
        sticking = (chosen[:, :, 2] - chosen[:, :, 1]).sum(axis=1)
        period = float(np.mean(periods[start:stop]))
        window = (result.time_s >= chosen[0, 0, 0]) & (result.time_s <= chosen[-1, -1, 2])
        out.update(
            steady_peak_rotor_g=float(np.max(np.abs(result.accel_g(ROTOR)[window]))),
            steady_peak_caliper_g=float(np.max(np.abs(result.accel_g(CALIPER)[window]))),
            steady_sticking_s=float(np.mean(sticking)),
            steady_slipping_s=float(np.mean(slipping)),
            stick_slip_period_s=period,
            stick_slip_frequency_hz=1.0 / period,
            stick_phases_per_period=k,
            steady_window_s=[float(chosen[0, 0, 0]), float(chosen[-1, -1, 2])],
            steady_cycles=int((stop - start) * k),
        )
        break
    return out


def classify_motion(result, *, window_s: float = 0.5, tolerance: float = 0.01) -> dict:
    """Motion type over the last ``window_s`` seconds of a run (paper Case II types).

    - ``"stuck"``: no slip in the window, or the last re-stick is held longer
      than three of the window's stick phases or half the window (the
      stick-slip has ended, as in Case I when Fn rises);
    - ``"steady sliding"``: slipping throughout the window, no re-stick;
    - ``"stick-slip"``: periodic: the smallest k (<= 8) such that the stick
      and slip durations repeat every k cycles within ``tolerance`` (relative
      to the longest), ``stick_phases_per_period`` = k;
    - ``"irregular"``: stick-slip that repeats with no k <= 8.

    Returns
    -------
    dict
        ``type``, ``stick_phases_per_period`` (k or None), ``frequency_hz``
        (1 / orbit period, or None), ``slip_rate_hz`` (slip onsets per second
        in the window), ``cycles`` (complete cycles in the window), ``window_s``.
    """
    t_end = float(result.time_s[-1])
    start = max(0.0, t_end - window_s)
    in_window = result.time_s >= start
    sticking = result.sticking[in_window]
    slips = result.transition_times("slip")
    n_slips = int(np.count_nonzero(slips >= start))
    out = {
        "type": "irregular",
        "stick_phases_per_period": None,
        "frequency_hz": None,
        "slip_rate_hz": n_slips / (t_end - start) if t_end > start else 0.0,
        "cycles": 0,
        "window_s": [start, t_end],
    }
    sticks = result.transition_times("stick")
    last_stick = float(sticks[-1]) if sticks.size else 0.0
    table = cycles(result, start_s=start)
    longest_stick = float(np.max(table[:, 2] - table[:, 1], initial=0.0))
    held = t_end - last_stick
    if np.all(sticking) or (
        result.sticking[-1] and held >= min(0.5 * (t_end - start), 3.0 * longest_stick)
    ):
        # no slip in the window, or the motion ended in a stick held for three of its
        # own stick phases (or half the window)
        out["type"] = "stuck"
        return out
    if not np.any(sticking):
        out["type"] = "steady sliding"
        return out
    out["cycles"] = int(table.shape[0])
    slip_d = table[:, 1] - table[:, 0]
    stick_d = table[:, 2] - table[:, 1]
    scale = max(float(np.max(stick_d, initial=0.0)), float(np.max(slip_d, initial=0.0)))
    for k in range(1, MAX_STICK_PHASES + 1):
        if table.shape[0] < 2 * k + 1:
            break
        repeats = np.all(np.abs(stick_d[k:] - stick_d[:-k]) <= tolerance * scale) and np.all(
            np.abs(slip_d[k:] - slip_d[:-k]) <= tolerance * scale
        )
        if repeats:
            periods = table[k:, 0] - table[:-k, 0]
            out.update(
                type="stick-slip",
                stick_phases_per_period=k,
                frequency_hz=float(1.0 / np.mean(periods)),
            )
            break
    return out
