"""HDF5 recordings (docs/format.md): one 1-D dataset per channel.

A channel is a 1-D numeric dataset with a ``quantity`` attribute (and
``unit``, optionally ``scale``, ``description``) in the group that carries
the ``sample_rate`` attribute (the file root by default). The group attribute
``channels`` (list of names), when present, fixes their order; other
datasets and groups (simulation states, transition logs) are allowed and
ignored by the analysis commands.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import h5py
import numpy as np

from groanmeter.errors import RecordingError, short_message
from groanmeter.io.atomic import atomic_path
from groanmeter.io.recording import QUANTITIES, Channel, Recording


class HDF5Recording(Recording):
    """A recording stored as HDF5 datasets, read slice by slice."""

    def __init__(self, path: str | Path, group: str = "/"):
        self.path = Path(path)
        try:
            self._file = h5py.File(self.path, "r")
        except (OSError, ValueError, RuntimeError) as exc:
            raise RecordingError(
                self.path, f"unreadable HDF5 file ({short_message(exc)})"
            ) from None
        try:
            self._load(group)
        except RecordingError:
            self.close()
            raise
        except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
            self.close()
            raise RecordingError(
                self.path, f"invalid HDF5 recording ({short_message(exc)})"
            ) from None

    def _load(self, group_name: str) -> None:
        if group_name not in self._file:
            raise RecordingError(self.path, f"no group {group_name!r}")
        group = self._file[group_name]
        if "sample_rate" not in group.attrs:
            raise RecordingError(self.path, f"group {group_name!r} has no 'sample_rate' attribute")
        rate_attr = np.asarray(group.attrs["sample_rate"]).ravel()
        if rate_attr.size != 1 or rate_attr.dtype.kind not in "iuf":
            raise RecordingError(self.path, f"sample_rate {rate_attr.tolist()!r} is not a number")
        rate = float(rate_attr[0])
        if not np.isfinite(rate) or rate <= 0:
            raise RecordingError(self.path, f"sample_rate {rate!r} Hz must be > 0")
        self.sample_rate_hz = rate
        if "channels" in group.attrs:
            names = [_text(n) for n in np.atleast_1d(group.attrs["channels"])]
        else:
            names = sorted(
                k for k, v in group.items() if isinstance(v, h5py.Dataset) and "quantity" in v.attrs
            )
        if not names:
            raise RecordingError(self.path, "no channel datasets (1-D with a 'quantity' attribute)")
        if len({n.lower() for n in names}) != len(names):
            raise RecordingError(self.path, f"duplicate channel names {names}")
        channels, datasets = [], []
        for name in names:
            if name not in group or not isinstance(group[name], h5py.Dataset):
                raise RecordingError(self.path, f"channel {name!r} listed but has no dataset")
            ds = group[name]
            if ds.ndim != 1 or ds.dtype.kind not in "iuf":
                raise RecordingError(self.path, f"channel {name!r} is not a 1-D numeric dataset")
            quantity = _text(ds.attrs.get("quantity", "other"))
            if quantity not in QUANTITIES:
                raise RecordingError(
                    self.path, f"channel {name!r} has unknown quantity {quantity!r}"
                )
            scale = float(ds.attrs.get("scale", 1.0))
            if not np.isfinite(scale) or scale == 0:
                raise RecordingError(
                    self.path, f"channel {name!r} scale {scale!r} must be finite and non-zero"
                )
            channels.append(
                Channel(
                    name=name,
                    quantity=quantity,
                    unit=_text(ds.attrs.get("unit", "")),
                    scale=scale,
                    description=_text(ds.attrs.get("description", "")),
                )
            )
            datasets.append(ds)
        lengths = {ds.shape[0] for ds in datasets}
        if len(lengths) != 1:
            raise RecordingError(self.path, f"channels have different lengths {sorted(lengths)}")
        self.n_samples = lengths.pop()
        if self.n_samples == 0:
            raise RecordingError(self.path, "empty recording (no samples)")
        self.channels = tuple(channels)
        self._datasets = datasets

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        try:
            return np.stack([ds[start:stop].astype(float) for ds in self._datasets], axis=1)
        except (OSError, ValueError, RuntimeError) as exc:
            raise RecordingError(self.path, f"read failed ({short_message(exc)})") from None

    def close(self) -> None:
        if getattr(self, "_file", None) is not None:
            self._file.close()
            self._file = None


def write_hdf5_recording(
    path: str | Path,
    data: np.ndarray,
    sample_rate_hz: float,
    channels: list[Channel],
    attrs: Mapping[str, object] | None = None,
    extra: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Write a recording (data: n x n_channels, physical units) atomically.

    ``attrs`` become root attributes (scalars, strings, arrays); ``extra``
    maps dataset paths (e.g. ``states/theta_d``) to arrays stored beside the
    channels.
    """
    data = np.asarray(data, dtype=float)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as fh:
            fh.attrs["sample_rate"] = float(sample_rate_hz)
            fh.attrs["channels"] = [c.name for c in channels]
            for i, c in enumerate(channels):
                ds = fh.create_dataset(c.name, data=data[:, i] / c.scale)
                ds.attrs["quantity"] = c.quantity
                ds.attrs["unit"] = c.unit
                ds.attrs["scale"] = c.scale
                ds.attrs["description"] = c.description
            for key, value in (attrs or {}).items():
                fh.attrs[key] = value
            for key, value in (extra or {}).items():
                fh.create_dataset(key, data=value)


def _text(value: object) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _text(value.item())
    return str(value)
