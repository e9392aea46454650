"""MCAP logs of a simulated run: JSON messages (schema encoding ``jsonschema``), one topic per sensor.

The topics look like a ROS-style data logger's on the same vehicle as ``plant.dbc``:

- ``/ins/velocity`` from the RT3000-style INS in its own frame (x forward, y right, z down):
  ``velocity.forward`` in km/h, ``velocity.lateral`` in m/s positive right (inverted by the map);
- ``/tractor/imu`` and ``/trailer/imu`` (``sensor_msgs/Imu``-like, x forward, y left, z up):
  ``angular_velocity.{x,z}`` (the tractor's in deg/s, the trailer's in rad/s) and
  ``linear_acceleration.y`` in m/s^2;
- ``/steering``: ``steering_wheel_angle`` in deg (``scale = 1 / STEERING_RATIO`` gives the road
  wheel) and a rolling ``counter``;
- ``/tractor/wheel_speeds``, ``/trailer/wheel_speeds`` at 50 Hz: ``rpm.fl`` ... ``rpm.rr``.

Every message has a ``header`` (``stamp.sec``/``stamp.nanosec``, ``frame_id``); ``log_time`` and
``publish_time`` are that stamp in ns since the Unix epoch. A message whose fields include a
dropped sample (NaN) is not written.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from mcap.writer import Writer

from filters.layout import (ALL_WHEEL_SPEED_CHANNELS, MEASUREMENT_CHANNELS, UNIT_CHANNEL_PREFIXES,
                            WHEEL_SPEED_PATTERN)
from plant.export_files import atomic_path
from plant.export_layout import STEERING_RATIO, LoggedChannel, LogLayout


@dataclass(frozen=True)
class FieldSpec:
    path: str                 # dotted path in the decoded JSON message
    channel: str | None       # canonical channel, or None for the derived counter
    unit: str = ""
    scale: float = 1.0
    invert: bool = False


@dataclass(frozen=True)
class TopicSpec:
    topic: str
    schema_name: str
    frame_id: str
    every: int                # one message every ``every``-th sensor sample
    offset_s: float           # latency after the sample instant, s
    fields: tuple[FieldSpec, ...]
    description: str


def _imu(prefix: str, label: str, deg: bool, what: str) -> TopicSpec:
    unit = "deg/s" if deg else "rad/s"
    return TopicSpec(f"/{prefix}/imu", f"sideslip_sim/{label}Imu", f"{prefix}_imu", 1,
                     {"tractor": 0.0004, "trailer": 0.0023, "trailer2": 0.0027}[prefix], (
        FieldSpec("angular_velocity.x", f"{prefix}_roll_rate", unit),
        FieldSpec("angular_velocity.z", f"{prefix}_yaw_rate", unit),
        FieldSpec("linear_acceleration.y", f"{prefix}_lat_accel", "m/s^2"),
    ), f"{what} IMU at its CoG, x forward, y left, z up; rates in {unit}, specific force in m/s^2")


def _wheels(unit: int, channels) -> TopicSpec:
    prefix = UNIT_CHANNEL_PREFIXES[unit - 1]
    label = {1: "Tractor", 2: "Trailer", 3: "Trailer2"}[unit]
    what = {1: "Tractor", 2: "Semitrailer", 3: "Second trailer"}[unit]
    wheels = [m.group(1)[1] + m.group(2) for c in sorted(channels, key=_wheel_order)
              if (m := WHEEL_SPEED_PATTERN.fullmatch(c)) and m.group(1)[0] == str(unit)]
    return TopicSpec(f"/{prefix}/wheel_speeds", f"sideslip_sim/{label}WheelSpeeds", prefix, 2,
                     {1: 0.0037, 2: 0.0041, 3: 0.0045}[unit],
                     tuple(FieldSpec(f"rpm.{w}", f"wheel_speed_{unit}{w}", "rpm") for w in wheels),
                     f"{what} wheel speeds in rpm")


def _wheel_order(channel: str) -> tuple[int, int]:
    m = WHEEL_SPEED_PATTERN.fullmatch(channel)
    if m is None:
        return (99, 0)
    letter = m.group(1)[1]
    return ("fmrabcdefgh".index(letter), m.group(2) == "r")


def topics_for(channels) -> tuple[TopicSpec, ...]:
    """The topics of a vehicle whose sensors are ``channels``: fields of channels it has not (a
    planar unit's roll rate) are left out, topics left empty go. The paper vehicle's: :data:`TOPICS`."""
    channels = set(channels)
    specs = (
        TopicSpec("/ins/velocity", "sideslip_sim/InsVelocity", "ins_frd", 1, 0.0000, (
            FieldSpec("velocity.forward", "speed", "km/h"),
            FieldSpec("velocity.lateral", "lateral_speed", "m/s", invert=True),
        ), "INS velocity at the INS, frame x forward, y right, z down; forward in km/h, lateral in m/s"),
        _imu("tractor", "Tractor", True, "Tractor"),
        TopicSpec("/steering", "sideslip_sim/Steering", "steering_column", 1, 0.0011, (
            FieldSpec("steering_wheel_angle", "steer", "deg", scale=1.0 / STEERING_RATIO),
            FieldSpec("counter", None),
        ), f"Steering-wheel angle in deg, positive counter-clockwise (road wheel = / {STEERING_RATIO:g})"),
        _imu("trailer", "Trailer", False, "Semitrailer"),
        _wheels(1, channels),
        _wheels(2, channels),
        _imu("trailer2", "Trailer2", False, "Second trailer"),
        _wheels(3, channels),
    )
    out = []
    for spec in specs:
        kept = tuple(f for f in spec.fields if f.channel is None or f.channel in channels)
        if any(f.channel is not None for f in kept):
            out.append(spec if kept == spec.fields else replace(spec, fields=kept))
    return tuple(out)


PAPER_CHANNELS: frozenset[str] = frozenset(("speed", "lateral_speed", "steer", *MEASUREMENT_CHANNELS,
                                            *ALL_WHEEL_SPEED_CHANNELS))
TOPICS: tuple[TopicSpec, ...] = topics_for(PAPER_CHANNELS)

COUNTER_MODULUS = 256


def mcap_layout(sensors=None) -> LogLayout:
    """Where each canonical channel is in the MCAP log of a vehicle with ``sensors`` (default: the
    paper vehicle's), and how to bring it back to SI / ISO."""
    channels: dict[str, LoggedChannel] = {}
    for topic in (TOPICS if sensors is None else topics_for(sensors)):
        for f in topic.fields:
            if f.channel is not None:
                channels[f.channel] = LoggedChannel(f.channel, f.unit, (("topic", topic.topic), ("field", f.path)),
                                                    scale=f.scale, invert=f.invert)
    return LogLayout("mcap", channels)


def _schema(topic: TopicSpec) -> dict[str, Any]:
    """A JSON schema (draft 2020-12) of the topic's messages."""
    header = {
        "type": "object",
        "properties": {
            "stamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}}},
            "frame_id": {"type": "string"},
        },
    }
    root: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": topic.schema_name,
                            "description": topic.description, "type": "object",
                            "properties": {"header": header}}
    for f in topic.fields:
        node = root
        *parents, leaf = f.path.split(".")
        for part in parents:
            node = node["properties"].setdefault(part, {"type": "object", "properties": {}})
        if f.channel is None:
            node["properties"][leaf] = {"type": "integer", "description": f"rolling counter 0..{COUNTER_MODULUS - 1}"}
        else:
            node["properties"][leaf] = {"type": "number", "description": f.unit}
    return root


def _set(message: dict[str, Any], path: str, value: Any) -> None:
    *parents, leaf = path.split(".")
    for part in parents:
        message = message.setdefault(part, {})
    message[leaf] = value


def mcap_messages(time_s: np.ndarray, sensors: Mapping[str, np.ndarray],
                  start_unix_s: float) -> tuple[list[tuple[int, str, dict[str, Any]]], set[str], dict[str, int]]:
    """``(log_time_ns, topic, message)`` sorted by time, the channels written, dropped messages per topic.

    ``time_s`` (N,) is the sensor time in s and ``sensors`` the canonical channels (SI / ISO, (N,)).
    A topic whose channels are not all in ``sensors`` is left out.
    """
    topics = topics_for(sensors)
    layout = mcap_layout(sensors)
    time_s = np.asarray(time_s, dtype=float)
    t_rel = time_s - time_s[0]
    start_ns = int(round(start_unix_s * 1e9))
    out: list[tuple[int, str, dict[str, Any]]] = []
    written: set[str] = set()
    dropped: dict[str, int] = {}
    for topic in topics:
        channels = [f.channel for f in topic.fields if f.channel is not None]
        if any(c not in sensors for c in channels):
            continue
        written.update(channels)
        idx = np.arange(0, len(time_s), topic.every)
        columns = {c: layout.channels[c].to_log(np.asarray(sensors[c])[idx]) for c in channels}
        lost = np.zeros(len(idx), dtype=bool)
        for col in columns.values():
            lost |= ~np.isfinite(col)
        dropped[topic.topic] = int(lost.sum())
        stamps_ns = start_ns + np.round((t_rel[idx] + topic.offset_s) * 1e9).astype(np.int64)
        for k in np.flatnonzero(~lost):
            ns = int(stamps_ns[k])
            msg: dict[str, Any] = {"header": {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
                                              "frame_id": topic.frame_id}}
            for f in topic.fields:
                value = int(k % COUNTER_MODULUS) if f.channel is None else float(columns[f.channel][k])
                _set(msg, f.path, value)
            out.append((ns, topic.topic, msg))
    out.sort(key=lambda item: item[0])
    return out, written, dropped


def write_mcap(path: Path, messages: list[tuple[int, str, dict[str, Any]]],
               topics: tuple[TopicSpec, ...] = TOPICS) -> Path:
    """Write the messages of :func:`mcap_messages` to an MCAP file atomically (zstd chunks);
    ``topics``: the run's (``topics_for(run.sensors)``)."""
    by_topic = {t.topic: t for t in topics}
    with atomic_path(path) as tmp, tmp.open("wb") as fh:
        writer = Writer(fh)
        writer.start(profile="", library="sideslip-cli plant.export")
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        for topic in topics:
            if not any(m[1] == topic.topic for m in messages):
                continue
            if topic.schema_name not in schema_ids:
                schema_ids[topic.schema_name] = writer.register_schema(
                    name=topic.schema_name, encoding="jsonschema",
                    data=json.dumps(_schema(topic), sort_keys=True).encode())
            channel_ids[topic.topic] = writer.register_channel(
                topic=topic.topic, message_encoding="json", schema_id=schema_ids[topic.schema_name],
                metadata={"frame_id": by_topic[topic.topic].frame_id})
        sequence = dict.fromkeys(channel_ids, 0)
        for ns, topic_name, msg in messages:
            writer.add_message(channel_ids[topic_name], log_time=ns, publish_time=ns,
                               data=json.dumps(msg, separators=(",", ":")).encode(),
                               sequence=sequence[topic_name])
            sequence[topic_name] += 1
        writer.finish()
    return Path(path)
