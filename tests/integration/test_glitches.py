"""One corrupted sample (a bit error, a logger hiccup) in a measurement must not spoil the whole estimate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from filters.layout import OBSERVERS

from .conftest import engine_for, run_pipeline, write_table_log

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


@pytest.mark.parametrize("channel, value", [("tractor_yaw_rate", 3.0), ("tractor_lat_accel", 50.0)])
def test_a_single_corrupted_sample_is_rejected(tmp_path, base_run, base_result, channel, value):
    """The presets' innovation gate: one corrupted 10 ms sample costs no observer more than 5 % of
    its clean RMS (without the gate: the LAUKF 3-10x, the KF 1.5-5x) and leaves no visible error."""
    _, rms_clean, _, _ = base_result
    log = write_table_log(tmp_path / "logs", _with_glitch(base_run, channel, value), stem="glitch")
    _, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    for obs in OBSERVERS:
        assert rms.loc[obs, "rms_deg"] < 1.05 * rms_clean.loc[obs, "rms_deg"], (obs, rms.loc[obs, "rms_deg"])
        assert ts[f"error_{obs}_deg"].abs().iloc[GLITCH_INDEX:].max() < 0.6, obs
        assert summary["diagnostics"][obs]["gated_measurements"] >= 1, obs


def _estimate_with_gate(log, gate):
    """The pipeline's estimate of ``log`` with the presets' tuning and the given innovation gate."""
    from formats.importer import import_log
    from sideslip_cli.pipeline import RunOptions, estimate, prepare_setup

    setup = prepare_setup(log, RunOptions())
    aligned = import_log(log, setup.config, rate_hz=setup.config.rate_hz, wheel_radius_m=setup.vehicle.tyre.rolling_radius)
    setup = dataclasses.replace(setup, tuning=dataclasses.replace(setup.tuning, innovation_gate=gate))
    _, rows, diagnostics, _, _, _ = estimate(aligned, setup, OBSERVERS, engine=engine_for())
    return {row["observer"]: row["rms_deg"] for row in rows}, diagnostics


@pytest.fixture(scope="module")
def low_mu_lane_change(example_vehicle):
    """3 s of a low-mu field case: a 3 m lane change at 40 km/h on mu = 0.12, where the adaptive
    observers live on large innovations (the corners of the field suite: benchmarks/gate.py)."""
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate

    scenario = scenario_from_options("lane_change", speed_kmh=40.0, mu=0.12, width_m=3.0, length_m=30.0,
                                     turn_in_s=0.5, duration_s=3.0, name="QA low-mu lane change", group="QA")
    return simulate(scenario, example_vehicle, seed=3)


@pytest.mark.parametrize("which", ["base_run", "low_mu_lane_change"])
def test_the_gate_costs_no_clean_log_more_than_3_percent(tmp_path, request, which):
    """No regression on clean logs: the presets' gate against no gate, every observer (the full
    field and paper suites, and where the gate starts to hurt: benchmarks/gate.py)."""
    from filters.tuning import load_tuning

    gate = load_tuning("experiment").innovation_gate
    assert gate > 0
    log = write_table_log(tmp_path / "logs", request.getfixturevalue(which), stem=which)
    on, diagnostics = _estimate_with_gate(log, gate)
    off, _ = _estimate_with_gate(log, 0.0)
    for obs in OBSERVERS:
        assert np.isfinite(off[obs]) and on[obs] <= 1.03 * off[obs], (obs, on[obs], off[obs])
        assert diagnostics[obs]["failure"] is None


def test_an_absurd_value_costs_nothing_and_prints_no_numpy_warning(tmp_path, base_run):
    """1e30 in one sample of the yaw rate: the log is processed, every observer finishes finite
    and near its clean RMS, and stderr holds no RuntimeWarning (it used to fail the whole log with
    'internal error: LinAlgError' and leak numpy's overflow warnings)."""
    from .conftest import cli

    log = write_table_log(tmp_path / "logs", _with_glitch(base_run, "tractor_yaw_rate", 1e30), stem="absurd")
    result = cli("run", log, "--engine", engine_for(), "--no-plots", "--out", tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    assert "RuntimeWarning" not in result.stderr and "Warning:" not in result.stderr, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    rms = pd.read_csv(tmp_path / "out" / "absurd" / "rms.csv").set_index("observer")
    assert rms["rms_deg"].notna().all() and (rms["rms_deg"] < 1.0).all(), rms["rms_deg"]
    assert rms["failure"].isna().all()
