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
    spec_from_options,
)
from groanmeter.cli.options import (
    HDF5_NAME,
    check_command_outputs,
    check_finite_options,
    check_simulation_size,
    echo_json,
    json_option,
    model_inputs,
)
from groanmeter.io.atomic import atomic_outputs
from groanmeter.io.soundfile_reader import sidecar_path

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


#: Points at which the forcing is sampled to check it never pushes the pads apart.
FORCE_CHECK_POINTS = 20001


def check_normal_force(system) -> None:
    """click.BadParameter when the normal force history goes negative (e.g. Case I with
    gamma above the slip line); the force is sampled at :data:`FORCE_CHECK_POINTS`."""
    import numpy as np

    t_s = np.linspace(0.0, system.duration_s, FORCE_CHECK_POINTS)
    force_n = np.asarray(system.forcing(t_s), dtype=float)
    lowest = int(np.argmin(force_n))
    if force_n[lowest] < 0:
        raise click.BadParameter(
            f"the normal force falls to {force_n[lowest]:.4g} N at {t_s[lowest]:.3g} s; a "
            f"normal force cannot be negative (slip line {system.params.slip_line_force_n:.4g} N)",
            param_hint="--gamma/--force/--force-from",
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
    callback=HDF5_NAME,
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
    reconstructed forcing (gamma 200 N, tau 0.4 s). A --params file written by
    fit or diagnose runs exactly its model: its forcing and [simulation]
    settings too (options given here override them). Prints the steady-orbit
    summary (a table, or --json); -o writes the recording for the analysis
    commands, e.g.

        groanmeter simulate --case I -o sim.h5 && groanmeter detect sim.h5
    """
    from groanmeter.model.spec import ForcingSpec
    from groanmeter.sim import simulate
    from groanmeter.sim.orbit import classify_motion, summarize

    check_finite_options(opts)
    wav_sidecar = None if not wav else sidecar_path(wav)
    check_command_outputs(
        [output, wav, wav_sidecar], figures=[plot_path], inputs=model_inputs(opts)
    )
    spec, _ = spec_from_options(opts)
    if spec.forcing is None:  # the paper's Case I sample event (and its dt, 600)
        spec, _ = spec_from_options({**opts, "case": "I"})
    if wav and (Path(wav).suffix.lower() != ".wav" or spec.fs_hz != round(spec.fs_hz)):
        raise click.BadParameter(
            f"{wav}: needs a .wav name and a whole-number --fs (got {spec.fs_hz:g} Hz)",
            param_hint="--wav",
        )
    if spec.substeps != 1 and spec.solver != "fast":
        raise click.BadParameter("--substeps applies to --solver fast only")
    system = spec.system()
    check_simulation_size(system.duration_s, spec.fs_hz, spec.substeps)
    check_normal_force(system)
    kwargs = {"substeps": spec.substeps} if spec.solver == "fast" else {}
    log.info(
        "simulating %.3g s at %g Hz with the %s solver (forcing %s)",
        system.duration_s,
        spec.fs_hz,
        spec.solver,
        spec.forcing.kind if isinstance(spec.forcing, ForcingSpec) else "-",
    )
    result = simulate(system, fs_hz=spec.fs_hz, solver=spec.solver, **kwargs)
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
        model=spec.describe(),
    )
    with atomic_outputs(output, wav, wav_sidecar, plot_path) as temps:  # all or none
        h5_tmp, wav_tmp, side_tmp, plot_tmp = temps
        if h5_tmp:
            from groanmeter.io.simulation import write_simulation

            write_simulation(h5_tmp, result)
        if wav_tmp:
            from groanmeter.io.soundfile_reader import write_soundfile

            channels = list(result.CHANNELS)
            write_soundfile(
                wav_tmp, result.channel_data(), result.fs_hz, channels, "FLOAT", sidecar=side_tmp
            )
        if plot_tmp:
            from groanmeter.plots.simulation import plot_simulation

            plot_simulation(result, plot_tmp)
    written = [p for p in (output, wav, plot_path) if p]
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
