"""Shared fixtures."""

import pytest

#: Banks of the tiny calibration (entries).
TINY_BANK_SIZE = 16


@pytest.fixture
def tiny_calibration(monkeypatch, tmp_path_factory):
    """diagnose (and fit) in seconds: 16-entry banks cached in a tmp directory, a few
    simulations per stage, no refinement stages; returns the diagnose Settings used.

    For tests of what diagnose *reports* (identifiability, notes, wiring), not of how
    well it calibrates: the budgets are the defaults of ``diagnose`` and ``fit``, so the
    CLI runs with them too.
    """
    from groanmeter.compare import bank
    from groanmeter.compare import diagnose as diagnose_module
    from groanmeter.compare import fit as fit_module

    settings = diagnose_module.Settings(bank_starts=2, baseline_budget=6, candidate_budget=6)
    monkeypatch.setenv("GROANMETER_CACHE", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.setattr(bank, "BASELINE_SIZE", TINY_BANK_SIZE)
    monkeypatch.setattr(bank, "EFFECT_SIZE", TINY_BANK_SIZE)
    monkeypatch.setitem(fit_module.fit.__kwdefaults__, "refine", ())
    monkeypatch.setitem(diagnose_module.diagnose.__kwdefaults__, "settings", settings)
    return settings
