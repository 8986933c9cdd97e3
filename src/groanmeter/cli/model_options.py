"""Click options shared by every command that builds a model: parameters, forcing, effects, solver.

Decorators (stack the ones a command needs)::

    @params_options      --params FILE.toml, --set NAME=VALUE, --jd ... --mu-k (one per parameter)
    @forcing_options     --case I|II|constant, --gamma, --beta, --length, --delay, --eps,
                         --tau, --force, --force-from FILE.csv|REC:CHANNEL, --duration
    @effect_options      --effect NAME[:K=V,...] (repeatable), --effect-file FILE.py
    @solver_options      --solver fast|paper-rk23|paper-rk45, --fs, --substeps

and the builders that turn the parsed values (``**kwargs`` of the command)
into library objects: :func:`params_from_options`, :func:`forcing_from_options`,
:func:`effects_from_options`, :func:`system_from_options`. Parameter
precedence: paper defaults (with the case's dt: 600 N m s/rad for Case I,
200 for Case II) < ``--params`` file < ``--set`` < one-parameter flags.
Non-physical or unknown values raise :class:`~groanmeter.errors.ModelError`
(one-line error, exit 1); malformed option text raises
:class:`click.BadParameter` (exit 2).
"""

from __future__ import annotations

import functools
import math
import tomllib
from pathlib import Path

import click

from groanmeter.errors import GroanmeterError, ModelError

#: Keys of the command's kwargs that the decorators below add.
PARAM_KEYS = ("params_file", "param_sets", "param_flags")
FORCING_KEYS = (
    "case",
    "gamma",
    "beta",
    "length_s",
    "delay_s",
    "eps",
    "tau_s",
    "force_n",
    "force_from",
    "duration_s",
)
EFFECT_KEYS = ("effect_specs", "effect_files")
SOLVER_KEYS = ("solver", "fs_hz", "substeps")

#: Paper's tire/vehicle damping dt (N m s/rad) per forcing case (MODEL.md section 2).
CASE_DT = {"I": 600.0, "II": 200.0}
#: Forcing defaults per case (paper's Case I sample event; Case II reconstructed).
CASE_I_DEFAULTS = {"gamma": 300.0, "beta": 50.0, "length_s": 2.0, "eps": 0.99}
CASE_II_DEFAULTS = {"gamma": 200.0, "tau_s": 0.4}


def _flag(name: str) -> str:
    return "--" + name.lower().replace("_", "-")


def _model_param_flags(f):
    from groanmeter.model.parameters import ModelParams

    for name, spec in reversed(list(ModelParams.describe().items())):
        f = click.option(
            _flag(name),
            f"param_{name}",
            type=float,
            default=None,
            metavar="VALUE",
            help=f"{name}: {spec['doc']}, {spec['unit']} (default {spec['default']:g}).",
        )(f)
    return f


def params_options(f):
    """--params, --set and one flag per model parameter (collected as ``param_flags``)."""

    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        flags = {}
        for key in list(kwargs):
            if key.startswith("param_") and key not in PARAM_KEYS:
                value = kwargs.pop(key)
                if value is not None:
                    flags[key[len("param_") :]] = value
        kwargs["param_flags"] = flags
        return f(*args, **kwargs)

    wrapper = _model_param_flags(wrapper)
    wrapper = click.option(
        "--set",
        "param_sets",
        multiple=True,
        metavar="NAME=VALUE",
        callback=_parse_sets,
        help="Set a model parameter by name (e.g. --set mu_k=0.38); repeatable.",
    )(wrapper)
    wrapper = click.option(
        "--params",
        "params_file",
        type=click.Path(dir_okay=False),
        default=None,
        help="Model parameter file (TOML: a [model] table or top-level keys; optional "
        "[effects.NAME] tables). Missing values keep the paper's defaults.",
    )(wrapper)
    return wrapper


def _parse_sets(ctx, param, values):
    out: dict[str, float] = {}
    for item in values:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise click.BadParameter(f"{item!r} is not NAME=VALUE")
        try:
            out[name.strip()] = float(text)
        except ValueError:
            raise click.BadParameter(f"{item!r}: {text!r} is not a number") from None
    return out


def forcing_options(f):
    """The normal-force history and the simulated duration."""
    options = [
        click.option(
            "--case",
            type=click.Choice(["I", "II", "constant"], case_sensitive=False),
            default=None,
            help="Normal force history: I (release and re-apply, eqs. 11-12; default), "
            "II (fall through the slip line and settle, reconstructed), constant (--force).",
        ),
        click.option(
            "--gamma",
            type=float,
            default=None,
            help="Force amplitude gamma, N (Case I 300, Case II 200: Fn settles "
            "gamma below the slip line).",
        ),
        click.option(
            "--beta",
            type=float,
            default=None,
            help="Slope beta, 1/s: Case I (default 50); Case II sets tau = atanh(0.995)/beta.",
        ),
        click.option(
            "--length",
            "length_s",
            type=float,
            default=None,
            help="Case I event length L between slip-line crossings, s (default 2).",
        ),
        click.option(
            "--delay",
            "delay_s",
            type=float,
            default=None,
            help="Case I hold alpha at the low force, s (instead of --length).",
        ),
        click.option(
            "--eps",
            type=float,
            default=None,
            help="Case I ramp completeness eps, 0..1 (default 0.99; tau = atanh(eps)/beta).",
        ),
        click.option(
            "--tau",
            "tau_s",
            type=float,
            default=None,
            help="Ramp time, s: Case II fall time (default 0.4); Case I sets beta = "
            "atanh(eps)/tau.",
        ),
        click.option(
            "--force",
            "force_n",
            type=float,
            default=None,
            help="Constant normal force, N (implies --case constant).",
        ),
        click.option(
            "--force-from",
            "force_from",
            default=None,
            metavar="FILE.csv|REC:CHANNEL",
            help="Measured force history: a two-column text/CSV file (time_s, force_n) or "
            "a recording channel, e.g. run.h5:normal_force (linearly interpolated).",
        ),
        click.option(
            "--duration",
            "duration_s",
            type=float,
            default=None,
            help="Simulated time, s (default: Case I L + 0.5, Case II 2, constant 1, "
            "measured force: its length).",
        ),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def effect_options(f):
    """--effect NAME:K=V (repeatable) and --effect-file FILE.py (repeatable)."""
    f = click.option(
        "--effect-file",
        "effect_files",
        multiple=True,
        type=click.Path(dir_okay=False),
        help="Python file defining Effect subclasses to make available; repeatable.",
    )(f)
    f = click.option(
        "--effect",
        "effect_specs",
        multiple=True,
        metavar="NAME[:K=V,...]",
        help="Add a physical effect, e.g. stribeck:vs=0.05 or pad_viscous:c_v=10; "
        "repeatable. Built-ins: stribeck, pad_viscous, backlash, caliper_mode, "
        "hydraulic_lag, torque_ripple.",
    )(f)
    return f


def solver_options(f):
    """--solver, --fs and --substeps."""
    f = click.option(
        "--substeps",
        type=click.IntRange(min=1),
        default=1,
        show_default=True,
        help="Fast solver: internal steps per output sample (only state-dependent "
        "effects such as stribeck gain from more).",
    )(f)
    f = click.option(
        "--fs",
        "fs_hz",
        type=click.FloatRange(min=0, min_open=True),
        default=48000.0,
        show_default=True,
        help="Output sample rate, Hz.",
    )(f)
    f = click.option(
        "--solver",
        type=click.Choice(["fast", "paper-rk23", "paper-rk45"], case_sensitive=False),
        default="fast",
        show_default=True,
        help="fast: exact event-located solver; paper-rk23/45: the paper's adaptive "
        "Runge-Kutta algorithm (section 6), slower.",
    )(f)
    return f


# -- builders ------------------------------------------------------------------


def resolve_case(opts: dict) -> str:
    """The forcing case from --case, or implied by --force / --force-from (default I)."""
    if opts.get("force_from"):
        return "tabulated"
    case = opts.get("case")
    if case is None:
        return "constant" if opts.get("force_n") is not None else "I"
    return {"i": "I", "ii": "II", "constant": "constant"}[case.lower()]


def params_from_options(opts: dict, *, default_dt: float | None = None):
    """(ModelParams, effect tables of the --params file) from parsed options."""
    from groanmeter.model.parameters import ModelParams, load_params_toml

    tables: dict = {}
    params = ModelParams() if default_dt is None else ModelParams(dt=default_dt)
    if opts.get("params_file"):
        path = Path(opts["params_file"])
        if not path.is_file():
            raise ModelError(f"{path}: no such parameter file")
        loaded, tables = load_params_toml(path)  # validates and names the file on error
        doc = tomllib.loads(path.read_text())
        table = doc.get("model", {k: v for k, v in doc.items() if not isinstance(v, dict)})
        params = params.replace(**{k: getattr(loaded, k) for k in table})
    params = params.replace(**dict(opts.get("param_sets") or {}))
    params = params.replace(**dict(opts.get("param_flags") or {}))
    return params, tables


def forcing_from_options(opts: dict, params):
    """The Forcing for ``params`` (its slip line) from parsed options."""
    from groanmeter.model.forcing import CaseI, CaseII, Constant

    case = resolve_case(opts)
    given = {k: opts.get(k) for k in ("gamma", "beta", "length_s", "delay_s", "eps", "tau_s")}
    if case == "tabulated":
        return _measured_force(opts["force_from"])
    if case == "constant":
        if opts.get("force_n") is None:
            raise click.BadParameter("--case constant needs --force N", param_hint="--force")
        _unused(given, "constant")
        return Constant(float(opts["force_n"]))
    if case == "II":
        _unused({k: given[k] for k in ("length_s", "delay_s", "eps")}, "II")
        values = {k: v for k, v in given.items() if k in CASE_II_DEFAULTS and v is not None}
        if given["beta"] is not None:  # Case II slope: tau = atanh(0.995)/beta
            if given["tau_s"] is not None:
                raise click.BadParameter("give --beta or --tau for Case II, not both")
            if not given["beta"] > 0:
                raise click.BadParameter(f"--beta {given['beta']:g} must be > 0 1/s")
            values["tau_s"] = math.atanh(0.995) / given["beta"]
        return CaseII(params.slip_line_force_n, **{**CASE_II_DEFAULTS, **values})
    values = {**CASE_I_DEFAULTS}
    values.update({k: given[k] for k in ("gamma", "beta", "eps") if given[k] is not None})
    if given["tau_s"] is not None:
        if given["beta"] is not None:
            raise click.BadParameter("give --beta or --tau for Case I, not both")
        if not given["tau_s"] > 0:
            raise click.BadParameter(f"--tau {given['tau_s']:g} must be > 0 s")
        values["beta"] = math.atanh(values["eps"]) / given["tau_s"]
    if given["delay_s"] is not None:
        if given["length_s"] is not None:
            raise click.BadParameter("give --length or --delay for Case I, not both")
        if not 0 < values["eps"] < 1 or not values["beta"] > 0:
            raise ModelError("Case I needs 0 < eps < 1 and beta > 0")
        tau = math.atanh(values["eps"]) / values["beta"]
        values["length_s"] = 2 * tau + given["delay_s"] - math.atanh(0.5) / values["beta"]
    elif given["length_s"] is not None:
        values["length_s"] = given["length_s"]
    return CaseI(params.slip_line_force_n, **values)


def _unused(given: dict, case: str) -> None:
    extra = [k for k, v in given.items() if v is not None]
    if extra:
        names = ", ".join("--" + k.removesuffix("_s").replace("_", "-") for k in extra)
        raise click.BadParameter(f"{names} do(es) not apply to --case {case}")


def _measured_force(spec: str):
    """Tabulated forcing from FILE.csv / FILE.txt or REC:CHANNEL."""
    import numpy as np

    from groanmeter.io import open_recording
    from groanmeter.model.forcing import Tabulated

    path = Path(spec)
    if path.is_file():
        if path.suffix.lower() in (".csv", ".txt", ".dat", ""):
            return Tabulated.from_text(path)
        raise click.BadParameter(
            f"{spec!r}: a recording needs its force channel, e.g. {spec}:normal_force",
            param_hint="--force-from",
        )
    rec_name, sep, channel = spec.rpartition(":")
    if not sep or not rec_name:
        raise GroanmeterError(f"{spec}: no such force file")
    with open_recording(rec_name) as rec:
        data = rec.read(channel)
        fs = rec.sample_rate_hz
    time_s = np.arange(data.size) / fs
    return Tabulated(time_s, data, source=f"{rec_name}:{channel}")


def effects_from_options(opts: dict, tables: dict | None = None) -> list:
    """Effect instances from --effect-file, the --params file's [effects.NAME], --effect."""
    from groanmeter.effects.registry import get_effect, load_effect_file, parse_effect

    for file in opts.get("effect_files") or ():
        load_effect_file(file)
    effects = []
    for name, values in ((tables or {}).get("effects") or {}).items():
        if not isinstance(values, dict):
            raise ModelError(f"[effects.{name}] must be a table of parameter values")
        effects.append(get_effect(name)(**values))
    effects += [parse_effect(spec) for spec in opts.get("effect_specs") or ()]
    return effects


def default_duration_s(forcing) -> float:
    """Simulated time (s) that shows the whole event of a forcing."""
    kind = forcing.kind
    if kind == "case_I":
        return forcing.length_s + 0.5
    if kind == "case_II":
        return 2.0
    if kind == "tabulated":
        return float(forcing.time_s[-1])
    return 1.0


def system_from_options(opts: dict, *, default_dt: float | None = None):
    """A ModelSystem from the options of all four decorators (``opts`` = command kwargs).

    ``default_dt`` overrides the case's paper dt (Case I 600, Case II 200).
    """
    from groanmeter.model.system import ModelSystem

    case = resolve_case(opts)
    params, tables = params_from_options(
        opts, default_dt=default_dt if default_dt is not None else CASE_DT.get(case)
    )
    forcing = forcing_from_options(opts, params)
    effects = effects_from_options(opts, tables)
    duration = opts.get("duration_s")
    if duration is None:
        duration = default_duration_s(forcing)
    if not duration > 0:
        raise click.BadParameter(f"--duration {duration:g} must be > 0 s")
    return ModelSystem(params, forcing, effects, duration_s=duration)
