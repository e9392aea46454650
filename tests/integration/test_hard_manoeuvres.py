"""Harder manoeuvres than the paper's: ice, braking to a near stop, the limit, and their mirror images.

Each log is the plant's own CSV export (its INS y right / z down, km/h, g, a steering-wheel angle)
run through the whole pipeline. Checked: exit "done", no NaN/inf in any estimate, no covariance
repair or reset blowing up, held samples exactly where the speed is below min_speed, and bounds on
the LAUKF's RMS (measured values in docs/robustness.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from filters.layout import OBSERVERS

from .conftest import engine_for, run_pipeline

ESTIMATE_PREFIXES = ("beta_", "dC_", "mu0_", "mu_ratio_", "vf_")


def _simulate(vehicle, noise=True, **options):
    from plant.scenarios import scenario_from_options
    from plant.sensors import SensorOptions
    from plant.simulate import simulate

    kind = options.pop("kind")
    return simulate(scenario_from_options(kind, **options), vehicle, seed=5, sensors=SensorOptions(noise=noise))


def _through_pipeline(run, folder):
    from plant.export import write_run

    paths = write_run(run, folder / "logs", "csv", stem="log")
    outcome, rms, ts, summary = run_pipeline(paths["log"], folder / "out")
    assert outcome.status == "done", outcome.reason
    return rms, ts, summary


def _check_sane(ts, summary, min_speed=2.0):
    estimates = ts[[c for c in ts.columns if c.startswith(ESTIMATE_PREFIXES) and c != "beta_ref_deg"]]
    assert np.isfinite(estimates.to_numpy()).all(), estimates.columns[~np.isfinite(estimates).all()].tolist()
    slow = ~(ts["speed_m_s"] >= min_speed)
    for obs in OBSERVERS:
        diag = summary["diagnostics"][obs]
        assert diag.get("resets", 0) == 0, (obs, diag)
        assert diag["held_samples"] == int(slow.sum()), obs
        # a held sample keeps the state: beta does not move while the truck is below min_speed
        beta = ts[f"beta_{obs}_deg"].to_numpy()
        held_after_first = np.flatnonzero(slow.to_numpy())
        held_after_first = held_after_first[held_after_first > 0]
        np.testing.assert_array_equal(beta[held_after_first], beta[held_after_first - 1])


def _covariance_bounded(run, vehicle, obs="laukf"):
    """The filter's own covariance stays finite, positive and small (no explosion) on the sensors."""
    from filters.driver import run_observer
    from filters.reference import axle_slips
    from filters.tuning import load_tuning

    channels = {c: run.sensors[c] for c in ("speed", "steer", "tractor_lat_accel", "tractor_yaw_rate",
                                             "tractor_roll_rate", "trailer_lat_accel", "trailer_yaw_rate",
                                             "trailer_roll_rate")}
    wheels = {c: v for c, v in run.sensors.items() if c.startswith("wheel_speed")}
    for tag, slip in axle_slips(run.sensors["speed"], wheels, vehicle.tyre.rolling_radius).items():
        channels[f"slip_{tag}"] = np.nan_to_num(slip)
    result = run_observer(obs, vehicle, load_tuning("experiment"), run.time_s, channels, engine=engine_for())
    p = result.covariance_diag
    assert np.isfinite(p).all() and (p > 0).all()
    beta = result.state_names.index("beta1")
    assert np.degrees(np.sqrt(p[:, beta])).max() < 2.0  # the filter's own sideslip uncertainty, deg
    return result


@pytest.mark.parametrize("direction", ["left", "right"])
def test_ice_lane_change_at_60(tmp_path, example_vehicle, direction):
    run = _simulate(example_vehicle, kind="lane_change", speed_kmh=60.0, mu=0.1, duration_s=5.0, turn_in_s=1.0,
                    direction=direction)
    rms, ts, summary = _through_pipeline(run, tmp_path)
    _check_sane(ts, summary)
    assert rms.loc["laukf", "rms_deg"] < 0.3, rms["rms_deg"]
    # the paper's finding: at low mu the linear KF is far worse than the adaptive UKF
    assert rms.loc["kf", "rms_deg"] > 2 * rms.loc["laukf", "rms_deg"]
    _covariance_bounded(run, example_vehicle)


@pytest.mark.parametrize("braking, direction", [("sc", "left"), ("asd", "right")])
def test_braking_lane_change_to_a_near_stop(tmp_path, example_vehicle, braking, direction):
    run = _simulate(example_vehicle, kind="lane_change", speed_kmh=40.0, mu=0.8, braking=braking, duration_s=6.0,
                    turn_in_s=1.0, direction=direction)
    assert run.sensors["speed"][-1] < 2.0  # the record does reach the hold speed
    rms, ts, summary = _through_pipeline(run, tmp_path)
    _check_sane(ts, summary)
    assert summary["diagnostics"]["laukf"]["held_samples"] > 5
    # dominated by the INS reference itself: 0.02 m/s of lateral-speed noise is 0.3-0.6 deg at 2-4 m/s
    assert rms.loc["laukf", "rms_deg"] < 0.35, rms["rms_deg"]
    truth = np.interp(ts["time"], run.time_s, np.degrees(run.truth["beta1_rad"]))
    counted = ts["valid"].to_numpy() == 1
    err_truth = ts["beta_laukf_deg"].to_numpy()[counted] - truth[counted]
    assert np.sqrt(np.mean(err_truth ** 2)) < 0.1  # against the plant's truth the estimate is good
    _covariance_bounded(run, example_vehicle)


def test_j_turn_at_the_limit_and_its_mirror(tmp_path, example_vehicle):
    """Noise-free, so the mirror image must be exact: beta(right) = -beta(left) for every observer."""
    runs = {d: _simulate(example_vehicle, noise=False, kind="j_turn", speed_kmh=60.0, mu=0.8, radius_m=40.0,
                         duration_s=5.0, turn_in_s=1.0, direction=d) for d in ("left", "right")}
    assert np.degrees(np.abs(runs["left"].truth["beta1_rad"])).max() > 3.0  # really at the limit
    results = {d: _through_pipeline(r, tmp_path / d) for d, r in runs.items()}
    for d, (rms, ts, summary) in results.items():
        _check_sane(ts, summary)
        assert rms.loc["laukf", "rms_deg"] < 0.3, (d, rms["rms_deg"])
        assert rms.loc["kf", "rms_deg"] > 3 * rms.loc["laukf", "rms_deg"]
    left, right = results["left"][1], results["right"][1]
    for obs in OBSERVERS:
        np.testing.assert_allclose(right[f"beta_{obs}_deg"], -left[f"beta_{obs}_deg"], atol=1e-6, err_msg=obs)
    np.testing.assert_allclose(results["right"][0]["rms_deg"], results["left"][0]["rms_deg"], rtol=1e-6)
