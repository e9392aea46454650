"""How the simulated test vehicle's loggers record each canonical channel.

A real logger does not record SI / ISO 8855: an RT3000-style INS gives forward speed in km/h,
lateral speed and acceleration with y to the *right*, yaw rate about a z axis pointing *down*;
a steering sensor gives the steering-wheel angle in degrees; wheel-speed sensors give rpm. The
exported log uses those units and signs, and the generated ``sideslip.toml`` undoes them with the
channel map's ``unit``, ``scale`` and ``invert`` (``docs/interfaces.md``, "Channels and units"):

    si = log_value * unit_factor * scale * (-1 if invert else 1)

so the exporter writes ``log_value = si / (unit_factor * scale) * (-1 if invert else 1)``.
This module holds that arithmetic and the TOML text of one ``[channels]`` entry; where each
channel sits in a CAN database, an MCAP topic or a CSV column is in ``plant.dbc``,
``plant.export_mcap`` and ``plant.export_csv``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

# Standard gravity for accelerometers that report in g (ISO 80000-3), m/s^2.
STANDARD_GRAVITY_M_S2 = 9.80665

# Channel-map units -> factor to SI (si = value * factor); the units of docs/interfaces.md.
UNIT_TO_SI: dict[str, float] = {
    "m/s": 1.0,
    "km/h": 1.0 / 3.6,
    "mph": 0.44704,
    "rad": 1.0,
    "deg": math.pi / 180.0,
    "rad/s": 1.0,
    "deg/s": math.pi / 180.0,
    "rpm": 2.0 * math.pi / 60.0,
    "m/s^2": 1.0,
    "g": STANDARD_GRAVITY_M_S2,
}

# Steering-wheel angle / road-wheel angle of the simulated tractor (a typical heavy-truck ratio,
# not a measured one). The channel map's ``scale`` for the steering channel is its inverse.
STEERING_RATIO = 20.0


@dataclass(frozen=True)
class LoggedChannel:
    """One canonical channel as the simulated logger records it.

    ``unit`` is a channel-map unit (``UNIT_TO_SI``), ``scale`` multiplies after the unit
    conversion, ``invert`` flips the sign into ISO 8855. ``source`` holds the location keys of
    the channel map (``message``/``signal``, ``topic``/``field`` or ``column``), in TOML order.
    """

    canonical: str
    unit: str
    source: tuple[tuple[str, str], ...]
    scale: float = 1.0
    invert: bool = False

    @property
    def factor(self) -> float:
        """Log value -> SI, including scale and sign."""
        return UNIT_TO_SI[self.unit] * self.scale * (-1.0 if self.invert else 1.0)

    def to_log(self, si: np.ndarray) -> np.ndarray:
        """SI / ISO values (N,) -> the values the logger records (N,), NaN kept."""
        return np.asarray(si, dtype=float) / self.factor

    def to_si(self, logged: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_log`: what the channel map makes of a logged value."""
        return np.asarray(logged, dtype=float) * self.factor

    def toml_entry(self) -> str:
        """The ``[channels]`` line, e.g. ``speed = { signal = "VelForward", unit = "km/h" }``."""
        parts = [f"{key} = {toml_string(value)}" for key, value in self.source]
        parts.append(f"unit = {toml_string(self.unit)}")
        if self.scale != 1.0:
            parts.append(f"scale = {self.scale!r}")
        if self.invert:
            parts.append("invert = true")
        return f"{self.canonical} = {{ {', '.join(parts)} }}"


@dataclass(frozen=True)
class LogLayout:
    """Every channel one log format records, keyed by canonical name."""

    fmt: str
    channels: dict[str, LoggedChannel] = field(default_factory=dict)

    def toml_lines(self, present: set[str] | None = None) -> list[str]:
        """``[channels]`` lines for the channels in ``present`` (all when None)."""
        return [ch.toml_entry() for name, ch in self.channels.items() if present is None or name in present]


def toml_string(value: str) -> str:
    """A TOML basic string (JSON string escapes are valid TOML escapes)."""
    return json.dumps(str(value), ensure_ascii=False)


def toml_float(value: float) -> str:
    """A TOML float that reads back bit for bit (``repr``), ``nan``/``inf`` spelt the TOML way."""
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    text = repr(value)
    return text if any(c in text for c in ".en") else f"{text}.0"
