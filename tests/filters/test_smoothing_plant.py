"""Smoothing on the independent plant (plant/): never worse where the observers' model fits the
field suite's manoeuvre, better in a braking corner at the limit.

Short versions of two field-suite manoeuvres (plant.scenarios.SUITES["field"]), noisy sensors,
scored against the plant's true tractor sideslip over the samples at or above min speed, numpy
engine; the long ones and every observer are benchmarks/smoothing.py's (docs/observers.md,
"Smoothing"). The plant integrates at 5 ms here: its default 2 ms moved the RMS by under 0.03 deg
and the changes by up to 4 points on this lane change and a 4 s braking corner, at 2-3x the CPU time.
"""

from __future__ import annotations

import numpy as np
import pytest

from filters.layout import MEASUREMENT_CHANNELS, OBSERVERS
from filters.reference import axle_slips
from filters.smoothing import smooth_observer
from filters.tuning import load_tuning

MIN_SPEED_M_S = 2.0
PLANT_STEP_S = 5e-3


def _observer_vehicle(vehicle):
    """The observers' vehicle: nominal stiffnesses at the plant's static load (paper 4.1)."""
    from plant.simulate import nominal_cornering_stiffness

    c = nominal_cornering_stiffness(vehicle)
    return vehicle.with_changes(**{"tractor.front_cornering_stiffness": c[0],
                                   "tractor.rear_cornering_stiffness": c[1],
                                   "trailer.axle_cornering_stiffness": float(np.mean(c[2:]))})


def _field_manoeuvre(vehicle, index: int, **shorter):
    """Field-suite manoeuvre ``index``, shortened: (time, observer channels, true beta1, valid)."""
    from dataclasses import replace

    from plant.scenarios import SUITES
    from plant.simulate import simulate

    scenario = replace(SUITES["field"][index], **shorter)
    run = simulate(scenario, vehicle, sensor_rate_hz=100.0, seed=0, max_step_s=PLANT_STEP_S)
    channels = {c: run.sensors[c] for c in ("speed", "steer", *MEASUREMENT_CHANNELS)}
    wheels = {c: v for c, v in run.sensors.items() if c.startswith("wheel_speed")}
    for tag, slip in axle_slips(run.sensors["speed"], wheels, vehicle.tyre.rolling_radius).items():
        channels[f"slip_{tag}"] = np.nan_to_num(slip)
    return run.time_s, channels, run.truth["beta1_rad"], run.sensors["speed"] >= MIN_SPEED_M_S


def _rms_causal_smoothed(name, vehicle, manoeuvre):
    t, channels, truth, valid = manoeuvre
    causal, smoothed = smooth_observer(name, vehicle, load_tuning("experiment"), t, channels,
                                       min_speed_m_s=MIN_SPEED_M_S)
    def rms(run):
        return float(np.sqrt(np.mean(np.degrees(run.beta1_rad - truth)[valid] ** 2)))
    return rms(causal), rms(smoothed), smoothed


@pytest.fixture(scope="module")
def lane_change_high_mu(example_vehicle):
    """The field suite's high-mu lane change (88 km/h, 4.4 x 61 m, mu 0.9), 4 s from 0.5 s before it."""
    from plant.scenarios import SUITES

    assert SUITES["field"][2].kind == "lane_change" and SUITES["field"][2].mu > 0.5
    return _field_manoeuvre(example_vehicle, 2, duration_s=4.0, turn_in_s=0.5)


@pytest.fixture(scope="module")
def braking_corner(example_vehicle):
    """The field suite's corner with ASD braking (35 km/h, R 100 m, mu 0.15), 5 s, braking from 1 s."""
    from plant.scenarios import SUITES

    assert SUITES["field"][3].kind == "corner" and SUITES["field"][3].braking == "asd"
    return _field_manoeuvre(example_vehicle, 3, duration_s=5.0, turn_in_s=1.0)


@pytest.mark.parametrize("name", OBSERVERS)
def test_smoothing_never_raises_the_rms_where_the_model_fits(example_vehicle, lane_change_high_mu, name):
    """High-mu lane change, below the limit: every smoother lowers the RMS (by 12-70 % here; the
    full-length manoeuvre: 6-36 %)."""
    causal, smoothed, _ = _rms_causal_smoothed(name, _observer_vehicle(example_vehicle), lane_change_high_mu)
    assert smoothed < causal, (name, causal, smoothed)


@pytest.mark.parametrize("name", ["laekf", "laukf", "fukf"])
def test_smoothing_lowers_the_rms_in_a_braking_corner_at_the_limit(example_vehicle, braking_corner, name):
    """ASD braking in the low-mu corner (the tyres at the friction limit while the speed falls):
    the adaptive and friction-estimating observers gain (laekf 19 %, laukf 35 %, fukf 20 % here;
    11-24 % with noise seed 1). The KF's and LAUKFe's errors there are their models' bias (3.0 and
    2.2 deg), which smoothing moves by under 1 % either way (not asserted)."""
    causal, smoothed, run = _rms_causal_smoothed(name, _observer_vehicle(example_vehicle), braking_corner)
    assert smoothed < 0.9 * causal, (name, causal, smoothed)
    assert run.diagnostics["smoothing_breaks"] == 0 and run.diagnostics["smoothing_covariance_repairs"] == 0
