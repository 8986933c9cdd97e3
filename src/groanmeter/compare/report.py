"""The reports of ``compare`` and ``diagnose``: one HTML page, its JSON twin, its PNGs.

:func:`write_comparison` writes ``<name>.html`` (self-contained: figures
inline), ``<name>.json`` (every number of the comparison) and
``<name>_<figure>.png`` beside it; :func:`write_diagnosis` writes
``<name>.html`` and ``<name>.json``. Pages are built with
:class:`groanmeter.htmlreport.HtmlReport` and figures drawn by
:mod:`groanmeter.plots.compare` from arrays handed to it; every file is
written atomically after everything was computed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groanmeter.compare.comparison import Comparison
from groanmeter.compare.features import FEATURE_RATE_HZ, SegmentFeatures
from groanmeter.htmlreport import HtmlReport, write_json
from groanmeter.io.atomic import atomic_path
from groanmeter.io.recording import Recording

#: Length of the time histories shown from the first steady slip onset, s.
TIME_SPAN_S = 0.25
#: Scalar features of the features table, with their unit.
TABLE_FEATURES = {
    "frequency_hz": "Hz",
    "spectral_frequency_hz": "Hz",
    "stick_s": "s",
    "slip_s": "s",
    "slip_fraction": "-",
    "breakaway_share": "-",
    "crest_factor": "-",
    "jitter": "-",
    "spread": "-",
    "Q1": "g",
    "Q2": "g^2",
    "Q3": "s",
    "sqrt_Q4": "g s^0.5",
}


def output_paths(path: str | Path) -> dict[str, Path]:
    """The files a report named ``path`` writes: ``html`` and ``json`` (``<stem>.json``)."""
    path = Path(path)
    return {"html": path, "json": path.with_suffix(".json")}


# -- compare ---------------------------------------------------------------------------
def comparison_figures(comparison: Comparison, measured: Recording) -> dict[str, bytes]:
    """The figures of a comparison: the pooled cycles and spectra, and per compared event
    its cycle and time history against the model."""
    from groanmeter.plots import compare as plots

    c = comparison
    d = c.pooled
    m = c.measured.overall
    figures = {
        "cycle": plots.cycle_png(
            d.cycle_phase,
            d.measured_cycle,
            [("model (aligned)", d.simulated_cycle)],
            measured_std=m.cycle_std / m.cycle_rms if m.cycle_rms > 0 else None,
            slip_fraction=m.slip_fraction,
            title=f"pooled events: measured {m.frequency_hz:.1f} Hz ({m.n_cycles} cycles), "
            f"model {c.simulated.overall.frequency_hz:.1f} Hz; cycle residual "
            f"{100 * d.cycle_residual:.1f} %",
        )
    }
    lead = next((e for e in c.events if e.in_overall and e.measured is not None), None)
    model_seg = next((s for s in c.simulated.events if s.spectrum is not None), None)
    spectra = []
    if lead is not None and lead.measured.spectrum is not None:
        spectra.append((f"measured {lead.label}", *_spectrum(lead.measured)))
    if model_seg is not None:
        spectra.append(("model", *_spectrum(model_seg)))
    figures["spectra"] = plots.spectra_png(
        spectra,
        m.band_centre_hz,
        [("measured (pooled)", m.band_share), ("model", _bands_on(m, c.simulated.overall))],
        unit=c.measured.unit,
        title=f"spectra of the steady parts (Hann over <= 2 s at {FEATURE_RATE_HZ} Hz: "
        f"resolution about {_resolution_hz(lead):.2g} Hz) and 10 Hz band shares",
    )
    for e in c.events:
        if e.discrepancy is None or e.measured is None or e.simulated is None:
            continue
        key = e.label.replace(" ", "_")
        ed = e.discrepancy
        figures[f"{key}_cycle"] = plots.cycle_png(
            ed.cycle_phase,
            ed.measured_cycle,
            [("model (aligned)", ed.simulated_cycle)],
            slip_fraction=e.measured.slip_fraction,
            title=f"{e.label}: E = {ed.error:.3g}, measured {e.measured.frequency_hz:.1f} Hz, "
            f"model {e.simulated.frequency_hz:.1f} Hz",
        )
        traces = [(f"measured {e.label}", *_steady_span(measured, c.channel, e.measured))]
        model_recording = e.run.recording if e.run is not None else c.simulated_recording
        if model_recording is not None:
            traces.append(("model", *_steady_span(model_recording, "caliper", e.simulated)))
        figures[f"{key}_time"] = plots.time_histories_png(
            traces, unit=c.measured.unit, title=f"{e.label} and the model, from a slip onset"
        )
    return figures


def _spectrum(segment: SegmentFeatures) -> tuple[np.ndarray, np.ndarray]:
    return segment.spectrum.freqs_hz, segment.spectrum.amplitude


def _resolution_hz(event) -> float:
    """The frequency resolution of an event's feature spectrum (1 / its length), Hz."""
    if event is None or event.measured is None or event.measured.spectrum is None:
        return float("nan")
    spectrum = event.measured.spectrum
    return spectrum.fs_hz / spectrum.n_samples


def _bands_on(measured: SegmentFeatures, simulated: SegmentFeatures) -> np.ndarray:
    return np.interp(measured.band_centre_hz, simulated.band_centre_hz, simulated.band_share)


def _steady_span(recording: Recording, channel: str, seg: SegmentFeatures):
    """``(x, fs_hz)``: :data:`TIME_SPAN_S` of the channel from the segment's first steady
    slip onset."""
    start = recording.seconds_to_index(max(seg.start_s, 0.0))
    stop = recording.seconds_to_index(min(seg.start_s + TIME_SPAN_S, recording.duration_s))
    return recording.read(channel, start, stop), recording.sample_rate_hz


def comparison_page(comparison: Comparison, figures: dict[str, bytes]) -> HtmlReport:
    """The HTML page of a comparison."""
    c = comparison
    page = HtmlReport("groanmeter compare: model vs measurement")
    page.paragraph(f"Measured: {c.source}, channel {c.channel}. Mode: {c.mode}.")
    if c.spec is not None:
        page.paragraph(f"Model: {_model_words(c)}")
    for note in c.notes:
        page.paragraph(note)
    page.heading(f"Overall error E = {c.error:.4g}")
    page.paragraph(f"E is the {c.error_text}.")
    page.heading("Every event", 3)
    page.table(
        ["event", "kind", "start (s)", "end (s)", "E", "measured f (Hz)", "model f (Hz)",
         "worst", "in E", "note"],
        [
            [e.label, e.kind, e.start_s, e.end_s, e.error,
             None if e.measured is None else e.measured.frequency_hz,
             None if e.simulated is None else e.simulated.frequency_hz,
             ", ".join(e.discrepancy.worst[:2]) if e.discrepancy is not None else "",
             e.in_overall, e.reason]
            for e in c.events
        ],
        left=(0, 1, 7, 9),
        row_classes=["" if e.compared else "off" for e in c.events],
    )  # fmt: skip
    page.heading("Where it fails (pooled events)", 3)
    page.bullets(c.pooled.where_it_fails())
    page.heading("Features (pooled events)", 3)
    page.table(["feature", "unit", "measured", "model", "e", "weight", "share of E^2"],
               _feature_rows(c), left=(0,))  # fmt: skip
    m, s = c.measured.overall.order_ratios, c.simulated.overall.order_ratios
    page.table(
        ["order amplitude / order 1", *[str(k + 1) for k in range(m.size)]],
        [["measured", *m.tolist()], ["model", *s.tolist()]],
    )
    for name, png in figures.items():
        page.figure(png, name.replace("_", " "))
    return page


def _feature_rows(c: Comparison) -> list[list]:
    d = c.pooled
    ms, ss = c.measured.overall.scalars(), c.simulated.overall.scalars()
    rows = []
    for name, unit in TABLE_FEATURES.items():
        comp = d.components.get(name)
        rows.append(
            [name, unit, ms.get(name), ss.get(name), None if comp is None else comp.error,
             None if comp is None else comp.weight,
             None if comp is None else 100 * comp.share]
        )  # fmt: skip
    for name in ("cycle", "band_share", "order_ratios"):
        comp = d.components.get(name)
        if comp is not None:
            rows.append([name, "-", None, None, comp.error, comp.weight, 100 * comp.share])
    rows.append(["pooled E", "-", None, None, d.error, None, 100.0])
    rows.append(
        ["sensor gain implied (measured / model RMS)", "-", None, None, d.gain_ratio, None, None]
    )
    return rows


def _model_words(c: Comparison) -> str:
    spec = c.spec
    effects = ", ".join(repr(e) for e in spec.effects) or "no effects"
    forcing = "each event's measured force" if c.mode == "measured" else spec.forcing.describe()
    return (
        f"mu_s {spec.params.mu_s:.4g}, mu_k {spec.params.mu_k:.4g}, kb {spec.params.kb:.5g}, "
        f"kt {spec.params.kt:.5g}, dt {spec.params.dt:.4g}; {effects}; forcing {forcing}; "
        f"{spec.solver} solver at {spec.fs_hz:g} Hz"
    )


def write_comparison(
    path: str | Path, comparison: Comparison, measured: Recording, *, figures: bool = True
) -> dict[str, Path]:
    """Write the comparison's HTML, JSON and PNGs (module docstring); returns what was
    written (``html``, ``json``, ``png:<name>``)."""
    drawn = comparison_figures(comparison, measured) if figures else {}
    page = comparison_page(comparison, drawn)
    paths = output_paths(path)
    payload = {
        **comparison.to_dict(),
        "measured_features": comparison.measured.to_dict(),
        "simulated_features": comparison.simulated.to_dict(),
        "discrepancy": comparison.pooled.to_dict(),
        "figures": [f"{paths['html'].stem}_{name}.png" for name in drawn],
    }
    written: dict[str, Path] = {}
    for name, png in drawn.items():
        target = paths["html"].with_name(f"{paths['html'].stem}_{name}.png")
        with atomic_path(target) as tmp:
            tmp.write_bytes(png)
        written[f"png:{name}"] = target
    written["json"] = write_json(paths["json"], payload)
    written["html"] = page.write(paths["html"])
    return written


# -- diagnose --------------------------------------------------------------------------
def diagnosis_page(diagnosis) -> HtmlReport:
    """The HTML page of a diagnosis (:class:`groanmeter.compare.diagnose.Diagnosis`)."""
    from groanmeter.plots import compare as plots

    dg = diagnosis
    b = dg.baseline
    page = HtmlReport("groanmeter diagnose: which effect is the model missing?")
    force = "" if not dg.has_force else f", with the {dg.brake.describe()}"
    page.paragraph(f"Recording {dg.source}, channel {dg.channel}{force}.")
    page.paragraph(f"Verdict: {dg.verdict}", css="big")
    page.paragraph(f"Error along the selection: {dg.path}.")
    page.paragraph(dg.reason)
    if dg.residual_signature is not None:
        page.heading("Residual signature: where and how the last baseline fails")
        page.bullets(dg.residual_signature.lines())
    page.heading("Baseline (calibration only)")
    values = ", ".join(f"{k} = {v:.4g}" for k, v in b.values.items())
    fixed = f"; known (not calibrated): {', '.join(dg.fixed)}" if dg.fixed else ""
    page.paragraph(
        f"Calibrated {', '.join(dg.free)}: error {b.error_before:.4f} -> {b.error:.4f} "
        f"({values}){fixed}; noise floor {dg.settings.noise_floor:g}; {dg.n_eff} independent "
        "observations for the criterion." + (f" {dg.refit_note}." if dg.refit_note else "")
    )
    page.bullets(b.discrepancy.where_it_fails())
    d = b.discrepancy
    curves = [("baseline (calibrated)", d.simulated_cycle)]
    tested = [c for c in dg.candidates if c.evaluation is not None and c.score is not None]
    if tested:
        best = min(tested, key=lambda c: c.score)
        curves.append((f"with {best.effect} (fitted)", best.evaluation.pooled.simulated_cycle))
    m = dg.measured.overall
    page.figure(
        plots.cycle_png(d.cycle_phase, d.measured_cycle, curves, slip_fraction=m.slip_fraction,
                        title="phase-averaged cycle: measured, baseline, best candidate"),
        "phase-averaged cycles",
    )  # fmt: skip
    s = dg.settings
    for k, r in enumerate(dg.rounds[1:], start=2):
        effects = ", ".join(e.name for e in r.baseline.spec.effects)
        page.heading(f"Round {k}: on top of {effects} (error {r.baseline.error:.4g})", 3)
        page.table(
            ["effect", "error", "score", "explains"],
            [[c.effect, c.error, c.score, c.explains] for c in r.candidates if c.score is not None],
            row_classes=["hit" if c.explains else "" for c in r.candidates if c.score is not None],
        )
    page.heading("Candidates (round 1, on the calibrated paper model)")
    page.paragraph(
        f"score = BIC(candidate) - BIC(baseline); an effect explains the discrepancy when its "
        f"score is below -{s.score_margin:g} (force timing: -{s.timing_margin:g}) and it "
        f"removes at least {100 * s.min_reduction:.0f} % of the baseline error "
        f"({100 * s.floor_reduction:.0f} % when the baseline is already within the noise floor "
        f"{s.noise_floor:g})."
    )
    page.table(
        ["effect", "test", "error", "score", "fitted", "what it addresses; do the data show it"],
        [
            [c.effect, c.tested if c.identifiable else "not identifiable", c.error, c.score,
             ", ".join(f"{k}={v:.4g}" for k, v in c.params.items() if not isinstance(v, dict)),
             c.note]
            for c in dg.candidates
        ],
        left=(0, 1, 4, 5),
        row_classes=["hit" if c.explains else "" for c in dg.candidates],
    )  # fmt: skip
    page.heading("Every event", 3)
    page.table(
        ["event", "kind", "start (s)", "end (s)", "compared", "note"],
        [
            [a.label, a.kind, a.start_s, a.end_s, a.compared, a.reason]
            for a in dg.measured.accounting
        ],
        left=(0, 1, 5),
    )
    return page


def write_diagnosis(path: str | Path, diagnosis) -> dict[str, Path]:
    """Write the diagnosis's HTML and JSON (``<stem>.json``)."""
    page = diagnosis_page(diagnosis)
    paths = output_paths(path)
    return {
        "json": write_json(paths["json"], diagnosis.to_dict()),
        "html": page.write(paths["html"]),
    }
