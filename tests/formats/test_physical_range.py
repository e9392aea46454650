"""Samples outside the physical range (filters.ranges) are dropped at import and counted."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from formats.config import load_config
from formats.importer import drop_out_of_range, import_log

CONFIG = """[channels]
speed = { column = "v", unit = "km/h" }
steer = { column = "d", unit = "deg" }
tractor_yaw_rate = { column = "r", unit = "deg/s" }
tractor_lat_accel = { column = "a", unit = "g" }
"""


def _log(tmp_path, r_deg_s):
    t = np.arange(r_deg_s.size) / 100.0
    pd.DataFrame({"time": t, "v": 72.0, "d": 1.0, "r": r_deg_s, "a": 0.1}).to_csv(tmp_path / "log.csv", index=False)
    (tmp_path / "sideslip.toml").write_text(CONFIG)
    return import_log(tmp_path / "log.csv", load_config(tmp_path / "sideslip.toml"))


def test_a_bit_error_becomes_a_missing_sample_and_is_counted(tmp_path):
    r = np.linspace(0.0, 10.0, 300)                     # deg/s
    r[150] = 1e30
    log = _log(tmp_path, r)
    yaw = log.channels["tractor_yaw_rate"]
    assert np.all(np.isfinite(yaw)) and np.nanmax(np.abs(yaw)) < np.radians(10.01)
    # one lost sample inside the gap limit is bridged like any missing sample (formats.align)
    assert yaw[150] == pytest.approx(np.radians(r[149] + r[151]) / 2, rel=1e-9)
    dropped = log.stats["out_of_range"]["tractor_yaw_rate"]
    assert dropped["samples"] == 1 and dropped["of"] == 300 and dropped["largest_abs"] == pytest.approx(np.radians(1e30))
    assert (dropped["low"], dropped["high"], dropped["unit"]) == (-5.0, 5.0, "rad/s")
    assert log.stats["channels"]["tractor_yaw_rate"]["out_of_range"] == 1
    assert log.stats["channels"]["speed"]["out_of_range"] == 0 and "speed" not in log.stats["out_of_range"]


def test_a_run_of_impossible_values_stays_missing(tmp_path):
    r = np.full(300, 5.0)
    r[100:200] = 400.0                                   # 7 rad/s: a wrong factor for a second
    log = _log(tmp_path, r)
    assert np.isnan(log.channels["tractor_yaw_rate"][110:190]).all()
    assert log.stats["out_of_range"]["tractor_yaw_rate"]["samples"] == 100


def test_drop_out_of_range_leaves_good_values_untouched():
    values = np.array([0.2, -0.4, np.nan])
    same, info = drop_out_of_range("tractor_yaw_rate", values)
    assert same is values and info == {}
