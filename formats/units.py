"""Units of the channel map and their conversion to SI (the one place it happens).

Every unit a ``[channels]`` entry may name (``docs/interfaces.md``, "Channels and units") has a physical
dimension and a factor to the SI unit of that dimension. A canonical channel accepts only units
of its own dimension; wheel speeds (angular, rad/s inside) also accept linear speeds, which are
divided by the rolling radius at import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from filters.errors import UnitError
from filters.layout import canonical_unit, is_wheel_speed_channel

SPEED = "speed"
ANGLE = "angle"
ANGULAR_RATE = "angular rate"
ACCELERATION = "acceleration"

# Standard gravity, m/s^2 (CGPM 1901; ISO 80000-3).
STANDARD_GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class Unit:
    """A unit of the channel map: ``si = value * factor`` in the dimension's SI unit."""

    name: str
    dimension: str
    factor: float


UNITS: dict[str, Unit] = {
    u.name: u
    for u in (
        Unit("m/s", SPEED, 1.0),
        Unit("km/h", SPEED, 1.0 / 3.6),
        Unit("mph", SPEED, 0.44704),  # international mile 1609.344 m per 3600 s
        Unit("rad", ANGLE, 1.0),
        Unit("deg", ANGLE, math.pi / 180.0),
        Unit("rad/s", ANGULAR_RATE, 1.0),
        Unit("deg/s", ANGULAR_RATE, math.pi / 180.0),
        Unit("rpm", ANGULAR_RATE, 2.0 * math.pi / 60.0),
        Unit("m/s^2", ACCELERATION, 1.0),
        Unit("g", ACCELERATION, STANDARD_GRAVITY_M_S2),
    )
}

_SI_DIMENSION = {"m/s": SPEED, "rad": ANGLE, "rad/s": ANGULAR_RATE, "m/s^2": ACCELERATION}


def channel_dimension(canonical: str) -> str:
    """The physical dimension of a canonical channel (from its SI unit in ``filters.layout``)."""
    return _SI_DIMENSION[canonical_unit(canonical)]


def is_wheel_speed(canonical: str) -> bool:
    """A wheel speed of any layout (``wheel_speed_<axle tag><l|r>``, filters.layout.WHEEL_SPEED_PATTERN)."""
    return is_wheel_speed_channel(canonical)


def parse_unit(name: object, *, canonical: str, path=None) -> Unit:
    """Check that ``name`` is a known unit that fits ``canonical``; raise :class:`UnitError` if not."""
    if not isinstance(name, str) or name.strip() not in UNITS:
        meant = declared_unit(name)   # "deg/sec", "kph", "DEG/S", "°/s": refused, but named
        raise UnitError(
            f"[channels] {canonical}: unknown unit {name!r}; expected one of {', '.join(UNITS)}",
            path=path,
            hint=(f'did you mean unit = "{meant}"? write it so' if meant is not None
                  else "write the unit the log's values are in, exactly as listed"),
        )
    unit = UNITS[name.strip()]
    wanted = channel_dimension(canonical)
    if unit.dimension == wanted:
        return unit
    if is_wheel_speed(canonical) and unit.dimension == SPEED:
        return unit  # linear wheel speed: divided by the rolling radius at import
    allowed = [u.name for u in UNITS.values() if u.dimension == wanted]
    if is_wheel_speed(canonical):
        allowed += [u.name for u in UNITS.values() if u.dimension == SPEED]
    raise UnitError(
        f"[channels] {canonical}: unit {unit.name!r} measures {unit.dimension}, but {canonical} needs {wanted}; "
        f"expected one of {', '.join(allowed)}",
        path=path,
        hint="fix the unit or map the channel to another signal",
    )


# How logs and databases write the units of UNITS (a DBC's signal unit, a table header's "[km/h]",
# a units row): lower case, without brackets or spaces -> the name in UNITS
_DECLARED = {
    "m/s": "m/s", "mps": "m/s", "km/h": "km/h", "kmh": "km/h", "kph": "km/h", "km/hr": "km/h", "mph": "mph",
    "rad": "rad", "deg": "deg", "\u00b0": "deg", "degree": "deg", "degrees": "deg", "grad": "deg",
    "rad/s": "rad/s", "deg/s": "deg/s", "\u00b0/s": "deg/s", "dps": "deg/s", "degree/s": "deg/s",
    "rad/sec": "rad/s", "deg/sec": "deg/s", "\u00b0/sec": "deg/s", "degrees/s": "deg/s", "degrees/sec": "deg/s",
    "m/sec": "m/s", "km/hour": "km/h", "kmph": "km/h", "rev/min": "rpm", "m/sec^2": "m/s^2", "m/sec2": "m/s^2",
    "rpm": "rpm", "1/min": "rpm", "u/min": "rpm", "r/min": "rpm", "min-1": "rpm", "min^-1": "rpm",
    "m/s^2": "m/s^2", "m/s2": "m/s^2", "m/s\u00b2": "m/s^2", "m/s/s": "m/s^2", "m/(s^2)": "m/s^2", "g": "g",
}


def declared_unit(text: object) -> str | None:
    """The unit of :data:`UNITS` that a log's own unit text names ("km/h", "[°/s]", "m/s²"), or None."""
    if not isinstance(text, str):
        return None
    key = text.strip().strip("[]()").replace(" ", "").lower()
    return _DECLARED.get(key)


def unit_contradiction(declared_text: object, configured: str, canonical: str) -> str | None:
    """A warning when the log's own unit for a channel's source is another unit of the same
    dimension than sideslip.toml's (a km/h signal mapped as m/s): the values would be converted
    by the wrong factor. None when they agree, or the log's unit is unknown or of another dimension
    (a DBC's unit text is often loose; sideslip.toml decides, as it always has)."""
    declared = declared_unit(declared_text)
    if declared is None or declared == configured or configured not in UNITS:
        return None
    if UNITS[declared].dimension != UNITS[configured].dimension:
        return None
    return (f"{canonical}: the log gives its source's unit as {str(declared_text).strip()!r} but sideslip.toml "
            f"says unit = {configured!r}; converted as {configured!r} (a factor "
            f"{UNITS[declared].factor / UNITS[configured].factor:.4g} apart): check which is right")
