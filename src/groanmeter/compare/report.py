"""The model-vs-measurement report: one self-contained HTML file, its PNGs and a JSON.

``write_report`` writes, beside each other,

- ``<name>.html``: tables and figures (embedded as base64 PNG: no external
  assets, no links to other files, so it can be mailed as it is);
- ``<name>_<figure>.png``: every figure as a file;
- ``report.json``: every number of the report (features of both sides,
  per-event and overall discrepancies, where the model fails, anything the
  caller adds under ``extra``).

All content is built in memory first and each file is written atomically
(``groanmeter.io.atomic.atomic_path``), so a failure while computing leaves
no report at all.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping
from pathlib import Path

from groanmeter.compare.discrepancy import Discrepancy
from groanmeter.compare.features import Features, SegmentFeatures
from groanmeter.io.atomic import atomic_path
from groanmeter.io.recording import Recording

#: Length of the time histories shown from the first steady slip onset, s.
TIME_SPAN_S = 0.25
#: Shortest steady part that gets a waterfall (one 0.2 s record and a few frames), s.
WATERFALL_MIN_S = 0.3

#: Scalar features shown in the features table, with their unit.
TABLE_FEATURES = {
    "frequency_hz": "Hz",
    "spectral_frequency_hz": "Hz",
    "stick_s": "s",
    "slip_s": "s",
    "slip_fraction": "-",
    "breakaway_share": "-",
    "spread": "-",
    "jitter": "-",
    "Q1": "g",
    "Q2": "g^2",
    "Q3": "s",
    "Q4": "g^2 s",
    "sqrt_Q4": "g s^0.5",
}

_STYLE = """
body { font-family: sans-serif; max-width: 1100px; margin: 1em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: right; }
th { background: #eef; } td.l, th.l { text-align: left; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
.bad { color: #a00; font-weight: bold; }
"""


def _json_default(value):
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-serializable: {type(value).__name__}")


def _clean(value):
    """NaN/inf -> None, recursively (report.json is strict JSON)."""
    import math

    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value != value:
            return "-"
        return f"{value:.4g}"
    return html.escape(str(value))


def _features_table(measured: Features, simulated: Features, discrepancy: Discrepancy) -> str:
    m, s = measured.overall.scalars(), simulated.overall.scalars()
    rows = [
        "<tr><th class=l>feature</th><th>unit</th><th>measured</th><th>model</th>"
        "<th>discrepancy e</th><th>weight</th><th>share of E^2</th></tr>"
    ]
    for name, unit in TABLE_FEATURES.items():
        c = discrepancy.components.get(name)
        rows.append(
            f"<tr><td class=l>{name}</td><td>{unit}</td><td>{_fmt(m.get(name))}</td>"
            f"<td>{_fmt(s.get(name))}</td><td>{_fmt(c.error if c else None)}</td>"
            f"<td>{_fmt(c.weight if c else None)}</td>"
            f"<td>{_fmt(100 * c.share if c else None)} %</td></tr>"
        )
    for name in ("cycle", "band_share", "order_ratios"):
        c = discrepancy.components.get(name)
        if c is not None:
            rows.append(
                f"<tr><td class=l>{name}</td><td>-</td><td>-</td><td>-</td>"
                f"<td>{_fmt(c.error)}</td><td>{_fmt(c.weight)}</td>"
                f"<td>{_fmt(100 * c.share)} %</td></tr>"
            )
    rows.append(
        f"<tr><td class=l><b>overall error E</b></td><td>-</td><td></td><td></td>"
        f"<td class=bad>{discrepancy.error:.4g}</td><td></td><td>100 %</td></tr>"
    )
    return "<table>" + "".join(rows) + "</table>"


def _orders_table(measured: Features, simulated: Features) -> str:
    m, s = measured.overall.order_ratios, simulated.overall.order_ratios
    head = "".join(f"<th>{k + 1}</th>" for k in range(m.size))

    def row(label: str, values) -> str:
        cells = "".join(f"<td>{_fmt(float(x))}</td>" for x in values)
        return f"<tr><td class=l>{label}</td>{cells}</tr>"

    return (
        f"<table><tr><th class=l>order amplitude / order 1</th>{head}</tr>"
        f"{row('measured', m)}{row('model', s)}</table>"
    )


def _events_table(per_event: Mapping[str, Discrepancy], measured: Features) -> str:
    rows = [
        "<tr><th class=l>event</th><th>steady part (s)</th><th>cycles</th><th>f (Hz)</th>"
        "<th>E</th><th>cycle residual</th><th>worst</th><th>failing phase</th></tr>"
    ]
    for seg in measured.events:
        d = per_event.get(seg.label)
        if d is None:
            continue
        rows.append(
            f"<tr><td class=l>{html.escape(seg.label)}</td>"
            f"<td>{seg.start_s:.3f}-{seg.end_s:.3f}</td><td>{seg.n_cycles}</td>"
            f"<td>{seg.frequency_hz:.2f}</td><td>{d.error:.4g}</td>"
            f"<td>{100 * d.cycle_residual:.1f} %</td><td class=l>{', '.join(d.worst[:2])}</td>"
            f"<td class=l>{d.failing_part}</td></tr>"
        )
    return "<table>" + "".join(rows) + "</table>"


def build_html(
    title: str,
    measured: Features,
    simulated: Features,
    discrepancy: Discrepancy,
    figures: Mapping[str, bytes],
    *,
    per_event: Mapping[str, Discrepancy] | None = None,
    notes: list[str] | None = None,
) -> str:
    """The report's HTML text (figures inline as base64 PNG)."""
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>measured: <code>{html.escape(measured.source)}</code>, channel "
        f"<code>{html.escape(measured.channel)}</code>; model: "
        f"<code>{html.escape(simulated.source)}</code></p>",
    ]
    for note in notes or []:
        parts.append(f"<p>{html.escape(note)}</p>")
    parts.append(f"<h2>Overall error E = {discrepancy.error:.4g}</h2>")
    parts.append("<h3>Where it fails</h3><ul>")
    parts += [f"<li>{html.escape(line)}</li>" for line in discrepancy.where_it_fails()]
    parts.append("</ul><h3>Features</h3>")
    parts.append(_features_table(measured, simulated, discrepancy))
    parts.append(_orders_table(measured, simulated))
    if per_event:
        parts.append("<h3>Per event (each measured event vs the model)</h3>")
        parts.append(_events_table(per_event, measured))
    for name, png in figures.items():
        data = base64.b64encode(png).decode("ascii")
        parts.append(f"<h3>{html.escape(name.replace('_', ' '))}</h3>")
        parts.append(f"<img alt='{html.escape(name)}' src='data:image/png;base64,{data}'>")
    parts.append("</body></html>")
    return "\n".join(parts)


def report_json(
    measured: Features,
    simulated: Features,
    discrepancy: Discrepancy,
    *,
    per_event: Mapping[str, Discrepancy] | None = None,
    figures: list[str] | None = None,
    extra: Mapping | None = None,
) -> dict:
    """Every number of the report as one JSON-able dict."""
    return _clean(
        json.loads(
            json.dumps(
                {
                    "measured": measured.to_dict(),
                    "simulated": simulated.to_dict(),
                    "discrepancy": discrepancy.to_dict(),
                    "per_event": {k: d.to_dict() for k, d in (per_event or {}).items()},
                    "figures": list(figures or []),
                    **dict(extra or {}),
                },
                default=_json_default,
            )
        )
    )


def write_report(
    path: str | Path,
    measured: Features,
    simulated: Features,
    discrepancy: Discrepancy,
    figures: Mapping[str, bytes] | None = None,
    *,
    per_event: Mapping[str, Discrepancy] | None = None,
    title: str = "groanmeter compare: model vs measurement",
    notes: list[str] | None = None,
    extra: Mapping | None = None,
) -> dict[str, Path]:
    """Write the HTML report, its PNGs and ``report.json`` beside it.

    Parameters
    ----------
    path : str or Path
        The HTML file; PNGs are ``<stem>_<figure>.png`` and the JSON is
        ``report.json`` in the same directory.
    measured, simulated : Features
    discrepancy : Discrepancy
        Overall (``compare_features(measured, simulated)``).
    figures : dict name -> PNG bytes
    per_event : dict event label -> Discrepancy, optional
    title : str
    notes : list of str
        Sentences shown under the title (e.g. how the model was driven).
    extra : dict
        More numbers for ``report.json``.

    Returns
    -------
    dict
        ``html``, ``json`` and ``png:<figure>`` -> path written.
    """
    path = Path(path)
    figures = dict(figures or {})
    text = build_html(
        title, measured, simulated, discrepancy, figures, per_event=per_event, notes=notes
    )
    payload = report_json(
        measured,
        simulated,
        discrepancy,
        per_event=per_event,
        figures=[f"{path.stem}_{name}.png" for name in figures],
        extra={"notes": list(notes or []), **dict(extra or {})},
    )
    blob = json.dumps(payload, indent=1, allow_nan=False)
    written: dict[str, Path] = {}
    for name, png in figures.items():
        target = path.with_name(f"{path.stem}_{name}.png")
        with atomic_path(target) as tmp:
            tmp.write_bytes(png)
        written[f"png:{name}"] = target
    json_path = path.with_name("report.json")
    with atomic_path(json_path) as tmp:
        tmp.write_text(blob)
    written["json"] = json_path
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    written["html"] = path
    return written


def comparison_figures(
    measured_recording: Recording,
    simulated_recording: Recording,
    measured: Features,
    simulated: Features,
    per_event: Mapping[str, Discrepancy],
    *,
    span_s: float = TIME_SPAN_S,
) -> dict[str, bytes]:
    """The report's figures, per measured event (``per_event`` keys) vs the model.

    Per event: time histories from the first slip of each steady part,
    overlaid normalized cycles, spectra and the event's waterfall; plus the
    model's waterfall.
    """
    from groanmeter.analysis.waterfall import waterfall
    from groanmeter.plots import compare as plots

    model = simulated.overall
    sim_x = _steady_span(simulated_recording, simulated.channel, model, span_s)
    figures: dict[str, bytes] = {}
    for seg in measured.events:
        d = per_event.get(seg.label)
        if d is None:
            continue
        key = seg.label.replace(" ", "_")
        meas_x = _steady_span(measured_recording, measured.channel, seg, span_s)
        figures[f"{key}_time"] = plots.time_histories_png(
            (meas_x, measured_recording.sample_rate_hz),
            (sim_x, simulated_recording.sample_rate_hz),
            unit=measured.unit,
            title=f"{seg.label} vs model: aligned at the first slip of the steady part",
        )
        figures[f"{key}_cycle"] = plots.cycle_png(seg, model, d)
        figures[f"{key}_spectra"] = plots.spectra_png(seg, model)
        x = _read_span(measured_recording, measured.channel, seg.start_s, seg.end_s)
        if x.size >= WATERFALL_MIN_S * measured_recording.sample_rate_hz:
            wf = waterfall(
                x,
                measured_recording.sample_rate_hz,
                start_s=seg.start_s,
                unit=measured.unit,
                channel=f"measured {seg.label}",
            )
            figures[f"{key}_waterfall"] = plots.waterfall_png(wf)
    x = _read_span(simulated_recording, simulated.channel, model.start_s, model.end_s)
    if x.size >= WATERFALL_MIN_S * simulated_recording.sample_rate_hz:
        wf = waterfall(
            x,
            simulated_recording.sample_rate_hz,
            start_s=model.start_s,
            unit=simulated.unit,
            channel="model",
        )
        figures["model_waterfall"] = plots.waterfall_png(wf)
    return figures


def _read_span(recording: Recording, channel: str, start_s: float, end_s: float):
    return recording.read(
        channel, recording.seconds_to_index(start_s), recording.seconds_to_index(end_s)
    )


def _steady_span(recording: Recording, channel: str, seg: SegmentFeatures, span_s: float):
    """``span_s`` of the channel from the first slip onset of the segment's steady part."""
    end = min(seg.start_s + span_s, recording.duration_s)
    return _read_span(recording, channel, seg.start_s, end)
