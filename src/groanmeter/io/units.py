"""The one unit table: per quantity the units accepted and their size in the canonical unit.

Every reader's channels pass through :func:`canonical_channel` (in
:func:`groanmeter.io.readers.open_recording`): a channel in a known unit is
converted to its quantity's canonical unit through its ``scale``, so every
command sees accelerations in g, sound pressures in Pa, forces in N and
pressures in bar (docs/format.md). A unit is matched as spelled, then
ignoring case unless that is ambiguous (``mPa`` is millipascal, ``MPa``
megapascal); spaces are ignored, ``²`` is ``^2`` and ``µ``/``μ`` is ``u``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from groanmeter.errors import RecordingError
from groanmeter.io.recording import Channel

#: Standard gravity, m/s^2 per g.
STANDARD_GRAVITY_M_S2 = 9.80665

#: The unit every channel of a quantity is read in.
CANONICAL_UNITS = {
    "acceleration": "g",
    "sound_pressure": "Pa",
    "force": "N",
    "pressure": "bar",
    "velocity": "m/s",
    "displacement": "m",
}

_G = STANDARD_GRAVITY_M_S2
_RPM_RAD_S = 2.0 * math.pi / 60.0

#: Quantity -> {unit as spelled: (canonical unit, canonical units per unit)}. Angular
#: velocities and displacements have their own canonical units (rad/s, rad).
UNITS: dict[str, dict[str, tuple[str, float]]] = {
    "acceleration": {
        "g": ("g", 1.0),
        "gn": ("g", 1.0),
        "g0": ("g", 1.0),
        "m/s^2": ("g", 1.0 / _G),
        "m/s2": ("g", 1.0 / _G),
        "m/s/s": ("g", 1.0 / _G),
        "mm/s^2": ("g", 1e-3 / _G),
        "mm/s2": ("g", 1e-3 / _G),
        "ft/s^2": ("g", 0.3048 / _G),
    },
    "sound_pressure": {
        "Pa": ("Pa", 1.0),
        "mPa": ("Pa", 1e-3),
        "uPa": ("Pa", 1e-6),
    },
    "force": {
        "N": ("N", 1.0),
        "daN": ("N", 10.0),
        "kN": ("N", 1000.0),
        "lbf": ("N", 4.4482216152605),
    },
    "pressure": {
        "bar": ("bar", 1.0),
        "mbar": ("bar", 1e-3),
        "hPa": ("bar", 1e-3),
        "Pa": ("bar", 1e-5),
        "kPa": ("bar", 1e-2),
        "MPa": ("bar", 10.0),
        "psi": ("bar", 6894.757293168e-5),
        "atm": ("bar", 1.01325),
    },
    "velocity": {
        "m/s": ("m/s", 1.0),
        "mm/s": ("m/s", 1e-3),
        "in/s": ("m/s", 0.0254),
        "km/h": ("m/s", 1.0 / 3.6),
        "rad/s": ("rad/s", 1.0),
        "rpm": ("rad/s", _RPM_RAD_S),
        "1/min": ("rad/s", _RPM_RAD_S),
    },
    "displacement": {
        "m": ("m", 1.0),
        "mm": ("m", 1e-3),
        "um": ("m", 1e-6),
        "in": ("m", 0.0254),
        "rad": ("rad", 1.0),
        "deg": ("rad", math.pi / 180.0),
    },
}

#: Quantities whose channels are kept as stored when their unit is unknown: only
#: compare/fit/diagnose read them, and they report such a channel as not usable as
#: the normal force (compare.features.BrakeInput.unusable_reason) instead of refusing
#: the whole recording.
LENIENT_QUANTITIES = ("force", "pressure")


def _normal(unit: str) -> str:
    return unit.strip().replace(" ", "").replace("²", "^2").replace("µ", "u").replace("μ", "u")


def _ambiguous() -> set[str]:
    spellings: dict[str, set[str]] = {}
    for table in UNITS.values():
        for spelled in table:
            spellings.setdefault(spelled.lower(), set()).add(spelled)
    return {key for key, spelled in spellings.items() if len(spelled) > 1}


#: Lower-case units spelled differently in different quantities (``mpa``: mPa, MPa).
_AMBIGUOUS = _ambiguous()


def lookup(quantity: str, unit: str) -> tuple[str, float] | None:
    """``(canonical unit, canonical units per unit)`` of ``unit`` for ``quantity``, or None."""
    table = UNITS.get(quantity, {})
    key = _normal(unit)
    if key in table:
        return table[key]
    if key.lower() in _AMBIGUOUS:
        return None
    folded = [spelled for spelled in table if spelled.lower() == key.lower()]
    return table[folded[0]] if folded else None


def accepted(quantity: str) -> list[str]:
    """The units accepted for ``quantity``, as spelled in :data:`UNITS`."""
    return list(UNITS.get(quantity, {}))


def quantity_from_unit(unit: str) -> str:
    """The quantity a unit measures: ``g`` -> acceleration, ``Pa`` -> sound_pressure, ...

    For bench formats that give only a unit. Pa is taken as sound pressure
    (microphones); hydraulic pressure comes in bar, kPa, MPa or psi. Unknown
    or empty units give ``other``.
    """
    for quantity in UNITS:
        if unit.strip() and lookup(quantity, unit) is not None:
            return quantity
    return "other"


def _lower_keys(quantity: str) -> dict[str, float]:
    return {spelled.lower(): factor for spelled, (_, factor) in UNITS[quantity].items()}


#: Force units (spaces removed, lower case) -> N per unit (read by compare.features).
FORCE_UNITS_N = _lower_keys("force")
#: Pressure units (spaces removed, lower case; "mpa" is MPa) -> bar per unit.
PRESSURE_UNITS_BAR = _lower_keys("pressure")


def canonical_channel(channel: Channel, path: str | Path | None) -> Channel:
    """``channel`` in its quantity's canonical unit (unit renamed, ``scale`` multiplied).

    A channel of quantity ``other`` or without a unit is returned as it is,
    and so is a force or pressure channel in an unknown unit
    (:data:`LENIENT_QUANTITIES`).

    Raises
    ------
    RecordingError
        An acceleration, sound-pressure, velocity or displacement channel in
        a unit not in :data:`UNITS`; the message names the file, the
        channel, the unit and the accepted units.
    """
    if channel.quantity not in UNITS or not channel.unit.strip():
        return channel
    found = lookup(channel.quantity, channel.unit)
    if found is None:
        if channel.quantity in LENIENT_QUANTITIES:
            return channel
        raise RecordingError(
            path,
            f"channel {channel.name!r} ({channel.quantity}) has unknown unit {channel.unit!r}; "
            f"accepted: {', '.join(accepted(channel.quantity))} (or quantity 'other')",
        )
    unit, factor = found
    if unit == channel.unit and factor == 1.0:
        return channel
    return dataclasses.replace(channel, unit=unit, scale=channel.scale * factor)
