"""``groanmeter sweep``: motion-type and stick-slip frequency map over model parameters.

Parses options, runs :func:`groanmeter.sim.sweep.run_sweep`, prints the table
(or JSON) on stdout and writes the map figure and HDF5 data atomically.
"""

from __future__ import annotations

import logging
import math
import sys

import click

from groanmeter.cli.options import echo_json, json_option, progress_enabled
from groanmeter.errors import GroanmeterError

log = logging.getLogger("groanmeter.sweep")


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


def _assignments(ctx, param, values):
    out = {}
    for item in values:
        name, sep, text = item.partition("=")
        try:
            if not sep:
                raise ValueError(item)
            out[name.strip()] = float(text)
        except ValueError:
            raise click.BadParameter(f"{item!r} is not NAME=NUMBER") from None
    return out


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
        "  groanmeter sweep --vary stribeck.vs=0.01:0.2:0.01 --effect stribeck --set gamma=200"
    ),
)
@click.option(
    "--case",
    type=click.Choice(["I", "II", "constant"], case_sensitive=False),
    default="II",
    show_default=True,
    help="Brake normal force history: Case I release and re-apply, Case II fall and "
    "settle below the slip line (MODEL.md), or a constant force.",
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
    "(Case I: gamma N, beta 1/s, L s, eps; Case II: gamma N, tau s, beta 1/s, offset_n N; "
    "constant: force_n N) or EFFECT.PARAM (e.g. stribeck.vs).",
)
@click.option(
    "--param",
    "params",
    multiple=True,
    callback=_assignments,
    metavar="NAME=VALUE",
    help="Fix a model parameter for every point (default: the paper's; dt 600 N m s/rad "
    "for Case I, 200 for Case II).",
)
@click.option(
    "--set",
    "forcing",
    multiple=True,
    callback=_assignments,
    metavar="NAME=VALUE",
    help="Fix a forcing parameter for every point (e.g. gamma=200, tau=0.4).",
)
@click.option(
    "--effect",
    "effects",
    multiple=True,
    metavar="NAME[:K=V,..]",
    help="Add a physical effect to every point, e.g. stribeck:vs=0.05; repeatable.",
)
@click.option(
    "--duration",
    "duration_s",
    type=click.FloatRange(min=0, min_open=True),
    default=2.0,
    show_default=True,
    help="Simulated time per point (s); the motion type is read over the last 0.5 s, and "
    "Case II orbits need about 1.5 s to settle after the default 0.4 s fall.",
)
@click.option(
    "--fs",
    "fs_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=8000.0,
    show_default=True,
    help="Output sample rate (Hz). The fast solver locates transitions exactly at any rate.",
)
@click.option(
    "--solver",
    type=click.Choice(["fast", "paper-rk23", "paper-rk45"], case_sensitive=False),
    default="fast",
    show_default=True,
    help="Solver per point; the paper's RK solvers are ~100x slower.",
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
    help="HDF5 file of the grid, motion type codes, frequencies and transitions.",
)
@json_option
def command(
    case, grid, params, forcing, effects, duration_s, fs_hz, solver, jobs, output, data, as_json
):
    """Motion-type and stick-slip frequency map over one or two (or more) parameters.

    Every grid point is simulated and classified as stuck, steady sliding,
    stick-slip (with its stick phases per period) or irregular; stick-slip
    points get their frequency (Hz). Results go to stdout, progress to stderr.
    """
    from groanmeter.sim.sweep import SweepSpec, run_sweep

    spec = SweepSpec(
        case=case,
        params=params,
        forcing=forcing,
        effects=tuple(effects),
        duration_s=duration_s,
        fs_hz=fs_hz,
        solver=solver.lower(),
    )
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
    if output:
        from groanmeter.plots.sweep_map import plot_sweep_map

        plot_sweep_map(result, output)
        log.info("sweep: map written to %s", output)
    if data:
        result.write_hdf5(data)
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
    click.echo(
        f"{len(rows)} points in {result.wall_time_s:.2f} s with {result.jobs} job(s)", err=True
    )
