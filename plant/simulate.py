"""Run a manoeuvre on the nonlinear plant: truth and sensor channels at the sensor rate.

Integrator: fixed step h <= 2 ms (an integer fraction of the sensor period), the two-stage
Rosenbrock W-method ROS2 (Verwer et al. 1999; second order for any Jacobian approximation)
with the Jacobian taken as the diagonal d(omega')/d(omega) of the wheel-spin equations only.
For the body states it reduces to Heun's method; for the wheel spins it is L-stable, which the
stiff wheel dynamics near standstill need (eigenvalue ~ C2 R^2 / (I V), thousands per second at
walking pace). Braking controllers (ASD, SC) are discrete at 100 Hz and hold their outputs
through each step. See docs/plant.md.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from filters.errors import ConfigError
from filters.layout import UNIT_CHANNEL_PREFIXES
from filters.vehicle import GRAVITY_M_S2, Vehicle
from plant import dynamics as dyn
from plant.parameters import DEFAULT_PLANT, PlantParameters
from plant.paths import path_for
from plant.scenarios import Scenario
from plant.sensors import SensorOptions, apply_sensor_options, lateral_accelerometer
from plant.tyre import load_factor, peak_lateral_coefficient, peak_slip


@dataclass(frozen=True)
class SimulatedRun:
    """Result of :func:`simulate`.

    time_s (N,): s from the start of the record, uniform at the sensor rate.
    sensors: canonical channel -> (N,) reading (SI, ISO 8855, noisy, NaN = dropped sample).
    truth: name -> (N,) true value (see ``TRUTH_KEYS`` in docs/plant.md; SI, key suffix = unit).
    stats: wall time, steps, step size, why the run ended.
    """

    scenario: Scenario
    vehicle: Vehicle
    time_s: np.ndarray
    sensors: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    stats: dict = field(default_factory=dict)


def nominal_cornering_stiffness(vehicle: Vehicle, params: PlantParameters = DEFAULT_PLANT) -> tuple[float, ...]:
    """Sum of the plant's tyre lateral stiffnesses on each axle at static load, N/rad (one per axle).

    Paper Section 4.1: the observers' nominal C_alpha(0),n. In this plant every tyre has the
    lateral stiffness C1 of vehicle.toml at its own static load, so axle n gives N_a,n * C1.
    """
    m = dyn.build_model(vehicle, params)
    k = load_factor(m.fz_static, m.fz_static, params.friction.load_sensitivity)  # = 1 at static load
    per_wheel = m.tyre.lateral_stiffness * k * m.tyres
    return tuple(float(per_wheel[m.wheel_axle == a].sum()) for a in range(len(m.axle_tags)))


def road_friction(m: dyn.PlantModel, scenario: Scenario) -> tuple[float, float, float]:
    """Fancher (mu0, muf, Vf) of every tyre on the scenario's road.

    The scenario's mu is the road's *peak lateral force coefficient* at the manoeuvre speed:
    mu0 is scaled so that the plant's tyre (a tyre of the last unit at static load, pure lateral slip)
    peaks at Fy / Fz = mu; muf = mu0 * muf_ratio. With the exponential friction law the
    lateral force never reaches mu0 Fz (about 0.75-0.9 mu0 at 10-25 m/s), so taking mu0 = mu
    would leave the vehicle well short of the friction the scenario names.
    """
    fr = m.params.friction
    wheel = m.reference_wheel  # the last unit's middle (or first of the rear half) axle, left
    fz = m.fz_static[wheel] / m.tyres[wheel]
    c1 = m.tyre.lateral_stiffness

    def excess(mu0: float) -> float:
        return peak_lateral_coefficient(fz, c1, scenario.speed_m_s, mu0, fr.muf_ratio, fr.shaping_velocity_m_s) - scenario.mu

    # the peak coefficient rises monotonically with mu0 and lies below mu0 (0.7-0.95 mu0 in practice)
    mu0 = brentq(excess, scenario.mu, 3.0 * scenario.mu, xtol=1e-7)
    return mu0, mu0 * fr.muf_ratio, fr.shaping_velocity_m_s


# ---- controllers ---------------------------------------------------------------------------

class _BrakeController:
    """Discrete (100 Hz) brake pressure logic for the ASD and SC modes."""

    def __init__(self, m: dyn.PlantModel, scenario: Scenario, mu0: float, muf: float, vf: float):
        self.m, self.mode, self.b = m, scenario.braking, m.params.brakes
        self.start = scenario.turn_in_s
        self.mu0, self.muf, self.vf = mu0, muf, vf
        self.state = np.zeros(m.n_wheels, dtype=int)   # ASD: 0 apply, 1 hold, 2 dump
        self.prev_omega: np.ndarray | None = None
        self.sc_integral = np.zeros(m.n_wheels)
        self.dumps = 0

    def update(self, t: float, x: np.ndarray, inp: dyn.Inputs, fx_wheel: np.ndarray | None, fz: np.ndarray | None) -> None:
        """Set the brake targets held through the next steps (fx_wheel, fz needed only while braking)."""
        m, b = self.m, self.b
        n = m.n_wheels
        omega = x[m.omega]
        if self.mode == "none" or t < self.start - 1e-12:
            inp.braking = False
            inp.brake_target = np.zeros(n)
            inp.brake_rate = np.full(n, 1.0 / b.dump_time_constant_s)
            self.prev_omega = omega.copy()
            return
        inp.braking = True
        vlx, _, _, _, _ = dyn.wheel_kinematics(m, x)
        lam = np.array([dyn.wheel_slip(m, v, w) for v, w in zip(vlx.tolist(), omega.tolist())])
        if self.mode == "asd":
            prev = omega if self.prev_omega is None else self.prev_omega
            decel = -(omega - prev) * m.radius / b.controller_period_s
            dump = (lam > b.asd_slip_dump) | ((decel > b.asd_wheel_decel_dump_m_s2) & (lam > 0.02))
            apply = (~dump) & (lam < b.asd_slip_apply)
            new = np.where(dump, 2, np.where(apply, 0, 1))
            self.dumps += int(np.sum((new == 2) & (self.state != 2)))
            self.state = new
            inp.brake_target = np.where(new == 0, m.max_brake, 0.0)
            inp.brake_rate = np.where(new == 0, 1.0 / b.apply_time_constant_s,
                                      np.where(new == 2, 1.0 / b.dump_time_constant_s, 0.0))
        else:  # "sc": hold each wheel at the slip of peak braking force
            n_t = m.tyres
            k = load_factor(fz, m.fz_static, m.params.friction.load_sensitivity)
            c2 = m.tyre.longitudinal_stiffness * k
            speed = np.maximum(vlx, m.params.integration.min_speed_m_s)
            target = peak_slip(fz / n_t, speed, c2, self.mu0, self.muf, self.vf, b.sc_slip_min, b.sc_slip_max)
            gain = b.sc_gain_N_m_s_per_m * speed * n_t
            # PI on the slip error with the wheel's own friction torque as feed-forward
            err = target - lam
            self.sc_integral = np.clip(self.sc_integral + gain * err * b.controller_period_s / b.sc_integral_time_s,
                                       -m.max_brake, m.max_brake)
            cmd = m.radius * np.maximum(-fx_wheel, 0.0) + gain * err + self.sc_integral
            inp.brake_target = np.clip(cmd, 0.0, m.max_brake)
            inp.brake_rate = np.full(n, 1.0 / b.sc_time_constant_s)
        self.prev_omega = omega.copy()


# ---- initial state -------------------------------------------------------------------------

def _initial_state(m: dyn.PlantModel, scenario: Scenario, inp: dyn.Inputs) -> np.ndarray:
    v = scenario.speed_m_s
    x = np.zeros(m.n_states)
    x[dyn.S_U1] = v
    on_circle = scenario.kind == "corner" and scenario.entry == "on_circle"
    if on_circle:
        side, radius = scenario.side, scenario.radius_m
        r = side * v / radius
        for un in m.units:
            x[un.i_r] = r
        # kinematic sideslip guess (the settling phase corrects it): each unit turns about the
        # line through its rearmost load group; theta_j follows from the coupling offsets
        turn_x = [un.support_x[-2] if un.front_bears_load else un.support_x[-1] for un in m.units]
        x[dyn.S_V1] = -r * turn_x[0]
        for j in range(m.n_units - 1):
            a, b = m.units[j], m.units[j + 1]
            x[m.i_theta[j]] = side * ((b.front_x - turn_x[j + 1]) - (a.rear_x - turn_x[j])) / radius
        # start the settling phase where the vehicle reaches the origin, heading +X, at t = 0
        arc = -v * m.params.integration.corner_settle_s / radius
        x[dyn.S_X] = radius * math.sin(arc)
        x[dyn.S_Y] = side * radius * (1.0 - math.cos(arc))
        x[dyn.S_PSI1] = side * arc
        steer = side * m.steer_wheelbase / radius
        x[m.i_steer] = steer
        x[m.i_eint] = steer                    # the driver's integral action holds the steady steer
    w = m.params.wheels
    resist = (w.rolling_resistance * m.total_mass * GRAVITY_M_S2
              + 0.5 * w.air_density_kg_m3 * m.cls.drag_area_m2 * v * v)
    x[m.i_vint] = resist
    vlx, _, _, _, _ = dyn.wheel_kinematics(m, x)
    x[m.omega] = vlx / m.radius
    return x


# ---- integration ---------------------------------------------------------------------------

_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def _ros2_step(m: dyn.PlantModel, x: np.ndarray, inp: dyn.Inputs, h: float,
               start: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """One ROS2 step (W-method, Jacobian = diagonal wheel-spin terms only).

    start: (dx/dt, Jacobian) at (x, inp) when the caller has them already (else evaluated here).
    """
    f0, jac, _ = dyn.derivatives(m, x, inp, want_jacobian=True) if start is None else (*start, None)
    # W = I - gamma h J: 1 on the diagonal but for the wheel spins (k = W^-1 (...))
    w_spin = 1.0 - _GAMMA * h * jac
    k1 = f0.copy()
    k1[m.omega] /= w_spin
    f1, _, _ = dyn.derivatives(m, x + h * k1, inp)
    k2 = f1 - 2.0 * k1
    k2[m.omega] /= w_spin
    x_new = x + 1.5 * h * k1 + 0.5 * h * k2
    x_new[m.omega] = np.maximum(x_new[m.omega], 0.0)
    x_new[m.brake] = np.maximum(x_new[m.brake], 0.0)
    return x_new


def _readings(m: dyn.PlantModel, x: np.ndarray, inp: dyn.Inputs, aux: dict | None = None) -> tuple[dict[str, float], dict]:
    """Exact sensor readings (canonical channels) and the auxiliary outputs at state x.

    aux: the auxiliary outputs of ``dyn.derivatives(m, x, inp, want_aux=True)`` if already at hand.
    """
    if aux is None:
        _, _, aux = dyn.derivatives(m, x, inp, want_aux=True)
    kin = aux["kin"]
    gz = aux["gravity_z"]
    out: dict[str, float] = {}
    cog_ay = []
    for i, un in enumerate(m.units):
        prefix = UNIT_CHANNEL_PREFIXES[i]
        phi = x[un.i_phi] if un.roll else 0.0
        phid, ddphi, ay, hs = kin.pd[i], aux["ddphi"][i], aux["ay"][i], un.sensor_height
        c = math.cos(phi)
        reading = lateral_accelerometer(phi, phid, ddphi, ay, hs, aux["gravity_y"][i], gz)
        # true lateral acceleration of the whole-mass CoG (sensor point) in the yaw frame, without gravity
        cog_ay.append(ay - hs * (ddphi * c - phid * phid * math.sin(phi)))
        out[f"{prefix}_lat_accel"] = reading
        out[f"{prefix}_yaw_rate"] = kin.r[i] * c
        if un.roll:
            out[f"{prefix}_roll_rate"] = phid
    aux["ay_cog"] = cog_ay
    hs1, s1, c1 = m.units[0].sensor_height, kin.s[0], kin.c[0]
    out["speed"] = x[dyn.S_U1] + x[dyn.S_R1] * hs1 * s1
    out["lateral_speed"] = x[dyn.S_V1] - hs1 * c1 * kin.pd[0]
    out["steer"] = x[m.i_steer]
    for tag, w in zip(m.wheel_tags, x[m.omega]):
        out[f"wheel_speed_{tag}"] = float(w)
    return out, aux


def simulate(scenario: Scenario, vehicle: Vehicle, *, sensor_rate_hz: float = 100.0, seed: int = 0,
             sensors: SensorOptions | None = None, params: PlantParameters = DEFAULT_PLANT,
             max_step_s: float | None = None, bank_rad: float = 0.0,
             progress: Callable[[float, float], None] | None = None) -> SimulatedRun:
    """Simulate ``scenario`` with ``vehicle``; deterministic for a given seed.

    sensor_rate_hz: sample rate of the outputs; seed: noise seed; sensors: imperfections
    (default: noise only). params: plant-only parameters; max_step_s: integration step bound
    (default params.integration.max_step_s); bank_rad: road cross-slope (right side low positive).
    progress: called as ``progress(simulated_s, duration_s)`` after every simulated second and
    at the end (for a progress display; it must not raise).
    Returns a :class:`SimulatedRun` with every channel sampled at t = k / sensor_rate_hz.
    """
    if not (isinstance(sensor_rate_hz, (int, float)) and math.isfinite(sensor_rate_hz) and 1.0 <= sensor_rate_hz <= 2000.0):
        raise ConfigError(f"sensor rate must lie in [1, 2000] Hz, found {sensor_rate_hz!r}")
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"simulate needs a plant.scenarios.Scenario, found {type(scenario).__name__}",
                          hint="build one with plant.scenarios.scenario_from_options(kind, ...)")
    sensors = SensorOptions() if sensors is None else sensors
    if not isinstance(sensors, SensorOptions):
        raise ConfigError(f"sensors must be a plant.sensors.SensorOptions, found {type(sensors).__name__}")
    if max_step_s is not None and not (math.isfinite(max_step_s) and 1e-5 <= max_step_s <= 5e-3):
        raise ConfigError(f"integration step must lie in [1e-5, 5e-3] s, found {max_step_s!r}",
                          hint="the wheel and body dynamics are validated at steps of 1-2 ms")
    if not math.isfinite(bank_rad) or abs(bank_rad) > 0.3:
        raise ConfigError(f"road bank must lie within +-0.3 rad, found {bank_rad!r}")
    wall0 = _time.perf_counter()
    m = dyn.build_model(vehicle, params)
    period = 1.0 / sensor_rate_hz
    h_max = params.integration.max_step_s if max_step_s is None else float(max_step_s)
    sub = max(1, int(math.ceil(period / h_max - 1e-9)))
    h = period / sub
    mu0, muf, vf = road_friction(m, scenario)
    inp = dyn.Inputs(brake_target=np.zeros(m.n_wheels), brake_rate=np.full(m.n_wheels, 10.0),
                     braking=False, speed_ref=scenario.speed_m_s, path=path_for(scenario),
                     mu0=mu0, muf=muf, vf=vf, bank_rad=float(bank_rad))
    ctrl = _BrakeController(m, scenario, mu0, muf, vf)
    x = _initial_state(m, scenario, inp)
    ctrl_period = params.brakes.controller_period_s
    ctrl_every = max(1, int(round(ctrl_period / h)))

    steps = 0
    # unrecorded settling phase on the circle (corner, on_circle), controllers inactive
    if scenario.kind == "corner" and scenario.entry == "on_circle":
        for _ in range(int(round(params.integration.corner_settle_s / h))):
            x = _ros2_step(m, x, inp, h)
            steps += 1

    n_samples = int(math.floor(scenario.duration_s * sensor_rate_hz + 1e-9)) + 1
    clean: dict[str, list[float]] = {}
    truth: dict[str, list] = {}
    times: list[float] = []
    reason = "duration"
    stop_speed = params.integration.stop_speed_m_s
    k_step = 0
    progress_every = max(1, int(round(sensor_rate_hz)))     # samples in one simulated second
    for j in range(n_samples):
        t_now = j * period
        if not np.all(np.isfinite(x)):
            reason = "diverged"
            break
        # one evaluation at the sample serves the readings, the brake controller and, if the
        # controller leaves the inputs as they were, the first integration step
        f0, jac, aux = dyn.derivatives(m, x, inp, want_jacobian=True, want_aux=True)
        readings, aux = _readings(m, x, inp, aux)
        times.append(t_now)
        for key, val in readings.items():
            clean.setdefault(key, []).append(val)
        _record_truth(truth, m, x, aux, scenario)
        if inp.braking and x[dyn.S_U1] < stop_speed:
            reason = "stopped"
            break
        if progress is not None and j % progress_every == 0 and j:
            progress(t_now, scenario.duration_s)
        if j == n_samples - 1:
            break
        for i_sub in range(sub):
            at_sample = i_sub == 0                    # x is still the sample's state
            start = (f0, jac) if at_sample else None
            if k_step % ctrl_every == 0:
                t_step = k_step * h
                held = (inp.braking, inp.brake_target, inp.brake_rate)
                if scenario.braking == "none" or t_step < scenario.turn_in_s - 1e-12:
                    ctrl.update(t_step, x, inp, None, None)
                else:
                    aux_c = aux if at_sample else dyn.derivatives(m, x, inp, want_aux=True)[2]
                    ctrl.update(t_step, x, inp, aux_c["fx_wheel"], aux_c["fz"])
                if not (held[0] == inp.braking and np.array_equal(held[1], inp.brake_target)
                        and np.array_equal(held[2], inp.brake_rate)):
                    start = None                      # new brake inputs: evaluate afresh
            x = _ros2_step(m, x, inp, h, start)
            k_step += 1
            steps += 1
    if progress is not None:
        progress(times[-1] if times else 0.0, scenario.duration_s)
    time_s = np.asarray(times)
    clean_arr = {k: np.asarray(v) for k, v in clean.items()}
    truth_arr = {k: np.asarray(v) for k, v in truth.items()}
    noisy = apply_sensor_options(time_s, clean_arr, sensors, seed)
    stats = dict(wall_time_s=_time.perf_counter() - wall0, steps=steps, step_s=h, end=reason,
                 asd_dumps=ctrl.dumps, clean_sensors=clean_arr)
    return SimulatedRun(scenario=scenario, vehicle=vehicle, time_s=time_s, sensors=noisy, truth=truth_arr, stats=stats)


def _record_truth(truth: dict, m: dyn.PlantModel, x: np.ndarray, aux: dict, scenario: Scenario) -> None:
    """Truth keys: unit i (1-based) beta{i}_rad, r{i}_rad_s, psi{i}_rad, ay{i}_m_s2, phi{i}_rad and
    phi{i}_dot_rad_s (rolling units); coupling 1 articulation_rad, kingpin_load_N, hitch_force_x/y_N,
    coupling 2 the same with a 2 (articulation2_rad, ...); units 2 and 3 speeds trailer_, trailer2_."""
    def put(key, value):
        truth.setdefault(key, []).append(float(value))

    kin = aux["kin"]
    units = list(enumerate(m.units, start=1))
    for k, un in units:
        put(f"beta{k}_rad", math.atan2(kin.v[k - 1], kin.u[k - 1]))
    for k, un in units:
        put(f"r{k}_rad_s", kin.r[k - 1])
    for k, un in units:
        if un.roll:
            put(f"phi{k}_rad", x[un.i_phi])
    for k, un in units:
        if un.roll:
            put(f"phi{k}_dot_rad_s", x[un.i_phi + 1])
    for j in range(m.n_units - 1):
        put("articulation_rad" if j == 0 else f"articulation{j + 1}_rad", x[m.i_theta[j]])
    put("x_m", x[dyn.S_X])
    put("y_m", x[dyn.S_Y])
    psi = x[dyn.S_PSI1]
    for i in range(m.n_units):
        put(f"psi{i + 1}_rad", psi)
        if i < m.n_units - 1:
            psi = psi - x[m.i_theta[i]]
    put("speed_m_s", x[dyn.S_U1])
    put("lateral_speed_m_s", x[dyn.S_V1])
    for i in range(1, m.n_units):
        prefix = UNIT_CHANNEL_PREFIXES[i]
        put(f"{prefix}_speed_m_s", kin.u[i])
        put(f"{prefix}_lateral_speed_m_s", kin.v[i])
    for i in range(m.n_units):
        put(f"ay{i + 1}_m_s2", aux["ay_cog"][i])
    put("ax1_m_s2", aux["ax"][0])
    put("steer_rad", x[m.i_steer])
    put("mu", scenario.mu)
    put("mu0", aux["mu0"])
    put("muf", aux["muf"])
    put("lateral_error_m", aux["lateral_error"])
    for j in range(m.n_units - 1):
        suffix = "" if j == 0 else str(j + 1)
        put(f"kingpin{suffix}_load_N", aux["coupling_load"][j])
        put(f"hitch{suffix}_force_x_N", aux["hitch"][j][0])
        put(f"hitch{suffix}_force_y_N", aux["hitch"][j][1])
    slip = aux["slip"]
    by_axle: list[list[float]] = [[] for _ in m.axle_tags]
    for w, a in enumerate(m.wheel_axle.tolist()):
        by_axle[a].append(float(slip[w]))
    for tag, wheels in zip(m.axle_tags, by_axle):
        put(f"slip_{tag}", sum(wheels) / len(wheels))              # mean over the axle's wheels
    for i, tag in enumerate(m.wheel_tags):
        put(f"fz_{tag}_N", aux["fz"][i])
        put(f"brake_torque_{tag}_N_m", x[m.brake][i])
        put(f"slip_{tag}", slip[i])
