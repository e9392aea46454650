"""Robust estimation: the innovation gate (filters.kalman.gate_rows) and absurd or non-finite input.

Oracles: the gate's definition (a row beyond G standard deviations gets the variance (y / G)^2,
so its normalised innovation is exactly G); the same log without the corruption; the truth of the
observer model (filters.truth) across a step in road friction. On suite_engine's choice (the
compiled kernels once cached, else numpy; tests/filters/test_compiled.py holds the two to the
same).
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from filters.driver import MAX_ABS_SLIP, MAX_SPEED_M_S, MAX_STEER_RAD, run_observer
from filters.kalman import gate_rows
from filters.layout import OBSERVERS
from filters.truth import j_turn_steer, lane_change_steer, simulate_truth
from filters.tuning import load_tuning
from suite_engine import engine_for


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


def test_the_presets_gate_by_default():
    for preset in ("experiment", "simulation"):
        assert load_tuning(preset).innovation_gate >= 1.0


def test_a_row_beyond_the_gate_is_raised_to_the_gate_and_one_that_cannot_be_is_dropped():
    S = np.array([[[4.0, 1.0, 0.5], [1.0, 9.0, 0.2], [0.5, 0.2, 1.0]]] * 2)
    mask = np.array([[True, True, True], [True, True, False]])
    y = np.array([[1.0, 30.0, 1e200], [np.nan, -15.0, 50.0]])
    S2, mask2, gated = gate_rows(y, S, mask, 5.0)
    # within the gate (|1| <= 5 * 2, |-15| <= 5 * 3): untouched; absent rows are never gated
    np.testing.assert_array_equal(gated, [[False, True, True], [True, False, False]])
    assert S2[0, 1, 1] == pytest.approx((30.0 / 5.0) ** 2)
    assert abs(y[0, 1]) / np.sqrt(S2[0, 1, 1]) == pytest.approx(5.0)          # exactly at the gate
    # (1e200 / 5)^2 overflows and a NaN innovation has no size: those rows are dropped instead
    np.testing.assert_array_equal(mask2, [[True, True, False], [False, True, False]])
    off_diagonal = ~np.eye(3, dtype=bool)
    np.testing.assert_array_equal(S2[:, off_diagonal], S[:, off_diagonal])
    np.testing.assert_array_equal(S2[1], S[1])
    assert S[0, 1, 1] == 9.0                                                  # the input is not changed
    inside, inside_mask, none = gate_rows(np.array([[1.0, 2.0, 0.5]]), S[:1], mask[:1], 5.0)
    assert inside is S[:1] or np.array_equal(inside, S[:1])
    assert not none.any() and inside_mask.all()


@pytest.fixture(scope="module")
def lane_change(example_vehicle, tuning):
    """3 s at 20 m/s, a lane change from 0.5 s, noisy measurements (the observer model's truth)."""
    t = np.arange(0.0, 3.0, 0.01)
    return simulate_truth(example_vehicle, t, np.full_like(t, 20.0), lane_change_steer(t, start_s=0.5, period_s=2.5),
                          extra_states=(0.8, 0.8, 5.0), r_variances=tuning.r, seed=4)


@pytest.fixture(scope="module")
def clean_runs(example_vehicle, tuning, lane_change):
    t, ch = lane_change.time_s, lane_change.channels
    return {name: run_observer(name, example_vehicle, tuning, t, ch, engine=engine_for()) for name in OBSERVERS}


def _corrupted(channels):
    """Every kind of bad value the filters may meet, one after another (sample indices at 100 Hz)."""
    ch = {k: np.array(v, dtype=float) for k, v in channels.items()}
    ch["tractor_yaw_rate"][60] = 1e30
    ch["tractor_lat_accel"][70] = -1e30
    ch["trailer_yaw_rate"][80] = 1e300               # (y / gate)^2 overflows: the row is dropped
    ch["trailer_lat_accel"][90:110] = np.inf         # a non-finite burst in a measurement
    ch["tractor_roll_rate"][100:130] = np.nan
    ch["steer"][120] = 1e30                          # absurd inputs: held samples
    ch["speed"][130] = 1e30
    ch["speed"][140:150] = np.nan                    # a non-finite burst in an input
    ch["steer"][150:155] = -np.inf
    ch["slip_1r"][160] = 1e30                        # taken as 0
    return ch


@pytest.mark.parametrize("name", OBSERVERS)
def test_absurd_values_and_non_finite_bursts_leave_every_observer_finite_and_on_track(
        example_vehicle, tuning, lane_change, clean_runs, name):
    t = lane_change.time_s
    with warnings.catch_warnings():
        warnings.simplefilter("error")           # not one numpy warning either
        run = run_observer(name, example_vehicle, tuning, t, _corrupted(lane_change.channels), engine=engine_for())
    clean = clean_runs[name]
    assert np.isfinite(run.states).all() and np.isfinite(run.covariance_diag).all()
    assert (run.covariance_diag > 0).all()
    d = run.diagnostics
    assert d["resets"] == 0
    assert d["gated_measurements"] >= 3                        # the three absurd measurement values
    assert d["implausible_inputs"] == 3                        # steer 1e30, speed 1e30, slip 1e30
    assert run.held[120] and run.held[130] and run.held[140:155].all() and not run.held[160]
    # the estimate stays with the clean run's while it happens and is back on it by the end
    during = np.abs(run.beta1_rad[50:170] - clean.beta1_rad[50:170]).max()
    end = np.abs(run.beta1_rad[-50:] - clean.beta1_rad[-50:]).max()
    assert np.degrees(during) < 0.25, np.degrees(during)
    assert np.degrees(end) < 0.05, np.degrees(end)


def test_the_domain_bounds_are_physical():
    assert 50.0 <= MAX_SPEED_M_S <= 150.0           # above any road vehicle, far above a truck
    assert MAX_STEER_RAD == pytest.approx(np.pi / 2)
    assert MAX_ABS_SLIP == 1.0                      # a locked wheel


@pytest.fixture(scope="module")
def friction_step(example_vehicle, tuning):
    """Steady cornering at 20 m/s (2.9 m/s^2) when the road's friction falls from 0.8 to 0.12 at
    t = 3 s: the combination slides (sideslip to -15 deg by the end) and every observer's
    innovations stay large for many samples while its model catches up."""
    t = np.arange(0.0, 6.0, 0.01)
    d = j_turn_steer(t, start_s=0.5, ramp_s=1.0, amplitude_rad=0.03)
    mu = np.where(t < 3.0, 0.8, 0.12)
    extra = np.stack([mu, np.full_like(t, 0.8), np.full_like(t, 5.0)], axis=1)
    return simulate_truth(example_vehicle, t, np.full_like(t, 20.0), d, extra_states=extra, r_variances=tuning.r,
                          seed=3)


@pytest.mark.parametrize("name", ["laukf", "fukf"])
def test_a_step_in_friction_is_followed_not_locked_out(example_vehicle, tuning, friction_step, name):
    """After the step the innovations are large for many samples. A gate that dropped them would
    lock the filter out of the change; this one raises their variance, so even at the tightest
    threshold allowed (1 sigma: most rows gated) the observer follows the slide."""
    t, ch = friction_step.time_s, friction_step.channels
    truth = friction_step.states[:, 2]
    after = t >= 3.0

    def rms_after(gate):
        run = run_observer(name, example_vehicle, replace(tuning, innovation_gate=gate), t, ch, engine=engine_for())
        return np.degrees(np.sqrt(np.mean((run.beta1_rad[after] - truth[after]) ** 2))), run

    off, _ = rms_after(0.0)
    preset, _ = rms_after(tuning.innovation_gate)
    tight, run = rms_after(1.0)
    # the slide: what an observer locked out at the step (holding its estimate of then) would miss
    slide = np.degrees(np.sqrt(np.mean((truth[after] - truth[np.argmax(after)]) ** 2)))
    assert np.degrees(np.abs(truth[-1])) > 5.0 and slide > 2.0, slide
    assert run.diagnostics["gated_measurements"] > 0.2 * run.diagnostics["steps"]
    assert preset <= 1.03 * off + 1e-3, (preset, off)
    assert tight < 0.15 * slide, (tight, off, slide)
