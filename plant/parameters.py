"""Plant-only parameters: what the nonlinear plant needs beyond ``vehicle.toml``.

``filters.vehicle.Vehicle`` holds the values the observers share with the plant (masses,
inertias, lengths, roll stiffness, tyre stiffness). The two-track plant also needs track widths,
heights above ground, wheel inertias, brakes, friction shape, the driver and the speed
controller. None of these are measured: they are typical of a 4x2 tractor with a tri-axle
semitrailer on 22.5-inch wheels, chosen once here and documented in ``docs/plant.md``.
Every length m, mass kg, inertia kg m^2, torque N m, time s.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Geometry:
    """Two-track geometry and heights (typical EU/UK tractor-semitrailer values)."""

    track_1f_m: float = 2.05          # steer axle track (typical 2.0-2.1 m)
    track_1r_m: float = 1.83          # drive axle, between the centres of the dual pairs
    track_2_m: float = 2.04           # trailer axles (wide-base singles on 22.5" rims)
    roll_axis_height_1_m: float = 0.60  # tractor roll axis above ground
    roll_axis_height_2_m: float = 0.70  # trailer roll axis above ground (air suspension)
    hitch_height_m: float = 1.20      # fifth-wheel coupling above ground
    front_roll_share_1: float = 0.40  # share of the tractor's K1*, C1* carried by its steer axle


@dataclass(frozen=True)
class WheelParameters:
    """Spin inertia per wheel position (hub, drum/disc, rim, tyre) and rolling resistance.

    A 315/80 R22.5 tyre on a steel rim has about 10-13 kg m^2 of spin inertia; a dual pair with
    its hub and drum about twice that (typical figures used in heavy-vehicle ABS studies).
    """

    inertia_single_kg_m2: float = 12.0   # steer axle and trailer wide-base single
    inertia_dual_kg_m2: float = 25.0     # tractor drive axle dual pair
    rolling_resistance: float = 0.005    # coefficient (typical truck tyre on asphalt)
    drag_area_m2: float = 6.0            # Cd*A of the combination (typical 5-7 m^2)
    air_density_kg_m3: float = 1.2


@dataclass(frozen=True)
class BrakeParameters:
    """Brake torque limits and pneumatic actuation (typical air disc brakes, 22.5" wheels).

    Full-pressure torque per wheel position: a 22.5-inch air disc brake gives roughly 15-20 kN m;
    the lags stand for the pneumatic line and chamber fill (~0.1-0.2 s) and for the fast
    modulator valves of the slip control system.
    """

    max_torque_1f_N_m: float = 15000.0
    max_torque_1r_N_m: float = 20000.0
    max_torque_2_N_m: float = 16000.0
    apply_time_constant_s: float = 0.15   # pressure build towards full (ASD apply, brake onset)
    dump_time_constant_s: float = 0.06    # pressure dump (ASD)
    sc_time_constant_s: float = 0.04      # slip-control valve and chamber lag
    controller_period_s: float = 0.01     # ABS / slip-control ECU cycle (100 Hz)
    # ASD (anti-lock) thresholds: dump above slip_dump or above wheel_decel_dump (m/s^2 at the
    # rolling radius); re-apply below slip_apply; hold in between.
    asd_slip_dump: float = 0.20
    asd_slip_apply: float = 0.08
    asd_wheel_decel_dump_m_s2: float = 15.0
    # SC: target slip = slip of peak longitudinal force (searched in this range), P gain in
    # N m per unit slip per (m/s) of speed (constant wheel-slip time constant ~0.1 s), and
    # an integral action that removes the offset a decelerating wheel needs.
    sc_slip_min: float = 0.04
    sc_slip_max: float = 0.35
    sc_gain_N_m_s_per_m: float = 250.0
    sc_integral_time_s: float = 0.3


@dataclass(frozen=True)
class TyreFriction:
    """Friction shape of the Fancher tyre on a road of friction mu.

    The scenario's road friction mu is the tyres' peak lateral force coefficient; mu0 is solved
    for it (``plant.simulate.road_friction``), muf = mu0 * muf_ratio; Vf is the friction shaping
    velocity. muf/mu0 = 0.75 and Vf = 5 m/s sit in the ranges of ``docs/fancher.md`` (dry mu0
    0.8-0.9, muf 0.6-0.75).
    ``load_sensitivity`` a sets C(Fz) = C_static x (1 + a) / (1 + a x) with x = Fz / Fz_static:
    stiffness grows less than in proportion to load (a = 0 is proportional).
    """

    muf_ratio: float = 0.75
    shaping_velocity_m_s: float = 5.0
    load_sensitivity: float = 0.5


@dataclass(frozen=True)
class DriverParameters:
    """Single preview-point driver with PID feedback on the lateral error at the preview point."""

    preview_time_s: float = 0.5
    min_preview_m: float = 6.0
    gain: float = 0.8                 # multiplies the geometric gain 2 * wheelbase / L_p^2 (rad/m)
    integral_time_s: float = 2.0
    derivative_time_s: float = 0.8
    derivative_filter_s: float = 0.05
    steer_time_constant_s: float = 0.08   # steering system lag to the road wheels
    max_steer_rad: float = 0.6
    max_integral_steer_rad: float = 0.08  # anti-windup bound of the integral action


@dataclass(frozen=True)
class SpeedControlParameters:
    """PI speed hold acting on the tractor drive axle (braking "none")."""

    time_constant_s: float = 2.0      # P gain = total mass / time constant (N per m/s)
    integral_time_s: float = 4.0
    max_drive_torque_N_m: float = 25000.0   # at the axle (about 2500 N m engine x 10 overall ratio)
    max_power_W: float = 330000.0           # engine power at the wheels (a 450 hp tractor)
    tcs_slip: float = 0.008                 # traction control: drive slip where torque starts to fade
    tcs_band: float = 0.008                 # ... and is gone this much later


@dataclass(frozen=True)
class IntegrationParameters:
    max_step_s: float = 2.0e-3        # fixed step upper bound (see docs/plant.md for why)
    load_lag_s: float = 0.03          # lag of the load-transfer inputs (stands for pitch/roll of unsprung masses)
    min_speed_m_s: float = 0.5        # slip and slip-angle denominators never fall below this
    stop_speed_m_s: float = 1.0       # braking runs end when the forward speed falls below this
    brake_lock_speed_rad_s: float = 0.3   # Coulomb brake torque smoothed over this wheel speed
    corner_settle_s: float = 8.0      # unrecorded settling on the circle before t = 0 (corner, on_circle)


@dataclass(frozen=True)
class PlantParameters:
    geometry: Geometry = Geometry()
    wheels: WheelParameters = WheelParameters()
    brakes: BrakeParameters = BrakeParameters()
    friction: TyreFriction = TyreFriction()
    driver: DriverParameters = DriverParameters()
    speed: SpeedControlParameters = SpeedControlParameters()
    integration: IntegrationParameters = IntegrationParameters()


DEFAULT_PLANT = PlantParameters()
