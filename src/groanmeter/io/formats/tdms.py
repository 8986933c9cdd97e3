"""NI TDMS recordings through npTDMS (``groanmeter[tdms]``), read lazily.

Every channel with a waveform increment (``wf_increment``, s) is a
candidate; the recording holds those at the highest sample rate (others are
listed in a log message and left out). Names are the channel names, or
``group/channel`` when a name repeats across groups. Units come from the
``unit_string`` property, the quantity is inferred from the unit. The file
is opened in streaming mode: a slice reads only the data it needs.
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
    same_rate,
    unique_names,
)
from groanmeter.io.recording import Channel, Recording

log = logging.getLogger("groanmeter.io")


class TDMSRecording(Recording):
    """The fastest waveform channels of a TDMS file."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        nptdms = optional_import("nptdms", "tdms", self.path)
        try:
            self._file = nptdms.TdmsFile.open(self.path)
        except Exception as exc:  # noqa: BLE001 - npTDMS raises many types on bad files
            raise RecordingError(
                self.path, f"unreadable TDMS file ({short_message(exc)})"
            ) from None
        load_or_close(self, self._load, "TDMS")

    def _load(self) -> None:
        candidates = []
        for group in self._file.groups():
            for ch in group.channels():
                step = ch.properties.get("wf_increment")
                if step is None or len(ch) == 0 or np.dtype(ch.dtype).kind not in "iuf":
                    continue
                rate = rate_from_step(self.path, float(step), f"channel {group.name}/{ch.name}")
                candidates.append((rate, group.name, ch))
        if not candidates:
            raise RecordingError(self.path, "no numeric waveform channels (with wf_increment)")
        fastest = max(c[0] for c in candidates)
        chosen = [c for c in candidates if same_rate([c[0], fastest])]
        skipped = [f"{g}/{ch.name}" for rate, g, ch in candidates if not same_rate([rate, fastest])]
        if skipped:
            log.info("%s: left out channels at lower rates: %s", self.path, ", ".join(skipped))
        lengths = {len(ch) for _, _, ch in chosen}
        if len(lengths) != 1:
            raise RecordingError(
                self.path, f"channels at {fastest:g} Hz have different lengths {sorted(lengths)}"
            )
        names = unique_names(
            [ch.name for _, _, ch in chosen], [f"{g}/{ch.name}" for _, g, ch in chosen]
        )
        channels = []
        for name, (_, _, ch) in zip(names, chosen, strict=True):
            unit = str(ch.properties.get("unit_string", ""))
            channels.append(
                Channel(
                    name=name,
                    quantity=quantity_from_unit(unit),
                    unit=unit,
                    description=str(ch.properties.get("description", "")),
                )
            )
        self._channels = [ch for _, _, ch in chosen]
        self.channels = tuple(channels)
        self.sample_rate_hz = float(fastest)
        self.n_samples = lengths.pop()

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        return np.stack([np.asarray(ch[start:stop], dtype=float) for ch in self._channels], axis=1)

    def close(self) -> None:
        if getattr(self, "_file", None) is not None:
            self._file.close()
            self._file = None
