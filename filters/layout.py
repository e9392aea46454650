"""State, input and measurement layouts, named once.

Index with these names (``State.BETA1``), never with bare numbers. The measurement and input
names are the canonical channel names of the channel map (``docs/interfaces.md``, "Channels and units"),
so aligned log channels plug straight into an observer.
"""

from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    """The 8 vehicle states of the 5-DoF yaw-roll model (paper Eq. 2), SI units."""

    PHI1 = 0       # tractor roll angle, rad (positive right side down: outward in a left turn)
    PHI1_DOT = 1   # tractor roll rate, rad/s
    BETA1 = 2      # tractor sideslip at its CoG, rad (positive: velocity left of the x axis)
    R1 = 3         # tractor yaw rate, rad/s (positive turning left)
    PHI2 = 4       # semitrailer roll angle, rad
    PHI2_DOT = 5   # semitrailer roll rate, rad/s
    BETA2 = 6      # semitrailer sideslip at its CoG, rad
    R2 = 7         # semitrailer yaw rate, rad/s


N_VEHICLE_STATES = len(State)

STATE_NAMES: tuple[str, ...] = ("phi1", "phi1_dot", "beta1", "r1", "phi2", "phi2_dot", "beta2", "r2")
STATE_UNITS: tuple[str, ...] = ("rad", "rad/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s")


class Measurement(IntEnum):
    """The 6 measured outputs z (paper Eq. 3; rows 3 and 6 are roll *rates*, see docs/model.md)."""

    TRACTOR_LAT_ACCEL = 0   # m/s^2, accelerometer at the tractor CoG (includes +g sin(phi1))
    TRACTOR_YAW_RATE = 1    # rad/s
    TRACTOR_ROLL_RATE = 2   # rad/s
    TRAILER_LAT_ACCEL = 3   # m/s^2
    TRAILER_YAW_RATE = 4    # rad/s
    TRAILER_ROLL_RATE = 5   # rad/s


N_MEASUREMENTS = len(Measurement)

# Canonical channel names of the measurements, in Measurement order.
MEASUREMENT_CHANNELS: tuple[str, ...] = (
    "tractor_lat_accel",
    "tractor_yaw_rate",
    "tractor_roll_rate",
    "trailer_lat_accel",
    "trailer_yaw_rate",
    "trailer_roll_rate",
)


class Axle(IntEnum):
    """The five axles of the single-track model, front to rear."""

    TRACTOR_FRONT = 0   # "1f"
    TRACTOR_REAR = 1    # "1r"
    TRAILER_FRONT = 2   # "2f"
    TRAILER_MIDDLE = 3  # "2m"
    TRAILER_REAR = 4    # "2r"


N_AXLES = len(Axle)
AXLE_TAGS: tuple[str, ...] = ("1f", "1r", "2f", "2m", "2r")

# Canonical input channels: road-wheel steer angle (rad, positive left) and forward speed (m/s).
STEER_CHANNEL = "steer"
SPEED_CHANNEL = "speed"
LATERAL_SPEED_CHANNEL = "lateral_speed"

# Wheel-speed channels (angular speed, rad/s) by axle; the mean longitudinal slip of an axle
# is computed from its wheels (tractor rear: one sensor per side).
WHEEL_SPEED_CHANNELS: dict[str, tuple[str, ...]] = {
    "1f": ("wheel_speed_1fl", "wheel_speed_1fr"),
    "1r": ("wheel_speed_1rl", "wheel_speed_1rr"),
    "2f": ("wheel_speed_2fl", "wheel_speed_2fr"),
    "2m": ("wheel_speed_2ml", "wheel_speed_2mr"),
    "2r": ("wheel_speed_2rl", "wheel_speed_2rr"),
}
ALL_WHEEL_SPEED_CHANNELS: tuple[str, ...] = tuple(c for pair in WHEEL_SPEED_CHANNELS.values() for c in pair)

# Every canonical channel, with its SI unit inside the tool.
CANONICAL_CHANNELS: dict[str, str] = {
    SPEED_CHANNEL: "m/s",
    LATERAL_SPEED_CHANNEL: "m/s",
    STEER_CHANNEL: "rad",
    "tractor_lat_accel": "m/s^2",
    "tractor_yaw_rate": "rad/s",
    "tractor_roll_rate": "rad/s",
    "trailer_lat_accel": "m/s^2",
    "trailer_yaw_rate": "rad/s",
    "trailer_roll_rate": "rad/s",
    **{c: "rad/s" for c in ALL_WHEEL_SPEED_CHANNELS},
}

REQUIRED_CHANNELS: tuple[str, ...] = (SPEED_CHANNEL, STEER_CHANNEL, "tractor_yaw_rate", "tractor_lat_accel")

# Observer names, in the order reports list them.
OBSERVERS: tuple[str, ...] = ("kf", "laekf", "laukf", "laukfe", "fukf")
