"""Synthetic measured-like recordings: determinism, format, truth, sensor paths, presets."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import butter, sosfreqz

import groanmeter.synth as synth
from groanmeter.cli.main import cli
from groanmeter.errors import ModelError
from groanmeter.io import open_recording
from groanmeter.synth import (
    BrakeSensor,
    ReleaseForcing,
    colored_noise,
    draw_forcing,
    draw_rig,
    draw_vehicle_params,
    synthesize,
    truth_path,
    write_synth,
)

FS = 8000.0  # low rate keeps these tests quick; the sensor paths stay below Nyquist


def _short(**kw):
    return synthesize(seed=kw.pop("seed", 3), n_events=2, duration_s=6.0, fs_hz=FS, **kw)


@pytest.mark.parametrize("variation", ["vehicle", "nominal"])
def test_same_seed_same_recording_other_seed_differs(variation):
    a, channels, truth = _short(variation=variation)
    b, _, _ = _short(variation=variation)
    c, _, _ = _short(seed=4, variation=variation)
    assert np.array_equal(a, b)
    assert a.shape == c.shape and not np.allclose(a, c)
    assert [ch.name for ch in channels] == ["strut", "caliper", "wheel_arch", "driver_ear"]
    assert truth["seed"] == 3 and len(truth["events"]) == 2
    assert truth["variation"] == variation and truth["sample_rate_hz"] == FS


#: sha256 of ``data.tobytes()`` of the first synth (before the presets; commit 4ed1504) for
#: ``_short()`` and for ``_short(effects=["hydraulic_lag:tau_h=0.08"], force_channel=True)``.
FIRST_SYNTH_SHA256 = {
    "plain": "389baa5d55e9431e3dbf30f7fb8c048b7502c70c4d314172b7a12cc8dffb8f70",
    "lag_force": "78e460a93c71b2b7ca3d37e1a4487564aabca39844e9e4cca644a067c5796439",
}


@pytest.mark.parametrize(
    "case, kw",
    [
        ("plain", {}),
        ("lag_force", {"effects": ["hydraulic_lag:tau_h=0.08"], "force_channel": True}),
    ],
)
def test_nominal_preset_is_the_first_synth_bit_for_bit(case, kw):
    data, _, truth = _short(variation="nominal", **kw)
    assert hashlib.sha256(data.tobytes()).hexdigest() == FIRST_SYNTH_SHA256[case]
    assert truth["redraws"] == 0 and truth["nominal_params"]["dt"] == 200.0


def test_events_groan_where_the_truth_says_and_idle_between():
    data, channels, truth = _short(variation="nominal")
    caliper = data[:, [c.name for c in channels].index("caliper")]
    for event in truth["events"]:
        assert event["n_slips"] > 3  # a real stick-slip event, not a creak
        on, off = event["groan_onset_s"], event["groan_end_s"]
        assert event["start_s"] < on < off < event["end_s"]
        inside = caliper[int(on * FS) : int(off * FS)]
        assert np.ptp(inside) > 1.0  # groan: g-level impulses (Table 1: 3.8 g)
    first = truth["events"][0]["start_s"]
    quiet = caliper[: int(first * FS)]
    assert 0.03 < np.ptp(quiet) < 0.4  # engine idle + noise only (Table 1: 0.127 g)


def test_parameters_are_perturbed_a_few_percent_and_recorded():
    _, _, truth = _short(variation="nominal")
    for name in ("mu_k", "kb"):
        ratio = truth["base_params"][name] / truth["nominal_params"][name]
        assert ratio != 1.0 and abs(ratio - 1) < 0.2


def test_force_channel_is_the_command_before_a_hydraulic_lag():
    data, channels, truth = _short(
        effects=["hydraulic_lag:tau_h=0.08"], force_channel=True, variation="nominal"
    )
    names = [c.name for c in channels]
    assert names[-1] == "normal_force" and channels[-1].unit == "N"
    assert truth["effects"] == [{"effect": "hydraulic_lag", "params": {"tau_h": 0.08}}]
    force = data[:, -1]
    event = truth["events"][0]
    slip_line = event["forcing"]["release"]["slip_line"]
    # the measured force crosses below the slip line before the lagged groan starts
    i0 = int(event["start_s"] * FS)
    below = i0 + np.argmax(force[i0:] < slip_line)
    assert below / FS < event["groan_onset_s"]


def test_release_forcing_falls_holds_and_reapplies():
    f = ReleaseForcing(
        slip_line=1000.0,
        gamma=200.0,
        applied_n=1200.0,
        fall_s=0.3,
        rise_s=0.1,
        fall_at_s=0.2,
        rise_at_s=1.5,
    )
    assert f(0.0) == pytest.approx(1200.0, abs=15)
    assert f(0.9) == pytest.approx(800.0, abs=1e-6)
    assert f(f.end_s) == pytest.approx(1200.0, abs=5)
    with pytest.raises(ModelError):
        ReleaseForcing(1000.0, 200.0, 1200.0, 0.3, 0.1, 1.0, 0.5)


def test_write_pcm24_with_scale_reads_back(tmp_path):
    path = tmp_path / "rec.wav"
    truth = write_synth(path, subtype="PCM_24", seed=5, n_events=2, duration_s=6.0, fs_hz=FS)
    side = json.loads((tmp_path / "rec.json").read_text())
    assert side["sample_rate"] == FS and all(c["scale"] != 1.0 for c in side["channels"])
    assert json.loads(truth_path(path).read_text()) == json.loads(json.dumps(truth))
    data, _, _ = synthesize(seed=5, n_events=2, duration_s=6.0, fs_hz=FS)
    with open_recording(path) as rec:
        back = rec.read_channels()
    full = np.max(np.abs(data), axis=0)
    assert np.max(np.abs(back - data), axis=0) == pytest.approx(0.0, abs=1e-5 * full.max())


def test_too_short_record_is_an_error():
    with pytest.raises(ModelError, match="too short"):
        synthesize(n_events=4, duration_s=4.0, fs_hz=FS)


def test_cli_synth_writes_three_files_and_reports(tmp_path):
    out = tmp_path / "r.wav"
    result = CliRunner().invoke(
        cli,
        [
            "synth",
            "--effect",
            "caliper_mode:Jc=0.05",
            "--seed",
            "2",
            "--events",
            "2",
            "--duration",
            "6",
            "--fs",
            str(FS),
            "--force-channel",
            "--json",
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["output"] == str(out) and len(report["events"]) == 2
    assert out.exists() and (tmp_path / "r.json").exists() and (tmp_path / "r.truth.json").exists()
    truth = json.loads((tmp_path / "r.truth.json").read_text())
    assert truth["effects"][0]["effect"] == "caliper_mode"
    with open_recording(out) as rec:
        assert rec.channel_names[-1] == "normal_force"


def test_cli_synth_bad_effect_is_one_line_error(tmp_path):
    result = CliRunner().invoke(
        cli, ["synth", "--effect", "no_such_effect", "-o", str(tmp_path / "x.wav")]
    )
    assert result.exit_code != 0
    assert "no_such_effect" in result.output
    assert not (tmp_path / "x.wav").exists()


# -- the vehicle preset: what is drawn, and from what ----------------------------------
def _within(values, lo, hi, *, fill=0.05):
    """All of ``values`` in [lo, hi], and they reach within ``fill`` of the span of both ends."""
    values = np.asarray(values, dtype=float)
    span = hi - lo
    assert values.min() >= lo and values.max() <= hi, (values.min(), values.max(), lo, hi)
    if span > 0:
        assert values.min() < lo + fill * span and values.max() > hi - fill * span


def test_vehicle_parameters_are_drawn_over_the_issues_ranges():
    rng = np.random.default_rng(0)
    draws = [draw_vehicle_params(rng) for _ in range(600)]
    params = [p for p, _ in draws]
    paper = synth.PAPER
    _within([p.mu_s for p in params], 0.5, 0.7)
    _within([p.mu_k / p.mu_s for p in params], 0.6, 0.75)
    _within([p.dt for p in params], 150.0, 700.0)
    for name, spread in {"kb": 0.15, "kd": 0.15, "kt": 0.15, "cb": 0.25, "cd": 0.25}.items():
        ratios = [getattr(p, name) / getattr(paper, name) for p in params]
        _within(ratios, 1 - spread - 1e-12, 1 + spread + 1e-12)
    _within([p.ct / paper.ct for p in params], 0.75 - 1e-12, 1.25 + 1e-12)
    _within([p.Td / paper.Td for p in params], 0.9 - 1e-12, 1.1 + 1e-12)
    for name in ("Jd", "Jr", "Jb", "Jt", "dd", "rb"):  # not varied: the paper's
        assert {getattr(p, name) for p in params} == {getattr(paper, name)}
    ratio = draws[0][1]["mu_k_over_mu_s"]
    assert params[0].mu_k == pytest.approx(ratio * params[0].mu_s, rel=1e-15)


def test_vehicle_releases_are_drawn_over_the_issues_ranges():
    rng = np.random.default_rng(1)
    slip = 1066.7
    kinds = {"case_I": [], "case_II_release": [], "driver_release": []}
    full = []
    for _ in range(900):
        forcing = draw_forcing(rng, slip, 15.0 / 4 - synth.GAP_S)  # a 15 s, 4-event slot
        assert forcing.end_s + synth.RING_DOWN_S <= 15.0 / 4 - synth.GAP_S + 1e-9
        full.append((forcing.full_n / slip, forcing.rise_s))
        kinds[forcing.inner.kind].append(forcing.inner)
    assert all(250 < len(v) < 350 for v in kinds.values()), {k: len(v) for k, v in kinds.items()}
    _within([r for r, _ in full], 1.6, 2.0)
    case_i = kinds["case_I"]
    _within([f.gamma for f in case_i], 150.0, 350.0)
    _within([f.beta for f in case_i], 20.0, 70.0)
    _within([f.length_s for f in case_i], 0.6, 2.0)
    case_ii = kinds["case_II_release"]
    _within([f.gamma for f in case_ii], 20.0, 350.0)
    _within([f.fall_s for f in case_ii], 0.1, 0.6)
    driver = kinds["driver_release"]
    depths, falls = [], []
    for f in driver:
        t = np.asarray(f.knot_time_s)
        falls.append(t[2] - t[1])
        walk = np.linspace(t[2], t[-2], 400)  # below the slip line between fall and rise
        depths.append(slip - f(walk))
        assert f(0.0) > slip and f(f.end_s) > slip
    _within(np.concatenate(depths), 20.0, 350.0, fill=0.1)
    _within(falls, 0.1, 0.6)
    # a random walk, not a hold: the depth moves within one release
    assert np.median([np.ptp(d) for d in depths]) > 40.0


def test_nominal_releases_keep_the_first_synth_ranges():
    rng = np.random.default_rng(2)
    inner = [draw_forcing(rng, 1000.0, 3.0, variation="nominal").inner for _ in range(300)]
    assert {f.kind for f in inner} == {"case_I", "case_II_release"}
    _within([f.gamma for f in inner if f.kind == "case_I"], 120.0, 400.0, fill=0.1)


def test_vehicle_rig_is_drawn_over_the_issues_ranges():
    rng = np.random.default_rng(3)
    rigs = [draw_rig(rng) for _ in range(400)]
    by_name = {s.name: [r.sensors[i] for r in rigs] for i, s in enumerate(rigs[0].sensors)}
    assert list(by_name) == ["strut", "caliper", "wheel_arch", "driver_ear"]
    for sensors in by_name.values():
        _within([s.gain for s in sensors], 0.8, 1.2)
        assert {s.noise_color for s in sensors} == {"white", "pink", "brown"}
        _within([o for s in sensors for o in s.idle_orders[1:]], 0.05, 0.8)
        assert all(len(s.idle_orders) == 4 and s.idle_orders[0] == 1.0 for s in sensors)
    caliper = by_name["caliper"]
    assert all(len(s.resonances) == 1 for s in caliper)
    _within([s.resonances[0].frequency_hz for s in caliper], 2000.0, 8000.0)
    _within([s.resonances[0].q for s in caliper], 10.0, 30.0)
    strut = by_name["strut"]
    assert {len(s.resonances) for s in strut} == {1, 2}
    _within([m.frequency_hz for s in strut for m in s.resonances], 80.0, 400.0)
    _within([m.q for s in strut for m in s.resonances], 3.0, 15.0)
    _within([r.idle.firing_hz for r in rigs], 22.0, 28.0)
    rates = [r.sample_rate_hz for r in rigs]
    assert set(rates) == {48000.0, 44100.0, 24000.0, 16000.0}
    assert 0.6 < rates.count(48000.0) / len(rates) < 0.8
    assert all(
        r.render_hz >= synth.RENDER_MIN_HZ and r.render_hz % r.sample_rate_hz == 0 for r in rigs
    )
    assert all(0.4 <= r.anti_alias_hz / r.sample_rate_hz <= 0.45 for r in rigs)
    _within([r.brake.gain for r in rigs], 0.97, 1.03)
    _within([r.brake.lag_s for r in rigs], 0.010, 0.030)
    # an override changes only what it overrides
    a = draw_rig(np.random.default_rng(9))
    b = draw_rig(np.random.default_rng(9), fs_hz=16000.0, firing_hz=25.0)
    assert b.sample_rate_hz == 16000.0 and b.drawn_sample_rate_hz == a.sample_rate_hz
    assert b.sensors == a.sensors and b.idle == dataclasses.replace(a.idle, firing_hz=25.0)


def test_caliper_path_applies_the_gain_the_mounted_resonance_and_the_anti_alias():
    rig = draw_rig(np.random.default_rng(4), fs_hz=48000.0)
    quiet = tuple(dataclasses.replace(s, idle_amplitude=0.0, noise_rms=0.0) for s in rig.sensors)
    rig = dataclasses.replace(rig, sensors=quiet)
    caliper = quiet[1]
    assert caliper.name == "caliper" and caliper.gain != 1.0
    (mount,) = caliper.resonances
    t = np.arange(int(0.3 * rig.render_hz)) / rig.render_hz
    for f_hz in (mount.frequency_hz, 300.0):
        data = rig.record(np.sin(2 * np.pi * f_hz * t), np.zeros_like(t), np.random.default_rng())
        steady = data[data.shape[0] // 2 :, 1]
        sos = butter(synth.ANTI_ALIAS_ORDER, rig.anti_alias_hz, fs=rig.render_hz, output="sos")
        _, aa = sosfreqz(sos, worN=[f_hz], fs=rig.render_hz)
        expected = caliper.gain * mount.magnitude(f_hz) * abs(aa[0])
        assert np.max(np.abs(steady)) == pytest.approx(expected, rel=0.01)
    assert mount.magnitude(mount.frequency_hz) == pytest.approx(np.hypot(1, mount.q))
    assert mount.magnitude(300.0) == pytest.approx(1.0, abs=0.01)


def test_brake_sensor_lags_scales_and_converts_to_bar():
    sensor = BrakeSensor(
        gain=1.02, lag_s=0.02, force_noise_n=0.0, pressure_noise_bar=0.0, n_per_bar=400.0
    )
    fs = 1000.0
    step = np.r_[np.full(100, 1000.0), np.full(400, 2000.0)]
    force = sensor.record(step, fs, np.random.default_rng(), "force")
    assert force[0] == pytest.approx(1020.0)  # starts settled, not from zero
    assert force[100 + 20] == pytest.approx(1.02 * (2000 - 1000 * np.exp(-21 / 20)), rel=1e-3)
    bar = sensor.record(step, fs, np.random.default_rng(), "pressure")
    np.testing.assert_allclose(bar, force / 400.0)


@pytest.mark.parametrize("color, decade_ratio", [("white", 1.0), ("pink", 10.0), ("brown", 100.0)])
def test_broadband_noise_has_unit_rms_and_its_colour(color, decade_ratio):
    from scipy.signal import welch

    x = colored_noise(np.random.default_rng(5), 2**17, 8000.0, color)
    assert np.sqrt(np.mean(x**2)) == pytest.approx(1.0, rel=0.02 if color == "white" else 1e-9)
    f, psd = welch(x, fs=8000.0, nperseg=4096)
    low, high = psd[(f > 20) & (f < 40)].mean(), psd[(f > 200) & (f < 400)].mean()
    assert low / high == pytest.approx(decade_ratio, rel=0.3)


def test_every_vehicle_release_groans_and_the_truth_records_the_draws():
    data, channels, truth = _short(seed=11, pressure_channel=True)
    assert truth["variation"] == "vehicle" and truth["redraws"] == 0
    assert channels[-1].name == "brake_pressure" and channels[-1].unit == "bar"
    sensors = truth["sensors"]
    assert sensors["pressure_gain_n_per_bar"] == sensors["brake_sensor"]["n_per_bar"]
    assert [c["name"] for c in sensors["channels"]] == [c.name for c in channels[:4]]
    assert set(truth["param_draws"]["factors"]) == {"kb", "kd", "kt", "cb", "cd", "ct", "Td"}
    caliper = data[:, 1]
    for event in truth["events"]:
        assert event["n_cycles"] >= synth.MIN_GROAN_CYCLES and event["redraws"] == 0
        on, off = event["groan_onset_s"], event["groan_end_s"]
        assert event["start_s"] < on < off < event["end_s"]
        assert np.ptp(caliper[int(on * FS) : int(off * FS)]) > 1.0
    # the pressure reads the force in bar: within the slip-line region while releasing
    slip_bar = (
        truth["events"][0]["forcing"]["release"]["slip_line"] / sensors["brake_sensor"]["n_per_bar"]
    )
    assert 0.5 * slip_bar < np.median(data[:, -1]) < 3 * slip_bar


def test_a_release_that_does_not_groan_is_redrawn_and_counted(monkeypatch):
    real = synth.groan_cycles
    calls = []

    def first_fails(result):
        calls.append(1)
        return 0 if len(calls) == 1 else real(result)

    monkeypatch.setattr(synth, "groan_cycles", first_fails)
    _, _, truth = _short(seed=11)
    first = truth["events"][0]
    assert truth["redraws"] == 1 and first["redraws"] == 1
    (rejected,) = first["rejected"]
    assert rejected["n_cycles"] == 0 and rejected["forcing"] != first["forcing"]


def test_a_vehicle_that_never_groans_fails_loudly(monkeypatch):
    monkeypatch.setattr(synth, "MIN_GROAN_CYCLES", 10**6)
    monkeypatch.setattr(synth, "MAX_REDRAWS", 2)
    with pytest.raises(ModelError, match="no groaning release .* in 3 draws"):
        _short(seed=11)


def test_unknown_variation_and_two_brake_inputs_are_errors():
    with pytest.raises(ModelError, match="unknown variation 'truck'"):
        _short(variation="truck")
    with pytest.raises(ModelError, match="one brake input"):
        _short(force_channel=True, pressure_channel=True)


def test_cli_nominal_variation_writes_the_library_recording(tmp_path):
    out = tmp_path / "n.wav"
    args = ["synth", "--variation", "nominal", "--seed", "3", "--events", "2"]
    result = CliRunner().invoke(cli, [*args, "--duration", "6", "--fs", str(FS), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "nominal" in result.stdout and "cycles" in result.stdout
    data, _, _ = _short(variation="nominal")
    with open_recording(out) as rec:
        np.testing.assert_allclose(rec.read_channels(), data, rtol=1e-6, atol=1e-6)


def test_cli_two_brake_inputs_is_a_usage_error(tmp_path):
    out = tmp_path / "x.wav"
    result = CliRunner().invoke(
        cli, ["synth", "--force-channel", "--pressure-channel", "-o", str(out)]
    )
    assert result.exit_code == 2 and "exclude each other" in result.output
    assert not out.exists()
