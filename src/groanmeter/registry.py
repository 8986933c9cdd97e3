"""Named plug-ins of one kind (effects, recording readers, solvers), found once and cached.

A :class:`Registry` maps case-insensitive names to objects from three
sources, later ones winning on a name clash:

1. built-ins, given as objects or as ``"module:attribute"`` strings imported
   at the first lookup;
2. installed packages' entry points of one group (``importlib.metadata``),
   scanned and loaded once, at the first lookup; an entry point that fails to
   load or is rejected by the registry's ``accept`` check is skipped with one
   logged warning, so one broken plug-in never hides the others;
3. :meth:`Registry.register` at runtime (user files, tests).

Lookups never rescan; :meth:`Registry.refresh` forgets the discovered
built-ins and entry points (after installing a package into a running
interpreter). An unknown name raises the registry's error listing the
choices.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
from collections.abc import Callable, Mapping
from typing import Generic, TypeVar

from groanmeter.errors import GroanmeterError

T = TypeVar("T")

log = logging.getLogger(__name__)


class Registry(Generic[T]):
    """Case-insensitive names -> plug-ins: built-ins, entry points, runtime registrations.

    Parameters
    ----------
    kind : str
        What the registry holds, for messages ("effect", "solver", ...).
    builtins : mapping name -> object or "module:attribute"
        Shipped plug-ins; strings are imported at the first lookup.
    entry_point_group : str, optional
        ``importlib.metadata`` entry-point group of installed plug-ins.
    accept : callable(name, object) -> name, optional
        Checks a loaded plug-in and returns the name it is registered under
        (e.g. the class's own name); raises ``TypeError`` or ``ValueError``
        to reject it (an entry point is then skipped with a warning).
    error : callable(message) -> Exception
        The exception an unknown name raises (default GroanmeterError).
    """

    def __init__(
        self,
        kind: str,
        *,
        builtins: Mapping[str, T | str] | None = None,
        entry_point_group: str | None = None,
        accept: Callable[[str, object], str] | None = None,
        error: Callable[[str], Exception] = GroanmeterError,
    ):
        self.kind = kind
        self.entry_point_group = entry_point_group
        self._builtins = dict(builtins or {})
        self._accept = accept
        self._error = error
        self._discovered: dict[str, T] | None = None
        self._registered: dict[str, T] = {}
        #: How many times built-ins and entry points were scanned (once until refresh()).
        self.n_scans = 0

    def register(self, name: str, value: T) -> None:
        """Add (or replace) the plug-in ``name`` for this process."""
        self._registered[_key(name)] = value

    def get(self, name: str) -> T:
        """The plug-in called ``name`` (case-insensitive); unknown names list the choices."""
        found = self.find(name)
        if found is None:
            choices = ", ".join(self.names()) or "none"
            raise self._error(f"unknown {self.kind} {name!r}; choose from {choices}")
        return found

    def find(self, name: str) -> T | None:
        """The plug-in called ``name``, or None."""
        key = _key(name)
        if key in self._registered:
            return self._registered[key]
        return self._table().get(key)

    def names(self) -> list[str]:
        """Every known name, sorted."""
        return sorted({*self._table(), *self._registered})

    def as_dict(self) -> dict[str, T]:
        """A new dict of every plug-in by name."""
        return {**self._table(), **self._registered}

    def __contains__(self, name: str) -> bool:
        return self.find(name) is not None

    def refresh(self) -> None:
        """Scan built-ins and entry points again at the next lookup."""
        self._discovered = None

    def _table(self) -> dict[str, T]:
        if self._discovered is None:
            self._discovered = self._scan()
        return self._discovered

    def _scan(self) -> dict[str, T]:
        self.n_scans += 1
        found: dict[str, T] = {}
        for name, target in self._builtins.items():
            value = _resolve(target) if isinstance(target, str) else target
            found[_key(self._accept(name, value) if self._accept else name)] = value
        if self.entry_point_group:
            for ep in importlib.metadata.entry_points(group=self.entry_point_group):
                try:
                    value = ep.load()
                    name = self._accept(ep.name, value) if self._accept else ep.name
                except Exception as exc:  # noqa: BLE001 - a broken plug-in must not hide the others
                    log.warning(
                        "%s plug-in %r (%s) skipped: %s: %s",
                        self.kind,
                        ep.name,
                        ep.value,
                        type(exc).__name__,
                        " ".join(str(exc).split())[:200],
                    )
                    continue
                found[_key(name)] = value
        return found


def _key(name: str) -> str:
    return str(name).strip().lower()


def _resolve(target: str) -> object:
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)
