"""What one recording's analysis takes and gives: settings in, a store-ready result out.

Shared by the job description (``job.py``) and the default analysis
(``analysis.py``), so neither imports the other's module for them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from groanmeter.errors import GroanmeterError
from groanmeter.io.recording import Recording

#: Highest band centre of the band-limited mean squares kept per event, Hz
#: (the paper's Figs. 13-14 show the stick-slip orders up to about 500 Hz).
DEFAULT_SPECTRUM_MAX_HZ = 1000.0


@dataclass(frozen=True)
class AnalysisSettings:
    """Everything that changes a recording's results (and so the resume key).

    Attributes
    ----------
    band_hz : (lo, hi) or None
        Band-pass in Hz applied before the Q1-Q4 metrics (paper: 50-250 Hz
        for sound pressure); None for the raw signal.
    detect_band_hz : (lo, hi) or None
        Band-pass in Hz applied before event detection; None for the raw signal.
    channels : tuple of str or None
        Channels to analyse (names, case-insensitive); None for all.
    cutoff_fraction : float
        Significant-spike cutoff as a fraction of the channel's steady groan
        peak-to-peak range (paper: 12.5 %).
    spectrum_max_hz : float
        Highest band centre of the band-limited mean squares stored per event, Hz.
    """

    band_hz: tuple[float, float] | None = None
    detect_band_hz: tuple[float, float] | None = None
    channels: tuple[str, ...] | None = None
    cutoff_fraction: float = 0.125
    spectrum_max_hz: float = DEFAULT_SPECTRUM_MAX_HZ

    def __post_init__(self) -> None:
        for name in ("band_hz", "detect_band_hz"):
            band = getattr(self, name)
            if band is None:
                continue
            try:
                lo, hi = (float(v) for v in band)
            except (TypeError, ValueError):
                raise GroanmeterError(f"{name}={band!r} is not a pair (lo, hi) in Hz") from None
            if not 0 <= lo < hi:
                raise GroanmeterError(f"{name}={band!r} needs 0 <= lo < hi")
            object.__setattr__(self, name, (lo, hi))
        if self.channels is not None:
            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))
        if not 0 < self.cutoff_fraction < 1:
            raise GroanmeterError(f"cutoff_fraction={self.cutoff_fraction!r} must be in (0, 1)")
        if not self.spectrum_max_hz > 0:
            raise GroanmeterError(f"spectrum_max_hz={self.spectrum_max_hz!r} must be > 0")

    def to_dict(self) -> dict:
        out = asdict(self)
        for name in ("band_hz", "detect_band_hz"):
            out[name] = None if getattr(self, name) is None else list(getattr(self, name))
        out["channels"] = None if self.channels is None else list(self.channels)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> AnalysisSettings:
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise GroanmeterError(
                f"unknown analysis setting(s) {', '.join(unknown)}; "
                f"known: {', '.join(cls.__dataclass_fields__)}"
            )
        for name in ("band_hz", "detect_band_hz"):
            if known.get(name) is not None:
                known[name] = tuple(known[name])
        if known.get("channels") is not None:
            known["channels"] = tuple(known["channels"])
        return cls(**known)


@dataclass
class RecordingResult:
    """What the analysis of one recording produced, in store-ready form.

    Attributes
    ----------
    tables : dict of str -> list of dict
        Row tables (``events``, ``metrics``, ``spectrum``); every value a
        str, bool, int, float or None.
    arrays : dict of str -> ndarray
        Numeric arrays (ragged impulse times, band-limited mean squares).
    attrs : dict of str -> scalar or str
        Facts about the recording (sample rate, duration, channels).
    """

    tables: dict[str, list[dict]] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, object] = field(default_factory=dict)


#: The per-recording analysis: (opened recording, settings) -> result.
AnalyzeFunction = Callable[[Recording, AnalysisSettings], RecordingResult]
