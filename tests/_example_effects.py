"""The documented example effects, for tests whose contract covers every effect a user can load."""

from pathlib import Path

from groanmeter.effects import registry
from groanmeter.effects.base import Effect
from groanmeter.effects.registry import available_effects, load_effect_file

#: The user-effect example (README) and the unknown-effect guide's effect.
EXAMPLE_FILES = tuple(
    Path(__file__).resolve().parents[1] / "examples" / name
    for name in ("my_effect.py", "rotor_mode.py")
)


def effects_with_examples() -> dict[str, type[Effect]]:
    """Every registered effect plus the examples, name -> class (for parametrize, at import).

    The registry is restored before returning: an example registered at import reached
    every later test of the session, where diagnose fitted it as one more candidate (in
    CI the held-out baselines were polished from its calibration too).
    """
    saved = dict(registry.EFFECTS._registered)
    register_examples()
    effects = available_effects()
    registry.EFFECTS._registered = saved
    return effects


def register_examples() -> None:
    """Register the examples (a test's own registry: conftest restores it afterwards)."""
    for path in EXAMPLE_FILES:
        load_effect_file(path)
