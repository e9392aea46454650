"""Which vehicle parameters are the adaptive groups' nominal cornering stiffnesses, and how to set them.

The one place ``calibrate`` learns the vehicle's layout (docs/workflow.md). Each adaptive group of
the observers (``filters.tyres.ADAPTIVE_STATES``: dC_1f, dC_1r, dC_2) has one nominal stiffness
C0 that calibration scales by a factor; this module says which ``Vehicle`` fields (dotted names of
``Vehicle.with_changes``) and which ``vehicle.toml`` keys hold it. The paper's layout, the only
one ``filters.vehicle`` reads today:

| group           | adaptive state | vehicle.toml key                        | C0 of the group (N/rad) |
|-----------------|----------------|-----------------------------------------|-------------------------|
| tractor front   | dC_1f          | [tractor] front_cornering_stiffness     | the key's value         |
| tractor rear    | dC_1r          | [tractor] rear_cornering_stiffness      | the key's value         |
| trailer         | dC_2           | [trailer] axle_cornering_stiffness      | 3 x the key's value     |

A general layout (``[[unit]]`` with ``adaptive_group`` per axle) changes only this module: one
:class:`StiffnessGroup` per named group, whose ``locations`` are the ``cornering_stiffness`` keys of
its axles, all scaled by the same factor.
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
    """One adaptive group: its name, adaptive state, the Vehicle fields and vehicle.toml keys that
    hold its nominal stiffness (each scaled by the same factor), and how many axles the group C0
    sums (``axles_per_field``: the trailer's one key stands for three equal axles)."""

    name: str
    state: str
    fields: tuple[str, ...]
    locations: tuple[TomlLocation, ...]
    axles_per_field: int = 1


def stiffness_groups(vehicle: Vehicle) -> tuple[StiffnessGroup, ...]:
    """The adaptive groups of ``vehicle`` in the order of the observers' dC states."""
    del vehicle  # one layout today; a general vehicle lists its own groups here
    return (
        StiffnessGroup("tractor front", "dC_1f", ("tractor.front_cornering_stiffness",),
                       (TomlLocation("tractor", "front_cornering_stiffness"),)),
        StiffnessGroup("tractor rear", "dC_1r", ("tractor.rear_cornering_stiffness",),
                       (TomlLocation("tractor", "rear_cornering_stiffness"),)),
        StiffnessGroup("trailer", "dC_2", ("trailer.axle_cornering_stiffness",),
                       (TomlLocation("trailer", "axle_cornering_stiffness"),), axles_per_field=3),
    )


def _field_value(vehicle: Vehicle, dotted: str) -> float:
    section, _, key = dotted.partition(".")
    return float(getattr(getattr(vehicle, section), key))


def group_stiffness(vehicle: Vehicle, group: StiffnessGroup) -> float:
    """C0 of the group, N/rad (the sum over its axles)."""
    return sum(_field_value(vehicle, f) * group.axles_per_field for f in group.fields)


def field_values(vehicle: Vehicle, group: StiffnessGroup) -> tuple[float, ...]:
    """The values of the group's Vehicle fields (one per ``locations`` entry), N/rad."""
    return tuple(_field_value(vehicle, f) for f in group.fields)


def scaled_vehicle(vehicle: Vehicle, factors: Mapping[str, float] | Sequence[float]) -> Vehicle:
    """``vehicle`` with each group's nominal stiffness multiplied by its factor (by group name, or a
    sequence in :func:`stiffness_groups` order). Raises ConfigError for a non-physical result."""
    groups = stiffness_groups(vehicle)
    if not isinstance(factors, Mapping):
        factors = dict(zip((g.name for g in groups), factors))
    changes: dict[str, float] = {}
    for group in groups:
        factor = float(factors.get(group.name, 1.0))
        for f in group.fields:
            changes[f] = _field_value(vehicle, f) * factor
    # the static loads as they are (with_changes re-derives them otherwise, losing given ones)
    loads = vehicle.static_loads
    changes.update({f"static_loads.{k}": getattr(loads, k) for k in loads.__dataclass_fields__})
    return vehicle.with_changes(**changes)
