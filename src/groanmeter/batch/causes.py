"""Is a fleet's groan one physical cause or several? The diagnoses of a campaign, together.

From the diagnoses in a campaign store (``groanmeter batch --diagnose``):

- **verdicts**: per verdict, the recordings it was given to and their share of
  the diagnosed recordings. A verdict is the effect diagnose named (the
  physics the paper's model misses there), ``none`` (the calibrated paper
  model explains the groan: no missing effect) or ``unexplained`` (no effect
  of the library explains it);
- **effect parameters**: for each named effect, the distribution of each of
  its fitted parameters over the recordings it explains;
- **calibration**: the distribution of each calibrated baseline value
  (``mu_k``, ``kb``, ``kt``, ``dt``, the forcing level) over the diagnosed
  recordings, and its median per verdict: how much the vehicles or runs
  differ where the model itself is concerned;
- **recordings**: one row per recording with its diagnosis;
- **answer**: the counts above in one sentence.

A distribution is :func:`groanmeter.batch.stats.distribution` (count, mean,
min, p10, p50, p90, max, histogram).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from groanmeter.batch.diagnosis import has_groan
from groanmeter.batch.stats import distribution
from groanmeter.batch.store import Campaign

#: The verdicts that name no effect, and what they mean.
NO_EFFECT_VERDICTS = {
    "none": "the calibrated baseline model explains it",
    "unexplained": "no effect of the library explains it",
}

#: Unit of the calibrated forcing level (N below the slip line).
LEVEL_UNIT = "N"


def parameter_units(names: list[str]) -> dict[str, str]:
    """Units of model parameters (``kb`` -> "N m/rad") and of ``forcing_level``."""
    from groanmeter.model.parameters import ModelParams

    described = ModelParams.describe()
    out = {}
    for name in names:
        if name in described:
            out[name] = described[name]["unit"]
        elif name.startswith("forcing_level"):
            out[name] = LEVEL_UNIT
        else:
            out[name] = ""
    return out


def effect_parameter_units(effect: str) -> dict[str, str]:
    """Units of an effect's parameters, {} for an effect not registered here."""
    from groanmeter.effects.registry import get_effect
    from groanmeter.errors import GroanmeterError

    try:
        cls = get_effect(effect)
    except GroanmeterError:
        return {}
    return {key: spec.unit for key, spec in cls.parameters.items()}


@dataclass
class CampaignCauses:
    """The campaign's diagnoses together (module docstring); :meth:`to_dict` is JSON."""

    counts: dict
    verdicts: list[dict]
    effect_parameters: dict[str, dict]
    calibration: dict[str, dict]
    calibration_by_verdict: dict[str, dict[str, float | None]]
    recordings: list[dict]
    answer: str
    settings: dict | None

    def to_dict(self) -> dict:
        return {
            "answer": self.answer,
            "counts": self.counts,
            "verdicts": self.verdicts,
            "effect_parameters": self.effect_parameters,
            "calibration": self.calibration,
            "calibration_by_verdict": self.calibration_by_verdict,
            "settings": self.settings,
            "recordings": self.recordings,
        }

    @property
    def calibrated_names(self) -> list[str]:
        return list(self.calibration)


def _named_params(summary: dict, verdict: str) -> dict[str, float]:
    """The fitted parameters of the effect the verdict names (without its recalibration)."""
    for cand in summary.get("candidates", []):
        if cand.get("effect") == verdict:
            return {k: v for k, v in (cand.get("params") or {}).items() if k != "model"}
    return {}


def _in_order(values: dict, first: list[str]) -> dict:
    """``values`` with the names of ``first`` first, in its order (the stored JSON is
    sorted by name; the baseline's free names come in calibration order)."""
    return {**{k: values[k] for k in first if k in values}, **values}


def _recording_row(rec) -> dict:
    d = rec.diagnosis
    summary = d.summary
    baseline = summary.get("baseline", {})
    named = _named_params(summary, d.verdict) if d.status == "ok" else {}
    fitted, before = d.fitted_error, d.baseline_error
    return {
        "index": rec.index,
        "recording": rec.path,
        "status": d.status,
        "verdict": d.verdict or None,
        "reason": d.reason,
        "baseline_error": before,
        "fitted_error": fitted,
        "reduction": (1.0 - fitted / before) if fitted is not None and before else None,
        "effect_parameters": named,
        "calibration": _in_order(baseline.get("values", {}), baseline.get("free", [])),
        "fixed": list(baseline.get("fixed", [])),
        "summary": summary or None,
    }


def answer_text(verdict_counts: list[tuple[str, int]], n_diagnosed: int) -> str:
    """One sentence: one cause or several, with the count and share of each."""
    if not n_diagnosed:
        return "No recording was diagnosed: the campaign has no diagnosis of a groan."

    def label(verdict: str) -> str:
        meaning = NO_EFFECT_VERDICTS.get(verdict)
        return f"{verdict} ({meaning})" if meaning else verdict

    if len(verdict_counts) == 1:
        verdict, _ = verdict_counts[0]
        return f"One cause: {label(verdict)} on all {n_diagnosed} diagnosed recordings."
    parts = [f"{label(v)} on {n} ({100 * n / n_diagnosed:.0f} %)" for v, n in verdict_counts]
    return f"Several causes over {n_diagnosed} diagnosed recordings: " + "; ".join(parts) + "."


def campaign_causes(campaign: Campaign) -> CampaignCauses | None:
    """The campaign's diagnoses together, or None when its store holds none (no ``--diagnose``)."""
    with_diagnosis = [r for r in campaign.recordings if r.diagnosis is not None]
    if campaign.diagnose_settings is None and not with_diagnosis:
        return None
    rows = [_recording_row(r) for r in with_diagnosis]
    ok = [r for r in rows if r["status"] == "ok"]
    counted = Counter(r["verdict"] for r in ok)
    verdict_counts = sorted(counted.items(), key=lambda kv: (-kv[1], kv[0]))
    verdicts = []
    for verdict, n in verdict_counts:
        mine = [r for r in ok if r["verdict"] == verdict]
        verdicts.append(
            {
                "verdict": verdict,
                "n_recordings": n,
                "fraction": n / len(ok),
                "recordings": [r["recording"] for r in mine],
                "fitted_error": distribution([r["fitted_error"] for r in mine]),
                "reduction": distribution([r["reduction"] for r in mine]),
            }
        )
    effect_parameters = {}
    for verdict, _ in verdict_counts:
        if verdict in NO_EFFECT_VERDICTS:
            continue
        mine = [r["effect_parameters"] for r in ok if r["verdict"] == verdict]
        names = list(dict.fromkeys(k for p in mine for k in p))
        units = effect_parameter_units(verdict)
        effect_parameters[verdict] = {
            k: {"unit": units.get(k, ""), **distribution([p.get(k) for p in mine])} for k in names
        }
    names = list(dict.fromkeys(k for r in ok for k in r["calibration"]))
    units = parameter_units(names)
    calibration = {
        k: {"unit": units[k], **distribution([r["calibration"].get(k) for r in ok])} for k in names
    }
    by_verdict = {
        verdict: {
            k: _median([r["calibration"].get(k) for r in ok if r["verdict"] == verdict])
            for k in names
        }
        for verdict, _ in verdict_counts
    }
    statuses = Counter(r["status"] for r in rows)
    counts = {
        "n_recordings": len(campaign.recordings),
        "n_with_diagnosis": len(rows),
        "n_with_groan_event": sum(has_groan(r.table("events")) for r in campaign.ok),
        "n_diagnosed": statuses["ok"],
        "n_no_groan": statuses["no groan"],
        "n_failed": statuses["failed"],
        "n_pending": statuses["pending"],
        "verdicts": dict(verdict_counts),
    }
    return CampaignCauses(
        counts=counts,
        verdicts=verdicts,
        effect_parameters=effect_parameters,
        calibration=calibration,
        calibration_by_verdict=by_verdict,
        recordings=rows,
        answer=answer_text(verdict_counts, len(ok)),
        settings=campaign.diagnose_settings,
    )


def _median(values: list) -> float | None:
    data = np.array([v for v in values if v is not None], dtype=float)
    data = data[np.isfinite(data)]
    return float(np.median(data)) if data.size else None


def calibration_matrix(causes: CampaignCauses) -> tuple[list[str], np.ndarray, list[str]]:
    """The calibrated values of the diagnosed recordings as plain arrays, for a figure:
    (names, values (n_recordings, n_names) with NaN where missing, verdict per row)."""
    names = causes.calibrated_names
    ok = [r for r in causes.recordings if r["status"] == "ok"]
    values = np.full((len(ok), len(names)), np.nan)
    for i, row in enumerate(ok):
        for j, name in enumerate(names):
            value = row["calibration"].get(name)
            if value is not None:
                values[i, j] = value
    return names, values, [r["verdict"] for r in ok]
