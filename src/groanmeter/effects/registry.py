"""One registry of effects: built-ins, entry points and user files, by case-insensitive name.

- Built-ins live in ``groanmeter/effects/<name>.py`` (listed in ``BUILTIN``).
- Installed packages add effects through the entry-point group
  ``groanmeter.effects`` (``name = "package.module:EffectClass"``); one that
  fails to load or is not an Effect subclass is skipped with a warning.
- ``load_effect_file("my_effect.py")`` registers every Effect subclass in a file.

Built-ins and entry points are found once, at the first lookup
(:class:`groanmeter.registry.Registry`); ``EFFECTS.refresh()`` scans again.
``parse_effect("stribeck:vs=0.05,dmu=0.2")`` builds an instance.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import sys
from pathlib import Path

from groanmeter.effects.base import Effect
from groanmeter.errors import ModelError
from groanmeter.registry import Registry

#: Built-in effects: name -> "module:class", imported at the first lookup.
BUILTIN = {
    "stribeck": "groanmeter.effects.stribeck:Stribeck",
    "pad_viscous": "groanmeter.effects.pad_viscous:PadViscous",
    "caliper_mode": "groanmeter.effects.caliper_mode:CaliperMode",
    "hydraulic_lag": "groanmeter.effects.hydraulic_lag:HydraulicLag",
    "torque_ripple": "groanmeter.effects.torque_ripple:TorqueRipple",
    "backlash": "groanmeter.effects.backlash:Backlash",
}
ENTRY_POINT_GROUP = "groanmeter.effects"


def _accept(name: str, cls: object) -> str:
    """An effect is registered under its class's ``name`` (the entry point's name if empty)."""
    if not (inspect.isclass(cls) and issubclass(cls, Effect)):
        raise TypeError(f"{cls!r} is not an Effect subclass")
    return cls.name or name


EFFECTS: Registry[type[Effect]] = Registry(
    "effect",
    builtins=BUILTIN,
    entry_point_group=ENTRY_POINT_GROUP,
    accept=_accept,
    error=ModelError,
)


def _effect_classes(module) -> list[type[Effect]]:
    return [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj)
        and issubclass(obj, Effect)
        and obj is not Effect
        and obj.name
        and obj.__module__ == module.__name__
    ]


def available_effects() -> dict[str, type[Effect]]:
    """Every effect known now: name -> class (built-ins, entry points, user files)."""
    return EFFECTS.as_dict()


def get_effect(name: str) -> type[Effect]:
    """The effect class called ``name`` (case-insensitive); unknown names list the choices."""
    return EFFECTS.get(name)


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
    """Import a Python file and register every Effect subclass it defines.

    A file is imported once per process (a second load registers the same classes
    again), as a module in ``sys.modules``. Its classes record the file
    (``source_file``), so their instances pickle to any worker process: one forked
    after the load has the module, any other loads the file when unpickling
    (:func:`effect_from_file`).
    """
    path = Path(path)
    # one module per file, kept in sys.modules: a second load of the same file keeps the
    # classes that specs already hold, without reading the file (forked workers inherit it)
    module_name = _module_name(path)
    module = sys.modules.get(module_name)
    if module is None and not path.is_file():
        raise ModelError(f"{path}: no such effect file")
    if module is None:
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[module_name]
            raise ModelError(
                f"{path}: effect file failed to import ({type(exc).__name__}: {exc})"
            ) from None
    classes = _effect_classes(module)
    if not classes:
        raise ModelError(f"{path}: defines no Effect subclass with a name")
    for cls in classes:
        cls.source_file = str(path.resolve())
        cls.__reduce_ex__ = _pickle_by_file
        EFFECTS.register(cls.name, cls)
    return classes


def _module_name(path: Path) -> str:
    """The sys.modules name of an effect file (its stem and a hash of its absolute path)."""
    digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
    return f"groanmeter_user_effect_{path.stem}_{digest}"


def _pickle_by_file(effect: Effect, protocol: int):
    """``__reduce_ex__`` of the classes a user's file defines: (file, class, state), so a
    process that has not loaded the file (a spawned or Dask worker) loads it to unpickle."""
    cls = type(effect)
    source = cls.__dict__.get("source_file")
    if source is None:  # a subclass defined outside the file: pickled by reference
        return object.__reduce_ex__(effect, protocol)
    return (effect_from_file, (source, cls.__module__, cls.__qualname__, dict(effect.__dict__)))


def effect_from_file(path: str, module_name: str, qualname: str, state: dict) -> Effect:
    """The effect of class ``qualname`` in effect file ``path`` (module ``module_name``),
    with instance ``state``: how an effect from a user file unpickles
    (:func:`_pickle_by_file`). The file is loaded only where its module is not yet."""
    module = sys.modules.get(module_name)
    if module is None:
        load_effect_file(path)
        module = sys.modules[_module_name(Path(path))]  # this machine's name for the file
    cls = getattr(module, qualname, None)
    if not (inspect.isclass(cls) and issubclass(cls, Effect)):
        raise ModelError(f"{path}: no longer defines effect class {qualname}")
    effect = cls.__new__(cls)
    effect.__dict__.update(state)
    return effect
