"""``groanmeter synth``: a measured-like recording with a hidden physical effect."""

from __future__ import annotations

import logging

import click

from groanmeter.cli.model_options import effect_options, effects_from_options
from groanmeter.cli.options import echo_json, json_option

log = logging.getLogger(__name__)


@click.command("synth")
@effect_options
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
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
    "--force-channel",
    is_flag=True,
    help="Add a normal_force channel (N): the commanded force as a line-pressure sensor sees it.",
)
@click.option(
    "--fs",
    "fs_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=48000.0,
    show_default=True,
    help="Sample rate, Hz.",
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
    force_channel,
    fs_hz,
    subtype,
    output,
    as_json,
):
    """Write a measured-like recording (strut, caliper, wheel_arch, driver_ear) with the
    model's effects hidden in it; the truth goes to OUTPUT.truth.json, not the sidecar."""
    from groanmeter.io.outputs import check_outputs
    from groanmeter.io.soundfile_reader import sidecar_path
    from groanmeter.synth import truth_path, write_synth

    if not output.lower().endswith((".wav", ".flac")):
        raise click.BadParameter(f"{output!r} must end in .wav or .flac", param_hint="-o")
    check_outputs(
        [output, sidecar_path(output), truth_path(output)], inputs=list(effect_files or ())
    )
    effects = effects_from_options({"effect_specs": effect_specs, "effect_files": effect_files})
    log.info(
        "synthesizing %d events, %g s, seed %d, effects %s",
        n_events,
        duration_s,
        seed,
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
        fs_hz=fs_hz,
    )
    summary = {
        "output": output,
        "truth": str(truth_path(output)),
        "seed": seed,
        "effects": truth["effects"],
        "events": [
            {
                "start_s": e["start_s"],
                "end_s": e["end_s"],
                "kind": e["forcing"]["release"]["kind"],
                "groan_onset_s": e["groan_onset_s"],
                "groan_end_s": e["groan_end_s"],
            }
            for e in truth["events"]
        ],
    }
    if as_json:
        echo_json(summary)
        return
    click.echo(
        f"wrote {output} ({len(truth['events'])} events, seed {seed}); truth in {summary['truth']}"
    )
    for e in summary["events"]:
        click.echo(f"  {e['start_s']:7.3f}-{e['end_s']:7.3f} s  {e['kind']}")
