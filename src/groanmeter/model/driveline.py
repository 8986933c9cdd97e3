"""Driveline reduction to the ring gear (paper Fig. 16, eqs. 1-2)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DrivelineComponents:
    """Component inertias (kg m^2), stiffnesses (N m/rad) and ratios of paper Fig. 16."""

    Je: float = 0.2
    Jtc: float = 0.1
    Jtr1: float = 0.02
    Jtr2: float = 0.01
    Jfd1: float = 0.005
    Jfd2: float = 0.05
    kis: float = 20000.0
    kos: float = 35000.0
    kps: float = 30000.0
    ka: float = 10000.0
    ntr: float = 2.4
    nfd: float = 3.2
    Te: float = 20.0


def reduce_driveline(c: DrivelineComponents = DrivelineComponents()) -> dict[str, float]:
    """Equivalent drive inertia Jd (kg m^2), stiffness kd (N m/rad) and torque Td (N m).

    Eq. (1): Jeq1 = ntr^2 (Je + Jtc + Jtr1) + Jtr2,
    keq1 = (1/(ntr^2 kis) + 1/kos + 1/kps)^-1.
    Eq. (2): Jd = 0.5 (nfd^2 (Jeq1 + Jfd1) + Jfd2), kd = (2/(nfd^2 keq1) + 1/ka)^-1,
    with half the final-drive side per wheel; Td = 0.5 ntr nfd Te.
    """
    jeq1 = c.ntr**2 * (c.Je + c.Jtc + c.Jtr1) + c.Jtr2
    keq1 = 1.0 / (1.0 / (c.ntr**2 * c.kis) + 1.0 / c.kos + 1.0 / c.kps)
    jd = 0.5 * (c.nfd**2 * (jeq1 + c.Jfd1) + c.Jfd2)
    kd = 1.0 / (2.0 / (c.nfd**2 * keq1) + 1.0 / c.ka)
    td = 0.5 * c.ntr * c.nfd * c.Te
    return {"Jd": jd, "kd": kd, "Td": td, "Jeq1": jeq1, "keq1": keq1}


def tire_vehicle_inertia(jtire: float = 0.65, mv: float = 1500.0, rt: float = 0.31) -> float:
    """Jt = Jtire + 0.5 mv rt^2 (kg m^2): one wheel carries half the vehicle.

    With the paper's tyre-wheel 0.65 kg m^2 this gives 72.7; Fig. 1 uses 73.1.
    """
    return jtire + 0.5 * mv * rt**2
