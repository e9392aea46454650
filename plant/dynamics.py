"""Equations of motion of the nonlinear tractor-semitrailer plant (see docs/plant.md).

Degrees of freedom (16): tractor planar position and yaw (X, Y, psi1), articulation theta =
psi1 - psi2 (exact, any angle), roll of the two sprung masses (phi1, phi2) and the spin of the ten
wheel positions. The trailer's planar motion follows from the tractor's through the exact hitch
kinematics, so the coupling never drifts. Each step solves an 8 x 8 linear system for the
accelerations (u1', v1', r1', phi1'', r2', phi2'') and the planar hitch force (Hx, Hy) from the
Newton-Euler equations of both units (Eqs. P1-P8 of docs/plant.md).

Conventions: ISO 8855 (x forward, y left, z up, roll positive right side down), SI units. Each
unit's reference point A_i is the point of its roll axis below the whole-mass CoG; (u_i, v_i) is
A_i's velocity in the unit's yaw frame. The sprung mass rolls about the roll axis; the unsprung
masses do not roll. Two-track tyres at every wheel position (the tractor rear duals are two
tyres on one hub), lateral load transfer from the roll moments and roll-centre forces,
longitudinal load transfer from the pitch balance of each unit (quasi-static, through first-order
lagged inputs), the plant's own Fancher tyre (``plant.tyre``).

The state vector layout is named once here (``S_*``, ``OMEGA``, ``BRAKE``, ``LAG``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from filters.layout import ALL_WHEEL_SPEED_CHANNELS
from filters.vehicle import GRAVITY_M_S2, Vehicle
from plant.parameters import PlantParameters
from plant.tyre import fancher_forces, load_factor

# ---- state layout -------------------------------------------------------------------------
S_X, S_Y, S_PSI1, S_U1, S_V1, S_R1, S_THETA, S_R2 = range(8)
S_PHI1, S_PHID1, S_PHI2, S_PHID2 = range(8, 12)
S_STEER, S_EINT, S_EFILT, S_VINT = range(12, 16)
N_BODY = 16
N_WHEELS = 10
OMEGA = slice(N_BODY, N_BODY + N_WHEELS)                    # wheel spin, rad/s
BRAKE = slice(N_BODY + N_WHEELS, N_BODY + 2 * N_WHEELS)     # brake torque, N m
LAG0 = N_BODY + 2 * N_WHEELS
# lagged load-transfer inputs: ax1, ax2 (m/s^2), Hx on tractor, Hx on trailer (N), Fy per axle (5, N)
L_AX1, L_AX2, L_HX1, L_HX2 = range(LAG0, LAG0 + 4)
L_FY = slice(LAG0 + 4, LAG0 + 9)
N_STATES = LAG0 + 9

# ---- wheel layout: the canonical order of filters.layout.ALL_WHEEL_SPEED_CHANNELS ----------
WHEEL_TAGS: tuple[str, ...] = tuple(c.removeprefix("wheel_speed_") for c in ALL_WHEEL_SPEED_CHANNELS)
WHEEL_AXLE = np.array([0, 0, 1, 1, 2, 2, 3, 3, 4, 4])
WHEEL_UNIT = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
WHEEL_SIDE = np.array([1.0, -1.0] * 5)                      # +1 left, -1 right
STEERED = np.array([True, True] + [False] * 8)
DRIVEN = np.array([False, False, True, True] + [False] * 6)


@dataclass(frozen=True)
class PlantModel:
    """Everything the equations need, precomputed from a Vehicle and PlantParameters."""

    vehicle: Vehicle
    params: PlantParameters
    wheel_x: np.ndarray          # (10,) longitudinal position from A_i, m (+ forward)
    wheel_y: np.ndarray          # (10,) lateral position, m (+ left)
    tyres: np.ndarray            # (10,) tyres per wheel position
    fz_static: np.ndarray        # (10,) static load per wheel position, N
    inertia: np.ndarray          # (10,) spin inertia per wheel position, kg m^2
    max_brake: np.ndarray        # (10,) full-pressure brake torque, N m
    axle_roll_k: np.ndarray      # (5,) roll stiffness per axle, N m/rad
    axle_roll_c: np.ndarray      # (5,) roll damping per axle, N m s/rad
    axle_track: np.ndarray       # (5,) m
    axle_roll_height: np.ndarray  # (5,) roll-axis height above ground, m
    kingpin_static: float        # static kingpin load, N
    cog_height_1: float          # whole-mass CoG height above ground, m
    cog_height_2: float
    sensor_height_1: float       # whole-mass CoG (accelerometer, INS) above the roll axis, m
    sensor_height_2: float
    radius: float                # rolling radius, m
    total_mass: float


def build_model(vehicle: Vehicle, params: PlantParameters) -> PlantModel:
    t, s, g = vehicle.tractor, vehicle.trailer, params.geometry
    l2f, l2m, l2r = s.axle_positions
    wheel_x = np.array([t.front_axle] * 2 + [-t.rear_axle] * 2 + [-l2f] * 2 + [-l2m] * 2 + [-l2r] * 2)
    track = np.array([g.track_1f_m, g.track_1r_m, g.track_2_m, g.track_2_m, g.track_2_m])
    wheel_y = WHEEL_SIDE * track[WHEEL_AXLE] / 2.0
    per_side = np.array(vehicle.tyres_per_axle, dtype=float) / 2.0
    tyres = per_side[WHEEL_AXLE]
    loads = np.array(vehicle.static_loads)
    fz_static = loads[WHEEL_AXLE] / 2.0
    w = params.wheels
    # a single tyre per wheel position, or dual pairs (more than two tyres: pairs side by side)
    inertia = np.where(tyres > 1.5, w.inertia_dual_kg_m2 * tyres / 2.0, w.inertia_single_kg_m2 * tyres)
    b = params.brakes
    max_brake = np.array([b.max_torque_1f_N_m] * 2 + [b.max_torque_1r_N_m] * 2 + [b.max_torque_2_N_m] * 6)
    share = g.front_roll_share_1
    axle_roll_k = np.array([share * t.roll_stiffness, (1 - share) * t.roll_stiffness] + [s.roll_stiffness / 3.0] * 3)
    axle_roll_c = np.array([share * t.roll_damping, (1 - share) * t.roll_damping] + [s.roll_damping / 3.0] * 3)
    roll_h = np.array([g.roll_axis_height_1_m] * 2 + [g.roll_axis_height_2_m] * 3)
    kingpin = s.mass * GRAVITY_M_S2 - float(loads[2:].sum())
    h_s1 = t.sprung_mass * t.roll_axis_to_cog / t.mass
    h_s2 = s.sprung_mass * s.roll_axis_to_cog / s.mass
    return PlantModel(
        vehicle=vehicle, params=params, wheel_x=wheel_x, wheel_y=wheel_y, tyres=tyres, fz_static=fz_static,
        inertia=inertia, max_brake=max_brake, axle_roll_k=axle_roll_k, axle_roll_c=axle_roll_c,
        axle_track=track, axle_roll_height=roll_h, kingpin_static=kingpin,
        cog_height_1=g.roll_axis_height_1_m + h_s1, cog_height_2=g.roll_axis_height_2_m + h_s2,
        sensor_height_1=h_s1, sensor_height_2=h_s2, radius=vehicle.tyre.rolling_radius,
        total_mass=t.mass + s.mass,
    )


@dataclass
class Inputs:
    """What is held constant through one integration step (set by the controllers)."""

    brake_target: np.ndarray     # (10,) N m
    brake_rate: np.ndarray       # (10,) 1/s: d(T)/dt = (target - T) * rate (0 = hold)
    braking: bool                # brakes active: the speed controller is off
    speed_ref: float             # m/s
    path: object                 # plant.paths path (nearest(x, y, heading_rad))
    mu0: float
    muf: float
    vf: float
    bank_rad: float = 0.0        # road cross-slope, positive = right side low


def trailer_velocity(m: PlantModel, x: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """(u2, v2) of the trailer reference point and the tractor hitch velocity (vh1x, vh1y), and cos/sin theta.

    Exact hitch kinematics: v_h2 = Rot(theta) v_h1 (velocities of the coupling point on each unit).
    """
    t, s = m.vehicle.tractor, m.vehicle.trailer
    u1, v1, r1, r2 = x[S_U1], x[S_V1], x[S_R1], x[S_R2]
    s1, c1 = math.sin(x[S_PHI1]), math.cos(x[S_PHI1])
    s2, c2 = math.sin(x[S_PHI2]), math.cos(x[S_PHI2])
    ct, st = math.cos(x[S_THETA]), math.sin(x[S_THETA])
    h1, h2 = t.roll_axis_to_hitch, s.roll_axis_to_hitch
    # v_h1 = (u1 + r1 h1cr sin phi1, v1 - r1 l1c - h1cr cos phi1 phi1')
    vhx = u1 + r1 * h1 * s1
    vhy = v1 - r1 * t.hitch - h1 * c1 * x[S_PHID1]
    # (u2, v2) = Rot(theta) v_h1 - (r2 h2cr sin phi2, r2 l2c - h2cr cos phi2 phi2')
    u2 = ct * vhx - st * vhy - r2 * h2 * s2
    v2 = st * vhx + ct * vhy - (r2 * s.hitch - h2 * c2 * x[S_PHID2])
    return u2, v2, vhx, vhy, ct, st


def wheel_kinematics(m: PlantModel, x: np.ndarray):
    """Longitudinal and lateral velocity of each wheel in its own (steered) frame, and steer cos/sin."""
    u2, v2, *_ = trailer_velocity(m, x)
    u = np.where(WHEEL_UNIT == 0, x[S_U1], u2)
    v = np.where(WHEEL_UNIT == 0, x[S_V1], v2)
    r = np.where(WHEEL_UNIT == 0, x[S_R1], x[S_R2])
    vwx = u - r * m.wheel_y
    vwy = v + r * m.wheel_x
    delta = np.where(STEERED, x[S_STEER], 0.0)
    cd, sd = np.cos(delta), np.sin(delta)
    vlx = cd * vwx + sd * vwy
    vly = -sd * vwx + cd * vwy
    return vlx, vly, cd, sd, (u2, v2)


def wheel_slip(m: PlantModel, vlx: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """lambda = (V - omega R) / max(V, omega R, v_min): 1 - omega R / V braking, bounded in [-1, 1]."""
    vmin = m.params.integration.min_speed_m_s
    wr = omega * m.radius
    return (vlx - wr) / np.maximum(np.maximum(vlx, wr), vmin)


def normal_loads(m: PlantModel, x: np.ndarray) -> tuple[np.ndarray, float]:
    """Normal load of each wheel position (N, >= 0) and the kingpin load (N)."""
    t, s = m.vehicle.tractor, m.vehicle.trailer
    zh = m.params.geometry.hitch_height_m
    # trailer pitch balance about its axle group: dFkp = (-m2 ax2 z2 + z_h Hx2) / (l2c + l2r)
    d_kp = (-s.mass * x[L_AX2] * m.cog_height_2 + zh * x[L_HX2]) / (s.hitch + s.middle_axle)
    # tractor pitch balance about its rear axle: dRf = (dFkp (l1r - l1c) - m1 ax1 z1 + z_h Hx1) / wheelbase
    d_front = (d_kp * (t.rear_axle - t.hitch) - t.mass * x[L_AX1] * m.cog_height_1 + zh * x[L_HX1]) / (
        t.front_axle + t.rear_axle)
    d_axle = np.array([d_front, d_kp - d_front, -d_kp / 3.0, -d_kp / 3.0, -d_kp / 3.0])
    phi = np.array([x[S_PHI1]] * 2 + [x[S_PHI2]] * 3)
    phid = np.array([x[S_PHID1]] * 2 + [x[S_PHID2]] * 3)
    # roll moment carried by each axle: M = K_a phi + C_a phi' + h_ra Fy_a; Fz_R - Fz_L = 2 M / t
    moment = m.axle_roll_k * phi + m.axle_roll_c * phid + m.axle_roll_height * x[L_FY]
    transfer = (moment / m.axle_track)[WHEEL_AXLE]
    fz = m.fz_static + d_axle[WHEEL_AXLE] / 2.0 - WHEEL_SIDE * transfer
    return np.maximum(fz, 0.0), m.kingpin_static + d_kp


def tyre_forces(m: PlantModel, vlx, vly, omega, fz, inp: Inputs):
    """Per wheel position: tyre Fx, Fy in the wheel frame (N, summed over its tyres)."""
    vmin = m.params.integration.min_speed_m_s
    tan_alpha = vly / np.maximum(vlx, vmin)
    lam = wheel_slip(m, vlx, omega)
    speed = np.sqrt(vlx * vlx + vly * vly)
    n = m.tyres
    fz_t = fz / n
    k = load_factor(fz, m.fz_static, m.params.friction.load_sensitivity)
    c1 = m.vehicle.tyre.lateral_stiffness * k
    c2 = m.vehicle.tyre.longitudinal_stiffness * k
    fx, fy = fancher_forces(tan_alpha, lam, fz_t, speed, c1, c2, inp.mu0, inp.muf, inp.vf)
    return fx * n, fy * n, lam


def wheel_accel(m: PlantModel, x, fx, omega, drive_torque):
    """omega' = (-R Fx + T_drive - T_brake w / sqrt(w^2 + w_eps^2)) / I_w  (rad/s^2)."""
    eps = m.params.integration.brake_lock_speed_rad_s
    brake = x[BRAKE] * omega / np.sqrt(omega * omega + eps * eps)
    return (-m.radius * fx + drive_torque - brake) / m.inertia


def drive_torque(m: PlantModel, x, inp: Inputs, slip: np.ndarray) -> tuple[np.ndarray, float]:
    """Torque on each wheel (N m) from the PI speed controller, and d(integral)/dt.

    The axle torque is limited by the engine (max torque, and max power / speed) and, per driven
    wheel, by a traction control that fades the torque out as the drive slip (-lambda) rises
    from tcs_slip to tcs_slip + tcs_band, as an ASR system does.
    """
    if inp.braking:
        return np.zeros(N_WHEELS), 0.0
    sp = m.params.speed
    kp = m.total_mass / sp.time_constant_s
    err = inp.speed_ref - x[S_U1]
    force = kp * err + x[S_VINT]
    torque = force * m.radius
    limit = min(sp.max_drive_torque_N_m, sp.max_power_W * m.radius / max(x[S_U1], 1.0))
    saturated = abs(torque) >= limit and torque * err > 0
    torque = min(max(torque, -limit), limit)
    wheel = np.where(DRIVEN, torque / 2.0, 0.0)
    if torque > 0:
        # traction control on each driven wheel: drive slip is -lambda
        fade = np.clip(1.0 - (-slip - sp.tcs_slip) / sp.tcs_band, 0.0, 1.0)
        wheel = wheel * np.where(DRIVEN, fade, 1.0)
        saturated = saturated or bool(np.any(fade[DRIVEN] < 1.0) and err > 0)
    dint = 0.0 if saturated else kp * err / sp.integral_time_s
    return wheel, dint


def driver(m: PlantModel, x, inp: Inputs) -> tuple[float, float, float, float]:
    """Preview-point PID driver: (steer command rad, e, d(eint)/dt, d(efilt)/dt)."""
    d = m.params.driver
    t = m.vehicle.tractor
    u = max(x[S_U1], m.params.integration.min_speed_m_s)
    lp = max(d.preview_time_s * u, d.min_preview_m)
    cp, sp = math.cos(x[S_PSI1]), math.sin(x[S_PSI1])
    px, py = x[S_X] + lp * cp, x[S_Y] + lp * sp
    qx, qy = inp.path.nearest(px, py, x[S_PSI1])
    # lateral error at the preview point, in the tractor's left direction
    e = -(qx - px) * sp + (qy - py) * cp
    gain = d.gain * 2.0 * (t.front_axle + t.rear_axle) / (lp * lp)
    edot = (e - x[S_EFILT]) / d.derivative_filter_s
    # PID on the preview error; the integral state is kept in steer units (rad) and clamped
    # (anti-windup), as a driver does not wind the wheel up indefinitely at the limit
    integral = x[S_EINT]
    cmd = gain * (e + d.derivative_time_s * edot) + integral
    cmd = min(max(cmd, -d.max_steer_rad), d.max_steer_rad)
    dint = gain * e / d.integral_time_s
    if abs(integral) >= d.max_integral_steer_rad and dint * integral > 0:
        dint = 0.0
    return cmd, e, dint, edot


def derivatives(m: PlantModel, x: np.ndarray, inp: Inputs, *, want_jacobian: bool = False, want_aux: bool = False):
    """dx/dt (N_STATES,), optionally the diagonal d(omega')/d(omega) (10,) and auxiliary outputs."""
    veh = m.vehicle
    t, s = veh.tractor, veh.trailer
    g = GRAVITY_M_S2
    u1, v1, r1, r2 = x[S_U1], x[S_V1], x[S_R1], x[S_R2]
    phi1, phid1, phi2, phid2 = x[S_PHI1], x[S_PHID1], x[S_PHI2], x[S_PHID2]
    s1, c1 = math.sin(phi1), math.cos(phi1)
    s2, c2 = math.sin(phi2), math.cos(phi2)
    theta = x[S_THETA]
    psi1 = x[S_PSI1]
    psi2 = psi1 - theta

    vlx, vly, cd, sd, (u2, v2) = wheel_kinematics(m, x)
    _, _, vhx, vhy, ct, st = trailer_velocity(m, x)
    omega = x[OMEGA]
    fz, f_kp = normal_loads(m, x)
    fxw, fyw, lam = tyre_forces(m, vlx, vly, omega, fz, inp)
    t_drive, dvint = drive_torque(m, x, inp, lam)
    domega = wheel_accel(m, x, fxw, omega, t_drive)

    # rolling resistance on the body (in the wheel frame, opposing the rolling direction)
    rr = m.params.wheels.rolling_resistance * fz * np.tanh(vlx / 0.5)
    fx_body = fxw - rr
    fxu = cd * fx_body - sd * fyw
    fyu = sd * fx_body + cd * fyw
    tr = WHEEL_UNIT == 0
    fx1, fy1 = float(fxu[tr].sum()), float(fyu[tr].sum())
    fx2, fy2 = float(fxu[~tr].sum()), float(fyu[~tr].sum())
    nz = m.wheel_x * fyu - m.wheel_y * fxu
    n1, n2 = float(nz[tr].sum()), float(nz[~tr].sum())
    fy_axle = fyu.reshape(5, 2).sum(axis=1)

    # gravity in each unit's yaw frame on a road banked by sigma about X (right side low)
    sb, cb = math.sin(inp.bank_rad), math.cos(inp.bank_rad)
    gx1, gy1 = -g * sb * math.sin(psi1), -g * sb * math.cos(psi1)
    gx2, gy2 = -g * sb * math.sin(psi2), -g * sb * math.cos(psi2)
    gz = -g * cb
    w = m.params.wheels
    f_aero = -0.5 * w.air_density_kg_m3 * w.drag_area_m2 * u1 * abs(u1)

    m1, m1s, h1s, h1c, l1c = t.mass, t.sprung_mass, t.roll_axis_to_cog, t.roll_axis_to_hitch, t.hitch
    m2, m2s, h2s, h2c, l2c = s.mass, s.sprung_mass, s.roll_axis_to_cog, s.roll_axis_to_hitch, s.hitch
    i1xx = t.roll_inertia + m1s * h1s * h1s
    i2xx = s.roll_inertia + m2s * h2s * h2s

    # trailer accelerations (u2', v2') = T q + t0, q = [u1', v1', r1', phi1'', r2', phi2'']
    # from d/dt of (u2, v2) = Rot(theta) v_h1 - (r2 h2cr s2, r2 l2c - h2cr c2 phi2')
    thd = r1 - r2
    c1vx, c1vy = r1 * h1c * c1 * phid1, h1c * s1 * phid1 * phid1
    ax_in, ay_in = c1vx - thd * vhy, c1vy + thd * vhx
    t0x = ct * ax_in - st * ay_in - r2 * h2c * c2 * phid2
    t0y = st * ax_in + ct * ay_in - h2c * s2 * phid2 * phid2
    # Rot(theta) L1 - L2 with L1 = [[1,0,h1 s1,0,0,0],[0,1,-l1c,-h1 c1,0,0]], L2 = [[0,0,0,0,h2 s2,0],[0,0,0,0,l2c,-h2 c2]]
    tx = (ct, -st, ct * h1c * s1 + st * l1c, st * h1c * c1, -h2c * s2, 0.0)
    ty = (st, ct, st * h1c * s1 - ct * l1c, -ct * h1c * c1, -l2c, h2c * c2)

    a = np.zeros((8, 8))
    b = np.zeros(8)
    # P1 tractor longitudinal: m1 (u1' - v1 r1) = sum Fx1 + Hx + m1 gx + F_aero
    a[0, 0] = m1
    a[0, 6] = -1.0
    b[0] = fx1 + m1 * v1 * r1 + m1 * gx1 + f_aero
    # P2 tractor lateral: m1 (v1' + u1 r1) - m1s h1sr (c1 phi1'' - s1 phi1'^2) = sum Fy1 + Hy + m1 gy
    a[1, 1] = m1
    a[1, 3] = -m1s * h1s * c1
    a[1, 7] = -1.0
    b[1] = fy1 + m1 * gy1 - m1 * u1 * r1 - m1s * h1s * s1 * phid1 * phid1
    # P3 tractor yaw about A1: I1zz r1' - I1xz phi1'' = N1 - l1c Hy + h1cr s1 Hx
    a[2, 2] = t.yaw_inertia
    a[2, 3] = -t.yaw_roll_product
    a[2, 6] = -h1c * s1
    a[2, 7] = l1c
    b[2] = n1
    # P4 tractor sprung roll about its roll axis:
    # (I1xx + m1s h^2) phi1'' - I1xz r1' - m1s h c1 (v1' + u1 r1)
    #   = -m1s h (s1 gz + c1 gy) - K1 phi1 - C1 phi1' + K12 (phi2 - phi1) + h1cr s1 Fkp - h1cr c1 Hy
    a[3, 1] = -m1s * h1s * c1
    a[3, 2] = -t.yaw_roll_product
    a[3, 3] = i1xx
    a[3, 7] = h1c * c1
    k12 = veh.hitch.roll_stiffness
    b[3] = (m1s * h1s * c1 * u1 * r1 - m1s * h1s * (s1 * gz + c1 * gy1) - t.roll_stiffness * phi1
            - t.roll_damping * phid1 + k12 * (phi2 - phi1) + h1c * s1 * f_kp)
    # P5 trailer longitudinal: m2 (u2' - v2 r2) = sum Fx2 - (Rot H)_x + m2 gx
    a[4, :6] = m2 * np.array(tx)
    a[4, 6] = ct
    a[4, 7] = -st
    b[4] = fx2 + m2 * gx2 - m2 * (t0x - v2 * r2)
    # P6 trailer lateral: m2 (v2' + u2 r2) - m2s h2sr (c2 phi2'' - s2 phi2'^2) = sum Fy2 - (Rot H)_y + m2 gy
    a[5, :6] = m2 * np.array(ty)
    a[5, 5] -= m2s * h2s * c2
    a[5, 6] = st
    a[5, 7] = ct
    b[5] = fy2 + m2 * gy2 - m2 * (t0y + u2 * r2) - m2s * h2s * s2 * phid2 * phid2
    # P7 trailer yaw about A2: I2zz r2' - I2xz phi2'' = N2 - l2c (Rot H)_y - h2cr s2 (Rot H)_x
    a[6, 4] = s.yaw_inertia
    a[6, 5] = -s.yaw_roll_product
    a[6, 6] = l2c * st + h2c * s2 * ct
    a[6, 7] = l2c * ct - h2c * s2 * st
    b[6] = n2
    # P8 trailer sprung roll: (I2xx + m2s h^2) phi2'' - I2xz r2' - m2s h c2 (v2' + u2 r2)
    #   = -m2s h (s2 gz + c2 gy) - K2 phi2 - C2 phi2' - K12 (phi2 - phi1) - h2cr s2 Fkp + h2cr c2 (Rot H)_y
    a[7, :6] = -m2s * h2s * c2 * np.array(ty)
    a[7, 4] += -s.yaw_roll_product
    a[7, 5] += i2xx
    a[7, 6] = -h2c * c2 * st
    a[7, 7] = -h2c * c2 * ct
    b[7] = (m2s * h2s * c2 * (t0y + u2 * r2) - m2s * h2s * (s2 * gz + c2 * gy2) - s.roll_stiffness * phi2
            - s.roll_damping * phid2 - k12 * (phi2 - phi1) - h2c * s2 * f_kp)
    z = np.linalg.solve(a, b)
    du1, dv1, dr1, ddphi1, dr2, ddphi2, hx, hy = z

    du2 = float(np.dot(tx, z[:6])) + t0x
    dv2 = float(np.dot(ty, z[:6])) + t0y
    ax1 = du1 - v1 * r1
    ax2 = du2 - v2 * r2
    hx2 = -(ct * hx - st * hy)

    steer_cmd, e, deint, defilt = driver(m, x, inp)
    dx = np.empty(N_STATES)
    cp, sp = math.cos(psi1), math.sin(psi1)
    dx[S_X] = u1 * cp - v1 * sp
    dx[S_Y] = u1 * sp + v1 * cp
    dx[S_PSI1] = r1
    dx[S_U1] = du1
    dx[S_V1] = dv1
    dx[S_R1] = dr1
    dx[S_THETA] = thd
    dx[S_R2] = dr2
    dx[S_PHI1] = phid1
    dx[S_PHID1] = ddphi1
    dx[S_PHI2] = phid2
    dx[S_PHID2] = ddphi2
    dx[S_STEER] = (steer_cmd - x[S_STEER]) / m.params.driver.steer_time_constant_s
    dx[S_EINT] = deint
    dx[S_EFILT] = defilt
    dx[S_VINT] = dvint
    dx[OMEGA] = domega
    dx[BRAKE] = (inp.brake_target - x[BRAKE]) * inp.brake_rate
    tau = m.params.integration.load_lag_s
    dx[L_AX1] = (ax1 - x[L_AX1]) / tau
    dx[L_AX2] = (ax2 - x[L_AX2]) / tau
    dx[L_HX1] = (hx - x[L_HX1]) / tau
    dx[L_HX2] = (hx2 - x[L_HX2]) / tau
    dx[L_FY] = (fy_axle - x[L_FY]) / tau

    jac = None
    if want_jacobian:
        step = 1e-3 * np.maximum(1.0, omega)
        fx_p, _, _ = tyre_forces(m, vlx, vly, omega + step, fz, inp)
        jac = np.minimum((wheel_accel(m, x, fx_p, omega + step, t_drive) - domega) / step, 0.0)
    aux = None
    if want_aux:
        aux = dict(u2=u2, v2=v2, ay1=dv1 + u1 * r1, ay2=dv2 + u2 * r2, ddphi1=ddphi1, ddphi2=ddphi2,
                   ax1=ax1, ax2=ax2, fz=fz, slip=lam, kingpin=f_kp, hitch_x=hx, hitch_y=hy,
                   fx_wheel=fxw, fy_wheel=fyw, lateral_error=e, gravity=(gx1, gy1, gx2, gy2, gz),
                   drive_torque=t_drive, mu0=inp.mu0, muf=inp.muf)
    return dx, jac, aux
