"""``groanmeter simulate``: run the 4-DOF stick-slip model and write a recording.

The CLI parses and prints only; the model comes from
:mod:`groanmeter.cli.model_options`, the run from :func:`groanmeter.sim.simulate`,
the summary from :mod:`groanmeter.sim.orbit`.
"""

from __future__ import annotations

import logging
from pathlib import Path

import click

from groanmeter.cli.model_options import (
    effect_options,
    forcing_options,
    params_options,
    solver_options,
    system_from_options,
)
from groanmeter.cli.options import echo_json, json_option

log = logging.getLogger(__name__)

#: Summary rows of the human table: key, label, unit, format.
ROWS = (
    ("motion_type", "motion type", "", "{}"),
    ("n_transitions", "transitions", "", "{}"),
    ("first_slip_s", "first slip", "s", "{:.5f}"),
    ("first_stick_s", "first re-stick", "s", "{:.5f}"),
    ("steady_sticking_s", "steady sticking", "s", "{:.5f}"),
    ("steady_slipping_s", "steady slipping", "s", "{:.5f}"),
    ("stick_slip_period_s", "stick-slip period", "s", "{:.5f}"),
    ("stick_slip_frequency_hz", "stick-slip frequency", "Hz", "{:.2f}"),
    ("stick_phases_per_period", "stick phases per period", "", "{}"),
    ("stick_slip_end_s", "end of stick-slip", "s", "{:.4f}"),
    ("peak_rotor_g", "peak rotor accel.", "g", "{:.3f}"),
    ("peak_caliper_g", "peak caliper accel.", "g", "{:.3f}"),
    ("steady_peak_rotor_g", "steady-orbit rotor peak", "g", "{:.3f}"),
    ("steady_peak_caliper_g", "steady-orbit caliper peak", "g", "{:.3f}"),
    ("solver", "solver", "", "{}"),
    ("wall_time_s", "wall time", "s", "{:.3f}"),
    ("kernel_setup_s", "kernel compile/load", "s", "{:.2f}"),
)


@click.command("simulate")
@forcing_options
@params_options
@effect_options
@solver_options
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="HDF5 recording to write (channels caliper and rotor in g, normal_force, "
    "slip_velocity; states, transition log and model as attributes).",
)
@click.option(
    "--wav",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the channels as a 32-bit float WAV plus JSON sidecar (needs a "
    "whole-number --fs).",
)
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Time-history figure (Fn, slip velocity, rotor and caliper accel. in g, "
    "sticking shaded; paper Figs. 22-25), format from the suffix.",
)
@click.option(
    "--window",
    "window_s",
    type=click.FloatRange(min=0, min_open=True),
    default=0.5,
    show_default=True,
    help="Final window for the motion type, s.",
)
@json_option
def command(output, wav, plot_path, window_s, as_json, **opts):
    """Simulate the paper's 4-DOF brake stick-slip model (eqs. 3-17).

    Default: the paper's Case I sample event (gamma 300 N, beta 50 1/s,
    L 2 s, dt 600 N m s/rad), 2.5 s at 48 kHz. Case II uses dt = 200 and its
    reconstructed forcing (gamma 200 N, tau 0.4 s). Prints the steady-orbit
    summary (a table, or --json); -o writes the recording for the analysis
    commands, e.g.

        groanmeter simulate --case I -o sim.h5 && groanmeter detect sim.h5
    """
    from groanmeter.sim import simulate
    from groanmeter.sim.orbit import classify_motion, summarize

    if wav and (Path(wav).suffix.lower() != ".wav" or opts["fs_hz"] != round(opts["fs_hz"])):
        raise click.BadParameter(
            f"{wav}: needs a .wav name and a whole-number --fs (got {opts['fs_hz']:g} Hz)",
            param_hint="--wav",
        )
    if plot_path:
        from groanmeter.plots.figure import check_figure_path

        check_figure_path(plot_path)  # before the run, not after it
    system = system_from_options(opts)
    kwargs = {"substeps": opts["substeps"]} if opts["solver"].lower() == "fast" else {}
    if opts["substeps"] != 1 and not kwargs:
        raise click.BadParameter("--substeps applies to --solver fast only")
    log.info(
        "simulating %.3g s at %g Hz with the %s solver",
        system.duration_s,
        opts["fs_hz"],
        opts["solver"],
    )
    result = simulate(system, fs_hz=opts["fs_hz"], solver=opts["solver"].lower(), **kwargs)
    summary = summarize(result)
    motion = classify_motion(result, window_s=min(window_s, system.duration_s))
    summary.update(
        motion_type=motion["type"],
        motion=motion,
        solver=result.solver,
        wall_time_s=result.wall_time_s,
        kernel_setup_s=result.quality.get("kernel_setup_s"),
        fs_hz=result.fs_hz,
        duration_s=system.duration_s,
        quality=result.quality,
        model=system.describe(),
    )
    written = []
    if output:
        from groanmeter.io.simulation import write_simulation

        write_simulation(output, result)
        written.append(output)
    if wav:
        from groanmeter.io.soundfile_reader import write_soundfile

        write_soundfile(wav, result.channel_data(), result.fs_hz, list(result.CHANNELS), "FLOAT")
        written.append(wav)
    if plot_path:
        from groanmeter.plots.simulation import plot_simulation

        plot_simulation(result, plot_path)
        written.append(plot_path)
    summary["outputs"] = written
    if as_json:
        echo_json(summary)
        return
    for key, label, unit, fmt in ROWS:
        value = summary.get(key)
        text = "-" if value is None else fmt.format(value)
        click.echo(f"{label:<26} {text:>12} {unit}".rstrip())
    for path in written:
        log.info("wrote %s", Path(path))
