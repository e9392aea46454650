"""Missing sensors: the observers use the sensors there are; no reference -> results written, RMS NaN, a warning."""

from __future__ import annotations

import numpy as np
import pytest

from filters.layout import OBSERVERS

from .conftest import run_pipeline, si_sources, write_table_log

ALL = ("speed", "lateral_speed", "steer", "tractor_lat_accel", "tractor_yaw_rate", "tractor_roll_rate",
       "trailer_lat_accel", "trailer_yaw_rate", "trailer_roll_rate")
WHEELS = tuple(f"wheel_speed_{w}" for w in ("1fl", "1fr", "1rl", "1rr", "2fl", "2fr", "2ml", "2mr", "2rl", "2rr"))
REQUIRED = ("speed", "steer", "tractor_yaw_rate", "tractor_lat_accel")

CASES = {
    "no trailer IMU": [c for c in ALL + WHEELS if not c.startswith("trailer")],
    "no roll rates": [c for c in ALL + WHEELS if "roll" not in c],
    "no wheel speeds": list(ALL),
    "no lateral_speed": [c for c in ALL + WHEELS if c != "lateral_speed"],
    "only the required four": list(REQUIRED),
}


def _estimate_error_deg(ts, run, obs):
    """RMS of an observer's sideslip against the plant's truth (deg), independent of the log's reference."""
    truth = np.degrees(run.truth["beta1_rad"])
    return float(np.sqrt(np.mean((ts[f"beta_{obs}_deg"].to_numpy() - truth) ** 2)))


@pytest.mark.parametrize("case", list(CASES))
def test_missing_sensors(tmp_path, base_run, base_result, case):
    channels = CASES[case]
    log = write_table_log(tmp_path / "logs", base_run, stem="log", sources=si_sources(channels))
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    # the paper vehicle's channels that are absent; with no lateral_speed the measured sideslip too
    absent = sorted(set(ALL + WHEELS) - set(channels) | ({"sideslip"} if "lateral_speed" not in channels else set()))
    assert sorted(summary["channels"]["missing"]) == absent
    for obs in OBSERVERS:
        beta = ts[f"beta_{obs}_deg"]
        assert np.isfinite(beta).all(), obs
        # the estimate still follows the truth (the log's own reference may be absent)
        assert _estimate_error_deg(ts, base_run, obs) < 0.3, obs
    if "lateral_speed" in channels:
        assert rms["rms_deg"].notna().all()
        assert (rms["rms_deg"] < 0.3).all(), rms["rms_deg"]
    else:
        assert rms["rms_deg"].isna().all() and (rms["samples"] == 0).all()
        assert ts["beta_ref_deg"].isna().all() and (ts["valid"] == 0).all()
        assert any("lateral_speed" in w for w in summary["warnings"]), summary["warnings"]
    if not any(c.startswith("wheel") for c in channels):
        assert any("wheel" in w for w in summary["warnings"])
        assert all(np.isnan(ts[f"slip_{a}"]).all() for a in ("1f", "1r", "2f", "2m", "2r"))


def test_missing_trailer_imu_skips_those_rows_only(tmp_path, base_run):
    """Diagnostics count the three absent measurements at every filtered sample."""
    channels = CASES["no trailer IMU"]
    log = write_table_log(tmp_path / "logs", base_run, stem="log", sources=si_sources(channels))
    _, _, ts, summary = run_pipeline(log, tmp_path / "out", observers=("laukf",))
    diag = summary["diagnostics"]["laukf"]
    assert diag["held_samples"] == 0
    assert diag["skipped_measurements"] == 3 * len(ts)
