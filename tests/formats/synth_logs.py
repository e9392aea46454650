"""Synthetic logs with a known truth, written in every supported format (test helper).

Four channels over 6 s, stored the way loggers store them (km/h, deg, deg/s, g; steer with the
opposite sign), so that importing each file must reproduce the same SI / ISO 8855 truth:

* ``speed``   10 + 5 sin(2 pi 0.2 t) m/s, logged at 50 Hz in km/h (0.01 km/h per bit)
* ``steer``   0.03 sin(2 pi 0.5 t) rad, logged at 50 Hz in deg with the sign flipped
* ``tractor_yaw_rate``  0.1 sin(2 pi 0.7 t) rad/s, at 100 Hz in deg/s
* ``tractor_lat_accel`` 2 sin(2 pi 0.3 t) m/s^2, at 100 Hz in g
The yaw-rate / acceleration message has no samples from GAP[0] to GAP[1] (a 1 s gap).
CAN: 0x100 (standard id, little-endian signals) and a J1939 message whose DBC id has source
address 0xFE while the log sends it from 0x21 (must match by PGN), big-endian signed signals.
"""

from __future__ import annotations

import gzip
import json
import math
import shutil
from pathlib import Path

import numpy as np

START_UNIX_S = 1_700_000_000.25
DURATION_S = 6.0
GAP = (2.0, 3.0)
G = 9.80665

DBC = """VERSION ""

NS_ :

BS_:

BU_: LOGGER

BO_ 256 VEH: 8 LOGGER
 SG_ VelForward : 0|16@1+ (0.01,0) [0|655.35] "km/h" Vector__XXX
 SG_ RoadWheelAngle : 16|16@1- (0.001,0) [-32|32] "deg" Vector__XXX
 SG_ Flag : 32|1@1+ (1,0) [0|1] "" Vector__XXX

BO_ 2566852862 RATES: 8 LOGGER
 SG_ AngRateZ : 7|16@0- (0.01,0) [-300|300] "deg/s" Vector__XXX
 SG_ AccelLateral : 23|16@0- (0.0001,0) [-3|3] "g" Vector__XXX
 SG_ Spare : 39|8@0+ (1,0) [0|250] "" Vector__XXX

BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","J1939PG";
BA_DEF_DEF_  "VFrameFormat" "StandardCAN";
BA_ "VFrameFormat" BO_ 2566852862 3;
"""
RATES_ID_IN_LOG = 0x18FF1021  # PGN 0xFF10 from source address 0x21 (the DBC says 0xFE)

CONFIG_CAN = """databases = ["synth.dbc"]
[channels]
speed = { signal = "VelForward", unit = "km/h" }
steer = { message = "VEH", signal = "RoadWheelAngle", unit = "deg", invert = true }
tractor_yaw_rate = { signal = "AngRateZ", unit = "deg/s" }
tractor_lat_accel = { signal = "AccelLateral", unit = "g" }
"""
CONFIG_MCAP = """[channels]
speed = { topic = "/vehicle", field = "speed_kmh", unit = "km/h" }
steer = { topic = "/vehicle", field = "steer.road_wheel_deg", unit = "deg", invert = true }
tractor_yaw_rate = { topic = "/imu", field = "rates[2]", unit = "deg/s" }
tractor_lat_accel = { topic = "/imu", field = "accel.y", unit = "g" }
"""
CONFIG_TABLE = """[channels]
speed = { column = "VelForward", unit = "km/h" }
steer = { column = "RoadWheelAngle", unit = "deg", invert = true }
tractor_yaw_rate = { column = "AngRateZ", unit = "deg/s" }
tractor_lat_accel = { column = "AccelLateral", unit = "g" }
"""


def truth(t: np.ndarray) -> dict[str, np.ndarray]:
    """SI / ISO 8855 values at ``t`` (s from the start)."""
    return {
        "speed": 10.0 + 5.0 * np.sin(2 * np.pi * 0.2 * t),
        "steer": 0.03 * np.sin(2 * np.pi * 0.5 * t),
        "tractor_yaw_rate": 0.1 * np.sin(2 * np.pi * 0.7 * t),
        "tractor_lat_accel": 2.0 * np.sin(2 * np.pi * 0.3 * t),
    }


# quantisation of the CAN encoding in SI units (tolerances of the comparisons)
TOLERANCE = {"speed": 0.01 / 3.6, "steer": math.radians(0.001), "tractor_yaw_rate": math.radians(0.01),
             "tractor_lat_accel": 0.0001 * G}


def samples(duration_s: float = DURATION_S):
    """(t_veh (50 Hz), t_rates (100 Hz, with the gap)) in s from the start."""
    t_veh = np.arange(0, duration_s + 1e-9, 0.02)
    t_rates = np.arange(0.005, duration_s, 0.01)
    t_rates = t_rates[(t_rates < GAP[0]) | (t_rates > GAP[1])]
    return t_veh, t_rates


def logged_values(t_veh, t_rates):
    """Values in log units (km/h, deg with flipped sign, deg/s, g)."""
    tv, tr = truth(t_veh), truth(t_rates)
    return {
        "VelForward": tv["speed"] * 3.6,
        "RoadWheelAngle": -np.degrees(tv["steer"]),
        "AngRateZ": np.degrees(tr["tractor_yaw_rate"]),
        "AccelLateral": tr["tractor_lat_accel"] / G,
    }


def can_messages(duration_s: float = DURATION_S):
    import can
    import cantools

    db = cantools.database.load_string(DBC, "dbc", strict=False)
    veh, rates = db.get_message_by_name("VEH"), db.get_message_by_name("RATES")
    t_veh, t_rates = samples(duration_s)
    vals = logged_values(t_veh, t_rates)
    out = []
    for i, t in enumerate(t_veh):
        data = veh.encode({"VelForward": vals["VelForward"][i], "RoadWheelAngle": vals["RoadWheelAngle"][i],
                           "Flag": i % 2})
        out.append(can.Message(timestamp=float(START_UNIX_S + t), arbitration_id=0x100, is_extended_id=False, data=data,
                               channel=0))
    for i, t in enumerate(t_rates):
        data = rates.encode({"AngRateZ": vals["AngRateZ"][i], "AccelLateral": vals["AccelLateral"][i],
                             "Spare": 0})
        out.append(can.Message(timestamp=float(START_UNIX_S + t), arbitration_id=RATES_ID_IN_LOG, is_extended_id=True,
                               data=data, channel=0))
    # an error frame and a frame nobody knows, to be skipped and counted
    out.append(can.Message(timestamp=START_UNIX_S + 1.0001, is_error_frame=True, arbitration_id=0, channel=0))
    out.append(can.Message(timestamp=START_UNIX_S + 1.0002, arbitration_id=0x7FF, data=b"\x01\x02", channel=0))
    out.sort(key=lambda m: m.timestamp)
    return out


CAN_FORMATS = ("blf", "blf.gz", "asc", "asc.gz", "log", "trc", "csv", "mf4")


def write_can(folder: Path, fmt: str, duration_s: float = DURATION_S) -> Path:
    import can

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "synth.dbc").write_text(DBC)
    (folder / "sideslip.toml").write_text(CONFIG_CAN)
    base = fmt.removesuffix(".gz")
    path = folder / f"synth.{base}"
    messages = can_messages(duration_s)
    if base == "mf4":
        messages = [m for m in messages if not m.is_error_frame]
    writer_cls = {"blf": can.BLFWriter, "asc": can.ASCWriter, "log": can.CanutilsLogWriter, "trc": can.TRCWriter,
                  "csv": can.CSVWriter, "mf4": can.MF4Writer}[base]
    writer = writer_cls(str(path))
    for m in messages:
        writer.on_message_received(m)
    writer.stop()
    if fmt.endswith(".gz"):
        gz = folder / f"synth.{fmt}"
        with open(path, "rb") as src, gzip.open(gz, "wb") as dst:
            shutil.copyfileobj(src, dst)
        path.unlink()
        return gz
    return path


def write_mcap(folder: Path, duration_s: float = DURATION_S) -> Path:
    from mcap.writer import Writer

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sideslip.toml").write_text(CONFIG_MCAP)
    path = folder / "synth.mcap"
    t_veh, t_rates = samples(duration_s)
    vals = logged_values(t_veh, t_rates)
    events = [(t, "veh", i) for i, t in enumerate(t_veh)] + [(t, "imu", i) for i, t in enumerate(t_rates)]
    events.sort()
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="sideslip tests")
        schema = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        ch_veh = w.register_channel(topic="/vehicle", message_encoding="json", schema_id=schema)
        ch_imu = w.register_channel(topic="/imu", message_encoding="json", schema_id=schema)
        for t, kind, i in events:
            ns = int(round((START_UNIX_S + t) * 1e9))
            if kind == "veh":
                body = {"speed_kmh": vals["VelForward"][i], "steer": {"road_wheel_deg": vals["RoadWheelAngle"][i]}}
                w.add_message(ch_veh, log_time=ns, publish_time=ns, data=json.dumps(body).encode())
            else:
                body = {"rates": [0.0, 0.0, vals["AngRateZ"][i]], "accel": {"x": 0.0, "y": vals["AccelLateral"][i]}}
                w.add_message(ch_imu, log_time=ns, publish_time=ns, data=json.dumps(body).encode())
        w.finish()
    return path


def table_frame(duration_s: float = DURATION_S):
    import pandas as pd

    t = np.round(np.arange(0, duration_s + 1e-9, 0.01), 6)
    tv = truth(t)
    frame = pd.DataFrame({
        "time": START_UNIX_S + t,
        "VelForward": tv["speed"] * 3.6,
        "RoadWheelAngle": -np.degrees(tv["steer"]),
        "AngRateZ": np.degrees(tv["tractor_yaw_rate"]),
        "AccelLateral": tv["tractor_lat_accel"] / G,
    })
    in_gap = (t > GAP[0]) & (t < GAP[1])
    frame.loc[in_gap, ["AngRateZ", "AccelLateral"]] = np.nan
    return frame


def write_table(folder: Path, fmt: str, duration_s: float = DURATION_S) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sideslip.toml").write_text(CONFIG_TABLE)
    frame = table_frame(duration_s)
    path = folder / f"synth.{fmt}"
    if fmt == "csv":
        frame.to_csv(path, index=False, float_format="%.9f")
    else:
        frame.to_parquet(path, index=False)
    return path


ALL_FORMATS = CAN_FORMATS + ("mcap", "table.csv", "table.parquet")


def write(folder: Path, fmt: str, duration_s: float = DURATION_S) -> Path:
    """The synthetic log in format ``fmt`` (one of ALL_FORMATS), ``duration_s`` long, with its config."""
    if fmt == "mcap":
        return write_mcap(folder, duration_s)
    if fmt.startswith("table."):
        return write_table(folder, fmt.split(".", 1)[1], duration_s)
    return write_can(folder, fmt, duration_s)
