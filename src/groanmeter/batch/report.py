"""A self-contained HTML campaign report: tables and base64-embedded PNG figures."""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
from pathlib import Path

from groanmeter import __version__
from groanmeter.batch.gate import Violation
from groanmeter.batch.stats import QUANTILES, CampaignStats
from groanmeter.io.atomic import atomic_path
from groanmeter.plots.campaign import distributions_png, frequency_severity_png, history_png

_CSS = """
body { font-family: sans-serif; margin: 2em; max-width: 70em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f3f3f3; } td.text { text-align: left; }
tr.failed td { background: #fde8e8; }
img { max-width: 100%; display: block; margin: 0.5em 0 1.5em 0; }
"""


def _fmt(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _table(header: list[str], rows: list[list[object]], classes: list[str] | None = None) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = []
    for i, row in enumerate(rows):
        cells = "".join(
            f'<td class="text">{html.escape(v)}</td>'
            if isinstance(v, str)
            else f"<td>{html.escape(_fmt(v))}</td>"
            for v in row
        )
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        body.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def render_html(stats: CampaignStats, *, title: str) -> str:
    """The report as one HTML document (no external files)."""
    t, occ, sev = stats.totals, stats.occurrence, stats.severity
    frac = occ["fraction_of_recordings"]
    frac_rel = occ["fraction_of_releases"]
    summary = _table(
        ["", "value"],
        [
            ["recordings", t["n_recordings"]],
            ["analysed", t["n_ok"]],
            ["failed", t["n_failed"]],
            ["not run (fail-fast)", t["n_pending"]],
            [
                "events (groan / creak)",
                f"{t['n_events']} ({t['n_groan_events']} / {t['n_creak_events']})",
            ],
            ["recordings with groan", occ["recordings_with_groan"]],
            ["occurrence, recordings", None if frac is None else f"{100 * frac:.1f} %"],
            [
                f"occurrence, brake releases ({occ['release_definition']})",
                None if frac_rel is None else f"{100 * frac_rel:.1f} %",
            ],
            ["brake releases (groan)", f"{t['n_releases']} ({t['n_groan_releases']})"],
            ["severity", f"{sev['metric']} on {sev['channel']} {sev['unit']}".strip()],
        ],
    )
    quantile_names = [f"p{round(q * 100)}" for q in QUANTILES]
    dist_rows = [
        [
            name,
            d.get("count"),
            d.get("mean"),
            d.get("min"),
            *[d.get(q) for q in quantile_names],
            d.get("max"),
        ]
        for name, d in stats.distributions.items()
    ]
    distributions = _table(["quantity", "count", "mean", "min", *quantile_names, "max"], dist_rows)
    metric_col = f"max_{sev['metric']}"
    rec_rows = [
        [
            r["index"],
            r["recording"],
            r["status"],
            r["n_events"],
            r["n_groan"],
            r["n_releases"],
            r.get(metric_col),
            r["median_fundamental_hz"],
            r["error"],
        ]
        for r in stats.recordings
    ]
    recordings = _table(
        ["#", "recording", "status", "events", "groan", "releases", metric_col, "f0 [Hz]", "error"],
        rec_rows,
        classes=["failed" if r["status"] == "failed" else "" for r in stats.recordings],
    )
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>groanmeter {html.escape(__version__)} campaign report.</p>",
        "<h2>Summary</h2>",
        summary,
        "<h2>Frequency vs severity</h2>",
        _img(frequency_severity_png(stats), "frequency vs severity"),
        "<h2>History</h2>",
        _img(history_png(stats), "severity history"),
        "<h2>Distributions</h2>",
        _img(distributions_png(stats), "distributions"),
        distributions,
        "<h2>Recordings</h2>",
        recordings,
        "</body></html>",
    ]
    return "\n".join(parts)


def _finite(value: object) -> object:
    """``value`` with every NaN/inf float replaced by None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_summary(path: str | Path, stats: CampaignStats, violations: list[Violation]) -> None:
    """Per-recording summary as CSV (one row per recording) or JSON (by suffix), atomically.

    The JSON form also carries the totals, the occurrence and the gate violations.
    """
    path = Path(path)
    if path.suffix.lower() == ".json":
        payload = {
            "totals": stats.totals,
            "occurrence": stats.occurrence,
            "recordings": stats.recordings,
            "violations": [v.to_dict() for v in violations],
        }
        text = json.dumps(_finite(payload), indent=2, allow_nan=False, default=str)
    else:
        buffer = io.StringIO()
        columns = list(stats.recordings[0]) if stats.recordings else ["recording", "status"]
        writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for row in stats.recordings:
            writer.writerow({k: "" if v is None else v for k, v in row.items()})
        text = buffer.getvalue()
    with atomic_path(path) as tmp:
        tmp.write_text(text)
