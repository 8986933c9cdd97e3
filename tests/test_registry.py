"""The one registry pattern behind effects, recording readers and solvers."""

from __future__ import annotations

import importlib.metadata
import logging

import pytest

from groanmeter.errors import GroanmeterError, ModelError, RecordingError
from groanmeter.io.readers import READERS, open_recording, reader_suffixes
from groanmeter.registry import Registry
from groanmeter.sim import SOLVERS, simulate


class _EntryPoint:
    def __init__(self, name, value, load):
        self.name, self.value, self.load = name, value, load


def test_names_are_case_insensitive_and_builtin_strings_load_lazily():
    registry = Registry("thing", builtins={"Dedent": "textwrap:dedent", "one": 1})
    assert registry.n_scans == 0  # nothing imported or scanned at construction
    import textwrap

    assert registry.get(" DEDENT ") is textwrap.dedent and registry.get("ONE") == 1
    assert registry.names() == ["dedent", "one"] and "Dedent" in registry
    assert registry.find("two") is None


def test_unknown_name_raises_the_registrys_error_listing_the_choices():
    registry = Registry("gizmo", builtins={"b": 2, "a": 1}, error=ModelError)
    with pytest.raises(ModelError, match=r"^unknown gizmo 'c'; choose from a, b$"):
        registry.get("c")
    with pytest.raises(GroanmeterError, match="choose from none"):
        Registry("gizmo").get("x")


def test_runtime_registration_wins_over_builtins_and_entry_points(monkeypatch):
    plugin = _EntryPoint("a", "pkg:a", lambda: "from plug-in")
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [plugin])
    registry = Registry("thing", builtins={"a": 0}, entry_point_group="things")
    assert registry.get("a") == "from plug-in"
    registry.register("A", "registered")
    assert registry.get("a") == "registered" and registry.as_dict() == {"a": "registered"}


def test_a_rejected_plugin_is_skipped_with_one_warning_until_refresh(monkeypatch, caplog):
    def accept(name, value):
        if not isinstance(value, int):
            raise TypeError(f"{value!r} is not a number")
        return name

    plugins = [_EntryPoint("good", "pkg:good", lambda: 7), _EntryPoint("bad", "pkg:bad", str)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: plugins)
    registry = Registry("number", entry_point_group="numbers", accept=accept)
    with caplog.at_level(logging.WARNING, logger="groanmeter.registry"):
        for _ in range(3):
            assert registry.get("good") == 7 and registry.names() == ["good"]
    assert len(caplog.records) == 1 and "'bad' (pkg:bad) skipped: TypeError" in caplog.text
    registry.refresh()
    registry.names()
    assert registry.n_scans == 2 and len(caplog.records) == 2


def test_readers_are_found_by_suffix_case_insensitively(tmp_path):
    assert {".wav", ".flac", ".h5", ".mat"} <= set(reader_suffixes())
    assert READERS.find(".WAV") is READERS.find(".wav") is not None
    odd = tmp_path / "run.xyz"
    odd.write_bytes(b"")
    with pytest.raises(RecordingError, match=r"run\.xyz: unknown recording format '\.xyz'"):
        open_recording(odd)


def test_solvers_are_one_registry():
    assert SOLVERS.names() == ["fast", "paper-rk23", "paper-rk45"]
    with pytest.raises(ModelError, match="unknown solver 'euler'; choose from fast, paper-rk23"):
        simulate(object(), solver="euler")
    assert SOLVERS.get("Paper-RK45") is SOLVERS.get("paper-rk45")
