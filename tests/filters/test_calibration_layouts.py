"""filters.calibration on any layout: the groups, Q kinds and withheld sensors come from the vehicle,
the vehicle.toml rewrite of the general form reads back as the fitted vehicle, and a single-unit
car whose cornering stiffnesses are 40 % off is recovered.

Truth: the observer's own model on linear tyres (filters.truth), short logs, the KF on numpy.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from filters.calibration import (CalibrationLog, calibrate, make_folds, observer_state_kinds, q_kinds, run_variants,
                                 scaled_tuning, withheld_channels)
from filters.calibration_groups import field_values, group_stiffness, scaled_vehicle, stiffness_groups
from filters.truth import j_turn_steer, lane_change_steer
from filters.tuning import load_tuning
from filters.vehicle import load_vehicle, vehicle_from_mapping
from sideslip_cli.calibrate import rewrite_vehicle_toml

from test_calibration import simulated_log

REPO = Path(__file__).resolve().parents[2]
VEHICLE_FILES = sorted((REPO / "examples" / "vehicles").glob("*.toml")) + [REPO / "examples" / "vehicle.toml"]
RATE_HZ = 50.0


@pytest.mark.parametrize("path", VEHICLE_FILES, ids=lambda p: p.stem)
def test_rewrite_of_scaled_groups_reads_back_as_the_scaled_vehicle(path: Path) -> None:
    import tomllib

    vehicle = load_vehicle(path)
    groups = stiffness_groups(vehicle)
    assert [g.state for g in groups] == list(vehicle.adaptive_state_names)
    # every axle in exactly one group
    assert sorted(k for g in groups for k in g.axles) == list(range(len(vehicle.axles)))
    factors = [0.7 + 0.2 * i for i in range(len(groups))]
    scaled = scaled_vehicle(vehicle, factors)
    for g, f in zip(groups, factors):
        assert group_stiffness(scaled, g) == pytest.approx(f * group_stiffness(vehicle, g), rel=1e-12)
    assert scaled.static_loads == pytest.approx(vehicle.static_loads, rel=1e-12)
    values = {loc: v for g in groups for loc, v in zip(g.locations, field_values(scaled, g))}
    text = path.read_text(encoding="utf-8")
    out = rewrite_vehicle_toml(text, values, ["fitted"])
    back = vehicle_from_mapping(tomllib.loads(out), path)
    assert back.nominal_cornering_stiffness == pytest.approx(scaled.nominal_cornering_stiffness, rel=1e-9)
    assert back.static_loads == pytest.approx(scaled.static_loads, rel=1e-9)
    # only the value lines changed: the same number of lines, each comment kept
    changed = [(a, b) for a, b in zip(text.splitlines(), out.splitlines()[1:]) if a != b]
    assert len(out.splitlines()) == len(text.splitlines()) + 1
    assert all(b.split("#", 1)[1:] == a.split("#", 1)[1:] for a, b in changed)
    assert len(changed) == len(values)


@pytest.mark.parametrize("path", VEHICLE_FILES, ids=lambda p: p.stem)
def test_q_kinds_and_withheld_sensors_follow_the_layout(path: Path) -> None:
    vehicle = load_vehicle(path)
    lay = vehicle.layout
    planar = all(u.phi is None for u in lay.units)
    assert ("roll" in q_kinds("kf", vehicle)) is not planar
    assert q_kinds("laukf", vehicle)[-1] == "stiffness"
    kinds = observer_state_kinds("laukf", vehicle)
    assert len(kinds) == len(lay.state_names) + len(vehicle.adaptive_groups)
    # the following units' sensors only (none for a single unit)
    withheld = withheld_channels(lay)
    assert (len(withheld) == 0) is (len(lay.units) == 1)
    assert not any(c.startswith("tractor_") for c in withheld)
    # a scaled tuning resolves on the layout to the start's Q with each kind's entries scaled
    tuning = load_tuning("experiment")
    factors = {"roll": 2.0, "sideslip": 3.0, "yaw": 5.0, "stiffness": 7.0}
    use = q_kinds("laukf", vehicle)
    scaled = scaled_tuning(tuning, "laukf", use, [factors[k] for k in use])
    before, after = tuning.resolve(vehicle).for_observer("laukf"), scaled.resolve(vehicle).for_observer("laukf")
    for kind, q0, q1 in zip(kinds, before.q + before.q_dC, after.q + after.q_dC):
        assert q1 == pytest.approx(q0 * factors[kind], rel=1e-12)


# ---- a single-unit car 40 % off -----------------------------------------------------------------
@pytest.fixture(scope="module")
def car():
    return load_vehicle(REPO / "examples" / "vehicles" / "car.toml")


CAR_R_TRUE = (0.02, 2e-6)   # the car's lateral accelerometer, yaw gyro (SI units squared)


def _car_log(car, name, steer_fn, speed, duration_s, seed, amplitude):
    return simulated_log(car, name, steer_fn, speed, duration_s, seed, amplitude, r_variances=CAR_R_TRUE)


@pytest.fixture(scope="module")
def car_logs(car):
    # linear range (below ~0.3 g), where the sideslip at speed depends on the stiffness
    return [
        _car_log(car, "lane change 25 m/s", lambda t, **k: lane_change_steer(t, period_s=2.5, **k), 25.0, 3.5, 1, 0.01),
        _car_log(car, "j-turn 20 m/s", lambda t, **k: j_turn_steer(t, ramp_s=1.0, **k), 20.0, 3.5, 2, 0.012),
    ]


def test_car_40_percent_off_is_recovered_and_its_held_out_rms_near_the_true_files(car, car_logs) -> None:
    tuning = load_tuning("experiment")
    wrong = scaled_vehicle(car, [1.4, 1.4])
    result = calibrate(car_logs, wrong, tuning, ("kf",), iterations=4, engine="numpy", fit_q=False)
    assert result.folds.kind == "logs" and result.folds.count == 2
    for group, fitted in zip(stiffness_groups(car), result.stiffness):
        true = group_stiffness(car, group)
        assert fitted.start == pytest.approx(1.4 * true)
        assert abs(fitted.value / true - 1.0) < 0.10, (group.name, fitted.value, true)
    # held out: the fit beats the start and comes within 20 % of the true file's RMS (same R)
    held = result.held_out_rms_deg["kf"]
    se = n = 0
    for i, log in enumerate(car_logs):
        err = run_variants("kf", [car], result.tuning, [log], engine="numpy")[0][0]
        for mask in result.folds.held_out:
            se += float(np.sum(err[mask[i]] ** 2))
            n += int(mask[i].sum())
    true_rms = math.degrees(math.sqrt(se / n))
    assert held["fitted"] < held["start"]
    assert held["fitted"] <= 1.2 * true_rms, (held, true_rms)


def test_last_part_fold_fits_the_first_part_and_scores_the_rest(car_logs) -> None:
    plan = make_folds(car_logs, by="last", holdout=0.25)
    assert plan.count == 1 and plan.kind == "last part"
    for log, held in zip(car_logs, plan.held_out[0]):
        n = len(log.time_s)
        assert held.sum() == n - round(0.75 * n)
        assert held[-1] and not held[0] and np.all(np.diff(held.astype(int)) >= 0)   # one block at the end


def test_calibrated_tuning_of_a_b_double_keeps_its_own_channels_and_named_entries(tmp_path: Path) -> None:
    """pooled R of trailer2_* and Q entries named for a layout survive tuning.toml (read back equal)."""
    from dataclasses import replace

    from filters.calibration import pooled_noise
    from filters.tuning import tuning_toml_text

    vehicle = load_vehicle(REPO / "examples" / "vehicles" / "b-double.toml")
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 20.0, 0.01)
    channels = {name: rng.normal(0.0, 0.01 * (1 + i), t.size) for i, name in enumerate(vehicle.layout.measurement_channels)}
    log = CalibrationLog("noise", t, channels, np.zeros(t.size), np.ones(t.size, bool))
    tuning = load_tuning("experiment")
    kf = tuning.for_observer("kf")
    tuning = replace(tuning, observers={**tuning.observers, "kf": replace(kf, named={"q": {"beta3": 1e-3}})})
    pooled, report = pooled_noise([log], tuning, vehicle)
    assert "trailer2_yaw_rate" in pooled.r_named and report["trailer2_yaw_rate"]["per_log"]
    scaled = scaled_tuning(pooled, "kf", ("sideslip",), (4.0,))
    path = tmp_path / "tuning.toml"
    path.write_text(tuning_toml_text(scaled, "calibrated"))
    back = load_tuning(path)
    assert back.resolve(vehicle).r == pytest.approx(scaled.resolve(vehicle).r, rel=1e-9)
    assert back.resolve(vehicle).for_observer("kf").q == pytest.approx(scaled.resolve(vehicle).for_observer("kf").q)
    assert back.for_observer("kf").named["q"]["beta3"] == pytest.approx(4e-3)
