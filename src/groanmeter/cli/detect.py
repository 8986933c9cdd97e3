"""``groanmeter detect``: creak and groan events per channel (significant spikes)."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import click

from groanmeter.analysis import events as ev
from groanmeter.cli.options import CSV_NAME, band_option, echo_json, json_option
from groanmeter.io import open_recording
from groanmeter.io.atomic import atomic_path
from groanmeter.io.outputs import check_outputs

log = logging.getLogger(__name__)

#: Columns of ``detect --csv``: the event fields and the channel's unit.
EVENT_COLUMNS = (*ev.EVENT_FIELDS, "unit")


def parse_per_channel(values: tuple[str, ...], what: str) -> float | dict[str, float] | None:
    """``("0.5",)`` -> 0.5; ``("strut=0.25", "caliper=0.5")`` -> {name: value}."""
    if not values:
        return None
    plain: list[float] = []
    named: dict[str, float] = {}
    for text in values:
        name, sep, number = text.rpartition("=")
        try:
            value = float(number)
        except ValueError:
            raise click.BadParameter(f"{what} {text!r} is not VALUE or NAME=VALUE") from None
        if not value > 0:
            raise click.BadParameter(f"{what} {text!r} must be > 0")
        if sep:
            named[name.strip()] = value
        else:
            plain.append(value)
    if plain and (named or len(plain) > 1):
        raise click.BadParameter(f"give one {what} VALUE for all channels, or NAME=VALUE each")
    return plain[0] if plain else named


def check_named_channels(values, names: list[str], flag: str) -> None:
    """click.BadParameter when NAME=VALUE names a channel not detected on (a typo is
    otherwise silently ignored)."""
    if not isinstance(values, dict):
        return
    known = {n.lower() for n in names}
    unknown = [k for k in values if k.lower() not in known]
    if unknown:
        raise click.BadParameter(
            f"{unknown[0]!r} is not a channel detected on (channels: {', '.join(names) or 'none'})",
            param_hint=flag,
        )


def _cutoff_cb(ctx, param, value):
    return parse_per_channel(value, "cutoff")


def _ref_cb(ctx, param, value):
    return parse_per_channel(value, "reference range")


def _positive(ctx, param, value):
    if value is not None and not value > 0:
        raise click.BadParameter(f"{value!r} must be > 0")
    return value


def _duration_text(seconds: float) -> str:
    """``36000`` -> ``"10 h"``, ``600`` -> ``"10 min"``, ``30`` -> ``"30 s"``."""
    if seconds >= 3600:
        return f"{seconds / 3600:g} h"
    return f"{seconds / 60:g} min" if seconds >= 60 else f"{seconds:g} s"


def format_table(detection: ev.Detection, label: str) -> str:
    """The human-readable report: channel settings, then one line per event."""
    kinds = [e.kind for e in detection.events]
    lines = [
        f"{label}: {detection.sample_rate_hz:g} Hz, {detection.duration_s:.3f} s; "
        f"{len(kinds)} events ({kinds.count('groan')} groan, {kinds.count('creak')} creak)",
        "",
        f"{'channel':<12} {'unit':<4} {'cutoff':>9} {'ref p-p':>9} {'noise pk':>9} "
        f"{'guard':>9} {'events':>6}  cutoff from",
    ]
    fraction = detection.settings.get("cutoff_fraction", ev.CUTOFF_FRACTION)
    interval_s = detection.settings.get("false_alarm_interval_s", ev.FALSE_ALARM_INTERVAL_S)
    interval = _duration_text(interval_s)
    for c in detection.channels:
        ref = "-" if c.reference_range is None else f"{c.reference_range:.4g}"
        floor = "-" if c.noise_floor is None else f"{c.noise_floor:.4g}"
        guard = "-" if c.noise_cutoff is None else f"{c.noise_cutoff:.4g}"
        source = c.cutoff_source
        if source.startswith("fraction"):
            source = f"{fraction:.3g} x {source.removeprefix('fraction of ')}"
        elif source == "noise-floor guard":
            source = f"noise guard (< 1 false alarm per {interval})"
        lines.append(
            f"{c.name:<12} {c.unit:<4} {c.cutoff:>9.4g} {ref:>9} {floor:>9} {guard:>9} "
            f"{c.n_events:>6}  {source}"
        )
    if any(c.noise_cutoff is not None for c in detection.channels):
        lines.append(
            "noise pk: typical largest |x| of a 50 ms background window; guard: the level "
            f"the background alone exceeds less than once per {interval} (fitted to this "
            "record's quiet windows)"
        )
    if not detection.events:
        lines += ["", "no events"]
        guarded = [c for c in detection.channels if c.cutoff_source == "noise-floor guard"]
        if guarded:
            c = guarded[0]
            lines.append(
                "The noise guard set the cutoff: nothing in the record stands out of its "
                "own background. Either it holds no groan (e.g. engine idle, noise), or "
                "it groans from start to end and has no quiet part to measure the "
                "background by. For the latter, give the cutoff, e.g. "
                f"--cutoff {fraction * c.reference_range:.3g} ({fraction:.3g} x the "
                f"{c.reference_range:.4g} {c.unit} reference range of {c.name!r}), "
                "or --reference-range."
            )
        return "\n".join(lines)
    units = {c.name: c.unit for c in detection.channels}
    width = max(12, *(len(e.channel) + 2 for e in detection.events))
    lines += [
        "",
        f"{'id':>3}  {'channel':<{width}} {'kind':<5} {'start s':>8} {'end s':>8} {'dur s':>7} "
        f"{'impulses':>8} {'rate Hz':>8} {'peak':>9}",
    ]

    def row(head: str, e: ev.Event, channel: str) -> str:
        rate = "-" if e.impulse_rate_hz is None else f"{e.impulse_rate_hz:.2f}"
        peak = f"{e.peak_abs:.4g} {units.get(e.lead.channel, '')}".strip()
        return (
            f"{head:>3}  {channel:<{width}} {e.kind:<5} {e.start_s:>8.4f} {e.end_s:>8.4f} "
            f"{e.duration_s:>7.4f} {e.n_impulses:>8} {rate:>8} {peak:>9}"
        )

    for e in detection.events:
        lines.append(row(str(e.id), e, e.channel))
        if len(e.detections) > 1:  # each channel's own window and impulses
            lines += [row("", d, "  " + d.channel) for d in e.detections]
    if any(len(e.detections) > 1 for e in detection.events):
        lines += [
            "",
            "An event seen on several channels is one id; its indented lines are each "
            "channel's detection (the event carries its lead: a groan, most impulses).",
        ]
    if detection.settings.get("band_hz") is None:
        lines += _microphone_rate_notes(detection)
    return "\n".join(lines)


#: A microphone's groan rate this far from its event's lead rate (relative) gets a note.
MIC_RATE_MISMATCH = 0.1


def _microphone_rate_notes(detection: ev.Detection) -> list[str]:
    """One line per microphone whose groans are rated off their events' lead channel.

    A raw microphone channel carries engine idle, whose firing peaks the impulse
    picker can take for the groan's (driver's ear at 25 Hz against 76 Hz on the
    accelerometers); a band-pass leaves the broadband stick-slip impulses.
    """
    notes = []
    for channel in detection.channels:
        if channel.quantity != "sound_pressure":
            continue
        off = [
            (e.id, d.impulse_rate_hz, e.impulse_rate_hz)
            for e in detection.events
            if e.kind == "groan" and e.lead.channel != channel.name and e.impulse_rate_hz
            for d in e.on(channel.name)
            if d.kind == "groan"
            and d.impulse_rate_hz
            and abs(d.impulse_rate_hz / e.impulse_rate_hz - 1) > MIC_RATE_MISMATCH
        ]
        if not off:
            continue
        ids = ", ".join(str(i) for i, _, _ in off)
        own = [r for _, r, _ in off]
        lead = [r for _, _, r in off]
        notes.append(
            f"note: {channel.name} rates groan {ids} at {min(own):.1f}-{max(own):.1f} Hz "
            f"against {min(lead):.1f}-{max(lead):.1f} Hz on the lead channel: a raw "
            "microphone often follows engine idle; --band 50-250 rates the stick-slip."
        )
    return [""] + notes if notes else []


def write_events_csv(path: Path, detection: ev.Detection) -> None:
    """One row per event and channel it was detected on (columns :data:`EVENT_COLUMNS`).

    Rows of one event share its ``id``; each holds that channel's detection.
    Written atomically.
    """
    units = {c.name: c.unit for c in detection.channels}
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(EVENT_COLUMNS)
            for e in detection.events:
                for d in e.detections or (e,):
                    row = d.to_dict()
                    row["unit"] = units.get(d.lead.channel, "")
                    writer.writerow(["" if row[k] is None else row[k] for k in EVENT_COLUMNS])


@click.command(name="detect")
@click.argument("recording", type=click.Path(dir_okay=True, path_type=Path))
@click.option(
    "--channel",
    "channels",
    multiple=True,
    metavar="NAME|INDEX",
    help="Channel to detect on (case-insensitive name or index); repeat for several. "
    "Default: every acceleration and sound_pressure channel.",
)
@click.option(
    "--cutoff",
    multiple=True,
    callback=_cutoff_cb,
    metavar="VALUE|NAME=VALUE",
    help="Spike threshold on |x| in the channel's physical unit (g, Pa), for all channels "
    "or per channel (repeat NAME=VALUE). Overrides --cutoff-fraction.",
)
@click.option(
    "--cutoff-fraction",
    type=float,
    default=ev.CUTOFF_FRACTION,
    show_default=True,
    callback=_positive,
    help="Cutoff as a fraction of the reference peak-to-peak range (paper: ~12.5 %).",
)
@click.option(
    "--reference-range",
    multiple=True,
    callback=_ref_cb,
    metavar="P2P|NAME=P2P",
    help="Reference (steady-groan) peak-to-peak range in physical units, e.g. "
    "strut=2.038 caliper=3.801 (paper Table 1). Default: found per channel as the "
    "robust maximum of 50 ms window ranges, with the cutoff kept at or above the "
    "noise guard (the level this record's background exceeds less than once per "
    f"{ev.FALSE_ALARM_INTERVAL_S / 3600:g} h).",
)
@click.option(
    "--max-gap",
    "max_gap_s",
    type=float,
    metavar="SECONDS",
    default=ev.MAX_GAP_S,
    show_default=True,
    callback=_positive,
    help="Spikes closer than this (s) belong to one event.",
)
@click.option(
    "--impulse-spacing",
    "impulse_spacing_s",
    type=float,
    metavar="SECONDS",
    default=ev.IMPULSE_SPACING_S,
    show_default=True,
    callback=_positive,
    help="Extrema closer than this (s) to an impulse are part of it (one impulse per "
    "stick-slip cycle; keep below the cycle period).",
)
@band_option
@json_option
@click.option(
    "--csv",
    "csv_path",
    type=click.Path(dir_okay=False, path_type=Path),
    callback=CSV_NAME,
    help="Also write the events as CSV to this file.",
)
def command(
    recording: Path,
    channels: tuple[str, ...],
    cutoff,
    cutoff_fraction: float,
    reference_range,
    max_gap_s: float,
    impulse_spacing_s: float,
    band: tuple[float, float] | None,
    as_json: bool,
    csv_path: Path | None,
) -> None:
    """Find creak and groan events in RECORDING (WAV/FLAC + sidecar, or HDF5).

    A significant spike is a sample with |x| above the cutoff; the cutoff is
    --cutoff, or --cutoff-fraction (0.125) times the reference peak-to-peak
    range (--reference-range, or found automatically: the 5th largest 50 ms
    window range, i.e. a range held for 0.25 s, never giving a cutoff below
    the noise guard: an extreme-value law fitted to the peaks of the
    record's quiet 50 ms windows gives the level its background alone
    exceeds less than once per 10 h, so engine idle and noise give no
    events). Spikes closer than --max-gap
    form one event, from its first to its last spike (the paper's Q3).
    Impulses are the extrema of one polarity, one per stick-slip cycle; a
    groan is a sustained train of them at a stable period (8 or more
    consecutive cycles, or runs of 2 or more covering 60 % of the event; a
    cycle may hold a second impulse) that is not a free decay (each smaller
    than the last), and its rate is the train's fundamental; anything else
    (one or two impulses and a decay) is a creak. An event seen on several
    channels is one event with one id (the id every command uses); the
    table lists each channel's detection under it.

    Microphones are dominated by engine idle below 50 Hz: use --band 50-250
    to detect on them.

    \b
    Examples:
      groanmeter detect data-samples/groan-run.wav
      groanmeter detect run.wav --reference-range strut=2.038 --reference-range caliper=3.801
      groanmeter detect run.wav --json | groanmeter metrics --band 50-250
    """
    check_outputs([csv_path], inputs=[recording])
    rec = open_recording(recording)
    with rec:
        names = [rec.channel(c).name for c in channels] or ev.default_channels(rec)
        rec.check_samples([c for c in rec.channel_names if c not in names])  # names: read below
        check_named_channels(cutoff, names, "--cutoff")
        check_named_channels(reference_range, names, "--reference-range")
        log.info("detecting on %s", rec)
        detection = ev.detect_events(
            rec,
            list(channels) or None,
            cutoff=cutoff,
            cutoff_fraction=cutoff_fraction,
            reference_range=reference_range,
            max_gap_s=max_gap_s,
            impulse_spacing_s=impulse_spacing_s,
            band_hz=band,
        )
    if csv_path is not None:
        write_events_csv(csv_path, detection)
        log.info("wrote %s", csv_path)
    if as_json:
        echo_json(detection.to_dict())
    else:
        click.echo(format_table(detection, str(recording)))
