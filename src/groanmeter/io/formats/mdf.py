"""ASAM MDF 3/4 recordings (``.mf4``, ``.mdf``, ``.dat``) through asammdf (``groanmeter[mdf]``).

A measurement file holds channel groups, each with its own time base. The
recording is made of the numeric channels of the groups sampled at the
highest uniform rate (the vibration and acoustic channels; slower CAN or
temperature groups are listed in a log message and left out). The sample
rate comes from the group's master (time) channel; each channel's unit from
the file, its quantity inferred from the unit. Slices are read on demand
(asammdf ``record_offset`` / ``record_count``), not the whole file.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from groanmeter.errors import RecordingError, short_message
from groanmeter.io.formats import (
    load_or_close,
    optional_import,
    quantity_from_unit,
    rate_from_step,
    rate_from_times,
    same_rate,
    unique_names,
)
from groanmeter.io.recording import Channel, Recording

log = logging.getLogger("groanmeter.io")

#: Leading time stamps checked for a uniform sample interval when a group is opened.
UNIFORM_CHECK_SAMPLES = 1024


class MDFRecording(Recording):
    """An MDF file's fastest uniformly sampled channel groups, read slice by slice."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        asammdf = optional_import("asammdf", "mdf", self.path)
        try:
            self._mdf = asammdf.MDF(self.path)
        except Exception as exc:  # noqa: BLE001 - asammdf raises many types on bad files
            raise RecordingError(self.path, f"unreadable MDF file ({short_message(exc)})") from None
        load_or_close(self, self._load, "MDF")

    def _load(self) -> None:
        groups = []
        for gi, group in enumerate(self._mdf.groups):
            n = int(group.channel_group.cycles_nr)
            master = self._mdf.masters_db.get(gi)
            if n < 2 or master is None:
                continue
            what = f"channel group {gi}"
            head = self._mdf.get_master(
                gi, record_offset=0, record_count=min(n, UNIFORM_CHECK_SAMPLES)
            )
            rate_from_times(self.path, head, what)
            last = self._mdf.get_master(gi, record_offset=n - 1, record_count=1)
            rate = rate_from_step(self.path, float(last[0] - head[0]) / (n - 1), what)
            members = []
            for ci, ch in enumerate(group.channels):
                if ci == master:
                    continue
                probe = self._mdf.get(ch.name, gi, ci, record_count=1, samples_only=True)[0]
                if probe.ndim == 1 and probe.dtype.kind in "iuf":
                    members.append((ch.name, gi, ci))
            if members:
                groups.append((rate, n, members))
        if not groups:
            raise RecordingError(self.path, "no numeric channels with a time base")
        fastest = max(rate for rate, _, _ in groups)
        chosen = [g for g in groups if same_rate([g[0], fastest])]
        lengths = {n for _, n, _ in chosen}
        if len(lengths) != 1:
            raise RecordingError(
                self.path, f"channel groups at {fastest:g} Hz have different lengths {lengths}"
            )
        skipped = [
            name
            for rate, _, members in groups
            if not same_rate([rate, fastest])
            for name, _, _ in members
        ]
        if skipped:
            log.info("%s: left out channels at lower rates: %s", self.path, ", ".join(skipped))
        self._members = [m for _, _, members in chosen for m in members]
        names = unique_names(
            [m[0] for m in self._members], [f"{m[0]}[{m[1]}]" for m in self._members]
        )
        channels = []
        for name, (raw_name, gi, ci) in zip(names, self._members, strict=True):
            unit = str(self._mdf.get(raw_name, gi, ci, record_count=1).unit or "")
            channels.append(Channel(name=name, quantity=quantity_from_unit(unit), unit=unit))
        self.channels = tuple(channels)
        self.sample_rate_hz = float(fastest)
        self.n_samples = lengths.pop()

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        columns = []
        for name, gi, ci in self._members:
            samples = self._mdf.get(
                name, gi, ci, record_offset=start, record_count=stop - start, samples_only=True
            )[0]
            columns.append(np.asarray(samples, dtype=float))
        return np.stack(columns, axis=1)

    def close(self) -> None:
        if getattr(self, "_mdf", None) is not None:
            self._mdf.close()
            self._mdf = None
