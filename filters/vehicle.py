"""Vehicle parameters of any layout: frozen, validated dataclasses loaded from ``vehicle.toml``.

One to three units front to back (a car, a rigid truck or bus, a solo tractor; a tractor and a
semitrailer; a B-double), each with its own axles, joined by couplings. The TOML schema is in
``docs/interfaces.md`` ("vehicle.toml" and "The general vehicle form"); the `[tractor]`/`[trailer]`
form is read by ``filters/vehicle_legacy.py`` and translated into this one, so everything
downstream sees this form only. All values SI: kg, kg m^2, m, N/rad, N m/rad, N m s/rad, N.
Positions ``x`` are measured from the unit's whole-mass CoG, forward positive (ISO 8855).

Symbols follow the paper's nomenclature (Morrison & Cebon 2016, p. 1602) where the paper has them;
the representative values shipped in ``examples/`` are typical values, not measured vehicles.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

from filters.errors import ConfigError

GRAVITY_M_S2 = 9.81
# Given static axle loads must carry the vehicle's weight to within this fraction (weighbridge
# readings and catalogue masses rarely agree better than a few per cent).
STATIC_LOAD_TOLERANCE = 0.05
MAX_UNITS = 3
# an axle's cornering stiffness over its static load, 1/rad: 5.8-7.5 on the example HGV, 14 on the
# example car, 31 on an unladen 7 t trailer; below the range is a unit mix-up (N/deg written for
# N/rad is 57 x too small, kN/rad 1000 x), not a tyre. The top is only a net for the absurd: a
# lightly loaded axle (a lift axle, a static load from a CoG near another axle) must never be
# refused for a stiffness a tyre may have
CORNERING_COEFFICIENT_RANGE_PER_RAD = (1.0, 1000.0)
ROLLING_RADIUS_RANGE_M = (0.1, 2.0)   # a small car wheel to a mining truck's; mm for m is 1000 x
# Scales that catch a value in the wrong unit (t for kg, t m^2 for kg m^2, mm for m) before any result
# is computed from it. A unit's yaw radius of gyration sqrt(yaw_inertia / mass) over its length
# (unit_length_m): 0.33-0.54 on every shipped vehicle (a uniform beam 0.29 of its length, the
# overhangs making up the rest); mass in t or an inertia in t m^2 moves it 32 x
YAW_GYRATION_TO_LENGTH_RANGE = (0.1, 1.5)
# the sprung mass's roll radius of gyration sqrt(roll_inertia / sprung_mass), m: 0.82-1.14 shipped
ROLL_GYRATION_RANGE_M = (0.1, 4.0)
MAX_DISTANCE_M = 25.0      # |x| of an axle or coupling from its unit's CoG, m (a 13.6 m trailer's are < 9 m)
MAX_ROLL_HEIGHT_M = 3.0    # |roll_axis_to_*| (heights above the roll axis), m
# A unit's supports (its axles, and its front coupling if it has one) must span at least this, m:
# on less it has no yaw stiffness (axle forces without a lever) and the plant's load sharing is
# singular (every axle at x = 0 with given static loads: an internal error in simulate before)
MIN_SUPPORT_SPAN_M = 0.5
# |steer_ratio| (road-wheel angle of an axle / the steer channel): 1 on a front axle, less on a second
# steered or a rear-steered axle, 1/14-1/20 for a steering-wheel channel; a steering ratio of 16
# written for its inverse is 256 x too large
MAX_STEER_RATIO = 2.0
# Given static loads must also balance each unit's pitch moment about its CoG: the CoG their moments
# put it at may lie this fraction of the unit's length (unit_length_m) from x = 0 (front and rear
# loads swapped on the example car: 0.19; the 44 t test vehicle's trailer loads: 0.06; a weighbridge's
# rounding: a few 0.001)
STATIC_LOAD_COG_TOLERANCE = 0.10


@dataclass(frozen=True)
class Tyre:
    """Fancher tyre parameters per tyre at static load (docs/fancher.md)."""

    lateral_stiffness: float        # C1, N/rad
    longitudinal_stiffness: float   # C2, N per unit slip
    rolling_radius: float           # m


@dataclass(frozen=True)
class AxleSpec:
    """One axle of a unit (single-track: both sides lumped)."""

    x: float                        # m from the unit's CoG, forward positive
    cornering_stiffness: float      # C_alpha(0) of the whole axle at its static load, N/rad
    tyres: int                      # tyres on the axle (a dual pair counts 2 per side)
    steer_ratio: float = 0.0        # road-wheel angle of this axle / the `steer` channel; 0: not steered
    adaptive_group: str | None = None   # axles with one name share one adaptive stiffness state
    static_load: float | None = None    # N; given for all axles or derived (static_axle_loads)


@dataclass(frozen=True)
class RollSpec:
    """The roll group of a unit with a sprung mass (absent: a planar unit, no roll states)."""

    sprung_mass: float              # m_is, kg
    roll_inertia: float             # I_isxx, sprung mass about its own CoG, kg m^2
    yaw_roll_product: float         # I_isxz, kg m^2
    roll_axis_to_cog: float         # h_isr, roll axis up to the sprung-mass CoG, m
    roll_stiffness: float           # K_i*, composite, N m/rad
    roll_damping: float             # C_i*, composite, N m s/rad
    roll_axis_to_front_coupling: float | None = None   # h above the roll axis of the front coupling, m
    roll_axis_to_rear_coupling: float | None = None    # h above the roll axis of the rear coupling, m


@dataclass(frozen=True)
class UnitSpec:
    name: str                       # free text: plots, tables, diagnostics
    mass: float                     # m_i, whole mass, kg
    yaw_inertia: float              # I_izz, whole mass about its CoG, kg m^2
    axles: tuple[AxleSpec, ...]     # front to back
    roll: RollSpec | None = None
    front_coupling: float | None = None   # x of the coupling to the unit ahead, m (> 0: ahead of the CoG)
    rear_coupling: float | None = None    # x of the coupling to the unit behind, m (< 0: behind)


@dataclass(frozen=True)
class CouplingSpec:
    roll_stiffness: float | None = None   # K_c between the two units' roll angles, N m/rad (both must roll)


def axle_letters(n: int) -> tuple[str, ...]:
    """Axle tag letters of a unit with n axles: f, r (two); f, m, r (three); m (one); a, b, c, ... (more)."""
    if n == 1:
        return ("m",)
    if n == 2:
        return ("f", "r")
    if n == 3:
        return ("f", "m", "r")
    return tuple(chr(ord("a") + k) for k in range(n))


def _slug(name: str) -> str:
    return re.sub(r"[^0-9a-z]+", "_", name.strip().lower()).strip("_")


@dataclass(frozen=True)
class Vehicle:
    """A vehicle of any layout. Build it with :func:`load_vehicle`, :func:`vehicle_from_mapping`
    or :func:`finish_vehicle` (which resolves the default adaptive groups and static loads)."""

    units: tuple[UnitSpec, ...]
    couplings: tuple[CouplingSpec, ...]
    tyre: Tyre | None = None                 # the Fancher observer and wheel slips need it
    source: str = "<built in>"               # where the values came from (file path or description)
    legacy: Any = field(default=None, compare=False, repr=False)  # the [tractor]/[trailer] form it came from
    static_loads_given: bool = False         # the file gave every axle's static_load

    # ---- derived views (every consumer uses these; nothing indexes units or axles by position) ----
    @cached_property
    def axles(self) -> tuple[AxleSpec, ...]:
        """Every axle, front to back over the units."""
        return tuple(a for u in self.units for a in u.axles)

    @cached_property
    def axle_unit(self) -> tuple[int, ...]:
        """Index (0-based) of the unit of each axle."""
        return tuple(i for i, u in enumerate(self.units) for _ in u.axles)

    @cached_property
    def axle_tags(self) -> tuple[str, ...]:
        """Axle tags: unit number and letter ("1f", "1r", "2f", "2m", "2r" for the paper's vehicle)."""
        return tuple(f"{i + 1}{letter}" for i, u in enumerate(self.units) for letter in axle_letters(len(u.axles)))

    @cached_property
    def layout(self):
        """The model's state, measurement and axle layout (``filters.layout.ModelLayout``)."""
        from filters.layout import model_layout

        return model_layout(self)

    @property
    def nominal_cornering_stiffness(self) -> tuple[float, ...]:
        """C_alpha(0) of every axle, N/rad (paper Eq. 1)."""
        return tuple(a.cornering_stiffness for a in self.axles)

    @property
    def tyres_per_axle(self) -> tuple[int, ...]:
        return tuple(a.tyres for a in self.axles)

    @property
    def static_loads(self) -> tuple[float, ...]:
        """Static normal load of every axle, N (given, or derived by :func:`static_axle_loads`)."""
        return tuple(float(a.static_load) for a in self.axles)

    @cached_property
    def adaptive_groups(self) -> tuple[str, ...]:
        """Adaptive-stiffness group names in order of first appearance, front to back."""
        names: list[str] = []
        for a in self.axles:
            if a.adaptive_group not in names:
                names.append(a.adaptive_group)
        return tuple(names)

    @cached_property
    def axle_group(self) -> tuple[int, ...]:
        """Index into ``adaptive_groups`` of each axle."""
        return tuple(self.adaptive_groups.index(a.adaptive_group) for a in self.axles)

    @cached_property
    def adaptive_state_names(self) -> tuple[str, ...]:
        """``dC_<group>`` per adaptive group (dC_1f, dC_1r, dC_2 for the default groups)."""
        return tuple(f"dC_{_slug(g)}" for g in self.adaptive_groups)

    @property
    def total_mass(self) -> float:
        return sum(u.mass for u in self.units)

    @property
    def rolling_radius(self) -> float | None:
        """Tyre rolling radius, m, or None when the file has no [tyre] (no wheel slips then)."""
        return None if self.tyre is None else self.tyre.rolling_radius

    @property
    def layout_name(self) -> str:
        """A short description: "2 units (tractor 2 axles, semitrailer 3 axles)"."""
        parts = ", ".join(f"{u.name} {len(u.axles)} axle{'s' if len(u.axles) > 1 else ''}"
                          + ("" if u.roll else ", planar") for u in self.units)
        return f"{len(self.units)} unit{'s' if len(self.units) > 1 else ''} ({parts})"

    # ---- the legacy form's sections, for code that was written for it --------------------------
    def _legacy(self, what: str):
        if self.legacy is None:
            raise ConfigError(f"this vehicle is in the general [[unit]] form and has no [{what}] table",
                              path=None if self.source == "<built in>" else self.source,
                              hint="use the units and axles of the general form")
        return getattr(self.legacy, what)

    tractor = property(lambda self: self._legacy("tractor"))
    trailer = property(lambda self: self._legacy("trailer"))
    hitch = property(lambda self: self._legacy("hitch"))

    # ---- changes -------------------------------------------------------------------------------
    def with_changes(self, **changes: float) -> "Vehicle":
        """A copy with dotted-name changes, validated.

        General names: ``unit2.yaw_inertia``, ``unit1.sprung_mass`` (roll keys too),
        ``unit1.axle2.cornering_stiffness``, ``coupling1.roll_stiffness``, ``tyre.rolling_radius``,
        ``group.<adaptive group>.cornering_stiffness_scale`` (multiplies the group's axles).
        A vehicle read from the `[tractor]`/`[trailer]` form also takes that form's names
        (``trailer.yaw_inertia``, ``tractor.front_cornering_stiffness``), applied to it and
        translated again. Static loads are re-derived unless the file gave them.
        """
        from filters.vehicle_legacy import is_legacy_name, legacy_with_changes

        if self.legacy is not None and all(is_legacy_name(k) for k in changes):
            return legacy_with_changes(self, changes)
        legacy_names = {k: v for k, v in changes.items() if is_legacy_name(k) and not k.startswith("tyre.")}
        vehicle = self
        if legacy_names:
            if self.legacy is None:
                raise ConfigError(f"unknown vehicle parameter {next(iter(legacy_names))!r} for a vehicle in the "
                                  "general [[unit]] form", hint="use a name such as unit2.yaw_inertia")
            vehicle = legacy_with_changes(self, legacy_names)
        general = {k: v for k, v in changes.items() if k not in legacy_names}
        if not general:
            return vehicle
        units = list(vehicle.units)
        couplings = list(vehicle.couplings)
        tyre = vehicle.tyre
        for name, value in general.items():
            parts = name.split(".")
            value = float(value)
            m_unit = re.fullmatch(r"unit(\d+)", parts[0])
            m_coupling = re.fullmatch(r"coupling(\d+)", parts[0])
            if parts[0] == "tyre" and len(parts) == 2 and tyre is not None and parts[1] in {f.name for f in fields(Tyre)}:
                tyre = replace(tyre, **{parts[1]: value})
            elif parts[0] == "group" and len(parts) == 3 and parts[2] == "cornering_stiffness_scale" \
                    and parts[1] in vehicle.adaptive_groups:
                for i, u in enumerate(units):
                    units[i] = replace(u, axles=tuple(
                        replace(a, cornering_stiffness=a.cornering_stiffness * value) if a.adaptive_group == parts[1] else a
                        for a in u.axles))
            elif m_unit and 1 <= int(m_unit.group(1)) <= len(units):
                i = int(m_unit.group(1)) - 1
                units[i] = _change_unit(units[i], parts[1:], value, name)
            elif m_coupling and 1 <= int(m_coupling.group(1)) <= len(couplings) and parts[1:] == ["roll_stiffness"]:
                couplings[int(m_coupling.group(1)) - 1] = CouplingSpec(value)
            else:
                raise ConfigError(f"unknown vehicle parameter {name!r}",
                                  hint="use a dotted name such as unit2.yaw_inertia, unit1.axle1.cornering_stiffness, "
                                       "coupling1.roll_stiffness or group.<name>.cornering_stiffness_scale")
        if not vehicle.static_loads_given:
            units = [replace(u, axles=tuple(replace(a, static_load=None) for a in u.axles)) for u in units]
        return finish_vehicle(replace(vehicle, units=tuple(units), couplings=tuple(couplings), tyre=tyre, legacy=None))


_UNIT_KEYS = ("mass", "yaw_inertia", "front_coupling", "rear_coupling")
_ROLL_KEYS = tuple(f.name for f in fields(RollSpec))
_AXLE_KEYS = ("x", "cornering_stiffness", "tyres", "steer_ratio", "static_load")


def _change_unit(unit: UnitSpec, rest: list[str], value: float, name: str) -> UnitSpec:
    if len(rest) == 1 and rest[0] in _UNIT_KEYS:
        return replace(unit, **{rest[0]: value})
    if len(rest) == 1 and rest[0] in _ROLL_KEYS and unit.roll is not None:
        return replace(unit, roll=replace(unit.roll, **{rest[0]: value}))
    m = re.fullmatch(r"axle(\d+)", rest[0]) if rest else None
    if m and len(rest) == 2 and rest[1] in _AXLE_KEYS and 1 <= int(m.group(1)) <= len(unit.axles):
        k = int(m.group(1)) - 1
        v: Any = int(value) if rest[1] == "tyres" else value
        axles = list(unit.axles)
        axles[k] = replace(axles[k], **{rest[1]: v})
        return replace(unit, axles=tuple(axles))
    raise ConfigError(f"unknown vehicle parameter {name!r}", hint=f"unit keys: {', '.join(_UNIT_KEYS + _ROLL_KEYS)}; "
                                                                 f"axle keys (unitN.axleK.*): {', '.join(_AXLE_KEYS)}")


# ---------------------------------------------------------------------------------------------
# Completion: default adaptive groups and static loads, then validation
# ---------------------------------------------------------------------------------------------

def default_adaptive_group(unit_index: int, axle: AxleSpec) -> str:
    """The paper's grouping: steered axles of unit 1 ("1f"), its other axles ("1r"), and all axles
    of each later unit ("2", "3") — dC_1f, dC_1r, dC_2 of paper Eq. 4 for its vehicle."""
    if unit_index == 0:
        return "1f" if axle.steer_ratio != 0.0 else "1r"
    return str(unit_index + 1)


def load_groups(unit: UnitSpec) -> list[list[int]]:
    """Runs of consecutive axles of one adaptive group on a unit (axle indices): a bogie whose axles
    share their load equally. A unit without a front coupling whose two axles are one run (a car
    with rear-wheel steering: both axles steered, so both in the default group "1f") stands on
    both axles, not on one bogie it could not balance on: two groups of one axle."""
    groups: list[list[int]] = []
    for k, a in enumerate(unit.axles):
        if groups and unit.axles[groups[-1][-1]].adaptive_group == a.adaptive_group:
            groups[-1].append(k)
        else:
            groups.append([k])
    if unit.front_coupling is None and len(unit.axles) == 2 and len(groups) == 1:
        return [[0], [1]]
    return groups


def static_axle_loads(vehicle: Vehicle, where: str | None = None) -> tuple[tuple[float, ...], ...]:
    """Static axle loads from masses and geometry, N, per unit (front to back).

    Rule (docs/interfaces.md, "Static loads"): consecutive axles of one adaptive group form a load
    group (a tandem or tri-axle bogie) whose axles carry equal loads, as load-equalising
    suspensions do. A unit standing on one load group rests its front on the coupling ahead (a
    semitrailer's kingpin), which then loads the unit ahead at its rear coupling; a unit with two
    load groups stands on them alone. Each unit's vertical force and pitch-moment balance about its
    CoG then gives the loads, last unit first. Anything else (three or more load groups on a unit,
    one group and no coupling ahead) is statically indeterminate: give ``static_load`` per axle.
    """
    g = GRAVITY_M_S2
    n = len(vehicle.units)
    per_unit: list[tuple[float, ...]] = [()] * n
    load_from_behind = 0.0   # vertical load of the unit behind on this unit's rear coupling, N
    for i in range(n - 1, -1, -1):
        unit = vehicle.units[i]
        groups = load_groups(unit)
        xs = [sum(unit.axles[k].x for k in grp) / len(grp) for grp in groups]
        weight = unit.mass * g
        x_rear = unit.rear_coupling if unit.rear_coupling is not None else 0.0
        # unknowns: group loads (and the front coupling's load if one group)
        # sum F = weight + load_from_behind; sum F x = load_from_behind * x_rear (moments about the CoG)
        total = weight + load_from_behind
        moment = load_from_behind * x_rear
        label = f'unit {i + 1} "{unit.name}"'
        if len(groups) == 2:
            (x1, x2) = xs
            if x1 == x2:
                raise ConfigError(f"{label}: its two axle groups sit at the same x; cannot share the static load",
                                  path=where, hint="give static_load for every axle")
            g1 = (moment - total * x2) / (x1 - x2)
            group_loads = [g1, total - g1]
            front_load = 0.0
        elif len(groups) == 1 and unit.front_coupling is not None:
            xg, xf = xs[0], unit.front_coupling
            if xf == xg:
                raise ConfigError(f"{label}: its axle group sits under the front coupling", path=where,
                                  hint="give static_load for every axle")
            gl = (moment - total * xf) / (xg - xf)
            group_loads = [gl]
            front_load = total - gl
        else:
            letters = axle_letters(len(unit.axles))
            shown = " | ".join(", ".join(f"{i + 1}{letters[k]}" for k in grp) for grp in groups)
            raise ConfigError(
                f"{label}: the static loads of {len(groups)} load group(s) ({shown}; consecutive axles of one "
                f"adaptive_group share a load) {'and no front coupling ' if unit.front_coupling is None else ''}"
                "cannot be derived from masses and geometry",
                path=where, hint="give static_load (N) for every axle of the vehicle, or adaptive_group names that "
                                 "make two bogies (a steered tag axle is in the steered axles' default group)")
        loads = [0.0] * len(unit.axles)
        for grp, gl in zip(groups, group_loads):
            for k in grp:
                loads[k] = gl / len(grp)
        if min(loads) <= 0:
            raise ConfigError(f"{label}: the derived static loads {', '.join(f'{v:.0f}' for v in loads)} N are not all "
                              "positive; check the axle and coupling positions (x forward from the CoG)",
                              path=where, hint="or give static_load for every axle")
        per_unit[i] = tuple(loads)
        load_from_behind = front_load
    return tuple(per_unit)


def finish_vehicle(vehicle: Vehicle) -> Vehicle:
    """Resolve default adaptive groups and static loads, then validate. Returns the finished vehicle."""
    where = None if vehicle.source == "<built in>" else vehicle.source
    units = tuple(replace(u, axles=tuple(
        a if a.adaptive_group else replace(a, adaptive_group=default_adaptive_group(i, a)) for a in u.axles))
        for i, u in enumerate(vehicle.units))
    vehicle = replace(vehicle, units=units)
    validate(vehicle, where)
    given = [a.static_load is not None for a in vehicle.axles]
    if any(given) and not all(given):
        raise ConfigError("static_load is given for some axles but not all", path=where,
                          hint="give static_load for every axle of the vehicle, or for none")
    if all(given):
        vehicle = replace(vehicle, static_loads_given=True)
        weight = vehicle.total_mass * GRAVITY_M_S2
        carried = sum(vehicle.static_loads)
        if abs(carried - weight) > STATIC_LOAD_TOLERANCE * weight:
            raise ConfigError(
                f"static loads add up to {carried:.0f} N but the masses weigh {weight:.0f} N "
                f"(more than {STATIC_LOAD_TOLERANCE:.0%} apart)", path=where,
                hint="check the axle loads (N, not kg) or the masses, or leave the static loads out to derive them")
        _check_load_moments(vehicle, where)
    else:
        loads = static_axle_loads(vehicle, where)
        vehicle = replace(vehicle, static_loads_given=False, units=tuple(
            replace(u, axles=tuple(replace(a, static_load=v) for a, v in zip(u.axles, lu)))
            for u, lu in zip(vehicle.units, loads)))
    _check_tyre_scales(vehicle, where)
    return vehicle


def _check_tyre_scales(vehicle: Vehicle, where: str | Path | None) -> None:
    """ConfigError for an axle whose cornering stiffness is no tyre's for its static load, or a
    rolling radius no wheel has (``CORNERING_COEFFICIENT_RANGE_PER_RAD``, ``ROLLING_RADIUS_RANGE_M``)."""
    low, high = CORNERING_COEFFICIENT_RANGE_PER_RAD
    for i, u in enumerate(vehicle.units):
        for k, a in enumerate(u.axles):
            ratio = a.cornering_stiffness / a.static_load
            _check(low <= ratio <= high, where, f'unit {i + 1} "{u.name}", axle {k + 1}',
                   f"cornering_stiffness {a.cornering_stiffness:g} N/rad is {ratio:.3g}/rad times its static "
                   f"load {a.static_load:.0f} N, expected {low:g}-{high:g}/rad",
                   hint="give the whole axle's stiffness in N/rad (a value in N/deg is 57 x too small, "
                        "kN/rad 1000 x; a per-tyre value times the axle's tyres)")
    if vehicle.tyre is not None:
        low, high = ROLLING_RADIUS_RANGE_M
        radius = vehicle.tyre.rolling_radius
        _check(low <= radius <= high, where, "[tyre]", f"rolling_radius {radius:g} m, expected {low:g}-{high:g} m",
               hint="the loaded rolling radius in m (not mm, not the diameter)")


def _check_load_moments(vehicle: Vehicle, where: str | Path | None) -> None:
    """ConfigError for given static loads that put a unit's CoG elsewhere than its axles' x say.

    Last unit first: a unit's front coupling carries what its axles do not of its weight and of the
    load from the unit behind (unit 1's force balance is the whole weight's, checked before); the
    moment of all of them about the CoG over the unit's weight is how far the loads move its CoG.
    """
    g = GRAVITY_M_S2
    from_behind = 0.0      # vertical load of the unit behind, down on this unit's rear coupling, N
    for i in range(len(vehicle.units) - 1, -1, -1):
        u = vehicle.units[i]
        carried = sum(a.static_load for a in u.axles)
        front = u.mass * g + from_behind - carried if u.front_coupling is not None else 0.0
        moment = (sum(a.static_load * a.x for a in u.axles) + front * (u.front_coupling or 0.0)
                  - from_behind * (u.rear_coupling or 0.0))
        shift = moment / (u.mass * g)
        length = unit_length_m(u)
        _check(abs(shift) <= STATIC_LOAD_COG_TOLERANCE * length, where, f'unit {i + 1} "{u.name}"',
               f"the axles' static_load values put its CoG {abs(shift):.3g} m {'ahead of' if shift > 0 else 'behind'} "
               f"x = 0 (more than {STATIC_LOAD_COG_TOLERANCE:.0%} of its length {length:.3g} m)",
               hint="x is measured from the CoG, forward positive: check the loads' order (front to back) and the "
                    "axles' x, or leave static_load out to derive the loads")
        from_behind = front


def unit_length_m(unit: UnitSpec) -> float:
    """The unit's length between its outermost axles, couplings and CoG, m (the x span of them)."""
    xs = [0.0, *(a.x for a in unit.axles), *(x for x in (unit.front_coupling, unit.rear_coupling) if x is not None)]
    return max(xs) - min(xs)


def _check_scales(unit: UnitSpec, where, label: str) -> None:
    """ConfigError for a distance, a mass or an inertia of ``unit`` in the wrong unit (the ranges above)."""
    mm_hint = "positions and heights are in m (a value in mm is 1000 x too large)"
    for key in ("front_coupling", "rear_coupling"):
        x = getattr(unit, key)
        if x is not None:
            _check(abs(x) <= MAX_DISTANCE_M, where, label,
                   f"{key} {x:g} m is more than {MAX_DISTANCE_M:g} m from the CoG", hint=mm_hint)
    for k, a in enumerate(unit.axles):
        _check(abs(a.x) <= MAX_DISTANCE_M, where, f"{label}, axle {k + 1}",
               f"x {a.x:g} m is more than {MAX_DISTANCE_M:g} m from the CoG", hint=mm_hint)
    r = unit.roll
    if r is not None:
        for key in ("roll_axis_to_cog", "roll_axis_to_front_coupling", "roll_axis_to_rear_coupling"):
            h = getattr(r, key)
            if h is not None:
                _check(abs(h) <= MAX_ROLL_HEIGHT_M, where, label,
                       f"{key} {h:g} m is more than {MAX_ROLL_HEIGHT_M:g} m", hint=mm_hint)
    supports = [a.x for a in unit.axles] + ([unit.front_coupling] if unit.front_coupling is not None else [])
    span = max(supports) - min(supports)
    what = "its axles and its front coupling" if unit.front_coupling is not None else "its axles"
    _check(span >= MIN_SUPPORT_SPAN_M, where, label,
           f"{what} span {span:g} m (x {max(supports):g} to {min(supports):g} m), expected at least "
           f"{MIN_SUPPORT_SPAN_M:g} m", hint="x is each axle's (and coupling's) position from the unit's CoG in m, "
                                              "forward positive: a wheelbase of 0 has no yaw stiffness")
    length = unit_length_m(unit)
    if length > 0:
        low, high = YAW_GYRATION_TO_LENGTH_RANGE
        k_yaw = math.sqrt(unit.yaw_inertia / unit.mass)
        _check(low <= k_yaw / length <= high, where, label,
               f"yaw_inertia {unit.yaw_inertia:g} kg m^2 and mass {unit.mass:g} kg give a yaw radius of gyration of "
               f"{k_yaw:.3g} m, {k_yaw / length:.3g} x the unit's length {length:.3g} m (axles and couplings), "
               f"expected {low:g}-{high:g} x",
               hint="mass is in kg, not t, and yaw_inertia in kg m^2, not t m^2")
    if r is not None:
        tipping = r.sprung_mass * GRAVITY_M_S2 * r.roll_axis_to_cog
        _check(r.roll_stiffness > tipping, where, label,
               f"roll_stiffness {r.roll_stiffness:g} N m/rad is not more than the sprung mass's gravity moment "
               f"sprung_mass g roll_axis_to_cog = {tipping:.4g} N m/rad: it would roll over on its suspension at rest",
               hint="roll_stiffness is in N m/rad (a value in N m/deg is 57 x too small)")
        low, high = ROLL_GYRATION_RANGE_M
        k_roll = math.sqrt(r.roll_inertia / r.sprung_mass)
        _check(low <= k_roll <= high, where, label,
               f"roll_inertia {r.roll_inertia:g} kg m^2 and sprung_mass {r.sprung_mass:g} kg give a roll radius of "
               f"gyration of {k_roll:.3g} m, expected {low:g}-{high:g} m",
               hint="sprung_mass is in kg, not t, and roll_inertia in kg m^2 about the sprung mass's own CoG")


def _check(cond: bool, where, label: str, message: str, hint: str | None = None) -> None:
    if not cond:
        raise ConfigError(f"{label}: {message}", path=where, hint=hint)


def validate(vehicle: Vehicle, where: str | Path | None = None) -> None:
    """Raise :class:`ConfigError` naming the unit and axle if the description is not physical."""
    n = len(vehicle.units)
    _check(1 <= n <= MAX_UNITS, where, "vehicle", f"needs 1 to {MAX_UNITS} [[unit]] tables, found {n}")
    _check(len(vehicle.couplings) == n - 1, where, "vehicle",
           f"{n} units need {n - 1} [[coupling]] table(s), found {len(vehicle.couplings)}",
           hint="one [[coupling]] joins each pair of units")
    pos = lambda v: v is not None and math.isfinite(v) and v > 0
    nonneg = lambda v: v is not None and math.isfinite(v) and v >= 0
    fin = lambda v: v is not None and math.isfinite(v)
    for i, u in enumerate(vehicle.units):
        label = f'unit {i + 1} "{u.name}"'
        _check(pos(u.mass), where, label, f"mass must be > 0, found {u.mass}")
        _check(pos(u.yaw_inertia), where, label, f"yaw_inertia must be > 0, found {u.yaw_inertia}")
        if i > 0:
            _check(fin(u.front_coupling), where, label, "needs front_coupling (x of the coupling to the unit ahead, m)")
            ahead = max([0.0, *(a.x for a in u.axles if fin(a.x))])
            _check(u.front_coupling > ahead, where, label,
                   f"front_coupling {u.front_coupling:g} m is not ahead of its CoG and every axle (x up to {ahead:g} m)",
                   hint="a towed unit hangs on its front coupling: x is measured from the unit's CoG, forward positive "
                        "(a kingpin 5.5 m ahead is front_coupling = 5.5, its axles negative)")
        else:
            _check(u.front_coupling is None, where, label, "is the first unit and cannot have front_coupling")
        if i < n - 1:
            _check(fin(u.rear_coupling), where, label, "needs rear_coupling (x of the coupling to the unit behind, m)")
            if i > 0:
                _check(u.rear_coupling < u.front_coupling, where, label,
                       f"rear_coupling {u.rear_coupling:g} m is not behind front_coupling {u.front_coupling:g} m",
                       hint="x is measured from the unit's CoG, forward positive")
        else:
            _check(u.rear_coupling is None, where, label, "is the last unit and cannot have rear_coupling",
                   hint="remove rear_coupling or add the unit it tows")
        r = u.roll
        if r is not None:
            _check(pos(r.sprung_mass), where, label, f"sprung_mass must be > 0, found {r.sprung_mass}")
            _check(r.sprung_mass <= u.mass, where, label, f"sprung_mass ({r.sprung_mass} kg) exceeds mass ({u.mass} kg)",
                   hint="mass is the whole mass of the unit, sprung_mass a part of it")
            _check(pos(r.roll_inertia), where, label, f"roll_inertia must be > 0, found {r.roll_inertia}")
            _check(fin(r.yaw_roll_product), where, label, "yaw_roll_product must be a finite number")
            _check(nonneg(r.roll_axis_to_cog), where, label, f"roll_axis_to_cog must be >= 0, found {r.roll_axis_to_cog}")
            _check(pos(r.roll_stiffness), where, label, f"roll_stiffness must be > 0, found {r.roll_stiffness}")
            _check(nonneg(r.roll_damping), where, label, f"roll_damping must be >= 0, found {r.roll_damping}")
            if i > 0:
                _check(fin(r.roll_axis_to_front_coupling), where, label,
                       "has roll and a front coupling, so it needs roll_axis_to_front_coupling (m)")
            if i < n - 1:
                _check(fin(r.roll_axis_to_rear_coupling), where, label,
                       "has roll and a rear coupling, so it needs roll_axis_to_rear_coupling (m)")
        _check(len(u.axles) >= 1, where, label, "needs at least one [[unit.axle]]")
        previous = math.inf
        for k, a in enumerate(u.axles):
            alabel = f"{label}, axle {k + 1}"
            _check(fin(a.x), where, alabel, f"x must be a finite number, found {a.x}")
            _check(a.x <= previous, where, alabel, "axles must be listed front to back (x decreasing)")
            previous = a.x
            _check(pos(a.cornering_stiffness), where, alabel,
                   f"cornering_stiffness must be > 0, found {a.cornering_stiffness}")
            _check(isinstance(a.tyres, int) and a.tyres > 0, where, alabel, f"tyres must be a whole number > 0, found {a.tyres}",
                   hint=("a lifted axle carries no load: leave its [[unit.axle]] out of the vehicle file of the runs "
                         "with it raised" if a.tyres == 0 else None))
            _check(fin(a.steer_ratio), where, alabel, f"steer_ratio must be a finite number, found {a.steer_ratio}")
            _check(abs(a.steer_ratio) <= MAX_STEER_RATIO, where, alabel,
                   f"steer_ratio {a.steer_ratio:g} is more than {MAX_STEER_RATIO:g} (road-wheel angle / steer channel)",
                   hint="a steering-wheel angle channel takes its inverse (1/16, not 16) here, or better "
                        "`scale` on steer in sideslip.toml with steer_ratio = 1.0")
            _check(a.static_load is None or pos(a.static_load), where, alabel,
                   f"static_load must be > 0 N, found {a.static_load}")
        _check_scales(u, where, label)
    _check(any(a.steer_ratio != 0.0 for a in vehicle.axles), where, "vehicle", "no axle is steered",
           hint="set steer_ratio = 1.0 on the steered axle(s) of unit 1")
    first = vehicle.units[0]
    _check(any(a.steer_ratio != 0.0 for a in first.axles), where, f'unit 1 "{first.name}"',
           "has no steered axle: the `steer` channel is its driver's, and steer_ratio is given on a later unit's "
           "axle only", hint="set steer_ratio = 1.0 on unit 1's steered axle(s)")
    sign_hint = ("the steer channel is unit 1's road-wheel angle, positive left (ISO 8855): a channel of the other "
                 "sign takes invert = true on steer in sideslip.toml; only an axle behind the CoG counter-steers")
    for k, a in enumerate(first.axles):
        _check(not (a.steer_ratio < 0.0 and a.x > 0.0), where, f'unit 1 "{first.name}", axle {k + 1}',
               f"steer_ratio {a.steer_ratio:g} is negative on an axle ahead of the CoG (x = {a.x:g} m)", hint=sign_hint)
    _check(any(a.steer_ratio > 0.0 and a.x > 0.0 for a in first.axles), where, f'unit 1 "{first.name}"',
           "has no axle ahead of its CoG with a positive steer_ratio (its driver's steer)",
           hint="x is measured from the CoG, forward positive, and axles are listed front to back; " + sign_hint)
    for j, c in enumerate(vehicle.couplings):
        both_roll = vehicle.units[j].roll is not None and vehicle.units[j + 1].roll is not None
        label = f"coupling {j + 1}"
        if both_roll:
            _check(pos(c.roll_stiffness), where, label,
                   f"joins two units with roll, so it needs roll_stiffness > 0 (N m/rad), found {c.roll_stiffness}")
        elif c.roll_stiffness is not None:
            _check(nonneg(c.roll_stiffness), where, label, f"roll_stiffness must be >= 0, found {c.roll_stiffness}")
    if vehicle.tyre is not None:
        for key in ("lateral_stiffness", "longitudinal_stiffness", "rolling_radius"):
            _check(pos(getattr(vehicle.tyre, key)), where, "[tyre]", f"{key} must be > 0, found {getattr(vehicle.tyre, key)}")
    slugs = [_slug(g) for g in vehicle.adaptive_groups]
    _check(all(slugs) and len(set(slugs)) == len(slugs), where, "vehicle",
           f"adaptive_group names {', '.join(repr(g) for g in vehicle.adaptive_groups)} must differ in letters and digits")


# ---------------------------------------------------------------------------------------------
# Reading the general form
# ---------------------------------------------------------------------------------------------

def _number(table: Mapping[str, Any], key: str, label: str, path: Path, *, required: bool = True,
            whole: bool = False):
    if key not in table:
        if required:
            raise ConfigError(f"{label}: missing {key}", path=path, hint="see docs/interfaces.md, the general vehicle form")
        return None
    raw = table[key]
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ConfigError(f"{label}: {key} must be a number, found {raw!r}", path=path)
    if whole:
        if not math.isfinite(float(raw)) or float(raw) != int(raw):
            raise ConfigError(f"{label}: {key} must be a whole number, found {raw}", path=path)
        return int(raw)
    return float(raw)


def _known(table: Any, known: tuple[str, ...], label: str, path: Path) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{label} must be a table", path=path)
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"{label} has unknown key(s) {', '.join(unknown)}", path=path, hint=f"known keys: {', '.join(known)}")
    return table


_ROLL_GROUP = ("sprung_mass", "roll_inertia", "yaw_roll_product", "roll_axis_to_cog", "roll_stiffness", "roll_damping")
_UNIT_TOML = ("name", "mass", "yaw_inertia", "front_coupling", "rear_coupling", "axle", *_ROLL_GROUP,
              "roll_axis_to_front_coupling", "roll_axis_to_rear_coupling")
_AXLE_TOML = ("x", "cornering_stiffness", "tyres", "steer_ratio", "adaptive_group", "static_load")


def _unit_from_table(i: int, table: Any, path: Path) -> UnitSpec:
    label = f"unit {i + 1}"
    table = _known(table, _UNIT_TOML, label, path)
    name = table.get("name", f"unit {i + 1}")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{label}: name must be text", path=path)
    label = f'unit {i + 1} "{name}"'
    present = [k for k in _ROLL_GROUP if k in table]
    roll = None
    if present:
        missing = [k for k in _ROLL_GROUP if k not in table]
        if missing:
            raise ConfigError(f"{label}: the roll group is incomplete, missing {', '.join(missing)}", path=path,
                              hint="give the whole roll group, or none of it for a planar unit (no roll states)")
        roll = RollSpec(**{k: _number(table, k, label, path) for k in _ROLL_GROUP},
                        roll_axis_to_front_coupling=_number(table, "roll_axis_to_front_coupling", label, path, required=False),
                        roll_axis_to_rear_coupling=_number(table, "roll_axis_to_rear_coupling", label, path, required=False))
    else:
        for k in ("roll_axis_to_front_coupling", "roll_axis_to_rear_coupling"):
            if k in table:
                raise ConfigError(f"{label}: {k} is given but the unit has no roll group", path=path,
                                  hint=f"give the roll group ({', '.join(_ROLL_GROUP)}) or remove {k}")
    axle_tables = table.get("axle", [])
    if not isinstance(axle_tables, list) or not axle_tables:
        raise ConfigError(f"{label}: needs at least one [[unit.axle]]", path=path)
    axles = []
    for k, at in enumerate(axle_tables):
        alabel = f"{label}, axle {k + 1}"
        at = _known(at, _AXLE_TOML, alabel, path)
        group = at.get("adaptive_group")
        if group is not None and (not isinstance(group, str) or not group.strip()):
            raise ConfigError(f"{alabel}: adaptive_group must be a name", path=path)
        axles.append(AxleSpec(
            x=_number(at, "x", alabel, path),
            cornering_stiffness=_number(at, "cornering_stiffness", alabel, path),
            tyres=_number(at, "tyres", alabel, path, whole=True),
            steer_ratio=_number(at, "steer_ratio", alabel, path, required=False) or 0.0,
            adaptive_group=group,
            static_load=_number(at, "static_load", alabel, path, required=False),
        ))
    return UnitSpec(name=name.strip(), mass=_number(table, "mass", label, path),
                    yaw_inertia=_number(table, "yaw_inertia", label, path), axles=tuple(axles), roll=roll,
                    front_coupling=_number(table, "front_coupling", label, path, required=False),
                    rear_coupling=_number(table, "rear_coupling", label, path, required=False))


def general_from_mapping(data: Mapping[str, Any], path: Path) -> Vehicle:
    """Parse and validate the general ``[[unit]]`` form."""
    unknown = sorted(set(data) - {"unit", "coupling", "tyre"})
    if unknown:
        raise ConfigError(f"unknown table(s) {', '.join(unknown)} next to [[unit]]", path=path,
                          hint="the general form has [[unit]] (with [[unit.axle]]), [[coupling]] and [tyre]; "
                               "do not mix it with [tractor]/[trailer]"
                               + ("; its static loads are static_load (N) on every [[unit.axle]]"
                                  if "static_loads" in unknown else ""))
    unit_tables = data["unit"]
    if not isinstance(unit_tables, list):
        raise ConfigError("unit must be an array of tables ([[unit]])", path=path)
    units = tuple(_unit_from_table(i, t, path) for i, t in enumerate(unit_tables))
    coupling_tables = data.get("coupling", [])
    if not isinstance(coupling_tables, list):
        raise ConfigError("coupling must be an array of tables ([[coupling]])", path=path)
    couplings = tuple(CouplingSpec(_number(_known(t, ("roll_stiffness",), f"coupling {j + 1}", path), "roll_stiffness",
                                           f"coupling {j + 1}", path, required=False))
                      for j, t in enumerate(coupling_tables))
    tyre = None
    if "tyre" in data:
        t = _known(data["tyre"], tuple(f.name for f in fields(Tyre)), "[tyre]", path)
        tyre = Tyre(**{f.name: _number(t, f.name, "[tyre]", path) for f in fields(Tyre)})
    return finish_vehicle(Vehicle(units=units, couplings=couplings, tyre=tyre, source=str(path)))


def vehicle_from_mapping(data: Mapping[str, Any], path: str | Path = "<mapping>") -> Vehicle:
    """Build and validate a :class:`Vehicle` from parsed TOML (either form). Errors name the key and ``path``."""
    path = Path(path)
    if "unit" in data:
        return general_from_mapping(data, path)
    from filters.vehicle_legacy import legacy_from_mapping

    return legacy_from_mapping(data, path)


def load_vehicle(path: str | Path) -> Vehicle:
    """Read ``vehicle.toml``. Raises :class:`ConfigError` with the file and key on any problem."""
    path = Path(path)
    from filters.toml_text import toml_from_bytes

    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError("vehicle file not found", path=path,
                          hint="set `vehicle = ...` in sideslip.toml or run `sideslip-cli init`") from None
    return vehicle_from_mapping(toml_from_bytes(raw, path), path)   # a BOM dropped; not UTF-8/TOML: ConfigError
