"""A self-contained HTML campaign report: tables and embedded PNG figures.

Built with the one report builder, :class:`groanmeter.htmlreport.HtmlReport`;
figures are drawn in :mod:`groanmeter.plots.campaign` from plain data. With
the campaign's diagnoses (:class:`~groanmeter.batch.causes.CampaignCauses`,
``batch --diagnose``) the report also answers which effect explains the
groan, on how many recordings, with what parameters, and how the calibrated
baseline spreads.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from groanmeter import __version__
from groanmeter.batch.causes import CampaignCauses, calibration_matrix
from groanmeter.batch.gate import Violation
from groanmeter.batch.stats import QUANTILES, CampaignStats
from groanmeter.htmlreport import HtmlReport
from groanmeter.io.atomic import atomic_path
from groanmeter.plots.campaign import (
    calibration_strips_png,
    distributions_png,
    frequency_severity_png,
    history_png,
    verdicts_png,
)

_QUANTILE_NAMES = [f"p{round(q * 100)}" for q in QUANTILES]


def _percent(fraction: float | None) -> str | None:
    return None if fraction is None else f"{100 * fraction:.1f} %"


def _summary_rows(stats: CampaignStats) -> list[list[object]]:
    t, occ, sev = stats.totals, stats.occurrence, stats.severity
    return [
        ["recordings", t["n_recordings"]],
        ["analysed", t["n_ok"]],
        ["failed", t["n_failed"]],
        ["not run (fail-fast)", t["n_pending"]],
        [
            "events (groan / creak)",
            f"{t['n_events']} ({t['n_groan_events']} / {t['n_creak_events']})",
        ],
        ["recordings with groan", occ["recordings_with_groan"]],
        ["occurrence, recordings", _percent(occ["fraction_of_recordings"])],
        [
            f"occurrence, brake releases ({occ['release_definition']})",
            _percent(occ["fraction_of_releases"]),
        ],
        ["brake releases (groan)", f"{t['n_releases']} ({t['n_groan_releases']})"],
        ["severity", f"{sev['metric']} on {sev['channel']} {sev['unit']}".strip()],
    ]


def _distribution_cells(d: dict) -> list[object]:
    return [d.get("count"), d.get("min"), *[d.get(q) for q in _QUANTILE_NAMES], d.get("max")]


def build_report(
    stats: CampaignStats, *, title: str, causes: CampaignCauses | None = None
) -> HtmlReport:
    """The campaign report: statistics, figures and, with ``causes``, the diagnoses."""
    report = HtmlReport(title)
    report.paragraph(f"groanmeter {__version__} campaign report.")
    report.heading("Summary")
    report.table(["", "value"], _summary_rows(stats), left=(0, 1))
    if causes is not None:
        _diagnosis_sections(report, causes)
    report.heading("Frequency vs severity")
    report.figure(frequency_severity_png(stats), "frequency vs severity")
    report.heading("History")
    report.figure(history_png(stats), "severity history")
    report.heading("Distributions")
    report.figure(distributions_png(stats), "distributions")
    report.table(
        ["quantity", "count", "mean", "min", *_QUANTILE_NAMES, "max"],
        [
            [name, d.get("count"), d.get("mean"), *_distribution_cells(d)[1:]]
            for name, d in stats.distributions.items()
        ],
    )
    metric_col = f"max_{stats.severity['metric']}"
    report.heading("Recordings")
    report.table(
        ["#", "recording", "status", "events", "groan", "releases", metric_col, "f0 [Hz]", "error"],
        [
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
        ],
        left=(1, 2, 8),
        row_classes=["bad" if r["status"] == "failed" else "" for r in stats.recordings],
    )
    return report


def _diagnosis_sections(report: HtmlReport, causes: CampaignCauses) -> None:
    """Which effect explains the groan, its parameters, the calibration spread, per recording."""
    c = causes.counts
    report.heading("Diagnosis: which effect explains the groan")
    report.paragraph(causes.answer, css="big")
    report.paragraph(
        f"{c['n_diagnosed']} recordings diagnosed, {c['n_no_groan']} without groan to "
        f"diagnose, {c['n_failed']} failed, {c['n_pending']} not run "
        f"({c['n_with_groan_event']} of {c['n_recordings']} recordings have a groan event)."
    )
    settings = causes.settings or {}
    if settings:
        s = settings.get("settings", {})
        report.paragraph(
            f"diagnose on channel {settings.get('channel')}, candidates "
            f"{', '.join(settings.get('candidates') or ['every registered effect'])}; "
            + ", ".join(f"{k} {v}" for k, v in s.items())
        )
    counts = c["verdicts"]
    report.figure(verdicts_png(list(counts), list(counts.values())), "verdicts")
    report.table(
        ["verdict", "recordings", "share", "median E fitted", "median error removed", "recordings"],
        [
            [
                v["verdict"],
                v["n_recordings"],
                _percent(v["fraction"]),
                v["fitted_error"].get("p50"),
                _percent(v["reduction"].get("p50")),
                ", ".join(Path(p).name for p in v["recordings"]),
            ]
            for v in causes.verdicts
        ],
        left=(0, 5),
    )
    if causes.effect_parameters:
        report.heading("Parameters of the named effects", level=3)
        report.table(
            ["effect", "parameter", "unit", "n", "min", *_QUANTILE_NAMES, "max"],
            [
                [effect, name, d["unit"], *_distribution_cells(d)]
                for effect, params in causes.effect_parameters.items()
                for name, d in params.items()
            ],
            left=(0, 1, 2),
        )
    _calibration_section(report, causes)
    report.heading("Diagnosis per recording")
    report.table(
        [
            "#",
            "recording",
            "diagnosis",
            "verdict",
            "E baseline",
            "E fitted",
            "removed",
            "effect parameters",
            "calibrated baseline",
            "reason",
        ],
        [
            [
                r["index"],
                r["recording"],
                r["status"],
                r["verdict"],
                r["baseline_error"],
                r["fitted_error"],
                _percent(r["reduction"]),
                _values(r["effect_parameters"]),
                _values(r["calibration"]),
                r["reason"],
            ]
            for r in causes.recordings
        ],
        left=(1, 2, 3, 7, 8, 9),
        row_classes=["bad" if r["status"] == "failed" else "" for r in causes.recordings],
    )


def _calibration_section(report: HtmlReport, causes: CampaignCauses) -> None:
    report.heading("Calibrated baseline across the campaign")
    if not causes.calibration:
        report.paragraph("No calibrated baseline: no recording was diagnosed.")
        return
    report.paragraph(
        "Each diagnosed recording's calibrated baseline (the paper's model with the "
        "parameters vehicles vary fitted to it); spread p90/p10 is how much they differ."
    )
    report.table(
        ["parameter", "unit", "n", "min", *_QUANTILE_NAMES, "max", "spread p90/p10"],
        [
            [name, d["unit"], *_distribution_cells(d), _ratio(d.get("p90"), d.get("p10"))]
            for name, d in causes.calibration.items()
        ],
        left=(0, 1),
    )
    names = causes.calibrated_names
    report.table(
        ["verdict", *(f"median {n}" for n in names)],
        [[v, *(medians[n] for n in names)] for v, medians in causes.calibration_by_verdict.items()],
    )
    names, values, verdicts = calibration_matrix(causes)
    units = [causes.calibration[n]["unit"] for n in names]
    report.figure(
        calibration_strips_png(
            names, units, values, verdicts, order=list(causes.counts["verdicts"])
        ),
        "calibrated baseline per recording, by verdict",
    )


def _ratio(hi: float | None, lo: float | None) -> float | None:
    return hi / lo if hi is not None and lo else None


def _values(values: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" for k, v in values.items() if isinstance(v, int | float))


def render_html(stats: CampaignStats, *, title: str, causes: CampaignCauses | None = None) -> str:
    """The report as one HTML document (no external files)."""
    return build_report(stats, title=title, causes=causes).text()


def _finite(value: object) -> object:
    """``value`` with every NaN/inf float replaced by None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_summary(
    path: str | Path,
    stats: CampaignStats,
    violations: list[Violation],
    *,
    causes: CampaignCauses | None = None,
) -> None:
    """Per-recording summary as CSV (one row per recording) or JSON (by suffix), atomically.

    The JSON form also carries the totals, the occurrence and the gate
    violations; with ``causes`` (``--diagnose``) each recording gets its
    ``diagnosis`` status, ``verdict`` and ``fitted_error``, and the JSON form
    the campaign's answer and verdict counts.
    """
    path = Path(path)
    recordings = stats.recordings
    if causes is not None:
        by_index = {r["index"]: r for r in causes.recordings}
        recordings = [
            {
                **r,
                "diagnosis": by_index.get(r["index"], {}).get("status"),
                "verdict": by_index.get(r["index"], {}).get("verdict"),
                "fitted_error": by_index.get(r["index"], {}).get("fitted_error"),
            }
            for r in recordings
        ]
    if path.suffix.lower() == ".json":
        payload = {
            "totals": stats.totals,
            "occurrence": stats.occurrence,
            "recordings": recordings,
            "violations": [v.to_dict() for v in violations],
        }
        if causes is not None:
            payload["diagnosis"] = {"answer": causes.answer, "counts": causes.counts}
        text = json.dumps(_finite(payload), indent=2, allow_nan=False, default=str)
    else:
        buffer = io.StringIO()
        columns = list(recordings[0]) if recordings else ["recording", "status"]
        writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for row in recordings:
            writer.writerow({k: "" if v is None else v for k, v in row.items()})
        text = buffer.getvalue()
    with atomic_path(path) as tmp:
        tmp.write_text(text)
