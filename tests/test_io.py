"""Recording readers: good input reads right, bad input gets one clear line (docs/format.md).

Every bad input of docs/format.md "What bad input gets" goes through the
command line (``spectrum --plot``, ``waterfall -o`` and ``detect --csv``): a one-line
``Error: <file>: <problem>``, exit status 1, no traceback, and no output
file (or temporary file) left behind.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest
import soundfile
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.errors import GroanmeterError, RecordingError
from groanmeter.io import Channel, open_recording
from groanmeter.io.hdf5 import write_hdf5_recording
from groanmeter.io.soundfile_reader import write_soundfile

FS = 48000
CHANNELS = [
    Channel("strut", "acceleration", "g"),
    Channel("caliper", "acceleration", "g"),
    Channel("driver_ear", "sound_pressure", "Pa"),
]


def signal(fs: float = FS, seconds: float = 1.5, n_channels: int = 3, amp: float = 0.5):
    """A 76 Hz sine per channel, channel i at amplitude amp / (i + 1)."""
    t = np.arange(int(seconds * fs)) / fs
    return np.column_stack(
        [amp / (i + 1) * np.sin(2 * np.pi * 76.0 * t + i) for i in range(n_channels)]
    )


def sidecar(path, channels, sample_rate=None):
    meta = {"channels": [c.to_dict() for c in channels]}
    if sample_rate is not None:
        meta["sample_rate"] = sample_rate
    path.with_suffix(".json").write_text(json.dumps(meta))


# -- bad input, through the command line ---------------------------------------
def _unreadable(tmp):
    path = tmp / "noise.wav"
    path.write_bytes(np.random.default_rng(0).bytes(5000))
    return path, "unreadable audio file"


def _truncated(tmp):
    path = tmp / "cut.wav"
    write_soundfile(path, signal(), FS, CHANNELS, subtype="PCM_16")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 20001])
    return path, "truncated"


def _empty_wav(tmp):
    path = tmp / "empty.wav"
    soundfile.write(str(path), np.zeros((0, 3)), FS, subtype="PCM_16")
    return path, "empty recording"


def _empty_h5(tmp):
    path = tmp / "empty.h5"
    with h5py.File(path, "w") as fh:
        fh.attrs["sample_rate"] = float(FS)
        fh.create_dataset("caliper", data=np.zeros(0)).attrs["quantity"] = "acceleration"
    return path, "empty recording"


def _nan_wav(tmp):
    path = tmp / "nan.wav"
    x = signal()
    x[1000, 1] = np.nan
    write_soundfile(path, x, FS, CHANNELS, subtype="FLOAT")
    return path, "channel 'caliper' has NaN/inf samples"


def _inf_h5(tmp):
    path = tmp / "inf.h5"
    x = signal()
    x[2000, 2] = np.inf
    write_hdf5_recording(path, x, FS, CHANNELS)
    return path, "channel 'driver_ear' has NaN/inf samples"


def _clipped(tmp):
    path = tmp / "clip.wav"
    x = signal()
    x[500:520, 0] = 1.0  # a run at +full scale of int16
    write_soundfile(path, x, FS, CHANNELS, subtype="PCM_16")
    return path, "channel 'strut' is clipped"


def _rate_mismatch(tmp):
    path = tmp / "rate.wav"
    soundfile.write(str(path), signal(), FS, subtype="PCM_16")
    sidecar(path, CHANNELS, sample_rate=44100)
    return path, "sidecar says sample_rate 44100 Hz, the file has 48000 Hz"


def _count_mismatch(tmp):
    path = tmp / "count.wav"
    soundfile.write(str(path), signal(), FS, subtype="PCM_16")
    sidecar(path, CHANNELS[:2])
    return path, "sidecar describes 2 channels, the file has 3"


def _missing(tmp):
    return tmp / "nope.wav", "no such file"


def _unknown_suffix(tmp):
    path = tmp / "run.xyz"
    path.write_bytes(b"whatever")
    return path, "unknown recording format '.xyz'"


BAD_INPUTS = {
    "unreadable": _unreadable,
    "truncated": _truncated,
    "empty-wav": _empty_wav,
    "empty-h5": _empty_h5,
    "nan-float-wav": _nan_wav,
    "inf-h5": _inf_h5,
    "clipped-int16": _clipped,
    "sidecar-rate": _rate_mismatch,
    "sidecar-count": _count_mismatch,
    "missing": _missing,
    "unknown-suffix": _unknown_suffix,
}


def _assert_one_line_error(result, path, problem):
    assert result.exit_code == 1, result.output
    assert isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("Error: ")
    assert str(path) in lines[0]
    assert problem in lines[0]


def _leftovers(tmp, stem):
    return sorted(p.name for p in tmp.iterdir() if stem in p.name)


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_spectrum(case, tmp_path):
    path, problem = BAD_INPUTS[case](tmp_path)
    out = tmp_path / "out" / "spec.png"
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--plot", str(out)])
    _assert_one_line_error(result, path, problem)
    assert not out.parent.exists() or _leftovers(out.parent, "spec.png") == []


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_waterfall(case, tmp_path):
    path, problem = BAD_INPUTS[case](tmp_path)
    out = tmp_path / "wf.png"
    data = tmp_path / "wf.h5"
    args = ["waterfall", str(path), "-o", str(out), "--data", str(data), "--json"]
    bad_channel = re.match(r"channel '(\w+)'", problem)
    if bad_channel:  # a waterfall reads one channel: pick the bad one
        args += ["--channel", bad_channel.group(1)]
    result = CliRunner().invoke(cli, args)
    _assert_one_line_error(result, path, problem)
    assert _leftovers(tmp_path, "wf.") == []


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_detect(case, tmp_path):
    path, problem = BAD_INPUTS[case](tmp_path)
    out = tmp_path / "events.csv"
    result = CliRunner().invoke(cli, ["detect", str(path), "--csv", str(out), "--json"])
    _assert_one_line_error(result, path, problem)
    assert _leftovers(tmp_path, "events.csv") == []


def test_unknown_channel_lists_the_channels(tmp_path):
    path = tmp_path / "run.wav"
    write_soundfile(path, signal(), FS, CHANNELS, subtype="PCM_16")
    out = tmp_path / "spec.png"
    result = CliRunner().invoke(
        cli, ["spectrum", str(path), "--channel", "rotor", "--plot", str(out)]
    )
    _assert_one_line_error(
        result, path, "unknown channel 'rotor'; channels are strut, caliper, driver_ear"
    )
    assert _leftovers(tmp_path, "spec.png") == []
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--channel", "7"])
    _assert_one_line_error(result, path, "unknown channel '7'")
    csv = tmp_path / "events.csv"
    result = CliRunner().invoke(cli, ["detect", str(path), "--channel", "Rotor", "--csv", str(csv)])
    _assert_one_line_error(result, path, "channels are strut, caliper, driver_ear")
    assert not csv.exists()


def test_clip_and_nan_checks_in_the_library(tmp_path):
    path, _ = _clipped(tmp_path)
    with open_recording(path) as rec:
        assert rec.full_scale == pytest.approx(1 - 2**-15)
        assert rec.read("caliper").shape == (int(1.5 * FS),)  # other channels read fine
        with pytest.raises(RecordingError, match="clipped"):
            rec.read("strut")
        # a few isolated full-scale samples are peaks, not clipping
    path = tmp_path / "peaks.wav"
    x = signal()
    x[100, 0] = x[300, 0] = 1.0
    write_soundfile(path, x, FS, CHANNELS, subtype="PCM_16")
    with open_recording(path) as rec:
        assert rec.read("strut").max() == pytest.approx(1.0, abs=1e-4)
    assert issubclass(RecordingError, GroanmeterError)


# -- good input ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "suffix, subtype, tol",
    [
        (".wav", "PCM_16", 2**-15),
        (".wav", "PCM_24", 2**-23),
        (".wav", "PCM_32", 2**-31),
        (".wav", "FLOAT", 1e-7),
        (".flac", "PCM_16", 2**-15),
        (".flac", "PCM_24", 2**-23),
    ],
)
def test_subtypes_round_trip(tmp_path, suffix, subtype, tol):
    path = tmp_path / f"run{suffix}"
    x = signal()
    write_soundfile(path, x, FS, CHANNELS, subtype=subtype)
    with open_recording(path) as rec:
        assert rec.sample_rate_hz == FS
        assert rec.n_samples == x.shape[0]
        assert rec.channel_names == ["strut", "caliper", "driver_ear"]
        assert rec.channel("driver_ear").unit == "Pa"
        assert np.max(np.abs(rec.read_channels() - x)) <= tol * 1.01
        assert (rec.full_scale is None) == (subtype == "FLOAT")


@pytest.mark.parametrize("fs", [44100, 25600, 8000])
def test_any_sample_rate_through_the_cli(tmp_path, fs):
    path = tmp_path / "run.wav"
    write_soundfile(path, signal(fs), fs, CHANNELS, subtype="PCM_24")
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--json", "--channel", "caliper"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["sample_rate_hz"] == fs
    c = out["channels"][0]
    assert c["df_hz"] == pytest.approx(0.1831, rel=0.01)
    # the caliper's 76 Hz sine of 0.25 g: mean square 0.25^2 / 2 in the 70-80 Hz band
    bands = c["bands"]
    n = int(np.argmax(bands["mean_square"]))
    assert abs(bands["centre_hz"][n] - 76.0) < bands["band_hz"]
    assert bands["mean_square"][n] == pytest.approx(0.25**2 / 2, rel=0.03)


def test_scale_is_applied(tmp_path):
    path = tmp_path / "scaled.wav"
    x = signal(amp=0.5) * np.array([1.0, 1.0, 1.0])
    stored = x / np.array([0.5, 2.0, 1.0])
    soundfile.write(str(path), stored, FS, subtype="PCM_24")
    sidecar(
        path,
        [
            Channel("strut", "acceleration", "g", scale=0.5),
            Channel("caliper", "acceleration", "g", scale=2.0),
            Channel("driver_ear", "sound_pressure", "Pa"),
        ],
        sample_rate=FS,
    )
    with open_recording(path) as rec:
        assert np.allclose(rec.read_channels(), x, atol=1e-5)
    # the spectrum sees physical units: caliper sine of 0.25 g
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--json", "--channel", "caliper"])
    assert result.exit_code == 0, result.output
    spec = json.loads(result.output)["channels"][0]
    assert spec["mean_square"] == pytest.approx(0.25**2 / 2, rel=0.01)


def test_channel_names_case_insensitive_and_by_index(tmp_path):
    path = tmp_path / "run.wav"
    write_soundfile(path, signal(), FS, CHANNELS, subtype="PCM_16")
    with open_recording(path) as rec:
        assert rec.channel_index("CALIPER") == 1
        assert rec.channel_index("Driver_Ear") == 2
        assert rec.channel_index(1) == 1
        assert rec.channel_index("2") == 2
        assert np.array_equal(rec.read("Caliper"), rec.read(1))
    result = CliRunner().invoke(
        cli, ["spectrum", str(path), "--json", "--channel", "STRUT", "--channel", "2"]
    )
    assert result.exit_code == 0, result.output
    names = [c["channel"] for c in json.loads(result.output)["channels"]]
    assert names == ["strut", "driver_ear"]


def test_no_sidecar_gives_ch_names(tmp_path):
    path = tmp_path / "bare.wav"
    soundfile.write(str(path), signal(), FS, subtype="PCM_16")
    with open_recording(path) as rec:
        assert rec.channel_names == ["ch0", "ch1", "ch2"]
        assert rec.channel("ch1").quantity == "other"
    result = CliRunner().invoke(cli, ["spectrum", str(path), "--json", "--channel", "CH1"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["channels"][0]["channel"] == "ch1"


def test_an_empty_sidecar_says_how_it_came_to_be_empty(tmp_path):
    path = tmp_path / "run.wav"
    soundfile.write(str(path), signal(), FS, subtype="PCM_16")
    (tmp_path / "run.json").write_text("")
    result = CliRunner().invoke(cli, ["detect", str(path)])
    assert result.exit_code != 0
    assert "run.json: empty sidecar (0 bytes)" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_json_redirected_onto_the_sidecar_is_named(tmp_path):
    """``groanmeter detect run.wav --json > run.json``: the shell empties the sidecar
    before groanmeter starts; the error says so instead of "unreadable"."""
    path = tmp_path / "run.wav"
    soundfile.write(str(path), signal(), FS, subtype="PCM_16")
    side = tmp_path / "run.json"
    with open(side, "w") as stdout:  # what the shell's `> run.json` does
        done = subprocess.run(
            [sys.executable, "-m", "groanmeter", "detect", str(path), "--json"],
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
        )
    assert done.returncode != 0
    assert "standard output" in done.stderr and "restore the sidecar" in done.stderr


def test_hdf5_channel_order_follows_the_channels_attr(tmp_path):
    path = tmp_path / "ordered.h5"
    x = signal(n_channels=3)
    with h5py.File(path, "w") as fh:
        fh.attrs["sample_rate"] = 25600.0
        fh.attrs["channels"] = ["rotor", "caliper", "normal_force"]
        for name, col, q, u in (
            ("caliper", 1, "acceleration", "g"),
            ("normal_force", 2, "force", "N"),
            ("rotor", 0, "acceleration", "g"),
        ):
            ds = fh.create_dataset(name, data=x[:, col])
            ds.attrs["quantity"] = q
            ds.attrs["unit"] = u
        fh.create_dataset("states/theta_d", data=np.zeros(10))
    with open_recording(path) as rec:
        assert rec.channel_names == ["rotor", "caliper", "normal_force"]
        assert rec.sample_rate_hz == 25600.0
        assert rec.channel("normal_force").unit == "N"
        assert np.array_equal(rec.read("rotor"), x[:, 0])
    # without the attribute: channels with a quantity, sorted by name
    path2 = tmp_path / "unordered.h5"
    with h5py.File(path2, "w") as fh:
        fh.attrs["sample_rate"] = 25600.0
        for name in ("rotor", "caliper"):
            fh.create_dataset(name, data=x[:, 0]).attrs["quantity"] = "acceleration"
        fh.create_dataset("notes", data=np.zeros(3))  # no quantity: not a channel
    with open_recording(path2) as rec:
        assert rec.channel_names == ["caliper", "rotor"]


@pytest.mark.parametrize("suffix", [".wav", ".h5"])
def test_blocks_concatenate_to_read(tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    x = signal(seconds=1.3)
    if suffix == ".wav":
        write_soundfile(path, x, FS, CHANNELS, subtype="PCM_24")
    else:
        write_hdf5_recording(path, x, FS, CHANNELS)
    with open_recording(path) as rec:
        whole = rec.read_channels(["caliper", "strut"])
        for block in (1, 777, 10_000, 10**7):
            if block == 1:
                firsts, parts = zip(
                    *rec.blocks(["caliper", "strut"], block, start=100, stop=105), strict=True
                )
                assert firsts == (100, 101, 102, 103, 104)
                assert np.array_equal(np.vstack(parts), whole[100:105])
                continue
            pieces = list(rec.blocks(["caliper", "strut"], block))
            assert [f for f, _ in pieces] == list(range(0, x.shape[0], block))
            assert np.array_equal(np.vstack([b for _, b in pieces]), whole)
        assert np.array_equal(rec.read("caliper", 500, 900), whole[500:900, 0])


def test_scale_that_overflows_to_inf_is_an_error(tmp_path):
    """Finite stored samples times a huge sidecar scale must not slip through as inf."""
    path = tmp_path / "big.wav"
    soundfile.write(str(path), np.full((100, 1), 4.0), 48000, subtype="FLOAT")
    (tmp_path / "big.json").write_text(json.dumps({"channels": [{"name": "x", "scale": 1e308}]}))
    with pytest.raises(RecordingError, match="NaN/inf"):
        open_recording(path).read("x")
