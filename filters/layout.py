"""State, input and measurement layouts, named once.

Index with these names (``State.BETA1``), never with bare numbers. The measurement and input
names are the canonical channel names of the channel map (``docs/interfaces.md``, "Channels and units"),
so aligned log channels plug straight into an observer.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from filters.vehicle import Vehicle


class State(IntEnum):
    """The 8 vehicle states of the paper's tractor-semitrailer (paper Eq. 2), SI units.

    Other layouts have their own state layout (:class:`ModelLayout`, from :func:`model_layout`);
    for the paper's vehicle it is this one.
    """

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
# A directly measured sideslip of unit 1 at its CoG (an optical Correvit or an INS's sideslip
# output), rad, positive left. The RMS reference when lateral_speed is absent (filters.reference).
SIDESLIP_CHANNEL = "sideslip"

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

# Channel prefix of each unit's sensors: unit 1 (whatever it is called), unit 2, unit 3.
UNIT_CHANNEL_PREFIXES: tuple[str, ...] = ("tractor", "trailer", "trailer2")
# Per-unit sensor kinds, their SI units, and the state each one reads.
SENSOR_KINDS: dict[str, str] = {"lat_accel": "m/s^2", "yaw_rate": "rad/s", "roll_rate": "rad/s"}
# Unit 1's sensors may also be named without a prefix.
UNIT1_ALIASES: dict[str, str] = {kind: f"tractor_{kind}" for kind in SENSOR_KINDS}

# Wheel speeds of any layout: wheel_speed_<axle tag><l|r>, axle tag = unit number + axle letter
# (filters.vehicle.axle_letters): 1f 1r 2f 2m 2r for the paper's vehicle, 1f 1r for a car, 1f 1m 1r
# for a 6x4 tractor, 1a 1b 1c 1d for a four-axle rigid.
WHEEL_SPEED_PATTERN = re.compile(r"wheel_speed_([1-3](?:[fmr]|[a-h]))([lr])")

# Every canonical channel with a fixed name, with its SI unit inside the tool.
CANONICAL_CHANNELS: dict[str, str] = {
    SPEED_CHANNEL: "m/s",
    LATERAL_SPEED_CHANNEL: "m/s",
    STEER_CHANNEL: "rad",
    SIDESLIP_CHANNEL: "rad",
    **{f"{prefix}_{kind}": unit for prefix in UNIT_CHANNEL_PREFIXES for kind, unit in SENSOR_KINDS.items()},
    **{c: "rad/s" for c in ALL_WHEEL_SPEED_CHANNELS},
}


def canonical_unit(name: str) -> str | None:
    """SI unit of a canonical channel name (fixed names and any layout's wheel speeds), else None."""
    if name in CANONICAL_CHANNELS:
        return CANONICAL_CHANNELS[name]
    if WHEEL_SPEED_PATTERN.fullmatch(name):
        return "rad/s"
    return None


def is_wheel_speed_channel(name: str) -> bool:
    """True for a wheel-speed channel of any layout (``wheel_speed_<axle tag><l|r>``)."""
    return WHEEL_SPEED_PATTERN.fullmatch(name) is not None


def canonical_name(name: str) -> str:
    """The canonical channel a [channels] key stands for: unit 1's aliases (yaw_rate, lat_accel,
    roll_rate) are stored under their tractor_* names; every other name is itself."""
    return UNIT1_ALIASES.get(name, name)


def wheel_speed_channels(axle_tag: str) -> tuple[str, str]:
    """Left and right wheel-speed channels of an axle tag ("2m" -> wheel_speed_2ml, wheel_speed_2mr)."""
    return (f"wheel_speed_{axle_tag}l", f"wheel_speed_{axle_tag}r")


@dataclass(frozen=True)
class UnitLayout:
    """Where one unit's states and sensors sit in the state and measurement vectors (0-based)."""

    name: str                   # the unit's name from vehicle.toml
    prefix: str                 # channel prefix: tractor, trailer, trailer2
    phi: int | None             # roll angle, rad (None: planar unit)
    phi_dot: int | None         # roll rate, rad/s
    beta: int                   # sideslip at the unit's CoG, rad
    r: int                      # yaw rate, rad/s
    lat_accel: int              # measurement row of the lateral accelerometer at the CoG
    yaw_rate: int               # measurement row of the yaw-rate gyro
    roll_rate: int | None       # measurement row of the roll-rate gyro (None: planar unit)


@dataclass(frozen=True)
class ModelLayout:
    """State, measurement and axle layout of one vehicle, derived from its units (``model_layout``).

    States unit by unit: [phi_i, phi_i_dot] (units with roll), beta_i, r_i; measurements unit by
    unit: lateral acceleration, yaw rate, roll rate (units with roll). For the paper's vehicle this
    is exactly ``State``, ``Measurement`` and ``AXLE_TAGS``.
    """

    units: tuple[UnitLayout, ...]
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    state_kinds: tuple[str, ...]          # "phi" | "phi_dot" | "beta" | "r"
    state_unit: tuple[int, ...]           # unit index of each state
    measurement_channels: tuple[str, ...]
    measurement_kinds: tuple[str, ...]    # "lat_accel" | "yaw_rate" | "roll_rate"
    measurement_unit: tuple[int, ...]
    axle_tags: tuple[str, ...]
    axle_unit: tuple[int, ...]
    unused_channels: tuple[str, ...]      # sensor channels a planar unit cannot use (its roll rate)

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nz(self) -> int:
        return len(self.measurement_channels)

    @property
    def nf(self) -> int:
        return len(self.axle_tags)

    @property
    def beta1(self) -> int:
        """Index of the first unit's sideslip, the quantity the tool estimates."""
        return self.units[0].beta

    @property
    def wheel_speed_channels(self) -> dict[str, tuple[str, str]]:
        return {tag: wheel_speed_channels(tag) for tag in self.axle_tags}

    @property
    def slip_channels(self) -> tuple[str, ...]:
        return tuple(f"slip_{tag}" for tag in self.axle_tags)

    @property
    def roll_units(self) -> tuple[UnitLayout, ...]:
        return tuple(u for u in self.units if u.phi is not None)


def model_layout(vehicle: "Vehicle") -> ModelLayout:
    """The layout of ``vehicle``'s model (``ModelLayout``). Pure: same vehicle, same layout."""
    units, names, sunits, kinds, sunit = [], [], [], [], []
    mchan, mkind, munit, unused = [], [], [], []
    for i, u in enumerate(vehicle.units):
        n = i + 1
        prefix = UNIT_CHANNEL_PREFIXES[i]
        idx = {}
        for kind, unit in ((("phi", "rad"), ("phi_dot", "rad/s")) if u.roll is not None else ()) + \
                (("beta", "rad"), ("r", "rad/s")):
            idx[kind] = len(names)
            names.append(f"phi{n}" if kind == "phi" else f"phi{n}_dot" if kind == "phi_dot" else f"{kind}{n}")
            sunits.append(unit)
            kinds.append(kind)
            sunit.append(i)
        rows = {}
        for kind in SENSOR_KINDS:
            if kind == "roll_rate" and u.roll is None:
                unused.append(f"{prefix}_{kind}")
                continue
            rows[kind] = len(mchan)
            mchan.append(f"{prefix}_{kind}")
            mkind.append(kind)
            munit.append(i)
        units.append(UnitLayout(name=u.name, prefix=prefix, phi=idx.get("phi"), phi_dot=idx.get("phi_dot"),
                                beta=idx["beta"], r=idx["r"], lat_accel=rows["lat_accel"], yaw_rate=rows["yaw_rate"],
                                roll_rate=rows.get("roll_rate")))
    return ModelLayout(units=tuple(units), state_names=tuple(names), state_units=tuple(sunits),
                       state_kinds=tuple(kinds), state_unit=tuple(sunit), measurement_channels=tuple(mchan),
                       measurement_kinds=tuple(mkind), measurement_unit=tuple(munit),
                       axle_tags=vehicle.axle_tags, axle_unit=vehicle.axle_unit, unused_channels=tuple(unused))

REQUIRED_CHANNELS: tuple[str, ...] = (SPEED_CHANNEL, STEER_CHANNEL, "tractor_yaw_rate", "tractor_lat_accel")

# Observer names, in the order reports list them.
OBSERVERS: tuple[str, ...] = ("kf", "laekf", "laukf", "laukfe", "fukf")
