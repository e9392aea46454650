"""The `[tractor]`/`[trailer]` form of ``vehicle.toml`` and its translation into the general form.

This form describes one layout, a two-axle tractor and a tri-axle semitrailer, in the paper's
nomenclature (Morrison & Cebon 2016, p. 1602; docs/interfaces.md, "vehicle.toml"). It stays valid
and means exactly what its translation (:func:`to_general`) means: everything downstream sees the
general :class:`filters.vehicle.Vehicle` only.

Translation (x forward from each unit's CoG): tractor axles at +l1f (steered, ratio 1) and -l1r,
fifth wheel at -l1c, h1cr above the tractor's roll axis; trailer kingpin at +l2c, h2cr above its
roll axis, axles at -(l2r - l2aa), -l2r, -(l2r + l2aa); K12 the coupling's roll stiffness; the
paper's adaptive groups 1f, 1r and 2 (all trailer axles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

from filters.errors import ConfigError
from filters.vehicle import (GRAVITY_M_S2, STATIC_LOAD_TOLERANCE, AxleSpec, CouplingSpec, RollSpec, Tyre,
                             UnitSpec, Vehicle, finish_vehicle)

LEGACY_TABLES = ("tractor", "trailer", "hitch", "tyre", "static_loads")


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
        return (self.middle_axle - self.axle_spacing, self.middle_axle, self.middle_axle + self.axle_spacing)


@dataclass(frozen=True)
class Hitch:
    roll_stiffness: float           # K12, fifth-wheel roll stiffness, N m/rad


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
class LegacyVehicle:
    """A vehicle as the `[tractor]`/`[trailer]` form gives it (static loads None: derived)."""

    tractor: Tractor
    trailer: Trailer
    hitch: Hitch
    tyre: Tyre
    static_loads: StaticLoads | None = None


# Legacy dotted names (``Vehicle.with_changes``) of the general vehicle's parameters that the
# legacy form spells differently; every other legacy key changes the legacy form and is translated.
def to_general(legacy: LegacyVehicle, source: str = "<built in>") -> Vehicle:
    """The general-form vehicle this legacy description means (module docstring)."""
    t, s = legacy.tractor, legacy.trailer
    front_axle = AxleSpec(x=t.front_axle, cornering_stiffness=t.front_cornering_stiffness, tyres=t.front_tyres,
                          steer_ratio=1.0, adaptive_group="1f")
    rear_axle = AxleSpec(x=-t.rear_axle, cornering_stiffness=t.rear_cornering_stiffness, tyres=t.rear_tyres,
                         adaptive_group="1r")
    tractor = UnitSpec(
        name="tractor", mass=t.mass, yaw_inertia=t.yaw_inertia, axles=(front_axle, rear_axle),
        rear_coupling=-t.hitch,
        roll=RollSpec(sprung_mass=t.sprung_mass, roll_inertia=t.roll_inertia, yaw_roll_product=t.yaw_roll_product,
                      roll_axis_to_cog=t.roll_axis_to_cog, roll_stiffness=t.roll_stiffness,
                      roll_damping=t.roll_damping, roll_axis_to_rear_coupling=t.roll_axis_to_hitch),
    )
    trailer = UnitSpec(
        name="semitrailer", mass=s.mass, yaw_inertia=s.yaw_inertia,
        axles=tuple(AxleSpec(x=-lk, cornering_stiffness=s.axle_cornering_stiffness, tyres=s.axle_tyres,
                             adaptive_group="2") for lk in s.axle_positions),
        front_coupling=s.hitch,
        roll=RollSpec(sprung_mass=s.sprung_mass, roll_inertia=s.roll_inertia, yaw_roll_product=s.yaw_roll_product,
                      roll_axis_to_cog=s.roll_axis_to_cog, roll_stiffness=s.roll_stiffness,
                      roll_damping=s.roll_damping, roll_axis_to_front_coupling=s.roll_axis_to_hitch),
    )
    if legacy.static_loads is not None:
        loads = legacy.static_loads.as_tuple()
        tractor = replace(tractor, axles=tuple(replace(a, static_load=v) for a, v in zip(tractor.axles, loads[:2])))
        trailer = replace(trailer, axles=tuple(replace(a, static_load=v) for a, v in zip(trailer.axles, loads[2:])))
    try:
        return finish_vehicle(Vehicle(units=(tractor, trailer), couplings=(CouplingSpec(legacy.hitch.roll_stiffness),),
                                      tyre=legacy.tyre, source=source, legacy=legacy))
    except ConfigError as exc:
        # the general form's checks name its units, axles and keys: say what they are in this file
        if exc.message.startswith(("unit ", "coupling ")):
            raise ConfigError(f"{exc.message} {LEGACY_NAMES_NOTE}", path=exc.path, hint=exc.hint) from None
        raise


# How the general form's names in a message read in the [tractor]/[trailer] form (to_general)
LEGACY_NAMES_NOTE = ("(in this file's [tractor]/[trailer] form: unit 1 is [tractor], unit 2 [trailer], coupling 1 "
                     "[hitch]; rear_coupling = -[tractor] hitch, front_coupling = [trailer] hitch, roll_axis_to_*_coupling "
                     "= roll_axis_to_hitch; axle x = front_axle, -rear_axle, -(middle_axle -+ axle_spacing))")


def derive_static_loads(tractor: Tractor, trailer: Trailer) -> StaticLoads:
    """Static axle loads of the legacy layout from masses and geometry, N.

    The trailer rests on the fifth wheel and its axle group (equal load sharing between the three
    axles, as a tri-axle air suspension does). The kingpin load then sits on the tractor at l1c
    behind its CoG; moments about the tractor front axle give the rear axle load. This is the
    general rule of ``filters.vehicle.static_axle_loads`` written out for this layout (a test
    checks that they agree).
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


def validate_legacy(vehicle: LegacyVehicle, where: str | Path | None) -> None:
    """Raise :class:`ConfigError` naming the table and key if a value is not physical."""
    for section, keys in _POSITIVE.items():
        obj = getattr(vehicle, section)
        if obj is None:
            continue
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
    if vehicle.static_loads is not None:
        weight = (vehicle.tractor.mass + vehicle.trailer.mass) * GRAVITY_M_S2
        carried = sum(vehicle.static_loads.as_tuple())
        if abs(carried - weight) > STATIC_LOAD_TOLERANCE * weight:
            raise ConfigError(
                f"[static_loads] add up to {carried:.0f} N but the masses weigh {weight:.0f} N "
                f"((m1 + m2) g; more than {STATIC_LOAD_TOLERANCE:.0%} apart)",
                path=where,
                hint="check the axle loads (N, not kg) or the masses, or leave [static_loads] out to derive them",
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


def legacy_from_mapping(data: Mapping[str, Any], path: Path) -> Vehicle:
    """Parse, validate and translate the legacy form. Errors name the table, key and ``path``."""
    unknown = sorted(set(data) - set(LEGACY_TABLES))
    if unknown:
        raise ConfigError(f"unknown table(s) {', '.join(unknown)}", path=path,
                          hint="vehicle.toml has [tractor], [trailer], [hitch], [tyre] and optional "
                               "[static_loads], or the general form [[unit]] (docs/interfaces.md)")
    legacy = LegacyVehicle(
        tractor=_section(data, Tractor, "tractor", path),
        trailer=_section(data, Trailer, "trailer", path),
        hitch=_section(data, Hitch, "hitch", path),
        tyre=_section(data, Tyre, "tyre", path),
        static_loads=_section(data, StaticLoads, "static_loads", path, optional=True),
    )
    validate_legacy(legacy, path)
    return to_general(legacy, source=str(path))


def legacy_with_changes(vehicle: Vehicle, changes: Mapping[str, float]) -> Vehicle:
    """Apply legacy dotted names (``trailer.yaw_inertia``) to the legacy form and translate again.

    Static loads are re-derived from the new masses and geometry unless they were given
    explicitly (``static_loads.*``) in the changes or in the file.
    """
    legacy = vehicle.legacy
    parts = {"tractor": legacy.tractor, "trailer": legacy.trailer, "hitch": legacy.hitch, "tyre": legacy.tyre}
    loads = legacy.static_loads
    for name, value in changes.items():
        section, _, key = name.partition(".")
        if section == "static_loads":
            base = loads if loads is not None else derive_static_loads(parts["tractor"], parts["trailer"])
            if key not in {f.name for f in fields(StaticLoads)}:
                raise ConfigError(f"unknown vehicle parameter {name!r}", hint="use a dotted name such as trailer.yaw_inertia")
            loads = replace(base, **{key: float(value)})
            continue
        if section not in parts or key not in {f.name for f in fields(parts[section])}:
            raise ConfigError(f"unknown vehicle parameter {name!r}",
                              hint="use a dotted name such as trailer.yaw_inertia or unit2.yaw_inertia")
        parts[section] = replace(parts[section], **{key: value})
    new = LegacyVehicle(static_loads=loads, **parts)
    validate_legacy(new, vehicle.source if vehicle.source != "<built in>" else None)
    return to_general(new, source=vehicle.source)


def is_legacy_name(name: str) -> bool:
    return name.partition(".")[0] in LEGACY_TABLES
