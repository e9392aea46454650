"""Vehicle parameters: frozen, validated dataclasses loaded from ``vehicle.toml``.

Symbols follow the paper's nomenclature (Morrison & Cebon 2016, p. 1602); the TOML schema is in
``docs/interfaces.md`` ("vehicle.toml"). All values SI: kg, kg m^2, m, N/rad, N m/rad, N m s/rad, N.
The representative values shipped in ``examples/vehicle.toml`` are typical of a UK 38 t 4x2
tractor with a laden tri-axle semitrailer; they are not a measured vehicle.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

from filters.errors import ConfigError

GRAVITY_M_S2 = 9.81
# Given static axle loads must carry the vehicle's weight to within this fraction (weighbridge
# readings and catalogue masses rarely agree better than a few per cent).
STATIC_LOAD_TOLERANCE = 0.05


@dataclass(frozen=True)
class Tractor:
    mass: float                     # m1, whole mass, kg
    sprung_mass: float              # m1s, kg
    yaw_inertia: float              # I1zz, whole mass about its CoG, kg m^2
    roll_inertia: float             # I1sxx, sprung mass about its own CoG, kg m^2
    yaw_roll_product: float         # I1sxz, kg m^2
    front_axle: float               # l1f, CoG to front axle (ahead), m
    rear_axle: float                # l1r, CoG to rear axle (behind), m
    hitch: float                    # l1c, CoG to hitch (behind), m
    roll_axis_to_cog: float         # h1sr, roll axis up to sprung-mass CoG, m
    roll_axis_to_hitch: float       # h1cr, roll axis up to hitch, m
    roll_stiffness: float           # K1*, composite, N m/rad
    roll_damping: float             # C1*, composite, N m s/rad
    front_cornering_stiffness: float  # C_alpha(0),1f, whole axle, N/rad
    rear_cornering_stiffness: float   # C_alpha(0),1r, whole axle, N/rad
    front_tyres: int                # N_a,1f
    rear_tyres: int                 # N_a,1r


@dataclass(frozen=True)
class Trailer:
    mass: float                     # m2, kg
    sprung_mass: float              # m2s, kg
    yaw_inertia: float              # I2zz, kg m^2
    roll_inertia: float             # I2sxx, kg m^2
    yaw_roll_product: float         # I2sxz, kg m^2
    hitch: float                    # l2c, hitch to CoG (the hitch is ahead of the CoG), m
    middle_axle: float              # l2r, CoG to middle axle (behind), m
    axle_spacing: float             # l2aa, m
    roll_axis_to_cog: float         # h2sr, m
    roll_axis_to_hitch: float       # h2cr, m
    roll_stiffness: float           # K2*, N m/rad
    roll_damping: float             # C2*, N m s/rad
    axle_cornering_stiffness: float  # C_alpha(0) of each of the three axles, N/rad
    axle_tyres: int                 # tyres per trailer axle

    @property
    def axle_positions(self) -> tuple[float, float, float]:
        """l2k: distance of the front, middle and rear axle behind the trailer CoG, m."""
        return (
            self.middle_axle - self.axle_spacing,
            self.middle_axle,
            self.middle_axle + self.axle_spacing,
        )


@dataclass(frozen=True)
class Hitch:
    roll_stiffness: float           # K12, fifth-wheel roll stiffness, N m/rad


@dataclass(frozen=True)
class Tyre:
    """Fancher tyre parameters per tyre at static load (docs/fancher.md)."""

    lateral_stiffness: float        # C1, N/rad
    longitudinal_stiffness: float   # C2, N per unit slip
    rolling_radius: float           # m


@dataclass(frozen=True)
class StaticLoads:
    """Static normal load of each of the five axles, N (front to rear)."""

    tractor_front: float
    tractor_rear: float
    trailer_front: float
    trailer_middle: float
    trailer_rear: float

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.tractor_front, self.tractor_rear, self.trailer_front, self.trailer_middle, self.trailer_rear)


@dataclass(frozen=True)
class Vehicle:
    tractor: Tractor
    trailer: Trailer
    hitch: Hitch
    tyre: Tyre
    static_loads: StaticLoads
    source: str = "<built in>"      # where the values came from (file path or description)

    @property
    def nominal_cornering_stiffness(self) -> tuple[float, float, float, float, float]:
        """C_alpha(0),n of the five axles, N/rad (paper Eq. 1)."""
        c2 = self.trailer.axle_cornering_stiffness
        return (self.tractor.front_cornering_stiffness, self.tractor.rear_cornering_stiffness, c2, c2, c2)

    @property
    def tyres_per_axle(self) -> tuple[int, int, int, int, int]:
        n2 = self.trailer.axle_tyres
        return (self.tractor.front_tyres, self.tractor.rear_tyres, n2, n2, n2)

    def with_changes(self, **changes: float) -> "Vehicle":
        """A copy with dotted-name changes, e.g. ``with_changes(**{"trailer.yaw_inertia": 2e5})``.

        Static loads are re-derived from the new masses and geometry unless they were given
        explicitly (``static_loads.*``) in the changes.
        """
        parts = {"tractor": self.tractor, "trailer": self.trailer, "hitch": self.hitch, "tyre": self.tyre}
        loads = self.static_loads
        explicit_loads = False
        for name, value in changes.items():
            section, _, key = name.partition(".")
            if section == "static_loads":
                loads = replace(loads, **{key: float(value)})
                explicit_loads = True
                continue
            if section not in parts or key not in {f.name for f in fields(parts[section])}:
                raise ConfigError(
                    f"unknown vehicle parameter {name!r}",
                    hint="use a dotted name such as trailer.yaw_inertia",
                )
            parts[section] = replace(parts[section], **{key: value})
        vehicle = Vehicle(static_loads=loads, source=self.source, **parts)
        if not explicit_loads:
            vehicle = replace(vehicle, static_loads=derive_static_loads(vehicle.tractor, vehicle.trailer))
        validate(vehicle)
        return vehicle


def derive_static_loads(tractor: Tractor, trailer: Trailer) -> StaticLoads:
    """Static axle loads from masses and geometry, N.

    The trailer rests on the fifth wheel and its axle group (equal load sharing between the three
    axles, as a tri-axle air suspension does). The kingpin load then sits on the tractor at l1c
    behind its CoG; moments about the tractor front axle give the rear axle load.
    """
    g = GRAVITY_M_S2
    group = trailer.middle_axle  # the group's centre is the middle axle
    kingpin = trailer.mass * g * group / (trailer.hitch + group)
    trailer_axle = (trailer.mass * g - kingpin) / 3.0
    wheelbase = tractor.front_axle + tractor.rear_axle
    rear = (tractor.mass * g * tractor.front_axle + kingpin * (tractor.front_axle + tractor.hitch)) / wheelbase
    front = tractor.mass * g + kingpin - rear
    return StaticLoads(front, rear, trailer_axle, trailer_axle, trailer_axle)


_POSITIVE = {
    "tractor": ("mass", "sprung_mass", "yaw_inertia", "roll_inertia", "front_axle", "rear_axle",
                "roll_stiffness", "front_cornering_stiffness", "rear_cornering_stiffness",
                "front_tyres", "rear_tyres"),
    "trailer": ("mass", "sprung_mass", "yaw_inertia", "roll_inertia", "hitch", "middle_axle",
                "roll_stiffness", "axle_cornering_stiffness", "axle_tyres"),
    "hitch": ("roll_stiffness",),
    "tyre": ("lateral_stiffness", "longitudinal_stiffness", "rolling_radius"),
    "static_loads": ("tractor_front", "tractor_rear", "trailer_front", "trailer_middle", "trailer_rear"),
}
_NON_NEGATIVE = {
    "tractor": ("hitch", "roll_damping", "roll_axis_to_cog", "roll_axis_to_hitch"),
    "trailer": ("axle_spacing", "roll_damping", "roll_axis_to_cog", "roll_axis_to_hitch"),
}


def validate(vehicle: Vehicle, path: str | Path | None = None) -> None:
    """Raise :class:`ConfigError` naming the key if a value is not physical."""
    where = path if path is not None else (vehicle.source if vehicle.source != "<built in>" else None)
    for section, keys in _POSITIVE.items():
        obj = getattr(vehicle, section)
        for key in keys:
            value = getattr(obj, key)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"[{section}] {key} must be a positive number, found {value}", path=where)
    for section, keys in _NON_NEGATIVE.items():
        obj = getattr(vehicle, section)
        for key in keys:
            value = getattr(obj, key)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"[{section}] {key} must be zero or positive, found {value}", path=where)
    for section in ("tractor", "trailer"):
        unit = getattr(vehicle, section)
        if not math.isfinite(unit.yaw_roll_product):
            raise ConfigError(f"[{section}] yaw_roll_product must be a finite number", path=where)
        if unit.sprung_mass > unit.mass:
            raise ConfigError(
                f"[{section}] sprung_mass ({unit.sprung_mass} kg) exceeds mass ({unit.mass} kg)",
                path=where, hint="mass is the whole mass of the unit, sprung_mass a part of it",
            )
    weight = (vehicle.tractor.mass + vehicle.trailer.mass) * GRAVITY_M_S2
    carried = sum(vehicle.static_loads.as_tuple())
    if abs(carried - weight) > STATIC_LOAD_TOLERANCE * weight:
        raise ConfigError(
            f"[static_loads] add up to {carried:.0f} N but the masses weigh {weight:.0f} N "
            f"((m1 + m2) g; more than {STATIC_LOAD_TOLERANCE:.0%} apart)",
            path=where, hint="check the axle loads (N, not kg) or the masses, or leave [static_loads] out to derive them",
        )
    if vehicle.tractor.hitch > vehicle.tractor.rear_axle + vehicle.tractor.front_axle:
        raise ConfigError("[tractor] hitch lies behind the whole wheelbase; check the distances", path=where)
    if vehicle.trailer.axle_spacing >= vehicle.trailer.middle_axle + vehicle.trailer.hitch:
        raise ConfigError("[trailer] axle_spacing puts the front axle ahead of the hitch", path=where)


def _section(data: Mapping[str, Any], cls: type, name: str, path: Path, *, optional: bool = False):
    table = data.get(name)
    if table is None:
        if optional:
            return None
        raise ConfigError(f"missing table [{name}]", path=path, hint="see examples/vehicle.toml for the schema")
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{name}] must be a table", path=path)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"[{name}] has unknown key(s) {', '.join(unknown)}", path=path,
                          hint=f"known keys: {', '.join(known)}")
    values = {}
    for key, f in known.items():
        if key not in table:
            raise ConfigError(f"[{name}] is missing {key}", path=path, hint="see examples/vehicle.toml")
        raw = table[key]
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ConfigError(f"[{name}] {key} must be a number, found {raw!r}", path=path)
        if f.type in ("int", int):
            if float(raw) != int(raw):
                raise ConfigError(f"[{name}] {key} must be a whole number, found {raw}", path=path)
            values[key] = int(raw)
        else:
            values[key] = float(raw)
    return cls(**values)


def vehicle_from_mapping(data: Mapping[str, Any], path: str | Path = "<mapping>") -> Vehicle:
    """Build and validate a :class:`Vehicle` from parsed TOML. Errors name the key and ``path``."""
    path = Path(path)
    unknown = sorted(set(data) - {"tractor", "trailer", "hitch", "tyre", "static_loads"})
    if unknown:
        raise ConfigError(f"unknown table(s) {', '.join(unknown)}", path=path,
                          hint="vehicle.toml has [tractor], [trailer], [hitch], [tyre] and optional [static_loads]")
    tractor = _section(data, Tractor, "tractor", path)
    trailer = _section(data, Trailer, "trailer", path)
    hitch = _section(data, Hitch, "hitch", path)
    tyre = _section(data, Tyre, "tyre", path)
    loads = _section(data, StaticLoads, "static_loads", path, optional=True)
    if loads is None:
        loads = derive_static_loads(tractor, trailer)
    vehicle = Vehicle(tractor, trailer, hitch, tyre, loads, source=str(path))
    validate(vehicle, path)
    return vehicle


def load_vehicle(path: str | Path) -> Vehicle:
    """Read ``vehicle.toml``. Raises :class:`ConfigError` with the file and key on any problem."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("vehicle file not found", path=path,
                          hint="set `vehicle = ...` in sideslip.toml or run `sideslip-cli init`") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", path=path) from None
    except UnicodeDecodeError as exc:  # tomllib decodes the bytes as UTF-8 itself
        raise ConfigError(f"not a UTF-8 text file (byte {exc.start}: {exc.reason})", path=path,
                          hint="save vehicle.toml as UTF-8") from None
    return vehicle_from_mapping(data, path)
