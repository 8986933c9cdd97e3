"""One registry of effects: built-ins, entry points and user files, by case-insensitive name.

- Built-ins live in ``groanmeter/effects/<name>.py`` (listed in ``BUILTIN``).
- Installed packages add effects through the entry-point group
  ``groanmeter.effects`` (``name = "package.module:EffectClass"``).
- ``load_effect_file("my_effect.py")`` registers every Effect subclass in a file.

``parse_effect("stribeck:vs=0.05,dmu=0.2")`` builds an instance.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from importlib.metadata import entry_points
from pathlib import Path

from groanmeter.effects.base import Effect
from groanmeter.errors import ModelError

BUILTIN = ("stribeck", "pad_viscous", "caliper_mode", "hydraulic_lag", "torque_ripple", "backlash")
ENTRY_POINT_GROUP = "groanmeter.effects"

_USER: dict[str, type[Effect]] = {}


def _builtin(name: str) -> type[Effect] | None:
    if importlib.util.find_spec(f"groanmeter.effects.{name}") is None:
        return None
    module = importlib.import_module(f"groanmeter.effects.{name}")
    return _effect_classes(module)[0]


def _effect_classes(module) -> list[type[Effect]]:
    found = [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj)
        and issubclass(obj, Effect)
        and obj is not Effect
        and obj.name
        and obj.__module__ == module.__name__
    ]
    return found


def available_effects() -> dict[str, type[Effect]]:
    """Every effect known now: name -> class (built-ins, entry points, user files)."""
    found: dict[str, type[Effect]] = {}
    for name in BUILTIN:
        cls = _builtin(name)
        if cls is not None:
            found[cls.name.lower()] = cls
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:  # a broken plug-in must not hide the others
            raise ModelError(
                f"effect entry point {ep.name!r} ({ep.value}) failed to load: {exc}"
            ) from None
        if not (inspect.isclass(cls) and issubclass(cls, Effect)):
            raise ModelError(
                f"effect entry point {ep.name!r} ({ep.value}) is not an Effect subclass"
            )
        found[(cls.name or ep.name).lower()] = cls
    found.update(_USER)
    return found


def get_effect(name: str) -> type[Effect]:
    """The effect class called ``name`` (case-insensitive); unknown names list the choices."""
    effects = available_effects()
    try:
        return effects[name.strip().lower()]
    except KeyError:
        raise ModelError(
            f"unknown effect {name!r}; choose from {', '.join(sorted(effects)) or 'none'}"
        ) from None


def parse_effect(spec: str) -> Effect:
    """``"name"`` or ``"name:key=value,key=value"`` -> an Effect instance."""
    name, _, args = spec.partition(":")
    values: dict[str, float] = {}
    for item in filter(None, (a.strip() for a in args.split(","))):
        key, sep, text = item.partition("=")
        if not sep:
            raise ModelError(f"effect {spec!r}: {item!r} is not key=value")
        try:
            values[key.strip()] = float(text)
        except ValueError:
            raise ModelError(f"effect {spec!r}: {key.strip()}={text!r} is not a number") from None
    return get_effect(name)(**values)


def load_effect_file(path: str | Path) -> list[type[Effect]]:
    """Import a Python file and register every Effect subclass it defines."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: no such effect file")
    spec = importlib.util.spec_from_file_location(f"groanmeter_user_effect_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        raise ModelError(
            f"{path}: effect file failed to import ({type(exc).__name__}: {exc})"
        ) from None
    classes = _effect_classes(module)
    if not classes:
        raise ModelError(f"{path}: defines no Effect subclass with a name")
    for cls in classes:
        _USER[cls.name.lower()] = cls
    return classes
