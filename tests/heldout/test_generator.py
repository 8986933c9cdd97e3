"""Tests of the held-out generator: its model, its solver, its recordings.

The model and solver are checked against the paper's numbers (matrices, Table 3
eigen-solutions, the Case I sample of section 7) and against groanmeter's fast
solver (two independent implementations agreeing); groanmeter is imported only
in that comparison and to read a written recording back.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import soundfile
from click.testing import CliRunner

from . import generator
from .forcing import CaseIRelease, FallRelease, NoisyRelease, Pedal, case_i_force
from .generator import (
    MIN_CYCLES,
    SETS,
    STREAMS,
    RecordingSpec,
    draw_params,
    draw_release,
    generate_recording,
    main,
    recording_seed,
    write_recording,
)
from .model import B, EnginePhase, Model, R
from .sensors import anti_alias, colored_noise, resonant_lowpass
from .solver import STICK, cycles, integrate


def paper_case_i(model, **forcing):
    """Integrate the paper's Case I from rest (eq. 13 under Td(0)) over 3 s.

    Returns (transitions, trajectory).
    """
    force = case_i_force(model.slip_line_n, **forcing)
    y0 = model.rest_state(force(0.0), drive_torque_nm=float(model.drive_torque(0.0)))
    trajectory, _, _ = integrate(model, force, 0.0, y0, STICK, 3.0)
    return trajectory.transitions, trajectory


def steady_orbit(transitions, start_s=1.0, end_s=2.0):
    """Median sticking and slipping time of the cycles in [start_s, end_s], s."""
    rows = cycles(transitions, start_s, end_s)
    return float(np.median(rows[:, 2] - rows[:, 1])), float(np.median(rows[:, 1] - rows[:, 0]))


# -- the model -----------------------------------------------------------------------------
def test_matrices_are_the_papers():
    """Assembled from springs and dampers, J, C, K equal paper eq. 3's matrices (Fig. 1 values)."""
    m = Model({})
    p = m.params
    K = [
        [p["kd"], -p["kd"], 0, 0],
        [-p["kd"], p["kd"] + p["kt"], 0, -p["kt"]],
        [0, 0, p["kb"], 0],
        [0, -p["kt"], 0, p["kt"]],
    ]
    C = [
        [p["cd"] + p["dd"], -p["cd"], 0, 0],
        [-p["cd"], p["cd"] + p["ct"], 0, -p["ct"]],
        [0, 0, p["cb"], 0],
        [0, -p["ct"], 0, p["ct"] + p["dt"]],
    ]
    np.testing.assert_array_equal(m.K, K)
    np.testing.assert_array_equal(m.C, C)
    np.testing.assert_array_equal(np.diag(m.J), [9.54, 0.652, 0.189, 73.1])
    assert m.slip_line_n == pytest.approx(1066.67, abs=0.01)


def _modes(A):
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 1e-6]
    order = np.argsort(lam.imag)
    return lam.imag[order] / (2 * np.pi), -lam.real[order] / np.abs(lam[order])


def test_eigen_solutions_are_table_3():
    """dt = 200: sticking 2.38/4.63/54.6 Hz (9.45/4.52/3.25 %), slipping 4.33/34.7/95.4 Hz."""
    m = Model({"dt": 200.0})
    f_stick, zeta_stick = _modes(m.linear[0])
    np.testing.assert_allclose(f_stick, [2.38, 4.63, 54.6], rtol=5e-3)
    np.testing.assert_allclose(zeta_stick, [0.0945, 0.0452, 0.0325], rtol=1e-2)
    f_slip, _ = _modes(m.linear[1])
    np.testing.assert_allclose(f_slip, [4.33, 34.75, 95.4], rtol=5e-3)


def test_rest_state_is_static_equilibrium():
    """Eq. 13: at rest the sticking accelerations vanish and the brake holds Tb_ST = Td."""
    for effects in ([], [{"name": "caliper_mode", "Jc": 0.05, "kc": 5e4, "cc": 2.0}]):
        m = Model({"Td": 70.0}, effects)
        y = m.rest_state(2000.0)
        dy = m.derivative(0.0, y, STICK, lambda t: 2000.0)
        np.testing.assert_allclose(dy, 0.0, atol=1e-9)
        assert float(m.sticking_torque(0.0, y)) == pytest.approx(70.0, rel=1e-12)


def test_sticking_locks_rotor_and_caliper_but_not_extra_modes():
    """While sticking r'' = b'' (eq. 14); a rotor-side or caliper-side extra DOF moves freely."""
    effects = [
        {"name": "rotor_mode", "Je": 0.1, "ke": 1e5, "ce": 3.0},
        {"name": "caliper_mode", "Jc": 0.05, "kc": 5e4, "cc": 2.0},
    ]
    m = Model({}, effects)
    assert m.coordinates == ("d", "r", "b", "t", "c", "e")
    y = m.rest_state(2000.0)
    y[4] += 1e-4  # displace c and e off their joints
    y[5] -= 2e-4
    acc = m.derivative(0.0, y, STICK, lambda t: 2000.0)[m.n :]
    assert acc[R] == acc[B] != 0.0
    assert acc[4] == pytest.approx(-5e4 * 1e-4 / 0.05)
    assert acc[5] == pytest.approx(1e5 * 2e-4 / 0.1)


def test_idle_state_is_the_rippled_steady_state():
    """With torque ripple the record starts in the stuck brake's periodic motion, not at rest."""
    ripple = {"name": "torque_ripple", "a": 0.3, "phase_rad": 0.5}
    m = Model({}, [ripple], engine=EnginePhase(24.0))
    y0 = m.idle_state(3000.0)
    _, y1, phase = integrate(m, lambda t: 3000.0, 0.0, y0, STICK, 10 / 24.0)
    assert phase == STICK
    np.testing.assert_allclose(y1[: m.n], y0[: m.n], atol=1e-12)
    rest = m.rest_state(3000.0)
    _, y2, _ = integrate(m, lambda t: 3000.0, 0.0, rest, STICK, 10 / 24.0)
    assert np.max(np.abs(y2[: m.n] - rest[: m.n])) > 1e-5
    np.testing.assert_array_equal(Model({}).idle_state(3000.0), Model({}).rest_state(3000.0))


def test_normal_force_feedback_and_lag():
    """Fn = Fcmd (1 + k_fb rb theta_b / x_ref); the lag state relaxes to Fcmd at rate 1/tau_h."""
    m = Model({}, [{"name": "normal_force_feedback", "k_fb": 0.3, "x_ref_m": 1e-4}])
    y = m.rest_state(1500.0)
    expected = 1500.0 * (1 + 0.3 * 0.12 * y[B] / 1e-4)
    assert float(m.normal_force(0.0, y, lambda t: 1500.0)) == pytest.approx(expected)
    lag = Model({}, [{"name": "hydraulic_lag", "tau_h": 0.05}])
    y = lag.rest_state(1000.0)
    assert lag.derivative(0.0, y, STICK, lambda t: 1500.0)[-1] == pytest.approx(500.0 / 0.05)


# -- the solver ----------------------------------------------------------------------------
def test_case_i_sample_reproduces_the_reference():
    """Paper section 7 / docs/model.md section 3.3: gamma 300 N, beta 50, L 2 s, dt 600, eps 0.99.

    First slip 0.05293 s, first re-stick 0.06042 s, 144 transitions, steady orbit
    0.01966 s sticking + 0.00754 s slipping (36.76 Hz).
    """
    transitions, _ = paper_case_i(Model({}), gamma_n=300.0, beta_per_s=50.0, length_s=2.0)
    assert (transitions[0].kind, round(transitions[0].time_s, 5)) == ("slip", 0.05293)
    assert (transitions[1].kind, round(transitions[1].time_s, 5)) == ("stick", 0.06042)
    assert len(transitions) == 144
    stick_s, slip_s = steady_orbit(transitions)
    assert (round(stick_s, 5), round(slip_s, 5)) == (0.01966, 0.00754)
    assert 1 / (stick_s + slip_s) == pytest.approx(36.76, abs=0.01)


def test_grazing_breakaway_is_not_stepped_over():
    """Reconstructed Case II at gamma = 150 N (dt 200): the 30.9 Hz orbit of a fine reference.

    A grazing breakaway that only the guard samples inside each step see; checking the
    guard at step ends only (5e-4 s steps) jumps to an 84.7 Hz orbit instead.
    """
    m = Model({"dt": 200.0})
    beta = math.atanh(0.995) / 0.4
    f0, low = m.slip_line_n + 10.0, m.slip_line_n - 150.0

    def force(t):
        return f0 - (f0 - low) * np.tanh(beta * t)

    def orbit_hz(**options):
        traj, _, _ = integrate(m, force, 0.0, m.rest_state(f0), STICK, 3.0, **options)
        rows = cycles(traj.transitions, 2.0, 3.0)
        return len(traj.transitions), 1 / float(np.median(np.diff(rows[:, 0])))

    n, f = orbit_hz()
    assert n == 191
    assert f == pytest.approx(30.91, abs=0.01)
    n_end_only, f_end_only = orbit_hz(guard_samples=1, max_step_s=5e-4)
    assert f_end_only > 80.0


def test_a_slip_under_a_singular_stribeck_law_departs():
    """delta < 1: mu(|v|) is not Lipschitz at v = 0 and the first dense samples of a slip
    sit at v ~ -1e-6; that must not end the slip at once (a breakaway met in the effects
    set: the slip lasts 7.0 ms, then sticks)."""
    params = {
        "Jd": 9.451820573358912,
        "Jr": 0.6206119480977714,
        "Jb": 0.19451975546552397,
        "Jt": 73.38445136945562,
        "kd": 9587.592463960083,
        "kt": 24034.661180404633,
        "kb": 67852.55233190785,
        "cd": 0.9524030868691601,
        "ct": 12.720691550131923,
        "cb": 4.13496960415064,
        "dt": 221.5475898510549,
        "Td": 77.23975328907738,
        "mu_s": 0.512541524706789,
        "mu_k": 0.36941612828333276,
    }
    m = Model(
        params, [{"name": "stribeck", "vs": 0.02680424699340734, "delta": 0.6430576138514879}]
    )
    t0 = 8.98544766073273
    y0 = [
        0.16405128831778967,
        0.15597245113076705,
        0.0011737607005313623,
        0.15606364686123927,
        0.0007587621389831859,
        -0.0002670067596669493,
        -0.0002670067596669493,
        -0.0014212052103545945,
    ]

    def force(t):
        return 1294.8533254669758 - 667.063268331276 * (t - t0)

    trajectory, _, _ = integrate(m, force, t0, np.array(y0), 1, t0 + 0.05)
    first = trajectory.transitions[0]
    assert first.kind == "stick"
    assert first.time_s - t0 == pytest.approx(0.0070193, abs=1e-6)


#: name: (parameters, effects, Case I forcing, first-transition tolerance s, orbit rel. tol.).
#: groanmeter's fast solver is exact for the linear phases and second order in a
#: state-dependent effect (predictor-corrector), hence the looser Stribeck tolerances;
#: delta < 1 makes the friction law singular at v = 0.
CROSS_CHECKS = {
    "perturbed": (
        {"mu_s": 0.55, "mu_k": 0.38, "kb": 60000.0, "cb": 5.5, "dt": 300.0, "Td": 80.0},
        [],
        {"gamma_n": 250.0, "beta_per_s": 40.0, "length_s": 1.5},
        1e-8,
        1e-6,
    ),
    "stribeck_singular": (
        {"dt": 220.0, "mu_s": 0.51, "mu_k": 0.37},
        [{"name": "stribeck", "vs": 0.027, "delta": 0.64}],
        {"gamma_n": 200.0, "beta_per_s": 40.0, "length_s": 1.5},
        5e-5,
        5e-4,
    ),
    "caliper_mode": (
        {"dt": 400.0},
        [{"name": "caliper_mode", "Jc": 0.06, "kc": 52000.0, "cc": 2.0}],
        {"gamma_n": 300.0, "beta_per_s": 50.0, "length_s": 1.5},
        1e-8,
        1e-6,
    ),
    "torque_ripple": (
        {},
        [{"name": "torque_ripple", "a": 0.3, "phase_rad": 0.5, "f_hz": 24.0}],
        {"gamma_n": 300.0, "beta_per_s": 50.0, "length_s": 1.5},
        1e-8,
        1e-6,
    ),
    "hydraulic_lag": (
        {},
        [{"name": "hydraulic_lag", "tau_h": 0.05}],
        {"gamma_n": 300.0, "beta_per_s": 50.0, "length_s": 1.5},
        1e-8,
        1e-6,
    ),
}


@pytest.mark.parametrize("case", list(CROSS_CHECKS))
def test_agrees_with_groanmeters_fast_solver(case):
    """Two independent implementations: the same transitions and orbit (Case I, 3 s)."""
    from groanmeter.effects.registry import parse_effect
    from groanmeter.model.parameters import ModelParams
    from groanmeter.model.system import ModelSystem
    from groanmeter.sim.fast import simulate_fast

    params, effects, forcing, time_tol_s, orbit_rtol = CROSS_CHECKS[case]
    m = Model(params, effects, engine=EnginePhase(24.0))
    mine, _ = paper_case_i(m, **forcing)
    force = case_i_force(m.slip_line_n, **forcing)
    specs = [
        e["name"] + ":" + ",".join(f"{k}={v}" for k, v in e.items() if k != "name") for e in effects
    ]
    system = ModelSystem(
        ModelParams(**m.params), force, [parse_effect(s) for s in specs], duration_s=3.0
    )
    theirs = simulate_fast(system, fs_hz=48000.0).transitions
    assert len(mine) == len(theirs) > 50
    assert [t.kind for t in mine] == [t.kind for t in theirs]
    for a, b in zip(mine[:6], theirs[:6], strict=True):
        assert a.time_s == pytest.approx(b.time_s, abs=time_tol_s)
    rows_mine, rows_theirs = cycles(mine, 0.5, 1.5), cycles(theirs, 0.5, 1.5)
    f_mine = 1 / np.median(np.diff(rows_mine[:, 0]))
    f_theirs = 1 / np.median(np.diff(rows_theirs[:, 0]))
    assert f_mine == pytest.approx(f_theirs, rel=orbit_rtol)


# -- forcing and sensors -------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["case_I", "fall", "noisy"])
def test_releases_join_the_applied_levels_and_cross_the_slip_line(kind):
    rng = np.random.default_rng(3)
    release = draw_release(rng, kind, slip_line_n=1000.0, slot=(2.0, 6.0), applied_before_n=2000.0)
    assert isinstance(
        release, {"case_I": CaseIRelease, "fall": FallRelease, "noisy": NoisyRelease}[kind]
    )
    pedal = Pedal(2000.0)
    pedal.set_release(0, release)
    assert 2.0 + 0.3 <= release.start_s and release.end_s <= 6.0 - 0.45
    t = np.linspace(0.0, 8.0, 20001)
    f = pedal(t)
    np.testing.assert_allclose(f[t <= release.start_s], 2000.0)
    np.testing.assert_allclose(f[t >= release.end_s], release.applied_after_n)
    assert f.min() < 1000.0 - 15.0
    assert np.max(np.abs(np.diff(f))) < 10.0  # no jumps beyond Case I's own 1 % step
    scalar = np.array([pedal(float(x)) for x in t[::50]])
    np.testing.assert_allclose(scalar, f[::50], rtol=1e-12)


def test_sensor_filters():
    """Mounted resonance: unity at DC, about Q at f0; anti-alias: 80 dB down from 0.55 fs_out."""
    from scipy.signal import sosfreqz

    fs = 96000.0
    sos = resonant_lowpass(5000.0, 20.0, fs)
    _, h = sosfreqz(sos, worN=[1.0, 5000.0], fs=fs)
    assert abs(h[0]) == pytest.approx(1.0, rel=1e-6)
    assert abs(h[1]) == pytest.approx(20.0, rel=0.02)
    f, h = sosfreqz(anti_alias(48000.0, fs), worN=4096, fs=fs)
    assert np.all(20 * np.log10(np.abs(h[f >= 0.55 * 48000.0]) + 1e-30) <= -79.9)
    assert np.all(np.abs(20 * np.log10(np.abs(h[f <= 0.42 * 48000.0]))) <= 0.051)
    rng = np.random.default_rng(0)
    for color, slope in (("white", 0.0), ("pink", -1.0), ("brown", -2.0)):
        x = colored_noise(rng, 1 << 16, 1000.0, color)
        spectrum = np.abs(np.fft.rfft(x)) ** 2
        freq = np.fft.rfftfreq(x.size, 1e-3)
        band = (freq > 5) & (freq < 400)
        fitted = np.polyfit(np.log(freq[band]), np.log(spectrum[band]), 1)[0]
        assert fitted == pytest.approx(slope, abs=0.1)


def test_engine_phase_integrates_its_frequency():
    engine = EnginePhase(24.0, [(0.2, 0.1, 0.5), (0.1, 0.3, -1.0)])
    t = np.linspace(0.0, 10.0, 200001)
    psi = engine(t)
    numeric = (
        2
        * np.pi
        * np.concatenate(
            [
                [0.0],
                np.cumsum(
                    0.5 * (engine.frequency_hz(t[1:]) + engine.frequency_hz(t[:-1])) * np.diff(t)
                ),
            ]
        )
    )
    np.testing.assert_allclose(psi, numeric, atol=1e-6)
    assert np.ptp(engine.frequency_hz(t)) <= 0.6 + 1e-12


# -- recordings ----------------------------------------------------------------------------
SHORT = RecordingSpec(("stribeck",), brake_channel="force", n_releases=1, duration_s=3.0)


@pytest.fixture(scope="module")
def short_recording():
    return generate_recording(SHORT, 12345)


def test_recording_is_reproducible_bit_for_bit(short_recording):
    again = generate_recording(SHORT, 12345)
    assert np.array_equal(again.data, short_recording.data)
    assert json.dumps(again.truth["releases"]) == json.dumps(short_recording.truth["releases"])
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(12346).spawn(len(STREAMS))]
    other = draw_params(streams[STREAMS.index("model")])
    assert other["mu_s"] != short_recording.truth["params"]["mu_s"]


def test_recording_truth(short_recording):
    truth = short_recording.truth
    assert truth["effects"][0]["name"] == "stribeck"
    assert 0.01 <= truth["effects"][0]["vs"] <= 0.2
    (release,) = truth["releases"]
    assert release["n_cycles"] >= MIN_CYCLES
    assert release["forcing"]["start_s"] < release["groan_start_s"] < release["groan_end_s"]
    assert release["groan_end_s"] < truth["duration_s"]
    assert 15.0 < release["orbit_hz"] < 150.0
    p = truth["params"]
    assert 0.5 <= p["mu_s"] <= 0.7 and 0.6 <= p["mu_k"] / p["mu_s"] <= 0.75
    assert 150.0 <= p["dt"] <= 700.0
    assert short_recording.data.shape == (int(3.0 * truth["sample_rate_hz"]), 5)


def test_written_recording_reads_back_with_groanmeter(short_recording, tmp_path):
    """The sidecar format is the project's: groanmeter's reader sees the channels and units."""
    from groanmeter.io.readers import open_recording

    entry = write_recording(short_recording, tmp_path / "rec.flac")
    assert entry["effects"] == ["stribeck"]
    sidecar = json.loads((tmp_path / "rec.json").read_text())
    assert [c["name"] for c in sidecar["channels"]] == [
        "strut",
        "caliper",
        "wheel_arch",
        "driver_ear",
        "brake_force",
    ]
    assert json.loads((tmp_path / "rec.truth.json").read_text())["seed"]["entropy"] == 12345
    recording = open_recording(tmp_path / "rec.flac")
    assert recording.sample_rate_hz == short_recording.sample_rate_hz
    caliper = recording.read("caliper")
    np.testing.assert_allclose(caliper, short_recording.data[:, 1], atol=3e-6 * np.ptp(caliper))
    raw, fs = soundfile.read(tmp_path / "rec.flac")
    assert fs == short_recording.sample_rate_hz and np.max(np.abs(raw)) <= 0.81


def test_float_wav_has_no_write_time(short_recording, tmp_path):
    """libsndfile stamps a float WAV's PEAK chunk with the time; cleared so files repeat."""
    write_recording(short_recording, tmp_path / "rec.wav")
    head = (tmp_path / "rec.wav").read_bytes()[:256]
    at = head.find(b"PEAK")
    assert at > 0 and head[at + 12 : at + 16] == bytes(4)
    data, _ = soundfile.read(tmp_path / "rec.wav", dtype="float32")
    np.testing.assert_array_equal(data, short_recording.data.astype(np.float32))


def test_sets_have_the_stated_sizes():
    sizes = {name: len(specs) for name, specs in SETS.items()}
    assert sizes == {
        "controls": 30,
        "effects": 24,
        "two_effects": 4,
        "unknown_effect": 3,
        "smoke": 3,
        "campaign": 20,
    }
    effects = [spec.effects for spec in SETS["effects"]]
    assert effects.count(("hydraulic_lag",)) == 4
    assert [s.brake_channel for s in SETS["effects"] if s.effects == ("hydraulic_lag",)] == [
        "force",
        "force",
        "force",
        None,
    ]
    # the campaign keeps its kinds: 2 of each identifiable effect, 2 ripples, 2 lags (one
    # with a force channel), 10 controls
    kinds = [(s.effects, s.brake_channel) for s in SETS["campaign"]]
    assert kinds.count(((), "draw")) == 10
    for name in ("stribeck", "caliper_mode", "pad_viscous", "torque_ripple"):
        assert sum(1 for e, _ in kinds if e == (name,)) == 2
    assert (("hydraulic_lag",), "force") in kinds and (("hydraulic_lag",), None) in kinds
    seeds = {recording_seed(name, i).generate_state(2).tobytes() for name in SETS for i in range(3)}
    assert len(seeds) == 3 * len(SETS)


def test_a_retired_round_is_remade_from_its_own_entropy():
    """--round 8 draws round 8's recordings (the README's two-effect example is its
    two_effects-01: a caliper mode Jc 0.045 on kc 29 300 and a viscous pad c_v 39), today's
    sets draw others, and a round that cannot be remade is refused."""
    old = generator.recording_seed("two_effects", 1, 8)
    assert old.entropy == generator.RETIRED_ROUNDS[8]["two_effects"]
    assert generator.recording_seed("two_effects", 1).entropy != old.entropy
    rng = np.random.default_rng(old.spawn(len(generator.STREAMS))[1])  # the model stream
    generator.draw_params(rng)
    engine = generator.draw_engine(rng)
    pad, mode = (
        generator.draw_effect(rng, name, engine) for name in ("pad_viscous", "caliper_mode")
    )
    assert pad["c_v"] == pytest.approx(39.4337, rel=1e-5)
    assert (mode["Jc"], mode["kc"]) == (pytest.approx(0.045395, rel=1e-4), pytest.approx(29310.35))
    with pytest.raises(KeyError, match="cannot be remade"):
        generator.recording_seed("controls", 0, 3)


def test_cli_writes_one_recording_and_the_manifest(tmp_path, monkeypatch):
    """The CLI on a set shrunk to short recordings (the real sets take minutes)."""
    tiny = RecordingSpec(brake_channel="pressure", n_releases=1, duration_s=3.0)
    monkeypatch.setitem(generator.SETS, "smoke", [tiny, tiny])
    args = ["--set", "smoke", "--out", str(tmp_path), "--index", "1", "--accel-unit", "m/s^2"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert [r["name"] for r in manifest["recordings"]] == ["smoke-01"]
    assert manifest["complete"] is False
    sidecar = json.loads((tmp_path / "smoke-01.json").read_text())
    units = {c["name"]: c["unit"] for c in sidecar["channels"]}
    assert units == {
        "strut": "m/s^2",
        "caliper": "m/s^2",
        "wheel_arch": "Pa",
        "driver_ear": "Pa",
        "line_pressure": "bar",
    }
    truth = json.loads((tmp_path / "smoke-01.truth.json").read_text())
    assert truth["seed"]["spawn_key"] == [1]
    assert 300.0 <= truth["sensors"]["brake"]["n_per_bar"] <= 700.0
    assert not list(tmp_path.glob(".*tmp"))


def test_cli_refuses_an_unknown_index(tmp_path):
    result = CliRunner().invoke(main, ["--set", "smoke", "--out", str(tmp_path), "--index", "7"])
    assert result.exit_code != 0
    assert "index 7" in result.output
    assert not (tmp_path / "manifest.json").exists()
