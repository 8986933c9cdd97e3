"""The model-vs-measurement report: one self-contained HTML file, its PNGs and a JSON.

``write_report`` writes, beside each other,

- ``<name>.html``: tables and figures (embedded as base64 PNG: no external
  assets, no links to other files, so it can be mailed as it is);
- ``<name>_<figure>.png``: every figure as a file;
- ``report.json``: every number of the report (features of both sides,
  per-event and overall discrepancies, where the model fails, anything the
  caller adds under ``extra``).

The model is either one steady model against every event
(:func:`comparison_figures`) or, under the measured force, one simulation per
event (:func:`event_model_figures`, ``compare.measured_force``); the report
then states the forcing and how its overall error combines the events.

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


def _features_table(
    measured: Features,
    simulated: Features,
    discrepancy: Discrepancy,
    *,
    error_label: str = "overall error E",
) -> str:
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
        f"<tr><td class=l><b>{html.escape(error_label)}</b></td><td>-</td><td></td><td></td>"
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


def _mean_force_n(seg: SegmentFeatures) -> float | None:
    """Mean measured normal force over the steady part, N; None without a force."""
    if seg.force_n is None or seg.force_time_s is None:
        return None
    inside = (seg.force_time_s >= seg.start_s) & (seg.force_time_s < seg.end_s)
    return float(seg.force_n[inside].mean()) if inside.any() else None


def _events_table(
    per_event: Mapping[str, Discrepancy],
    measured: Features,
    *,
    models: Mapping[str, SegmentFeatures] | None = None,
    failures: Mapping[str, str] | None = None,
    failed_error: float | None = None,
) -> str:
    """One row per event; with ``models`` (one simulation per event) also the model's
    frequency, and a row for each event the model gave no steady stick-slip."""
    models, failures = dict(models or {}), dict(failures or {})
    with_force = any(seg.force_n is not None for seg in measured.events)
    head = "<th>f (Hz)</th>" + ("<th>model f (Hz)</th>" if models or failures else "")
    head += "<th>Fn mean (N)</th>" if with_force else ""
    rows = [
        "<tr><th class=l>event</th><th>steady part (s)</th><th>cycles</th>"
        f"{head}<th>E</th><th>cycle residual</th><th>worst</th><th>failing phase</th></tr>"
    ]
    for seg in measured.events:
        d = per_event.get(seg.label)
        failure = failures.get(seg.label)
        if d is None and failure is None:
            continue
        cells = f"<td>{seg.frequency_hz:.2f}</td>"
        if models or failures:
            model = models.get(seg.label)
            cells += f"<td>{_fmt(None if model is None else model.frequency_hz)}</td>"
        if with_force:
            cells += f"<td>{_fmt(_mean_force_n(seg))}</td>"
        if d is None:
            tail = (
                f"<td class=bad>{_fmt(failed_error)}</td><td>-</td>"
                f"<td class=l colspan=2>no steady stick-slip in the model: "
                f"{html.escape(failure)}</td>"
            )
        else:
            tail = (
                f"<td>{d.error:.4g}</td><td>{100 * d.cycle_residual:.1f} %</td>"
                f"<td class=l>{', '.join(d.worst[:2])}</td><td class=l>{d.failing_part}</td>"
            )
        rows.append(
            f"<tr><td class=l>{html.escape(seg.label)}</td>"
            f"<td>{seg.start_s:.3f}-{seg.end_s:.3f}</td><td>{seg.n_cycles}</td>{cells}{tail}</tr>"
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
    forcing: str | None = None,
    error: float | None = None,
    error_basis: str | None = None,
    models: Mapping[str, SegmentFeatures] | None = None,
    failures: Mapping[str, str] | None = None,
    failed_error: float | None = None,
) -> str:
    """The report's HTML text (figures inline as base64 PNG).

    ``forcing`` (e.g. ``"measured"``) is stated under the title. ``error``
    with ``error_basis`` (its definition in words) is the headline error when
    it is not the discrepancy's own (the events combined under the measured
    force); the features table then says it compares the pooled events.
    ``models``, ``failures`` and ``failed_error``: per-event simulations, see
    :func:`write_report`.
    """
    headline = discrepancy.error if error is None else error
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>measured: <code>{html.escape(measured.source)}</code>, channel "
        f"<code>{html.escape(measured.channel)}</code>; model: "
        f"<code>{html.escape(simulated.source)}</code></p>",
    ]
    if forcing is not None:
        parts.append(f"<p><b>Forcing: {html.escape(forcing)}</b></p>")
    for note in notes or []:
        parts.append(f"<p>{html.escape(note)}</p>")
    parts.append(f"<h2>Overall error E = {headline:.4g}</h2>")
    if error_basis:
        parts.append(f"<p>{html.escape(error_basis)}</p>")
    pooled = error is not None
    parts.append("<h3>Where it fails" + (" (pooled events)" if pooled else "") + "</h3><ul>")
    parts += [f"<li>{html.escape(line)}</li>" for line in discrepancy.where_it_fails()]
    parts.append("</ul><h3>Features" + (" (pooled events)" if pooled else "") + "</h3>")
    label = "E of the pooled features" if pooled else "overall error E"
    parts.append(_features_table(measured, simulated, discrepancy, error_label=label))
    parts.append(_orders_table(measured, simulated))
    if per_event or failures:
        each = (
            "each measured event vs the model under its own measured force"
            if models is not None or failures
            else "each measured event vs the model"
        )
        parts.append(f"<h3>Per event ({each})</h3>")
        parts.append(
            _events_table(
                per_event or {},
                measured,
                models=models,
                failures=failures,
                failed_error=failed_error,
            )
        )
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
    forcing: str | None = None,
    error: float | None = None,
    error_basis: str | None = None,
    models: Mapping[str, SegmentFeatures] | None = None,
    failures: Mapping[str, str] | None = None,
    failed_error: float | None = None,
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
    forcing : str, optional
        How the model was driven (``steady``, ``measured``...), stated in the report.
    error, error_basis : float and str, optional
        The headline error and its definition, when it is not
        ``discrepancy.error`` (events combined under the measured force;
        ``discrepancy`` is then the pooled events').
    models : dict event label -> SegmentFeatures, optional
        The model of each event when every event has its own simulation.
    failures : dict event label -> str, optional
        Events whose simulation gave no steady stick-slip, and why; shown with
        ``failed_error``.

    Returns
    -------
    dict
        ``html``, ``json`` and ``png:<figure>`` -> path written.
    """
    path = Path(path)
    figures = dict(figures or {})
    text = build_html(
        title,
        measured,
        simulated,
        discrepancy,
        figures,
        per_event=per_event,
        notes=notes,
        forcing=forcing,
        error=error,
        error_basis=error_basis,
        models=models,
        failures=failures,
        failed_error=failed_error,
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
    model = simulated.overall
    figures: dict[str, bytes] = {}
    for seg in measured.events:
        d = per_event.get(seg.label)
        if d is None:
            continue
        _event_figures(
            figures,
            measured_recording,
            measured,
            seg,
            d,
            (simulated_recording, simulated.channel, model),
            span_s=span_s,
            title=f"{seg.label} vs model: aligned at the first slip of the steady part",
        )
    wf = _waterfall_png(simulated_recording, simulated.channel, model, "model", unit=simulated.unit)
    if wf is not None:
        figures["model_waterfall"] = wf
    return figures


def event_model_figures(
    measured_recording: Recording,
    measured: Features,
    per_event: Mapping[str, Discrepancy],
    models: Mapping[str, tuple[Recording, SegmentFeatures, float]],
    *,
    span_s: float = TIME_SPAN_S,
) -> dict[str, bytes]:
    """The report's figures when each measured event has its own simulation.

    ``models``: event label -> (simulated recording, its features, the time of
    the simulation's start in the measured recording, s), e.g. the model under
    the event's measured force (``compare.measured_force``). Per event the
    figures of :func:`comparison_figures`, each against the event's own model,
    and that model's waterfall (``<event>_model_waterfall``, on the measured
    recording's time axis).
    """
    figures: dict[str, bytes] = {}
    for seg in measured.events:
        d, model = per_event.get(seg.label), models.get(seg.label)
        if d is None or model is None:
            continue
        recording, features, offset_s = model
        _event_figures(
            figures,
            measured_recording,
            measured,
            seg,
            d,
            (recording, "caliper", features),
            span_s=span_s,
            title=f"{seg.label} vs the model under its measured force: aligned at the first "
            "slip of the steady part",
        )
        wf = _waterfall_png(
            recording, "caliper", features, f"model of {seg.label}", offset_s=offset_s
        )
        if wf is not None:
            figures[f"{seg.label.replace(' ', '_')}_model_waterfall"] = wf
    return figures


def _event_figures(
    figures: dict[str, bytes],
    measured_recording: Recording,
    measured: Features,
    seg: SegmentFeatures,
    discrepancy: Discrepancy,
    model: tuple[Recording, str, SegmentFeatures],
    *,
    span_s: float,
    title: str,
) -> None:
    """Time histories, cycles, spectra and the measured waterfall of one event, into
    ``figures`` under ``<event>_<figure>``; ``model`` is (recording, channel, features)."""
    from groanmeter.plots import compare as plots

    sim_recording, sim_channel, sim_seg = model
    key = seg.label.replace(" ", "_")
    meas_x = _steady_span(measured_recording, measured.channel, seg, span_s)
    sim_x = _steady_span(sim_recording, sim_channel, sim_seg, span_s)
    figures[f"{key}_time"] = plots.time_histories_png(
        (meas_x, measured_recording.sample_rate_hz),
        (sim_x, sim_recording.sample_rate_hz),
        unit=measured.unit,
        title=title,
    )
    figures[f"{key}_cycle"] = plots.cycle_png(seg, sim_seg, discrepancy)
    figures[f"{key}_spectra"] = plots.spectra_png(seg, sim_seg)
    wf = _waterfall_png(
        measured_recording, measured.channel, seg, f"measured {seg.label}", unit=measured.unit
    )
    if wf is not None:
        figures[f"{key}_waterfall"] = wf


def _waterfall_png(
    recording: Recording,
    channel: str,
    seg: SegmentFeatures,
    name: str,
    *,
    unit: str = "g",
    offset_s: float = 0.0,
) -> bytes | None:
    """The waterfall of the segment's steady part (times shifted by ``offset_s``); None
    when it is shorter than :data:`WATERFALL_MIN_S`."""
    from groanmeter.analysis.waterfall import waterfall
    from groanmeter.plots import compare as plots

    x = _read_span(recording, channel, seg.start_s, seg.end_s)
    if x.size < WATERFALL_MIN_S * recording.sample_rate_hz:
        return None
    wf = waterfall(
        x, recording.sample_rate_hz, start_s=seg.start_s + offset_s, unit=unit, channel=name
    )
    return plots.waterfall_png(wf)


def _read_span(recording: Recording, channel: str, start_s: float, end_s: float):
    return recording.read(
        channel, recording.seconds_to_index(start_s), recording.seconds_to_index(end_s)
    )


def _steady_span(recording: Recording, channel: str, seg: SegmentFeatures, span_s: float):
    """``span_s`` of the channel from the first slip onset of the segment's steady part."""
    end = min(seg.start_s + span_s, recording.duration_s)
    return _read_span(recording, channel, seg.start_s, end)
