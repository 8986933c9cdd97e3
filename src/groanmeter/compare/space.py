"""The parameter space a calibration searches: free names, their bounds and unit coordinates.

Free names are the :meth:`groanmeter.model.spec.ModelSpec.value` names
(``mu_k``, ``kb``, ``stribeck.vs``) plus the two values of the steady forcing
the comparison fits when the pedal is not measured: :data:`LEVEL`
(``forcing_level``, gamma: N below the slip line at which Fn settles) and
:data:`FALL` (``forcing_fall_s``, the fall time tau_s).

Every free parameter is mapped onto [0, 1], logarithmically when its bounds
span a factor of :data:`LOG_SCALE_RATIO` or more, so the optimizer
(:mod:`groanmeter.compare.optimize`) works in one box.

Bounds. :data:`CALIBRATION_RANGES` holds the ranges in which real vehicles
and test rigs vary the model parameters that calibration frees
(docs/design/calibration.md says which parameters the features can tell
apart and why the others are held); an effect parameter takes its
``EffectParam`` bounds; any other model parameter start/2 .. 2 start. With
mu_s held (the default), mu_k is bounded as a fraction of it,
:data:`MU_K_RATIO_RANGE`: the features see mu_k / mu_s, and a ratio outside
what vehicles do lets the baseline absorb a missing effect.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from groanmeter.errors import ModelError
from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ModelSpec

#: The steady forcing's level gamma (N below the slip line) and fall time tau_s (s).
LEVEL, FALL = "forcing_level", "forcing_fall_s"
#: Bounds of the level, N.
LEVEL_BOUNDS_N = (5.0, 600.0)
#: Bounds of the fall time, s.
FALL_BOUNDS_S = (0.05, 1.0)
#: Where vehicles put the model parameters calibration frees (absolute bounds).
CALIBRATION_RANGES: dict[str, tuple[float, float]] = {
    "mu_k": (0.22, 0.58),  # when mu_s is free too; held mu_s: MU_K_RATIO_RANGE
    "mu_s": (0.45, 0.8),
    "kb": (50000.0, 86000.0),
    "kt": (16000.0, 28000.0),
    "kd": (6500.0, 11000.0),
    "dt": (100.0, 900.0),
    "cb": (2.5, 7.0),
    "ct": (8.0, 19.0),
    "cd": (0.6, 1.8),
    "Td": (65.0, 90.0),
}
#: mu_k / mu_s calibrated with mu_s held: vehicles' 0.6-0.75 (issue 12) with a margin of
#: 0.1. The old 0.37-0.97 let round 6's caliper modes be absorbed at 0.38 (truth 0.65).
MU_K_RATIO_RANGE = (0.5, 0.85)
#: What calibration frees by default (docs/design/calibration.md): the friction ratio
#: (mu_k, with mu_s held: without a force channel only mu_k / mu_s and the depth of the
#: release are seen), the brake and tire stiffnesses, the vehicle damping and the level.
CALIBRATED = ("mu_k", "kb", "kt", "dt", LEVEL)
#: Other model parameters are fitted within start / this .. start * this.
RELATIVE_RANGE = 2.0
#: Bounds spanning at least this ratio are searched on a log scale.
LOG_SCALE_RATIO = 10.0


@dataclass(frozen=True)
class FreeParameter:
    """One fitted quantity with its bounds and start value."""

    name: str
    lo: float
    hi: float
    start: float
    log_scale: bool

    def to_unit(self, value: float) -> float:
        value = min(max(float(value), self.lo), self.hi)
        if self.log_scale:
            return math.log(value / self.lo) / math.log(self.hi / self.lo)
        return (value - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if self.log_scale:
            value = self.lo * (self.hi / self.lo) ** u
        else:
            value = self.lo + u * (self.hi - self.lo)
        return min(max(value, self.lo), self.hi)  # rounding must not leave the bounds


@dataclass(frozen=True)
class ParameterSpace:
    """The free parameters of one calibration, in order."""

    parameters: tuple[FreeParameter, ...]

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def size(self) -> int:
        return len(self.parameters)

    def __contains__(self, name: str) -> bool:
        return name in self.names

    def values(self, u: np.ndarray) -> dict[str, float]:
        """Free values by name at unit coordinates ``u``."""
        return {p.name: p.from_unit(ui) for p, ui in zip(self.parameters, u, strict=True)}

    def unit(self, values: Mapping[str, float]) -> np.ndarray:
        """Unit coordinates of ``values`` (names not given: their start; clipped)."""
        return np.array([p.to_unit(values.get(p.name, p.start)) for p in self.parameters])

    @property
    def start_unit(self) -> np.ndarray:
        return np.array([p.to_unit(p.start) for p in self.parameters])

    def bounds(self) -> dict[str, tuple[float, float]]:
        """Name -> (lo, hi)."""
        return {p.name: (p.lo, p.hi) for p in self.parameters}

    def zoom(self, values: Mapping[str, float], half_width: float) -> ParameterSpace:
        """The box of half-width ``half_width`` (unit coordinates) around ``values``."""
        out = []
        for p in self.parameters:
            u = p.to_unit(values[p.name])
            lo, hi = p.from_unit(u - half_width), p.from_unit(u + half_width)
            start = min(max(values[p.name], lo), hi)
            out.append(FreeParameter(p.name, lo, hi, start, p.log_scale))
        return ParameterSpace(tuple(out))

    @classmethod
    def create(
        cls,
        spec: ModelSpec,
        free: Sequence[str],
        *,
        bounds: Mapping[str, tuple[float, float]] | None = None,
        starts: Mapping[str, float] | None = None,
    ) -> ParameterSpace:
        """Resolve free names into bounded parameters (module docstring).

        ``stribeck.vs`` or a bare effect parameter name (``vs``, when one effect
        of ``spec`` has it) name effect parameters; ``bounds`` overrides any
        bounds; ``starts`` gives start values (default: the spec's values, the
        level 100 N, the fall 0.2 s).
        """
        bounds = dict(bounds or {})
        starts = dict(starts or {})
        out: list[FreeParameter] = []
        described = ModelParams.describe()
        for raw in free:
            name = _resolve(spec, raw.strip())
            if name == LEVEL:
                lo, hi = LEVEL_BOUNDS_N
                start = starts.get(name, 100.0)
            elif name == FALL:
                lo, hi = FALL_BOUNDS_S
                start = starts.get(name, 0.2)
            elif name in described:
                start = starts.get(name, spec.value(name))
                if name == "mu_k" and "mu_s" not in free:
                    lo, hi = (r * spec.params.mu_s for r in MU_K_RATIO_RANGE)
                elif name in CALIBRATION_RANGES:
                    lo, hi = CALIBRATION_RANGES[name]
                elif start > 0:
                    lo, hi = start / RELATIVE_RANGE, start * RELATIVE_RANGE
                else:
                    lo, hi = -abs(start) - 1.0, abs(start) + 1.0
                lo, hi = max(lo, described[name]["lo"]), min(hi, described[name]["hi"])
            else:
                effect_name, key = name.split(".", 1)
                effect = next(e for e in spec.effects if e.name == effect_name)
                param = effect.parameters[key]
                lo, hi = param.lo, param.hi
                start = starts.get(name, effect.values[key])
            lo, hi = bounds.get(name, (lo, hi))
            if name == "mu_k" and "mu_s" not in free:
                hi = min(hi, 0.99 * spec.params.mu_s)
                lo = min(lo, 0.9 * hi)
            if not lo < hi:
                raise ModelError(f"free parameter {name}: empty range {lo:g} .. {hi:g}")
            start = min(max(start, lo), hi)
            log_scale = lo > 0 and hi / lo >= LOG_SCALE_RATIO
            out.append(FreeParameter(name, float(lo), float(hi), float(start), log_scale))
        names = [p.name for p in out]
        if len(set(names)) != len(names):
            raise ModelError(f"free parameters repeat: {', '.join(names)}")
        return cls(tuple(out))


def _resolve(spec: ModelSpec, name: str) -> str:
    """The canonical free name (``vs`` -> ``stribeck.vs``); unknown names list the choices."""
    if name in (LEVEL, FALL) or name in ModelParams.names():
        return name
    owner, sep, key = name.partition(".")
    if sep:
        for effect in spec.effects:
            if effect.name.lower() == owner.lower() and key in effect.parameters:
                return f"{effect.name}.{key}"
    else:
        owners = [e for e in spec.effects if name in e.parameters]
        if len(owners) == 1:
            return f"{owners[0].name}.{name}"
    known = ModelParams.names() + [LEVEL, FALL]
    known += [f"{e.name}.{k}" for e in spec.effects for k in e.parameters]
    raise ModelError(f"unknown free parameter {name!r}; choose from {', '.join(known)}")


def split_values(values: Mapping[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """(model and effect values for ModelSpec.with_values, steady-forcing values)."""
    forcing = {k: v for k, v in values.items() if k in (LEVEL, FALL)}
    model = {k: v for k, v in values.items() if k not in (LEVEL, FALL)}
    return model, forcing
