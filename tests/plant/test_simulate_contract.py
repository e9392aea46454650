"""simulate() returns what docs/architecture.md promises: canonical channels, truth keys, shapes."""

from __future__ import annotations

import numpy as np
import pytest

from filters.errors import ConfigError
from filters.layout import AXLE_TAGS, CANONICAL_CHANNELS
from plant.scenarios import scenario_from_options
from plant.simulate import SimulatedRun, simulate

TRUTH_KEYS = ("beta1_rad", "beta2_rad", "r1_rad_s", "r2_rad_s", "phi1_rad", "phi2_rad", "phi1_dot_rad_s",
              "phi2_dot_rad_s", "articulation_rad", "x_m", "y_m", "psi1_rad", "speed_m_s", "lateral_speed_m_s",
              "ay1_m_s2", "steer_rad", "mu")


@pytest.fixture(scope="module")
def run(example_vehicle) -> SimulatedRun:
    return simulate(scenario_from_options("j_turn", duration_s=1.0, turn_in_s=0.2), example_vehicle, sensor_rate_hz=200.0)


def test_channels_truth_and_time(run) -> None:
    n = 201
    np.testing.assert_allclose(run.time_s, np.arange(n) / 200.0)
    # the paper vehicle's sensors: every canonical channel but the (absent) third unit's
    # (and no measured sideslip channel: the plant's reference is the INS lateral speed)
    assert set(run.sensors) == {c for c in CANONICAL_CHANNELS if not c.startswith("trailer2_") and c != "sideslip"}
    wheels = ("1fl", "1fr", "1rl", "1rr", "2fl", "2fr", "2ml", "2mr", "2rl", "2rr")
    keys = set(TRUTH_KEYS) | {f"slip_{a}" for a in AXLE_TAGS} | {f"fz_{w}_N" for w in wheels}
    assert keys <= set(run.truth)
    for arr in list(run.sensors.values()) + list(run.truth.values()):
        assert arr.shape == (n,)
    np.testing.assert_allclose(run.truth["mu"], 0.8)
    # beta1 is atan2(v_y, v_x) at the tractor CoG
    np.testing.assert_allclose(run.truth["beta1_rad"], np.arctan2(run.truth["lateral_speed_m_s"], run.truth["speed_m_s"]))


def test_static_loads_are_the_vehicles_when_driving_straight(run, example_vehicle) -> None:
    loads = example_vehicle.static_loads
    fz = run.truth
    np.testing.assert_allclose(fz["fz_1fl_N"][0] + fz["fz_1fr_N"][0], loads[0], rtol=1e-9)
    np.testing.assert_allclose(fz["fz_2ml_N"][0] + fz["fz_2mr_N"][0], loads[3], rtol=1e-9)
    total = sum(fz[f"fz_{w}_N"] for w in ("1fl", "1fr", "1rl", "1rr", "2fl", "2fr", "2ml", "2mr", "2rl", "2rr"))
    np.testing.assert_allclose(total, sum(loads), rtol=1e-9)  # load transfer conserves the weight


def test_wheel_speeds_are_angular_and_match_the_speed(run, example_vehicle) -> None:
    radius = example_vehicle.tyre.rolling_radius
    clean = run.stats["clean_sensors"]
    np.testing.assert_allclose(clean["wheel_speed_2ml"][:20] * radius, clean["speed"][:20], rtol=1e-3)


def test_bad_rate_is_a_config_error(example_vehicle) -> None:
    with pytest.raises(ConfigError, match="rate"):
        simulate(scenario_from_options("j_turn", duration_s=1.0), example_vehicle, sensor_rate_hz=0.0)


def test_road_mu_is_the_peak_lateral_force_coefficient_of_the_plant_tyre(example_vehicle) -> None:
    from plant.dynamics import build_model
    from plant.parameters import DEFAULT_PLANT
    from plant.simulate import road_friction
    from plant.tyre import fancher_forces

    m = build_model(example_vehicle, DEFAULT_PLANT)
    for speed_kmh, mu in ((35.0, 0.15), (88.0, 0.8)):
        sc = scenario_from_options("corner", speed_kmh=speed_kmh, mu=mu)
        mu0, muf, vf = road_friction(m, sc)
        assert mu0 > mu and muf == pytest.approx(0.75 * mu0)
        fz = example_vehicle.static_loads[3] / 2   # 2m
        alpha = np.radians(np.linspace(0.01, 45.0, 20000))
        _, fy = fancher_forces(np.tan(alpha), 0 * alpha, fz + 0 * alpha, sc.speed_m_s + 0 * alpha,
                               example_vehicle.tyre.lateral_stiffness, 0.0, mu0, muf, vf)
        assert np.max(-fy) / fz == pytest.approx(mu, rel=2e-3)
