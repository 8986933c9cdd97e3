"""A model to simulate, as one value: parameters, effects, forcing and solver settings.

:class:`ModelSpec` is the noun every model-side command takes (``simulate``,
``compare``, ``fit``, ``diagnose``, ``sweep``, ``synth``). It is loaded one
way, from a parameter file, ``NAME=VALUE`` settings and effect specs
(:meth:`ModelSpec.load`), changed one way, by the same names the fitter
frees (:meth:`ModelSpec.with_values`: ``mu_k``, ``stribeck.vs``,
``forcing.gamma``), and written back the same way (:meth:`ModelSpec.to_toml`),
so a file written by ``fit -o`` runs exactly the fitted model in
``simulate --params`` and ``compare --params``.

The forcing is held as a description (:class:`ForcingSpec`: kind and values
without the slip line) and built for the parameters when simulated, since
the slip line Fn_hat = Td / (rb mu_s) (docs/model.md section 2.6) moves with them.

Parameter file (TOML)::

    [model]              # ModelParams values; missing ones keep the defaults
    mu_k = 0.41
    [effects.stribeck]   # one table per effect, its parameter values
    vs = 0.03
    [forcing]            # optional: kind = "case_I" | "case_II" | "constant" + values
    kind = "case_II"
    gamma = 120.0
    [simulation]         # optional: solver, fs_hz, substeps, duration_s
    fs_hz = 16000.0
    [plugins]            # optional: effect files to load first
    effect_files = ["my_effect.py"]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from groanmeter.effects.base import Effect
from groanmeter.effects.registry import get_effect, load_effect_file, parse_effect
from groanmeter.errors import ModelError
from groanmeter.model.forcing import CaseI, CaseII, Constant, Forcing, Tabulated
from groanmeter.model.parameters import ModelParams
from groanmeter.tomlfile import is_number, read_toml

#: The paper's tire/vehicle damping dt (N m s/rad) per forcing kind (docs/model.md section 2.1):
#: 600 for Case I (also the ModelParams default, kept for a constant or a measured
#: force), 200 for Case II.
CASE_DT = {"case_I": 600.0, "case_II": 200.0, "constant": 600.0, "tabulated": 600.0}
#: dt (N m s/rad) of a model without a forcing (compare, fit and diagnose drive it with
#: a steady release or the measured force, and calibrate dt): Case II's creeping vehicle.
DEFAULT_DT = 200.0
#: Forcing values per kind and their defaults (the paper's Case I sample event; the
#: reconstructed Case II; a constant force has no default).
FORCING_DEFAULTS: dict[str, dict[str, float]] = {
    "case_I": {"gamma": 300.0, "beta": 50.0, "length_s": 2.0, "eps": 0.99},
    "case_II": {"gamma": 200.0, "tau_s": 0.4, "offset_n": 10.0},
    "constant": {},
}
#: Alternative forcing values and the value each one replaces (ForcingSpec.create).
FORCING_ALIASES: dict[str, dict[str, str]] = {
    "case_I": {"delay_s": "length_s", "L": "length_s", "tau_s": "beta"},
    "case_II": {"beta": "tau_s", "tau": "tau_s"},
    "constant": {},
}
#: Solver names (the solvers themselves live in groanmeter.sim).
SOLVER_NAMES = ("fast", "paper-rk23", "paper-rk45")
#: Kept after the re-application of a Case I forcing when the duration is not given, s.
CASE_I_TAIL_S = 0.5


@dataclass(frozen=True)
class ForcingSpec:
    """A normal-force history by kind and values, built for a model's slip line.

    Attributes
    ----------
    kind : {"case_I", "case_II", "constant", "tabulated"}
    values : dict
        The kind's values (:data:`FORCING_DEFAULTS` names), complete.
    table : Tabulated or None
        The history of a ``tabulated`` forcing (a file or a recording channel).
    """

    kind: str
    values: dict[str, float] = field(default_factory=dict)
    table: Tabulated | None = field(default=None, compare=False)

    @classmethod
    def create(cls, kind: str, **given: float) -> ForcingSpec:
        """A forcing of ``kind`` with ``given`` values over its defaults.

        Case I also takes ``delay_s`` (alpha) or ``L`` instead of ``length_s``,
        and ``tau_s`` instead of ``beta`` (tau = atanh(eps)/beta, eqs. 11-12);
        Case II takes ``beta`` instead of ``tau_s`` (tau = atanh(0.995)/beta).
        """
        kind = _forcing_kind(kind)
        if kind == "tabulated":
            raise ModelError("a tabulated forcing is made from its table (ForcingSpec.tabulated)")
        given = {k: float(v) for k, v in given.items() if v is not None}
        aliases = FORCING_ALIASES[kind]
        known = (
            set(FORCING_DEFAULTS[kind])
            | set(aliases)
            | ({"force_n"} if kind == "constant" else set())
        )
        unknown = sorted(set(given) - known)
        if unknown:
            raise ModelError(
                f"forcing {kind}: unknown value(s) {', '.join(unknown)}; "
                f"it takes {', '.join(sorted(known))}"
            )
        for alias, target in aliases.items():
            if alias in given and target in given:
                raise ModelError(f"forcing {kind}: give {alias} or {target}, not both")
        if kind == "constant":
            if "force_n" not in given:
                raise ModelError("forcing constant needs force_n (N)")
            spec = cls(kind, {"force_n": given["force_n"]})
        else:
            values = {
                **FORCING_DEFAULTS[kind],
                **{k: v for k, v in given.items() if k not in aliases},
            }
            if kind == "case_I":
                if "tau_s" in given:
                    values["beta"] = math.atanh(values["eps"]) / _positive(given["tau_s"], "tau_s")
                if "L" in given:
                    values["length_s"] = given["L"]
                if "delay_s" in given:
                    beta = _positive(values["beta"], "beta")
                    tau = math.atanh(values["eps"]) / beta
                    values["length_s"] = 2 * tau + given["delay_s"] - math.atanh(0.5) / beta
            elif "beta" in given:
                values["tau_s"] = math.atanh(0.995) / _positive(given["beta"], "beta")
            elif "tau" in given:
                values["tau_s"] = given["tau"]
            spec = cls(kind, values)
        spec.build(ModelParams().slip_line_force_n)  # validates the values (ModelError)
        return spec

    @classmethod
    def tabulated(cls, table: Tabulated) -> ForcingSpec:
        """A measured or tabulated force history (not written to parameter files)."""
        return cls("tabulated", {}, table)

    def build(self, slip_line_n: float) -> Forcing:
        """The :mod:`groanmeter.model.forcing` object for a model whose slip line is
        ``slip_line_n`` (N)."""
        if self.kind == "tabulated":
            return self.table
        if self.kind == "constant":
            return Constant(self.values["force_n"])
        cls = CaseI if self.kind == "case_I" else CaseII
        return cls(slip_line_n, **self.values)

    def with_value(self, name: str, value: float) -> ForcingSpec:
        """The same forcing with one value changed (aliases as in :meth:`create`)."""
        if self.kind == "tabulated":
            raise ModelError(f"a tabulated forcing has no value {name!r}")
        replaced = FORCING_ALIASES[self.kind].get(name)
        values = {k: v for k, v in self.values.items() if k != replaced}
        return ForcingSpec.create(self.kind, **{**values, name: float(value)})

    def default_duration_s(self) -> float:
        """Simulated time that shows the whole event, s: Case I to its re-application
        plus :data:`CASE_I_TAIL_S`, Case II 2 s, a table its length, constant 1 s."""
        if self.kind == "case_I":
            return self.values["length_s"] + CASE_I_TAIL_S
        if self.kind == "case_II":
            return 2.0
        if self.kind == "tabulated":
            return float(self.table.time_s[-1])
        return 1.0

    def to_table(self) -> dict:
        """The ``[forcing]`` table of a parameter file."""
        if self.kind == "tabulated":
            raise ModelError("a tabulated (measured) forcing cannot be written to a parameter file")
        return {"kind": self.kind, **self.values}

    def describe(self) -> dict:
        if self.kind == "tabulated":
            return self.table.describe()
        return self.to_table()


def _forcing_kind(kind: str) -> str:
    key = {"i": "case_I", "ii": "case_II", "case_i": "case_I", "case_ii": "case_II"}.get(
        kind.strip().lower(), kind.strip().lower()
    )
    if key not in (*FORCING_DEFAULTS, "tabulated"):
        raise ModelError(f"unknown forcing kind {kind!r}; choose from case_I, case_II, constant")
    return key


def _positive(value: float, name: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ModelError(f"forcing {name}={value:g} must be a finite number > 0")
    return value


@dataclass(frozen=True)
class ModelSpec:
    """Parameters, effects, forcing and solver settings of one simulation.

    Attributes
    ----------
    params : ModelParams
    effects : tuple of Effect
        At most one of each name.
    forcing : ForcingSpec or None
        None: the caller decides (``compare`` and ``fit`` fit a steady level, or
        drive each event with its measured force).
    solver : str
        ``"fast"``, ``"paper-rk23"`` or ``"paper-rk45"``.
    fs_hz : float
        Output sample rate, Hz.
    substeps : int
        Fast solver: internal steps per output sample.
    duration_s : float or None
        Simulated time, s (None: the forcing's :meth:`ForcingSpec.default_duration_s`).
    effect_files : tuple of str
        Python files defining the effects that are not built in (loaded by
        :meth:`load`; written to parameter files so they load again).
    """

    params: ModelParams = field(default_factory=lambda: ModelParams(dt=DEFAULT_DT))
    effects: tuple[Effect, ...] = ()
    forcing: ForcingSpec | None = None
    solver: str = "fast"
    fs_hz: float = 48000.0
    substeps: int = 1
    duration_s: float | None = None
    effect_files: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        names = [e.name for e in self.effects]
        if len(set(names)) != len(names):
            raise ModelError(f"an effect is named twice: {', '.join(names)}")
        if self.solver not in SOLVER_NAMES:
            raise ModelError(
                f"unknown solver {self.solver!r}; choose from {', '.join(SOLVER_NAMES)}"
            )
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise ModelError(f"sample rate {self.fs_hz:g} Hz must be a finite number > 0")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ModelError(f"substeps={self.substeps!r} must be a whole number >= 1")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ModelError(f"duration {self.duration_s:g} s must be a finite number > 0")

    # -- what it simulates -------------------------------------------------------
    @property
    def simulated_duration_s(self) -> float:
        """``duration_s``, else the forcing's default duration (s)."""
        if self.duration_s is not None:
            return self.duration_s
        if self.forcing is None:
            raise ModelError("a model without a forcing needs a duration")
        return self.forcing.default_duration_s()

    def built_forcing(self) -> Forcing:
        """The forcing object for these parameters (their slip line)."""
        if self.forcing is None:
            raise ModelError("the model has no forcing (a [forcing] table or a forcing case)")
        return self.forcing.build(self.params.slip_line_force_n)

    def system(self):
        """The :class:`~groanmeter.model.system.ModelSystem` the solvers integrate."""
        from groanmeter.model.system import ModelSystem

        return ModelSystem(
            self.params, self.built_forcing(), self.effects, duration_s=self.simulated_duration_s
        )

    # -- values by name ------------------------------------------------------------
    def value(self, name: str) -> float:
        """A value by the fitter's names: ``mu_k``, ``stribeck.vs``, ``forcing.gamma``."""
        owner, sep, key = name.partition(".")
        if not sep:
            if name not in ModelParams.names():
                raise ModelError(_unknown_name(name, self))
            return float(getattr(self.params, name))
        if owner == "forcing":
            if self.forcing is None or key not in self.forcing.values:
                raise ModelError(_unknown_name(name, self))
            return float(self.forcing.values[key])
        for effect in self.effects:
            if effect.name.lower() == owner.lower() and key in effect.values:
                return float(effect.values[key])
        raise ModelError(_unknown_name(name, self))

    def with_values(self, values: Mapping[str, float]) -> ModelSpec:
        """A copy with values changed by name (see :meth:`value`).

        ``effect.param`` of an effect not in the spec adds that effect with its
        other parameters at their defaults; ``forcing.name`` needs a forcing.
        """
        model, forcing, per_effect = {}, self.forcing, {}
        for name, value in values.items():
            owner, sep, key = name.partition(".")
            if not sep:
                model[name] = value
            elif owner == "forcing":
                if forcing is None:
                    raise ModelError(f"{name}: the model has no forcing to set it on")
                forcing = forcing.with_value(key, value)
            else:
                per_effect.setdefault(owner.lower(), {})[key] = float(value)
        params = self.params.replace(**model) if model else self.params
        effects = []
        for effect in self.effects:
            own = per_effect.pop(effect.name.lower(), None)
            effects.append(type(effect)(**{**effect.values, **own}) if own else effect)
        for owner, own in per_effect.items():
            effects.append(get_effect(owner)(**own))
        return dataclasses.replace(self, params=params, effects=tuple(effects), forcing=forcing)

    def with_effects(self, effects: Sequence[Effect]) -> ModelSpec:
        """A copy with these effects (replacing any of the same name, others kept)."""
        names = {e.name for e in effects}
        kept = [e for e in self.effects if e.name not in names]
        return dataclasses.replace(self, effects=(*kept, *effects))

    def without_effects(self) -> ModelSpec:
        return dataclasses.replace(self, effects=())

    # -- files ---------------------------------------------------------------------
    def to_toml(self, *, comment: str = "") -> str:
        """The parameter file of this spec (read back by :meth:`from_toml`)."""
        lines = [f"# {line}" for line in comment.splitlines()]
        if self.effect_files:
            lines += ["[plugins]", f"effect_files = [{', '.join(map(_toml, self.effect_files))}]"]
            lines.append("")
        lines.append("[model]")
        lines += [f"{k} = {_toml(v)}" for k, v in self.params.to_dict().items()]
        for effect in self.effects:
            lines += ["", f"[effects.{effect.name}]"]
            lines += [f"{k} = {_toml(v)}" for k, v in effect.values.items()]
        if self.forcing is not None:
            lines += ["", "[forcing]"]
            lines += [f"{k} = {_toml(v)}" for k, v in self.forcing.to_table().items()]
        lines += ["", "[simulation]", f"solver = {_toml(self.solver)}"]
        lines += [f"fs_hz = {_toml(self.fs_hz)}", f"substeps = {int(self.substeps)}"]
        if self.duration_s is not None:
            lines.append(f"duration_s = {_toml(self.duration_s)}")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml(cls, path: str | Path) -> ModelSpec:
        """The spec of a parameter file (module docstring); errors name the file."""
        return cls.load(params_file=path)

    @classmethod
    def load(
        cls,
        *,
        params_file: str | Path | None = None,
        values: Mapping[str, float] | None = None,
        effects: Sequence[Effect | str] = (),
        effect_files: Sequence[str | Path] = (),
        forcing: ForcingSpec | None = None,
        solver: str | None = None,
        fs_hz: float | None = None,
        substeps: int | None = None,
        duration_s: float | None = None,
        default_dt: float | None = None,
        default_fs_hz: float = 48000.0,
    ) -> ModelSpec:
        """The one way a spec is assembled from its sources.

        Precedence, lowest first: the paper's defaults (dt by the forcing:
        :data:`CASE_DT`, else ``default_dt``, else :data:`DEFAULT_DT`) <
        ``params_file`` < ``values`` (by :meth:`value` names) and ``effects``
        (an effect named in both keeps the ``effects`` values) < ``forcing``,
        ``solver``, ``fs_hz``, ``substeps``, ``duration_s`` given here (the
        sample rate defaults to ``default_fs_hz``).
        ``effect_files`` (and the file's ``[plugins] effect_files``, relative to
        the file) are loaded first.
        """
        doc: dict = {}
        source = ""
        if params_file is not None:
            source = str(params_file)
            doc = read_toml(Path(params_file), "parameter file", ModelError)
        try:
            return cls._assemble(
                doc,
                Path(params_file).parent if params_file is not None else Path("."),
                values=dict(values or {}),
                effects=effects,
                effect_files=effect_files,
                forcing=forcing,
                settings={
                    "solver": solver,
                    "fs_hz": fs_hz,
                    "substeps": substeps,
                    "duration_s": duration_s,
                },
                default_dt=default_dt,
                default_fs_hz=default_fs_hz,
            )
        except ModelError as exc:
            if source and not str(exc).startswith(source):
                raise ModelError(f"{source}: {exc}") from None
            raise

    @classmethod
    def _assemble(
        cls,
        doc,
        base_dir,
        *,
        values,
        effects,
        effect_files,
        forcing,
        settings,
        default_dt,
        default_fs_hz,
    ):
        known = {"model", "effects", "forcing", "simulation", "plugins"}
        tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
        unknown = sorted(set(tables) - known)
        if unknown:
            raise ModelError(
                f"unknown table(s) [{'], ['.join(unknown)}]; known: {', '.join(sorted(known))}"
            )
        loose = sorted(k for k, v in doc.items() if not isinstance(v, dict))
        if loose and "model" in tables:
            raise ModelError(
                f"key(s) {', '.join(loose)} outside every table (model values go under [model])"
            )
        plugins = tables.get("plugins", {})
        listed = plugins.get("effect_files", [])
        if not (isinstance(listed, list) and all(isinstance(f, str) for f in listed)):
            raise ModelError(f"[plugins] effect_files = {listed!r} is not a list of file names")
        # absolute, so a file written elsewhere (fit -o out/f.toml) finds them again
        files = [str((base_dir / f).resolve()) for f in listed]
        files += [str(Path(f).resolve()) for f in effect_files]
        for path in files:
            load_effect_file(path)
        if forcing is None and "forcing" in tables:
            table = dict(tables["forcing"])
            kind = table.pop("kind", None)
            if kind is None:
                raise ModelError('[forcing] needs kind = "case_I", "case_II" or "constant"')
            forcing = ForcingSpec.create(str(kind), **_numbers("[forcing]", table))
        dt = CASE_DT.get(forcing.kind) if forcing is not None else None
        dt = dt if dt is not None else (default_dt if default_dt is not None else DEFAULT_DT)
        model = tables.get("model", {k: v for k, v in doc.items() if not isinstance(v, dict)})
        params = ModelParams(dt=dt).replace(
            **_numbers("[model]" if "model" in tables else "", model)
        )
        chosen: dict[str, Effect] = {}
        for name, own in (tables.get("effects") or {}).items():
            if not isinstance(own, dict):
                raise ModelError(f"[effects.{name}] must be a table of parameter values")
            effect = get_effect(name)(**_numbers(f"[effects.{name}]", own))
            chosen[effect.name] = effect
        for effect in effects:
            effect = parse_effect(effect) if isinstance(effect, str) else effect
            chosen[effect.name] = effect
        simulation = dict(tables.get("simulation", {}))
        unknown = sorted(set(simulation) - {"solver", "fs_hz", "substeps", "duration_s"})
        if unknown:
            raise ModelError(f"[simulation] has unknown key(s) {', '.join(unknown)}")
        _numbers("[simulation]", simulation, skip=("solver",))
        if float(simulation.get("substeps", 1)) != int(simulation.get("substeps", 1)):
            raise ModelError(f"[simulation] substeps = {simulation['substeps']!r} is not whole")
        for key, given in settings.items():
            if given is not None:
                simulation[key] = given
        spec = cls(
            params=params,
            effects=tuple(chosen.values()),
            forcing=forcing,
            solver=str(simulation.get("solver", "fast")).lower(),
            fs_hz=float(simulation.get("fs_hz", default_fs_hz)),
            substeps=int(simulation.get("substeps", 1)),
            duration_s=None
            if simulation.get("duration_s") is None
            else float(simulation["duration_s"]),
            effect_files=tuple(files),
        )
        return spec.with_values(values) if values else spec

    def describe(self) -> dict:
        return {
            "params": self.params.to_dict(),
            "slip_line_force_n": self.params.slip_line_force_n,
            "effects": [e.describe() for e in self.effects],
            "forcing": None if self.forcing is None else self.forcing.describe(),
            "solver": self.solver,
            "fs_hz": self.fs_hz,
            "substeps": self.substeps,
            "duration_s": self.duration_s,
        }


def _numbers(table: str, values: Mapping, *, skip: Sequence[str] = ()) -> Mapping:
    """``values``, each checked to be a TOML number (a string or list is a ModelError naming
    the table and key, not a traceback from ``float``)."""
    for key, value in values.items():
        if key not in skip and not is_number(value):
            where = f"{table} " if table else ""
            raise ModelError(f"{where}{key} = {value!r} is not a number")
    return values


def _unknown_name(name: str, spec: ModelSpec) -> str:
    known = ModelParams.names() + [f"{e.name}.{k}" for e in spec.effects for k in e.values]
    if spec.forcing is not None:
        known += [f"forcing.{k}" for k in spec.forcing.values]
    return f"unknown model value {name!r}; known: {', '.join(known)}"


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value))
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'
