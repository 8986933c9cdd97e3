"""Output paths checked before any computation: never an input, always writable.

:func:`check_output_path` refuses an output that would replace an input
recording, the JSON sidecar of an input WAV/FLAC, an input of any other kind
(events JSON, config, store), an existing HDF5 file that is not the
command's own kind of store, or a path whose directory cannot be written.
Every command calls it (through :func:`check_outputs`) on all its outputs
before it reads or computes anything, so a mistake costs nothing and
destroys nothing.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from groanmeter.errors import GroanmeterError
from groanmeter.signals import stop_signals_held

#: Suffixes of recordings described by a JSON sidecar of the same stem.
SIDECAR_SUFFIXES = (".wav", ".flac")


class OutputError(GroanmeterError):
    """An output path is not acceptable; the message names the path."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _protected(inputs: Iterable[str | Path | None]) -> list[tuple[Path, str]]:
    """(path, what it is) for every input and the sidecar of every input WAV/FLAC."""
    out = []
    for item in inputs:
        if item is None or str(item) == "-":
            continue
        path = Path(item)
        out.append((path, "an input of this command"))
        if path.suffix.lower() in SIDECAR_SUFFIXES:
            out.append((path.with_suffix(".json"), f"the sidecar of the input {path}"))
    return out


def _store_format(path: Path) -> str | None:
    """The ``format`` root attribute of an HDF5 file, "" when it has none, None if not HDF5."""
    import h5py

    try:
        with h5py.File(path, "r") as fh:
            value = fh.attrs.get("format", "")
    except OSError:
        return None
    return value.decode() if isinstance(value, bytes) else str(value)


def _check_writable(path: Path) -> None:
    """The nearest existing ancestor of ``path`` is a directory a file can be created in."""
    parent = path.parent
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(path, f"cannot write: {parent} is not a directory")
    try:
        with stop_signals_held():  # no probe left behind by a signal
            fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=parent)
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise OutputError(path, f"cannot write in {parent} ({exc.strerror or exc})") from None


def check_output_path(
    path: str | Path,
    *,
    inputs: Iterable[str | Path | None] = (),
    store_format: str | None = None,
) -> Path:
    """Refuse an output path that would destroy an input or cannot be written.

    Parameters
    ----------
    path : output file the command will write (atomically, replacing it).
    inputs : the command's input files (recordings, events JSON, config...);
        ``None`` and ``-`` (stdin) are skipped. The JSON sidecar of an input
        ``.wav``/``.flac`` is protected too.
    store_format : str, optional
        For an output that is a store of the command's own kind: an existing
        file at ``path`` must be HDF5 whose root ``format`` attribute is this
        (e.g. ``groanmeter-campaign``); any other file is refused.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        ``path`` is a directory, an input, an input's sidecar, an existing
        foreign file where a store is expected, or not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(path, "is a directory; give a file name")
    for protected, what in _protected(inputs):
        if _same(path, protected):
            raise OutputError(path, f"is {what}; refusing to overwrite it, choose another name")
    if store_format is not None and path.exists():
        found = _store_format(path)
        if found != store_format:
            kind = "not an HDF5 file" if found is None else "an HDF5 file of another kind"
            raise OutputError(
                path,
                f"exists and is {kind}, not a {store_format} store; refusing to replace it "
                "(remove it or choose another name)",
            )
    _check_writable(path)
    return path


def check_outputs(
    outputs: Iterable[str | Path | None],
    *,
    inputs: Iterable[str | Path | None] = (),
) -> list[Path]:
    """:func:`check_output_path` for every given output (``None`` skipped), and no two alike.

    Returns the checked paths in order.
    """
    inputs = list(inputs)
    checked: list[Path] = []
    for item in outputs:
        if item is None:
            continue
        path = check_output_path(item, inputs=inputs)
        for earlier in checked:
            if _same(path, earlier):
                raise OutputError(path, "is given for two outputs of this command")
        checked.append(path)
    return checked
