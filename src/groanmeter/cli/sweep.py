"""``groanmeter sweep``: motion-type and stick-slip frequency map over model parameters.

Parses options, runs :func:`groanmeter.sim.sweep.run_sweep`, prints the table
(or JSON) on stdout and writes the map figure and HDF5 data atomically.
"""

from __future__ import annotations

import logging
import math
import sys

import click

from groanmeter.cli.model_options import (
    effect_options,
    forcing_options,
    params_options,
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
    progress_enabled,
)
from groanmeter.errors import GroanmeterError
from groanmeter.io.atomic import atomic_outputs

log = logging.getLogger("groanmeter.sweep")

SWEEP_FS_HZ = 8000.0  # without --fs or a model file's fs_hz: enough to classify and time orbits


def _vary(ctx, param, values):
    from groanmeter.sim.sweep import parse_values

    grid = {}
    for item in values:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise click.BadParameter(f"{item!r} is not NAME=VALUES, e.g. gamma=20:600:30")
        try:
            grid[name.strip()] = parse_values(text)
        except GroanmeterError as exc:
            raise click.BadParameter(f"{name.strip()}: {exc}") from None
    return grid


def _jobs(ctx, param, value):
    if value is not None and value < 1:
        raise click.BadParameter(f"--jobs {value} must be >= 1")
    return value


@click.command(
    "sweep",
    epilog=(
        "Examples:\n\n"
        "  groanmeter sweep --case II --vary gamma=20:600:20 -o map.png\n\n"
        "  groanmeter sweep --case II --vary gamma=20:600:40 --vary tau=0.1,0.4 "
        "--data map.h5 --json\n\n"
        "  groanmeter sweep --case II --gamma 200 --vary stribeck.vs=0.01:0.2:0.01 "
        "--effect stribeck"
    ),
)
@click.option(
    "--vary",
    "grid",
    multiple=True,
    required=True,
    callback=_vary,
    metavar="NAME=START:STOP:STEP|V1,V2,..",
    help="A swept parameter and its values (STOP included when on the grid); repeat for a "
    "2-D map. NAME: a model parameter (mu_k, mu_s, kb, dt, ...), a forcing parameter "
    "(Case I: gamma N, beta 1/s, L s, delay_s s, eps, tau_s s; Case II: gamma N, tau s, "
    "beta 1/s, offset_n N; constant: force_n N) or EFFECT.PARAM (e.g. stribeck.vs).",
)
@params_options
@forcing_options
@effect_options
@click.option(
    "--fs",
    "fs_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Output sample rate (Hz). Default 8000, or the --params file's [simulation] fs_hz; "
    "the fast solver locates transitions exactly at any rate.",
)
@click.option(
    "--solver",
    type=click.Choice(["fast", "paper-rk23", "paper-rk45"], case_sensitive=False),
    default=None,
    help="Solver per point: fast (default, or the --params file's [simulation] solver); "
    "the paper's RK solvers are ~100x slower.",
)
@click.option(
    "--jobs",
    type=int,
    default=None,
    callback=_jobs,
    help="Worker processes (default: the CPU count).",
)
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Map figure (PNG/PDF/SVG).")
@click.option(
    "--data",
    type=click.Path(dir_okay=False),
    callback=HDF5_NAME,
    help="HDF5 file of the grid, motion type codes, frequencies and transitions.",
)
@json_option
def command(grid, fs_hz, solver, jobs, output, data, as_json, **model):
    """Motion-type and stick-slip frequency map over one or two (or more) parameters.

    Every grid point is simulated and classified as stuck, steady sliding,
    stick-slip (with its stick phases per period) or irregular; stick-slip
    points get their frequency (Hz). The model, forcing and effect options
    set the base every point starts from (as for ``simulate``; a swept
    --vary value overrides them; the slip line follows mu_s, rb and Td).
    Results go to stdout, progress to stderr.
    """
    from groanmeter.sim.sweep import SweepSpec, run_sweep

    if output and len(grid) > 2:
        raise click.BadParameter(
            f"a map figure shows 1 or 2 swept parameters, got {len(grid)}; use --data/--json",
            param_hint="-o/--output",
        )
    check_finite_options({**model, "fs_hz": fs_hz})
    for name, values in grid.items():
        bad = [v for v in values if not math.isfinite(v)]
        if bad:
            raise click.BadParameter(
                f"{name}={float(bad[0])!r} is not a finite number", param_hint="--vary"
            )
    check_command_outputs([data], figures=[output], inputs=model_inputs(model))
    if model.get("force_from"):
        raise GroanmeterError("--force-from: a measured force history cannot be swept; use --case")
    options = {**model, "fs_hz": fs_hz, "solver": solver}
    base, _ = spec_from_options(options, default_fs_hz=SWEEP_FS_HZ)
    if base.forcing is None:  # the paper's Case I sample event (and its dt, 600)
        base, _ = spec_from_options({**options, "case": "I"}, default_fs_hz=SWEEP_FS_HZ)
    spec = SweepSpec(base)
    check_simulation_size(spec.duration_s, base.fs_hz, base.substeps)
    total = math.prod(len(v) for v in grid.values())
    log.info("sweep: %d points, %s", total, ", ".join(f"{k} x{len(v)}" for k, v in grid.items()))
    if progress_enabled():
        with click.progressbar(length=total, label="sweep", file=sys.stderr) as bar:
            done = [0]

            def progress(n, _total):
                bar.update(n - done[0])
                done[0] = n

            result = run_sweep(spec, grid, jobs=jobs, progress=progress)
    else:
        step = max(1, total // 10)

        def progress(n, _total):
            if n == _total or n // step != (n - 1) // step:
                log.info("sweep: %d/%d points", n, _total)

        result = run_sweep(spec, grid, jobs=jobs, progress=progress)
    with atomic_outputs(output, data) as (map_tmp, data_tmp):  # both or neither
        if map_tmp:
            from groanmeter.plots.sweep_map import plot_sweep_map

            plot_sweep_map(result, map_tmp)
        if data_tmp:
            from groanmeter.io.simulation import write_sweep

            write_sweep(data_tmp, result)
    if output:
        log.info("sweep: map written to %s", output)
    if data:
        log.info("sweep: data written to %s", data)
    if as_json:
        echo_json(result.to_dict())
        return
    rows = result.points()
    names = result.names
    header = [*names, "motion", "freq Hz", "stick/period", "slips/s", "transitions"]
    click.echo("  ".join(f"{h:>14s}" for h in header))
    for row in rows:
        freq = row["frequency_hz"]
        cells = [f"{row[n]:14.6g}" for n in names] + [
            f"{row['motion']:>14s}",
            f"{freq:14.2f}" if math.isfinite(freq) else f"{'-':>14s}",
            f"{row['stick_phases_per_period'] or '-':>14}",
            f"{row['slip_rate_hz']:14.2f}",
            f"{row['transitions']:14d}",
        ]
        click.echo("  ".join(cells))
    log.info(
        "sweep: %d points in %.2f s with %d job(s)", len(rows), result.wall_time_s, result.jobs
    )
