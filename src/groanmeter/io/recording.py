"""The one recording abstraction every command reads (docs/format.md).

A :class:`Recording` is a multi-channel time series at one sample rate, read
lazily: ``read`` returns one slice of one channel in physical units
(stored sample * ``scale``), ``blocks`` walks the record block by block so a
1 h file is never loaded whole. Readers (WAV/FLAC, HDF5, extras) subclass it
and implement ``_read_raw``; every sample that leaves a reader has been
checked for NaN/inf and, for integer PCM, for clipping.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groanmeter.errors import ParameterError, RecordingError

QUANTITIES = (
    "acceleration",
    "sound_pressure",
    "force",
    "pressure",
    "velocity",
    "displacement",
    "other",
)

#: Samples per block when a command walks a long record (about 1.4 s at 48 kHz).
DEFAULT_BLOCK_SAMPLES = 65536

#: Consecutive full-scale samples that mark an integer PCM channel as clipped.
CLIP_RUN_SAMPLES = 3


@dataclass(frozen=True)
class Channel:
    """What one channel holds.

    Attributes
    ----------
    name : str
        Channel name, matched case-insensitively (``caliper``, ``strut``...).
    quantity : str
        One of :data:`QUANTITIES`.
    unit : str
        Physical unit of ``stored sample * scale`` (``g``, ``Pa``, ``N``...).
    scale : float
        Physical value per stored sample unit.
    description : str
        Free text (sensor, location).
    """

    name: str
    quantity: str = "other"
    unit: str = ""
    scale: float = 1.0
    description: str = ""

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "quantity": self.quantity,
            "unit": self.unit,
            "scale": self.scale,
            "description": self.description,
        }


class Recording:
    """A multi-channel recording at one sample rate, read lazily.

    Subclasses set ``path``, ``sample_rate_hz``, ``channels``, ``n_samples``
    and implement ``_read_raw(start, stop) -> (n, n_channels) float64`` in
    stored units.
    """

    path: Path | None = None
    sample_rate_hz: float
    channels: tuple[Channel, ...]
    n_samples: int
    #: Full-scale magnitude of stored samples (integer PCM) or None (float data).
    full_scale: float | None = None

    # -- description ---------------------------------------------------------
    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sample_rate_hz

    @property
    def channel_names(self) -> list[str]:
        return [c.name for c in self.channels]

    @property
    def label(self) -> str:
        return str(self.path) if self.path is not None else "<memory>"

    def channel_index(self, key: str | int) -> int:
        """Index of a channel given by name (case-insensitive) or index.

        Raises
        ------
        RecordingError
            The channel is not in the recording; the message lists the choices.
        """
        if isinstance(key, int | np.integer) or (isinstance(key, str) and key.isdigit()):
            index = int(key)
            if 0 <= index < len(self.channels):
                return index
        else:
            lowered = [c.name.lower() for c in self.channels]
            if key.lower() in lowered:
                return lowered.index(key.lower())
        raise RecordingError(
            self.path,
            f"unknown channel {key!r}; channels are {', '.join(self.channel_names)}",
        )

    def channel(self, key: str | int) -> Channel:
        return self.channels[self.channel_index(key)]

    def seconds_to_index(self, time_s: float) -> int:
        """Nearest sample index of a time in s, clipped to the record."""
        return int(min(max(round(time_s * self.sample_rate_hz), 0), self.n_samples))

    # -- reading -------------------------------------------------------------
    def read(self, channel: str | int, start: int = 0, stop: int | None = None) -> np.ndarray:
        """One channel's samples ``[start, stop)`` in physical units (float64)."""
        return self.read_channels([channel], start, stop)[:, 0]

    def read_channels(
        self,
        channels: Sequence[str | int] | None = None,
        start: int = 0,
        stop: int | None = None,
    ) -> np.ndarray:
        """Samples ``[start, stop)`` of several channels, shape (n, len(channels))."""
        indices = self._indices(channels)
        stop = self.n_samples if stop is None else min(int(stop), self.n_samples)
        start = max(int(start), 0)
        if stop <= start:
            return np.zeros((0, len(indices)))
        raw = self._read_raw(start, stop)
        if raw.shape[0] != stop - start:
            raise RecordingError(
                self.path,
                f"truncated: expected {stop - start} samples from {start}, got {raw.shape[0]}",
            )
        raw = raw[:, indices]
        with np.errstate(over="ignore"):  # an overflow becomes inf, reported by _check
            physical = raw * np.array([self.channels[i].scale for i in indices])
        self._check(raw, physical, indices, start)
        return physical

    def blocks(
        self,
        channels: Sequence[str | int] | None = None,
        block_samples: int = DEFAULT_BLOCK_SAMPLES,
        start: int = 0,
        stop: int | None = None,
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(first_sample_index, block)`` pairs covering ``[start, stop)``."""
        if block_samples < 1:
            raise ParameterError(f"block of {block_samples} samples: must be >= 1")
        stop = self.n_samples if stop is None else min(int(stop), self.n_samples)
        for first in range(max(int(start), 0), stop, block_samples):
            yield first, self.read_channels(channels, first, min(first + block_samples, stop))

    def check_samples(
        self,
        channels: Sequence[str | int] | None = None,
        block_samples: int = 4 * DEFAULT_BLOCK_SAMPLES,
    ) -> None:
        """Read ``channels`` (default all) once, so a NaN/inf sample (or a clipped run)
        anywhere in the record is a RecordingError even for a command that analyses one
        channel or one window. A command that reads some channels whole anyway passes
        the others only."""
        indices = self._indices(channels)
        checked = getattr(self, "_checked_channels", set())
        todo = [i for i in indices if i not in checked]
        if todo:
            for _ in self.blocks(todo, block_samples):
                pass
        self._checked_channels = checked | set(todo)

    def _indices(self, channels: Sequence[str | int] | None) -> list[int]:
        if channels is None:
            return list(range(len(self.channels)))
        return [self.channel_index(c) for c in channels]

    def _check(self, raw: np.ndarray, physical: np.ndarray, indices: list[int], start: int) -> None:
        """NaN/inf in physical units (a huge ``scale`` can overflow), clipping in stored units.

        Fast path: one sum tells that every sample is finite; only a non-finite
        sum (NaN/inf somewhere, or a harmless overflow of the sum) looks closer.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            sum_finite = np.isfinite(physical.sum())
        if not sum_finite:
            bad = np.argwhere(~np.isfinite(physical))
            if bad.size:
                row, col = bad[0]
                raise RecordingError(
                    self.path,
                    f"channel {self.channels[indices[col]].name!r} has NaN/inf samples "
                    f"(first at {(start + row) / self.sample_rate_hz:.6f} s)",
                )
        if self.full_scale is None or raw.shape[0] < CLIP_RUN_SAMPLES:
            return
        if raw.max() < self.full_scale and raw.min() > -self.full_scale:
            return
        at_limit = np.abs(raw) >= self.full_scale
        run = at_limit[: raw.shape[0] - CLIP_RUN_SAMPLES + 1].copy()
        for shift in range(1, CLIP_RUN_SAMPLES):
            run &= at_limit[shift : raw.shape[0] - CLIP_RUN_SAMPLES + 1 + shift]
        if run.any():
            row, col = np.argwhere(run)[0]
            raise RecordingError(
                self.path,
                f"channel {self.channels[indices[col]].name!r} is clipped "
                f"({CLIP_RUN_SAMPLES}+ full-scale samples at "
                f"{(start + row) / self.sample_rate_hz:.6f} s)",
            )

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        raise NotImplementedError

    # -- lifetime ------------------------------------------------------------
    def close(self) -> None:
        """Release the file handle (no-op for in-memory recordings)."""

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.label!r}, {self.sample_rate_hz:g} Hz, "
            f"{self.n_samples} samples, channels={self.channel_names})"
        )


class ArrayRecording(Recording):
    """A recording held in memory: simulations, synthetic signals, tests.

    Parameters
    ----------
    data : array (n_samples, n_channels) or (n_samples,)
        Samples in physical units (``scale`` of every channel is 1).
    sample_rate_hz : float
    channels : sequence of Channel or str
        One per column; a str is a name with quantity ``other``.
    path : optional, used in messages only.
    """

    def __init__(
        self,
        data: np.ndarray,
        sample_rate_hz: float,
        channels: Sequence[Channel | str],
        path: str | Path | None = None,
    ):
        data = np.asarray(data, dtype=float)
        if data.ndim == 1:
            data = data[:, None]
        if data.ndim != 2 or data.shape[1] != len(channels):
            raise RecordingError(
                path, f"data shape {data.shape} does not match {len(channels)} channels"
            )
        if not sample_rate_hz > 0:
            raise RecordingError(path, f"sample rate {sample_rate_hz!r} Hz must be > 0")
        self._data = data
        self.sample_rate_hz = float(sample_rate_hz)
        self.channels = tuple(
            c if isinstance(c, Channel) else Channel(name=str(c)) for c in channels
        )
        self.n_samples = data.shape[0]
        self.path = None if path is None else Path(path)

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        return self._data[start:stop]
