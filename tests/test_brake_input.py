"""The brake input in N: force channels in N/daN/kN, pressure channels times a gain (issue #4).

Recordings are a short simulation (caliper + normal_force in N) and a short
synth drive with a force channel; the force and pressure variants are the
same samples divided by the unit's size (and the gain) and relabelled.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare import entry as comparison
from groanmeter.compare.diagnose import diagnose, identifiability_note
from groanmeter.compare.features import brake_force_n, brake_input, extract_features
from groanmeter.compare.simulation import steady_spec
from groanmeter.compare.timing import _timed_events
from groanmeter.effects.registry import get_effect
from groanmeter.errors import GroanmeterError, RecordingError
from groanmeter.io import ArrayRecording, Channel
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec
from groanmeter.sim import simulate
from groanmeter.synth import synthesize

GAIN_N_PER_BAR = 400.0  # two 20 cm^2 pistons: 2 x 2e-3 m^2 x 1e5 Pa per bar
#: Size of one unit in bar.
BAR_PER_UNIT = {
    "bar": 1.0,
    "mbar": 1e-3,
    "hPa": 1e-3,
    "Pa": 1e-5,
    "kPa": 1e-2,
    "MPa": 10.0,
    "psi": 6894.757293168e-5,
}
#: The model of the simulated recording.
MODEL = ModelSpec(params=ModelParams(dt=200.0, mu_k=0.40))
MISSING_GAIN = (
    "the recording has a brake-pressure channel 'line_pressure' (bar) but no "
    "pressure-to-force gain: give the gain in N/bar to drive the model with it"
)


def _relabel(rec, name, channel, scale):
    """``rec`` with channel ``name`` divided by ``scale`` and described by ``channel``."""
    data = rec.read_channels()
    i = rec.channel_index(name)
    data[:, i] = data[:, i] / scale
    channels = list(rec.channels)
    channels[i] = channel
    return ArrayRecording(data, rec.sample_rate_hz, channels)


def _pressure(rec, unit="bar", gain=GAIN_N_PER_BAR):
    """The normal force as the line pressure a caliper of ``gain`` N/bar needs, in ``unit``."""
    channel = Channel("line_pressure", "pressure", unit, description="brake line pressure")
    return _relabel(rec, "normal_force", channel, gain * BAR_PER_UNIT[unit])


@pytest.fixture(scope="module")
def sim():
    """1.6 s of the paper's model under a Case II release: caliper (g) + normal_force (N)."""
    spec = steady_spec(MODEL, 60.0, fs_hz=16000.0)
    return simulate(spec.system(), fs_hz=16000.0).to_recording()


@pytest.fixture(scope="module")
def drive():
    """A synth test drive (2 releases, 8 s, 16 kHz) with a normal_force channel in N."""
    data, channels, truth = synthesize(
        seed=3, n_events=2, duration_s=8.0, fs_hz=16000.0, force_channel=True, variation="nominal"
    )
    return ArrayRecording(data, truth["sample_rate_hz"], channels)


# -- unit conversion -----------------------------------------------------------------
@pytest.mark.parametrize("unit, n_per_unit", [("kN", 1000.0), ("daN", 10.0), ("N", 1.0)])
def test_a_force_channel_in_kn_or_dan_gives_the_same_force_and_features(sim, unit, n_per_unit):
    reference = extract_features(sim, window=(0.8, 1.6))
    scaled = _relabel(sim, "normal_force", Channel("normal_force", "force", unit), n_per_unit)
    features = extract_features(scaled, window=(0.8, 1.6))
    assert features.has_force and features.brake.unit == unit
    (seg,), (ref,) = features.events, reference.events
    np.testing.assert_allclose(seg.force_n, ref.force_n, rtol=1e-12)
    np.testing.assert_array_equal(seg.force_time_s, ref.force_time_s)
    assert seg.scalars() == ref.scalars()
    assert 900.0 < ref.force_n.mean() < 1200.0  # about the slip line: N, not kN


def test_a_force_channel_in_n_is_read_as_it_is(sim):
    name, force = brake_force_n(sim)
    assert name == "normal_force"
    np.testing.assert_array_equal(force, sim.read("normal_force"))


@pytest.mark.parametrize("unit", sorted(BAR_PER_UNIT))
def test_a_pressure_channel_times_the_gain_is_the_force(sim, unit):
    force = sim.read("normal_force")
    rec = _pressure(sim, unit)
    name, from_pressure = brake_force_n(rec, pressure_gain_n_per_bar=GAIN_N_PER_BAR)
    assert name == "line_pressure"
    np.testing.assert_allclose(from_pressure, force, rtol=1e-12)
    if unit == "bar":  # force = G * p
        np.testing.assert_allclose(from_pressure, GAIN_N_PER_BAR * rec.read(name), rtol=1e-15)


def test_features_driven_by_a_pressure_channel_carry_the_force_in_n(sim):
    reference = extract_features(sim, window=(0.8, 1.6)).events[0]
    for unit in ("bar", "kPa"):
        features = extract_features(
            _pressure(sim, unit), window=(0.8, 1.6), pressure_gain_n_per_bar=GAIN_N_PER_BAR
        )
        assert features.has_force
        assert (
            features.brake.describe()
            == f"brake-pressure channel 'line_pressure' ({unit}, 400 N/bar)"
        )
        np.testing.assert_allclose(features.events[0].force_n, reference.force_n, rtol=1e-12)


def test_a_force_channel_wins_over_a_pressure_channel(sim):
    data = np.column_stack([sim.read_channels(), sim.read("normal_force") / GAIN_N_PER_BAR])
    rec = ArrayRecording(
        data, sim.sample_rate_hz, [*sim.channels, Channel("line_pressure", "pressure", "bar")]
    )
    brake = brake_input(rec, pressure_gain_n_per_bar=GAIN_N_PER_BAR)
    assert brake.channel == "normal_force" and brake.quantity == "force"


@pytest.mark.parametrize("unit", ["inHg", "mPa"])
def test_a_pressure_unit_unknown_with_a_gain_is_an_error_naming_channel_and_unit(sim, unit):
    rec = _relabel(sim, "normal_force", Channel("brake", "pressure", unit), 1.0)
    with pytest.raises(RecordingError) as info:
        extract_features(rec, window=(0.8, 1.6), pressure_gain_n_per_bar=GAIN_N_PER_BAR)
    message = str(info.value)
    assert "'brake'" in message and f"unit {unit!r}" in message
    assert "\n" not in message


@pytest.mark.parametrize("unit", ["lb", "", "mN", "furlong"])
def test_a_force_channel_in_an_unknown_unit_is_not_usable(sim, unit):
    """Not an error: most uses need no force; the reason names the channel and the unit."""
    rec = _relabel(sim, "normal_force", Channel("brake", "force", unit), 1.0)
    features = extract_features(rec, window=(0.8, 1.6), pressure_gain_n_per_bar=GAIN_N_PER_BAR)
    assert not features.has_force and not features.brake.usable
    assert features.brake.quantity == "force" and features.brake.to_dict()["usable"] is False
    reason = features.brake.unusable_reason
    assert "'brake'" in reason and f"unit {unit!r}" in reason and "N, daN, kN, lbf" in reason
    assert "\n" not in reason and features.brake.unusable_reason == reason
    assert brake_force_n(rec) is None
    with pytest.raises(GroanmeterError, match="not a force unit"):
        features.brake.read_force_n(rec)
    reference = extract_features(sim, window=(0.8, 1.6))
    assert features.events[0].scalars() == reference.events[0].scalars()


@pytest.mark.parametrize("gain", [0.0, -400.0, float("nan"), float("inf")])
def test_a_gain_must_be_a_finite_number_above_zero(sim, gain):
    with pytest.raises(GroanmeterError, match="pressure_gain_n_per_bar"):
        brake_input(_pressure(sim), pressure_gain_n_per_bar=gain)


# -- a pressure channel without a gain ---------------------------------------------
def test_a_pressure_channel_without_a_gain_gives_no_force(sim):
    rec = _pressure(sim)
    features = extract_features(rec, window=(0.8, 1.6))
    assert not features.has_force
    assert all(e.force_n is None for e in features.events)
    assert not features.brake.usable and features.brake.unusable_reason == MISSING_GAIN
    assert brake_force_n(rec) is None
    with pytest.raises(GroanmeterError, match="no pressure-to-force gain"):
        features.brake.read_force_n(rec)


def test_diagnose_says_a_force_path_candidate_needs_the_gain(sim):
    lag, ripple = get_effect("hydraulic_lag"), get_effect("torque_ripple")
    brake = brake_input(_pressure(sim))
    note = identifiability_note(lag, brake)
    assert note.startswith("not identifiable from these channels: needs the brake force in N; ")
    assert MISSING_GAIN in note
    assert "normal-force or brake-pressure channel" in identifiability_note(lag, None)
    assert "--pressure-gain" not in identifiability_note(ripple, brake)  # not on the force path


def test_diagnose_of_a_pressure_recording_without_a_gain(drive, tiny_calibration):
    rec = _pressure(drive)
    result = diagnose(rec, candidates=["hydraulic_lag"])
    (lag,) = result.candidates
    assert not lag.identifiable and lag.tested == "no"
    assert MISSING_GAIN in lag.note
    assert not result.has_force
    assert result.to_dict()["brake_input"]["usable"] is False


def test_diagnose_of_a_force_channel_in_an_unknown_unit(drive, tiny_calibration):
    """Not an error: the force-path candidate is not identifiable, and the note says why."""
    rec = _relabel(drive, "normal_force", Channel("normal_force", "force", "furlong"), 1.0)
    result = diagnose(rec, candidates=["hydraulic_lag"])
    (lag,) = result.candidates
    assert not lag.identifiable and lag.tested == "no"
    assert "force channel 'normal_force' has unit 'furlong'" in lag.note
    assert not result.has_force and result.to_dict()["brake_input"]["usable"] is False


def test_the_force_timing_test_reads_the_pressure_as_force_in_n(drive):
    events, cutoff = _timed_events(drive, "caliper", brake_input(drive))
    for unit in ("bar", "psi"):
        rec = _pressure(drive, unit)
        brake = brake_input(rec, pressure_gain_n_per_bar=GAIN_N_PER_BAR)
        timed, cut = _timed_events(rec, "caliper", brake)
        assert cut == cutoff and len(timed) == len(events) == 2
        for a, b in zip(timed, events, strict=True):
            np.testing.assert_allclose(a.force_n, b.force_n, rtol=1e-9, atol=1e-9)
            assert (a.onset_s, a.end_s) == (b.onset_s, b.end_s)


def test_compare_notes_say_what_the_pressure_channel_needs(sim):
    rec = _pressure(sim)
    model = steady_spec(MODEL, 60.0, fs_hz=16000.0)
    (note,) = [n for n in comparison.run(rec, model).notes if n.startswith("Brake input:")]
    assert MISSING_GAIN in note and "driven by a steady level" in note
    with_gain = comparison.run(rec, model, pressure_gain_n_per_bar=400.0)
    (note,) = [n for n in with_gain.notes if n.startswith("Brake input:")]
    assert "'line_pressure' (bar, 400 N/bar)" in note and "not used here (steady mode)" in note
    # driven by it (measured mode): no note about the brake input, as for a force in N
    measured = comparison.run(rec, MODEL, pressure_gain_n_per_bar=400.0)
    assert measured.mode == "measured"
    assert not any(n.startswith("Brake input:") for n in measured.notes)
    assert not any(n.startswith("Brake input:") for n in comparison.run(sim, MODEL).notes)


# -- the CLI -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pressure_h5(tmp_path_factory, sim):
    rec = _pressure(sim)
    path = tmp_path_factory.mktemp("pressure") / "pressure.h5"
    write_hdf5_recording(path, rec.read_channels(), rec.sample_rate_hz, list(rec.channels))
    return path


@pytest.mark.parametrize("command", ["compare", "fit", "diagnose"])
@pytest.mark.parametrize("gain", ["0", "-400", "nan", "many"])
def test_a_bad_pressure_gain_is_a_usage_error(pressure_h5, tmp_path, command, gain):
    out = tmp_path / {"compare": "r.html", "fit": "f.toml", "diagnose": "d.toml"}[command]
    args = [command, str(pressure_h5), f"--pressure-gain={gain}", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "--pressure-gain" in errors[0]
    assert not out.exists()


def test_compare_cli_takes_a_pressure_gain(pressure_h5, tmp_path, monkeypatch):
    from groanmeter.compare import report

    monkeypatch.setattr(report, "comparison_figures", lambda comparison, measured: {})
    args = ["compare", str(pressure_h5), str(pressure_h5), "--json", "-o"]
    without = CliRunner().invoke(cli, [*args, str(tmp_path / "a.html")])
    assert without.exit_code == 0, without.output
    (note,) = json.loads(without.stdout)["notes"]
    assert MISSING_GAIN in note and note.endswith("the model side is the simulated recording.")
    assert "no pressure-to-force gain" in (tmp_path / "a.html").read_text()
    with_gain = CliRunner().invoke(cli, [*args, str(tmp_path / "b.html"), "--pressure-gain", "400"])
    assert with_gain.exit_code == 0, with_gain.output
    payload = json.loads(with_gain.stdout)
    assert payload["brake_input"]["pressure_gain_n_per_bar"] == 400.0
    assert payload["brake_input"]["usable"] is True
    notes = payload["notes"]
    assert any("(bar, 400 N/bar), not used here (recording mode)" in note for note in notes)
    assert not any("--pressure-gain" in note for note in notes)


def test_diagnose_cli_takes_a_pressure_gain(drive, tmp_path, tiny_calibration):
    rec = _pressure(drive, "kPa")
    path = tmp_path / "drive.h5"
    write_hdf5_recording(path, rec.read_channels(), rec.sample_rate_hz, list(rec.channels))
    args = ["diagnose", str(path), "--candidate", "torque_ripple"]
    result = CliRunner().invoke(cli, [*args, "--jobs", "1", "--pressure-gain", "400", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["has_force"] is True
    # the reader hands out a kPa channel in bar (io.units), so the gain applies as it is
    assert report["brake_input"] == {
        "channel": "line_pressure",
        "quantity": "pressure",
        "unit": "bar",
        "n_per_unit": pytest.approx(400.0),
        "pressure_gain_n_per_bar": 400.0,
        "usable": True,
    }
    assert report["settings"]["baseline_budget"] == tiny_calibration.baseline_budget


def test_fit_cli_measured_forcing_needs_the_gain(pressure_h5, tmp_path, monkeypatch):
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "f.toml"
    args = ["fit", str(pressure_h5), "--forcing", "measured", "--free", "mu_k", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "no pressure-to-force gain" in errors[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []
