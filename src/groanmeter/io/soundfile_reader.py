"""WAV / FLAC recordings through soundfile, with the JSON sidecar of docs/format.md.

``run.wav`` is described by ``run.json`` (same stem): channel names,
quantities, units, optional ``scale`` and ``sample_rate`` (docs/format.md).
Without a sidecar (or one without ``channels``) the channels are ``ch0, ch1,
...``, quantity ``other``, in the file's own units (integer PCM as a fraction
of full scale), and one warning says so. A sidecar that disagrees with the
file (sample rate, channel count) is an error, never a guess.
"""

from __future__ import annotations

import io
import json
import logging
import os
import struct
import sys
from pathlib import Path

import numpy as np
import soundfile

from groanmeter.errors import RecordingError, short_message
from groanmeter.io.recording import QUANTITIES, Channel, Recording

log = logging.getLogger(__name__)

#: Bits per sample of the integer PCM subtypes soundfile reports.
_PCM_BITS = {"PCM_S8": 8, "PCM_U8": 8, "PCM_16": 16, "PCM_24": 24, "PCM_32": 32}


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar that describes ``path`` (``run.wav`` -> ``run.json``)."""
    return Path(path).with_suffix(".json")


def _is_stdout(path: Path) -> bool:
    """True when the process's standard output is the file ``path``."""
    try:
        return os.path.samestat(os.fstat(sys.stdout.fileno()), path.stat())
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        return False


def _empty_sidecar_reason(side: Path) -> str:
    if _is_stdout(side):
        return (
            "empty sidecar: it is this command's standard output, which the shell "
            "emptied before groanmeter started (e.g. `--json > run.json`); restore the "
            "sidecar and write the output to another file"
        )
    return "empty sidecar (0 bytes): a shell redirection to it, e.g. `> run.json`, empties it"


#: Files whose no-sidecar note this command (and its forked workers) has given; the
#: CLI empties it when a command starts.
NOTED: set[Path] = set()


def raw_channels(path: Path, n_channels: int, why: str) -> tuple[Channel, ...]:
    """``ch0, ch1, ...`` (quantity ``other``, file units) for an undescribed file, with a
    note, once per file and process."""
    if path.resolve() not in NOTED:
        NOTED.add(path.resolve())
        names = "channel ch0" if n_channels == 1 else f"channels ch0..ch{n_channels - 1}"
        log.warning("%s: %s: %s in raw file units", path, why, names)
    return tuple(Channel(name=f"ch{i}") for i in range(n_channels))


def read_sidecar(path: Path, n_channels: int, sample_rate_hz: float) -> tuple[Channel, ...]:
    """Channels described by the sidecar of ``path``, checked against the file."""
    side = sidecar_path(path)
    if not side.exists():
        return raw_channels(path, n_channels, "no sidecar")
    try:
        text = side.read_text()
        meta = json.loads(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        if side.exists() and side.stat().st_size == 0:
            raise RecordingError(side, _empty_sidecar_reason(side)) from None
        raise RecordingError(side, f"unreadable sidecar: {exc}") from None
    if not isinstance(meta, dict):
        raise RecordingError(side, "sidecar must be a JSON object")
    if "sample_rate" in meta:
        try:
            rate = float(meta["sample_rate"])
        except (TypeError, ValueError):
            raise RecordingError(
                side, f"sample_rate {meta['sample_rate']!r} is not a number"
            ) from None
        if rate != sample_rate_hz:
            raise RecordingError(
                path, f"sidecar says sample_rate {rate:g} Hz, the file has {sample_rate_hz:g} Hz"
            )
    entries = meta.get("channels")
    if entries is None:
        return raw_channels(path, n_channels, f"sidecar {side.name} lists no channels")
    if not isinstance(entries, list) or len(entries) != n_channels:
        count = len(entries) if isinstance(entries, list) else "no list of"
        raise RecordingError(path, f"sidecar describes {count} channels, the file has {n_channels}")
    channels = []
    for i, entry in enumerate(entries):
        channels.append(channel_from_dict(entry, side, default_name=f"ch{i}"))
    names = [c.name.lower() for c in channels]
    if len(set(names)) != len(names):
        raise RecordingError(side, f"duplicate channel names {[c.name for c in channels]}")
    return tuple(channels)


def channel_from_dict(entry: object, where: Path, default_name: str) -> Channel:
    """A :class:`Channel` from one sidecar entry, validated."""
    if not isinstance(entry, dict):
        raise RecordingError(where, f"channel entry {entry!r} is not an object")
    quantity = str(entry.get("quantity", "other"))
    if quantity not in QUANTITIES:
        raise RecordingError(
            where, f"unknown quantity {quantity!r}; choose from {', '.join(QUANTITIES)}"
        )
    try:
        scale = float(entry.get("scale", 1.0))
    except (TypeError, ValueError):
        raise RecordingError(where, f"scale {entry.get('scale')!r} is not a number") from None
    if not np.isfinite(scale) or scale == 0:
        raise RecordingError(where, f"scale {scale!r} must be finite and non-zero")
    return Channel(
        name=str(entry.get("name", default_name)),
        quantity=quantity,
        unit=str(entry.get("unit", "")),
        scale=scale,
        description=str(entry.get("description", "")),
    )


def _wav_data_bytes(path: Path) -> tuple[int, int] | None:
    """(declared data-chunk bytes, bytes present) of a RIFF/WAVE file, else None."""
    with open(path, "rb") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return None
        size = path.stat().st_size
        while True:
            chunk = fh.read(8)
            if len(chunk) < 8:
                return None
            tag, length = chunk[:4], struct.unpack("<I", chunk[4:])[0]
            if tag == b"data":
                return length, size - fh.tell()
            fh.seek(length + (length & 1), 1)


class SoundFileRecording(Recording):
    """A WAV or FLAC file read block by block through soundfile."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            info = soundfile.info(str(self.path))
        except (RuntimeError, soundfile.LibsndfileError, OSError) as exc:
            raise RecordingError(
                self.path, f"unreadable audio file ({short_message(exc)})"
            ) from None
        self.sample_rate_hz = float(info.samplerate)
        self.n_samples = int(info.frames)
        if self.n_samples <= 0:
            raise RecordingError(self.path, "empty recording (no samples)")
        if self.path.suffix.lower() == ".wav":
            declared = _wav_data_bytes(self.path)
            if declared is not None and declared[1] < declared[0]:
                raise RecordingError(
                    self.path,
                    f"truncated: header declares {declared[0]} data bytes, {declared[1]} present",
                )
        bits = _PCM_BITS.get(info.subtype)
        # soundfile maps integer PCM to [-1, 1): +full scale is 1 - 2**-(bits-1).
        self.full_scale = None if bits is None else 1.0 - 2.0 ** -(bits - 1)
        self.channels = read_sidecar(self.path, info.channels, self.sample_rate_hz)
        self._file: soundfile.SoundFile | None = None

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        try:
            if self._file is None:
                self._file = soundfile.SoundFile(str(self.path))
            self._file.seek(start)
            return self._file.read(stop - start, dtype="float64", always_2d=True)
        except (RuntimeError, soundfile.LibsndfileError, OSError) as exc:
            raise RecordingError(self.path, f"read failed ({short_message(exc)})") from None

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def write_soundfile(
    path: str | Path,
    data: np.ndarray,
    sample_rate_hz: float,
    channels: list[Channel],
    subtype: str = "FLOAT",
    *,
    sidecar: str | Path | None = None,
) -> None:
    """Write ``data`` (n, n_channels, physical units) as WAV/FLAC plus its sidecar.

    Stored samples are ``data / scale``; both files are written atomically.
    ``sidecar`` is where the JSON goes (default :func:`sidecar_path`; given
    when ``path`` is a temporary name, see ``io.atomic.atomic_outputs``).
    """
    from groanmeter.io.atomic import atomic_path

    path = Path(path)
    scales = np.array([c.scale for c in channels])
    stored = np.asarray(data, dtype=float) / scales
    side = sidecar_path(path) if sidecar is None else Path(sidecar)
    meta = {
        "sample_rate": sample_rate_hz,
        "channels": [c.to_dict() for c in channels],
    }
    with atomic_path(path) as tmp_audio, atomic_path(side) as tmp_side:
        soundfile.write(
            str(tmp_audio),
            stored,
            int(round(sample_rate_hz)),
            subtype=subtype,
            format=path.suffix.lstrip(".").upper(),
        )
        tmp_side.write_text(json.dumps(meta, indent=2) + "\n")
