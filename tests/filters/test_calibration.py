"""filters.calibration: stiffness recovery, held-out RMS, refusal, time-block folds.

Truth comes from the observer's own model on linear tyres (filters.truth, fast and exact): a vehicle
file whose cornering stiffnesses are 40 % off must come back within 10 %, and the held-out RMS of
the fit within 20 % of the true vehicle's. The KF keeps it to seconds (on the compiled kernels once
they are cached, suite_engine; else numpy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from filters.calibration import (MIN_LATERAL_ACCELERATION_M_S2, CalibrationLog, NothingToFit, calibrate,
                                 lateral_excitation_m_s2, make_folds, pooled_noise, run_variants, scaled_tuning)
from filters.calibration_groups import group_stiffness, scaled_vehicle, stiffness_groups
from filters.truth import j_turn_steer, lane_change_steer, simulate_truth
from filters.tuning import load_tuning
from filters.tyres import LinearTyres
from suite_engine import engine_for

RATE_HZ = 50.0
R_TRUE = (0.02, 2e-6, 1e-5, 0.02, 2e-6, 1e-5)     # sensor noise of the truth (SI units squared)


@pytest.fixture(scope="module")
def vehicle(example_vehicle):
    return example_vehicle


def simulated_log(vehicle, name, steer_fn, speed, duration_s, seed, amplitude, r_variances=R_TRUE):
    """A CalibrationLog of ``vehicle`` (any layout) at constant ``speed`` m/s: truth of the linear
    model with sensor noise ``r_variances`` (the layout's channels, SI units squared) and an INS
    reference of 0.02 deg noise (tests/filters/test_calibration_layouts.py uses it too)."""
    t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    u = np.full(t.shape, speed)
    delta = steer_fn(t, start_s=0.5, amplitude_rad=amplitude)
    truth = simulate_truth(vehicle, t, u, delta, law=LinearTyres(), r_variances=r_variances, seed=seed, oversample=2)
    rng = np.random.default_rng(seed + 100)
    beta_ref = truth.states[:, vehicle.layout.beta1] + rng.normal(0.0, math.radians(0.02), t.size)   # an INS
    return CalibrationLog(name, t, truth.channels, beta_ref, np.ones(t.size, bool))


@pytest.fixture(scope="module")
def logs(vehicle):
    # linear-range manoeuvres: lateral acceleration below ~0.15 g
    return [
        simulated_log(vehicle, "lane change 20 m/s", lambda t, **k: lane_change_steer(t, period_s=2.5, **k), 20.0, 3.5, 1, 0.02),
        simulated_log(vehicle, "j-turn 15 m/s", lambda t, **k: j_turn_steer(t, ramp_s=1.0, **k), 15.0, 3.5, 2, 0.025),
        simulated_log(vehicle, "lane change 25 m/s", lambda t, **k: lane_change_steer(t, period_s=2.0, **k), 25.0, 3.0, 3, 0.012),
    ]


def _held_out_rms(result, vehicle, tuning, logs, observer="kf"):
    """RMS (deg) of ``vehicle`` and ``tuning`` over the samples the result's folds held out."""
    se, n = 0.0, 0
    for i, log in enumerate(logs):
        err = run_variants(observer, [vehicle], tuning, [log], engine=engine_for())[0][0]
        for held in result.folds.held_out:
            se += float(np.sum(err[held[i]] ** 2))
            n += int(held[i].sum())
    return math.degrees(math.sqrt(se / n))


@pytest.fixture(scope="module")
def wrong_vehicle(vehicle):
    return scaled_vehicle(vehicle, [1.4, 1.4, 1.4])


@pytest.fixture(scope="module")
def fitted(wrong_vehicle, logs):
    """The calibration of the three logs from a vehicle file 40 % stiff, stiffness and Q."""
    return calibrate(logs, wrong_vehicle, load_tuning("experiment"), ("kf",), folds=3, iterations=3, engine=engine_for())


def test_stiffness_40_percent_off_is_recovered_within_10_percent(vehicle, wrong_vehicle, logs, fitted):
    tuning = load_tuning("experiment")
    wrong, result = wrong_vehicle, fitted
    assert result.folds.kind == "logs" and result.folds.count == 3
    for group, fitted in zip(stiffness_groups(vehicle), result.stiffness):
        true = group_stiffness(vehicle, group)
        assert fitted.start == pytest.approx(1.4 * true)
        assert abs(fitted.value / true - 1.0) < 0.10, (group.name, fitted.value, true)
        assert math.isfinite(fitted.rel_sigma_curvature)
    # held out: the fit beats the start and comes within 20 % of the true vehicle
    held = result.held_out_rms_deg["kf"]
    true_rms = _held_out_rms(result, vehicle, tuning, logs)
    assert held["fitted"] < held["start"]
    assert held["fitted"] <= 1.2 * true_rms, (held, true_rms)
    assert result.worse_observers() == []
    # the start's figure is the wrong vehicle's own RMS over the same samples
    assert held["start"] == pytest.approx(_held_out_rms(result, wrong, tuning, logs), rel=1e-9)


def test_q_scales_are_fitted_per_state_kind_and_written_into_the_tuning(fitted):
    tuning = load_tuning("experiment")
    result = fitted
    kinds = [v.name for v in result.q_scales["kf"]]
    assert kinds == ["roll", "sideslip", "yaw"]
    fitted_q = dict(zip(("phi1", "phi1_dot", "beta1", "r1", "phi2", "phi2_dot", "beta2", "r2"),
                        result.tuning.for_observer("kf").q))
    start_q = dict(zip(fitted_q, tuning.for_observer("kf").q))
    factors = {v.name: v.factor for v in result.q_scales["kf"]}
    assert fitted_q["beta1"] == pytest.approx(start_q["beta1"] * factors["sideslip"])
    assert fitted_q["r2"] == pytest.approx(start_q["r2"] * factors["yaw"])
    assert fitted_q["phi2_dot"] == pytest.approx(start_q["phi2_dot"] * factors["roll"])
    assert result.variant_runs > 0 and result.passes > 0


def test_r_is_the_median_of_the_logs_own_noise_estimates():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 20.0, 0.01)
    logs = []
    for i, sigma in enumerate((0.1, 0.2, 0.4)):       # the middle one is the median
        channels = {"speed": np.full(t.size, 20.0), "steer": np.zeros(t.size),
                    "tractor_lat_accel": rng.normal(0.0, sigma, t.size)}
        logs.append(CalibrationLog(f"log{i}", t, channels, np.zeros(t.size), np.ones(t.size, bool)))
    tuning = load_tuning("experiment")
    pooled, report = pooled_noise(logs, tuning)
    assert pooled.r[0] == pytest.approx(0.2 ** 2, rel=0.15)
    assert sorted(report["tractor_lat_accel"]["per_log"]) == ["log0", "log1", "log2"]
    assert pooled.r[1:] == tuning.r[1:]                    # no log has them: the start's values
    assert pooled.r_auto == ()


def test_scaled_tuning_scales_the_adaptive_stiffness_q_too():
    tuning = load_tuning("experiment")
    scaled = scaled_tuning(tuning, "laukf", ("yaw", "stiffness"), (2.0, 0.5))
    a, b = tuning.for_observer("laukf"), scaled.for_observer("laukf")
    assert b.q[3] == pytest.approx(2 * a.q[3]) and b.q[2] == a.q[2]
    assert b.q_dC == pytest.approx(tuple(0.5 * x for x in a.q_dC))
    assert scaled.for_observer("kf") == tuning.for_observer("kf")


def test_a_fit_worse_on_held_out_data_is_reported_worse(vehicle, logs):
    # the start is the true vehicle; one log's INS reads half the sideslip (a wrong scale): the fold
    # that fits on it moves the stiffness away, and the clean log it holds out gets worse
    bad = logs[1]
    corrupt = CalibrationLog("corrupt INS", bad.time_s, bad.channels, 0.5 * bad.beta_ref_rad, bad.valid)
    result = calibrate([logs[0], corrupt], vehicle, load_tuning("experiment"), ("kf",), folds=2, iterations=2,
                       engine=engine_for(), fit_q=False)
    held = result.held_out_rms_deg["kf"]
    assert held["fitted"] > held["start"]
    assert result.worse_observers() == ["kf"]


def _straight(vehicle, name, speed, seed):
    """Straight-line driving: the steer held at zero, the sensors' noise only."""
    return simulated_log(vehicle, name, lambda t, **k: np.zeros_like(t), speed, 3.0, seed, 0.0)


def test_straight_line_driving_is_nothing_to_fit_not_a_confident_fit(vehicle):
    # two straight runs hold nothing on the cornering stiffness: the fit would follow the noise
    # (x2.6 on the front axle, "+-10 %" on simulated straight runs): refused before any fit
    straight = [_straight(vehicle, "straight 20 m/s", 20.0, 5), _straight(vehicle, "straight 25 m/s", 25.0, 6)]
    assert all(lateral_excitation_m_s2(log, vehicle.layout) < MIN_LATERAL_ACCELERATION_M_S2 for log in straight)
    with pytest.raises(NothingToFit, match="nothing to fit"):
        calibrate(straight, scaled_vehicle(vehicle, [1.4, 1.4, 1.4]), load_tuning("experiment"), ("kf",),
                  folds=2, iterations=1, engine=engine_for(), fit_q=False)


def test_lateral_excitation_is_the_turning_logs_centripetal_acceleration(vehicle, logs):
    # the three linear-range manoeuvres turn (u r peaks 1.4-1.8 m/s^2), a straight run does not
    assert all(lateral_excitation_m_s2(log, vehicle.layout) > 2 * MIN_LATERAL_ACCELERATION_M_S2 for log in logs)
    straight = _straight(vehicle, "straight", 25.0, 7)
    assert lateral_excitation_m_s2(straight, vehicle.layout) < 0.5 * MIN_LATERAL_ACCELERATION_M_S2
    # a spike of the gyro (one sample of 1 rad/s) is no turn
    spiked = {**straight.channels, "tractor_yaw_rate": np.asarray(straight.channels["tractor_yaw_rate"]).copy()}
    spiked["tractor_yaw_rate"][len(straight.time_s) // 2] = 1.0
    spiked_log = CalibrationLog("spike", straight.time_s, spiked, straight.beta_ref_rad, straight.valid)
    assert lateral_excitation_m_s2(spiked_log, vehicle.layout) < 0.5 * MIN_LATERAL_ACCELERATION_M_S2
    # counted samples only: a turn outside the RMS mask does not count
    log = logs[0]
    none_counted = CalibrationLog(log.name, log.time_s, log.channels, log.beta_ref_rad, np.zeros_like(log.valid))
    assert lateral_excitation_m_s2(none_counted, vehicle.layout) == 0.0


def test_a_stiffness_the_logs_do_not_determine_keeps_its_start_value(vehicle):
    # 1.5 s runs without the trailer's sensors: nothing sees the trailer's stiffness (relative
    # uncertainty ~50x); before, its fitted factor was written anyway (x2.6 "+-184 %" on three 0.5 s
    # simulated runs) and a batch on the calibrated file used it
    short = [simulated_log(vehicle, "lane change 20 m/s", lambda t, **k: lane_change_steer(t, period_s=2.5, **k),
                           20.0, 1.5, 1, 0.02),
             simulated_log(vehicle, "j-turn 15 m/s", lambda t, **k: j_turn_steer(t, ramp_s=1.0, **k), 15.0, 1.5, 2,
                           0.025)]
    no_trailer = [CalibrationLog(log.name, log.time_s, {k: v for k, v in log.channels.items()
                                                        if not k.startswith("trailer_")}, log.beta_ref_rad, log.valid)
                  for log in short]
    wrong = scaled_vehicle(vehicle, [1.4, 1.4, 1.4])
    result = calibrate(no_trailer, wrong, load_tuning("experiment"), ("kf",), folds=2, iterations=2,
                       engine=engine_for(), fit_q=False)
    by_name = {fv.name: fv for fv in result.stiffness}
    trailer = by_name["trailer"]
    assert trailer.kept_start and not trailer.rel_sigma_curvature < 0.5
    assert trailer.value == trailer.start and trailer.factor == 1.0 and trailer.fitted_factor != 1.0
    groups = stiffness_groups(wrong)
    assert group_stiffness(result.vehicle, groups[2]) == pytest.approx(group_stiffness(wrong, groups[2]))
    assert any("trailer stiffness is not determined" in note and "kept at its start value" in note
               for note in result.notes)
    # the determined ones are fitted as before, and the held-out RMS scores what is written
    assert not by_name["tractor front"].kept_start and by_name["tractor front"].factor < 0.85
    assert result.held_out_rms_deg["kf"]["fitted"] < result.held_out_rms_deg["kf"]["start"]


def test_one_long_log_is_folded_by_time_blocks(vehicle, logs):
    one = logs[0]
    folds = make_folds([one], folds=3)
    assert folds.kind == "time blocks" and folds.count == 3
    masks = [held[0] for held in folds.held_out]
    assert sum(m.astype(int) for m in masks).tolist() == one.valid.astype(int).tolist()   # each once
    counts = [int(m.sum()) for m in masks]
    assert max(counts) - min(counts) <= 1
    # contiguous and in time order
    firsts = [int(np.flatnonzero(m)[0]) for m in masks]
    assert firsts == sorted(firsts)
    assert all(np.all(np.diff(np.flatnonzero(m)) == 1) for m in masks)
    result = calibrate([one], scaled_vehicle(vehicle, [1.4, 1.4, 1.4]), load_tuning("experiment"), ("kf",),
                       folds=2, iterations=2, engine=engine_for(), fit_q=False)
    assert result.folds.kind == "time blocks"
    held = result.held_out_rms_deg["kf"]
    assert held["fitted"] < held["start"] and held["samples"] == one.valid.sum()


def test_folds_by_log_hold_each_log_out_once(logs):
    folds = make_folds(logs, folds=2)
    assert folds.kind == "logs" and folds.count == 2
    for i, log in enumerate(logs):
        assert sum(int(held[i].any()) for held in folds.held_out) == 1


def test_packed_logs_run_as_each_would_alone(vehicle, logs):
    # logs of different lengths in one batched run (padded, held) give each log's own result
    tuning = load_tuning("experiment")
    variants = [vehicle, scaled_vehicle(vehicle, [0.8, 1.2, 1.0])]
    packed = run_variants("kf", variants, tuning, logs[1:], engine=engine_for(), withhold_trailer=True)
    for log, together in zip(logs[1:], packed):
        alone = run_variants("kf", variants, tuning, [log], engine=engine_for(), withhold_trailer=True)[0]
        assert together.shape == (2, 2 * len(log.time_s))
        np.testing.assert_allclose(together, alone, rtol=1e-9, atol=1e-12)
    assert not np.allclose(packed[0][0], packed[0][1])      # the variants differ


@pytest.mark.parametrize("preset", ["experiment", "simulation"])
def test_tuning_toml_text_reads_back_as_the_tuning(preset, tmp_path):
    from dataclasses import replace

    from filters.tuning import tuning_toml_text

    tuning = scaled_tuning(load_tuning(preset), "laukfe", ("roll", "stiffness"), (3.0, 0.25))
    path = tmp_path / "t.toml"
    path.write_text(tuning_toml_text(tuning, "first line\nsecond line"), encoding="utf-8")
    back = load_tuning(path)
    assert replace(back, source=tuning.source) == tuning
    assert path.read_text(encoding="utf-8").startswith("# first line\n# second line\n")
