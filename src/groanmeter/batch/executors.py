"""Where a batch runs: the executors of :mod:`groanmeter.executors`, shared with sweep and diagnose.

A batch consumes :meth:`~groanmeter.executors.Executor.map_unordered`: the
parent process takes each recording's outcome as it completes and is the
store's only writer. ``--jobs N`` / ``--scheduler ADDRESS`` choose the
executor (:func:`~groanmeter.executors.make_executor`).
"""

from groanmeter.executors import (
    DaskExecutor,
    Executor,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
)

__all__ = ["DaskExecutor", "Executor", "ProcessExecutor", "SerialExecutor", "make_executor"]
