"""Shared fixtures."""

import pytest
from _tiny_calibration import apply_tiny_calibration

from groanmeter.effects.registry import EFFECTS


@pytest.fixture(autouse=True)
def effect_registry_restored(monkeypatch):
    """An effect file a test loads is registered for that test only: a leaked effect is
    one more diagnose candidate in every later test."""
    monkeypatch.setattr(EFFECTS, "_registered", dict(EFFECTS._registered))


@pytest.fixture
def tiny_calibration(monkeypatch, tmp_path_factory):
    """diagnose (and fit) in seconds (``_tiny_calibration``); returns its Settings."""
    return apply_tiny_calibration(monkeypatch, tmp_path_factory.mktemp("cache"))
