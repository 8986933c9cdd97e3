"""Click options shared by every command that builds a model: parameters, forcing, effects, solver.

Decorators (stack the ones a command needs), and the one builder of the model they
describe, :func:`spec_from_options` (a :class:`~groanmeter.model.spec.ModelSpec`)::

    @params_options      --params FILE.toml, --set NAME=VALUE, --jd ... --mu-k (one per parameter)
    @forcing_options     --case I|II|constant, --gamma, --beta, --length, --delay, --eps,
                         --tau, --force, --force-from FILE.csv|REC:CHANNEL, --duration
    @effect_options      --effect NAME[:K=V,...] (repeatable), --effect-file FILE.py
    @solver_options      --solver fast|paper-rk23|paper-rk45, --fs, --substeps

Non-physical or unknown values raise :class:`~groanmeter.errors.ModelError`
(one-line error, exit 1); malformed option text raises
:class:`click.BadParameter` (exit 2).
"""

from __future__ import annotations

import functools
from pathlib import Path

import click

from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.tomlfile import read_toml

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
        help="Set a model value by name (e.g. --set mu_k=0.38, --set dt=600, --set "
        "stribeck.vs=0.03); repeatable. A value set here (or in --params) is known: fit "
        "and diagnose do not calibrate it.",
    )(wrapper)
    wrapper = click.option(
        "--params",
        "params_file",
        type=click.Path(dir_okay=False),
        default=None,
        help="Model file (TOML: [model] values, optional [effects.NAME], [forcing], "
        "[simulation] tables; what fit -o and diagnose -o write). Missing values keep the "
        "paper's defaults; the values given are known (not calibrated).",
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
        default=None,
        help="Fast solver: internal steps per output sample (only state-dependent "
        "effects such as stribeck gain from more). Default 1, or the --params file's.",
    )(f)
    f = click.option(
        "--fs",
        "fs_hz",
        type=click.FloatRange(min=0, min_open=True),
        default=None,
        help="Output sample rate, Hz. Default 48000, or the --params file's [simulation].",
    )(f)
    f = click.option(
        "--solver",
        type=click.Choice(["fast", "paper-rk23", "paper-rk45"], case_sensitive=False),
        default=None,
        help="fast (default): exact event-located solver; paper-rk23/45: the paper's "
        "adaptive Runge-Kutta algorithm (section 6), slower.",
    )(f)
    return f


# -- the one builder -------------------------------------------------------------------


def forcing_from_options(opts: dict):
    """The ForcingSpec of --case / --gamma / ... / --force / --force-from, or None when
    none of them is given."""
    from groanmeter.model.spec import ForcingSpec

    given = {k: opts.get(k) for k in ("gamma", "beta", "length_s", "delay_s", "eps", "tau_s")}
    if opts.get("force_from"):
        return ForcingSpec.tabulated(_measured_force(opts["force_from"]))
    case = opts.get("case")
    if case is None:
        if opts.get("force_n") is not None:
            case = "constant"
        elif any(v is not None for v in given.values()):
            case = "I"
        else:
            return None
    case = {"i": "case_I", "ii": "case_II", "constant": "constant"}[case.lower()]
    if case == "constant":
        if opts.get("force_n") is None:
            raise click.BadParameter("--case constant needs --force N", param_hint="--force")
        _unused(given, "constant")
        return ForcingSpec.create("constant", force_n=opts["force_n"])
    if case == "case_II":
        _unused({k: given[k] for k in ("length_s", "delay_s", "eps")}, "II")
    for a, b in (("length_s", "delay_s"), ("beta", "tau_s")):
        if given[a] is not None and given[b] is not None:
            flags = [f"--{k.removesuffix('_s').replace('_', '-')}" for k in (a, b)]
            raise click.BadParameter(f"give {flags[0]} or {flags[1]}, not both")
    return ForcingSpec.create(case, **given)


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


def spec_from_options(opts: dict, *, default_fs_hz: float = 48000.0, forcing: bool = True) -> tuple:
    """``(ModelSpec, fixed names)`` from the options of the decorators above.

    One loader for every command (:meth:`groanmeter.model.spec.ModelSpec.load`):
    paper defaults (dt by the forcing: 200 for Case II and without a forcing, 600 else) <
    ``--params`` file < ``--set`` < one-parameter flags; ``--effect`` adds or
    replaces effects; forcing and solver options override the file's
    ``[forcing]`` and ``[simulation]``. ``fixed`` names what the user set
    (the file's ``[model]`` values, ``--set``, the flags): calibration leaves
    those alone. ``forcing=False``: the command has no forcing options.
    """
    from groanmeter.model.spec import ModelSpec

    values = {**dict(opts.get("param_sets") or {}), **dict(opts.get("param_flags") or {})}
    file_model: list[str] = []
    if opts.get("params_file"):
        doc = read_toml(Path(opts["params_file"]), "parameter file", ModelError)
        table = doc.get("model", {k: v for k, v in doc.items() if not isinstance(v, dict)})
        file_model = list(table) if isinstance(table, dict) else []
    from groanmeter.effects.registry import load_effect_file

    for file in opts.get("effect_files") or ():
        load_effect_file(file)
    spec = ModelSpec.load(
        params_file=opts.get("params_file"),
        values=values,
        effects=list(opts.get("effect_specs") or ()),
        effect_files=list(opts.get("effect_files") or ()),
        forcing=forcing_from_options(opts) if forcing else None,
        solver=(opts.get("solver") or None) and opts["solver"].lower(),
        fs_hz=opts.get("fs_hz"),
        substeps=opts.get("substeps"),
        duration_s=opts.get("duration_s"),
        default_fs_hz=default_fs_hz,
    )
    return spec, sorted(set(file_model) | set(values))
