"""``groanmeter synth``: a measured-like recording with a hidden physical effect."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.model_options import effect_options, spec_from_options
from groanmeter.cli.options import echo_json, json_option
from groanmeter.synth import VARIATIONS

log = logging.getLogger(__name__)


@click.command("synth")
@effect_options
@click.option(
    "--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed (>= 0)."
)
@click.option(
    "--events",
    "n_events",
    type=click.IntRange(min=1),
    default=4,
    show_default=True,
    help="Number of brake releases.",
)
@click.option(
    "--duration",
    "duration_s",
    type=click.FloatRange(min=0, min_open=True),
    default=15.0,
    show_default=True,
    help="Record length, s.",
)
@click.option(
    "--variation",
    type=click.Choice(VARIATIONS),
    default="vehicle",
    show_default=True,
    help="What is drawn: 'vehicle', everything a vehicle and rig vary (see above); "
    "'nominal', the narrow family diagnose was first tuned on (paper values with dt 200 "
    "perturbed a few %, fixed sensor paths, 48 kHz).",
)
@click.option(
    "--force-channel",
    is_flag=True,
    help="Add a normal_force channel (N): the commanded force as a line sensor sees it.",
)
@click.option(
    "--pressure-channel",
    is_flag=True,
    help="Add a brake_pressure channel (bar) instead; its N/bar gain is in the truth.",
)
@click.option(
    "--fs",
    "fs_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Sample rate, Hz [default: vehicle draws 48 kHz (70 %), 44.1, 24 or 16 kHz; "
    "nominal 48 kHz].",
)
@click.option(
    "--subtype",
    type=click.Choice(["FLOAT", "PCM_24", "PCM_16", "PCM_32"], case_sensitive=False),
    default="FLOAT",
    show_default=True,
    help="Sample format; integer PCM gets a per-channel scale in the sidecar.",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output .wav or .flac; the sidecar .json and the truth .truth.json go beside it.",
)
@json_option
def command(
    effect_specs,
    effect_files,
    seed,
    n_events,
    duration_s,
    variation,
    force_channel,
    pressure_channel,
    fs_hz,
    subtype,
    output,
    as_json,
):
    """Write a measured-like recording (strut, caliper, wheel_arch, driver_ear) with the
    model's effects hidden in it; the truth goes to OUTPUT.truth.json, not the sidecar.

    \b
    --variation vehicle (default) draws, uniformly:
      model: mu_s 0.5-0.7, mu_k/mu_s 0.6-0.75, kb kd kt +-15 %, cb cd ct +-25 %,
        dt 150-700 N m s/rad, Td +-10 % (around the paper's values);
      releases: Case I-like (gamma 150-350 N, beta 20-70 1/s, L 0.6-2 s),
        Case II-like (a fall to 20-350 N below the slip line in 0.1-0.6 s) or
        driver-like (a smoothed random walk below the slip line), each redrawn
        until it groans (>= 15 stick-slip cycles; redraws in the truth);
      rig: gain 0.8-1.2 per channel; caliper mounted resonance 2-8 kHz, Q 10-30;
        strut modes (1-2) 80-400 Hz, Q 3-15; microphone band-passes and acoustic
        resonances; anti-alias low-pass; idle 22-28 Hz with orders 2-4 and a
        slow wander; white/pink/brown noise; sample rate 48 kHz (70 %), 44.1,
        24 or 16 kHz; brake sensor gain +-3 %, noise, 10-30 ms lag.
    """
    from groanmeter.io.outputs import check_outputs
    from groanmeter.io.soundfile_reader import sidecar_path
    from groanmeter.synth import truth_path, write_synth

    if not output.lower().endswith((".wav", ".flac")):
        raise click.BadParameter(f"{output!r} must end in .wav or .flac", param_hint="-o")
    if force_channel and pressure_channel:
        raise click.UsageError("--force-channel and --pressure-channel exclude each other")
    check_outputs(
        [output, sidecar_path(output), truth_path(output)], inputs=list(effect_files or ())
    )
    spec, _ = spec_from_options(
        {"effect_specs": effect_specs, "effect_files": effect_files}, forcing=False
    )
    effects = list(spec.effects)
    log.info(
        "synthesizing %d events, %g s, seed %d, variation %s, effects %s",
        n_events,
        duration_s,
        seed,
        variation,
        effects or "none",
    )
    truth = write_synth(
        output,
        subtype=subtype,
        effects=effects,
        seed=seed,
        n_events=n_events,
        duration_s=duration_s,
        force_channel=force_channel,
        pressure_channel=pressure_channel,
        fs_hz=fs_hz,
        variation=variation,
    )
    summary = {
        "output": output,
        "truth": str(truth_path(output)),
        "seed": seed,
        "variation": variation,
        "sample_rate_hz": truth["sample_rate_hz"],
        "redraws": truth["redraws"],
        "effects": truth["effects"],
        "events": [
            {
                "start_s": e["start_s"],
                "end_s": e["end_s"],
                "kind": e["forcing"]["release"]["kind"],
                "groan_onset_s": e["groan_onset_s"],
                "groan_end_s": e["groan_end_s"],
                "n_cycles": e["n_cycles"],
            }
            for e in truth["events"]
        ],
    }
    if as_json:
        echo_json(summary)
        return
    click.echo(
        f"wrote {output} ({len(truth['events'])} events, seed {seed}, {variation}, "
        f"{truth['sample_rate_hz']:g} Hz, {truth['redraws']} releases redrawn); "
        f"truth in {summary['truth']}"
    )
    for e in summary["events"]:
        click.echo(
            f"  {e['start_s']:7.3f}-{e['end_s']:7.3f} s  {e['kind']}, {e['n_cycles']} cycles"
        )
