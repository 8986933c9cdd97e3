"""Universal File Format dataset 58 time histories through pyuff (``groanmeter[uff]``).

Each type-58 dataset with a real time response (function type 1) is one
channel; they must share one sample rate (1 / ``abscissa_inc``) and length.
The name is the first ID line (``id1``), or ``node<N>:<dir>`` when it is
empty or repeats; the unit is the ordinate axis label, the quantity inferred
from it (or from the ordinate data type code when the unit says nothing).
pyuff parses the whole file, so the samples are held in memory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.errors import RecordingError, short_message
from groanmeter.io.formats import (
    optional_import,
    quantity_from_unit,
    rate_from_step,
    rate_from_times,
    same_rate,
    unique_names,
)
from groanmeter.io.recording import Channel, Recording

#: UFF function type of a time response.
TIME_RESPONSE = 1

#: UFF ordinate specific data type code -> quantity (UFF58 record 8, field 1).
DATA_TYPE_QUANTITIES = {
    8: "displacement",
    9: "force",
    11: "velocity",
    12: "acceleration",
    13: "force",
    15: "pressure",
}


class UFFRecording(Recording):
    """The time-response channels of a UFF file, held in memory."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        pyuff = optional_import("pyuff", "uff", self.path)
        try:
            sets = pyuff.UFF(str(self.path)).read_sets()
        except Exception as exc:  # noqa: BLE001 - pyuff raises many types on bad files
            raise RecordingError(self.path, f"unreadable UFF file ({short_message(exc)})") from None
        sets = [sets] if isinstance(sets, dict) else list(sets)
        series = [s for s in sets if s.get("type") == 58 and s.get("func_type") == TIME_RESPONSE]
        if not series:
            raise RecordingError(self.path, "no dataset 58 time responses (function type 1)")
        rates, columns, labels, qualified, units, codes = [], [], [], [], [], []
        for s in series:
            data = np.asarray(s["data"])
            if np.iscomplexobj(data):
                raise RecordingError(
                    self.path, f"dataset {s.get('id1')!r} is complex, not a time history"
                )
            what = f"dataset {s.get('id1', '')!r}".strip()
            if int(s.get("abscissa_spacing", 1)) == 1:
                rates.append(rate_from_step(self.path, float(s["abscissa_inc"]), what))
            else:
                rates.append(rate_from_times(self.path, np.asarray(s["x"]), what))
            columns.append(data.astype(float))
            node = f"node{s.get('rsp_node', 0)}:{s.get('rsp_dir', 0)}"
            label = str(s.get("id1", "")).strip()
            labels.append(label if label and label.upper() != "NONE" else node)
            qualified.append(f"{labels[-1]}@{node}")
            units.append(str(s.get("ordinate_axis_units_lab", "")).strip())
            codes.append(int(s.get("ordinate_spec_data_type", 0) or 0))
        if not same_rate(rates):
            raise RecordingError(self.path, f"time responses have different sample rates {rates}")
        lengths = {c.size for c in columns}
        if len(lengths) != 1:
            raise RecordingError(
                self.path, f"time responses have different lengths {sorted(lengths)}"
            )
        channels = []
        for name, unit, code in zip(unique_names(labels, qualified), units, codes, strict=True):
            quantity = quantity_from_unit(unit)
            if quantity == "other":
                quantity = DATA_TYPE_QUANTITIES.get(code, "other")
            channels.append(Channel(name=name, quantity=quantity, unit=unit))
        self._data = np.stack(columns, axis=1)
        self.channels = tuple(channels)
        self.sample_rate_hz = float(rates[0])
        self.n_samples = lengths.pop()
        if self.n_samples == 0:
            raise RecordingError(self.path, "empty recording (no samples)")

    def _read_raw(self, start: int, stop: int) -> np.ndarray:
        return self._data[start:stop]
