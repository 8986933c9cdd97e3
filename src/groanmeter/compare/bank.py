"""A bank of simulated steady releases over the ranges vehicles vary: calibration start points.

Coexisting stick-slip orbits make the calibration landscape discontinuous
(docs/model.md section 2.6: "the transient decides"), so a local optimizer needs a start in
the right basin, and a vehicle can sit anywhere in the calibrated ranges
(:data:`groanmeter.compare.space.CALIBRATION_RANGES`). A bank is a scrambled
Sobol sample of those ranges, every point simulated once under the steady
release (:mod:`groanmeter.compare.simulation`, each point on one of the
release shapes in turn) and its settled features kept as a
:class:`~groanmeter.compare.discrepancy.FeatureStack`. Screening a
measurement against every entry is one vectorized residual computation
(:func:`~groanmeter.compare.discrepancy.residual_matrix`), and the best
distinct entries start the local fits (:func:`nearest`). A bank with an
effect samples that effect's search box jointly with the calibrated
parameters.

Banks are built once (:func:`build`, on any executor's ``map``) and looked
up by key (bank version, names, ranges, size, seed, the effect): first among
the banks shipped with the package (``groanmeter/compare/banks/``, built by
``scripts/build_banks.py`` for the built-in effects), then in the cache
(``$GROANMETER_CACHE``, else ``$XDG_CACHE_HOME/groanmeter``, else
``~/.cache/groanmeter``), else built and cached (:func:`load`): a user's
effect costs its bank once. A change of the ranges, the effects' search
boxes or :data:`BANK_VERSION` (bumped whenever the simulation or the
features change what an entry holds) changes the key.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import qmc

from groanmeter.compare.discrepancy import SCALAR_COMPONENTS, FeatureStack, residual_matrix
from groanmeter.compare.features import SegmentFeatures
from groanmeter.compare.simulation import RELEASE_SHAPES, run_release
from groanmeter.compare.space import LEVEL, ParameterSpace, split_values
from groanmeter.effects.base import Effect
from groanmeter.errors import GroanmeterError, ModelError
from groanmeter.model.spec import ModelSpec

#: Changes whenever what an entry holds or how it is simulated changes.
BANK_VERSION = 8
#: Entries of a bank without an effect / with a built-in effect / with a user's effect (its
#: Python hooks simulate slower, so its bank, built on first use, is smaller).
BASELINE_SIZE = 2048
EFFECT_SIZE = 2048
USER_EFFECT_SIZE = 256


@dataclass(frozen=True)
class BankSpec:
    """What a bank samples: the base model, the free names and their space, size, seed."""

    base: ModelSpec
    space: ParameterSpace
    size: int
    seed: int = 0

    @property
    def effect(self) -> str | None:
        return self.base.effects[0].name if self.base.effects else None

    def key(self) -> str:
        text = json.dumps(
            {
                "version": BANK_VERSION,
                "params": self.base.params.to_dict(),
                "effects": [e.describe() for e in self.base.effects],
                "space": [[p.name, p.lo, p.hi, p.log_scale] for p in self.space.parameters],
                "size": self.size,
                "seed": self.seed,
                "fs_hz": self.base.fs_hz,
            },
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def points(self) -> list[tuple[int, dict[str, float], tuple[float, float]]]:
        """(index, free values, release shape) of every entry.

        The effect's parameters come from its
        :meth:`~groanmeter.effects.base.Effect.search_sample` when it has one
        (the last coordinates of each Sobol point), else from the space.
        """
        m = max(0, math.ceil(math.log2(self.size)))
        sobol = qmc.Sobol(self.space.size, scramble=True, seed=self.seed).random_base2(m)
        shapes = RELEASE_SHAPES
        out = []
        effect = type(self.base.effects[0]) if self.base.effects else None
        for i, u in enumerate(sobol[: self.size]):
            values = self.space.values(u)
            if effect is not None:
                values.update(effect_sample(effect, u, self.space, self.base.params))
            out.append((i, values, shapes[i % len(shapes)]))
        return out


def effect_sample(
    effect: type[Effect], u: np.ndarray, space: ParameterSpace, params
) -> dict[str, float]:
    """The effect's values at the unit point ``u`` of ``space`` (its own coordinates):
    from its :meth:`~groanmeter.effects.base.Effect.search_sample` when it has one,
    clipped to the space's box where the fits search, else from the space."""
    own = [f"{effect.name}.{k}" for k in effect.parameters]
    at = [space.names.index(n) for n in own]
    values = space.values(u)
    out = {n: values[n] for n in own}
    bounds = space.bounds()
    for key, value in (effect.search_sample(u[at], params) or {}).items():
        lo, hi = bounds[f"{effect.name}.{key}"]
        out[f"{effect.name}.{key}"] = min(max(value, lo), hi)
    return out


@dataclass
class Bank:
    """The simulated entries of a :class:`BankSpec` (failed simulations left out).

    Attributes
    ----------
    names : list of str
        Free names, the columns of ``values``.
    values : (N, k) array
    shapes : (N, 2) array
        Release shape of each entry: offset above the slip line (N), fall time (s).
    stack : FeatureStack
        The entries' settled features.
    """

    names: list[str]
    values: np.ndarray
    shapes: np.ndarray
    stack: FeatureStack

    def __len__(self) -> int:
        return self.values.shape[0]

    def save(self, path: Path) -> None:
        from groanmeter.io.atomic import atomic_path

        arrays = {
            "names": np.array(self.names),
            "values": self.values,
            "shapes": self.shapes,
            "cycle": self.stack.cycle.astype(np.float16),
            "band_centre_hz": self.stack.band_centre_hz,
            "band_share": self.stack.band_share.astype(np.float16),
            "order_ratios": self.stack.order_ratios.astype(np.float32),
        }
        arrays.update({f"scalar_{k}": v for k, v in self.stack.scalars.items()})
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as handle:
                np.savez_compressed(handle, **arrays)

    @classmethod
    def read(cls, path: Path) -> Bank:
        with np.load(path) as data:
            stack = FeatureStack(
                cycle=data["cycle"].astype(float),
                scalars={k: data[f"scalar_{k}"].astype(float) for k in SCALAR_COMPONENTS},
                band_centre_hz=data["band_centre_hz"].astype(float),
                band_share=data["band_share"].astype(float),
                order_ratios=data["order_ratios"].astype(float),
            )
            return cls([str(n) for n in data["names"]], data["values"], data["shapes"], stack)


#: Where the banks shipped with the package live.
SHIPPED_DIR = Path(__file__).parent / "banks"


def file_name(spec: BankSpec) -> str:
    return f"bank-{spec.effect or 'baseline'}-{spec.key()}.npz"


def cache_dir() -> Path:
    """Where banks are cached (module docstring)."""
    if os.environ.get("GROANMETER_CACHE"):
        return Path(os.environ["GROANMETER_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "groanmeter"


def entry(task: tuple[BankSpec, int, dict[str, float], tuple[float, float]]):
    """Simulate one bank entry (top level, so worker processes can run it): its settled
    features, or None without steady stick-slip."""
    spec, index, values, (offset_n, fall_s) = task
    model, forcing = split_values(values)
    try:
        run = run_release(
            spec.base.with_values(model),
            forcing.get(LEVEL, 100.0),
            fall_s=fall_s,
            offset_n=offset_n,
            fs_hz=spec.base.fs_hz,
        )
    except (GroanmeterError, ModelError):
        return index, None
    return index, run.features.overall


def build(
    spec: BankSpec,
    *,
    map_fn: Callable = map,
    progress: Callable[[int, int], None] | None = None,
) -> Bank:
    """Simulate every entry of ``spec`` (``map_fn``: an executor's ordered map)."""
    points = spec.points()
    tasks = [(spec, i, values, shape) for i, values, shape in points]
    segments: dict[int, SegmentFeatures] = {}
    for done, (index, segment) in enumerate(map_fn(entry, tasks), start=1):
        if segment is not None:
            segments[index] = segment
        if progress is not None:
            progress(done, len(tasks))
    if not segments:
        raise GroanmeterError("no bank entry gives steady stick-slip")
    kept = sorted(segments)
    by_index = {i: (values, shape) for i, values, shape in points}
    names = spec.space.names
    values = np.array([[by_index[i][0][n] for n in names] for i in kept])
    shapes = np.array([by_index[i][1] for i in kept], dtype=float)
    return Bank(names, values, shapes, FeatureStack.of([segments[i] for i in kept]))


def load(
    spec: BankSpec,
    *,
    map_fn: Callable = map,
    progress: Callable[[int, int], None] | None = None,
    build_missing: bool = True,
) -> Bank | None:
    """The bank of ``spec``: shipped, cached, or built (and cached) now; None when it is
    neither shipped nor cached and ``build_missing`` is False."""
    shipped = SHIPPED_DIR / file_name(spec)
    if shipped.is_file():
        return Bank.read(shipped)
    path = cache_dir() / file_name(spec)
    if path.is_file():
        try:
            return Bank.read(path)
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error):
            path.unlink(missing_ok=True)  # a damaged cache file is rebuilt
    if not build_missing:
        return None
    bank = build(spec, map_fn=map_fn, progress=progress)
    try:
        bank.save(path)
    except OSError:
        pass  # an unwritable cache only costs the next run the build
    return bank


def nearest(
    bank: Bank, measured: SegmentFeatures, k: int, *, min_distance: float = 0.08, space=None
) -> list[dict[str, float]]:
    """The free values of the ``k`` bank entries closest to ``measured`` (by E), at least
    ``min_distance`` apart in the unit box of ``space`` (default: not checked)."""
    errors = residual_matrix(measured, bank.stack).error
    order = np.argsort(errors)
    chosen: list[int] = []
    units = None
    if space is not None:
        units = np.array(
            [space.unit(dict(zip(bank.names, row, strict=True))) for row in bank.values]
        )
    for i in order:
        if units is not None and any(
            np.max(np.abs(units[i] - units[j])) < min_distance for j in chosen
        ):
            continue
        chosen.append(int(i))
        if len(chosen) == k:
            break
    return [dict(zip(bank.names, bank.values[i], strict=True)) for i in chosen]
