"""Property tests: whatever bytes a recording holds, the readers fail only with RecordingError.

Random bytes under every reader suffix, valid files cut off at random
points, valid files with random bytes overwritten, and random JSON sidecars:
opening and reading every sample must either work or raise
:class:`~groanmeter.errors.RecordingError` (a GroanmeterError the CLI prints
as one line), never any other exception.
"""

from __future__ import annotations

import io
import json
import tempfile
from pathlib import Path

import h5py
import numpy as np
import soundfile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groanmeter.errors import RecordingError
from groanmeter.io import Channel, open_recording
from groanmeter.io.hdf5 import write_hdf5_recording

FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FS = 8000
N = 1500


def _samples(n_channels: int = 2) -> np.ndarray:
    t = np.arange(N) / FS
    return np.column_stack([0.4 * np.sin(2 * np.pi * 76 * (k + 1) * t) for k in range(n_channels)])


def _audio_bytes(fmt: str, subtype: str) -> bytes:
    buf = io.BytesIO()
    soundfile.write(buf, _samples(), FS, format=fmt, subtype=subtype)
    return buf.getvalue()


def _hdf5_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.h5"
        write_hdf5_recording(
            path,
            _samples(),
            FS,
            [Channel("caliper", "acceleration", "g"), Channel("rotor", "acceleration", "g")],
        )
        return path.read_bytes()


VALID = {
    ".wav": [_audio_bytes("WAV", s) for s in ("PCM_16", "PCM_24", "FLOAT")],
    ".flac": [_audio_bytes("FLAC", "PCM_16")],
    ".h5": [_hdf5_bytes()],
}
SIDECAR = {
    "sample_rate": FS,
    "channels": [
        {"name": "strut", "quantity": "acceleration", "unit": "g"},
        {"name": "caliper", "quantity": "acceleration", "unit": "g", "scale": 2.0},
    ],
}


def exercise(data: bytes, suffix: str, sidecar: str | None = None) -> None:
    """Write ``data`` under ``suffix`` (and a sidecar), open it and read every sample."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"rec{suffix}"
        path.write_bytes(data)
        if sidecar is not None:
            path.with_suffix(".json").write_text(sidecar)
        try:
            with open_recording(path) as rec:
                assert rec.n_samples > 0 and rec.sample_rate_hz > 0
                names = rec.channel_names
                total = 0
                for _first, block in rec.blocks(block_samples=4096):
                    assert block.shape[1] == len(names)
                    assert np.isfinite(block).all()
                    total += block.shape[0]
                assert total == rec.n_samples
                rec.read(names[-1], 0, 10)
        except RecordingError as exc:
            assert str(path.name) in str(exc) or "rec.json" in str(exc)


def h5_text(max_size: int) -> st.SearchStrategy[str]:
    """Text HDF5 attributes can hold (UTF-8, no embedded NUL)."""
    return st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=max_size)


suffixes = st.sampled_from([".wav", ".flac", ".h5", ".hdf5"])


@FUZZ
@given(data=st.binary(max_size=3000), suffix=suffixes)
def test_random_bytes(data, suffix):
    exercise(data, suffix)


@FUZZ
@given(
    data=st.binary(min_size=4, max_size=400),
    suffix=st.sampled_from([".wav", ".flac", ".h5"]),
)
def test_random_bytes_behind_a_real_magic(data, suffix):
    magic = {".wav": b"RIFF\x24\x00\x00\x00WAVEfmt ", ".flac": b"fLaC", ".h5": b"\x89HDF\r\n\x1a\n"}
    exercise(magic[suffix] + data, suffix)


#: (suffix, index into VALID[suffix]): drawn by name so failing examples print short.
VALID_KEYS = [(suffix, i) for suffix in sorted(VALID) for i in range(len(VALID[suffix]))]


@st.composite
def valid_file(draw):
    suffix, i = draw(st.sampled_from(VALID_KEYS))
    return suffix, i


@FUZZ
@given(file=valid_file(), fraction=st.floats(0.0, 1.0))
def test_valid_files_cut_off(file, fraction):
    suffix, i = file
    data = VALID[suffix][i]
    exercise(data[: int(len(data) * fraction)], suffix)


@FUZZ
@given(
    file=valid_file(),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), min_size=1, max_size=8),
    header_only=st.booleans(),
)
def test_valid_files_with_bytes_overwritten(file, flips, header_only):
    suffix, i = file
    data = VALID[suffix][i]
    buf = bytearray(data)
    span = min(len(buf), 200) if header_only else len(buf)
    for where, value in flips:
        buf[min(int(where * span), len(buf) - 1)] = value
    exercise(bytes(buf), suffix)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
channel_entry = st.fixed_dictionaries(
    {},
    optional={
        "name": st.text(max_size=8) | st.integers(),
        "quantity": st.sampled_from(["acceleration", "sound_pressure", "other", "bogus"])
        | json_values,
        "unit": st.text(max_size=4) | json_values,
        "scale": st.floats() | st.integers(-3, 3) | st.text(max_size=4) | json_values,
        "description": json_values,
    },
)
sidecars = st.one_of(
    json_values.map(json.dumps),
    st.fixed_dictionaries(
        {},
        optional={
            "sample_rate": st.sampled_from([FS, 44100]) | st.floats() | json_values,
            "channels": st.lists(channel_entry, min_size=0, max_size=3) | json_values,
        },
    ).map(lambda d: json.dumps(d, allow_nan=True)),
    st.text(max_size=60),
    st.just(json.dumps(SIDECAR)),
)


@FUZZ
@given(sidecar=sidecars, subtype=st.integers(0, 2))
def test_random_sidecars(sidecar, subtype):
    exercise(VALID[".wav"][subtype], ".wav", sidecar)


@FUZZ
@given(
    rate=st.one_of(
        st.just(8000.0),
        st.floats(),
        st.integers(-(2**62), 2**62),
        h5_text(max_size=4),
        st.sampled_from([[1, 2], [], True, 1 + 2j]),
    ),
    names=st.one_of(st.none(), st.lists(h5_text(max_size=6), max_size=3)),
    quantity=st.one_of(
        st.none(),
        st.sampled_from(["acceleration", "force"]),
        h5_text(max_size=6),
        st.integers(0, 9),
    ),
    scale=st.one_of(
        st.none(), st.floats(), st.sampled_from([0.0, float("nan"), []]), h5_text(max_size=3)
    ),
    dtype=st.sampled_from(["f8", "i2", "u1", "c8", "S4"]),
    ndim=st.integers(0, 2),
)
def test_random_hdf5_attributes(rate, names, quantity, scale, dtype, ndim):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "attrs.h5"
        with h5py.File(path, "w") as fh:
            fh.attrs["sample_rate"] = rate
            if names is not None:
                fh.attrs["channels"] = names
            shape = {0: (), 1: (50,), 2: (50, 2)}[ndim]
            ds = fh.create_dataset("caliper", data=np.ones(shape, dtype=dtype))
            if quantity is not None:
                ds.attrs["quantity"] = quantity
            if scale is not None:
                ds.attrs["scale"] = scale
        exercise(path.read_bytes(), ".h5")
