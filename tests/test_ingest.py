"""Plain files just work: a WAV or FLAC without a sidecar is analysed in file units.

Every analysis command (detect, metrics, spectrum, waterfall, plot, batch)
takes a mono, a 64-channel, an 8 kHz and an int16 file without a sidecar:
every channel ``ch0..chN``, quantity ``other``, no unit, with one note on
stderr; ``--channel ch0`` works in each of them.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import soundfile
from click.testing import CliRunner

from groanmeter.cli.main import cli
from groanmeter.io import open_recording


def groan_like(fs: float, seconds: float = 3.0, rate_hz: float = 40.0) -> np.ndarray:
    """Noise with a 1 s train of decaying 400 Hz impulses at ``rate_hz`` from 1 s."""
    n = int(seconds * fs)
    x = 0.01 * np.random.default_rng(0).standard_normal(n)
    tail = np.arange(int(0.005 * fs))
    pulse = 0.5 * np.exp(-tail / (0.001 * fs)) * np.sin(2 * np.pi * 400 * tail / fs)
    for k in range(int(1.0 * fs), int(2.0 * fs), int(fs / rate_hz)):
        x[k : k + pulse.size] += pulse
    return x


#: name -> (suffix, sample rate Hz, channels, soundfile subtype)
PLAIN_FILES = {
    "mono-int16-8k": (".wav", 8000, 1, "PCM_16"),
    "64ch-float-16k": (".wav", 16000, 64, "FLOAT"),
    "flac-int16-48k": (".flac", 48000, 2, "PCM_16"),
}


#: Channels that carry the groan; the others are silent (all zero: no events).
N_LOUD = 4


def plain_file(tmp_path, case):
    suffix, fs, n_channels, subtype = PLAIN_FILES[case]
    x = groan_like(fs)
    data = np.column_stack(
        [x * (0.5 + 0.1 * i) if i < N_LOUD else np.zeros_like(x) for i in range(n_channels)]
    )
    path = tmp_path / f"run{suffix}"
    soundfile.write(str(path), data, fs, subtype=subtype)
    return path, n_channels


def _commands(path, tmp_path):
    return {
        "detect": ["detect", str(path), "--json"],
        "metrics": ["metrics", str(path), "--json"],
        "spectrum": ["spectrum", str(path), "--event", "1", "--json"],
        "waterfall": ["waterfall", str(path), "--event", "1", "--json"],
        "plot": ["plot", str(path), "-o", str(tmp_path / "p.png"), "--json"],
        "batch": ["batch", str(path), "-o", str(tmp_path / "camp.h5"), "-j", "1", "--json"],
    }


@pytest.mark.parametrize("case", sorted(PLAIN_FILES))
def test_no_sidecar_every_command_analyses_every_channel(case, tmp_path, caplog):
    path, n_channels = plain_file(tmp_path, case)
    names = [f"ch{i}" for i in range(n_channels)]
    for name, args in _commands(path, tmp_path).items():
        if name == "plot" and n_channels > N_LOUD:
            continue  # 64 subplots take ~20 s to draw; plot --channel ch0 is tested below
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0, f"{name}: {result.output}"
        notes = [r.getMessage() for r in caplog.records if "no sidecar" in r.getMessage()]
        if name != "batch" or n_channels == 1:  # batch may open the file in a worker
            assert len(notes) == 1, (name, notes)
            expected = "channel ch0" if n_channels == 1 else f"channels ch0..ch{n_channels - 1}"
            assert f"{expected} in raw file units" in notes[0]
        out = json.loads(result.stdout)
        if name == "detect":
            assert [c["name"] for c in out["channels"]] == names
            assert {c["unit"] for c in out["channels"]} == {""}
            # every loud channel sees the one train of impulses: one event (one id) over them
            assert [e["channel"] for e in out["events"]] == ["+".join(names[:N_LOUD])]
            assert all(e["kind"] == "groan" for e in out["events"])
            assert all(abs(e["impulse_rate_hz"] - 40.0) < 0.5 for e in out["events"])
        elif name == "metrics":
            assert {r["channel"] for r in out["metrics"]} == set(names)
        elif name == "batch":
            assert out["n_failed"] == 0
            assert out["totals"]["n_events"] == 1  # one release, one event id


@pytest.mark.parametrize("case", ["mono-int16-8k", "64ch-float-16k"])
def test_channel_ch0_works_in_every_command(case, tmp_path):
    path, _ = plain_file(tmp_path, case)
    for name, args in _commands(path, tmp_path).items():
        if name == "waterfall":
            args = [*args, "--channel", "ch0"]
        else:
            args = [*args, "--channel", "CH0"]  # names are case-insensitive
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0, f"{name}: {result.output}"
        out = json.loads(result.stdout)
        if name == "detect":
            assert [c["name"] for c in out["channels"]] == ["ch0"]
        elif name == "plot":
            assert out["events"] == [1]
        elif name == "spectrum":
            assert [c["channel"] for c in out["channels"]] == ["ch0"]
        elif name == "waterfall":
            assert out["channel"] == "ch0"


def test_no_sidecar_recording_reads_file_units(tmp_path):
    path, _ = plain_file(tmp_path, "mono-int16-8k")
    with open_recording(path) as rec:
        ch = rec.channels[0]
        assert (ch.name, ch.quantity, ch.unit, ch.scale) == ("ch0", "other", "", 1.0)
        x = rec.read(0)
    # int16 PCM comes back as a fraction of full scale, as soundfile reads it
    assert np.max(np.abs(x - 0.5 * groan_like(8000))) < 2**-15
