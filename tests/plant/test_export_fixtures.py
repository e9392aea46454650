"""A ``SimulatedRun``-shaped run from simple sines, and an independent reader of the channel map.

A plain helper module for the export tests (no tests of its own; a conftest.py here would clash
with ``tests/conftest.py`` under rootdir imports). The reader below deliberately does not use
``plant.export_layout``: it applies the channel map's unit, scale and invert from the written
``sideslip.toml`` with its own unit table, so a wrong factor or sign in the exporter shows up.
"""

from __future__ import annotations

import json
import math
import tomllib
from datetime import datetime, timezone
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import can
import cantools
import numpy as np
from mcap.reader import make_reader

from filters.layout import WHEEL_SPEED_PATTERN

# The channel map's units, written out independently of plant.export_layout.
UNITS_TO_SI = {"m/s": 1.0, "km/h": 1000.0 / 3600.0, "mph": 1609.344 / 3600.0, "rad": 1.0, "deg": math.pi / 180,
               "rad/s": 1.0, "deg/s": math.pi / 180, "rpm": math.pi / 30, "m/s^2": 1.0, "g": 9.80665}

# Nominal stiffnesses for runs built before the plant exists, N/rad (1f, 1r, 2f, 2m, 2r).
FAKE_STIFFNESS = (4.1e5, 7.6e5, 4.4e5, 4.4e5, 4.4e5)


@dataclass
class FakeRun:
    scenario: Any
    vehicle: Any
    time_s: np.ndarray
    sensors: dict[str, np.ndarray]
    truth: dict[str, np.ndarray] = field(default_factory=dict)


def fake_run(vehicle, *, duration_s: float = 4.0, rate_hz: float = 100.0, dropouts: bool = True) -> FakeRun:
    """Sine signals of realistic size on every channel the vehicle's layout has; a few dropped samples (NaN)."""
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    w = 2 * math.pi * 0.5
    sensors: dict[str, np.ndarray] = {}
    lay = vehicle.layout
    names = ("speed", "lateral_speed", "steer", *lay.measurement_channels,
             *(c for tag in lay.axle_tags for c in lay.wheel_speed_channels[tag]))
    for i, name in enumerate(names):
        phase = 0.7 * i
        if name == "speed":
            sensors[name] = 24.4 - 0.8 * t + 0.05 * np.sin(w * t + phase)
        elif WHEEL_SPEED_PATTERN.fullmatch(name):
            sensors[name] = (24.4 - 0.8 * t) / 0.51 * (1 + 0.01 * np.sin(w * t + phase))
        elif name == "steer":
            sensors[name] = math.radians(1.5) * np.sin(w * t)
        elif name.endswith("lat_accel"):
            sensors[name] = 2.5 * np.sin(w * t + phase)
        elif name == "lateral_speed":
            sensors[name] = -0.4 * np.sin(w * t + phase)
        else:
            sensors[name] = 0.12 * np.sin(w * t + phase)
    if dropouts:  # needs at least 1 s of samples
        n = len(t)
        sensors["tractor_yaw_rate"][[37, 38, n * 5 // 8]] = np.nan
        if "wheel_speed_2rl" in sensors:
            sensors["wheel_speed_2rl"][[10, 11]] = np.nan
        if "trailer_lat_accel" in sensors:
            sensors["trailer_lat_accel"][n // 2] = np.nan
    scenario = SimpleNamespace(kind="lane_change", speed_kmh=88.0, mu=0.2, braking="none",
                               name="Lane change (low mu)", group="Constant speed", duration_s=duration_s)
    truth = {"beta1": 0.01 * np.sin(w * t), "r1": sensors["tractor_yaw_rate"].copy(), "mu": np.float64(0.2)}
    return FakeRun(scenario, vehicle, t, sensors, truth)


def channel_map(config_path: Path) -> dict[str, dict[str, Any]]:
    with open(config_path, "rb") as fh:
        return tomllib.load(fh)["channels"]


def to_si(entry: dict[str, Any], logged: np.ndarray) -> np.ndarray:
    """What a channel-map entry makes of logged values: unit, then scale, then invert."""
    value = np.asarray(logged, dtype=float) * UNITS_TO_SI[entry["unit"]] * entry.get("scale", 1.0)
    return -value if entry.get("invert", False) else value


def sample_index(stamps_s: np.ndarray, start_s: float, rate_hz: float) -> np.ndarray:
    """The plant sample each logged value was taken at: stamps carry a bus latency < 1/rate_hz."""
    return np.floor((np.asarray(stamps_s, dtype=float) - start_s) * rate_hz + 1e-3).astype(int)


def asc_start_utc(path: Path) -> float:
    """The ``Begin Triggerblock`` date of an ASC file read as UTC (the exporter writes UTC), s."""
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("Begin Triggerblock"):
                text = line.split(None, 2)[2].strip()          # e.g. "Tue Jun 16 09:30:00.0 2026"
                day, rest = text.split(" ", 1)
                stamp = datetime.strptime(rest, "%b %d %H:%M:%S.%f %Y").replace(tzinfo=timezone.utc)
                return stamp.timestamp()
    raise AssertionError(f"{path} has no Begin Triggerblock line")


def read_can_frames(path: Path) -> list[can.Message]:
    """Every frame of a BLF or ASC log, absolute timestamps (ASC: from its header date in UTC)."""
    if path.suffix == ".blf":
        return list(can.BLFReader(str(path)))
    start = asc_start_utc(path)
    frames = list(can.ASCReader(str(path), relative_timestamp=True))
    for f in frames:
        f.timestamp += start
    return frames


def decode_can(log: Path, dbc: Path, config: Path) -> dict[str, tuple[np.ndarray, np.ndarray, float, str]]:
    """canonical -> (timestamps, SI values, SI size of one LSB, message) from the log, DBC and channel map."""
    db = cantools.database.load_file(str(dbc))
    frames = read_can_frames(log)
    out = {}
    for name, entry in channel_map(config).items():
        if "message" in entry:
            message = db.get_message_by_name(entry["message"])
        else:
            owners = [m for m in db.messages if entry["signal"] in m.signal_tree]
            if len(owners) != 1:
                raise AssertionError(f"{entry['signal']} is in {len(owners)} messages but the map names none")
            message = owners[0]
        signal = message.get_signal_by_name(entry["signal"])
        stamps, values = [], []
        for f in frames:
            if f.arbitration_id == message.frame_id and f.is_extended_id == message.is_extended_frame:
                stamps.append(f.timestamp)
                values.append(message.decode(f.data)[entry["signal"]])
        lsb = abs(to_si(entry, np.array([signal.scale]))[0])
        out[name] = (np.array(stamps), to_si(entry, np.array(values)), lsb, message.name)
    return out


def mcap_field(message: dict, path: str):
    for part in path.split("."):
        message = message[part]
    return message


def read_mcap(path: Path) -> dict[str, list[tuple[int, dict]]]:
    """topic -> [(log_time_ns, decoded JSON)], checking encodings and that stamp == log_time == publish_time."""
    out: dict[str, list[tuple[int, dict]]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            json.loads(schema.data)  # the schema is JSON
            decoded = json.loads(message.data)
            stamp = decoded["header"]["stamp"]
            assert stamp["sec"] * 1_000_000_000 + stamp["nanosec"] == message.log_time == message.publish_time
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def decode_mcap(log: Path, config: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """canonical -> (timestamps s, SI values) from an MCAP log and the channel map."""
    topics = read_mcap(log)
    out = {}
    for name, entry in channel_map(config).items():
        msgs = topics[entry["topic"]]
        stamps = np.array([t for t, _ in msgs]) * 1e-9
        out[name] = (stamps, to_si(entry, np.array([mcap_field(m, entry["field"]) for _, m in msgs])))
    return out
