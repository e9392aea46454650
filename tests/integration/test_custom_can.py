"""A BLF from another logger, written here with python-can + cantools: CAN FD, IEEE floats in mph and g,
a yaw rate z down undone by a negative DBC factor, a multiplexed steering-wheel angle, J1939 wheel
speeds in km/h on a 29-bit id, two CAN channels. The result must be the SI table's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from filters.layout import OBSERVERS

from .conftest import run_pipeline, si_sources, write_table_log

DBC = """VERSION ""
NS_ :
BS_:
BU_: INS EPS ABS
BO_ 1280 InsFd: 64 INS
 SG_ VelFwd : 0|32@1- (1,0) [-1000|1000] "mph" Vector__XXX
 SG_ VelLat : 32|32@1- (1,0) [-1000|1000] "mph" Vector__XXX
 SG_ AccLat : 64|32@1- (1,0) [-100|100] "g" Vector__XXX
 SG_ RollRate : 96|32@1- (1,0) [-100|100] "deg/s" Vector__XXX
BO_ 1281 InsRate: 8 INS
 SG_ YawRateZDown : 0|16@1- (-0.0001,0) [-3|3] "rad/s" Vector__XXX
BO_ 512 SteerMux: 8 EPS
 SG_ Page M : 0|8@1+ (1,0) [0|255] "" Vector__XXX
 SG_ SWA m0 : 15|16@0- (0.1,0) [-3000|3000] "deg" Vector__XXX
 SG_ SWRate m1 : 15|16@0- (1,0) [-3000|3000] "deg/s" Vector__XXX
BO_ 2566831883 WheelsTractor: 8 ABS
 SG_ FL : 0|16@1+ (0.00390625,0) [0|250] "km/h" Vector__XXX
 SG_ FR : 16|16@1+ (0.00390625,0) [0|250] "km/h" Vector__XXX
 SG_ RL : 32|16@1+ (0.00390625,0) [0|250] "km/h" Vector__XXX
 SG_ RR : 48|16@1+ (0.00390625,0) [0|250] "km/h" Vector__XXX
SIG_VALTYPE_ 1280 VelFwd : 1;
SIG_VALTYPE_ 1280 VelLat : 1;
SIG_VALTYPE_ 1280 AccLat : 1;
SIG_VALTYPE_ 1280 RollRate : 1;
"""

MAP = """[channels]
speed = { signal = "VelFwd", unit = "mph" }
lateral_speed = { signal = "VelLat", unit = "mph", invert = true }
tractor_lat_accel = { signal = "AccLat", unit = "g", invert = true }
tractor_roll_rate = { signal = "RollRate", unit = "deg/s" }
tractor_yaw_rate = { signal = "YawRateZDown", unit = "rad/s" }
steer = { message = "SteerMux", signal = "SWA", unit = "deg", scale = 0.05 }
wheel_speed_1fl = { signal = "FL", unit = "km/h" }
wheel_speed_1fr = { signal = "FR", unit = "km/h" }
wheel_speed_1rl = { signal = "RL", unit = "km/h" }
wheel_speed_1rr = { signal = "RR", unit = "km/h" }
"""
USED = ("speed", "lateral_speed", "steer", "tractor_lat_accel", "tractor_yaw_rate", "tractor_roll_rate",
        "wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_1rl", "wheel_speed_1rr")
MPH_M_S = 0.44704
G = 9.80665


def _write_blf(path, run, start_unix_s=1_781_602_200.0):
    import can
    import cantools

    db = cantools.database.load_string(DBC, strict=False)
    s, radius = run.sensors, run.vehicle.tyre.rolling_radius
    ins, rate, steer, wheels = (db.get_message_by_name(n) for n in ("InsFd", "InsRate", "SteerMux", "WheelsTractor"))
    frames = []
    for k, t in enumerate(run.time_s):
        ts = start_unix_s + t
        frames.append(can.Message(timestamp=ts, arbitration_id=ins.frame_id, is_extended_id=False, is_fd=True, channel=2, data=ins.encode({
            "VelFwd": s["speed"][k] / MPH_M_S, "VelLat": -s["lateral_speed"][k] / MPH_M_S,
            "AccLat": -s["tractor_lat_accel"][k] / G, "RollRate": math.degrees(s["tractor_roll_rate"][k])})))
        # the DBC's factor is negative: raw = r / -1e-4 holds the z-down rate, decoding gives z up
        frames.append(can.Message(timestamp=ts + 0.001, arbitration_id=rate.frame_id, is_extended_id=False, channel=1,
                                  data=rate.encode({"YawRateZDown": s["tractor_yaw_rate"][k]})))
        frames.append(can.Message(timestamp=ts + 0.002, arbitration_id=steer.frame_id, is_extended_id=False, channel=1,
                                  data=steer.encode({"Page": 0, "SWA": math.degrees(s["steer"][k]) * 20.0})))
        frames.append(can.Message(timestamp=ts + 0.003, arbitration_id=steer.frame_id, is_extended_id=False, channel=1,
                                  data=steer.encode({"Page": 1, "SWRate": 5.0})))
        if k % 2 == 0:  # 50 Hz
            frames.append(can.Message(timestamp=ts + 0.004, arbitration_id=wheels.frame_id, is_extended_id=True,
                                      channel=1, data=wheels.encode(
                                          {n: s[f"wheel_speed_1{n.lower()}"][k] * radius * 3.6 for n in ("FL", "FR", "RL", "RR")})))
    frames.sort(key=lambda m: m.timestamp)
    with can.BLFWriter(str(path)) as writer:
        for frame in frames:
            writer.on_message_received(frame)


def test_another_loggers_blf_gives_the_si_result(tmp_path, base_run):
    si_log = write_table_log(tmp_path / "si", base_run, stem="si", sources=si_sources(USED))
    _, rms_si, ts_si, _ = run_pipeline(si_log, tmp_path / "out_si")

    folder = tmp_path / "can"
    folder.mkdir()
    (folder / "odd.dbc").write_text(DBC)
    (folder / "vehicle.toml").write_text((tmp_path / "si" / "vehicle.toml").read_text())
    z_line = next(l for l in (tmp_path / "si" / "sideslip.toml").read_text().splitlines() if l.startswith("z ="))
    (folder / "sideslip.toml").write_text(f'vehicle = "vehicle.toml"\ndatabases = ["odd.dbc"]\nrate = 100\n'
                                          f"min_speed = 2.0\n[ins]\nx = 0.0\ny = 0.0\n{z_line}\n{MAP}")
    _write_blf(folder / "odd.blf", base_run)
    outcome, rms, ts, summary = run_pipeline(folder / "odd.blf", tmp_path / "out_can")
    assert outcome.status == "done", outcome.reason
    assert summary["warnings"] == []
    assert sorted(summary["channels"]["resolved"]) == sorted(USED)
    # quantisation and the 1-4 ms frame offsets only (noise of the logged channels is larger)
    tolerance = {"speed_m_s": 1e-5, "lateral_speed_m_s": 1e-5, "tractor_lat_accel_m_s2": 1e-5,
                 "tractor_roll_rate_rad_s": 1e-5, "tractor_yaw_rate_rad_s": 3e-3, "steer_rad": 1e-3}
    for column, tol in tolerance.items():
        assert np.nanmax(np.abs(ts[column] - ts_si[column])) < tol, column
    for obs in OBSERVERS:
        assert rms.loc[obs, "rms_deg"] == pytest.approx(rms_si.loc[obs, "rms_deg"], abs=0.003), obs
