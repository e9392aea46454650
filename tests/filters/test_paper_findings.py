"""The paper's Section 4 findings, reproduced on truth from the observer model with Fancher tyres.

These can fail: they compare observers with each other on the same noisy data (experiment preset,
100 Hz, 88 km/h, open-loop steering), not against hard-coded numbers. On suite_engine's choice of
engine (the findings are the observers', the same on both engines).
"""

from __future__ import annotations

import numpy as np
import pytest

from filters.driver import run_observer
from filters.layout import State
from filters.truth import j_turn_steer, lane_change_steer, simulate_truth
from filters.tuning import load_tuning
from suite_engine import engine_for

RATE = 100.0


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


def _rms(run, truth):
    return float(np.sqrt(np.mean(np.degrees(run.beta1_rad - truth.states[:, State.BETA1]) ** 2)))


def _case(vehicle, tuning, steer, mu):
    t = np.arange(0.0, 14.0, 1.0 / RATE)
    return simulate_truth(vehicle, t, np.full_like(t, 24.4), steer(t), extra_states=(mu, 0.8, 5.0),
                          r_variances=tuning.r, seed=4, oversample=2)


def test_eigenvalue_cap_removes_the_laukf_drift_in_the_steady_high_mu_j_turn(example_vehicle, tuning):
    truth = _case(example_vehicle, tuning, lambda t: j_turn_steer(t, start_s=2.0, ramp_s=1.0, amplitude_rad=0.018), 0.8)
    runs = {n: run_observer(n, example_vehicle, tuning, truth.time_s, truth.channels, engine=engine_for()) for n in ("kf", "laukf", "laukfe")}
    err = {n: _rms(r, truth) for n, r in runs.items()}
    assert err["laukfe"] < 0.3 * err["laukf"], err           # Section 4.3
    assert err["kf"] < 0.2, err                              # below the limit the KF is accurate
    assert runs["laukfe"].diagnostics["eigenvalue_caps"] > 0


def test_kf_fails_at_low_mu_where_the_adaptive_and_fancher_observers_do_not(example_vehicle, tuning):
    truth = _case(example_vehicle, tuning, lambda t: lane_change_steer(t, start_s=2.0, period_s=2.5, amplitude_rad=0.03), 0.2)
    err = {n: _rms(run_observer(n, example_vehicle, tuning, truth.time_s, truth.channels, engine=engine_for()), truth)
           for n in ("kf", "laukf", "fukf")}
    assert err["laukf"] < 0.3 * err["kf"] and err["fukf"] < 0.3 * err["kf"], err
    assert err["laukf"] < 0.15 and err["fukf"] < 0.15, err
