"""Model vs measurement: features, comparison, calibration, diagnosis and their reports.

``groanmeter.compare.run(recording, spec)`` compares a model (a
:class:`~groanmeter.model.spec.ModelSpec`) with a recording and returns a
:class:`~groanmeter.compare.comparison.Comparison`; ``fit`` and ``diagnose``
optimize over the same comparison (docs/guide/compare-fit.md).
"""

from groanmeter.compare.comparison import Comparison, EventComparison
from groanmeter.compare.entry import run, run_recordings

__all__ = ["Comparison", "EventComparison", "run", "run_recordings"]
