"""The plant on every vehicle layout: steady-state gains against the observer model, mirror
symmetry, rest, and the layout's sensors.

Oracle for the gains: ``filters.model.linear_state_space`` (the observers' single-track model,
formulated independently of the plant) with the plant's own nominal axle cornering stiffnesses
(``plant.simulate.nominal_cornering_stiffness``, as the exported vehicle.toml gives the
observers). The plant's steady state is its own equilibrium at a fixed small road-wheel angle
and a held speed, found by Newton's method on ``plant.dynamics.derivatives`` (no integration:
fast, and exactly the plant's equations).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import root

from filters.model import linear_state_space
from filters.vehicle import load_vehicle
from plant import dynamics as dyn
from plant.parameters import DEFAULT_PLANT
from plant.paths import CirclePath
from plant.scenarios import scenario_from_options
from plant.sensors import SensorOptions
from plant.simulate import nominal_cornering_stiffness, simulate

REPO = Path(__file__).resolve().parents[2]
LAYOUTS = {p.stem: p for p in [REPO / "examples" / "vehicle.toml", *sorted((REPO / "examples" / "vehicles").glob("*.toml"))]}

# Agreement of the plant's steady-state gains with the linear single-track model at 0.3 deg of
# steer and 60 km/h (lateral acceleration 0.3-0.9 m/s^2, slip angles < 0.3 deg). What differs
# there: the two-track geometry (each wheel's slip angle from its own velocity, u +- r t/2), the
# lateral load transfer with load-dependent tyre stiffness (second order in the transfer), the
# drive force on the driven axle and the rolling resistance (combined slip, and their moments
# through the steer angle and the articulation), tan(alpha) for alpha, exact trigonometry and
# the kingpin load's roll moment. Measured on the five example layouts: yaw rates within 1.1 %,
# roll angles within 1.3 %, sideslip within 1.4 % of the vehicle's largest sideslip gain. 3 %
# (for beta, which passes through zero with speed: 3 % of the largest sideslip gain) leaves room
# without hiding a wrong sign or a missing term: 10 % off unit 1's rear axle stiffness on the
# model side moves some gain by 17 % (paper vehicle) to 500 % (car).
GAIN_RTOL = 0.03
STEER_RAD = math.radians(0.3)
SPEED_M_S = 60.0 / 3.6


def _layout(name: str):
    return load_vehicle(LAYOUTS[name])


def _inputs(m: dyn.PlantModel, speed: float) -> dyn.Inputs:
    return dyn.Inputs(brake_target=np.zeros(m.n_wheels), brake_rate=np.zeros(m.n_wheels), braking=False,
                      speed_ref=speed, path=CirclePath(1e9, 1e4, 1.0), mu0=0.9, muf=0.7, vf=5.0)


def plant_steady_state(vehicle, speed: float, steer: float) -> tuple[dyn.PlantModel, np.ndarray]:
    """The plant's equilibrium at forward speed ``speed`` (held by the drive) and road-wheel steer ``steer``."""
    m = dyn.build_model(vehicle, DEFAULT_PLANT)
    inp = _inputs(m, speed)
    x0 = np.zeros(m.n_states)
    x0[dyn.S_U1] = speed
    x0[m.i_steer] = steer
    vlx, *_ = dyn.wheel_kinematics(m, x0)
    x0[m.omega] = vlx / m.radius
    fixed = {dyn.S_X, dyn.S_Y, dyn.S_PSI1, dyn.S_U1, m.i_steer, m.i_eint, m.i_efilt,
             *range(m.brake.start, m.brake.stop)}
    free = [i for i in range(m.n_states) if i not in fixed]            # includes the drive force i_vint
    rows = [dyn.S_U1 if i == m.i_vint else i for i in free]          # ... which holds u1' = 0
    scale = np.where(np.isin(free, [m.i_vint, *range(m.lag_hx.start, m.lag_hx.stop),
                                    *range(m.lag_fy.start, m.lag_fy.stop)]), 1e4, 1.0)

    def residual(z):
        x = x0.copy()
        x[free] = z * scale
        dx, _, _ = dyn.derivatives(m, x, inp)
        return dx[rows]

    sol = root(residual, x0[free] / scale, method="hybr", options={"xtol": 1e-13})
    assert sol.success, sol.message
    x = x0.copy()
    x[free] = sol.x * scale
    return m, x


def plant_gains(vehicle, speed: float, steer: float) -> dict[str, float]:
    m, x = plant_steady_state(vehicle, speed, steer)
    kin = dyn.Kinematics(m, x)
    out = {}
    for i, un in enumerate(m.units):
        out[f"beta{i + 1}"] = math.atan2(kin.v[i], kin.u[i]) / steer
        out[f"r{i + 1}"] = kin.r[i] / steer
        if un.roll:
            out[f"phi{i + 1}"] = x[un.i_phi] / steer
    return out


def model_gains(vehicle, speed: float, rear_scale: float = 1.0) -> dict[str, float]:
    """-A^-1 B of the observer model with the plant's nominal axle stiffnesses (unit 1's last
    axle's times ``rear_scale``)."""
    c = list(nominal_cornering_stiffness(vehicle))
    c[len(vehicle.units[0].axles) - 1] *= rear_scale
    it = iter(c)
    nominal = replace(vehicle, units=tuple(replace(u, axles=tuple(replace(a, cornering_stiffness=next(it))
                                                                        for a in u.axles)) for u in vehicle.units))
    a, b = linear_state_space(nominal, speed)
    x = -np.linalg.solve(a, b)
    return {n: float(v) for n, v in zip(nominal.layout.state_names, x) if not n.endswith("_dot")}


def gain_errors(plant: dict[str, float], model: dict[str, float]) -> dict[str, float]:
    """|plant - model| relative to the model gain (beta: to the vehicle's largest beta gain)."""
    beta_scale = max(abs(v) for k, v in model.items() if k.startswith("beta"))
    return {k: abs(plant[k] - v) / (beta_scale if k.startswith("beta") else abs(v)) for k, v in model.items()}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_steady_state_gains_agree_with_the_observer_model(name: str) -> None:
    vehicle = _layout(name)
    plant = plant_gains(vehicle, SPEED_M_S, STEER_RAD)
    model = model_gains(vehicle, SPEED_M_S)
    assert set(plant) == set(model)
    for key, err in gain_errors(plant, model).items():
        assert err <= GAIN_RTOL, f"{name} {key}: plant {plant[key]:.5g}, model {model[key]:.5g} per rad of steer"


@pytest.mark.parametrize("name", ["car", "vehicle"])
def test_the_gain_check_sees_a_10_percent_stiffness_error(name: str) -> None:
    vehicle = _layout(name)
    plant = plant_gains(vehicle, SPEED_M_S, STEER_RAD)
    assert max(gain_errors(plant, model_gains(vehicle, SPEED_M_S, rear_scale=0.9)).values()) > GAIN_RTOL


def mirror(m: dyn.PlantModel, x: np.ndarray, *, derivative_of_lags: bool = False) -> np.ndarray:
    """The state of the mirror-image motion (reflection in the X-Z plane): lateral quantities
    change sign, left and right wheels swap."""
    y = x.copy()
    odd = [dyn.S_Y, dyn.S_PSI1, dyn.S_V1, dyn.S_R1, *m.i_theta, m.i_steer, m.i_eint, m.i_efilt]
    for un in m.units:
        odd.append(un.i_r)
        if un.roll:
            odd += [un.i_phi, un.i_phi + 1]
    odd += list(range(m.lag_fy.start, m.lag_fy.stop))
    y[odd] = -y[odd]
    for block in (m.omega, m.brake):
        w = y[block].reshape(-1, 2)[:, ::-1].reshape(-1)
        y[block] = w
    return y


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_the_equations_are_mirror_symmetric(name: str) -> None:
    """d/dt of the mirrored state is the mirrored d/dt, at a busy state (rolled, articulated, slipping)."""
    m = dyn.build_model(_layout(name), DEFAULT_PLANT)
    rng = np.random.default_rng(3)
    x = np.zeros(m.n_states)
    x[dyn.S_U1], x[dyn.S_V1], x[dyn.S_R1] = 20.0, 0.4, 0.15
    for un in m.units[1:]:
        x[un.i_r] = 0.12 + 0.02 * rng.standard_normal()
    for un in m.units:
        if un.roll:
            x[un.i_phi], x[un.i_phi + 1] = 0.03 * rng.standard_normal(), 0.05 * rng.standard_normal()
    x[list(m.i_theta)] = 0.1 * rng.standard_normal(len(m.i_theta))
    x[m.i_steer] = 0.03
    x[m.omega] = 20.0 / m.radius * (1 + 0.02 * rng.standard_normal(m.n_wheels))
    x[m.brake] = 500.0 * rng.random(m.n_wheels)
    x[m.lag_ax] = rng.standard_normal(m.n_units)
    x[m.lag_hx] = 1e3 * rng.standard_normal(len(range(m.lag_hx.start, m.lag_hx.stop)))
    x[m.lag_fy] = 1e4 * rng.standard_normal(len(m.axle_tags))
    inp = _inputs(m, 20.0)
    inp.brake_rate = np.full(m.n_wheels, 5.0)
    dx, _, _ = dyn.derivatives(m, x, inp)
    dx_m, _, _ = dyn.derivatives(m, mirror(m, x), inp)
    scale = np.maximum(np.abs(dx), 1.0)
    np.testing.assert_allclose(dx_m / scale, mirror(m, dx) / scale, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_a_vehicle_at_rest_stays_at_rest(name: str) -> None:
    from plant.simulate import _ros2_step

    m = dyn.build_model(_layout(name), DEFAULT_PLANT)
    inp = _inputs(m, 0.0)
    x = np.zeros(m.n_states)
    dx, _, _ = dyn.derivatives(m, x, inp)
    assert np.abs(dx).max() == 0.0
    for _ in range(40):       # 0.2 s at the coarsest step
        x = _ros2_step(m, x, inp, 5e-3)
    assert np.abs(x).max() == 0.0
    fz, coupling = dyn.normal_loads(m, x)
    np.testing.assert_allclose(fz.reshape(-1, 2).sum(axis=1), m.vehicle.static_loads, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_the_sensors_are_the_layouts(name: str) -> None:
    """One lateral accelerometer and yaw gyro per unit, a roll gyro per rolling unit, wheel speeds per axle tag."""
    vehicle = _layout(name)
    run = simulate(scenario_from_options("lane_change", duration_s=0.1, turn_in_s=0.05), vehicle,
                   sensors=SensorOptions(noise=False), max_step_s=5e-3)
    lay = vehicle.layout
    wheels = {c for tag in lay.axle_tags for c in lay.wheel_speed_channels[tag]}
    assert set(run.sensors) == {"speed", "lateral_speed", "steer", *lay.measurement_channels, *wheels}
    for i in range(len(vehicle.units)):
        assert f"beta{i + 1}_rad" in run.truth and f"r{i + 1}_rad_s" in run.truth
    assert {f"slip_{t}" for t in lay.axle_tags} <= set(run.truth)


def test_a_vehicle_without_a_tyre_table_gets_a_tyre_from_its_axle_stiffnesses() -> None:
    """No [tyre]: C1 = mean axle C_alpha / tyres, so the plant's nominal stiffnesses are the file's
    when every axle has the same per-tyre stiffness, and the gains still agree."""
    car = _layout("car")
    bare = replace(car, tyre=None)
    m = dyn.build_model(bare, DEFAULT_PLANT)
    per_tyre = [a.cornering_stiffness / a.tyres for a in car.axles]
    assert m.tyre.lateral_stiffness == pytest.approx(np.mean(per_tyre), rel=1e-15)
    assert m.tyre.rolling_radius == DEFAULT_PLANT.light.rolling_radius_m
    assert nominal_cornering_stiffness(bare) == pytest.approx([np.mean(per_tyre) * a.tyres for a in car.axles])
    errors = gain_errors(plant_gains(bare, SPEED_M_S, STEER_RAD), model_gains(bare, SPEED_M_S))
    assert max(errors.values()) <= GAIN_RTOL
