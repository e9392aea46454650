"""Equations of motion of the nonlinear plant of any layout (see docs/plant.md).

One to three units (car, rigid truck or bus, solo tractor; tractor-semitrailer; B-double), any
number of axles per unit. Degrees of freedom: unit 1's planar position and yaw (X, Y, psi1),
the exact articulation angle theta_j = psi_j - psi_{j+1} of each coupling (any angle), the roll
of each unit with a roll group (a planar unit has none) and the spin of every wheel position
(two per axle; dual tyres share a hub). The later units' planar motion follows from unit 1's
through the exact coupling kinematics, so a coupling never drifts. Each evaluation solves one
linear system for the accelerations q = (u1', v1', r1', [phi1''], r2', [phi2''], ...) and the
planar coupling forces (Hx, Hy) of every coupling from the Newton-Euler equations of every unit
(longitudinal, lateral, yaw, and roll of its sprung mass: Eqs. P1-P4 of docs/plant.md per unit).

Conventions: ISO 8855 (x forward, y left, z up, roll positive right side down), SI units. Each
unit's reference point A_i is the point of its roll axis below the whole-mass CoG (the CoG of a
planar unit); (u_i, v_i) is A_i's velocity in the unit's yaw frame. The sprung mass rolls about
the roll axis; the unsprung masses do not roll. Two-track tyres at every wheel position, lateral
load transfer from the roll moments and roll-centre forces, longitudinal load transfer from the
pitch balance of each unit (quasi-static, through first-order lagged inputs), the plant's own
Fancher tyre (``plant.tyre``). Plant-only values (tracks, heights, inertias, brakes) come from
``plant.parameters`` by vehicle class and axle role.

The state vector layout is fixed for unit 1 (``S_*``) and otherwise held by the model
(``PlantModel.i_*``, ``omega``, ``brake``, ``lag_*``).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgesv

from filters.errors import ConfigError
from filters.vehicle import GRAVITY_M_S2, Tyre, Vehicle, load_groups
from plant.parameters import LIGHT_VEHICLE_MAX_MASS_KG, ClassParameters, PlantParameters
from plant.tyre import fancher_force, load_factor

# ---- fixed part of the state layout (unit 1's planar motion; the rest is per model) -------
S_X, S_Y, S_PSI1, S_U1, S_V1, S_R1 = range(6)


def vehicle_class(vehicle: Vehicle, params: PlantParameters) -> ClassParameters:
    """The class of plant-only values for ``vehicle``: light up to 3.5 t in total, heavy above."""
    return params.light if vehicle.total_mass <= LIGHT_VEHICLE_MAX_MASS_KG else params.heavy


def plant_tyre(vehicle: Vehicle, params: PlantParameters) -> Tyre:
    """The Fancher tyre the plant uses: the vehicle's [tyre], or one derived from the axle stiffnesses.

    Without [tyre]: C1 = mean over axles of C_alpha(0) / tyres, C2 = ratio * C1 (WheelParameters),
    R from the vehicle class.
    """
    if vehicle.tyre is not None:
        return vehicle.tyre
    c1 = float(np.mean([a.cornering_stiffness / a.tyres for a in vehicle.axles]))
    return Tyre(lateral_stiffness=c1, longitudinal_stiffness=params.wheels.longitudinal_to_lateral_stiffness * c1,
                rolling_radius=vehicle_class(vehicle, params).rolling_radius_m)


@dataclass(frozen=True)
class UnitModel:
    """One unit as the equations see it (reference point A: the roll-axis point below the whole-mass
    CoG, or the CoG of a planar unit). Lengths m from A (x forward), heights m."""

    mass: float
    yaw_inertia: float
    roll: bool
    sprung_mass: float           # 0 for a planar unit
    roll_axis_to_cog: float      # h_sr (0 planar)
    roll_inertia_axis: float     # I_sxx + m_s h_sr^2, about the roll axis
    yaw_roll_product: float
    roll_stiffness: float
    roll_damping: float
    front_x: float               # x of the coupling ahead (nan: none)
    front_h: float               # its height above the roll axis
    rear_x: float                # x of the coupling behind (nan: none)
    rear_h: float
    cog_height: float            # whole-mass CoG above ground
    sensor_height: float         # whole-mass CoG (accelerometer, INS) above the roll axis (0 planar)
    i_r: int                     # state index of r
    i_phi: int                   # state index of phi (-1 planar); phi_dot at i_phi + 1
    q_r: int                     # index of r' in the acceleration vector q
    q_phi: int                   # index of phi'' in q (-1 planar)
    support_x: tuple[float, ...]  # x of its vertical supports: load groups (+ the front coupling if it bears load)
    support_matrix: np.ndarray   # (k, 2): support load changes = M @ (vertical force, pitch moment)
    front_bears_load: bool


@dataclass(frozen=True)
class PlantModel:
    """Everything the equations need, precomputed from a Vehicle and PlantParameters.

    W wheel positions (two per axle, left then right, axles front to back: the order of
    ``wheel_tags``), A axles, n units, n - 1 couplings. The state vector (``n_states``): X, Y,
    psi1, u1, v1, r1; per coupling j its articulation theta_j = psi_j - psi_{j+1} and r_{j+1};
    per rolling unit phi, phi_dot; steer, driver integral, driver derivative filter, speed
    integral (``i_steer`` ...); wheel spins ``omega``; brake torques ``brake``; lagged
    load-transfer inputs (ax per unit, the coupling's Hx on its front and rear unit, Fy per axle).
    """

    vehicle: Vehicle
    params: PlantParameters
    cls: ClassParameters
    tyre: Tyre
    units: tuple[UnitModel, ...]
    coupling_roll_stiffness: tuple[float, ...]   # (n-1,) N m/rad (0: none)
    coupling_height: tuple[float, ...]           # (n-1,) above ground, m
    coupling_static_load: tuple[float, ...]      # (n-1,) vertical, N (down on the front unit)
    i_theta: tuple[int, ...]
    i_steer: int
    i_eint: int
    i_efilt: int
    i_vint: int
    omega: slice
    brake: slice
    lag_ax: slice                # (n,)
    lag_hx: slice                # (2 (n-1),): Hx on the front unit, Hx on the rear unit, per coupling
    lag_fy: slice                # (A,)
    n_states: int
    nq: int
    axle_tags: tuple[str, ...]
    wheel_tags: tuple[str, ...]  # "1fl", "1fr", ...
    wheel_unit: np.ndarray       # (W,) int
    wheel_axle: np.ndarray       # (W,) int
    wheel_side: np.ndarray       # (W,) +1 left, -1 right
    wheel_x: np.ndarray          # (W,) from A of its unit, m
    wheel_y: np.ndarray          # (W,) m, + left
    steer_ratio: np.ndarray      # (W,) road-wheel angle / steer
    driven: np.ndarray           # (W,) bool
    tyres: np.ndarray            # (W,) tyres per wheel position
    fz_static: np.ndarray        # (W,) N
    inertia: np.ndarray          # (W,) kg m^2
    max_brake: np.ndarray        # (W,) N m
    axle_unit: np.ndarray        # (A,) int
    axle_roll_k: np.ndarray      # (A,) N m/rad
    axle_roll_c: np.ndarray      # (A,) N m s/rad
    axle_track: np.ndarray       # (A,) m
    axle_roll_height: np.ndarray  # (A,) roll-axis (planar: CoG) height above ground, m
    axle_support: tuple[tuple[int, int], ...]   # (A,): (unit, support index, ) of each axle's load group
    axle_group_size: np.ndarray  # (A,) axles in its load group
    steer_wheelbase: float       # m of wheelbase per unit steer ratio (driver gain)
    reference_wheel: int         # the wheel whose tyre defines the road's mu (road_friction)
    radius: float                # rolling radius, m
    total_mass: float
    tables: "EquationTables | None" = None   # constant parts of the equations (set by build_model)

    @property
    def n_units(self) -> int:
        return len(self.units)

    @property
    def n_wheels(self) -> int:
        return len(self.wheel_tags)

    # unit-1 and paper-layout conveniences
    @property
    def sensor_height_1(self) -> float:
        return self.units[0].sensor_height


def _support_matrix(xs: list[float]) -> np.ndarray:
    """(k, 2) M with dF = M @ (F, Mo): sum dF = F, sum dF x = Mo; least-norm beyond two supports."""
    if len(xs) == 1:
        return np.array([[1.0, 0.0]])
    if len(xs) == 2:
        xa, xb = xs
        return np.array([[-xb, 1.0], [xa, -1.0]]) / (xa - xb)
    return np.linalg.pinv(np.array([np.ones(len(xs)), xs]))


def build_model(vehicle: Vehicle, params: PlantParameters) -> PlantModel:
    """The plant of ``vehicle`` (any layout: 1-3 units, any axles, planar or rolling units)."""
    cls = vehicle_class(vehicle, params)
    tyre = plant_tyre(vehicle, params)
    g = GRAVITY_M_S2
    n = len(vehicle.units)
    if not any(a.steer_ratio != 0.0 for a in vehicle.units[0].axles):
        raise ConfigError("the plant's driver steers unit 1, which has no steered axle",
                          path=None if vehicle.source == "<built in>" else vehicle.source,
                          hint="give steer_ratio on a front axle of unit 1")
    idx = 6
    i_theta, i_r = [], [S_R1]
    for _ in range(n - 1):
        i_theta.append(idx)
        i_r.append(idx + 1)
        idx += 2
    i_phi = []
    for u in vehicle.units:
        if u.roll is not None:
            i_phi.append(idx)
            idx += 2
        else:
            i_phi.append(-1)
    i_steer, i_eint, i_efilt, i_vint = idx, idx + 1, idx + 2, idx + 3
    idx += 4
    tags = vehicle.axle_tags
    n_axles = len(tags)
    n_wheels = 2 * n_axles
    omega = slice(idx, idx + n_wheels)
    brake = slice(idx + n_wheels, idx + 2 * n_wheels)
    idx += 2 * n_wheels
    lag_ax = slice(idx, idx + n)
    lag_hx = slice(idx + n, idx + n + 2 * (n - 1))
    lag_fy = slice(idx + n + 2 * (n - 1), idx + n + 2 * (n - 1) + n_axles)
    n_states = lag_fy.stop
    # acceleration vector q: u1', v1', r1', [phi1''], then per later unit r', [phi'']
    q_r, q_phi, nq = [], [], 0
    for i, u in enumerate(vehicle.units):
        if i == 0:
            nq = 2
        q_r.append(nq)
        nq += 1
        if u.roll is not None:
            q_phi.append(nq)
            nq += 1
        else:
            q_phi.append(-1)

    loads = np.array(vehicle.static_loads, dtype=float)
    axle_unit = np.array(vehicle.axle_unit)
    # static vertical coupling loads, last unit first (down on the front unit)
    coupling_static = [0.0] * (n - 1)
    from_behind = 0.0
    for i in range(n - 1, -1, -1):
        carried = float(loads[axle_unit == i].sum())
        if i > 0:
            coupling_static[i - 1] = vehicle.units[i].mass * g + from_behind - carried
            from_behind = coupling_static[i - 1]

    units: list[UnitModel] = []
    axle_support: list[tuple[int, int]] = []
    group_size: list[int] = []
    axle_k, axle_c, roll_h = [], [], []
    nan = float("nan")
    for i, u in enumerate(vehicle.units):
        towed = u.front_coupling is not None
        r = u.roll
        if r is not None:
            hs = r.sprung_mass * r.roll_axis_to_cog / u.mass
            axis_h = cls.towed_roll_axis_height_m if towed else cls.motor_roll_axis_height_m
            cog_h = axis_h + hs
        else:
            hs, axis_h = 0.0, cls.planar_cog_height_m
            cog_h = axis_h
        groups = load_groups(u)
        support_x = [float(sum(u.axles[k].x for k in grp) / len(grp)) for grp in groups]
        bears = towed and len(groups) == 1
        if bears:
            support_x.append(float(u.front_coupling))
        for s_i, grp in enumerate(groups):
            for _ in grp:
                axle_support.append((i, s_i))
                group_size.append(len(grp))
        steered = [a.steer_ratio != 0.0 for a in u.axles]
        n_st = sum(steered)
        share = cls.front_roll_share if (not towed and 0 < n_st < len(u.axles)) else None
        for a, st in zip(u.axles, steered):
            if r is None:
                k_a, c_a = 0.0, 0.0
            elif share is None:
                k_a, c_a = r.roll_stiffness / len(u.axles), r.roll_damping / len(u.axles)
            else:
                frac = share / n_st if st else (1 - share) / (len(u.axles) - n_st)
                k_a, c_a = frac * r.roll_stiffness, frac * r.roll_damping
            axle_k.append(k_a)
            axle_c.append(c_a)
            roll_h.append(axis_h)
        units.append(UnitModel(
            mass=u.mass, yaw_inertia=u.yaw_inertia, roll=r is not None,
            sprung_mass=r.sprung_mass if r else 0.0, roll_axis_to_cog=r.roll_axis_to_cog if r else 0.0,
            roll_inertia_axis=(r.roll_inertia + r.sprung_mass * r.roll_axis_to_cog * r.roll_axis_to_cog) if r else 0.0,
            yaw_roll_product=r.yaw_roll_product if r else 0.0,
            roll_stiffness=r.roll_stiffness if r else 0.0, roll_damping=r.roll_damping if r else 0.0,
            front_x=float(u.front_coupling) if towed else nan,
            front_h=float((r.roll_axis_to_front_coupling or 0.0) if r else 0.0),
            rear_x=float(u.rear_coupling) if u.rear_coupling is not None else nan,
            rear_h=float((r.roll_axis_to_rear_coupling or 0.0) if r else 0.0),
            cog_height=cog_h, sensor_height=hs, i_r=i_r[i], i_phi=i_phi[i], q_r=q_r[i], q_phi=q_phi[i],
            support_x=tuple(support_x), support_matrix=_support_matrix(support_x), front_bears_load=bears))

    axles = vehicle.axles
    wheel_axle = np.repeat(np.arange(n_axles), 2)
    wheel_side = np.tile([1.0, -1.0], n_axles)
    wheel_unit = axle_unit[wheel_axle]
    steered = np.array([a.steer_ratio != 0.0 for a in axles])
    tyres_axle = np.array([a.tyres for a in axles], dtype=float)
    dual = tyres_axle > 2
    track = np.where(steered, cls.steered_track_m, np.where(dual, cls.dual_track_m, cls.single_track_m))
    per_side = tyres_axle / 2.0
    tyres = per_side[wheel_axle]
    inertia = np.where(tyres > 1.5, cls.inertia_dual_kg_m2 * tyres / 2.0, cls.inertia_single_kg_m2 * tyres)
    max_brake_axle = np.where(steered, cls.max_brake_steered_N_m,
                              np.where(dual, cls.max_brake_dual_N_m, cls.max_brake_single_N_m))
    # driven: the first load group of unit 1 without a steered axle (rear-wheel drive; a 6x4's tandem)
    driven_axle = np.zeros(n_axles, dtype=bool)
    for grp in load_groups(vehicle.units[0]):
        if not any(vehicle.units[0].axles[k].steer_ratio != 0.0 for k in grp):
            driven_axle[grp] = True
            break
    else:
        driven_axle[[k for k, a in enumerate(vehicle.units[0].axles) if a.steer_ratio != 0.0]] = True
    u1 = vehicle.units[0]
    st_x = [a.x for a in u1.axles if a.steer_ratio != 0.0]
    st_e = [a.steer_ratio for a in u1.axles if a.steer_ratio != 0.0]
    rest_x = [a.x for a in u1.axles if a.steer_ratio == 0.0]
    if rest_x and len(st_x) == 1 and len(rest_x) == 1:
        wheelbase = st_x[0] - rest_x[0]
    elif rest_x:
        wheelbase = float(np.mean(st_x) - np.mean(rest_x))
    else:
        wheelbase = float(max(st_x) - min(st_x)) or 1.0
    mean_e = float(np.mean(st_e))
    steer_wheelbase = wheelbase if mean_e == 1.0 else wheelbase / mean_e
    last = vehicle.units[-1]
    first_axle_last = n_axles - len(last.axles)
    reference_wheel = 2 * (first_axle_last + len(last.axles) // 2)
    model = PlantModel(
        vehicle=vehicle, params=params, cls=cls, tyre=tyre, units=tuple(units),
        coupling_roll_stiffness=tuple(
            float(c.roll_stiffness) if (c.roll_stiffness is not None and units[j].roll and units[j + 1].roll) else 0.0
            for j, c in enumerate(vehicle.couplings)),
        coupling_height=tuple(cls.coupling_height_m for _ in range(n - 1)),
        coupling_static_load=tuple(coupling_static), i_theta=tuple(i_theta),
        i_steer=i_steer, i_eint=i_eint, i_efilt=i_efilt, i_vint=i_vint, omega=omega, brake=brake,
        lag_ax=lag_ax, lag_hx=lag_hx, lag_fy=lag_fy, n_states=n_states, nq=nq,
        axle_tags=tags, wheel_tags=tuple(f"{t}{side}" for t in tags for side in "lr"),
        wheel_unit=wheel_unit, wheel_axle=wheel_axle, wheel_side=wheel_side,
        wheel_x=np.array([a.x for a in axles])[wheel_axle], wheel_y=wheel_side * track[wheel_axle] / 2.0,
        steer_ratio=np.array([a.steer_ratio for a in axles], dtype=float)[wheel_axle], driven=driven_axle[wheel_axle],
        tyres=tyres, fz_static=loads[wheel_axle] / 2.0, inertia=inertia, max_brake=max_brake_axle[wheel_axle],
        axle_unit=axle_unit, axle_roll_k=np.array(axle_k), axle_roll_c=np.array(axle_c), axle_track=track,
        axle_roll_height=np.array(roll_h), axle_support=tuple(axle_support), axle_group_size=np.array(group_size, float),
        steer_wheelbase=float(steer_wheelbase), reference_wheel=reference_wheel,
        radius=tyre.rolling_radius, total_mass=vehicle.total_mass,
    )
    return replace(model, tables=equation_tables(model))


# ---- constant parts of the equations, tabulated once per model ---------------------------

# the first two entries of the acceleration vector q: unit 1's u1', v1'
Q_U1, Q_V1 = 0, 1


class WheelConstants(NamedTuple):
    """One wheel position as its equations see it (Python floats, for the per-wheel loops)."""

    unit: int
    axle: int
    x: float                     # from A of its unit, m
    y: float                     # m, + left
    steer_ratio: float           # road-wheel angle / steer
    tyres: float                 # tyres at this position
    fz_static: float             # N
    inertia: float               # spin inertia, kg m^2


@dataclass(frozen=True)
class EquationTables:
    """What the equations of motion need that does not change with the state (``build_model``).

    Shapes: W wheel positions, A axles, n units, S = n_states, nq accelerations, ``size`` = nq
    + 2 (n - 1) unknowns of the linear system (q, then (Hx, Hy) of each coupling).
    """

    # rows: Fz of each wheel, then the vertical load of each coupling; loads(x) = static_loads + loads @ x
    loads: np.ndarray            # (W + n-1, S): change of each load per unit of each state, N per state unit
    static_loads: np.ndarray     # (W + n-1,) N: the loads at rest (Fz is then clipped at 0: a lifted wheel)
    wheels: tuple[WheelConstants, ...]   # (W,)
    driven_index: tuple[int, ...]        # the driven wheels
    system: np.ndarray           # (size, size): the constant entries of the Newton-Euler system (others 0)
    rows: tuple[tuple[int, int, int, int], ...]  # (n,): rows of each unit's longitudinal, lateral, yaw, roll (-1: planar) equation
    size: int
    # scalars of the per-wheel equations (copies of the parameters, read once per wheel)
    radius: float                # rolling radius, m
    min_speed: float             # slip and slip-angle denominators never below this, m/s
    lateral_stiffness: float     # C1 of a tyre at static load, N/rad
    longitudinal_stiffness: float  # C2, N per unit slip
    load_sensitivity: float      # of the stiffnesses (plant.tyre.load_factor)
    brake_lock_speed: float      # Coulomb brake torque smoothed over this wheel speed, rad/s


def _pitch_transfer(m: PlantModel, ax: np.ndarray, hx: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Longitudinal load transfer: change of each axle's load (A,) and of each coupling's vertical load (n-1,), N.

    ax (n,): longitudinal acceleration of each unit, m/s^2; hx (2 (n-1),): per coupling its Hx on
    the front unit and on the rear unit, N. Quasi-static pitch balance of each unit, last unit
    first: its supports (load groups, and the front coupling of a unit on one group) carry the
    unit's share of the coupling load from behind and the pitch moment of the inertial force
    (-m ax at the CoG height) and the coupling forces (Hx at the coupling height). Linear in
    (ax, hx): ``equation_tables`` tabulates it once.
    """
    n = m.n_units
    d_group: list[np.ndarray] = [None] * n  # type: ignore[list-item]
    d_coupling = [0.0] * (n - 1)
    from_behind = 0.0      # dynamic vertical load of the unit behind, down on this unit's rear coupling
    for i in range(n - 1, -1, -1):
        un = m.units[i]
        moment = -un.mass * ax[i] * un.cog_height
        if i < n - 1:
            moment += m.coupling_height[i] * hx[2 * i]          # Hx on this unit at its rear coupling
        if i > 0:
            moment += m.coupling_height[i - 1] * hx[2 * i - 1]  # Hx on this unit at its front coupling
        force = from_behind
        if i < n - 1:
            moment += from_behind * un.rear_x
        d = un.support_matrix @ np.array([force, moment])
        if un.front_bears_load:
            d_coupling[i - 1] = float(d[-1])
            from_behind = float(d[-1])
            d = d[:-1]
        else:
            from_behind = 0.0
            if i > 0:
                d_coupling[i - 1] = 0.0
        d_group[i] = d
    d_axle = np.array([d_group[u][s] for u, s in m.axle_support]) / m.axle_group_size
    return d_axle, d_coupling


def equation_tables(m: PlantModel) -> EquationTables:
    """Tabulate the constant parts of the equations of ``m`` (its ``tables`` may be None)."""
    n, n_w, n_s = m.n_units, m.n_wheels, m.n_states
    wa, wu = m.wheel_axle, m.wheel_unit
    # normal loads, affine in the state: Fz = Fz_static + dFz_pitch / 2 per wheel of its axle
    # - side * (K_a phi + C_a phi' + h_ra Fy_a) / t_a (lateral transfer: Fz_R - Fz_L = 2 M_a / t_a)
    wheel_load = np.zeros((n_w, n_s))
    coupling_load = np.zeros((n - 1, n_s))
    lag_in = list(range(m.lag_ax.start, m.lag_hx.stop))       # lag_ax then lag_hx, contiguous
    for k, col in enumerate(lag_in):
        unit_in = np.zeros(len(lag_in))
        unit_in[k] = 1.0
        d_axle, d_coupling = _pitch_transfer(m, unit_in[:n], unit_in[n:])
        wheel_load[:, col] = d_axle[wa] / 2.0
        coupling_load[:, col] = d_coupling
    for w in range(n_w):
        a, un = wa[w], m.units[wu[w]]
        lever = -m.wheel_side[w] / m.axle_track[a]
        if un.roll:
            wheel_load[w, un.i_phi] += lever * m.axle_roll_k[a]
            wheel_load[w, un.i_phi + 1] += lever * m.axle_roll_c[a]
        wheel_load[w, m.lag_fy.start + a] += lever * m.axle_roll_height[a]
    wheels = tuple(WheelConstants(
        unit=int(wu[w]), axle=int(wa[w]), x=float(m.wheel_x[w]), y=float(m.wheel_y[w]),
        steer_ratio=float(m.steer_ratio[w]), tyres=float(m.tyres[w]), fz_static=float(m.fz_static[w]),
        inertia=float(m.inertia[w])) for w in range(n_w))
    # rows of the Newton-Euler system: per unit longitudinal, lateral, yaw (and roll)
    rows, row = [], 0
    for un in m.units:
        rows.append((row, row + 1, row + 2, row + 3 if un.roll else -1))
        row += 4 if un.roll else 3
    size = m.nq + 2 * (n - 1)
    system = np.zeros((size, size))
    for un, (lo, la, ya, ro) in zip(m.units, rows):
        system[ya, un.q_r] = un.yaw_inertia                     # Izz r'
        if un.roll:
            system[ya, un.q_phi] = -un.yaw_roll_product         # - Ixz phi''
    for j in range(n - 1):
        fa = m.units[j]
        lo_a, la_a, ya_a, _ = rows[j]
        hxc, hyc = m.nq + 2 * j, m.nq + 2 * j + 1
        system[lo_a, hxc] = -1.0                                # H acts on the front unit as (Hx, Hy) ...
        system[la_a, hyc] = -1.0
        system[ya_a, hyc] = -fa.rear_x                          # ... at its rear coupling
    return EquationTables(
        loads=np.vstack((wheel_load, coupling_load)),
        static_loads=np.concatenate((m.fz_static, np.array(m.coupling_static_load, dtype=float))), wheels=wheels,
        driven_index=tuple(int(w) for w in np.flatnonzero(m.driven)), system=system, rows=tuple(rows), size=size,
        radius=m.radius, min_speed=m.params.integration.min_speed_m_s, lateral_stiffness=m.tyre.lateral_stiffness,
        longitudinal_stiffness=m.tyre.longitudinal_stiffness, load_sensitivity=m.params.friction.load_sensitivity,
        brake_lock_speed=m.params.integration.brake_lock_speed_rad_s)


@dataclass
class Inputs:
    """What is held constant through one integration step (set by the controllers)."""

    brake_target: np.ndarray     # (W,) N m
    brake_rate: np.ndarray       # (W,) 1/s: d(T)/dt = (target - T) * rate (0 = hold)
    braking: bool                # brakes active: the speed controller is off
    speed_ref: float             # m/s
    path: object                 # plant.paths path (nearest(x, y, heading_rad))
    mu0: float
    muf: float
    vf: float
    bank_rad: float = 0.0        # road cross-slope, positive = right side low


class Kinematics:
    """Velocities of every unit's reference point (its own yaw frame) from the state, exactly.

    Coupling j joins unit j's rear coupling point to unit j+1's front one; each point's velocity
    on its rolling body is (u + r h sin phi, v + r x_c - h cos phi phi'), and
    (u_{j+1}, v_{j+1}) = Rot(theta_j) v_c,j - (r h' sin phi', r x_f - h' cos phi' phi').
    With ``accel`` it also holds (u_i', v_i') = T_i q + t0_i, linear in q (docs/plant.md):
    ``T[i]`` = (row of u_i', row of v_i'), two lists of nq floats; ``t0[i]`` = (t0x, t0y).
    Every value is a Python float (x: the state as an array or a list).
    """

    __slots__ = ("u", "v", "r", "s", "c", "pd", "cos_t", "sin_t", "T", "t0")

    def __init__(self, m: PlantModel, x, accel: bool = False):
        x = x.tolist() if isinstance(x, np.ndarray) else x
        n = m.n_units
        self.r = [x[un.i_r] for un in m.units]
        self.s, self.c, self.pd = [], [], []
        for un in m.units:
            if un.roll:
                phi = x[un.i_phi]
                self.s.append(math.sin(phi))
                self.c.append(math.cos(phi))
                self.pd.append(x[un.i_phi + 1])
            else:
                self.s.append(0.0)
                self.c.append(1.0)
                self.pd.append(0.0)
        self.u, self.v = [x[S_U1]], [x[S_V1]]
        self.cos_t, self.sin_t = [], []
        if accel:
            t_u, t_v = [0.0] * m.nq, [0.0] * m.nq
            t_u[Q_U1] = 1.0
            t_v[Q_V1] = 1.0
            self.T, self.t0 = [(t_u, t_v)], [(0.0, 0.0)]
        for j in range(n - 1):
            a, b = m.units[j], m.units[j + 1]
            ra, sa, ca, pa = self.r[j], self.s[j], self.c[j], self.pd[j]
            rb, sb, cb, pb = self.r[j + 1], self.s[j + 1], self.c[j + 1], self.pd[j + 1]
            h, xr = a.rear_h, a.rear_x
            cx = self.u[j] + ra * h * sa
            cy = self.v[j] + ra * xr - h * ca * pa
            th = x[m.i_theta[j]]
            ct, st = math.cos(th), math.sin(th)
            self.cos_t.append(ct)
            self.sin_t.append(st)
            hb, xf = b.front_h, b.front_x
            self.u.append(ct * cx - st * cy - rb * hb * sb)
            self.v.append(st * cx + ct * cy - (rb * xf - hb * cb * pb))
            if accel:
                # acceleration of the coupling point on unit j: (T_j q + t0_j) + its lever terms
                tc_u, tc_v = list(self.T[j][0]), list(self.T[j][1])
                tc_u[a.q_r] += h * sa
                tc_v[a.q_r] += xr
                if a.roll:
                    tc_v[a.q_phi] -= h * ca
                t0x = self.t0[j][0] + ra * h * ca * pa
                t0y = self.t0[j][1] + h * sa * pa * pa
                thd = ra - rb
                ax_in, ay_in = t0x - thd * cy, t0y + thd * cx
                # ... rotated into unit j+1's frame, less unit j+1's lever terms
                tb_u = [ct * pu - st * pv for pu, pv in zip(tc_u, tc_v)]
                tb_v = [st * pu + ct * pv for pu, pv in zip(tc_u, tc_v)]
                tb_u[b.q_r] -= hb * sb
                tb_v[b.q_r] -= xf
                if b.roll:
                    tb_v[b.q_phi] += hb * cb
                self.T.append((tb_u, tb_v))
                self.t0.append((ct * ax_in - st * ay_in - rb * hb * cb * pb,
                                st * ax_in + ct * ay_in - hb * sb * pb * pb))


def wheel_velocity(kin: Kinematics, wc: WheelConstants, steer: float) -> tuple[float, float, float, float]:
    """Longitudinal and lateral velocity of one wheel in its own (steered) frame (m/s), and the cos, sin of its steer.

    Hub velocity in the unit's yaw frame (u - r y_w, v + r x_w), rotated by delta = steer_ratio * steer.
    """
    r = kin.r[wc.unit]
    vwx = kin.u[wc.unit] - r * wc.y
    vwy = kin.v[wc.unit] + r * wc.x
    delta = wc.steer_ratio * steer
    cd, sd = math.cos(delta), math.sin(delta)
    return cd * vwx + sd * vwy, -sd * vwx + cd * vwy, cd, sd


def wheel_kinematics(m: PlantModel, x: np.ndarray, kin: Kinematics | None = None):
    """Longitudinal and lateral velocity of each wheel in its own (steered) frame (W,), steer cos/sin (W,), kinematics."""
    kin = Kinematics(m, x) if kin is None else kin
    vlx, vly, cd, sd = np.array([wheel_velocity(kin, wc, float(x[m.i_steer])) for wc in m.tables.wheels]).T
    return vlx, vly, cd, sd, kin


def wheel_slip(m: PlantModel, vlx: float, omega: float) -> float:
    """lambda = (V - omega R) / max(V, omega R, v_min): 1 - omega R / V braking, bounded in [-1, 1] (one wheel)."""
    tab = m.tables
    wr = omega * tab.radius
    den = wr if wr > vlx else vlx               # max(V, omega R, v_min)
    return (vlx - wr) / (tab.min_speed if tab.min_speed > den else den)


def normal_loads(m: PlantModel, x: np.ndarray) -> tuple[np.ndarray, tuple[float, ...]]:
    """Normal load of each wheel position (W,) (N, >= 0) and the vertical load of each coupling (N).

    Longitudinal transfer from the lagged inputs (ax per unit, Hx per coupling): the pitch balance
    of each unit (``_pitch_transfer``). Lateral transfer per axle:
    Fz_R - Fz_L = 2 (K_a phi + C_a phi' + h_ra Fy_a) / t_a. Both are linear in the state, so the
    loads are one affine map of x, tabulated by ``equation_tables``.
    """
    fz, coupling = _normal_loads_floats(m, x)
    return np.array(fz), coupling


def _normal_loads_floats(m: PlantModel, x: np.ndarray) -> tuple[list[float], tuple[float, ...]]:
    """``normal_loads`` as Python floats, for the equations of motion: wheel loads (W,), coupling loads."""
    loads = (m.tables.static_loads + m.tables.loads @ x).tolist()
    fz = [0.0 if f < 0.0 else f for f in loads[:m.n_wheels]]   # >= 0 (NaN stays NaN, as np.maximum)
    return fz, tuple(loads[m.n_wheels:])


def tyre_force(m: PlantModel, wc: WheelConstants, vlx: float, vly: float, omega: float, fz: float,
               inp: "Inputs", spin_step: float = 0.0) -> tuple[float, float, float, float]:
    """One wheel position: tyre Fx, Fy in the wheel frame (N, summed over its tyres), its slip lambda,
    and (spin_step > 0) Fx with the wheel spun up by spin_step rad/s (else 0.0).

    vlx, vly: the wheel's velocity in its own frame, m/s; omega: its spin, rad/s; fz: its load, N.
    """
    tab = m.tables
    tan_alpha = vly / (tab.min_speed if tab.min_speed > vlx else vlx)
    lam = wheel_slip(m, vlx, omega)
    speed = math.sqrt(vlx * vlx + vly * vly)
    k = load_factor(fz, wc.fz_static, tab.load_sensitivity)
    c1 = tab.lateral_stiffness * k
    c2 = tab.longitudinal_stiffness * k
    fz_t = fz / wc.tyres
    fx, fy = fancher_force(tan_alpha, lam, fz_t, speed, c1, c2, inp.mu0, inp.muf, inp.vf)
    fx_step = 0.0
    if spin_step > 0.0:
        lam_step = wheel_slip(m, vlx, omega + spin_step)
        fx_step = fancher_force(tan_alpha, lam_step, fz_t, speed, c1, c2, inp.mu0, inp.muf, inp.vf)[0] * wc.tyres
    return fx * wc.tyres, fy * wc.tyres, lam, fx_step


def wheel_accel(m: PlantModel, wc: WheelConstants, brake: float, fx: float, omega: float, drive_torque: float) -> float:
    """omega' = (-R Fx + T_drive - T_brake w / sqrt(w^2 + w_eps^2)) / I_w  (rad/s^2) of one wheel; brake: T_brake, N m."""
    tab = m.tables
    eps = tab.brake_lock_speed
    return (-tab.radius * fx + drive_torque - brake * omega / math.sqrt(omega * omega + eps * eps)) / wc.inertia


def drive_torque(m: PlantModel, x, inp: "Inputs", slip: list[float]) -> tuple[list[float], float]:
    """Torque on each wheel (W,) (N m) from the PI speed controller, and d(integral)/dt.

    The torque of the driven axles is limited by the engine (max torque, and max power / speed),
    split equally over the driven wheels (open differentials) and, per driven wheel, faded out by
    a traction control as the drive slip (-lambda) rises from tcs_slip to tcs_slip + tcs_band.
    x: the state (array or list), slip: lambda of each wheel (W,).
    """
    wheel = [0.0] * m.n_wheels
    if inp.braking:
        return wheel, 0.0
    driven = m.tables.driven_index
    sp = m.params.speed
    kp = m.total_mass / sp.time_constant_s
    err = inp.speed_ref - x[S_U1]
    force = kp * err + x[m.i_vint]
    torque = force * m.radius
    limit = min(m.cls.max_drive_torque_N_m, m.cls.max_power_W * m.radius / max(x[S_U1], 1.0))
    saturated = abs(torque) >= limit and torque * err > 0
    torque = min(max(torque, -limit), limit)
    share = torque / len(driven)
    faded = False
    for w in driven:
        wheel[w] = share
        if torque > 0:
            fade = min(max(1.0 - (-slip[w] - sp.tcs_slip) / sp.tcs_band, 0.0), 1.0)
            wheel[w] = share * fade
            faded = faded or fade < 1.0
    saturated = saturated or (faded and err > 0)
    dint = 0.0 if saturated else kp * err / sp.integral_time_s
    return wheel, dint


def driver(m: PlantModel, x, inp: "Inputs") -> tuple[float, float, float, float]:
    """Preview-point PID driver: (steer command rad, e, d(eint)/dt, d(efilt)/dt)."""
    d = m.params.driver
    u = max(x[S_U1], m.params.integration.min_speed_m_s)
    lp = max(d.preview_time_s * u, d.min_preview_m)
    cp, sp = math.cos(x[S_PSI1]), math.sin(x[S_PSI1])
    px, py = x[S_X] + lp * cp, x[S_Y] + lp * sp
    qx, qy = inp.path.nearest(px, py, x[S_PSI1])
    # lateral error at the preview point, in unit 1's left direction
    e = -(qx - px) * sp + (qy - py) * cp
    gain = d.gain * 2.0 * m.steer_wheelbase / (lp * lp)
    edot = (e - x[m.i_efilt]) / d.derivative_filter_s
    # PID on the preview error; the integral state is kept in steer units (rad) and clamped
    # (anti-windup), as a driver does not wind the wheel up indefinitely at the limit
    integral = x[m.i_eint]
    cmd = gain * (e + d.derivative_time_s * edot) + integral
    cmd = min(max(cmd, -d.max_steer_rad), d.max_steer_rad)
    dint = gain * e / d.integral_time_s
    if abs(integral) >= d.max_integral_steer_rad and dint * integral > 0:
        dint = 0.0
    return cmd, e, dint, edot


def derivatives(m: PlantModel, x: np.ndarray, inp: "Inputs", *, want_jacobian: bool = False, want_aux: bool = False):
    """dx/dt (n_states,), optionally the diagonal d(omega')/d(omega) (W,) and auxiliary outputs.

    Every equation runs on Python floats (the state as a list), one unit, coupling or wheel at a
    time: on a vehicle's few units and 4-16 wheel positions numpy's cost per call exceeds the
    arithmetic. The constant parts come from ``m.tables``; the normal loads (one affine map) and
    the linear system's LU solve are numpy's.
    """
    g = GRAVITY_M_S2
    n = m.n_units
    tab = m.tables
    xs = x.tolist()
    kin = Kinematics(m, xs, accel=True)
    fz, f_kp = _normal_loads_floats(m, x)
    steer = xs[m.i_steer]
    omega, brake = xs[m.omega], xs[m.brake]
    crr = m.params.wheels.rolling_resistance
    # per wheel: velocity, tyre forces and slip; their sums per unit (unit yaw frame) and per axle
    fx_u, fy_u, nz_u = [0.0] * n, [0.0] * n, [0.0] * n
    fy_axle = [0.0] * len(m.axle_tags)
    fxw, fyw, lam, steps, fx_step = [], [], [], [], []
    for w, wc in enumerate(tab.wheels):
        vlx, vly, cd, sd = wheel_velocity(kin, wc, steer)
        # with the Jacobian: also Fx with the wheel spun up by a small step (forward difference)
        step = 1e-3 * max(1.0, omega[w]) if want_jacobian else 0.0
        fx, fy, slip, fx_spun = tyre_force(m, wc, vlx, vly, omega[w], fz[w], inp, step)
        fxw.append(fx)
        fyw.append(fy)
        lam.append(slip)
        steps.append(step)
        fx_step.append(fx_spun)
        # rolling resistance on the body (in the wheel frame, opposing the rolling direction)
        fx_body = fx - crr * fz[w] * math.tanh(vlx / 0.5)
        fxu = cd * fx_body - sd * fy
        fyu = sd * fx_body + cd * fy
        fx_u[wc.unit] += fxu
        fy_u[wc.unit] += fyu
        nz_u[wc.unit] += wc.x * fyu - wc.y * fxu        # yaw moment about A
        fy_axle[wc.axle] += fyu
    t_drive, dvint = drive_torque(m, xs, inp, lam)
    domega, jac = [], []
    for w, wc in enumerate(tab.wheels):
        domega.append(wheel_accel(m, wc, brake[w], fxw[w], omega[w], t_drive[w]))
        if want_jacobian:
            spun = wheel_accel(m, wc, brake[w], fx_step[w], omega[w] + steps[w], t_drive[w])
            jac.append(min((spun - domega[w]) / steps[w], 0.0))
    jac = np.array(jac) if want_jacobian else None

    # gravity in each unit's yaw frame on a road banked by sigma about X (right side low)
    sb, cb = math.sin(inp.bank_rad), math.cos(inp.bank_rad)
    psi = [xs[S_PSI1]]
    for j in range(n - 1):
        psi.append(psi[-1] - xs[m.i_theta[j]])
    gz = -g * cb
    w = m.params.wheels
    u1 = xs[S_U1]
    f_aero = -0.5 * w.air_density_kg_m3 * m.cls.drag_area_m2 * u1 * abs(u1)

    # the linear system a z = b, z = (q, Hx_1, Hy_1, ...): the constant entries from the tables,
    # the rows of the kinematic coefficients T (nq columns) and the coupling entries here
    nq = m.nq
    a = tab.system.copy()
    b = [0.0] * tab.size
    gys = []
    for i, un in enumerate(m.units):
        u, v, r = kin.u[i], kin.v[i], kin.r[i]
        s, c, pd = kin.s[i], kin.c[i], kin.pd[i]
        (t_u, t_v), (t0x, t0y) = kin.T[i], kin.t0[i]
        gx, gy = -g * sb * math.sin(psi[i]), -g * sb * math.cos(psi[i])
        gys.append(gy)
        mi = un.mass
        lo, la, ya, ro = tab.rows[i]
        # longitudinal: m (u' - v r) = sum Fx + H + m gx (+ air drag on unit 1)
        a[lo, :nq] = [mi * t for t in t_u]
        b[lo] = fx_u[i] + mi * gx - mi * (t0x - v * r) + (f_aero if i == 0 else 0.0)
        # lateral: m (v' + u r) - ms h (c phi'' - s phi'^2) = sum Fy + H + m gy
        lateral = [mi * t for t in t_v]
        b[la] = fy_u[i] + mi * gy - mi * (t0y + u * r)
        # yaw about A: Izz r' - Ixz phi'' = N + coupling moments (Izz, Ixz: constant entries)
        b[ya] = nz_u[i]
        if un.roll:
            msh = un.sprung_mass * un.roll_axis_to_cog
            lateral[un.q_phi] -= msh * c
            b[la] -= msh * s * pd * pd
            # roll of the sprung mass about its roll axis:
            # (Ixx + ms h^2) phi'' - Ixz r' - ms h c (v' + u r) = -ms h (s gz + c gy) - K phi - C phi' + ...
            roll = [-msh * c * t for t in t_v]
            roll[un.q_r] += -un.yaw_roll_product
            roll[un.q_phi] += un.roll_inertia_axis
            a[ro, :nq] = roll
            b[ro] = (msh * c * (t0y + u * r) - msh * (s * gz + c * gy) - un.roll_stiffness * xs[un.i_phi]
                     - un.roll_damping * pd)
        a[la, :nq] = lateral
    for j in range(n - 1):
        fa, fb = m.units[j], m.units[j + 1]
        (lo_a, la_a, ya_a, ro_a), (lo_b, la_b, ya_b, ro_b) = tab.rows[j], tab.rows[j + 1]
        hxc, hyc = nq + 2 * j, nq + 2 * j + 1
        sa, ca, sbb, cbb = kin.s[j], kin.c[j], kin.s[j + 1], kin.c[j + 1]
        ct, st = kin.cos_t[j], kin.sin_t[j]
        # on the front unit: H = (Hx, Hy) at (rear_x, height rear_h above its roll axis)
        # (the entries -1, -1 and -rear_x of Hy's yaw moment are constant)
        a[ya_a, hxc] = -fa.rear_h * sa
        # on the rear unit: -Rot(theta) H at (front_x, front_h)
        a[lo_b, hxc], a[lo_b, hyc] = ct, -st
        a[la_b, hxc], a[la_b, hyc] = st, ct
        a[ya_b, hxc] = fb.front_x * st + fb.front_h * sbb * ct
        a[ya_b, hyc] = fb.front_x * ct - fb.front_h * sbb * st
        k12 = m.coupling_roll_stiffness[j]
        if fa.roll:
            a[ro_a, hyc] = fa.rear_h * ca
            b[ro_a] += fa.rear_h * sa * f_kp[j]
        if fb.roll:
            a[ro_b, hxc] = -fb.front_h * cbb * st
            a[ro_b, hyc] = -fb.front_h * cbb * ct
            b[ro_b] -= fb.front_h * sbb * f_kp[j]
        if k12:
            twist = xs[fb.i_phi] - xs[fa.i_phi]
            b[ro_a] += k12 * twist
            b[ro_b] -= k12 * twist
    _, _, z, info = dgesv(a, np.array(b))      # LAPACK's LU solve, as numpy.linalg.solve
    if info:                                    # singular: numpy's solver raises as it always did
        z = np.linalg.solve(a, np.array(b))
    z = z.tolist()
    q = z[:nq]

    steer_cmd, e, deint, defilt = driver(m, xs, inp)
    # the scalar states (everything before the wheel spins), in state order
    head = [0.0] * m.omega.start
    cp, sp = math.cos(psi[0]), math.sin(psi[0])
    v1 = xs[S_V1]
    head[S_X] = u1 * cp - v1 * sp
    head[S_Y] = u1 * sp + v1 * cp
    head[S_PSI1] = kin.r[0]
    head[S_U1] = q[Q_U1]
    head[S_V1] = q[Q_V1]
    ax, ay = [], []
    for i, un in enumerate(m.units):
        (t_u, t_v), (t0x, t0y) = kin.T[i], kin.t0[i]
        du = sum(map(operator.mul, t_u, q)) + t0x      # u_i' = T_i,u q + t0x
        dv = sum(map(operator.mul, t_v, q)) + t0y
        ax.append(du - kin.v[i] * kin.r[i])
        ay.append(dv + kin.u[i] * kin.r[i])
        head[un.i_r] = q[un.q_r]
        if un.roll:
            head[un.i_phi] = xs[un.i_phi + 1]
            head[un.i_phi + 1] = q[un.q_phi]
    hx_lag = []
    for j in range(n - 1):
        head[m.i_theta[j]] = kin.r[j] - kin.r[j + 1]
        hx, hy = z[nq + 2 * j], z[nq + 2 * j + 1]
        hx_lag += [hx, -(kin.cos_t[j] * hx - kin.sin_t[j] * hy)]   # Hx on the front unit, on the rear unit
    head[m.i_steer] = (steer_cmd - xs[m.i_steer]) / m.params.driver.steer_time_constant_s
    head[m.i_eint] = deint
    head[m.i_efilt] = defilt
    head[m.i_vint] = dvint
    # brake torques: dT/dt = (target - T) * rate; lagged load-transfer inputs: (input - lagged) / tau
    d_brake = [(target - torque) * rate
               for target, torque, rate in zip(inp.brake_target.tolist(), brake, inp.brake_rate.tolist())]
    tau = m.params.integration.load_lag_s
    d_lag = [(new - old) / tau for new, old in zip(ax + hx_lag + fy_axle, xs[m.lag_ax.start:m.lag_fy.stop])]
    dx = np.array(head + domega + d_brake + d_lag)   # state order: scalars, omega, brake, lag_ax, lag_hx, lag_fy

    aux = None
    if want_aux:
        aux = dict(kin=kin, ay=ay, ax=ax, ddphi=[q[un.q_phi] if un.roll else 0.0 for un in m.units],
                   gravity_y=gys, gravity_z=gz, fz=np.array(fz), slip=np.array(lam), coupling_load=f_kp,
                   hitch=[(z[nq + 2 * j], z[nq + 2 * j + 1]) for j in range(n - 1)],
                   fx_wheel=np.array(fxw), fy_wheel=np.array(fyw), lateral_error=e,
                   drive_torque=np.array(t_drive), mu0=inp.mu0, muf=inp.muf)
    return dx, jac, aux
