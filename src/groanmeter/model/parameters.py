"""Parameters of the 4-DOF torsional stick-slip model (paper Fig. 1, docs/model.md section 2.1).

Coordinates theta = [d, r, b, t]: drive (powertrain reduced to the ring gear),
brake rotor, brake caliper/knuckle, tire plus equivalent vehicle inertia.
Defaults are the paper's; ``kd`` is reconstructed from the garbled text and
``rb``, ``mu_s``, ``mu_k`` are the values that reproduce the paper's Case I
results (docs/model.md section 3).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields

from groanmeter.errors import ModelError


def _p(default: float, unit: str, doc: str, lo: float = 0.0, hi: float = float("inf")):
    return field(default=default, metadata={"unit": unit, "doc": doc, "lo": lo, "hi": hi})


@dataclass(frozen=True)
class ModelParams:
    """Inertias, stiffnesses, dampings, drive torque and friction of the model."""

    Jd: float = _p(9.54, "kg m^2", "drive inertia reduced to the ring gear (eq. 2)", lo=1e-9)
    Jr: float = _p(0.652, "kg m^2", "brake rotor with hub and rim", lo=1e-9)
    Jb: float = _p(0.189, "kg m^2", "brake caliper / knuckle", lo=1e-9)
    Jt: float = _p(73.1, "kg m^2", "tire plus 0.5 mv rt^2 of the vehicle", lo=1e-9)
    kd: float = _p(8790.0, "N m/rad", "driveline stiffness (eq. 2)", lo=1e-9)
    kt: float = _p(22000.0, "N m/rad", "tire torsional stiffness", lo=1e-9)
    kb: float = _p(68000.0, "N m/rad", "caliper / knuckle to ground stiffness", lo=1e-9)
    cd: float = _p(1.15, "N m s/rad", "driveline damping")
    dd: float = _p(23.9, "N m s/rad", "drive to ground damping")
    ct: float = _p(13.0, "N m s/rad", "tire torsional damping")
    cb: float = _p(4.53, "N m s/rad", "caliper / knuckle damping")
    dt: float = _p(600.0, "N m s/rad", "tire / vehicle to ground damping (600 Case I, 200 Case II)")
    Td: float = _p(76.8, "N m", "creep drive torque at the wheel, 0.5 ntr nfd Te", lo=-1e6, hi=1e6)
    rb: float = _p(0.12, "m", "effective brake radius", lo=1e-6)
    mu_s: float = _p(0.6, "-", "static friction coefficient", lo=1e-9)
    mu_k: float = _p(0.4, "-", "kinetic friction coefficient", lo=1e-9)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or value != value:
                raise ModelError(f"parameter {f.name}={value!r} must be a number")
            lo, hi = f.metadata["lo"], f.metadata["hi"]
            if not lo <= value <= hi:
                raise ModelError(
                    f"parameter {f.name}={value:g} {f.metadata['unit']} is not physical "
                    f"(allowed {lo:g} .. {hi:g})"
                )
        if self.mu_k > self.mu_s:
            raise ModelError(f"mu_k={self.mu_k:g} must not exceed mu_s={self.mu_s:g}")

    # -- derived -------------------------------------------------------------
    @property
    def slip_line_force_n(self) -> float:
        """Fn_hat = Td / (rb mu_s), the normal force below which the brake slips (N)."""
        return self.Td / (self.rb * self.mu_s)

    # -- construction --------------------------------------------------------
    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def describe(cls) -> dict[str, dict]:
        """Name -> {default, unit, doc, lo, hi} for help texts and fitting bounds."""
        return {f.name: {"default": f.default, **f.metadata} for f in fields(cls)}

    def replace(self, **overrides: float) -> ModelParams:
        """A copy with some parameters changed; unknown names are an error."""
        unknown = sorted(set(overrides) - set(self.names()))
        if unknown:
            raise ModelError(
                f"unknown model parameter(s) {', '.join(unknown)}; known: {', '.join(self.names())}"
            )
        return dataclasses.replace(self, **{k: float(v) for k, v in overrides.items()})

    def to_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in self.names()}
