"""Timing: other sensor rates, --rate, dropped samples, a gap, large or zero epochs, an INS ahead of the CoG."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from filters.layout import OBSERVERS

from .conftest import run_pipeline, write_table_log


@pytest.fixture(scope="module")
def lane_change_scenario():
    from plant.scenarios import scenario_from_options

    return scenario_from_options("lane_change", speed_kmh=60.0, mu=0.8, width_m=3.5, length_m=50.0,
                                 turn_in_s=1.0, duration_s=4.0, name="QA lane change", group="QA")


@pytest.fixture(scope="module")
def run_at_sensor_rate(example_vehicle, lane_change_scenario):
    """``run_at_sensor_rate(hz)``: the scenario simulated with sensors at ``hz``, once per rate for the
    module (the tests only read it; a 4 s plant run is about 4 s of CPU)."""
    from plant.simulate import simulate

    runs = {}

    def run(sensor_hz):
        if sensor_hz not in runs:
            runs[sensor_hz] = simulate(lane_change_scenario, example_vehicle, sensor_rate_hz=sensor_hz, seed=3)
        return runs[sensor_hz]

    return run


@pytest.mark.parametrize("sensor_hz, rate_hz", [(50.0, None), (200.0, None), (200.0, 200.0)])
def test_other_sensor_rates(tmp_path, run_at_sensor_rate, sensor_hz, rate_hz):
    run = run_at_sensor_rate(sensor_hz)
    log = write_table_log(tmp_path / "logs", run, stem=f"hz{sensor_hz:g}")
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out", rate_hz=rate_hz)
    assert outcome.status == "done", outcome.reason
    rate = rate_hz or 100.0
    np.testing.assert_allclose(np.diff(ts["time"]), 1.0 / rate, atol=1e-9)
    assert len(ts) == int(round(4.0 * rate)) + 1
    assert summary["warnings"] == []
    assert (rms["rms_deg"] < 0.3).all(), rms["rms_deg"]


def test_rate_200_on_a_100_hz_log_matches_100(tmp_path, base_run, base_result):
    _, rms100, _, _ = base_result
    log = write_table_log(tmp_path / "logs", base_run, stem="r200")
    outcome, rms, ts, _ = run_pipeline(log, tmp_path / "out", rate_hz=200.0)
    assert outcome.status == "done", outcome.reason
    assert len(ts) == 1001
    for obs in OBSERVERS:
        assert rms.loc[obs, "rms_deg"] == pytest.approx(rms100.loc[obs, "rms_deg"], rel=0.35), obs


def test_randomly_dropped_rows(tmp_path, base_run, base_result):
    """20 % of the logger's rows lost: runs of two or more lost rows become NaN (held), the rest interpolated."""
    _, rms_full, _, _ = base_result
    keep = np.random.default_rng(0).random(base_run.time_s.size) > 0.2
    keep[[0, -1]] = True
    log = write_table_log(tmp_path / "logs", base_run, stem="drop", keep_rows=keep)
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    assert any("gap" in w for w in summary["warnings"])
    for obs in OBSERVERS:
        assert np.isfinite(ts[f"beta_{obs}_deg"]).all()
        assert rms.loc[obs, "rms_deg"] < 1.5 * rms_full.loc[obs, "rms_deg"] + 0.02, obs
        assert 0 < summary["diagnostics"][obs]["held_samples"] < 0.1 * len(ts)


def test_two_second_gap_mid_log(tmp_path, base_run):
    t = base_run.time_s
    keep = ~((t > 2.0) & (t < 4.0))
    log = write_table_log(tmp_path / "logs", base_run, stem="gap", keep_rows=keep)
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    assert any("gap" in w and "2 s" in w for w in summary["warnings"]), summary["warnings"]
    in_gap = (ts["time"] > 2.0 + 1e-9) & (ts["time"] < 4.0 - 1e-9)
    assert (ts.loc[in_gap, "valid"] == 0).all()
    assert ts.loc[in_gap, "speed_m_s"].isna().all()
    truth = np.degrees(base_run.truth["beta1_rad"])
    after = (ts["time"] >= 4.0).to_numpy()
    for obs in OBSERVERS:
        assert summary["diagnostics"][obs]["held_samples"] == int(in_gap.sum())
        assert np.isfinite(ts[f"beta_{obs}_deg"]).all()
        # re-converges once data is back (the manoeuvre went on during the gap)
        err_after = ts.loc[after, f"beta_{obs}_deg"].to_numpy() - truth[after]
        assert np.sqrt(np.mean(err_after ** 2)) < 0.4, obs
    assert (rms["samples"] == len(ts) - in_gap.sum()).all()


@pytest.mark.parametrize("start", [0.0, 1.0e6, 4.0e9])
def test_the_clock_origin_does_not_matter(tmp_path, base_run, base_result, start):
    _, rms_ref, ts_ref, _ = base_result
    log = write_table_log(tmp_path / "logs", base_run, stem="clock", start_unix_s=start)
    outcome, rms, ts, _ = run_pipeline(log, tmp_path / "out", observers=("kf", "laukf"))
    assert outcome.status == "done", outcome.reason
    np.testing.assert_allclose(ts["time"], ts_ref["time"], atol=1e-9)
    for obs in ("kf", "laukf"):
        assert rms.loc[obs, "rms_deg"] == pytest.approx(rms_ref.loc[obs, "rms_deg"], abs=1e-6)


def _ins_ahead(run, x_m: float):
    """The run with its INS moved x_m ahead of the CoG: v_y,ins = v_y + r x (truth yaw rate)."""
    sensors = dict(run.sensors)
    sensors["lateral_speed"] = run.sensors["lateral_speed"] + run.truth["r1_rad_s"] * x_m
    return dataclasses.replace(run, sensors=sensors)


def test_ins_offset_is_undone_by_ins_x(tmp_path, base_run, base_result):
    _, rms_ref, ts_ref, _ = base_result
    moved = _ins_ahead(base_run, 1.5)
    right = write_table_log(tmp_path / "right", moved, stem="ins", ins_x_m=1.5)
    _, rms, ts, _ = run_pipeline(right, tmp_path / "out_right", observers=("laukf",))
    # the move uses the measured yaw rate: gyro noise sqrt(1.1e-5) rad/s x 1.5 m / 16.7 m/s = 0.017 deg (1 sd)
    difference = ts["beta_ref_deg"] - ts_ref["beta_ref_deg"]
    assert abs(difference.mean()) < 0.005 and difference.std() < 0.025, (difference.mean(), difference.std())
    assert rms.loc["laukf", "rms_deg"] == pytest.approx(rms_ref.loc["laukf", "rms_deg"], abs=0.01)

    wrong = write_table_log(tmp_path / "wrong", moved, stem="ins", ins_x_m=0.0)
    _, rms_wrong, _, _ = run_pipeline(wrong, tmp_path / "out_wrong", observers=("laukf",))
    assert rms_wrong.loc["laukf", "rms_deg"] > 1.5 * rms.loc["laukf", "rms_deg"]


@pytest.mark.parametrize("rows", [257, 261])
def test_a_unix_time_log_keeps_its_last_sample(tmp_path, rows):
    """rows samples at exactly 100 Hz from a 2026 Unix time: the grid must have rows points."""
    from formats.config import load_config
    from formats.importer import import_log

    t = 1_781_602_200.0 + np.arange(rows) / 100.0
    lines = ["time_s,u,d,r,a"] + [f"{x:.6f},20.0,0.01,0.05,1.0" for x in t]
    log = tmp_path / "log.csv"
    log.write_text("\n".join(lines) + "\n")
    config = tmp_path / "sideslip.toml"
    config.write_text('rate = 100\n[table]\ntime_column = "time_s"\ntime_unit = "s"\n[channels]\n'
                      'speed = { column = "u", unit = "m/s" }\nsteer = { column = "d", unit = "rad" }\n'
                      'tractor_yaw_rate = { column = "r", unit = "rad/s" }\n'
                      'tractor_lat_accel = { column = "a", unit = "m/s^2" }\n')
    aligned = import_log(log, load_config(config))
    assert aligned.time_s.size == rows
    assert aligned.time_s[-1] == pytest.approx((rows - 1) / 100.0)


def test_a_simulated_asc_starts_at_its_truth_time_in_any_time_zone(tmp_path, base_run, monkeypatch):
    import time

    import pandas as pd

    from formats.config import load_config
    from formats.importer import import_log
    from plant.export import write_run

    paths = write_run(base_run, tmp_path, "asc", stem="lc")
    truth_start = float(pd.read_csv(paths["truth"])["time_unix_s"].iloc[0])
    monkeypatch.setenv("TZ", "Asia/Tokyo")
    time.tzset()
    try:
        aligned = import_log(paths["log"], load_config(paths["config"]), wheel_radius_m=0.51)
    finally:
        monkeypatch.undo()
        time.tzset()
    assert aligned.start_time_unix_s == pytest.approx(truth_start, abs=0.01)
