"""MATLAB ``.mat`` recordings: v4-v7 through scipy.io, v7.3 (HDF5) through h5py.

Layout read (no extra needed):

- the sample rate is a scalar variable named ``fs``, ``Fs``, ``sample_rate``,
  ``sample_rate_hz``, ``fs_hz`` or ``samplerate`` (any case), or comes from a
  uniformly spaced time vector ``t``, ``time`` or ``time_s``;
- every other real numeric vector of the record length is a channel, named
  by its variable name, in file order (v7.3: name order, HDF5 keeps no
  variable order; shorter vectors are left out);
- optional struct ``units`` (``units.caliper = 'g'``) and ``quantities``
  give units and quantities per channel; a quantity not given is inferred
  from the unit.

v7.3 files are HDF5: their channels are read slice by slice; older files are
loaded whole by scipy.
"""

from __future__ import annotations

import logging
from pathlib import Path

import h5py
import numpy as np

from groanmeter.errors import RecordingError, short_message
from groanmeter.io.formats import quantity_from_unit, rate_from_times
from groanmeter.io.recording import QUANTITIES, Channel, Recording

log = logging.getLogger("groanmeter.io")

RATE_NAMES = ("fs", "sample_rate", "sample_rate_hz", "fs_hz", "samplerate")
TIME_NAMES = ("t", "time", "time_s")
META_NAMES = ("units", "quantities")


class MATRecording(Recording):
    """Channels of a MATLAB file (see the module docstring for the layout)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._file: h5py.File | None = None
        try:
            if h5py.is_hdf5(self.path):
                variables, meta = self._open_v73()
            else:
                variables, meta = self._open_v5()
            self._load(variables, meta)
        except RecordingError:
            self.close()
            raise
        except Exception as exc:  # noqa: BLE001 - scipy and h5py raise many types on bad files
            self.close()
            raise RecordingError(self.path, f"unreadable MAT file ({short_message(exc)})") from None

    # -- the two containers -------------------------------------------------------
    def _open_v5(self) -> tuple[dict, dict]:
        from scipy import io as sio

        content = sio.loadmat(self.path, simplify_cells=True)
        variables = {k: v for k, v in content.items() if not k.startswith("__")}
        meta = {k: variables.pop(k) for k in list(variables) if k.lower() in META_NAMES}
        return variables, {k.lower(): v for k, v in meta.items()}

    def _open_v73(self) -> tuple[dict, dict]:
        self._file = h5py.File(self.path, "r")
        variables, meta = {}, {}
        for name, item in self._file.items():
            if name.startswith("#"):
                continue
            if name.lower() in META_NAMES and isinstance(item, h5py.Group):
                meta[name.lower()] = {k: _h5_text(v) for k, v in item.items()}
            elif isinstance(item, h5py.Dataset):
                variables[name] = item
        return variables, meta

    # -- layout ---------------------------------------------------------------------
    def _load(self, variables: dict, meta: dict) -> None:
        lowered = {k.lower(): k for k in variables}
        rate = None
        time_name = next((lowered[n] for n in TIME_NAMES if n in lowered), None)
        for name in RATE_NAMES:
            if name in lowered:
                value = np.asarray(_values(variables.pop(lowered[name])), dtype=float).ravel()
                if value.size != 1 or not (np.isfinite(value[0]) and value[0] > 0):
                    raise RecordingError(
                        self.path, f"sample rate {lowered[name]!r} must be one number > 0 Hz"
                    )
                rate = float(value[0])
                break
        vectors = {}
        for name, value in variables.items():
            shape = _vector_length(value)
            if shape is not None:
                vectors[name] = shape
        if time_name is not None and time_name in vectors:
            times = np.asarray(_values(variables[time_name]), dtype=float).ravel()
            if rate is None:
                rate = rate_from_times(self.path, times, f"time vector {time_name!r}")
            length = vectors.pop(time_name)
        else:
            length = max(vectors.values(), default=0)
        if rate is None:
            raise RecordingError(
                self.path,
                f"no sample rate: add a scalar {RATE_NAMES[0]!r} (Hz) or a time vector 't' (s)",
            )
        names = [n for n, n_samples in vectors.items() if n_samples == length]
        left_out = [n for n in vectors if n not in names]
        if left_out:
            log.info("%s: left out vectors of other lengths: %s", self.path, ", ".join(left_out))
        if not names or length < 1:
            raise RecordingError(self.path, "no channel vectors (real numeric 1-D variables)")
        units = meta.get("units") or {}
        quantities = meta.get("quantities") or {}
        channels = []
        for name in names:
            unit = str(units.get(name, "")) if isinstance(units, dict) else ""
            quantity = str(quantities.get(name, "")) if isinstance(quantities, dict) else ""
            if quantity and quantity not in QUANTITIES:
                raise RecordingError(
                    self.path, f"channel {name!r} has unknown quantity {quantity!r}"
                )
            channels.append(Channel(name, quantity or quantity_from_unit(unit), unit))
        self._columns = [variables[n] for n in names]
        self.channels = tuple(channels)
        self.sample_rate_hz = rate
        self.n_samples = int(length)

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        return np.stack([_slice(c, start, stop) for c in self._columns], axis=1)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def _vector_length(value: object) -> int | None:
    """Samples of a real numeric vector (1-D, 1 x n or n x 1), else None."""
    if isinstance(value, h5py.Dataset):
        if value.attrs.get("MATLAB_class", b"double") in (b"char", "char", b"struct", b"cell"):
            return None
        shape, kind = value.shape, value.dtype.kind
    elif isinstance(value, np.ndarray):
        shape, kind = value.shape, value.dtype.kind
    else:
        return None
    if kind not in "iuf" or len(shape) not in (1, 2) or (len(shape) == 2 and min(shape) != 1):
        return None
    n = max(shape) if shape else 0
    return n if n > 1 else None


def _values(value: object) -> np.ndarray:
    return value[()] if isinstance(value, h5py.Dataset) else np.asarray(value)


def _slice(column: object, start: int, stop: int) -> np.ndarray:
    if isinstance(column, h5py.Dataset):
        if column.ndim == 2:
            part = column[0, start:stop] if column.shape[0] == 1 else column[start:stop, 0]
        else:
            part = column[start:stop]
        return np.asarray(part, dtype=float)
    return np.asarray(column, dtype=float).ravel()[start:stop]


def _h5_text(item: object) -> str:
    """A v7.3 char array (uint16 code points) as str."""
    if not isinstance(item, h5py.Dataset):
        return ""
    return "".join(chr(c) for c in np.asarray(item[()]).ravel())
