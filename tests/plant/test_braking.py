"""Speed hold, anti-lock (ASD) cycling and slip control (SC) on a low-friction surface."""

from __future__ import annotations

import numpy as np
import pytest

from plant.scenarios import scenario_from_options
from plant.sensors import SensorOptions
from plant.simulate import simulate
from plant.tyre import peak_slip

EXACT = SensorOptions(noise=False)
SLIPS = ("slip_1f", "slip_1r", "slip_2f", "slip_2m", "slip_2r")


def _straight_stop(vehicle, braking: str):
    # 30 km/h on mu = 0.15, braking from 0.5 s; a nearly straight road (1 cm lane change) keeps it short
    sc = scenario_from_options("lane_change", braking=braking, speed_kmh=30.0, mu=0.15, width_m=0.01,
                               turn_in_s=0.5, duration_s=12.0)
    return simulate(sc, vehicle, sensors=EXACT)


@pytest.fixture(scope="module")
def asd_stop(example_vehicle):
    return _straight_stop(example_vehicle, "asd")


@pytest.fixture(scope="module")
def sc_stop(example_vehicle):
    return _straight_stop(example_vehicle, "sc")


def test_braking_stops_the_vehicle_cleanly_below_1_m_s(asd_stop, sc_stop) -> None:
    for run in (asd_stop, sc_stop):
        v = run.truth["speed_m_s"]
        assert run.stats["end"] == "stopped"
        assert v[-1] < 1.0 <= v[-2]
        assert np.all(np.isfinite(np.vstack(list(run.truth.values()))))
        assert np.all(np.diff(v[run.time_s > 1.0]) < 0), "speed falls throughout the stop"


def test_deceleration_is_bounded_by_the_road_friction(asd_stop, sc_stop) -> None:
    g = 9.81
    for run in (asd_stop, sc_stop):
        mu = run.truth["mu0"][0]      # the tyres' static friction: no tyre force exceeds mu0 Fz
        t, v = run.time_s, run.truth["speed_m_s"]
        braking = t > 1.5
        mean_decel = -(v[braking][-1] - v[braking][0]) / (t[braking][-1] - t[braking][0])
        assert 0.5 * mu * g < mean_decel < mu * g, f"mean deceleration {mean_decel:.2f} m/s^2"


def test_asd_cycles_the_wheels_instead_of_locking_them(asd_stop) -> None:
    run = asd_stop
    assert run.stats["asd_dumps"] >= 20, "an anti-lock system dumps pressure repeatedly"
    t = run.time_s
    moving = (t > 1.0) & (run.truth["speed_m_s"] > 3.0)
    for key in SLIPS:
        slip = run.truth[key][moving]
        assert slip.max() < 0.6, f"{key} approaches lock ({slip.max():.2f})"
        assert slip.mean() > 0.03, f"{key} is hardly braked"
        assert np.ptp(slip) > 0.05, f"{key} should cycle"
    torque = run.truth["brake_torque_2ml_N_m"][moving]
    assert np.sum(np.diff(np.sign(np.diff(torque))) != 0) > 6, "brake torque rises and falls"


def test_slip_control_holds_each_wheel_near_the_peak_friction_slip(sc_stop, example_vehicle) -> None:
    run = sc_stop
    t = run.time_s
    settled = (t > 1.5) & (run.truth["speed_m_s"] > 3.0)
    fz = 0.5 * example_vehicle.static_loads[3]   # 2m
    c2 = example_vehicle.tyre.longitudinal_stiffness
    speeds = run.truth["speed_m_s"][settled]
    mu0, muf = run.truth["mu0"][0], run.truth["muf"][0]
    assert mu0 > 0.15 and muf == pytest.approx(0.75 * mu0)
    targets = peak_slip(np.full(speeds.shape, fz), speeds, np.full(speeds.shape, c2), mu0, muf, 5.0, 0.04, 0.35)
    slip = run.truth["slip_2m"][settled]
    assert np.abs(slip - targets).mean() < 0.01, "SC tracks the peak-friction slip"
    for key in SLIPS:
        s = run.truth[key][settled]
        assert 0.03 < s.mean() < 0.3 and s.std() < 0.03, key


def test_without_braking_the_speed_controller_holds_speed_through_a_lane_change(example_vehicle) -> None:
    sc = scenario_from_options("lane_change", speed_kmh=60.0, mu=0.8, duration_s=5.0, turn_in_s=0.5)
    run = simulate(sc, example_vehicle, sensors=EXACT)
    v = run.truth["speed_m_s"]
    assert np.abs(v - sc.speed_m_s).max() < 0.3
    assert run.truth["slip_1r"].mean() < 0 < -run.truth["slip_1r"].mean() < 0.02, "the drive axle carries small drive slip"
    assert np.abs(run.truth["slip_1f"]).max() < 1e-3


def test_braking_starts_at_turn_in(asd_stop, sc_stop) -> None:
    for run in (asd_stop, sc_stop):
        before = run.time_s < run.scenario.turn_in_s
        torque = run.truth["brake_torque_1fl_N_m"]
        assert np.all(torque[before] == 0.0)
        assert torque[~before][:20].max() > 500.0


def test_slip_controlled_braking_in_a_lane_change_is_mirror_symmetric(example_vehicle) -> None:
    sc = scenario_from_options("lane_change", braking="sc", speed_kmh=40.0, mu=0.12, width_m=3.0,
                               turn_in_s=0.5, duration_s=3.0)
    left = simulate(sc, example_vehicle, sensors=EXACT)
    right = simulate(sc.mirrored(), example_vehicle, sensors=EXACT)
    assert left.truth["slip_2m"].max() > 0.05
    for key in ("beta1_rad", "r1_rad_s", "articulation_rad", "y_m"):
        scale = np.abs(left.truth[key]).max()
        np.testing.assert_allclose(right.truth[key], -left.truth[key], atol=1e-9 * scale, err_msg=key)
    np.testing.assert_allclose(right.truth["slip_1fr"], left.truth["slip_1fl"], atol=1e-9)
    np.testing.assert_allclose(right.truth["speed_m_s"], left.truth["speed_m_s"], rtol=1e-12)
