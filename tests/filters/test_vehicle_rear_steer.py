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
