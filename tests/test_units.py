"""Sidecar and HDF5 units are converted to the canonical unit on read, or refused.

A caliper channel in m/s^2 used to be analysed as if it were in g (9.8 x
too large); now every reader hands out g, Pa, N and bar, and an unknown unit
of an analysed quantity is a one-line error naming file, channel and unit.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import soundfile
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.compare import features
from groanmeter.errors import RecordingError
from groanmeter.io import open_recording
from groanmeter.io.units import (
    CANONICAL_UNITS,
    FORCE_UNITS_N,
    PRESSURE_UNITS_BAR,
    UNITS,
    lookup,
    quantity_from_unit,
)

FS = 8000
T = np.arange(2 * FS) / FS
CALIPER_G = 0.3 * np.sin(2 * np.pi * 76.0 * T)


def _wav(tmp_path, data, channels, name="run"):
    path = tmp_path / f"{name}.wav"
    soundfile.write(str(path), np.column_stack(data), FS, subtype="FLOAT")
    path.with_suffix(".json").write_text(json.dumps({"channels": channels}))
    return path


@pytest.mark.parametrize(
    "unit, per_g",
    [("g", 1.0), ("m/s^2", 9.80665), ("m/s²", 9.80665), ("M/S2", 9.80665), ("mm/s^2", 9806.65)],
)
def test_an_acceleration_channel_is_read_in_g(tmp_path, unit, per_g):
    stored = CALIPER_G * per_g
    path = _wav(tmp_path, [stored], [{"name": "caliper", "quantity": "acceleration", "unit": unit}])
    with open_recording(path) as rec:
        assert rec.channel("caliper").unit == "g"
        np.testing.assert_allclose(rec.read("caliper"), CALIPER_G, rtol=1e-6, atol=1e-9)


def test_detect_gives_the_same_events_in_m_s2_as_in_g(tmp_path):
    """The cutoff is in g: a channel in m/s^2 must not be 9.8 x louder."""
    rng = np.random.default_rng(1)
    x = 0.002 * rng.standard_normal(T.size)
    x[FS // 2 : FS] += CALIPER_G[FS // 2 : FS]
    in_g = _wav(tmp_path, [x], [{"name": "c", "quantity": "acceleration", "unit": "g"}], "g")
    in_si = _wav(
        tmp_path, [x * 9.80665], [{"name": "c", "quantity": "acceleration", "unit": "m/s^2"}], "si"
    )
    outs = []
    for path in (in_g, in_si):
        result = CliRunner().invoke(cli, ["detect", str(path), "--cutoff", "0.1", "--json"])
        assert result.exit_code == 0, result.output
        outs.append(json.loads(result.stdout))
    assert outs[0]["channels"][0]["unit"] == outs[1]["channels"][0]["unit"] == "g"
    assert len(outs[0]["events"]) == len(outs[1]["events"]) >= 1
    for a, b in zip(outs[0]["events"], outs[1]["events"], strict=True):
        assert a["peak_abs"] == pytest.approx(b["peak_abs"], rel=1e-6)


def test_hdf5_units_are_converted_with_the_scale(tmp_path):
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as fh:
        fh.attrs["sample_rate"] = float(FS)
        fh.attrs["channels"] = ["caliper", "mic", "force", "line"]
        for name, data, quantity, unit, scale in (
            ("caliper", CALIPER_G * 9806.65 / 2, "acceleration", "mm/s^2", 2.0),
            ("mic", np.cos(T) * 1000, "sound_pressure", "mPa", 1.0),
            ("force", np.full(T.size, 1.2), "force", "kN", 1.0),
            ("line", np.full(T.size, 2500.0), "pressure", "kPa", 1.0),
        ):
            ds = fh.create_dataset(name, data=data)
            ds.attrs.update(quantity=quantity, unit=unit, scale=scale)
    with open_recording(path) as rec:
        assert [c.unit for c in rec.channels] == ["g", "Pa", "N", "bar"]
        np.testing.assert_allclose(rec.read("caliper"), CALIPER_G, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(rec.read("mic"), np.cos(T), rtol=1e-12)
        np.testing.assert_allclose(rec.read("force"), 1200.0, rtol=1e-12)
        np.testing.assert_allclose(rec.read("line"), 25.0, rtol=1e-12)
        brake = features.brake_input(rec)
        assert brake.usable and brake.unit == "N" and brake.n_per_unit == 1.0


@pytest.mark.parametrize(
    "quantity, unit", [("acceleration", "V"), ("sound_pressure", "dB"), ("velocity", "furlong")]
)
def test_an_unknown_unit_is_a_one_line_error_through_every_reader(tmp_path, quantity, unit):
    path = _wav(tmp_path, [CALIPER_G], [{"name": "caliper", "quantity": quantity, "unit": unit}])
    with pytest.raises(RecordingError) as info:
        open_recording(path)
    message = str(info.value)
    assert str(path) in message and "'caliper'" in message and f"unknown unit {unit!r}" in message
    assert ", ".join(UNITS[quantity]) in message and "\n" not in message
    result = CliRunner().invoke(cli, ["detect", str(path)])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.strip().splitlines() == [f"Error: {message}"]


def test_force_and_pressure_in_an_unknown_unit_stay_as_stored(tmp_path):
    """compare reports them as not usable as the normal force; detect still runs."""
    path = _wav(
        tmp_path,
        [CALIPER_G, np.full(T.size, 0.8)],
        [
            {"name": "caliper", "quantity": "acceleration", "unit": "g"},
            {"name": "load", "quantity": "force", "unit": "V"},
        ],
    )
    with open_recording(path) as rec:
        assert rec.channel("load").unit == "V" and rec.channel("load").scale == 1.0
        brake = features.brake_input(rec)
        assert not brake.usable and "unit 'V'" in brake.unusable_reason
    assert CliRunner().invoke(cli, ["detect", str(path)]).exit_code == 0


def test_no_unit_and_quantity_other_are_read_as_stored(tmp_path):
    path = _wav(
        tmp_path,
        [CALIPER_G, CALIPER_G],
        [{"name": "a", "quantity": "acceleration"}, {"name": "b", "unit": "V"}],
    )
    with open_recording(path) as rec:
        assert [(c.unit, c.scale) for c in rec.channels] == [("", 1.0), ("V", 1.0)]


def test_one_table_everywhere():
    assert features.FORCE_UNITS_N is FORCE_UNITS_N
    assert features.PRESSURE_UNITS_BAR is PRESSURE_UNITS_BAR
    assert FORCE_UNITS_N == {"n": 1.0, "dan": 10.0, "kn": 1000.0, "lbf": 4.4482216152605}
    assert PRESSURE_UNITS_BAR["mpa"] == 10.0 and PRESSURE_UNITS_BAR["pa"] == 1e-5
    for quantity, canonical in CANONICAL_UNITS.items():
        assert lookup(quantity, canonical) == (canonical, 1.0)
    # mPa and MPa differ only in case: matched only as spelled
    assert lookup("sound_pressure", "mPa") == ("Pa", 1e-3)
    assert lookup("pressure", "MPa") == ("bar", 10.0)
    assert lookup("pressure", "mPa") is None and lookup("pressure", "MPA") is None
    assert quantity_from_unit("mPa") == "sound_pressure"
    assert quantity_from_unit("MPa") == "pressure"
    assert quantity_from_unit("rpm") == "velocity" and lookup("velocity", "rpm")[0] == "rad/s"
