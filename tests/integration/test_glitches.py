"""One corrupted sample (a bit error, a logger hiccup) in a measurement must not spoil the whole estimate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from .conftest import run_pipeline, write_table_log

GLITCH_INDEX = 200  # t = 2.0 s, mid lane change


def _with_glitch(run, channel, value):
    sensors = dict(run.sensors)
    spoiled = sensors[channel].copy()
    spoiled[GLITCH_INDEX] = value
    sensors[channel] = spoiled
    return dataclasses.replace(run, sensors=sensors)


def test_a_glitch_leaves_every_estimate_finite(tmp_path, base_run):
    run = _with_glitch(base_run, "tractor_lat_accel", 50.0)  # 5 g for 10 ms
    log = write_table_log(tmp_path / "logs", run, stem="glitch")
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    estimates = ts[[c for c in ts.columns if c.startswith(("beta_", "dC_", "mu0_", "vf_")) and c != "beta_ref_deg"]]
    assert np.isfinite(estimates.to_numpy()).all()
    assert all(d.get("resets", 0) == 0 for d in summary["diagnostics"].values())


@pytest.mark.xfail(strict=True, reason="no innovation gating in filters: one corrupted 10 ms sample (3 rad/s yaw "
                                       "rate or 5 g lateral acceleration) raises the KF/LAUKF RMS 1.6-4.5 times")
@pytest.mark.parametrize("channel, value", [("tractor_yaw_rate", 3.0), ("tractor_lat_accel", 50.0)])
def test_a_single_corrupted_sample_is_rejected(tmp_path, base_run, base_result, channel, value):
    _, rms_clean, _, _ = base_result
    log = write_table_log(tmp_path / "logs", _with_glitch(base_run, channel, value), stem="glitch")
    _, rms, ts, _ = run_pipeline(log, tmp_path / "out", observers=("kf", "laukf"))
    for obs in ("kf", "laukf"):
        assert rms.loc[obs, "rms_deg"] < 1.2 * rms_clean.loc[obs, "rms_deg"], (obs, rms.loc[obs, "rms_deg"])
        assert ts[f"error_{obs}_deg"].abs().iloc[GLITCH_INDEX:].max() < 0.6, obs
