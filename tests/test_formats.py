"""Test-bench format readers: tiny MDF4, TDMS, UFF58 and MAT files written and read back.

MDF needs groanmeter[mdf] (asammdf), TDMS groanmeter[tdms] (npTDMS), UFF
groanmeter[uff] (pyuff); MAT (scipy, h5py) always runs.
"""

from __future__ import annotations

import sys

import h5py
import numpy as np
import pytest
from scipy import io as sio

from groanmeter.errors import RecordingError
from groanmeter.io import open_recording
from groanmeter.io.formats import quantity_from_unit

FS_HZ = 25600.0
N = 2048
T_S = np.arange(N) / FS_HZ
CALIPER = 0.5 * np.sin(2 * np.pi * 76.0 * T_S)
MIC = 0.1 * np.cos(2 * np.pi * 152.0 * T_S)
FORCE = 1000.0 + 5.0 * T_S


def _check(rec, names=("caliper", "mic", "force")):
    assert rec.sample_rate_hz == pytest.approx(FS_HZ, rel=1e-9)
    assert rec.n_samples == N
    assert [c.name for c in rec.channels] == list(names)
    expected = {
        "caliper": ("acceleration", "g"),
        "mic": ("sound_pressure", "Pa"),
        "force": ("force", "N"),
    }
    assert [(c.quantity, c.unit) for c in rec.channels] == [expected[n] for n in names]
    np.testing.assert_allclose(rec.read("caliper"), CALIPER, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rec.read("MIC", 100, 164), MIC[100:164], rtol=0, atol=1e-6)
    blocks = np.concatenate([b for _, b in rec.blocks(["force"], block_samples=300)])
    np.testing.assert_allclose(blocks[:, 0], FORCE, rtol=1e-6)


@pytest.mark.parametrize(
    ("unit", "quantity"),
    [
        ("g", "acceleration"),
        ("m/s^2", "acceleration"),
        ("m/s²", "acceleration"),
        ("Pa", "sound_pressure"),
        ("bar", "pressure"),
        ("kPa", "pressure"),
        ("N", "force"),
        ("kN", "force"),
        ("mm/s", "velocity"),
        ("µm", "displacement"),
        ("degC", "other"),
        ("", "other"),
    ],
)
def test_quantity_from_unit(unit, quantity):
    assert quantity_from_unit(unit) == quantity


# -- MATLAB --------------------------------------------------------------------------
def test_mat_v5_round_trip(tmp_path):
    path = tmp_path / "run.mat"
    sio.savemat(
        path,
        {
            "fs": FS_HZ,
            "caliper": CALIPER,
            "mic": MIC[:, None],
            "force": FORCE[None, :],
            "calibration": np.array([1.0, 2.0]),
            "units": {"caliper": "g", "mic": "Pa", "force": "N"},
        },
    )
    with open_recording(path) as rec:
        _check(rec)


def test_mat_time_vector_and_quantities(tmp_path):
    path = tmp_path / "run.mat"
    sio.savemat(
        path,
        {
            "t": T_S,
            "caliper": CALIPER,
            "units": {"caliper": "m/s^2"},
            "quantities": {"caliper": "acceleration"},
        },
    )
    with open_recording(path) as rec:
        assert rec.sample_rate_hz == pytest.approx(FS_HZ)
        assert rec.channel_names == ["caliper"]
        # read in g, the canonical unit of an acceleration (io.units)
        assert rec.channels[0].quantity == "acceleration" and rec.channels[0].unit == "g"
        np.testing.assert_allclose(rec.read("caliper"), CALIPER / 9.80665, rtol=1e-12)
    # an acceleration in volts is not an acceleration: a one-line error (was read as g)
    sio.savemat(
        path,
        {
            "t": T_S,
            "caliper": CALIPER,
            "units": {"caliper": "V"},
            "quantities": {"caliper": "acceleration"},
        },
    )
    with pytest.raises(RecordingError, match="channel 'caliper' .* unknown unit 'V'"):
        open_recording(path)


def _matlab_char(group, name, text):
    ds = group.create_dataset(name, data=np.array([[ord(c)] for c in text], dtype=np.uint16))
    ds.attrs["MATLAB_class"] = np.bytes_("char")


def test_mat_v73_hdf5_round_trip(tmp_path):
    path = tmp_path / "run73.mat"
    with h5py.File(path, "w", userblock_size=512) as fh:
        fs = fh.create_dataset("Fs", data=np.array([[FS_HZ]]))
        fs.attrs["MATLAB_class"] = np.bytes_("double")
        for name, data in (("caliper", CALIPER), ("mic", MIC), ("force", FORCE)):
            ds = fh.create_dataset(name, data=data[None, :])
            ds.attrs["MATLAB_class"] = np.bytes_("double")
        units = fh.create_group("units")
        units.attrs["MATLAB_class"] = np.bytes_("struct")
        for name, unit in (("caliper", "g"), ("mic", "Pa"), ("force", "N")):
            _matlab_char(units, name, unit)
    with open_recording(path) as rec:
        _check(rec, names=("caliper", "force", "mic"))  # HDF5 lists variables by name


def test_mat_without_rate_is_an_error(tmp_path):
    path = tmp_path / "bad.mat"
    sio.savemat(path, {"caliper": CALIPER})
    with pytest.raises(RecordingError, match="bad.mat: no sample rate"):
        open_recording(path)
    (tmp_path / "junk.mat").write_bytes(b"not matlab at all")
    with pytest.raises(RecordingError, match="junk.mat"):
        open_recording(tmp_path / "junk.mat")


# -- optional extras ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("suffix", "module", "extra"),
    [(".mf4", "asammdf", "mdf"), (".tdms", "nptdms", "tdms"), (".uff", "pyuff", "uff")],
)
def test_missing_extra_names_it(tmp_path, monkeypatch, suffix, module, extra):
    monkeypatch.setitem(sys.modules, module, None)  # import of a None entry fails
    path = tmp_path / f"run{suffix}"
    path.write_bytes(b"some bytes")
    with pytest.raises(RecordingError, match=rf"run\{suffix}: .*install groanmeter\[{extra}\]"):
        open_recording(path)


def test_mdf4_round_trip(tmp_path):
    asammdf = pytest.importorskip("asammdf")
    path = tmp_path / "run.mf4"
    mdf = asammdf.MDF(version="4.10")
    mdf.append(
        [
            asammdf.Signal(CALIPER, T_S, name="caliper", unit="g"),
            asammdf.Signal(MIC, T_S, name="mic", unit="Pa"),
            asammdf.Signal(FORCE, T_S, name="force", unit="N"),
        ]
    )
    slow_t = np.arange(10) * 0.1
    mdf.append([asammdf.Signal(np.arange(10.0), slow_t, name="speed", unit="km/h")])
    mdf.save(path, overwrite=True)
    mdf.close()
    with open_recording(path) as rec:
        _check(rec)
    (tmp_path / "bad.mf4").write_bytes(b"garbage" * 10)
    with pytest.raises(RecordingError, match="bad.mf4"):
        open_recording(tmp_path / "bad.mf4")


def test_tdms_round_trip(tmp_path):
    nptdms = pytest.importorskip("nptdms")
    path = tmp_path / "run.tdms"
    step = {"wf_increment": 1.0 / FS_HZ}
    with nptdms.TdmsWriter(path) as writer:
        writer.write_segment(
            [
                nptdms.GroupObject("bench"),
                nptdms.ChannelObject("bench", "caliper", CALIPER, {**step, "unit_string": "g"}),
                nptdms.ChannelObject("bench", "mic", MIC, {**step, "unit_string": "Pa"}),
                nptdms.ChannelObject("bench", "force", FORCE, {**step, "unit_string": "N"}),
                nptdms.ChannelObject(
                    "slow", "temp", np.arange(8.0), {"wf_increment": 0.5, "unit_string": "degC"}
                ),
            ]
        )
    with open_recording(path) as rec:
        _check(rec)


def test_uff58_round_trip(tmp_path):
    pyuff = pytest.importorskip("pyuff")
    path = tmp_path / "run.uff"
    uff = pyuff.UFF(str(path))
    for node, (name, data, unit) in enumerate(
        (("caliper", CALIPER, "g"), ("mic", MIC, "Pa"), ("force", FORCE, "N")), start=1
    ):
        dataset = pyuff.prepare_58(
            binary=0,
            id1=name,
            func_type=1,
            rsp_node=node,
            rsp_dir=1,
            ref_node=0,
            ref_dir=0,
            ord_data_type=4,
            num_pts=N,
            abscissa_spacing=1,
            abscissa_min=0.0,
            abscissa_inc=1.0 / FS_HZ,
            abscissa_spec_data_type=17,
            ordinate_spec_data_type=12,
            ordinate_axis_units_lab=unit,
            data=data,
            x=T_S,
            return_full_dict=True,
        )
        for key, value in dataset.items():  # pyuff writes every field: fill the unused ones
            if value is None:
                dataset[key] = "NONE" if key.endswith(("_lab", "_name")) or key[:2] == "id" else 0
        uff.write_sets(dataset, mode="add")
    with open_recording(path) as rec:
        _check(rec)
