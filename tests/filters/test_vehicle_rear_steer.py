"""A car with rear-wheel steering and the default adaptive groups (round-7 QA): both axles are
steered, so both are in group "1f"; its static loads were refused as "1 axle group(s) cannot be
derived" although a two-axle car is statically determinate."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from filters.vehicle import GRAVITY_M_S2, load_groups, vehicle_from_mapping

CAR = Path(__file__).resolve().parents[2] / "examples" / "vehicles" / "car.toml"


def _rear_steered_car(ratio: float = -0.15):
    data = tomllib.loads(CAR.read_text(encoding="utf-8"))
    data["unit"][0]["axle"][1]["steer_ratio"] = ratio
    return vehicle_from_mapping(data, "rws-car.toml")


def test_a_rear_steered_car_stands_on_both_axles() -> None:
    car = _rear_steered_car()
    front, rear = (a.x for a in car.axles)
    weight = car.total_mass * GRAVITY_M_S2
    # the lever rule: the oracle of a two-axle unit
    assert car.static_loads == pytest.approx((weight * -rear / (front - rear), weight * front / (front - rear)))
    assert car.adaptive_groups == ("1f",)
    assert load_groups(car.units[0]) == [[0], [1]]


def test_the_plant_builds_it_with_the_same_loads() -> None:
    from plant.dynamics import build_model
    from plant.parameters import DEFAULT_PLANT

    car = _rear_steered_car()
    model = build_model(car, DEFAULT_PLANT)
    assert model.fz_static.reshape(-1, 2).sum(axis=1) == pytest.approx(car.static_loads)
    assert len(model.units[0].support_x) == 2


def test_a_bus_with_a_steered_tag_axle_is_told_which_load_groups_it_has() -> None:
    """Default groups put the steered tag axle with the front axle ("1f"), so front | drive | tag are
    three load groups; before, the message said only '3 axle group(s)'."""
    from filters.errors import ConfigError

    bus = {"unit": [{"name": "coach", "mass": 18000.0, "yaw_inertia": 2.0e5, "axle": [
        {"x": 3.8, "cornering_stiffness": 4.4e5, "tyres": 2, "steer_ratio": 1.0},
        {"x": -2.2, "cornering_stiffness": 8.8e5, "tyres": 4},
        {"x": -3.6, "cornering_stiffness": 4.4e5, "tyres": 2, "steer_ratio": -0.3}]}]}
    with pytest.raises(ConfigError) as info:
        vehicle_from_mapping(bus, "bus.toml")
    assert 'unit 1 "coach": the static loads of 3 load group(s) (1f | 1m | 1r;' in str(info.value), str(info.value)
    assert "steered tag axle" in str(info.value)
    # with the tag axle in the drive axle's group they derive (front | drive + tag)
    for axle, group in zip(bus["unit"][0]["axle"], ("front", "rear", "rear")):
        axle["adaptive_group"] = group
    loads = vehicle_from_mapping(bus, "bus.toml").static_loads
    assert sum(loads) == pytest.approx(18000.0 * GRAVITY_M_S2) and loads[1] == loads[2]
