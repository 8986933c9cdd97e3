"""Readers for test-bench formats (optional extras) and MATLAB files.

``mdf.py`` (ASAM MDF4, ``groanmeter[mdf]``), ``tdms.py`` (NI TDMS,
``groanmeter[tdms]``), ``uff.py`` (UFF dataset 58, ``groanmeter[uff]``) and
``mat.py`` (MATLAB v4-v7 via scipy, v7.3 via h5py; no extra). Each returns a
:class:`~groanmeter.io.recording.Recording`; the optional package is imported
only when a file is opened, and a missing one gives a one-line error naming
the extra to install. They are registered by suffix in ``io/readers.py``.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

from groanmeter.errors import RecordingError, short_message
from groanmeter.io.units import quantity_from_unit  # noqa: F401 - kept importable here

#: Relative difference of two sample rates still taken as one rate.
RATE_TOLERANCE = 1e-6

#: Largest deviation of a sample interval from the median one, as a fraction
#: of it, for time stamps to count as uniformly spaced (float32 stamps jitter).
UNIFORM_TOLERANCE = 1e-3


def optional_import(module: str, extra: str, path: Path) -> ModuleType:
    """Import an optional dependency or raise RecordingError naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise RecordingError(
            path, f"reading {path.suffix} files needs {module}: install groanmeter[{extra}]"
        ) from None


def rate_from_step(path: Path, step_s: float, what: str) -> float:
    """Sample rate in Hz from a sample interval in s, checked > 0 and finite."""
    if not (np.isfinite(step_s) and step_s > 0):
        raise RecordingError(path, f"{what}: sample interval {step_s!r} s must be > 0")
    return 1.0 / float(step_s)


def rate_from_times(path: Path, times_s: np.ndarray, what: str) -> float:
    """Sample rate in Hz of uniformly spaced time stamps; an error if they are not uniform."""
    times_s = np.asarray(times_s, dtype=float)
    if times_s.size < 2:
        raise RecordingError(path, f"{what}: fewer than 2 samples, no sample rate")
    steps = np.diff(times_s)
    step = float(np.median(steps))
    if not step > 0 or np.max(np.abs(steps - step)) > UNIFORM_TOLERANCE * step:
        raise RecordingError(path, f"{what}: time stamps are not uniformly spaced")
    return rate_from_step(path, (times_s[-1] - times_s[0]) / (times_s.size - 1), what)


def unique_names(names: Sequence[str], qualified: Sequence[str]) -> list[str]:
    """Plain names when they are unique, else the qualified (group/channel) names."""
    return list(names) if len(set(n.lower() for n in names)) == len(names) else list(qualified)


def same_rate(rates: Sequence[float]) -> bool:
    return max(rates) - min(rates) <= RATE_TOLERANCE * max(rates)


def load_or_close(recording, load, kind: str) -> None:
    """Run ``load()``; on any failure close ``recording`` and raise a RecordingError.

    Test-bench libraries raise many exception types on malformed files; all of
    them become one line naming the file (``invalid <kind> file (...)``).
    """
    try:
        load()
    except RecordingError:
        recording.close()
        raise
    except Exception as exc:  # noqa: BLE001 - the libraries raise many types on bad files
        recording.close()
        raise RecordingError(
            recording.path, f"invalid {kind} file ({short_message(exc)})"
        ) from None
