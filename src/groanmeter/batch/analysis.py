"""The default per-recording analysis of a batch: detect, metrics, spectrum.

:func:`analyze_recording` runs on a worker and turns the analysis library's
results into store-ready tables (``settings.RecordingResult``):

- ``events``: one row per detected event, whichever channels saw it, with its one id
  (:func:`groanmeter.analysis.events.detect_events`; ``channel`` names the channels);
  impulse times as the ragged arrays ``events_impulse_times_s`` (flat) and
  ``events_impulse_offsets`` (row i spans offsets[i]:offsets[i + 1]);
- ``metrics``: Q1, Q2, Q3, Q4, sqrt_Q4 (and levels) per event and channel
  (:func:`groanmeter.analysis.metrics.event_metrics`, its ``event`` column
  renamed ``event_id``), plus one whole-record row per channel with
  ``event_id`` = None (:func:`groanmeter.analysis.metrics.record_metrics`);
- ``spectrum``: per event and channel, the narrowband spectrum over the event
  window, at least 1 s long (:func:`spectrum_window`; paper section 3: T = 1 s,
  Hann, df <= 0.183 Hz), its stick-slip
  ``fundamental_hz`` (:func:`groanmeter.analysis.spectra.stick_slip_orders`:
  the narrowband series, or the event's impulse rate when they disagree), the
  amplitude of orders 1..N and the 50-250 Hz area;
  the band-limited mean squares (bands of ~10 Hz up to
  ``settings.spectrum_max_hz``) as ragged arrays ``spectrum_band_ms`` and
  ``spectrum_band_offsets``; band i of a row is centred at (i + 1/2) *
  ``band_width_hz``.
"""

from __future__ import annotations

import json

import numpy as np

from groanmeter.analysis.events import EVENT_FIELDS, detect_events
from groanmeter.analysis.metrics import event_metrics, record_metrics
from groanmeter.analysis.spectra import (
    DEFAULT_RECORD_S,
    area_50_250,
    band_mean_square,
    read_spectrum,
    stick_slip_orders,
)
from groanmeter.batch.settings import AnalysisSettings, RecordingResult
from groanmeter.io.recording import Recording

#: Orders of the stick-slip fundamental reported per spectrum row (paper: to the 11th).
N_ORDERS = 11

#: Event columns copied from the detection (impulse times go to ragged arrays).
EVENT_COLUMNS = EVENT_FIELDS


def _scalar(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return json.dumps(value)


def _ragged(chunks: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    offsets = np.zeros(len(chunks) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(c) for c in chunks])
    flat = np.concatenate(chunks) if chunks else np.zeros(0)
    return np.asarray(flat, dtype=float), offsets


def spectrum_window(recording: Recording, start_s: float, end_s: float) -> tuple[float, float]:
    """The event window, at least the paper's T = 1 s long, inside the record, s.

    A creak lasts milliseconds; its spectrum is taken over 1 s from its start
    (its decay and what follows), moved back when the record ends first.
    """
    end_s = min(max(end_s, start_s + DEFAULT_RECORD_S), recording.duration_s)
    start_s = max(0.0, min(start_s, end_s - DEFAULT_RECORD_S))
    return start_s, end_s


def analyze_recording(recording: Recording, settings: AnalysisSettings) -> RecordingResult:
    """Detect events, rate them (Q1-Q4) and find their stick-slip orders.

    Parameters
    ----------
    recording : Recording
    settings : AnalysisSettings

    Returns
    -------
    RecordingResult
        Tables ``events``, ``metrics``, ``spectrum`` and their ragged arrays
        (see the module docstring).
    """
    channels = list(settings.channels) if settings.channels else None
    detection = detect_events(
        recording,
        channels,
        cutoff_fraction=settings.cutoff_fraction,
        band_hz=settings.detect_band_hz,
    )
    names = [c.name for c in detection.channels]
    recording.check_samples([c for c in recording.channel_names if c not in names])  # NaN/inf
    events = [{k: _scalar(e.to_dict()[k]) for k in EVENT_COLUMNS} for e in detection.events]
    times, time_offsets = _ragged([np.asarray(e.impulse_times_s) for e in detection.events])

    metrics = []
    for row in event_metrics(recording, detection, band_hz=settings.band_hz, channels=names):
        row = {"event_id": row.pop("event"), **row}
        metrics.append({k: _scalar(v) for k, v in row.items()})
    for row in record_metrics(recording, band_hz=settings.band_hz, channels=names):
        row.pop("event")
        row = {"event_id": None, **row}
        metrics.append({k: _scalar(v) for k, v in row.items()})

    spectrum_rows, bands = [], []
    for event in detection.events:
        start_s, end_s = spectrum_window(recording, event.start_s, event.end_s)
        for name in names:
            x, spectrum = read_spectrum(recording, name, start_s, end_s)
            orders = stick_slip_orders(
                x, spectrum, n_orders=N_ORDERS, rate_hz=event.impulse_rate_hz
            )
            band = band_mean_square(spectrum)
            keep = band.centre_hz <= settings.spectrum_max_hz
            by_k = {o.k: o for o in orders.orders}
            row = {
                "event_id": event.id,
                "channel": name,
                "unit": spectrum.unit,
                "df_hz": spectrum.df_hz,
                "fundamental_hz": orders.fundamental_hz,
                "n_discernible": orders.n_discernible,
                "area_50_250": area_50_250(spectrum),
                "band_width_hz": band.band_hz,
            }
            for k in range(1, N_ORDERS + 1):
                row[f"order_{k}_amplitude"] = by_k[k].amplitude if k in by_k else None
            spectrum_rows.append(row)
            bands.append(band.mean_square[keep])
    band_ms, band_offsets = _ragged(bands)

    return RecordingResult(
        tables={"events": events, "metrics": metrics, "spectrum": spectrum_rows},
        arrays={
            "events_impulse_times_s": times,
            "events_impulse_offsets": time_offsets,
            "spectrum_band_ms": band_ms,
            "spectrum_band_offsets": band_offsets,
        },
        attrs={
            "sample_rate_hz": recording.sample_rate_hz,
            "duration_s": recording.duration_s,
            "n_samples": recording.n_samples,
            "channels": json.dumps([c.to_dict() for c in recording.channels]),
            "detected_channels": json.dumps([c.to_dict() for c in detection.channels]),
        },
    )
