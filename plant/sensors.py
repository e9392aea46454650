"""Sensor models: what the test vehicle's instruments read, and their imperfections.

Readings (noise-free) are computed from the plant state in :mod:`plant.simulate`:
- lateral accelerometer fixed to each sprung body at the unit's whole-mass CoG (height
  h_s = m_s h_sr / m above the roll axis), reading the specific force along the body's rolled y
  axis: f_y cos(phi) + f_z sin(phi) with f = a_point - g. On a flat road at steady roll this is
  a_y cos(phi) + g sin(phi): +g sin(phi) for phi positive right side down (derived, not assumed);
- yaw gyro r cos(phi), roll gyro phi' (body axes);
- INS at the tractor CoG: forward and lateral speed of that body point in the heading frame;
- road-wheel steer angle, angular wheel speeds.

:class:`SensorOptions` adds band-limited white noise (independent Gaussian samples at the sensor
rate, i.e. white up to the Nyquist frequency, with the paper's R variances for the six observer
measurements), constant offsets, a latency and dropped samples (NaN).
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from filters.errors import ConfigError
from filters.layout import (ALL_WHEEL_SPEED_CHANNELS, MEASUREMENT_CHANNELS, WHEEL_SPEED_PATTERN, canonical_unit,
                            wheel_speed_channels)
from filters.vehicle import axle_letters

# Morrison & Cebon 2016, Appendix 2: R = diag(0.096, 1.5e-5, 4.5e-4, 0.049, 1.1e-5, 4.7e-5)
PAPER_R: dict[str, float] = dict(zip(MEASUREMENT_CHANNELS, (0.096, 1.5e-5, 4.5e-4, 0.049, 1.1e-5, 4.7e-5)))

# Every channel the plant can write, in the order of their noise streams. The paper vehicle's
# channels come first in the order they have always had (so its noise stays the same); then the
# third unit's sensors and every other wheel-speed channel a layout of up to three units with up
# to eight axles each can have.
_FIRST = ("speed", "lateral_speed", "steer", *MEASUREMENT_CHANNELS, *ALL_WHEEL_SPEED_CHANNELS)
_MORE_WHEELS = tuple(c for unit in (1, 2, 3) for n in range(1, 9) for letter in axle_letters(n)
                     for c in wheel_speed_channels(f"{unit}{letter}"))
PLANT_CHANNELS: tuple[str, ...] = tuple(dict.fromkeys(
    _FIRST + ("trailer2_lat_accel", "trailer2_yaw_rate", "trailer2_roll_rate") + _MORE_WHEELS))

# Small noise on the other channels (standard deviations, SI): an RT3000-class INS speed
# (~0.05 km/h), a calibrated string-pot steer sensor, ABS wheel-speed sensors.
OTHER_STD: dict[str, float] = {
    "speed": 0.02,
    "lateral_speed": 0.02,
    "steer": 3.0e-4,
    **{c: 0.05 for c in PLANT_CHANNELS if WHEEL_SPEED_PATTERN.fullmatch(c)},
}
# the third unit's instruments: the trailer's variances (Appendix 2 has two units)
_THIRD = {"trailer2_lat_accel": "trailer_lat_accel", "trailer2_yaw_rate": "trailer_yaw_rate",
          "trailer2_roll_rate": "trailer_roll_rate"}


def lateral_accelerometer(phi: float, phi_dot: float, phi_ddot: float, ay_roll_axis: float, height_m: float,
                          gravity_y: float, gravity_z: float) -> float:
    """Reading of a lateral accelerometer fixed to a rolling body, m/s^2.

    The sensor sits ``height_m`` above the roll axis; the roll-axis point accelerates laterally
    by ``ay_roll_axis`` (yaw frame, m/s^2); gravity has components (gravity_y, gravity_z) in the
    yaw frame (flat road: (0, -g)). The sensor's acceleration in the yaw frame is
    a_y = ay - h (phi'' cos phi - phi'^2 sin phi), a_z = -h (phi'' sin phi + phi'^2 cos phi); it
    reads the specific force f = a - g along its rolled y axis (0, cos phi, sin phi). At rest on a
    flat road this is g sin(phi): positive for phi positive right side down.
    """
    s, c = math.sin(phi), math.cos(phi)
    a_y = ay_roll_axis - height_m * (phi_ddot * c - phi_dot * phi_dot * s)
    a_z = -height_m * (phi_ddot * s + phi_dot * phi_dot * c)
    return c * (a_y - gravity_y) + s * (a_z - gravity_z)


def noise_std() -> dict[str, float]:
    """Standard deviation of the noise added to each canonical channel (SI)."""
    out = {c: float(np.sqrt(v)) for c, v in PAPER_R.items()}
    out.update({c: out[like] for c, like in _THIRD.items()})
    out.update(OTHER_STD)
    return out


def _frozen_map(value: Mapping[str, float] | None, what: str) -> Mapping[str, float]:
    value = dict(value or {})
    unknown = sorted(k for k in value if canonical_unit(k) is None)
    if unknown:
        raise ConfigError(f"sensor {what} name unknown channel(s) {', '.join(unknown)}",
                          hint=f"use canonical channel names: {', '.join(PLANT_CHANNELS[:19])}, ...")
    out = {}
    for key, v in value.items():
        try:
            out[key] = float(v)
        except (TypeError, ValueError):
            raise ConfigError(f"sensor {what} for {key} must be a number, found {v!r}") from None
        if not np.isfinite(out[key]):
            raise ConfigError(f"sensor {what} for {key} must be finite, found {v!r}")
    return types.MappingProxyType(out)


@dataclass(frozen=True)
class SensorOptions:
    """Imperfections added to the plant's true readings.

    noise: add band-limited white noise (False gives the exact readings, for tests);
    noise_scale: multiplies every noise standard deviation;
    offsets: constant bias per canonical channel, SI (e.g. {"tractor_yaw_rate": 0.002});
    latency_s: delay of every channel, s; latencies: per-channel delay overriding latency_s;
    dropout: probability that a sample of a channel is lost (NaN), independently per sample.
    """

    noise: bool = True
    noise_scale: float = 1.0
    offsets: Mapping[str, float] = field(default_factory=dict)
    latency_s: float = 0.0
    latencies: Mapping[str, float] = field(default_factory=dict)
    dropout: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "offsets", _frozen_map(self.offsets, "offsets"))
        object.__setattr__(self, "latencies", _frozen_map(self.latencies, "latencies"))
        if not np.isfinite(self.noise_scale) or self.noise_scale < 0:
            raise ConfigError(f"sensor noise_scale must be zero or positive, found {self.noise_scale}")
        if not np.isfinite(self.latency_s) or self.latency_s < 0 or any(v < 0 for v in self.latencies.values()):
            raise ConfigError("sensor latency must be zero or positive seconds",
                              hint="a sensor cannot report before the event")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"sensor dropout must lie in [0, 1), found {self.dropout}")

    def latency_of(self, channel: str) -> float:
        return self.latencies.get(channel, self.latency_s)


def apply_sensor_options(time_s: np.ndarray, clean: Mapping[str, np.ndarray], options: SensorOptions,
                         seed: int) -> dict[str, np.ndarray]:
    """Noisy, biased, delayed readings with dropped samples; deterministic for a given seed.

    time_s (N,) uniform; clean: canonical channel -> (N,) exact readings. Each channel draws from
    its own stream of ``numpy.random.SeedSequence(seed)`` in ``PLANT_CHANNELS`` order, so adding an
    option or a channel never changes another channel's noise.
    """
    unknown = sorted(set(clean) - set(PLANT_CHANNELS))
    if unknown:
        raise ConfigError(f"the plant has no noise model for channel(s) {', '.join(unknown)}")
    names = [c for c in PLANT_CHANNELS if c in clean]
    streams = np.random.SeedSequence(seed).spawn(2 * len(PLANT_CHANNELS))
    index = {c: i for i, c in enumerate(PLANT_CHANNELS)}
    std = noise_std()
    out: dict[str, np.ndarray] = {}
    for name in names:
        value = np.asarray(clean[name], dtype=float)
        delay = options.latency_of(name)
        if delay > 0:
            # a delayed sensor reports the value of delay seconds ago (the first value before that)
            value = np.interp(time_s - delay, time_s, value)
        value = value + options.offsets.get(name, 0.0)
        i = index[name]
        if options.noise and options.noise_scale > 0:
            rng = np.random.default_rng(streams[2 * i])
            value = value + rng.normal(0.0, std.get(name, 0.0) * options.noise_scale, size=value.shape)
        if options.dropout > 0:
            rng = np.random.default_rng(streams[2 * i + 1])
            value = np.where(rng.random(value.shape) < options.dropout, np.nan, value)
        out[name] = value
    return out
