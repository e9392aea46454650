"""The physical range of every canonical channel (SI, ISO 8855), with margin: written once here.

A sample outside its channel's range cannot come from a road vehicle on a test track: it is a bit
error, a decoding error (wrong byte order, wrong DBC) or a wrong unit. ``formats.importer`` drops
such samples at import (they become missing samples, like a J1939 "not available" value, and are
counted in summary.json); ``filters.plausibility`` turns the count into a finding. The limits are
deliberately wide (several times what a vehicle does) so that no real measurement is ever lost:
they are a net for values that are impossible, not a plausibility judgement. Scale and sign
mistakes inside the range are the job of the consistency checks of ``filters.plausibility``.

Each limit with its reason:

========================= ============= =====================================================
channel                    |limit|, SI   why
========================= ============= =====================================================
speed, lateral_speed       100 m/s       360 km/h: beyond any road vehicle on a test track
                                         (HGVs are limited to 90 km/h = 25 m/s); reversing allowed
steer (road-wheel angle)   1.0 rad       57 deg: road-wheel lock is 40-50 deg on trucks and cars;
                                         a steering-wheel angle without its ``scale`` exceeds it
lat accels (every unit)    50 m/s^2      5.1 g: tyres give at most ~1.5 g (an HGV rolls over at
                                         0.35-0.5 g); the margin takes kerb and pothole spikes of a
                                         body-fixed accelerometer
yaw, roll rates (any unit) 5.0 rad/s     286 deg/s: a spinning car reaches 2-3 rad/s, a truck's
                                         yaw rate stays below 0.5 rad/s; gyros used in vehicle
                                         testing read up to 300 deg/s (5.2 rad/s)
sideslip (measured)        3.2 rad       pi: any direction of travel; a sideslip sensor reads
                                         +-180 deg at most (an optical sensor's output is
                                         meaningless when spinning, but never larger)
wheel speeds (angular)     500 rad/s     a 0.3 m wheel at 150 m/s (540 km/h); an HGV wheel at
                                         90 km/h turns at ~50 rad/s (every layout's wheels)
========================= ============= =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from filters.layout import (CANONICAL_CHANNELS, LATERAL_SPEED_CHANNEL, SENSOR_KINDS, SIDESLIP_CHANNEL,
                            SPEED_CHANNEL, STEER_CHANNEL, UNIT_CHANNEL_PREFIXES, is_wheel_speed_channel)


@dataclass(frozen=True)
class PhysicalRange:
    """Closed interval [low, high] of a channel in its SI unit (``unit``); values outside are impossible."""

    low: float
    high: float
    unit: str
    why: str

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high


SPEED_LIMIT_M_S = 100.0
STEER_LIMIT_RAD = 1.0
LAT_ACCEL_LIMIT_M_S2 = 50.0
ANGULAR_RATE_LIMIT_RAD_S = 5.0
WHEEL_SPEED_LIMIT_RAD_S = 500.0
SIDESLIP_LIMIT_RAD = 3.2

_SPEED_WHY = "360 km/h, beyond any road vehicle"
_ACCEL_WHY = "5.1 g, three times what tyres give, margin for kerb spikes"
_RATE_WHY = "286 deg/s, above a spinning car and the range of vehicle-test gyros"

_WHEEL_RANGE = PhysicalRange(-WHEEL_SPEED_LIMIT_RAD_S, WHEEL_SPEED_LIMIT_RAD_S, "rad/s", "a 0.3 m wheel at 540 km/h")
_SENSOR_RANGES = {
    "lat_accel": PhysicalRange(-LAT_ACCEL_LIMIT_M_S2, LAT_ACCEL_LIMIT_M_S2, "m/s^2", _ACCEL_WHY),
    "yaw_rate": PhysicalRange(-ANGULAR_RATE_LIMIT_RAD_S, ANGULAR_RATE_LIMIT_RAD_S, "rad/s", _RATE_WHY),
    "roll_rate": PhysicalRange(-ANGULAR_RATE_LIMIT_RAD_S, ANGULAR_RATE_LIMIT_RAD_S, "rad/s", _RATE_WHY),
}

# Every canonical channel with a fixed name (filters.layout.CANONICAL_CHANNELS); wheel speeds of
# other layouts get the wheel-speed range through :func:`physical_range`.
PHYSICAL_RANGES: dict[str, PhysicalRange] = {
    SPEED_CHANNEL: PhysicalRange(-SPEED_LIMIT_M_S, SPEED_LIMIT_M_S, "m/s", _SPEED_WHY),
    LATERAL_SPEED_CHANNEL: PhysicalRange(-SPEED_LIMIT_M_S, SPEED_LIMIT_M_S, "m/s", _SPEED_WHY),
    STEER_CHANNEL: PhysicalRange(-STEER_LIMIT_RAD, STEER_LIMIT_RAD, "rad",
                                 "57 deg road-wheel angle, beyond full lock (a steering-wheel angle needs scale)"),
    SIDESLIP_CHANNEL: PhysicalRange(-SIDESLIP_LIMIT_RAD, SIDESLIP_LIMIT_RAD, "rad",
                                    "pi: a sideslip sensor reads +-180 deg at most"),
    **{f"{prefix}_{kind}": _SENSOR_RANGES[kind] for prefix in UNIT_CHANNEL_PREFIXES for kind in SENSOR_KINDS},
    **{name: _WHEEL_RANGE for name in CANONICAL_CHANNELS if is_wheel_speed_channel(name)},
}


def physical_range(channel: str) -> PhysicalRange | None:
    """The range of a canonical channel, wheel speeds of any layout included; None if it has none."""
    if channel in PHYSICAL_RANGES:
        return PHYSICAL_RANGES[channel]
    return _WHEEL_RANGE if is_wheel_speed_channel(channel) else None


def outside_range(channel: str, values_si: np.ndarray) -> np.ndarray:
    """(N,) bool: finite samples of ``channel`` (SI) outside its :data:`PHYSICAL_RANGES` entry.

    NaN (a missing sample) is never outside; +-inf always is. A channel without an entry has none.
    """
    values = np.asarray(values_si, dtype=np.float64)
    rng = physical_range(channel)
    if rng is None:
        return np.zeros(values.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        return ~np.isnan(values) & ~((values >= rng.low) & (values <= rng.high))
