"""Phase-averaged cycle, features and discrepancy (compare.cycle / features / discrepancy)."""

import numpy as np
import pytest

from groanmeter.compare.cycle import (
    CHAIN_MAX_SKIP,
    _chain,
    find_impulses,
    phase_averaged_cycle,
    pulse_autocorrelation,
    steady_run,
)
from groanmeter.compare.discrepancy import WEIGHTS, compare_features
from groanmeter.compare.features import extract_features, groan_onset_index
from groanmeter.errors import GroanmeterError, RecordingError
from groanmeter.io.recording import ArrayRecording
from groanmeter.model.forcing import CaseII
from groanmeter.model.parameters import ModelParams
from groanmeter.model.system import ModelSystem
from groanmeter.sim import simulate
from groanmeter.synth import synthesize

FS = 48000.0


def impulse_train(periods_s, slip_s, fs_hz=FS, lead_s=0.01):
    """A stick-slip-like acceleration: jump to -1.5 at each slip onset, ramp to +1 over the
    slip, jump back to a small sticking value at the re-stick (the model's two jumps)."""
    onsets = lead_s + np.concatenate([[0.0], np.cumsum(periods_s)])
    t = np.arange(int((onsets[-1] + lead_s) * fs_hz)) / fs_hz
    x = 0.05 * np.sin(2 * np.pi * 55.0 * t)  # sticking: the 54.6 Hz stick mode, small
    for start in onsets[:-1]:
        inside = (t >= start) & (t < start + slip_s)
        x[inside] = -1.5 + 2.5 * (t[inside] - start) / slip_s
    return x, onsets


def test_cycle_of_an_impulse_train_with_known_period():
    period, slip = 1 / 76.0, 0.004
    x, onsets = impulse_train(np.full(41, period), slip)  # 41 slips: 40 cycles
    cycle = phase_averaged_cycle(x, FS, n_points=200)
    assert cycle.n_cycles == 40
    assert cycle.frequency_hz == pytest.approx(76.0, abs=0.05)
    assert cycle.mean_slip_s == pytest.approx(slip, abs=1.5 / FS)
    assert cycle.mean_stick_s == pytest.approx(period - slip, abs=1.5 / FS)
    assert cycle.spread < 1e-3
    np.testing.assert_allclose(cycle.impulses.slip_onset_s, onsets[:-1], atol=1 / FS)
    # the averaged waveform is the template: -1.5 at the slip onset, ramp, sticking near 0
    assert cycle.waveform[0] == pytest.approx(-1.5, abs=0.05)
    slip_points = cycle.phase < slip / period
    assert np.all(np.diff(cycle.waveform[slip_points][1:]) > 0)
    assert np.max(np.abs(cycle.waveform[~slip_points][2:])) < 0.1
    assert np.sqrt(np.mean(cycle.normalized**2)) == pytest.approx(1.0)


def _chain_reference(times, heights, period):
    """cycle._chain as first written: every due time tested against the whole train."""
    strong = np.flatnonzero(heights >= 0.7 * np.median(heights[heights >= np.median(heights)]))
    start = int(strong[np.argmin(np.abs(times[strong] - 0.5 * (times[0] + times[-1])))])
    chain = [start]
    for direction in (1, -1):
        current = start
        while True:
            found = None
            for skip in range(1, CHAIN_MAX_SKIP + 1):
                due = times[current] + direction * skip * period
                near = np.flatnonzero(np.abs(times - due) <= 0.2 * period)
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


@pytest.mark.parametrize("seed", range(6))
def test_the_chain_search_equals_the_plain_whole_train_search(seed):
    """The windowed search of the period chain gives the plain search's chain exactly,
    on trains with jitter, missed cycles and ringing jumps between the members."""
    rng = np.random.default_rng(seed)
    period = rng.uniform(0.01, 0.03)
    members = np.cumsum(period * (1 + 0.05 * rng.standard_normal(80)))
    members = members[rng.random(members.size) > 0.15]  # missed cycles
    extra = rng.uniform(0, members[-1], 120)  # ringing, re-sticks
    times = np.sort(np.concatenate([members, extra]))
    heights = np.where(np.isin(times, members), 1.0, 0.4) * rng.uniform(0.6, 1.4, times.size)
    np.testing.assert_array_equal(
        _chain(times, heights, period), _chain_reference(times, heights, period)
    )


def test_the_averaged_cycles_equal_one_interpolation_per_cycle():
    """All cycles resampled in one np.interp call give, to the bit, the waveform of one
    call per cycle (the plain path)."""
    rng = np.random.default_rng(5)
    x, _ = impulse_train((1 / 76.0) * (1 + 0.02 * rng.standard_normal(40)), 0.004)
    x = x + 0.01 * rng.standard_normal(x.size)
    cycle = phase_averaged_cycle(x, FS, n_points=200, steady=False)
    onsets = cycle.impulses.slip_onset_index
    phase = np.arange(200) / 200
    plain = np.array(
        [
            np.interp(onsets[i] + phase * (onsets[i + 1] - onsets[i]), np.arange(x.size), x)
            for i in range(onsets.size - 1)
        ]
    )
    assert cycle.n_cycles == onsets.size - 1
    np.testing.assert_array_equal(cycle.waveform, plain.mean(axis=0))


def test_cycle_spread_of_a_jittered_train():
    rng = np.random.default_rng(3)
    periods = (1 / 76.0) * (1 + 0.02 * rng.standard_normal(60))
    x, _ = impulse_train(periods, 0.004)
    cycle = phase_averaged_cycle(x, FS, steady=False)
    expected = np.std(periods) / np.mean(periods)
    assert cycle.spread == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("alternation", [0.0, 0.02, 0.05, 0.09])
def test_a_period_doubled_train_is_read_one_cycle_per_slip(alternation):
    """Slips alternating in spacing (a period doubling) are each a slip onset: the rate stays
    the slip rate as the alternation grows, instead of halving at some threshold of it."""
    mean = 1 / 31.0
    periods = mean * (1 + alternation * np.resize([1.0, -1.0], 41))  # 41 slips: 40 cycles
    x, onsets = impulse_train(periods, 0.008)
    cycle = phase_averaged_cycle(x, FS, steady=False)
    assert cycle.n_cycles == 40
    assert cycle.frequency_hz == pytest.approx(31.0, rel=0.01)
    np.testing.assert_allclose(cycle.impulses.slip_onset_s, onsets[:-1], atol=1 / FS)
    assert cycle.mean_slip_s == pytest.approx(0.008, abs=1.5 / FS)
    steady = phase_averaged_cycle(x, FS)  # every slip's cycle within the steady tolerance
    assert steady.n_cycles >= 30 and steady.frequency_hz == pytest.approx(31.0, rel=0.01)


def test_a_strongly_alternating_train_is_read_one_cycle_per_period():
    """Slips 40 and 24 ms apart: per slip, no cycle would lie within the steady tolerance of
    the median; the orbit is read one cycle per period (two slips), steadily."""
    periods = np.resize([0.040, 0.024], 41)
    x, onsets = impulse_train(periods, 0.008)
    cycle = phase_averaged_cycle(x, FS)
    assert cycle.frequency_hz == pytest.approx(1 / 0.064, rel=0.01)
    assert cycle.n_cycles >= 15


def test_a_period_doubled_smooth_breakaway_is_read_one_cycle_per_slip():
    """A smooth breakaway (a kink, no jump) with alternating slip spacing: only the re-sticks
    jump, every other one mid-period; each slip is still a cycle, cut at its kink."""
    mean, slip = 1 / 31.0, 0.008
    periods = mean * (1 + 0.08 * np.resize([1.0, -1.0], 41))
    onsets = 0.01 + np.concatenate([[0.0], np.cumsum(periods)])
    t = np.arange(int((onsets[-1] + 0.01) * FS)) / FS
    x = np.zeros(t.size)
    for start in onsets[:-1]:
        inside = (t >= start) & (t < start + slip)
        tau = (t[inside] - start) / slip  # leaves the sticking value with a kink, in the
        x[inside] = 2 * tau - 3 * tau**2  # sense of the re-stick jump, which closes the slip
    cycle = phase_averaged_cycle(x, FS, steady=False)
    assert cycle.frequency_hz == pytest.approx(31.0, rel=0.01)
    assert cycle.n_cycles >= 38
    nearest = np.min(np.abs(cycle.impulses.slip_onset_s[:, None] - onsets[None, :-1]), axis=1)
    assert np.max(nearest) < 0.5e-3


def test_a_period_doubled_caliper_mode_orbit_gives_every_slip_as_an_onset():
    """A model on a period-2 orbit (a caliper mode; the slips 34 and 30.5 ms apart): the
    features' onsets are the simulator's slips, and the orbit is read at the slip rate."""
    from groanmeter.effects.registry import parse_effect

    p = ModelParams(mu_k=0.42, kb=77580.0, kt=20050.0, dt=690.7)
    forcing = CaseII(p.slip_line_force_n, gamma=231.9, tau_s=0.2)
    mode = parse_effect("caliper_mode:Jc=0.1197,kc=95170,cc=5.584")
    result = simulate(ModelSystem(p, forcing, [mode], duration_s=1.6), fs_hz=16000.0)
    slips = result.transition_times("slip")
    slips = slips[slips > 0.8]
    gaps = np.diff(slips)
    assert abs(np.mean(gaps[::2]) - np.mean(gaps[1::2])) > 0.05 * np.mean(gaps)  # period 2
    features = extract_features(result.to_recording(), window=(0.8, 1.6))
    assert features.overall.frequency_hz == pytest.approx(1 / np.mean(gaps), rel=0.01)
    cycle = phase_averaged_cycle(result.accel_g(2)[int(0.8 * 16000) :], 16000.0)
    onsets = cycle.impulses.slip_onset_s + 0.8
    nearest = np.min(np.abs(onsets[:, None] - slips[None, :]), axis=1)
    assert np.max(nearest) < 0.5e-3
    assert cycle.n_cycles >= 0.8 * (slips.size - 1)


@pytest.mark.parametrize("drift", [0.03, 0.06])
def test_a_drifting_period_is_not_taken_for_the_slips_duration(drift):
    """A release whose period still drifts (+-3 or 6 % over the event) while every slip lasts
    7 ms: the spacing of the two transitions is sharp and the period's peak is spread, yet
    the slips alone are the onsets, and the steady cycles are read at their own rate."""
    periods = 0.0277 * (1 + drift * np.linspace(-1, 1, 45))
    x, onsets = impulse_train(periods, 0.007)
    impulses = find_impulses(x, FS)
    np.testing.assert_allclose(impulses.slip_onset_s, onsets[:-1], atol=1 / FS)
    cycle = phase_averaged_cycle(x, FS)
    assert cycle.n_cycles >= 20
    assert cycle.mean_slip_s == pytest.approx(0.007, abs=1.5 / FS)


def test_given_impulse_times_are_used():
    x, onsets = impulse_train(np.full(20, 0.02), 0.006)
    cycle = phase_averaged_cycle(x, FS, impulse_times_s=onsets[:-1])
    assert cycle.n_cycles == 19
    assert cycle.period_s == pytest.approx(0.02, abs=1 / FS)


def test_steady_run_picks_the_longest_regular_stretch():
    periods = np.array([0.05, 0.03, 0.02, 0.02, 0.0201, 0.0199, 0.02, 0.04, 0.02, 0.02])
    run = steady_run(periods)
    assert (run.start, run.stop) == (2, 7)


def test_no_cycles_is_an_error():
    rng = np.random.default_rng(0)
    with pytest.raises(GroanmeterError, match="cycles"):
        phase_averaged_cycle(0.01 * rng.standard_normal(20000), FS)


@pytest.fixture(scope="module")
def sim60():
    p = ModelParams(dt=200.0)
    system = ModelSystem(p, CaseII(p.slip_line_force_n, gamma=60.0, tau_s=0.2), duration_s=1.6)
    return simulate(system, fs_hz=FS)


def test_impulses_match_the_simulated_transitions(sim60):
    """Every slip and re-stick of the orbit, to 2 samples. The first 0.3 s after the
    fall (slips 65, 64 and 30 ms apart) are not one orbit: the onsets are the train of
    the orbit's period (a chain), which does not follow them one by one."""
    result = sim60
    imp = find_impulses(result.accel_g(2), result.fs_hz)
    slips, sticks = result.transition_times("slip"), result.transition_times("stick")
    orbit = slips[slips > 0.3]
    found_orbit = imp.slip_onset_s[imp.slip_onset_s > 0.3]
    assert found_orbit.size == orbit.size
    np.testing.assert_allclose(found_orbit, orbit, atol=2 / FS)
    assert imp.slip_onset_s[0] == pytest.approx(slips[0], abs=2 / FS)  # the first breakaway
    in_orbit = imp.slip_onset_s > 0.3
    found = np.isfinite(imp.restick_s) & in_orbit
    assert found.sum() >= np.count_nonzero(sticks > 0.3) - 1
    nearest = np.min(np.abs(imp.restick_s[found][:, None] - sticks[None, :]), axis=1)
    assert np.max(nearest) <= 2 / FS


def test_breakaway_jump_is_the_friction_drop(sim60):
    """Paper's law (eq. 6-7): at breakaway the caliper acceleration jumps by
    rb^2 (mu_s - mu_k) Fn / (Jb g); the re-stick jump is the smaller one."""
    p = sim60.system.params
    i0 = int(0.8 * FS)
    cycle = phase_averaged_cycle(sim60.accel_g(2)[i0:], FS)
    onsets = cycle.impulses.slip_onset_index
    fn = sim60.normal_force_n[i0:][onsets]
    predicted_g = p.rb**2 * (p.mu_s - p.mu_k) * fn / (p.Jb * 9.80665)
    np.testing.assert_allclose(cycle.impulses.jump_slip, predicted_g, rtol=0.03)
    assert 0.5 < cycle.breakaway_share < 0.8
    assert cycle.breakaway_share == pytest.approx(np.median(cycle.breakaway_shares))


def test_breakaway_share_of_a_known_train():
    """Jumps of 1.5 (slip onset, from ~0 to -1.5) and ~1 (re-stick, from +1 to ~0)."""
    x, _ = impulse_train(np.full(12, 0.012), slip_s=0.007)
    cycle = phase_averaged_cycle(x, FS, steady=False)
    share = cycle.impulses.jump_slip / (cycle.impulses.jump_slip + cycle.impulses.jump_restick)
    assert cycle.breakaway_share == pytest.approx(np.nanmedian(share[:-1]), rel=1e-9)
    assert cycle.breakaway_share == pytest.approx(1.5 / 2.5, abs=0.03)


def test_features_of_a_simulation(sim60):
    rec = sim60.to_recording()
    features = extract_features(rec, window=(0.8, 1.6))
    seg = features.overall
    slips = sim60.transition_times("slip")
    slips = slips[(slips > seg.start_s - 1e-6) & (slips < seg.end_s + 1e-6)]
    assert seg.frequency_hz == pytest.approx(1 / np.mean(np.diff(slips)), rel=1e-3)
    assert seg.spectral_frequency_hz == pytest.approx(seg.frequency_hz, rel=0.01)
    assert seg.order_ratios[0] == 1.0
    assert seg.band_share.sum() == pytest.approx(1.0)
    assert seg.band_centre_hz.min() >= 50 and seg.band_centre_hz.max() < 500
    assert 0 < seg.slip_fraction < 1
    assert seg.q["Q1"] > 1.0  # the slip-onset jump alone is ~1.5 g
    assert features.has_force  # the simulated recording carries normal_force


def test_features_against_themselves_give_zero_error(sim60):
    features = extract_features(sim60.to_recording(), window=(0.8, 1.6))
    d = compare_features(features, features)
    assert d.error == pytest.approx(0.0, abs=1e-12)
    assert d.cycle_residual == pytest.approx(0.0, abs=1e-12)
    assert d.n_observations == d.residual_vector.size > 200


def test_different_mu_k_gives_a_clear_error(sim60):
    measured = extract_features(sim60.to_recording(), window=(0.8, 1.6))
    p = ModelParams(dt=200.0, mu_k=0.45)
    other = simulate(
        ModelSystem(p, CaseII(p.slip_line_force_n, gamma=60.0, tau_s=0.2), duration_s=1.6),
        fs_hz=FS,
    )
    d = compare_features(measured, extract_features(other.to_recording(), window=(0.8, 1.6)))
    # the amplitude is not compared (unknown sensor gain): the shape alone tells them apart
    assert d.error > 0.03
    modelled = extract_features(other.to_recording(), window=(0.8, 1.6)).overall
    assert d.gain_ratio == pytest.approx(np.sqrt(measured.overall.q["Q2"] / modelled.q["Q2"]))
    assert np.sum(d.residual_vector**2) == pytest.approx(d.error**2)
    assert set(d.worst) <= set(WEIGHTS)
    breakaway = d.components["breakaway_share"]
    assert breakaway.weight == WEIGHTS["breakaway_share"] > 0
    assert breakaway.error == pytest.approx(breakaway.simulated - breakaway.measured)
    assert breakaway.measured == pytest.approx(measured.overall.breakaway_share)
    assert d.failing_part in ("slip", "stick")
    parts = d.cycle_parts
    assert parts["slip"]["share"] + parts["stick"]["share"] == pytest.approx(1.0)
    assert any("cycle residual" in line for line in d.where_it_fails())
    assert len(d.bands) == 3


def test_unknown_channel_is_a_recording_error(sim60):
    with pytest.raises(RecordingError, match="unknown channel"):
        extract_features(sim60.to_recording(), channel="strut")


def test_idle_recording_has_no_features():
    rng = np.random.default_rng(1)
    rec = ArrayRecording(0.02 * rng.standard_normal(48000), FS, ["caliper"])
    with pytest.raises(GroanmeterError):
        extract_features(rec)


@pytest.mark.parametrize("gamma", [60.0, 200.0])
def test_stribeck_cycles_are_cut_without_a_slip_onset_jump(gamma):
    """mu(0) = mu_s: no acceleration jump at breakaway; cycles still found, right period."""
    from groanmeter.effects.registry import parse_effect

    p = ModelParams(dt=200.0)
    forcing = CaseII(p.slip_line_force_n, gamma=gamma, tau_s=0.2)
    system = ModelSystem(p, forcing, [parse_effect("stribeck:vs=0.05")], duration_s=1.6)
    result = simulate(system, fs_hz=FS)
    x = result.accel_g(2)
    i0 = int(0.8 * FS)
    cycle = phase_averaged_cycle(x[i0:], FS)
    slips = result.transition_times("slip")
    slips = slips[slips > 0.8]
    true_period = np.mean(np.diff(slips))
    assert cycle.n_cycles >= 20
    assert cycle.period_s == pytest.approx(true_period, rel=2e-3)
    onsets = cycle.impulses.slip_onset_s + 0.8
    nearest = np.min(np.abs(onsets[:, None] - slips[None, :]), axis=1)
    assert np.median(nearest) <= 0.3e-3  # the kink is the breakaway, not just a phase
    assert 0 < cycle.slip_fraction < 1
    assert cycle.breakaway_share < 0.15  # no breakaway jump: only the kink's slope
    # the features see the signal at 8 kHz, low-passed at 1.5 kHz: the kink is smoothed but
    # the breakaway share stays far below the paper's law's (about 0.55)
    features = extract_features(result.to_recording(), window=(0.8, 1.6))
    assert features.overall.frequency_hz == pytest.approx(1 / true_period, rel=2e-3)
    assert features.overall.breakaway_share < 0.25


# -- the groan onset -----------------------------------------------------------------
def test_the_onset_is_the_first_impulse_of_the_growing_groan_not_an_earlier_creak():
    fs, f = 8000.0, 40.0
    x = 0.01 * np.random.default_rng(0).standard_normal(int(2 * fs))
    x[int(0.3 * fs)] = 2.0  # an isolated creak 0.5 s before the groan
    on = int(0.8 * fs)
    for k, i in enumerate(range(on, x.size, int(fs / f))):
        x[i] += min(1.0, 0.1 * (k + 1)) * 2.0  # grows to full amplitude in 10 cycles
    steady = slice(int(1.5 * fs), x.size)
    index = groan_onset_index(x, steady, fs / f)
    # 0.25 of the peak: the third impulse (0.3 x 2 g), not the creak nor the noise
    assert index == on + 2 * int(fs / f)


def test_a_measured_events_onset_is_near_the_synths_first_slip():
    data, channels, truth = synthesize(
        seed=3, n_events=2, duration_s=8.0, fs_hz=16000.0, variation="nominal"
    )
    features = extract_features(ArrayRecording(data, 16000.0, channels))
    first_slips = [e["groan_onset_s"] for e in truth["events"]]
    for event in features.events:
        nearest = min(first_slips, key=lambda t: abs(t - event.onset_s))
        # the rule waits for a quarter of the peak: up to a few cycles after the first slip
        assert 0.0 <= event.onset_s - nearest < 0.2, (event.onset_s, nearest)
        assert event.onset_s < event.start_s


def test_a_record_without_slip_onsets_is_a_groanmeter_error(monkeypatch):
    """No slip onset (none given inside the record, or every jump classed a re-stick
    with too few for the kink rule) is a GroanmeterError that callers turn into "no
    cycles", not an IndexError from an empty onset list (seen on a fitted release)."""
    from groanmeter.compare import cycle

    fs_hz = 8000.0
    t = np.arange(int(0.5 * fs_hz)) / fs_hz
    x = (t >= 0.2).astype(float) + (t >= 0.35)
    x -= x.mean()
    assert find_impulses(x, fs_hz).slip_onset_index.size == 2  # two jumps, both onsets
    with pytest.raises(GroanmeterError, match="no slip onset inside the record"):
        find_impulses(x, fs_hz, slip_onset_s=np.array([1.0, 2.0]))  # all after the end
    monkeypatch.setattr(
        cycle, "_classify_jumps", lambda x, p, h, fs: (np.zeros(p.size, bool), True)
    )
    with pytest.raises(GroanmeterError, match="no slip-onset jump among the record's 2 impulses"):
        find_impulses(x, fs_hz)


def test_order_ratios_ignore_an_engine_idle_next_to_the_groan():
    """A 21.5 Hz train with a strong idle series at 23.3 Hz (and its orders) beside it:
    the order ratios are the train's own (the phase-averaged cycle's harmonics), where a
    spectrum's peaks near k f0 would be the idle's."""
    from groanmeter.compare.features import segment_features

    period = 1 / 21.5
    x, _ = impulse_train(np.full(60, period), slip_s=0.012)
    t = np.arange(x.size) / FS
    idle = sum(a * np.sin(2 * np.pi * k * 23.3 * t + k) for k, a in ((1, 3.0), (2, 1.5), (3, 1.5)))
    clean = segment_features(x, FS, label="clean")
    noisy = segment_features(x + idle, FS, label="idle")
    assert noisy.frequency_hz == pytest.approx(21.5, rel=0.01)
    # the discrepancy's measure: ln of the ratio (the idle, twice the train's RMS, leaks
    # in by what 60 cycles do not average out)
    assert np.max(np.abs(np.log(noisy.order_ratios / clean.order_ratios))) < 0.3
    assert noisy.spectral_frequency_hz == pytest.approx(21.5, rel=0.05)


@pytest.mark.parametrize("seed", range(6))
def test_the_pulse_autocorrelation_is_the_ffts(seed):
    """The pair sum against the plain reference: the FFT autocorrelation of the
    binned train, including pulses that share a bin and a train shorter than
    the lags asked for."""
    rng = np.random.default_rng(seed)
    n_pulses = int(rng.integers(3, 400))
    index = np.sort(rng.integers(0, int(rng.integers(50, 30000)), n_pulses))
    index[1] = index[0]  # two pulses in one bin add up
    weights = rng.random(n_pulses)
    pulses = np.zeros(index[-1] + 1)
    np.add.at(pulses, index, weights)
    n = 2 * pulses.size
    reference = np.fft.irfft(np.abs(np.fft.rfft(pulses, n=n)) ** 2, n=n)[: pulses.size]
    n_lags = min(pulses.size, 671)
    fast = pulse_autocorrelation(index, weights, n_lags)
    assert fast.shape == (n_lags,)
    np.testing.assert_allclose(fast, reference[:n_lags], rtol=0, atol=1e-9 * reference[0])


@pytest.mark.parametrize(
    ("order", "cutoff_hz", "fs_hz", "n"),
    [(8, 1500.0, 8000.0, 28), (8, 1500.0, 8000.0, 5000), (4, 40.0, 48000.0, 20000)],
)
def test_the_zero_phase_lowpass_is_scipys_sosfiltfilt_to_the_bit(order, cutoff_hz, fs_hz, n):
    from scipy.signal import butter, sosfiltfilt

    from groanmeter.compare.features import zero_phase_lowpass

    x = np.random.default_rng(n).normal(size=n).cumsum()
    sos = butter(order, cutoff_hz, fs=fs_hz, output="sos")
    np.testing.assert_array_equal(
        zero_phase_lowpass(x, order, cutoff_hz, fs_hz), sosfiltfilt(sos, x)
    )
    with pytest.raises(ValueError, match="padlen"):  # too short: scipy's own error
        zero_phase_lowpass(x[:5], order, cutoff_hz, fs_hz)


@pytest.mark.parametrize("fs_hz", [16000.0, 44100.0, 48000.0, 12000.0, 8000.0])
def test_the_feature_signal_resamples_as_scipys_resample_poly_to_the_bit(fs_hz):
    """The anti-alias filter designed once per ratio is resample_poly's own design."""
    from fractions import Fraction

    from scipy.signal import resample_poly

    from groanmeter.compare.features import (
        FEATURE_LOWPASS_HZ,
        FEATURE_RATE_HZ,
        feature_signal,
        zero_phase_lowpass,
    )

    x = np.random.default_rng(int(fs_hz)).normal(size=int(0.4 * fs_hz)).cumsum()
    ratio = Fraction(FEATURE_RATE_HZ / fs_hz).limit_denominator(2000)
    plain = x if ratio == 1 else resample_poly(x, ratio.numerator, ratio.denominator)
    expected = zero_phase_lowpass(plain, 8, FEATURE_LOWPASS_HZ, FEATURE_RATE_HZ)
    for _ in range(2):  # the second call uses the cached taps
        np.testing.assert_array_equal(feature_signal(x, fs_hz), expected)
