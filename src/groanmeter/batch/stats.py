"""Campaign statistics from a batch store: occurrence, events, frequency, severity.

Definitions (``docs/design/batch.md``):

- **Event**: one detected event with its one id (``groanmeter detect``'s):
  detections of different channels that overlap in time are one event
  (:func:`groanmeter.analysis.events.merge_events`), stored once.
- **Event row**: one event rated on one channel (the metrics row joined with
  its event and spectrum rows). ``--fail-if`` and the distributions read
  these; ``event_channel`` names the channel(s) it was detected on.
- **Brake release**: the recordings carry no release marker, so a release is
  taken to be one *detected event*. A release is a *groan release* when its
  event is a groan (its kind is that of the channel with most impulses). Silent
  releases are not detected, so the release occurrence counts only audible
  releases unless ``releases_per_recording`` (the test procedure's count,
  e.g. ~15 per 60 s test in the paper) is given; SAE J2521 counts occurrence
  over all brake applications, which is what that option reproduces.
- **Occurrence**: fraction of analysed recordings with at least one groan
  event, and fraction of brake releases that are groan releases.
- **Severity**: a Q metric (default ``sqrt_Q4``, g s^0.5 for acceleration)
  of each event detected on one channel, rated on that channel (default the
  channel with the most such events). Every event is rated on all channels,
  so only the events detected on the severity channel enter the history and
  distributions: each event seen there counts once.
- **Events** in the totals count each event once, however many channels
  detected it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groanmeter.analysis.events import EVENT_FIELDS, Event, merge_events
from groanmeter.batch.store import Campaign, StoredRecording
from groanmeter.errors import GroanmeterError

#: The severity metric by default (the paper's sqrt(Q4), g s^0.5).
DEFAULT_SEVERITY = "sqrt_Q4"

#: Event columns joined into every event row (the row keeps its own id and channel).
_EVENT_FIELDS = tuple(f for f in EVENT_FIELDS if f not in ("id", "channel"))

#: Quantiles reported for every distribution.
QUANTILES = (0.1, 0.5, 0.9)

#: Histogram bins of a distribution (numpy's rule, reproducible).
HISTOGRAM_BINS = "auto"


def event_rows(campaign: Campaign) -> list[dict]:
    """One row per event and rated channel, with event, metric and spectrum fields.

    Keys: ``recording``, ``recording_index``, ``event_id``, ``channel`` (the
    rated channel), ``event_channel`` (where it was detected, ``+`` joined
    for several channels), the metrics
    (Q1...), the event fields (``kind``, ``duration_s``, ``n_impulses`` ...)
    and the spectrum fields (``fundamental_hz``, ``n_discernible``, ...).
    An event without metric rows gives one row on its detection channel.
    """
    rows = []
    for rec in campaign.ok:
        spectra = {(s.get("event_id"), s.get("channel")): s for s in rec.table("spectrum")}
        by_event: dict[object, list[dict]] = {}
        for m in rec.table("metrics"):
            if m.get("event_id") is not None:
                by_event.setdefault(m["event_id"], []).append(m)
        for event in rec.table("events"):
            metric_rows = by_event.get(event["id"]) or [{"channel": event["channel"]}]
            for m in metric_rows:
                row = {"recording": rec.path, "recording_index": rec.index}
                row.update({k: v for k, v in m.items() if k not in ("recording",)})
                row["event_id"] = event["id"]
                row["event_channel"] = event["channel"]
                for key in _EVENT_FIELDS:
                    if key in event:
                        row[key] = event[key]
                spectrum = spectra.get((event["id"], row["channel"]), {})
                for key, value in spectrum.items():
                    if key not in ("event_id", "channel", "unit"):
                        row.setdefault(key, value)
                rows.append(row)
    return rows


def known_names(rows: Sequence[dict]) -> list[str]:
    """Every field name that appears in ``rows`` (what ``--fail-if`` may read)."""
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    return list(names)


def detected_on(row: dict, channel: str | None) -> bool:
    """True when the event of ``row`` was detected on ``channel``."""
    return channel is not None and channel in str(row.get("event_channel") or "").split("+")


def releases(rec: StoredRecording) -> list[Event]:
    """Brake releases of one recording: its events (a store written before events
    were numbered once over all channels holds one per channel: those are grouped)."""
    return merge_events(Event.from_dict(e) for e in rec.table("events"))


def distribution(values: Sequence[float]) -> dict:
    """Count, mean, min, quantiles, max and a histogram of the finite ``values``."""
    data = np.array([v for v in values if v is not None], dtype=float)
    data = data[np.isfinite(data)]
    if data.size == 0:
        return {"count": 0}
    counts, edges = np.histogram(data, bins=HISTOGRAM_BINS)
    out = {
        "count": int(data.size),
        "mean": float(data.mean()),
        "min": float(data.min()),
        "max": float(data.max()),
    }
    for q in QUANTILES:
        out[f"p{round(q * 100)}"] = float(np.quantile(data, q))
    out["histogram"] = {"edges": edges.tolist(), "counts": counts.tolist()}
    return out


def severity_channel(rows: Sequence[dict], metric: str) -> str | None:
    """The channel with most events detected and rated on it (ties: first in name order)."""
    counts = Counter(
        r["channel"] for r in rows if r.get(metric) is not None and detected_on(r, r["channel"])
    )
    if not counts:
        return None
    return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]


@dataclass
class CampaignStats:
    """Campaign statistics; :meth:`to_dict` is ``report --json``."""

    recordings: list[dict]
    totals: dict
    occurrence: dict
    distributions: dict
    severity: dict
    history: list[dict]

    def to_dict(self) -> dict:
        return {
            "totals": self.totals,
            "occurrence": self.occurrence,
            "severity": self.severity,
            "distributions": self.distributions,
            "recordings": self.recordings,
            "history": self.history,
        }


def campaign_stats(
    campaign: Campaign,
    *,
    metric: str = DEFAULT_SEVERITY,
    channel: str | None = None,
    releases_per_recording: int | None = None,
) -> CampaignStats:
    """Occurrence, events per recording, frequency and severity distributions.

    Parameters
    ----------
    campaign : Campaign
    metric : str
        Severity metric of the event rows (default ``sqrt_Q4``).
    channel : str, optional
        Channel whose ``metric`` is the severity; default the one rated most often.
    releases_per_recording : int, optional
        Brake releases per test (procedure); default: the detected releases.
    """
    rows = event_rows(campaign)
    if rows and metric not in known_names(rows):
        raise GroanmeterError(
            f"unknown severity metric {metric!r}; known: {', '.join(known_names(rows))}"
        )
    channel = _rated_channel(rows, metric, channel)
    # Each event is rated on every channel: rating only the events detected on the
    # severity channel, on that channel, counts every event seen there once.
    rated = [
        r
        for r in rows
        if r["channel"] == channel and detected_on(r, channel) and r.get(metric) is not None
    ]
    per_recording = [_recording_summary(rec, rows, rated, metric) for rec in campaign.recordings]
    n_releases = sum(p["n_releases"] for p in per_recording)
    n_groan_releases = sum(p["n_groan_releases"] for p in per_recording)
    history = [
        {
            "recording_index": r["recording_index"],
            "recording": r["recording"],
            "event_id": r["event_id"],
            "start_s": r.get("start_s"),
            "kind": r.get("kind"),
            "severity": r[metric],
            "fundamental_hz": r.get("fundamental_hz"),
        }
        for r in rated
    ]

    ok = [p for p in per_recording if p["status"] == "ok"]
    n_ok = len(ok)
    with_groan = sum(p["has_groan"] for p in ok)
    if releases_per_recording is not None:
        if releases_per_recording < 1:
            raise GroanmeterError(f"{releases_per_recording=} must be >= 1")
        release_count, release_source = releases_per_recording * n_ok, "procedure"
    else:
        release_count, release_source = n_releases, "detected event windows"
    groan_rows = [r for r in rated if r.get("kind") == "groan"]
    return CampaignStats(
        recordings=per_recording,
        totals={
            "n_recordings": len(per_recording),
            "n_ok": n_ok,
            "n_failed": sum(p["status"] == "failed" for p in per_recording),
            "n_pending": sum(p["status"] == "pending" for p in per_recording),
            "n_events": sum(p["n_events"] for p in ok),
            "n_groan_events": sum(p["n_groan"] for p in ok),
            "n_creak_events": sum(p["n_creak"] for p in ok),
            "n_releases": release_count,
            "n_groan_releases": n_groan_releases,
        },
        occurrence={
            "recordings_with_groan": with_groan,
            "fraction_of_recordings": with_groan / n_ok if n_ok else None,
            "fraction_of_releases": n_groan_releases / release_count if release_count else None,
            "release_definition": release_source,
        },
        distributions={
            "events_per_recording": distribution([p["n_events"] for p in ok]),
            "groan_events_per_recording": distribution([p["n_groan"] for p in ok]),
            "fundamental_hz": distribution([r.get("fundamental_hz") for r in groan_rows]),
            "impulse_rate_hz": distribution([r.get("impulse_rate_hz") for r in groan_rows]),
            "severity": distribution([r[metric] for r in rated]),
            "duration_s": distribution([r.get("duration_s") for r in rated]),
        },
        severity={"metric": metric, "channel": channel, "unit": metric_unit(metric, rated)},
        history=history,
    )


def _rated_channel(rows: Sequence[dict], metric: str, channel: str | None) -> str | None:
    """The severity channel: ``channel`` as the rows spell it, else the most rated one."""
    if channel is None:
        return severity_channel(rows, metric)
    matches = [r["channel"] for r in rows if r["channel"].lower() == channel.lower()]
    if rows and not matches:
        channels = sorted({r["channel"] for r in rows})
        raise GroanmeterError(f"no event rows on channel {channel!r}; have {channels}")
    return matches[0] if matches else channel


def _recording_summary(
    rec: StoredRecording, rows: Sequence[dict], rated: Sequence[dict], metric: str
) -> dict:
    """One recording's line: status, event and release counts, its worst severity, its
    median groan fundamental (Hz)."""
    rec_releases = releases(rec) if rec.status == "ok" else []
    groan_releases = sum(r.kind == "groan" for r in rec_releases)
    severities = [r[metric] for r in rated if r["recording_index"] == rec.index]
    rates = [
        r.get("fundamental_hz")
        for r in rows
        if r["recording_index"] == rec.index and r.get("kind") == "groan"
    ]
    rates = [v for v in rates if v is not None]
    return {
        "index": rec.index,
        "recording": rec.path,
        "status": rec.status,
        "error": rec.error,
        "n_events": len(rec_releases),
        "n_groan": groan_releases,
        "n_creak": sum(e.kind == "creak" for e in rec_releases),
        "n_releases": len(rec_releases),
        "n_groan_releases": groan_releases,
        "has_groan": groan_releases > 0,
        f"max_{metric}": max(severities) if severities else None,
        "median_fundamental_hz": float(np.median(rates)) if rates else None,
    }


#: Unit of each Q metric given the channel unit ``u`` (paper Table 1: g, g^2, s, g^2 s).
METRIC_UNITS = {"Q1": "{u}", "Q2": "{u}^2", "Q3": "s", "Q4": "{u}^2 s", "sqrt_Q4": "{u} s^0.5"}


def metric_unit(metric: str, rows: Sequence[dict]) -> str:
    """Unit of ``metric`` on the rated channel (its channel unit), "" when not known."""
    units = {r.get("unit") for r in rows if r.get("unit")}
    if len(units) != 1:
        return ""
    unit = units.pop()
    template = METRIC_UNITS.get(metric)
    return template.format(u=unit) if template else ""
