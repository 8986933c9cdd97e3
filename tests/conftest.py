"""Shared fixtures."""

import pytest
from _tiny_calibration import apply_tiny_calibration


@pytest.fixture
def tiny_calibration(monkeypatch, tmp_path_factory):
    """diagnose (and fit) in seconds (``_tiny_calibration``); returns its Settings."""
    return apply_tiny_calibration(monkeypatch, tmp_path_factory.mktemp("cache"))
