"""TOML files the commands read (model parameter files, batch configs): one reader, one
number check, so every bad file gets the same one-line error naming it."""

from __future__ import annotations

import tomllib
from pathlib import Path

from groanmeter.errors import GroanmeterError


def read_toml(path: Path, what: str, error: type[GroanmeterError] = GroanmeterError) -> dict:
    """The parsed file; a missing or unparsable one raises ``error`` naming ``path`` and
    ``what`` it is (e.g. "parameter file")."""
    if not path.is_file():
        raise error(f"{path}: no such {what}")
    try:
        return tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"{path}: unreadable {what} ({exc})") from None


def is_number(value: object) -> bool:
    """A TOML integer or float (TOML's true/false are Python bools, and bool is an int)."""
    return isinstance(value, int | float) and not isinstance(value, bool)
