"""compare: the model against a measurement.

The entry point is :func:`run` (:mod:`groanmeter.compare.comparison`), imported on
first use so that importing a submodule does not load the whole room.
"""

_ENTRY_POINTS = ("run", "run_recordings", "Comparison", "EventComparison")

__all__ = list(_ENTRY_POINTS)


def __getattr__(name: str):
    if name in _ENTRY_POINTS:
        from groanmeter.compare import comparison

        return getattr(comparison, name)
    raise AttributeError(f"module 'groanmeter.compare' has no attribute {name!r}")
