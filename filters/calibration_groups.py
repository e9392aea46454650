"""Which vehicle parameters are the adaptive groups' nominal cornering stiffnesses, and how to set them.

The one place ``calibrate`` learns the vehicle's layout (docs/test-day-calibration.md). Each
adaptive group of the observers (``Vehicle.adaptive_groups``, states
``Vehicle.adaptive_state_names``) has one nominal stiffness C0, the sum over its axles, that
calibration scales by one factor (every axle of the group alike:
``Vehicle.with_changes(group.<name>.cornering_stiffness_scale=...)``). This module says which
``vehicle.toml`` keys hold it:

- the general form (``[[unit]]`` with ``[[unit.axle]]``): one group per ``adaptive_group``, named
  as the group; its keys are the ``cornering_stiffness`` of its axles, the k-th ``[[unit.axle]]``
  header of the whole file for the vehicle's k-th axle (front to back over the units);
- the paper's `[tractor]`/`[trailer]` form (``filters.vehicle_legacy``):

| group           | adaptive state | vehicle.toml key                        | C0 of the group (N/rad) |
|-----------------|----------------|-----------------------------------------|-------------------------|
| tractor front   | dC_1f          | [tractor] front_cornering_stiffness     | the key's value         |
| tractor rear    | dC_1r          | [tractor] rear_cornering_stiffness      | the key's value         |
| trailer         | dC_2           | [trailer] axle_cornering_stiffness      | 3 x the key's value     |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

from filters.vehicle import Vehicle


@dataclass(frozen=True)
class TomlLocation:
    """One key of vehicle.toml: ``key`` in the table ``table``; ``index`` counts that table's headers
    in the file from 0 (the k-th ``[[unit.axle]]`` of the whole file; 0 for a plain table)."""

    table: str
    key: str
    index: int = 0


@dataclass(frozen=True)
class StiffnessGroup:
    """One adaptive group: its name (``adaptive_group``: the key of
    ``group.<adaptive_group>.cornering_stiffness_scale``), a display name, its adaptive state, the
    indices of its axles in ``Vehicle.axles``, and the vehicle.toml keys that hold its stiffness
    with, per key, the axle whose nominal cornering stiffness (N/rad) the key holds."""

    name: str
    state: str
    adaptive_group: str
    axles: tuple[int, ...]
    locations: tuple[TomlLocation, ...]
    location_axles: tuple[int, ...]


_LEGACY = {  # adaptive group of the legacy form -> display name, its key
    "1f": ("tractor front", TomlLocation("tractor", "front_cornering_stiffness")),
    "1r": ("tractor rear", TomlLocation("tractor", "rear_cornering_stiffness")),
    "2": ("trailer", TomlLocation("trailer", "axle_cornering_stiffness")),
}


def stiffness_groups(vehicle: Vehicle) -> tuple[StiffnessGroup, ...]:
    """The adaptive groups of ``vehicle`` in the order of the observers' dC states."""
    out = []
    for g, (group, state) in enumerate(zip(vehicle.adaptive_groups, vehicle.adaptive_state_names)):
        axles = tuple(k for k, gg in enumerate(vehicle.axle_group) if gg == g)
        if vehicle.legacy is not None:
            name, loc = _LEGACY[group]
            out.append(StiffnessGroup(name, state, group, axles, (loc,), (axles[0],)))
        else:
            out.append(StiffnessGroup(group, state, group, axles,
                                      tuple(TomlLocation("unit.axle", "cornering_stiffness", k) for k in axles), axles))
    return tuple(out)


def group_stiffness(vehicle: Vehicle, group: StiffnessGroup) -> float:
    """C0 of the group, N/rad (the sum over its axles)."""
    return float(sum(vehicle.axles[k].cornering_stiffness for k in group.axles))


def field_values(vehicle: Vehicle, group: StiffnessGroup) -> tuple[float, ...]:
    """The value of each of the group's vehicle.toml keys (``locations`` order) on ``vehicle``, N/rad."""
    return tuple(float(vehicle.axles[k].cornering_stiffness) for k in group.location_axles)


def scaled_vehicle(vehicle: Vehicle, factors: Mapping[str, float] | Sequence[float]) -> Vehicle:
    """``vehicle`` with each group's nominal stiffness multiplied by its factor (by group name, or a
    sequence in :func:`stiffness_groups` order); masses, geometry and static loads as they are.
    Raises ConfigError for a non-physical result."""
    groups = stiffness_groups(vehicle)
    if not isinstance(factors, Mapping):
        factors = dict(zip((g.name for g in groups), factors))
    if vehicle.legacy is not None:
        # the legacy form's own names: the result stays a legacy vehicle (its names keep working)
        changes = {f"{loc.table}.{loc.key}": vehicle.axles[k].cornering_stiffness * float(factors.get(g.name, 1.0))
                   for g in groups for loc, k in zip(g.locations, g.location_axles)}
    else:
        changes = {f"group.{g.adaptive_group}.cornering_stiffness_scale": float(factors.get(g.name, 1.0))
                   for g in groups}
    return vehicle.with_changes(**changes)
