"""Sections that Ctrl-C and SIGTERM must not cut: the signal waits for the section's end.

The CLI turns SIGTERM, like Ctrl-C, into an exception that unwinds the command
(:mod:`groanmeter.cli.main`). Two places cannot take one at any moment:

- creating a temporary output and recording it for cleanup
  (:mod:`groanmeter.io.atomic`, :mod:`groanmeter.io.outputs`): between the two
  the file would be left behind;
- numba compiling or loading machine code (:func:`groanmeter.sim.fast.load_kernels`,
  :func:`groanmeter.sim.user_kernels.compiled_march`): raised inside one of
  llvmlite's ctypes callbacks, the exception is lost there and the process
  then crashes (SIGSEGV) instead of exiting 143. The wait is the load's
  (about 1 s from the cache, 10 s when compiling after an install).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals that end a command (Ctrl-C, and SIGTERM through the CLI's handler).
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def stop_signals_held() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM over a section a signal must not cut.

    Inside the block the two signals are only noted; when it ends, the usual
    handlers are back and each noted signal is raised again. Python handles
    signals only in the main thread, so elsewhere (and where a handler was
    not set from Python) the block runs as is.
    """
    previous = {sig: signal.getsignal(sig) for sig in _STOP_SIGNALS}
    if threading.current_thread() is not threading.main_thread() or None in previous.values():
        yield
        return
    noted: list[int] = []
    for sig in _STOP_SIGNALS:
        signal.signal(sig, lambda signum, frame: noted.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in noted:
            signal.raise_signal(sig)
