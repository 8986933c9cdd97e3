"""Open any recording by its file suffix: one registry of readers.

Built-in: ``.wav``, ``.flac`` (soundfile + JSON sidecar) and ``.h5``/``.hdf5``
(h5py). Readers for test-bench formats (MDF4, TDMS, UFF58, MAT) register here
too; they import their optional dependency lazily and name the extra to
install when it is missing. Suffixes are case-insensitive keys of a
:class:`groanmeter.registry.Registry`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from groanmeter.errors import RecordingError
from groanmeter.io.recording import Recording
from groanmeter.io.units import canonical_channel
from groanmeter.registry import Registry

ReaderFactory = Callable[[Path], Recording]
READERS: Registry[ReaderFactory] = Registry("recording format")


def register_reader(suffixes: tuple[str, ...], factory: ReaderFactory) -> None:
    """Make ``open_recording`` use ``factory`` for files ending in ``suffixes``."""
    for suffix in suffixes:
        READERS.register(suffix, factory)


def reader_suffixes() -> list[str]:
    return READERS.names()


def open_recording(path: str | Path) -> Recording:
    """Open a recording for lazy reading; raise RecordingError naming the file.

    Channels in a known unit come back in their quantity's canonical unit (g,
    Pa, N, bar...; :func:`groanmeter.io.units.canonical_channel`).
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(path, "no such file")
    if path.is_dir():
        raise RecordingError(path, "is a directory, not a recording")
    factory = READERS.find(path.suffix)
    if factory is None:
        raise RecordingError(
            path, f"unknown recording format {path.suffix!r}; known: {', '.join(reader_suffixes())}"
        )
    recording = factory(path)
    try:
        recording.channels = tuple(canonical_channel(c, path) for c in recording.channels)
    except RecordingError:
        recording.close()
        raise
    return recording


def _soundfile(path: Path) -> Recording:
    from groanmeter.io.soundfile_reader import SoundFileRecording

    return SoundFileRecording(path)


def _hdf5(path: Path) -> Recording:
    from groanmeter.io.hdf5 import HDF5Recording

    return HDF5Recording(path)


register_reader((".wav", ".flac"), _soundfile)
register_reader((".h5", ".hdf5"), _hdf5)


def _format(module: str, cls: str) -> ReaderFactory:
    """A factory importing ``groanmeter.io.formats.<module>`` only when a file is opened."""

    def factory(path: Path) -> Recording:
        import importlib

        return getattr(importlib.import_module(f"groanmeter.io.formats.{module}"), cls)(path)

    return factory


register_reader((".mf4", ".mdf"), _format("mdf", "MDFRecording"))
register_reader((".tdms",), _format("tdms", "TDMSRecording"))
register_reader((".uff", ".unv"), _format("uff", "UFFRecording"))
register_reader((".mat",), _format("mat", "MATRecording"))
