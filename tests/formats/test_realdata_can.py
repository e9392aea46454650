"""Real CAN logs end to end: comma2k19 RAV4 frames through a BLF, CSS Electronics J1939 MF4."""

from __future__ import annotations

import math

import can
import cantools
import numpy as np
import pytest

from filters.errors import ConfigError, MissingChannelError
from formats.config import load_config
from formats.importer import import_log

from realdata_frames import CSS_DBCS, CSS_MF4, TOYOTA_DBC, comma_can, comma_reference, padded

RADIUS_M = 0.35  # any radius: wheel speeds go km/h -> rad/s -> back to m/s with the same value


@pytest.fixture(scope="module")
def comma_blf(realdata, tmp_path_factory):
    """The real bus-0 frames written into a BLF (payloads padded to the DBC length, SOURCE.md)."""
    folder = tmp_path_factory.mktemp("comma")
    db = cantools.database.load_file(str(realdata / TOYOTA_DBC), strict=False)
    lengths = {m.frame_id: m.length for m in db.messages}
    t, address, payloads = comma_can(realdata)
    path = folder / "rav4.blf"
    writer = can.BLFWriter(str(path))
    for ti, ai, pi in zip(t, address, payloads):
        data = padded(pi, lengths.get(int(ai), len(pi)))
        writer.on_message_received(can.Message(timestamp=float(ti), arbitration_id=int(ai), data=data,
                                               is_extended_id=False, channel=0))
    writer.stop()
    (folder / "sideslip.toml").write_text(f'''
databases = ["{(realdata / TOYOTA_DBC).as_posix()}"]
[channels]
speed = {{ message = "SPEED", signal = "SPEED", unit = "km/h" }}
steer = {{ message = "STEER_ANGLE_SENSOR", signal = "STEER_ANGLE", unit = "deg", scale = 0.0625 }}
tractor_yaw_rate = {{ signal = "YAW_RATE", unit = "deg/s" }}
tractor_lat_accel = {{ signal = "ACCEL_Y", unit = "m/s^2" }}
wheel_speed_1fl = {{ signal = "WHEEL_SPEED_FL", unit = "km/h" }}
wheel_speed_1fr = {{ signal = "WHEEL_SPEED_FR", unit = "km/h" }}
wheel_speed_1rl = {{ signal = "WHEEL_SPEED_RL", unit = "km/h" }}
wheel_speed_1rr = {{ signal = "WHEEL_SPEED_RR", unit = "km/h" }}
''')
    return path, len(t), float(t[0])


def test_comma2k19_speeds_match_the_processed_log(comma_blf, realdata):
    path, n_frames, boot_t0 = comma_blf
    log = import_log(path, load_config(path.parent / "sideslip.toml"), rate_hz=100.0, wheel_radius_m=RADIUS_M)
    assert log.stats["frames"] == n_frames == 53_800
    # python-can's BLFWriter stores a non-Unix clock (boot time, 46408 s) relative to the first
    # frame, so the log's clock starts at 0: not Unix time
    assert log.start_time_unix_s is None and log.stats["first_timestamp_s"] < 1.0
    t_abs = log.time_s + boot_t0

    # processed_log/CAN/speed is the mean of the four wheel speeds (m/s) at the WHEEL_SPEEDS frames;
    # our four channels (km/h -> rad/s at import) times R, averaged, must reproduce it on the grid
    ref_t, ref_v = comma_reference(realdata, "speed")
    wheels = np.mean([log.channels[f"wheel_speed_1{w}"] for w in ("fl", "fr", "rl", "rr")], axis=0) * RADIUS_M
    inside = (t_abs > ref_t[0]) & (t_abs < ref_t[-1])
    assert inside.sum() > 5900 and np.isfinite(wheels[inside]).all()
    np.testing.assert_allclose(wheels[inside], np.interp(t_abs[inside], ref_t, ref_v[:, 0]), atol=1e-9)
    assert 7.9 < np.nanmin(wheels) and np.nanmax(wheels) < 19.9  # SOURCE.md: 7.97 .. 19.84 m/s

    # SPEED (0xB4, 41.5 Hz) is the speedometer: it reads a few per cent above the wheel mean
    # (SOURCE.md: 29.4..73.1 km/h against wheels 28.5..71.8 km/h), never below it on average
    ref_on_grid = np.interp(t_abs[inside], ref_t, ref_v[:, 0])
    ratio = np.nanmedian(log.channels["speed"][inside] / ref_on_grid)
    assert 1.0 < ratio < 1.05
    assert np.nanmax(np.abs(log.channels["speed"][inside] - ref_on_grid)) < 1.0

    # STEER_ANGLE (1.5 deg/bit) against the processed steering angle (deg, steering wheel)
    st_t, st_v = comma_reference(realdata, "steering_angle")
    steer_wheel_deg = np.degrees(log.channels["steer"]) / 0.0625
    inside = (t_abs > st_t[0]) & (t_abs < st_t[-1])
    assert inside.sum() > 5900
    assert np.nanmax(np.abs(steer_wheel_deg[inside] - np.interp(t_abs[inside], st_t, np.ravel(st_v)))) <= 1.5 + 1e-9

    # every requested channel resolved, from the RAV4 DBC, with the frame rates SOURCE.md gives
    assert set(log.resolution) >= {"speed", "steer", "tractor_yaw_rate", "tractor_lat_accel"}
    assert "KINEMATICS.YAW_RATE" in log.resolution["tractor_yaw_rate"]
    assert log.stats["channels"]["tractor_yaw_rate"]["samples"] / log.time_s[-1] == pytest.approx(82.9, rel=0.01)
    assert log.stats["channels"]["speed"]["samples"] / log.time_s[-1] == pytest.approx(41.5, rel=0.01)
    assert math.radians(-2.3) < np.nanmin(log.channels["tractor_yaw_rate"]) < math.radians(-2.0)
    assert log.missing["lateral_speed"] == "not mapped in [channels]"


def test_css_j1939_mf4_matches_pgn_across_source_address_and_decodes_the_imu(realdata, tmp_path, css_mf4_messages):
    dbcs = ", ".join(f'"{(realdata / p).as_posix()}"' for p in CSS_DBCS)
    (tmp_path / "sideslip.toml").write_text(f'''
databases = [{dbcs}]
[channels]
speed = {{ message = "CCVS1", signal = "WheelBasedVehicleSpeed", unit = "km/h" }}
steer = {{ message = "gnss_attitude", signal = "Roll", unit = "deg" }}
tractor_yaw_rate = {{ signal = "AngularRateZ", unit = "deg/s" }}
tractor_lat_accel = {{ signal = "AccelerationY", unit = "m/s^2", invert = true }}
tractor_roll_rate = {{ signal = "AngularRateX", unit = "deg/s" }}
''')
    log = import_log(realdata / CSS_MF4, load_config(tmp_path / "sideslip.toml"))
    assert log.start_time_unix_s == pytest.approx(1635188455.02, abs=0.01)  # SOURCE.md
    assert log.time_s[-1] == pytest.approx(127.19, abs=0.02)
    assert "J1939 PGN match" in log.resolution["speed"]
    speed = log.channels["speed"]
    assert np.nanmax(np.abs(speed)) == 0.0  # parked
    assert np.isfinite(speed[(log.time_s > 0.1) & (log.time_s < 127.0)]).all()  # CCVS1 runs 0.01 .. 127.12 s

    # the IMU channel equals an independent decode (python-can MF4Reader + cantools per frame),
    # converted by hand and interpolated onto the same grid
    db = cantools.database.load_file(str(realdata / CSS_DBCS[1]))
    imu = db.get_message_by_name("gnss_imu")
    t, yaw, ay = [], [], []
    for m in css_mf4_messages:
        if not m.is_extended_id and m.arbitration_id == imu.frame_id:
            d = imu.decode(bytes(m.data))
            t.append(m.timestamp), yaw.append(d["AngularRateZ"]), ay.append(d["AccelerationY"])
    t = np.array(t) - log.stats["first_timestamp_s"]
    grid = log.time_s
    ok = (grid > t[0]) & (grid < t[-1]) & np.isfinite(log.channels["tractor_yaw_rate"])
    assert ok.sum() > 10_000
    np.testing.assert_allclose(log.channels["tractor_yaw_rate"][ok], np.interp(grid[ok], t, np.radians(yaw)),
                               atol=1e-12)
    np.testing.assert_allclose(log.channels["tractor_lat_accel"][ok], -np.interp(grid[ok], t, ay), atol=1e-12)
    # the IMU starts 12.5 s into the log and pauses 0.5 s once: NaN there, not interpolated
    assert np.isnan(log.channels["tractor_yaw_rate"][grid < 12.4]).all()
    assert any("tractor_yaw_rate" in w and "gap" in w for w in log.warnings)


def test_css_missing_required_channel_names_channel_config_and_nearest_signals(realdata, tmp_path):
    dbcs = ", ".join(f'"{(realdata / p).as_posix()}"' for p in CSS_DBCS)
    toml = tmp_path / "sideslip.toml"
    toml.write_text(f'''
databases = [{dbcs}]
[channels]
speed = {{ signal = "WheelBasedVehicleSpeed", unit = "km/h" }}
steer = {{ signal = "Roll", unit = "deg" }}
tractor_yaw_rate = {{ signal = "AngularRateZZ", unit = "deg/s" }}
tractor_lat_accel = {{ signal = "AccelerationY", unit = "m/s^2" }}
''')
    with pytest.raises(MissingChannelError) as info:
        import_log(realdata / CSS_MF4, load_config(toml))
    text = str(info.value)
    assert "tractor_yaw_rate" in text and str(toml) in text and "gnss_imu.AngularRateZ" in text
    assert "\n" not in text and info.value.path == realdata / CSS_MF4


def test_a_signal_name_in_two_logged_messages_needs_message(comma_blf):
    """STEER_ANGLE is in STEER_ANGLE_SENSOR and STEER_TORQUE_SENSOR, and both are in the log."""
    path, _, _ = comma_blf
    toml = path.parent / "ambiguous.toml"
    toml.write_text((path.parent / "sideslip.toml").read_text().replace('message = "STEER_ANGLE_SENSOR", ', ""))
    with pytest.raises(ConfigError, match=r"steer: signal 'STEER_ANGLE' is in several messages of the log "
                                          r"\(STEER_ANGLE_SENSOR, STEER_TORQUE_SENSOR\); add message"):
        import_log(path, load_config(toml), wheel_radius_m=RADIUS_M)


def test_a_message_on_two_buses_is_merged_with_a_warning_or_picked_by_bus(realdata, tmp_path):
    """comma2k19 ACCELEROMETER (0x228) arrives on bus 0 (2487 frames) and bus 1 (1200 frames)."""
    base = realdata / "comma2k19/b0c9d2329ad1606b_2018-08-02--08-34-47/40/processed_log/CAN/raw_can"
    t, address, data, src = (np.load(base / n) for n in ("t", "address", "data", "src"))
    rows = np.flatnonzero(address == 0x228)
    path = tmp_path / "accel.blf"
    writer = can.BLFWriter(str(path))
    for i in rows:
        writer.on_message_received(can.Message(timestamp=float(t[i]), arbitration_id=0x228, is_extended_id=False,
                                               data=padded(bytes(data[i]), 8), channel=int(src[i])))
    writer.stop()
    text = f'databases = ["{(realdata / TOYOTA_DBC).as_posix()}"]\n[channels]\n'
    # (a channel slot used only to carry the signal through the importer)
    (tmp_path / "merged.toml").write_text(text + 'trailer_lat_accel = { signal = "ACCEL_X", unit = "m/s^2" }\n')
    (tmp_path / "bus0.toml").write_text(text + 'trailer_lat_accel = { signal = "ACCEL_X", unit = "m/s^2", bus = 0 }\n')
    (tmp_path / "bus7.toml").write_text(text + 'trailer_lat_accel = { signal = "ACCEL_X", unit = "m/s^2", bus = 7 }\n')
    merged = import_log(path, load_config(tmp_path / "merged.toml"), require_channels=False)
    info = merged.stats["channels"]["trailer_lat_accel"]
    assert info["samples"] + info["duplicates"] == 3687  # frames at one instant on both buses: one kept
    assert any("arrives on buses 0, 1; their samples are merged" in w for w in merged.warnings)
    bus0 = import_log(path, load_config(tmp_path / "bus0.toml"), require_channels=False)
    assert bus0.stats["channels"]["trailer_lat_accel"]["samples"] == 2487 and "bus 0" in bus0.resolution["trailer_lat_accel"]
    assert not any("merged" in w for w in bus0.warnings)
    bus7 = import_log(path, load_config(tmp_path / "bus7.toml"), require_channels=False)
    assert "arrives on bus 0, 1, not on bus 7" in bus7.missing["trailer_lat_accel"]


def test_kcd_and_sym_databases_several_at_once_decode_like_the_dbc(comma_blf, realdata, tmp_path):
    """The RAV4 DBC split in two and written as KCD + SYM by cantools: identical aligned channels."""
    path, _, _ = comma_blf
    db = cantools.database.load_file(str(realdata / TOYOTA_DBC), strict=False)
    speeds = [m for m in db.messages if m.name in ("SPEED", "WHEEL_SPEEDS")]
    rest = [m for m in db.messages if m.name not in ("SPEED", "WHEEL_SPEEDS")]
    cantools.database.dump_file(cantools.database.Database(messages=speeds), str(tmp_path / "speeds.kcd"))
    cantools.database.dump_file(cantools.database.Database(messages=rest), str(tmp_path / "rest.sym"))
    original = (path.parent / "sideslip.toml").read_text()
    (tmp_path / "sideslip.toml").write_text(
        'databases = ["speeds.kcd", "rest.sym"]\n' + original.split("\n", 2)[2])
    reference = import_log(path, load_config(path.parent / "sideslip.toml"), wheel_radius_m=RADIUS_M)
    split = import_log(path, load_config(tmp_path / "sideslip.toml"), wheel_radius_m=RADIUS_M)
    assert "speeds.kcd" in split.resolution["speed"] and "rest.sym" in split.resolution["tractor_yaw_rate"]
    assert set(split.channels) == set(reference.channels)
    for name, values in reference.channels.items():
        np.testing.assert_array_equal(split.channels[name], values)
