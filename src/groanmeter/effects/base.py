"""The base class of a physical effect and the plug-in points it may act on.

An effect is a short class: its parameters (with units and bounds), a
docstring on its physics, a ``signature`` (what it changes in measured
data, used by ``diagnose``) and one or more hooks below. Every hook has a
neutral default, so a model with no effects is exactly the paper's model.

Plug-in points (see :class:`groanmeter.model.system.ModelSystem`):

- ``friction_coefficient(v, mu_k, mu_s)``: the sliding friction law mu(v);
- ``friction_torque(v, fn, rb)``: an extra friction torque while slipping (N m);
- ``normal_force(t, fn)``: the path from commanded to actual normal force (N);
- ``drive_torque(t, td)``: the drive torque history (N m);
- ``extra_dofs(params)``: extra degrees of freedom attached to the model;
- ``nonlinear_force(theta, omega, params)``: state-dependent generalized forces.

The fast solver evaluates the three state-dependent hooks (friction
coefficient, friction torque, nonlinear force) along each step; an effect
may name a compiled kernel (``kernel`` + ``kernel_params``) so this runs at
compiled speed, otherwise its Python hooks are called (slower, same result).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from groanmeter.errors import ModelError


@dataclass(frozen=True)
class EffectParam:
    """One effect parameter: default, plausible bounds, unit and meaning."""

    default: float
    lo: float
    hi: float
    unit: str
    doc: str


@dataclass(frozen=True)
class ExtraDof:
    """An extra rotational degree of freedom attached to model coordinate ``attach``.

    Adds a coordinate of inertia ``inertia`` (kg m^2) joined to ``attach``
    (one of ``d``, ``r``, ``b``, ``t``) by ``stiffness`` (N m/rad) and
    ``damping`` (N m s/rad), optionally grounded by ``ground_stiffness`` and
    ``ground_damping``.
    """

    name: str
    inertia: float
    attach: str
    stiffness: float
    damping: float = 0.0
    ground_stiffness: float = 0.0
    ground_damping: float = 0.0


class Effect:
    """A physical effect the paper's model lacks. Subclass and set the class attributes.

    Parameters are given as keyword arguments; omitted ones take their
    default, values outside ``[lo, hi]`` are an error.
    """

    name: ClassVar[str] = ""
    parameters: ClassVar[dict[str, EffectParam]] = {}
    #: What the effect changes in a recording, in words (for ``diagnose``).
    signature: ClassVar[str] = ""
    #: False when the effect cannot be seen in acceleration/sound channels alone.
    identifiable_from_acceleration: ClassVar[bool] = True
    #: When not identifiable: the data that would make it identifiable, in words
    #: (``diagnose`` reports it; empty: a generic phrase by the effect's plug-in point).
    identifiable_with: ClassVar[str] = ""
    #: Optional compiled twin of the state-dependent hooks for the fast solver: the
    #: name of a kernel in ``groanmeter.sim._kernels.KERNELS`` (with
    #: :meth:`kernel_params` giving its parameter row). It must compute exactly what
    #: the Python hooks compute; effects without one run on the slower Python path.
    kernel: ClassVar[str | None] = None
    #: Set by :func:`~groanmeter.effects.registry.load_effect_file` on the classes a
    #: user's file defines (its path): their instances unpickle by loading the file.
    source_file: ClassVar[str | None] = None

    def __init__(self, **values: float):
        unknown = sorted(set(values) - set(self.parameters))
        if unknown:
            raise ModelError(
                f"effect {self.name!r} has no parameter(s) {', '.join(unknown)}; "
                f"it has {', '.join(self.parameters) or 'none'}"
            )
        self.values: dict[str, float] = {}
        for key, spec in self.parameters.items():
            value = float(values.get(key, spec.default))
            if not (spec.lo <= value <= spec.hi):
                raise ModelError(
                    f"effect {self.name!r}: {key}={value:g} {spec.unit} outside "
                    f"[{spec.lo:g}, {spec.hi:g}]"
                )
            self.values[key] = value

    def __getattr__(self, key: str) -> float:
        values = self.__dict__.get("values", {})
        if key in values:
            return values[key]
        raise AttributeError(key)

    def __repr__(self) -> str:
        args = ",".join(
            f"{k}={np.format_float_positional(v, trim='-')}" for k, v in self.values.items()
        )
        return f"{self.name}:{args}" if args else self.name

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.values == self.values

    def __hash__(self) -> int:
        return hash((type(self), tuple(sorted(self.values.items()))))

    def describe(self) -> dict:
        return {"effect": self.name, "params": dict(self.values)}

    def kernel_params(self, system) -> np.ndarray:
        """Parameter row (at most 4 floats) of :attr:`kernel` for ``system`` (a ModelSystem)."""
        raise NotImplementedError(f"effect {self.name!r} declares no compiled kernel")

    # -- plug-in points (neutral defaults) ----------------------------------
    def friction_coefficient(
        self, slip_speed: np.ndarray | float, mu_k: float, mu_s: float
    ) -> np.ndarray | float | None:
        """Sliding friction coefficient mu(|v|) (-) at slip speed |v| (rad/s), or None.

        None keeps the paper's constant mu_k. At most one effect may set it.
        """
        return None

    def friction_torque(
        self, slip_speed: np.ndarray | float, normal_force: np.ndarray | float, rb: float
    ) -> np.ndarray | float | None:
        """Extra friction torque magnitude (N m) opposing the slip at |v| (rad/s), or None."""
        return None

    def normal_force(self, time_s: np.ndarray, force_n: np.ndarray) -> np.ndarray | None:
        """Actual normal force (N) on a uniform time grid from the commanded one, or None."""
        return None

    def drive_torque(self, time_s: np.ndarray, torque_nm: np.ndarray) -> np.ndarray | None:
        """Drive torque (N m) on a time grid from the nominal one, or None."""
        return None

    def extra_dofs(self, params) -> list[ExtraDof]:
        """Extra degrees of freedom this effect adds to the model."""
        return []

    def nonlinear_force(self, theta: np.ndarray, omega: np.ndarray, params) -> np.ndarray | None:
        """Generalized forces (N m) on all coordinates from state, or None.

        ``theta``, ``omega`` are the full coordinate vectors (4 + extra DOFs).
        """
        return None

    # -- search hints for diagnose (optional) --------------------------------
    @classmethod
    def search_sample(cls, u: np.ndarray, params) -> dict[str, float] | None:
        """The parameter values at point ``u`` of the unit box (one coordinate per
        parameter, in order) where a search from scratch should look, or None.

        The calibration bank samples an effect's parameters here. None (the
        default): each parameter over ``diagnose``'s search box, on a log scale
        when it spans a decade. An effect whose parameters act through a
        combination (a mode frequency, a damping ratio) can sample that instead,
        so the samples fall where the effect changes the groan.
        """
        return None

    @classmethod
    def search_starts(cls, params, slip_residual_hz: float) -> list[dict[str, float]]:
        """Parameter sets worth trying first when fitting this effect, or ``[]``.

        ``diagnose`` passes the model being fitted (ModelParams) and the dominant
        frequency (Hz) of the calibrated baseline's cycle residual while slipping
        (NaN when unknown); an effect that puts a signature there can turn it into
        start points of its parameters (by name, without the effect prefix;
        omitted ones take the fit's start). The fit still scans its whole box.
        """
        return []
