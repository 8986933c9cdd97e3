"""diagnose (and fit) in seconds, for tests of what diagnose *reports* (identifiability,
notes, wiring, what batch stores), not of how well it calibrates."""

from __future__ import annotations

from pathlib import Path

import pytest

#: Banks of the tiny calibration (entries).
TINY_BANK_SIZE = 16


def apply_tiny_calibration(mp: pytest.MonkeyPatch, cache_dir: Path):
    """16-entry banks cached in ``cache_dir``, a few simulations per stage (the residual
    signature's too), no refinement stages; returns the diagnose Settings used.

    The budgets become the defaults of ``diagnose`` and ``fit``, so the CLI runs with
    them too.
    """
    from groanmeter.compare import bank, signature
    from groanmeter.compare import diagnose as diagnose_module
    from groanmeter.compare import fit as fit_module

    settings = diagnose_module.Settings(bank_starts=2, baseline_budget=6, candidate_budget=6)
    mp.setenv("GROANMETER_CACHE", str(cache_dir))
    mp.setattr(bank, "BASELINE_SIZE", TINY_BANK_SIZE)
    mp.setattr(bank, "EFFECT_SIZE", TINY_BANK_SIZE)
    mp.setitem(fit_module.fit.__kwdefaults__, "refine", ())
    mp.setitem(diagnose_module.diagnose.__kwdefaults__, "settings", settings)
    # an unexplained verdict probes the residual's signature: a few simulations per term
    mp.setattr(signature, "TERM_BUDGET", 4)
    mp.setattr(signature, "TERM_REFINE", ())
    return settings
