"""Errors that reach the user as one line: ``<file>: <problem>``."""

from __future__ import annotations

from pathlib import Path


class GroanmeterError(Exception):
    """A problem the user can fix; the CLI prints it as one line and exits 1."""


class RecordingError(GroanmeterError):
    """A recording cannot be read or is not valid; the message names the file."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(problem if path is None else f"{path}: {problem}")


class ParameterError(GroanmeterError, ValueError):
    """A value given to a library function is outside what it accepts (a band above
    the Nyquist frequency, a window of no samples...); the message names the value."""


class ModelError(GroanmeterError):
    """A model parameter, effect or forcing is not physical or not known."""


def short_message(exc: BaseException) -> str:
    """A library exception as one short line (for ``<file>: <problem> (<why>)``)."""
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def failure_line(exc: BaseException) -> str:
    """Why a batch task failed, on one line: a library error's message as it is, any
    other exception with its type name in front (it is a bug, not bad input)."""
    text = " ".join(str(exc).split())
    if isinstance(exc, GroanmeterError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
