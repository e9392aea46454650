"""Plant-only parameters: what the nonlinear plant needs beyond ``vehicle.toml``.

``filters.vehicle.Vehicle`` holds the values the observers share with the plant (masses,
inertias, lengths, roll stiffness, tyre stiffness). The two-track plant also needs track widths,
heights above ground, wheel inertias, brakes, friction shape, the driver and the speed
controller. None of these are measured: they are typical values per class of vehicle (heavy:
the paper's 4x2 tractor with a tri-axle semitrailer on 22.5-inch wheels; light: a car), given to
each axle and unit by its role (``ClassParameters``), chosen once here and documented in
``docs/plant.md``.
Every length m, mass kg, inertia kg m^2, torque N m, time s.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ClassParameters:
    """Plant-only values typical of one class of vehicle, applied to each axle and unit by its role.

    Roles: a *steered* axle (steer_ratio != 0), a *dual* axle (more than two tyres), any other
    (*single*) axle; a *motor* unit (no coupling ahead: car, rigid, tractor) and a *towed* unit
    (semitrailer, trailer). The heavy class holds the paper vehicle's values (a 4x2 tractor with a
    tri-axle semitrailer on 22.5-inch wheels, typical EU/UK figures); the light class those of a
    mid-size car. ``plant.dynamics.vehicle_class`` picks the class by total mass.
    """

    steered_track_m: float            # steer axle track
    dual_track_m: float               # between the centres of the dual pairs
    single_track_m: float             # other axles (wide-base singles on a trailer)
    motor_roll_axis_height_m: float   # roll axis above ground, motor unit
    towed_roll_axis_height_m: float   # roll axis above ground, towed unit (air suspension)
    planar_cog_height_m: float        # whole-mass CoG above ground of a unit without a roll group
    coupling_height_m: float          # coupling (fifth wheel, drawbar eye) above ground
    front_roll_share: float           # share of a motor unit's K*, C* carried by its steered axles
    inertia_single_kg_m2: float       # spin inertia of a single wheel (hub, brake, rim, tyre)
    inertia_dual_kg_m2: float         # ... of a dual pair with its hub and drum
    max_brake_steered_N_m: float      # full-pressure brake torque per wheel position
    max_brake_dual_N_m: float
    max_brake_single_N_m: float
    drag_area_m2: float               # Cd*A of the whole vehicle
    max_drive_torque_N_m: float       # at the driven axles together
    max_power_W: float                # at the wheels
    rolling_radius_m: float           # used only when vehicle.toml has no [tyre]


# A 315/80 R22.5 tyre on a steel rim has about 10-13 kg m^2 of spin inertia, a dual pair with its
# hub and drum about twice that (figures used in heavy-vehicle ABS studies); a 22.5-inch air disc
# brake gives roughly 15-20 kN m; Cd*A of an articulated truck 5-7 m^2; 25 kN m at the axle is
# about 2500 N m engine x 10 overall ratio, 330 kW a 450 hp tractor.
HEAVY = ClassParameters(
    steered_track_m=2.05, dual_track_m=1.83, single_track_m=2.04,
    motor_roll_axis_height_m=0.60, towed_roll_axis_height_m=0.70, planar_cog_height_m=1.20,
    coupling_height_m=1.20, front_roll_share=0.40,
    inertia_single_kg_m2=12.0, inertia_dual_kg_m2=25.0,
    max_brake_steered_N_m=15000.0, max_brake_dual_N_m=20000.0, max_brake_single_N_m=16000.0,
    drag_area_m2=6.0, max_drive_torque_N_m=25000.0, max_power_W=330000.0, rolling_radius_m=0.51,
)
# A mid-size car on 16-inch wheels: track 1.55 m, CoG 0.55 m, wheel and brake disc ~1 kg m^2,
# ~2.5 kN m of brake torque per wheel (enough to lock a wheel on a dry road), Cd*A 0.7 m^2,
# 4 kN m and 100 kW at the driven wheels; a light trailer's coupling at the tow-ball height.
LIGHT = ClassParameters(
    steered_track_m=1.55, dual_track_m=1.55, single_track_m=1.55,
    motor_roll_axis_height_m=0.10, towed_roll_axis_height_m=0.30, planar_cog_height_m=0.55,
    coupling_height_m=0.45, front_roll_share=0.55,
    inertia_single_kg_m2=1.0, inertia_dual_kg_m2=2.0,
    max_brake_steered_N_m=2500.0, max_brake_dual_N_m=2500.0, max_brake_single_N_m=1500.0,
    drag_area_m2=0.7, max_drive_torque_N_m=4000.0, max_power_W=100000.0, rolling_radius_m=0.31,
)

# Vehicles up to this total mass take the light class (the EU M1/N1 limit of 3.5 t), kg.
LIGHT_VEHICLE_MAX_MASS_KG = 3500.0


@dataclass(frozen=True)
class WheelParameters:
    """Rolling resistance and air density (the same for every class)."""

    rolling_resistance: float = 0.005    # coefficient (typical tyre on asphalt)
    air_density_kg_m3: float = 1.2
    # a Fancher tyre for a vehicle.toml without [tyre]: C1 = axle C_alpha / tyres, C2 = ratio * C1
    longitudinal_to_lateral_stiffness: float = 1.4


@dataclass(frozen=True)
class BrakeParameters:
    """Pneumatic (or hydraulic) actuation and the anti-lock / slip-control logic.

    The full-pressure torques are per class (``ClassParameters``); the lags stand for the
    pneumatic line and chamber fill (~0.1-0.2 s) and for the fast modulator valves of the slip
    control system.
    """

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
    """PI speed hold acting on the driven axles of unit 1 (braking "none"); torque limits per class."""

    time_constant_s: float = 2.0      # P gain = total mass / time constant (N per m/s)
    integral_time_s: float = 4.0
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
    heavy: ClassParameters = HEAVY
    light: ClassParameters = LIGHT
    wheels: WheelParameters = WheelParameters()
    brakes: BrakeParameters = BrakeParameters()
    friction: TyreFriction = TyreFriction()
    driver: DriverParameters = DriverParameters()
    speed: SpeedControlParameters = SpeedControlParameters()
    integration: IntegrationParameters = IntegrationParameters()


DEFAULT_PLANT = PlantParameters()
