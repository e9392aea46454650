"""The CAN database of the simulated test vehicle, and where each canonical channel sits in it.

The bus looks like a real instrumented tractor-semitrailer's:

- an RT3000-style INS (standard IDs 0x601-0x603, little endian, signed): ``VelocityVehicle``
  (``VelForward`` km/h, ``VelLateral`` m/s with y to the *right*), ``AccelVehicle``
  (``AccelLateral`` in g, y right), ``RateVehicle`` (``AngRateX``, ``AngRateZ`` in deg/s, z *down*).
  The INS axes are x forward, y right, z down, so lateral speed, lateral acceleration and yaw
  rate are inverted into ISO 8855; roll about the common x axis needs no inversion.
- a steering-angle sensor (0x0C2, big endian, signed): the *steering-wheel* angle in deg,
  positive counter-clockwise (left), with a 4-bit rolling counter. The channel map's
  ``scale = 1 / STEERING_RATIO`` makes it the road-wheel angle.
- a trailer IMU in its own messages (0x611, 0x612, big endian): ``AccelY`` in m/s^2 (signed),
  ``GyroX``/``GyroZ`` in rad/s as offset binary (unsigned raw with a negative offset).
- wheel speeds in rpm at 50 Hz in J1939-style proprietary-B frames (29-bit IDs): the tractor's
  brake controller (source address 0x0B, little endian) and the trailer EBS (0xC8, big endian,
  two frames, signal names that repeat the tractor's so ``message`` must disambiguate).
- J1939 CCVS1 (PGN 65265) wheel-based vehicle speed at 10 Hz, not used by the channel map (real
  buses carry more than the observers need);
- frames the database does not describe at all (``UNDESCRIBED_FRAMES``: the engine's J1939 EEC1),
  as every real log has: a decoder must pass over them.

All values are typical of such a vehicle, not copied from any vendor's database.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion

from plant.export_layout import STEERING_RATIO, LoggedChannel, LogLayout

DATABASE_NAME = "sideslip-sim.dbc"


@dataclass(frozen=True)
class SignalSpec:
    """One signal: its bits, scaling and what fills it.

    ``channel`` is the canonical channel it carries (values converted by ``logged``); otherwise
    ``derived`` names a value computed by the writer: ``"counter"`` (rolling 0..2^length-1) or
    ``"wheel_based_speed_kmh"`` (the speed channel in km/h).
    """

    name: str
    start: int               # DBC start bit (LSB for little endian, MSB for big endian)
    length: int
    scale: float
    offset: float = 0.0
    signed: bool = False
    unit: str = ""
    channel: str | None = None
    derived: str | None = None
    invert: bool = False
    layout_scale: float = 1.0
    comment: str | None = None


@dataclass(frozen=True)
class MessageSpec:
    """One CAN frame: ID, period (in sensor samples), transmit offset within a cycle (s).

    Unused bits are sent as 1s (J1939 "not available"; cantools' padding).
    """

    name: str
    frame_id: int
    extended: bool
    byte_order: str          # "little_endian" | "big_endian"
    every: int               # sent every ``every``-th sensor sample (1: 100 Hz, 2: 50 Hz, 10: 10 Hz)
    offset_s: float          # bus latency after the sample instant, s
    sender: str
    signals: tuple[SignalSpec, ...]
    comment: str | None = None


@dataclass(frozen=True)
class UndescribedFrame:
    """A frame on the bus that is not in the database (raw bytes made by the writer)."""

    name: str
    frame_id: int
    every: int
    offset_s: float


# J1939 EEC1 (PGN 61444, engine SA 0x00) at 50 Hz: engine speed in bytes 4-5 (0.125 rpm/bit, SPN 190)
UNDESCRIBED_FRAMES: tuple[UndescribedFrame, ...] = (UndescribedFrame("EEC1", 0x0CF00400, 2, 0.0052),)
# engine rpm per driven-wheel rpm: a typical top gear (0.78) times axle ratio (3.4), not a measured driveline
ENGINE_PER_WHEEL_SPEED = 2.65


_RATIO = 1.0 / STEERING_RATIO

MESSAGES: tuple[MessageSpec, ...] = (
    MessageSpec("VelocityVehicle", 0x601, False, "little_endian", 1, 0.0000, "INS", (
        SignalSpec("VelForward", 0, 16, 0.01, signed=True, unit="km/h", channel="speed",
                   comment="Forward velocity in the vehicle frame"),
        SignalSpec("VelLateral", 16, 16, 0.001, signed=True, unit="m/s", channel="lateral_speed",
                   invert=True, comment="Lateral velocity at the INS, positive to the right"),
    ), comment="INS velocity, vehicle frame (x forward, y right, z down)"),
    MessageSpec("AccelVehicle", 0x602, False, "little_endian", 1, 0.0002, "INS", (
        SignalSpec("AccelLateral", 0, 16, 0.0001, signed=True, unit="g", channel="tractor_lat_accel",
                   invert=True, comment="Lateral specific force, positive to the right"),
    ), comment="INS accelerations, vehicle frame (x forward, y right, z down)"),
    MessageSpec("RateVehicle", 0x603, False, "little_endian", 1, 0.0004, "INS", (
        SignalSpec("AngRateX", 0, 16, 0.01, signed=True, unit="deg/s", channel="tractor_roll_rate",
                   comment="Roll rate, positive right side down"),
        SignalSpec("AngRateZ", 16, 16, 0.01, signed=True, unit="deg/s", channel="tractor_yaw_rate",
                   invert=True, comment="Yaw rate about z down, positive turning right"),
    ), comment="INS angular rates, vehicle frame (x forward, y right, z down)"),
    MessageSpec("SteeringWheel", 0x0C2, False, "big_endian", 1, 0.0011, "SAS", (
        SignalSpec("SteeringWheelAngle", 7, 16, 0.1, signed=True, unit="deg", channel="steer",
                   layout_scale=_RATIO,
                   comment=f"Steering-wheel angle, positive counter-clockwise; road wheel = / {STEERING_RATIO:g}"),
        SignalSpec("SteeringCounter", 19, 4, 1.0, derived="counter", comment="Rolling counter"),
    ), comment="Steering-angle sensor"),
    MessageSpec("TrailerImuAccel", 0x611, False, "big_endian", 1, 0.0023, "TrailerIMU", (
        SignalSpec("AccelY", 7, 16, 0.001, signed=True, unit="m/s^2", channel="trailer_lat_accel",
                   comment="Trailer lateral specific force, positive left"),
    ), comment="Semitrailer IMU accelerations (x forward, y left, z up)"),
    MessageSpec("TrailerImuRate", 0x612, False, "big_endian", 1, 0.0025, "TrailerIMU", (
        SignalSpec("GyroX", 7, 16, 0.0001, offset=-3.2768, unit="rad/s", channel="trailer_roll_rate",
                   comment="Trailer roll rate, positive right side down"),
        SignalSpec("GyroZ", 23, 16, 0.0001, offset=-3.2768, unit="rad/s", channel="trailer_yaw_rate",
                   comment="Trailer yaw rate, positive turning left"),
    ), comment="Semitrailer IMU rates (x forward, y left, z up)"),
    MessageSpec("WheelSpeedsTractor", 0x18FF200B, True, "little_endian", 2, 0.0037, "TractorEBS", (
        SignalSpec("WheelSpeedFL", 0, 16, 0.05, unit="rpm", channel="wheel_speed_1fl"),
        SignalSpec("WheelSpeedFR", 16, 16, 0.05, unit="rpm", channel="wheel_speed_1fr"),
        SignalSpec("WheelSpeedRL", 32, 16, 0.05, unit="rpm", channel="wheel_speed_1rl"),
        SignalSpec("WheelSpeedRR", 48, 16, 0.05, unit="rpm", channel="wheel_speed_1rr"),
    ), comment="Tractor wheel speeds (proprietary B, SA 0x0B)"),
    MessageSpec("TrailerWheelSpeeds1", 0x18FF21C8, True, "big_endian", 2, 0.0041, "TrailerEBS", (
        SignalSpec("WheelSpeedFL", 7, 16, 0.05, unit="rpm", channel="wheel_speed_2fl"),
        SignalSpec("WheelSpeedFR", 23, 16, 0.05, unit="rpm", channel="wheel_speed_2fr"),
        SignalSpec("WheelSpeedML", 39, 16, 0.05, unit="rpm", channel="wheel_speed_2ml"),
        SignalSpec("WheelSpeedMR", 55, 16, 0.05, unit="rpm", channel="wheel_speed_2mr"),
    ), comment="Trailer wheel speeds, front and middle axle (SA 0xC8)"),
    MessageSpec("TrailerWheelSpeeds2", 0x18FF22C8, True, "big_endian", 2, 0.0043, "TrailerEBS", (
        SignalSpec("WheelSpeedRL", 7, 16, 0.05, unit="rpm", channel="wheel_speed_2rl"),
        SignalSpec("WheelSpeedRR", 23, 16, 0.05, unit="rpm", channel="wheel_speed_2rr"),
    ), comment="Trailer wheel speeds, rear axle (SA 0xC8)"),
    MessageSpec("CCVS1", 0x18FEF100, True, "little_endian", 10, 0.0060, "EMS", (
        SignalSpec("WheelBasedVehicleSpeed", 8, 16, 1.0 / 256.0, unit="km/h", derived="wheel_based_speed_kmh",
                   comment="J1939 SPN 84"),
    ), comment="J1939 cruise control / vehicle speed (PGN 65265)"),
)


def _signal(spec: SignalSpec, byte_order: str) -> Signal:
    raw_min = -(1 << (spec.length - 1)) if spec.signed else 0
    raw_max = (1 << (spec.length - 1)) - 1 if spec.signed else (1 << spec.length) - 1
    return Signal(
        name=spec.name,
        start=spec.start,
        length=spec.length,
        byte_order=byte_order,
        is_signed=spec.signed,
        conversion=BaseConversion.factory(scale=spec.scale, offset=spec.offset),
        minimum=round(raw_min * spec.scale + spec.offset, 9),
        maximum=round(raw_max * spec.scale + spec.offset, 9),
        unit=spec.unit or None,
        comment=spec.comment,
    )


def build_database() -> Database:
    """The simulated vehicle's CAN database (a cantools ``Database``, DBC-ready)."""
    messages = []
    for spec in MESSAGES:
        messages.append(Message(
            frame_id=spec.frame_id,
            name=spec.name,
            length=8,
            signals=[_signal(s, spec.byte_order) for s in spec.signals],
            is_extended_frame=spec.extended,
            senders=[spec.sender],
            cycle_time=int(round(spec.every * 10)),
            comment=spec.comment,
        ))
    return Database(messages=messages)


def database_text() -> str:
    """The DBC file text (deterministic)."""
    return build_database().as_dbc_string()


def load_database_text(text: str) -> Database:
    """Parse DBC text back (the writer encodes with what it wrote, not with what it meant)."""
    return cantools.database.load_string(text, database_format="dbc")


def can_layout() -> LogLayout:
    """Where each canonical channel is in the CAN log, and how to bring it back to SI / ISO.

    ``message`` is given for every signal of a frame whose signal names repeat elsewhere (the
    wheel speeds) and for the INS rates, as a test engineer would write it.
    """
    names = Counter(s.name for m in MESSAGES for s in m.signals)
    channels: dict[str, LoggedChannel] = {}
    for msg in MESSAGES:
        qualify = msg.name == "RateVehicle" or any(names[s.name] > 1 for s in msg.signals)
        for sig in msg.signals:
            if sig.channel is None:
                continue
            source = (("signal", sig.name),)
            if qualify:
                source = (("message", msg.name),) + source
            channels[sig.channel] = LoggedChannel(sig.channel, sig.unit, source, scale=sig.layout_scale,
                                                  invert=sig.invert)
    return LogLayout("can", channels)
