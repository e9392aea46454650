"""MCAP export: JSON messages that decode back to the plant's values through the written channel map."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.export import DEFAULT_START_UNIX_S, write_run
from test_export_fixtures import FAKE_STIFFNESS, channel_map, fake_run, mcap_field, read_mcap, sample_index, to_si


def test_mcap_decodes_to_the_plant_values(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle)
    paths = write_run(run, tmp_path, "mcap", stem="jt", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    assert set(paths) == {"log", "config", "vehicle", "truth"}       # no CAN database
    topics = read_mcap(paths["log"])
    assert {"/ins/velocity", "/tractor/imu", "/trailer/imu", "/steering",
            "/tractor/wheel_speeds", "/trailer/wheel_speeds"} <= set(topics)
    mapping = channel_map(paths["config"])
    assert set(mapping) == set(run.sensors)
    n = len(run.time_s)
    for name, entry in mapping.items():
        msgs = topics[entry["topic"]]
        stamps = np.array([t for t, _ in msgs]) * 1e-9
        values = to_si(entry, np.array([mcap_field(m, entry["field"]) for _, m in msgs]))
        idx = sample_index(stamps, DEFAULT_START_UNIX_S, 100.0)
        np.testing.assert_allclose(values, run.sensors[name][idx], rtol=1e-12, atol=1e-12, err_msg=name)
        period = 2 if "wheel_speeds" in entry["topic"] else 1
        assert len(idx) <= len(range(0, n, period))
    # a dropped sample removes that message only
    assert len(topics["/tractor/imu"]) == n - 3
    assert len(topics["/trailer/imu"]) == n - 1
    assert len(topics["/trailer/wheel_speeds"]) == n // 2 - 1   # samples 10 and 11 dropped; 11 is not sent at 50 Hz
    assert len(topics["/ins/velocity"]) == n
    first = min(msgs[0][0] for msgs in topics.values())
    assert first == int(DEFAULT_START_UNIX_S * 1e9)


def test_mcap_ins_velocity_is_in_the_ins_frame(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle, duration_s=0.2, dropouts=False)
    run.sensors["lateral_speed"][:] = 0.5        # ISO: moving to the left
    run.sensors["speed"][:] = 20.0
    paths = write_run(run, tmp_path, "mcap", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    message = read_mcap(paths["log"])["/ins/velocity"][0][1]
    assert message["header"]["frame_id"] == "ins_frd"
    assert message["velocity"]["lateral"] == -0.5          # FRD: y to the right
    assert abs(message["velocity"]["forward"] - 72.0) < 1e-9   # km/h
