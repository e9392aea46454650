"""CAN export: the DBC, and BLF/ASC logs that decode back to the plant's values through the channel map."""

from __future__ import annotations

import math
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from plant.dbc import DATABASE_NAME, MESSAGES, build_database, database_text, load_database_text
from plant.export import DEFAULT_START_UNIX_S, write_run
from test_export_fixtures import FAKE_STIFFNESS, decode_can, fake_run, read_can_frames, sample_index


def test_database_has_both_byte_orders_signed_offset_and_29_bit_frames() -> None:
    db = load_database_text(database_text())
    signals = [s for m in db.messages for s in m.signals]
    assert {s.byte_order for s in signals} == {"little_endian", "big_endian"}
    assert any(s.is_signed for s in signals) and any(not s.is_signed for s in signals)
    assert any(s.offset != 0 for s in signals)
    assert any(m.is_extended_frame for m in db.messages) and any(not m.is_extended_frame for m in db.messages)
    for spec in MESSAGES:
        message = db.get_message_by_name(spec.name)
        assert message.frame_id == spec.frame_id
        assert message.is_extended_frame == spec.extended
        for sig in spec.signals:
            got = message.get_signal_by_name(sig.name)
            assert (got.start, got.length, got.byte_order, got.is_signed) == (sig.start, sig.length,
                                                                               spec.byte_order, sig.signed)
            assert (got.scale, got.offset) == (sig.scale, sig.offset)
    # what is built is what is written
    assert len(build_database().messages) == len(db.messages)


@pytest.mark.parametrize("fmt", ["blf", "asc"])
def test_can_log_decodes_to_the_plant_values(tmp_path: Path, example_vehicle, fmt: str) -> None:
    run = fake_run(example_vehicle)
    paths = write_run(run, tmp_path, fmt, stem="lc", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    assert set(paths) == {"log", "database", "config", "vehicle", "truth"}
    assert paths["log"] == tmp_path / f"lc.{fmt}" and paths["database"].name == DATABASE_NAME
    assert all(p.is_file() for p in paths.values())
    assert not list(tmp_path.glob(".*.tmp"))

    decoded = decode_can(paths["log"], paths["database"], paths["config"])
    assert set(decoded) == set(run.sensors)
    n = len(run.time_s)
    for name, (stamps, values, lsb, message) in decoded.items():
        idx = sample_index(stamps, DEFAULT_START_UNIX_S, 100.0)
        expected = run.sensors[name][idx]
        assert np.all(np.isfinite(expected)), f"{name}: a dropped sample was sent"
        err = np.abs(values - expected)
        assert err.max() <= 0.5 * lsb * (1 + 1e-6) + 1e-12, f"{name}: off by {err.max()} (LSB {lsb})"
        wheel = name.startswith("wheel_speed")
        period = 2 if wheel else 1
        # every sample the frame rate carries is there, except where a channel of the frame dropped one
        mates = [c for c, d in decoded.items() if d[3] == message]
        lost = np.any([~np.isfinite(run.sensors[c]) for c in mates], axis=0)
        assert set(idx.tolist()) == {int(i) for i in np.arange(0, n, period) if not lost[i]}
        assert np.all(np.diff(stamps) > 0)
    # a dropped yaw-rate sample removes its frame, not the log
    assert len(decoded["tractor_yaw_rate"][0]) == n - 3
    assert len(decoded["tractor_roll_rate"][0]) == n - 3  # same RateVehicle frame
    assert len(decoded["speed"][0]) == n


@pytest.mark.parametrize("fmt", ["blf", "asc"])
def test_timestamps_are_absolute_and_start_at_the_log_start(tmp_path: Path, example_vehicle, fmt: str) -> None:
    run = fake_run(example_vehicle, duration_s=1.0)
    paths = write_run(run, tmp_path, fmt, nominal_stiffness_N_per_rad=FAKE_STIFFNESS, start_unix_s=1781602200.0)
    frames = read_can_frames(paths["log"])
    assert frames[0].timestamp == pytest.approx(1781602200.0, abs=1e-6)
    assert frames[-1].timestamp == pytest.approx(1781602200.0 + 0.99, abs=0.01)


def test_log_uses_the_ins_sign_convention(tmp_path: Path, example_vehicle) -> None:
    """A left turn (ISO: r > 0, a_y > 0, v_y > 0) reads negative on an INS with y right and z down."""
    run = fake_run(example_vehicle, duration_s=0.5, dropouts=False)
    n = len(run.time_s)
    run.sensors.update({"tractor_yaw_rate": np.full(n, 0.1), "tractor_lat_accel": np.full(n, 2.0),
                        "lateral_speed": np.full(n, 0.3), "tractor_roll_rate": np.full(n, 0.05),
                        "steer": np.full(n, math.radians(2.0)), "speed": np.full(n, 25.0)})
    paths = write_run(run, tmp_path, "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    db = cantools.database.load_file(str(paths["database"]))
    raw = {}
    known = {m.frame_id for m in db.messages}
    for f in can.BLFReader(str(paths["log"])):
        if f.arbitration_id in known:
            raw.update(db.get_message_by_frame_id(f.arbitration_id).decode(f.data))
    assert raw["AngRateZ"] == pytest.approx(-math.degrees(0.1), abs=0.01)          # deg/s, z down
    assert raw["AccelLateral"] == pytest.approx(-2.0 / 9.80665, abs=1e-4)           # g, y right
    assert raw["VelLateral"] == pytest.approx(-0.3, abs=1e-3)                       # m/s, y right
    assert raw["AngRateX"] == pytest.approx(math.degrees(0.05), abs=0.01)           # same x axis: no flip
    assert raw["VelForward"] == pytest.approx(90.0, abs=0.01)                       # km/h
    assert raw["SteeringWheelAngle"] == pytest.approx(40.0, abs=0.1)                # deg at the wheel, ratio 20


def test_the_bus_also_carries_frames_the_database_does_not_describe(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle, duration_s=1.0, dropouts=False)
    paths = write_run(run, tmp_path, "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    db = cantools.database.load_file(str(paths["database"]))
    known = {m.frame_id for m in db.messages}
    unknown = [f for f in can.BLFReader(str(paths["log"])) if f.arbitration_id not in known]
    assert {f.arbitration_id for f in unknown} == {0x0CF00400} and len(unknown) == 50   # EEC1 at 50 Hz
    # J1939 SPN 190, 0.125 rpm/bit: the engine turns 2.65 times the driven wheels
    wheel_rpm = 0.5 * (run.sensors["wheel_speed_1rl"][0] + run.sensors["wheel_speed_1rr"][0]) * 30 / math.pi
    engine_rpm = int.from_bytes(unknown[0].data[3:5], "little") * 0.125
    assert engine_rpm == pytest.approx(2.65 * wheel_rpm, abs=0.07)


def test_out_of_range_values_are_clipped_and_noted(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle, duration_s=0.5, dropouts=False)
    run.sensors["wheel_speed_1fl"][:] = -1.0          # a wheel-speed sensor cannot read backwards
    paths = write_run(run, tmp_path, "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    decoded = decode_can(paths["log"], paths["database"], paths["config"])
    assert np.all(decoded["wheel_speed_1fl"][1] == 0.0)
    assert "clipped" in paths["config"].read_text() and "WheelSpeedsTractor 25" in paths["config"].read_text()
