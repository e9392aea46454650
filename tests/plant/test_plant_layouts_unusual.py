"""The plant on layouts no example has (round-7 QA, tests/integration/data/unusual-vehicles): an
8x4 rigid with two steer ratios, a coach with a counter-steered tag axle, a rear-steered car, a 6x2
tractor with a steered trailer axle, truck + single-axle dolly + semitrailer, a four-axle trailer.

Oracle: the observers' linear model (``filters.model``, formulated independently of the plant),
as in test_plant_layouts.py, whose steady-state solver and tolerance this reuses. At 40 km/h every
sideslip gain is well away from its sign change (at 60 km/h the 8x4's beta1 gain is 0.006 rad/rad,
so 3 % of it is below what the two-track geometry moves); measured worst: 1.5 % (the semitrailer's
roll behind the dolly), 0.1-1.2 % elsewhere. Mirror symmetry of the equations too."""

from __future__ import annotations

from pathlib import Path

import pytest

from filters.vehicle import load_vehicle

from test_plant_layouts import GAIN_RTOL, STEER_RAD, gain_errors, model_gains, plant_gains

UNUSUAL = Path(__file__).resolve().parents[1] / "integration" / "data" / "unusual-vehicles"
SPEED_M_S = 40.0 / 3.6


@pytest.mark.parametrize("name", sorted(p.stem for p in UNUSUAL.glob("*.toml")))
def test_steady_state_gains_agree_with_the_observer_model(name: str) -> None:
    vehicle = load_vehicle(UNUSUAL / f"{name}.toml")
    plant = plant_gains(vehicle, SPEED_M_S, STEER_RAD)
    model = model_gains(vehicle, SPEED_M_S)
    assert set(plant) == set(model)
    for key, err in gain_errors(plant, model).items():
        assert err <= GAIN_RTOL, f"{name} {key}: plant {plant[key]:.5g}, model {model[key]:.5g} per rad of steer"
