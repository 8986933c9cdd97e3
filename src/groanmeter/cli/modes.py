"""``groanmeter modes``: damped modes of the sticking and slipping phases (paper Table 3)."""

from __future__ import annotations

import dataclasses

import click

from groanmeter.cli.model_options import effect_options, params_options
from groanmeter.cli.options import echo_json, json_option

#: Table 3 of the paper is for the Case II vehicle damping.
TABLE3_DT = 200.0


@click.command("modes")
@params_options
@effect_options
@json_option
def command(as_json, **opts):
    """Damped frequencies (Hz), damping ratios and mode shapes of both phases.

    Sticking: r and b locked (eq. 14, coordinates d, r=b, t); slipping: the
    4-DOF system of eq. 3 (d, r, b, t). Extra DOFs of effects (e.g.
    caliper_mode) are included; state-dependent effects (stribeck,
    pad_viscous, backlash) are not part of the linear modes and are listed.
    The default dt is 200 N m s/rad, the paper's Table 3 (sticking 2.38,
    4.63, 54.6 Hz; slipping 0, 4.33, 34.7, 95.4 Hz); give --dt 600 for Case I.
    """
    from groanmeter.cli.model_options import spec_from_options
    from groanmeter.model.matrices import modes
    from groanmeter.model.spec import ForcingSpec

    spec, _ = spec_from_options(opts, forcing=False)
    if "dt" not in (opts.get("param_sets") or {}) and "dt" not in (opts.get("param_flags") or {}):
        if not opts.get("params_file"):
            spec = spec.with_values({"dt": TABLE3_DT})
    params = spec.params
    system = dataclasses.replace(
        spec, forcing=ForcingSpec.create("constant", force_n=0.0), duration_s=1.0
    ).system()
    phases = {
        "sticking": (system.stick_coordinates, modes(*system.stick_matrices())),
        "slipping": (system.coordinates, modes(system.J, system.C, system.K)),
    }
    payload = {
        "dt": params.dt,
        "not_included": [e.name for e in system.state_effects],
    }
    for phase, (coords, found) in phases.items():
        payload[phase] = [
            {
                "damped_frequency_hz": m.damped_frequency_hz,
                "natural_frequency_hz": m.natural_frequency_hz,
                "damping_ratio": m.damping_ratio,
                "shape": dict(zip(coords, m.shape.tolist(), strict=True)),
            }
            for m in found
        ]
    if as_json:
        echo_json(payload)
        return
    for phase, (coords, _) in phases.items():
        click.echo(f"{phase} ({', '.join(coords)}), dt = {params.dt:g} N m s/rad")
        click.echo(
            f"  {'mode':>4} {'f_d (Hz)':>9} {'f_n (Hz)':>9} {'zeta (%)':>9}  shape "
            + " ".join(f"{c:>6}" for c in coords)
        )
        for i, m in enumerate(payload[phase], 1):
            shape = " ".join(f"{m['shape'][c]:6.3f}" for c in coords)
            click.echo(
                f"  {i:>4} {m['damped_frequency_hz']:9.3f} {m['natural_frequency_hz']:9.3f} "
                f"{100 * m['damping_ratio']:9.2f}        {shape}"
            )
        click.echo()
    if payload["not_included"]:
        click.echo(f"state-dependent effects not in the linear modes: {payload['not_included']}")
