"""Import of channels of other layouts: trailer2_*, wheel speeds of any axle tag (linear units by the
rolling radius), unit 1's aliases and the measured sideslip, all in SI under canonical names;
out-of-range samples of the new channels are dropped like the others'."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formats.config import load_config
from formats.importer import import_log


def test_any_layout_channels_import_in_si(tmp_path):
    t = np.arange(0, 2.0, 0.01)
    n = t.size
    rows = np.column_stack([t, np.full(n, 72.0), np.full(n, 2.0), np.full(n, 5.0), np.full(n, 0.1),
                            np.full(n, 36.0), np.full(n, 3.0), np.where(t < 1.0, 0.02, 99.0)])
    header = "t,v_kmh,sw_deg,r_degs,ay_g,w1ml_kmh,beta_deg,r3_rads"
    np.savetxt(tmp_path / "log.csv", rows, delimiter=",", header=header, comments="", fmt="%.9g")
    (tmp_path / "sideslip.toml").write_text("""
[table]
time_column = "t"
[channels]
speed = { column = "v_kmh", unit = "km/h" }
steer = { column = "sw_deg", unit = "deg", scale = 0.05 }
yaw_rate = { column = "r_degs", unit = "deg/s" }
lat_accel = { column = "ay_g", unit = "g", invert = true }
wheel_speed_1ml = { column = "w1ml_kmh", unit = "km/h" }
sideslip = { column = "beta_deg", unit = "deg" }
trailer2_yaw_rate = { column = "r3_rads", unit = "rad/s" }
""")
    config = load_config(tmp_path / "sideslip.toml")
    log = import_log(tmp_path / "log.csv", config, rate_hz=100.0, wheel_radius_m=0.5)
    ch = log.channels
    assert np.nanmedian(ch["speed"]) == pytest.approx(20.0)
    assert np.nanmedian(ch["steer"]) == pytest.approx(math.radians(0.1))
    assert np.nanmedian(ch["tractor_yaw_rate"]) == pytest.approx(math.radians(5.0))
    assert np.nanmedian(ch["tractor_lat_accel"]) == pytest.approx(-0.980665)
    assert np.nanmedian(ch["wheel_speed_1ml"]) == pytest.approx(10.0 / 0.5)             # 36 km/h at 0.5 m
    assert np.nanmedian(ch["sideslip"]) == pytest.approx(math.radians(3.0))
    r3 = ch["trailer2_yaw_rate"]
    assert np.nanmax(r3) == pytest.approx(0.02) and np.isnan(r3[t >= 1.01]).all()     # 99 rad/s dropped
    assert log.stats["out_of_range"]["trailer2_yaw_rate"]["samples"] == int((t >= 1.0).sum())
    assert "yaw_rate" not in ch and "wheel_speed_1ml" in log.resolution and "trailer2_lat_accel" in log.missing
