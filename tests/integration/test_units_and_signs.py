"""Other loggers' units and signs: the results must not depend on how a channel was logged.

Each log here holds exactly the base run's signals, written in another convention, with a
sideslip.toml that states it. The aligned SI channels and every observer's RMS must equal those
of the SI log (the only difference is the CSV's 10 significant digits).
"""

from __future__ import annotations

import numpy as np
import pytest

from filters.layout import ALL_WHEEL_SPEED_CHANNELS, OBSERVERS

from .conftest import Source, run_pipeline, si_sources, write_table_log

# An RT3000-style INS (x forward, y right, z down) in imperial units, a steering-wheel angle sensor
# (ratio 20:1), accelerations in g, wheel speeds as linear km/h.
SAE_IMPERIAL = {
    "speed": Source("mph"),
    "lateral_speed": Source("mph", invert=True),
    "steer": Source("deg", scale=1 / 20.0),
    "tractor_lat_accel": Source("g", invert=True),
    "tractor_yaw_rate": Source("rad/s", invert=True),
    "tractor_roll_rate": Source("deg/s"),         # roll about x: same sign in both frames
    "trailer_lat_accel": Source("g", invert=True),
    "trailer_yaw_rate": Source("deg/s", invert=True),
    "trailer_roll_rate": Source("rad/s"),
    **{w: Source("km/h") for w in ALL_WHEEL_SPEED_CHANNELS},
}
# ... and a steering sensor positive clockwise (to the right), ratio 16:1
RPM_WHEELS = {**SAE_IMPERIAL, **{w: Source("rpm") for w in ALL_WHEEL_SPEED_CHANNELS},
              "speed": Source("km/h"), "lateral_speed": Source("m/s", invert=True),
              "steer": Source("deg", scale=1 / 16.0, invert=True)}
MPH_WHEELS = {**SAE_IMPERIAL, **{w: Source("mph", scale=2.0) for w in ALL_WHEEL_SPEED_CHANNELS}}


@pytest.mark.parametrize("name, sources", [("sae_imperial", SAE_IMPERIAL), ("rpm_wheels", RPM_WHEELS),
                                           ("mph_wheels_scaled", MPH_WHEELS)])
def test_any_units_and_signs_give_the_si_result(tmp_path, base_run, base_result, name, sources):
    _, rms_si, ts_si, _ = base_result
    log = write_table_log(tmp_path / "logs", base_run, stem=name, sources=sources)
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    assert len(ts) == len(ts_si)
    channel_columns = [c for c in ts_si.columns if c.endswith(("_m_s", "_rad", "_rad_s", "_m_s2"))]
    assert len(channel_columns) == 19, channel_columns
    for column in channel_columns:
        np.testing.assert_allclose(ts[column], ts_si[column], rtol=1e-7, atol=1e-9, err_msg=column)
    np.testing.assert_allclose(ts["beta_ref_deg"], ts_si["beta_ref_deg"], atol=1e-6)
    for obs in OBSERVERS:
        assert rms.loc[obs, "rms_deg"] == pytest.approx(rms_si.loc[obs, "rms_deg"], abs=1e-4), obs
        assert rms.loc[obs, "samples"] == rms_si.loc[obs, "samples"]


def test_si_result_is_sane(base_result, base_run):
    """The reference of the comparisons: a 60 km/h lane change on a dry road is estimated well."""
    _, rms, ts, summary = base_result
    assert list(rms.index) == list(OBSERVERS)
    assert (rms["rms_deg"] < 0.3).all(), rms["rms_deg"]
    assert (rms["samples"] == len(ts)).all()
    # the reference sideslip is the plant's truth (INS moved from its height to the roll axis)
    beta_true = np.degrees(base_run.truth["beta1_rad"])
    assert np.sqrt(np.mean((ts["beta_ref_deg"] - beta_true) ** 2)) < 0.1
    assert np.abs(beta_true).max() > 0.3  # the manoeuvre does make sideslip


def test_a_wrong_sign_is_noticed_in_the_rms(tmp_path, base_run, base_result):
    """A yaw gyro logged z down but mapped without invert: the error must show, not be absorbed."""
    _, rms_si, _, _ = base_result
    sources = {**si_sources(base_run.sensors), "tractor_yaw_rate": Source("rad/s", invert=True)}
    log = write_table_log(tmp_path / "logs", base_run, stem="z_down", sources=sources)
    # the config claims SI: rewrite the map without the invert
    cfg = log.parent / "sideslip.toml"
    cfg.write_text(cfg.read_text().replace('unit = "rad/s", invert = true', 'unit = "rad/s"'))
    outcome, rms, _, _ = run_pipeline(log, tmp_path / "out", observers=("kf", "laukf"))
    assert outcome.status == "done", outcome.reason
    assert rms.loc["laukf", "rms_deg"] > 3 * rms_si.loc["laukf", "rms_deg"]
