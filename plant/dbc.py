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
from dataclasses import dataclass, replace

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion

from filters.layout import ALL_WHEEL_SPEED_CHANNELS, MEASUREMENT_CHANNELS, WHEEL_SPEED_PATTERN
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

_INS_AND_STEERING: tuple[MessageSpec, ...] = (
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
)


def _imu_messages(prefix: str, base_id: int, offset_s: float, sender: str, what: str) -> tuple[MessageSpec, ...]:
    """A towed unit's IMU: accelerations and rates in their own frames (big endian)."""
    return (
        MessageSpec(f"{what.replace(' ', '').replace('-', '')}ImuAccel", base_id, False, "big_endian", 1, offset_s, sender, (
            SignalSpec("AccelY", 7, 16, 0.001, signed=True, unit="m/s^2", channel=f"{prefix}_lat_accel",
                       comment=f"{what} lateral specific force, positive left"),
        ), comment=f"Semi{what.lower()} IMU accelerations (x forward, y left, z up)"
            if prefix == "trailer" else f"{what} IMU accelerations (x forward, y left, z up)"),
        MessageSpec(f"{what.replace(' ', '').replace('-', '')}ImuRate", base_id + 1, False, "big_endian", 1,
                    round(offset_s + 0.0002, 6), sender, (
            SignalSpec("GyroX", 7, 16, 0.0001, offset=-3.2768, unit="rad/s", channel=f"{prefix}_roll_rate",
                       comment=f"{what} roll rate, positive right side down"),
            SignalSpec("GyroZ", 23, 16, 0.0001, offset=-3.2768, unit="rad/s", channel=f"{prefix}_yaw_rate",
                       comment=f"{what} yaw rate, positive turning left"),
        ), comment=f"Semi{what.lower()} IMU rates (x forward, y left, z up)"
            if prefix == "trailer" else f"{what} IMU rates (x forward, y left, z up)"),
    )


_AXLE_WORDS = {"f": "front", "m": "middle", "r": "rear"}


def _axle_words(letters: list[str]) -> str:
    return " and ".join(_AXLE_WORDS.get(x, x) for x in letters) + " axle"


def _wheel_messages(unit: int, letters: list[str]) -> tuple[MessageSpec, ...]:
    """Wheel-speed frames of one unit (1-based), two axles per frame, J1939 proprietary B at 50 Hz.

    Unit 1: the tractor's brake controller (SA 0x0B, little endian); unit 2: the trailer EBS
    (SA 0xC8, big endian); unit 3: the second trailer's EBS (SA 0xC9, big endian).
    """
    chunks = [letters[k:k + 2] for k in range(0, len(letters), 2)]
    out = []
    for k, chunk in enumerate(chunks):
        sigs = []
        for n, letter in enumerate(chunk):
            for side_i, side in enumerate("lr"):
                slot = 2 * n + side_i
                start = 16 * slot if unit == 1 else 7 + 16 * slot
                sigs.append(SignalSpec(f"WheelSpeed{letter.upper()}{side.upper()}", start, 16, 0.05, unit="rpm",
                                       channel=f"wheel_speed_{unit}{letter}{side}"))
        if unit == 1:
            name = "WheelSpeedsTractor" if k == 0 else f"WheelSpeedsTractor{k + 1}"
            frame_id = 0x18FF200B + 0x300 * k
            comment = ("Tractor wheel speeds (proprietary B, SA 0x0B)" if len(chunks) == 1
                       else f"Tractor wheel speeds, {_axle_words(chunk)} (proprietary B, SA 0x0B)")
            out.append(MessageSpec(name, frame_id, True, "little_endian", 2, round(0.0037 + 0.0001 * k, 6),
                                   "TractorEBS", tuple(sigs), comment=comment))
        else:
            label = "Trailer" if unit == 2 else "Trailer2"
            sa = 0xC8 if unit == 2 else 0xC9
            frame_id = (0x18FF2100 if unit == 2 else 0x18FF2800) + 0x100 * k + sa
            offset = (0.0041 if unit == 2 else 0.0049) + 0.0002 * k
            out.append(MessageSpec(f"{label}WheelSpeeds{k + 1}", frame_id, True, "big_endian", 2, round(offset, 6),
                                   f"{label}EBS", tuple(sigs),
                                   comment=f"{label} wheel speeds, {_axle_words(chunk)} (SA 0x{sa:X})"))
    return tuple(out)


_CCVS1 = MessageSpec("CCVS1", 0x18FEF100, True, "little_endian", 10, 0.0060, "EMS", (
        SignalSpec("WheelBasedVehicleSpeed", 8, 16, 1.0 / 256.0, unit="km/h", derived="wheel_based_speed_kmh",
                   comment="J1939 SPN 84"),
    ), comment="J1939 cruise control / vehicle speed (PGN 65265)")


def _wheel_letters(channels: set[str] | frozenset[str], unit: int) -> list[str]:
    """Axle letters of unit ``unit`` (1-based) with wheel-speed channels, front to back."""
    found = {m.group(1)[1] for c in channels if (m := WHEEL_SPEED_PATTERN.fullmatch(c)) and m.group(1)[0] == str(unit)}
    # filters.vehicle.axle_letters: one to three axles f, m, r; more a, b, c, ...
    order = "fmr" if found <= set("fmr") else "abcdefgh"
    return [x for x in order if x in found]


def messages_for(channels) -> tuple[MessageSpec, ...]:
    """The frames of a vehicle whose sensors are ``channels`` (canonical names): the INS, steering
    sensor, one IMU per towed unit, wheel speeds of every axle, CCVS1. Signals of channels the
    vehicle has not (a planar unit's roll rate) are left out of their frame; frames left empty go.
    For the paper vehicle this is :data:`MESSAGES`."""
    channels = set(channels)
    specs: list[MessageSpec] = list(_INS_AND_STEERING)
    specs += _imu_messages("trailer", 0x611, 0.0023, "TrailerIMU", "Trailer")
    specs += _imu_messages("trailer2", 0x621, 0.0027, "Trailer2IMU", "Trailer2")
    for unit in (1, 2, 3):
        specs += _wheel_messages(unit, _wheel_letters(channels, unit))
    out = []
    for spec in specs:
        kept = tuple(sg for sg in spec.signals if sg.channel is None or sg.channel in channels)
        if any(sg.channel is not None for sg in kept):
            out.append(spec if kept == spec.signals else replace(spec, signals=kept))
    # paper order: INS, steering, trailer IMU, wheel speeds (tractor, trailer), then the rest
    out.append(_CCVS1)
    return tuple(out)


# The paper vehicle's sensors (the two-unit tractor-semitrailer of examples/vehicle.toml)
PAPER_CHANNELS: frozenset[str] = frozenset(("speed", "lateral_speed", "steer", *MEASUREMENT_CHANNELS,
                                            *ALL_WHEEL_SPEED_CHANNELS))
MESSAGES: tuple[MessageSpec, ...] = messages_for(PAPER_CHANNELS)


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


def build_database(messages: tuple[MessageSpec, ...] = MESSAGES) -> Database:
    """The simulated vehicle's CAN database (a cantools ``Database``, DBC-ready) of ``messages``."""
    out = []
    for spec in messages:
        out.append(Message(
            frame_id=spec.frame_id,
            name=spec.name,
            length=8,
            signals=[_signal(s, spec.byte_order) for s in spec.signals],
            is_extended_frame=spec.extended,
            senders=[spec.sender],
            cycle_time=int(round(spec.every * 10)),
            comment=spec.comment,
        ))
    return Database(messages=out)


def database_text(messages: tuple[MessageSpec, ...] = MESSAGES) -> str:
    """The DBC file text (deterministic)."""
    return build_database(messages).as_dbc_string()


def load_database_text(text: str) -> Database:
    """Parse DBC text back (the writer encodes with what it wrote, not with what it meant)."""
    return cantools.database.load_string(text, database_format="dbc")


def can_layout(messages: tuple[MessageSpec, ...] = MESSAGES) -> LogLayout:
    """Where each canonical channel is in the CAN log, and how to bring it back to SI / ISO.

    ``message`` is given for every signal of a frame whose signal names repeat elsewhere (the
    wheel speeds) and for the INS rates, as a test engineer would write it.
    """
    names = Counter(s.name for m in messages for s in m.signals)
    channels: dict[str, LoggedChannel] = {}
    for msg in messages:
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
