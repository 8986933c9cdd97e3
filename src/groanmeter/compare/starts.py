"""Where a calibration starts: the nearest bank entries and the effects' own hints.

- :func:`bank_starts`: the entries of the calibration bank
  (:mod:`groanmeter.compare.bank`) nearest the measurement, for the names
  both share; with an effect, that effect's bank (its parameters sampled
  jointly with the calibrated ones).
- :func:`scan_starts`: points of an effect's own parameters where its bank
  samples them, for a search at a calibration already found.
- :func:`hint_starts`: an effect's :meth:`~groanmeter.effects.base.Effect.search_starts`
  from the residual of the model without it (e.g. caliper_mode puts the
  upper slipping mode at the residual's slipping-phase peak), each at the
  levels of the fit's level line when the level is free.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from scipy.stats import qmc

from groanmeter.compare import bank
from groanmeter.compare.discrepancy import compare_features
from groanmeter.compare.features import Features
from groanmeter.compare.simulation import COMPARE_FS_HZ, run_release
from groanmeter.compare.space import CALIBRATED, LEVEL, ParameterSpace
from groanmeter.effects.base import Effect
from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.model.spec import ModelSpec

#: The base class's search_starts (no hint): effects that keep it give no start points.
_NO_STARTS = Effect.search_starts.__func__


def neutral_effect(cls: type[Effect]) -> Effect:
    """The effect with every parameter at its lower bound: its vanishing limit (for the
    built-ins: no viscous term, no clearance, an instantaneous Stribeck drop, a vanishing
    caliper mass, no ripple, a negligible lag)."""
    return cls(**{key: spec.lo for key, spec in cls.parameters.items()})


#: A candidate's parameters are searched up to this factor times their default.
SEARCH_FACTOR = 8.0


def search_bounds(cls: type[Effect]) -> dict[str, tuple[float, float]]:
    """Where a candidate's parameters are searched: from the vanishing limit to a typical
    scale, ``[lo, min(hi, SEARCH_FACTOR * default)]``.

    A parameter whose default is its lower bound spans the first 1 /
    :data:`SEARCH_FACTOR` of its bounds; a positive lower bound more than
    ``SEARCH_FACTOR**2`` below the default is raised to ``default /
    SEARCH_FACTOR**2`` (a log-scaled search would spend its points on decades
    of an effect that has already vanished). The declared bounds are limits of
    validity, often decades wide.
    """
    out = {}
    for key, spec in cls.parameters.items():
        lo = spec.lo
        if spec.default > spec.lo:
            hi = min(spec.hi, SEARCH_FACTOR * spec.default) if spec.default > 0 else spec.hi
            if lo > 0:
                lo = max(lo, spec.default / SEARCH_FACTOR**2)
        else:
            hi = spec.lo + (spec.hi - spec.lo) / SEARCH_FACTOR
        out[f"{cls.name}.{key}"] = (lo, hi)
    return out


def bank_spec(effect: type[Effect] | None = None) -> bank.BankSpec:
    """The install-wide bank: the paper's model at the comparison rate, every calibrated
    parameter (:data:`~groanmeter.compare.space.CALIBRATED`) over its range and, with
    ``effect``, that effect's search box (:func:`search_bounds`) sampled jointly."""
    model = ModelSpec(fs_hz=COMPARE_FS_HZ)
    if effect is None:
        return bank.BankSpec(model, ParameterSpace.create(model, CALIBRATED), bank.BASELINE_SIZE)
    model = model.with_effects([neutral_effect(effect)])
    own = [f"{effect.name}.{k}" for k in effect.parameters]
    space = ParameterSpace.create(model, [*CALIBRATED, *own], bounds=search_bounds(effect))
    built_in = effect.__module__.startswith("groanmeter.effects.")
    return bank.BankSpec(model, space, bank.EFFECT_SIZE if built_in else bank.USER_EFFECT_SIZE)


def bank_starts(
    measured: Features,
    names: Sequence[str],
    k: int,
    *,
    effect: type[Effect] | None = None,
    map_fn: Callable = map,
    progress: Callable[[int, int], None] | None = None,
    build_missing: bool = True,
) -> list[dict[str, float]]:
    """The ``k`` bank entries nearest ``measured`` (distinct), as start points of
    ``names`` (values of other names, e.g. ones the user fixed, are dropped); none when
    the bank is not there and ``build_missing`` is False.

    The bank samples the calibrated parameters around the paper's model, so a
    start is where a model that looks like the measurement lies; the fit then
    moves from there with the user's fixed values in place.
    """
    spec = bank_spec(effect)
    loaded = bank.load(spec, map_fn=map_fn, progress=progress, build_missing=build_missing)
    if loaded is None:
        return []
    nearest = bank.nearest(loaded, measured.overall, k, space=spec.space)
    return [{n: v for n, v in point.items() if n in names} for point in nearest]


def hint_starts(
    measured: Features,
    spec: ModelSpec,
    effects: Sequence[type[Effect]],
    names: Sequence[str],
    *,
    levels_n: Sequence[float],
    slip_residual_hz: float | None = None,
) -> list[dict[str, float]]:
    """The effects' own start points (module docstring), named for the fit.

    ``slip_residual_hz``: the dominant frequency of the cycle residual while
    slipping of the model without the effects; default: measured at the level
    of ``levels_n`` whose orbit is nearest the measured frequency.
    """
    hinted = [cls for cls in effects if cls.search_starts.__func__ is not _NO_STARTS]
    if not hinted:
        return []
    if slip_residual_hz is None:
        plain = spec.with_effects([neutral_effect(cls) for cls in hinted])
        residuals = []
        for level in levels_n:
            try:
                run = run_release(
                    plain, level, target_hz=measured.overall.frequency_hz, fs_hz=spec.fs_hz
                )
            except (GroanmeterError, ModelError):
                continue
            residuals.append(compare_features(measured, run.features))
        if not residuals:
            return []
        nearest = min(residuals, key=lambda d: abs(d.components["frequency_hz"].error))
        slip_residual_hz = nearest.slip_residual_hz
    with_level = LEVEL in names
    levels = [{LEVEL: v} for v in levels_n] if with_level else [{}]
    points = []
    for cls in hinted:
        for point in cls.search_starts(spec.params, slip_residual_hz):
            named = {f"{cls.name}.{k}": v for k, v in point.items()}
            for level in levels:
                candidate = {**named, **level}
                if set(candidate) <= set(names):
                    points.append(candidate)
    return points


#: Points of an effect's own parameters a candidate's hint search scans (Sobol).
SCAN_POINTS = 16


def scan_starts(cls: type[Effect], params, n: int = SCAN_POINTS, seed: int = 0) -> list[dict]:
    """``n`` values of the effect's parameters, spread where its bank samples them
    (:func:`groanmeter.compare.bank.effect_sample` on a Sobol sequence of its own
    coordinates), named for the fit. ``params``: the model they are added to.

    A start from the vanishing limit descends into the nearest dip of the error, and a
    scan of the whole box with the calibration spends its points on calibrations; these
    points hold the calibration and spread the effect alone.
    """
    model = ModelSpec(fs_hz=COMPARE_FS_HZ).with_effects([neutral_effect(cls)])
    own = [f"{cls.name}.{k}" for k in cls.parameters]
    space = ParameterSpace.create(model, own, bounds=search_bounds(cls))
    sobol = qmc.Sobol(len(own), scramble=True, seed=seed).random_base2(math.ceil(math.log2(n)))
    return [bank.effect_sample(cls, u, space, params) for u in sobol[:n]]
