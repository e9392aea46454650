"""The plant against independent physics: mirror symmetry, step size, the 5-DoF linear model,
the accelerometer's gravity term."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from filters.vehicle import GRAVITY_M_S2
from plant.scenarios import scenario_from_options
from plant.sensors import SensorOptions, lateral_accelerometer
from plant.simulate import nominal_cornering_stiffness, simulate

EXACT = SensorOptions(noise=False)


@pytest.fixture(scope="module")
def lane_change_left(example_vehicle):
    sc = scenario_from_options("lane_change", duration_s=4.0, turn_in_s=0.5)
    return simulate(sc, example_vehicle, sensors=EXACT)


def test_mirror_manoeuvres_give_mirrored_responses(lane_change_left, example_vehicle) -> None:
    left = lane_change_left
    right = simulate(left.scenario.mirrored(), example_vehicle, sensors=EXACT)
    odd = ["beta1_rad", "beta2_rad", "r1_rad_s", "r2_rad_s", "phi1_rad", "phi2_rad", "articulation_rad",
           "y_m", "psi1_rad", "steer_rad", "ay1_m_s2", "lateral_speed_m_s"]
    even = ["x_m", "speed_m_s", "slip_1f", "slip_1r", "slip_2r"]
    assert np.abs(left.truth["r1_rad_s"]).max() > 0.05, "the manoeuvre must actually turn"
    for key in odd:
        scale = max(np.abs(left.truth[key]).max(), 1e-6)
        np.testing.assert_allclose(right.truth[key], -left.truth[key], atol=1e-9 * scale, err_msg=key)
    for key in even:
        np.testing.assert_allclose(right.truth[key], left.truth[key], rtol=1e-9, atol=1e-12, err_msg=key)
    for a, b in (("1fl", "1fr"), ("2rl", "2rr")):
        np.testing.assert_allclose(right.truth[f"fz_{a}_N"], left.truth[f"fz_{b}_N"], rtol=1e-9)
    for ch in ("tractor_lat_accel", "trailer_yaw_rate", "tractor_roll_rate"):
        np.testing.assert_allclose(right.sensors[ch], -left.sensors[ch], atol=1e-9)


def test_halving_the_step_changes_the_response_by_less_than_0_2_percent(lane_change_left, example_vehicle) -> None:
    coarse = lane_change_left
    assert coarse.stats["step_s"] == pytest.approx(2e-3)
    fine = simulate(coarse.scenario, example_vehicle, sensors=EXACT, max_step_s=1e-3)
    assert fine.stats["step_s"] == pytest.approx(1e-3)
    for key in ("beta1_rad", "r1_rad_s", "phi1_rad", "phi2_rad", "articulation_rad", "steer_rad", "ay1_m_s2"):
        peak = np.abs(fine.truth[key]).max()
        diff = np.abs(coarse.truth[key] - fine.truth[key]).max()
        assert diff < 2e-3 * peak, f"{key}: step halving changed it by {diff / peak:.2%} of its peak"


def _linear_vehicle(vehicle):
    c = nominal_cornering_stiffness(vehicle)
    return vehicle.with_changes(**{"tractor.front_cornering_stiffness": c[0], "tractor.rear_cornering_stiffness": c[1],
                                   "trailer.axle_cornering_stiffness": c[2]})


def test_nominal_cornering_stiffness_is_tyres_times_c1(example_vehicle) -> None:
    c1 = example_vehicle.tyre.lateral_stiffness
    assert nominal_cornering_stiffness(example_vehicle) == pytest.approx(
        tuple(n * c1 for n in example_vehicle.tyres_per_axle))


def test_low_lateral_acceleration_transient_agrees_with_the_5dof_linear_model(example_vehicle) -> None:
    """Feed the plant's own steer history to paper Eq. 2-3 (filters.model) and compare."""
    from filters.model import linear_output_matrices, linear_state_space

    sc = scenario_from_options("lane_change", width_m=0.5, length_m=61.0, duration_s=6.0, turn_in_s=1.0)
    run = simulate(sc, example_vehicle, sensors=EXACT)
    T, S = run.truth, run.stats["clean_sensors"]
    assert np.abs(T["ay1_m_s2"]).max() < 0.3, "must stay far below the limit"
    lin = _linear_vehicle(example_vehicle)
    u = float(T["speed_m_s"].mean())
    A, B = linear_state_space(lin, u)
    C, D = linear_output_matrices(lin, u)
    dt = float(run.time_s[1] - run.time_s[0])
    aug = np.zeros((9, 9))
    aug[:8, :8], aug[:8, 8] = A * dt, B * dt
    E = expm(aug)
    steer = T["steer_rad"]
    x, xs = np.zeros(8), []
    for k in range(len(steer)):
        xs.append(x)
        x = E[:8, :8] @ x + E[:8, 8] * 0.5 * (steer[k] + steer[min(k + 1, len(steer) - 1)])
    xs = np.array(xs)
    z = xs @ C.T + np.outer(steer, D)
    states = {"phi1_rad": 0, "phi1_dot_rad_s": 1, "beta1_rad": 2, "r1_rad_s": 3, "phi2_rad": 4,
              "phi2_dot_rad_s": 5, "beta2_rad": 6, "r2_rad_s": 7}
    for key, i in states.items():
        peak = np.abs(T[key]).max()
        err = np.abs(T[key] - xs[:, i]).max() / peak
        assert err < 0.04, f"{key}: plant and linear model differ by {err:.1%} of the peak"
    for i, ch in enumerate(("tractor_lat_accel", "tractor_yaw_rate", "tractor_roll_rate",
                            "trailer_lat_accel", "trailer_yaw_rate", "trailer_roll_rate")):
        peak = np.abs(S[ch]).max()
        err = np.abs(S[ch] - z[:, i]).max() / peak
        assert err < 0.04, f"{ch}: plant and linear measurement model differ by {err:.1%} of the peak"


@pytest.fixture(scope="module")
def steady_left_turn(example_vehicle):
    """Already on a 1500 m circle at 88 km/h (a_y ~ 0.4 m/s^2), settled before t = 0."""
    sc = scenario_from_options("corner", radius_m=1500.0, speed_kmh=88.0, mu=0.8, duration_s=2.0)
    return simulate(sc, example_vehicle, sensors=EXACT)


def test_low_lateral_acceleration_steady_state_gains_agree_with_the_linear_model(steady_left_turn, example_vehicle) -> None:
    from filters.model import linear_state_space

    T = steady_left_turn.truth
    assert np.ptp(T["r1_rad_s"]) < 0.01 * np.abs(T["r1_rad_s"]).mean(), "not in steady state"
    A, B = linear_state_space(_linear_vehicle(example_vehicle), float(T["speed_m_s"].mean()))
    gains = -np.linalg.solve(A, B)          # steady state per rad of steer
    delta = float(T["steer_rad"].mean())
    for key, i in {"phi1_rad": 0, "beta1_rad": 2, "r1_rad_s": 3, "phi2_rad": 4, "beta2_rad": 6, "r2_rad_s": 7}.items():
        plant_gain = float(T[key].mean()) / delta
        assert plant_gain == pytest.approx(gains[i], rel=0.03), key


def test_steady_left_turn_rolls_outward_and_the_accelerometer_reads_above_the_true_ay(steady_left_turn) -> None:
    T, S = steady_left_turn.truth, steady_left_turn.stats["clean_sensors"]
    # the unrecorded settling ends at the origin heading +X
    assert abs(T["x_m"][0]) < 2.0 and abs(T["y_m"][0]) < 0.5 and abs(T["psi1_rad"][0]) < 5e-3
    assert np.all(T["r1_rad_s"] > 0) and np.all(T["ay1_m_s2"] > 0)
    assert np.all(T["phi1_rad"] > 0) and np.all(T["phi2_rad"] > 0), "a left turn rolls the bodies right side down"
    assert np.all(T["fz_1fr_N"] > T["fz_1fl_N"]), "load moves to the outer (right) wheels"
    excess = S["tractor_lat_accel"] - T["ay1_m_s2"]
    np.testing.assert_allclose(excess, GRAVITY_M_S2 * np.sin(T["phi1_rad"]), rtol=0.02)
    assert np.all(S["trailer_lat_accel"] > T["ay2_m_s2"])


def test_accelerometer_at_rest_on_a_cross_slope_reads_plus_g_sin_slope() -> None:
    g, slope = GRAVITY_M_S2, 0.06          # right side low
    # gravity in the yaw frame of a road banked right side low: (0, -g sin, -g cos)
    reading = lateral_accelerometer(0.0, 0.0, 0.0, 0.0, 0.4, -g * math.sin(slope), -g * math.cos(slope))
    assert reading == pytest.approx(g * math.sin(slope), rel=1e-12)
    # and a body rolled by phi (positive right side down) on a flat road at rest reads +g sin(phi)
    assert lateral_accelerometer(0.03, 0.0, 0.0, 0.0, 0.4, 0.0, -g) == pytest.approx(g * math.sin(0.03))


def test_driving_straight_on_a_cross_slope_reads_g_sin_of_slope_plus_roll(example_vehicle) -> None:
    slope = 0.05
    sc = scenario_from_options("lane_change", width_m=1e-3, duration_s=4.0, turn_in_s=3.0, speed_kmh=60.0)  # a straight road
    run = simulate(sc, example_vehicle, sensors=EXACT, bank_rad=slope)
    T, S = run.truth, run.stats["clean_sensors"]
    late = run.time_s >= 3.0
    assert np.all(T["phi1_rad"][late] > 0), "the body rolls downhill (right side down)"
    assert np.abs(T["ay1_m_s2"][late]).max() < 0.05, "driving straight"
    for unit in ("1", "2"):
        phi = T[f"phi{unit}_rad"][late]
        # reading = cos(phi) a_y + g sin(slope + phi): the slope's g component with the right sign
        gravity_part = S[f"{'tractor' if unit == '1' else 'trailer'}_lat_accel"][late] - np.cos(phi) * T[f"ay{unit}_m_s2"][late]
        np.testing.assert_allclose(gravity_part, GRAVITY_M_S2 * np.sin(slope + phi), atol=2e-3)
