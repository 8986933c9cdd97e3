"""Output files appear whole or not at all: write to a temporary file, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from groanmeter.signals import stop_signals_held


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: mkstemp creates files 0600; outputs get the usual mode from the umask (read once, at
#: import, as os.umask can only be read by setting it).
_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    On any exception the temporary file is removed and ``path`` is untouched,
    so a failed command never leaves a half-written output behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        with stop_signals_held():
            fd, tmp_name = tempfile.mkstemp(
                prefix=f".{path.name}.", suffix=".part", dir=path.parent
            )
            os.close(fd)
            tmp = Path(tmp_name)
        yield tmp
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_outputs(*paths: str | Path | None) -> Iterator[list[Path | None]]:
    """Temporary paths for several outputs, renamed to theirs only when all are written.

    Yields one temporary path per entry of ``paths`` (None stays None), beside
    its output and ending in the output's suffix, so writers that pick the
    format from it (figures, WAV) work. When the block raises, every
    temporary is removed and no output is touched: a command that fails
    after writing its CSV leaves no CSV.
    """
    temps: list[Path | None] = []
    try:
        for path in paths:
            if path is None:
                temps.append(None)
                continue
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            with stop_signals_held():
                fd, name = tempfile.mkstemp(
                    prefix=f".{path.name}.", suffix=f".part{path.suffix}", dir=path.parent
                )
                os.close(fd)
                temps.append(Path(name))
        yield temps
        for path, tmp in zip(paths, temps, strict=True):
            if tmp is not None:
                os.chmod(tmp, _FILE_MODE)
                os.replace(tmp, path)
    finally:
        for tmp in temps:
            if tmp is not None and tmp.exists():
                tmp.unlink()
