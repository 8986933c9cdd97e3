"""model: the 4-DOF stick-slip model and the spec of one simulation.

:class:`ModelSpec` and :class:`ForcingSpec` (:mod:`groanmeter.model.spec`) are imported
on first use.
"""

_SPEC = ("ModelSpec", "ForcingSpec")

__all__ = list(_SPEC)


def __getattr__(name: str):
    if name in _SPEC:
        from groanmeter.model import spec

        return getattr(spec, name)
    raise AttributeError(f"module 'groanmeter.model' has no attribute {name!r}")
