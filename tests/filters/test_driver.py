"""The driver: ObserverRun contract, the low-speed hold, bad input, and repeated braking stops."""

from __future__ import annotations

import numpy as np
import pytest

from filters.driver import run_filter, run_observer, run_observer_batch
from filters.errors import EstimationError, SideslipError, UsageError
from filters.layout import MEASUREMENT_CHANNELS, OBSERVERS, STATE_NAMES, State
from filters.observers import Observer
from filters.truth import simulate_truth
from filters.tuning import load_tuning


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


@pytest.fixture(scope="module")
def stop_and_go(example_vehicle, tuning):
    """Brake from 15 m/s to 1 m/s (below min_speed), creep, accelerate back to 12 m/s; steering
    throughout (10 s at 100 Hz)."""
    t = np.arange(0.0, 10.0, 0.01)
    u = np.interp(t, [0, 1.5, 5, 6.5, 9.5, 10], [15, 15, 1.0, 1.0, 12, 12])
    d = 0.04 * np.sin(2 * np.pi * t / 4.0)
    slips = np.where(((t > 1.5) & (t < 5))[:, None], 0.08, 0.0) * np.ones(5)
    return simulate_truth(example_vehicle, t, u, d, extra_states=(0.5, 0.8, 5.0), slips=slips,
                          r_variances=tuning.r, seed=11)


@pytest.fixture(scope="module")
def stop_and_go_run(example_vehicle, tuning, stop_and_go):
    """``stop_and_go_run(name)``: the observer on ``stop_and_go`` with the presets (numpy, min_speed
    2 m/s), run once per observer for the module; the tests only read it (1 000 steps each, up to
    2 s of CPU: five tests used to recompute the same runs)."""
    runs = {}

    def run(name):
        if name not in runs:
            runs[name] = run_observer(name, example_vehicle, tuning, stop_and_go.time_s, stop_and_go.channels,
                                      min_speed_m_s=2.0, engine="numpy")
        return runs[name]

    return run


def test_observer_run_contract(stop_and_go, stop_and_go_run):
    for name in OBSERVERS:
        run = stop_and_go_run(name)
        N = stop_and_go.time_s.size
        assert run.name == name
        assert run.state_names[:8] == STATE_NAMES
        assert run.states.shape == run.covariance_diag.shape == (N, len(run.state_names))
        assert run.held.shape == run.nis.shape == (N,) and run.held.dtype == bool
        for key in ("covariance_repairs", "held_samples", "skipped_measurements", "elapsed_s", "steps"):
            assert key in run.diagnostics
        np.testing.assert_array_equal(run.beta1_rad, run.states[:, State.BETA1])
        assert np.all(np.isfinite(run.states)) and np.all(run.covariance_diag > 0)


@pytest.mark.parametrize("name", ["kf", "laukf", "fukf"])
def test_low_speed_hold_and_clean_reentry(stop_and_go, stop_and_go_run, name):
    run = stop_and_go_run(name)
    u = stop_and_go.channels["speed"]
    np.testing.assert_array_equal(run.held, u < 2.0)
    assert run.diagnostics["held_samples"] == int((u < 2.0).sum())
    assert run.diagnostics["steps"] == int((u >= 2.0).sum())
    held = np.flatnonzero(run.held)
    first, last = held[0], held[-1]
    # held: the state and covariance are frozen at the last filtered sample, no NIS
    np.testing.assert_array_equal(run.states[first:last + 1], np.broadcast_to(run.states[first - 1], (last - first + 1, run.states.shape[1])))
    np.testing.assert_array_equal(run.covariance_diag[first:last + 1], np.broadcast_to(run.covariance_diag[first - 1], (last - first + 1, run.states.shape[1])))
    assert np.all(np.isnan(run.nis[run.held])) and np.all(np.isfinite(run.nis[~run.held]))
    # re-entry is clean: finite, and the estimate tracks the truth again within a couple of seconds
    truth = stop_and_go.states[:, State.R1]
    after = slice(last + 200, None)
    assert np.all(np.isfinite(run.states))
    assert np.sqrt(np.mean((run.states[after, State.R1] - truth[after]) ** 2)) < 0.01


def test_covariances_stay_symmetric_positive_definite_over_repeated_braking_stops(example_vehicle, tuning):
    """48 s: two 24 s cycles of braking from 25 m/s to walking pace (held) and back, steering
    throughout, 20 Hz to keep the test short: the second stop starts from the state and covariance
    the first left. The truth of one cycle is tiled (the inputs are 24 s-periodic), noise is drawn
    fresh for the whole run. (Fifteen 40 s cycles, 10 minutes, cost a minute of the suite;
    hours-long logs are benchmarks/long_log.py's.)"""
    rate, cycle_s, cycles = 20.0, 24.0, 2
    t1 = np.arange(0.0, cycle_s, 1 / rate)
    u1 = np.interp(t1, [0, 4, 11, 13, 24], [25, 25, 1.5, 1.5, 25])
    d1 = 0.03 * np.sin(2 * np.pi * t1 / 4.0) + 0.01 * np.sin(2 * np.pi * t1 / 12.0)
    slips1 = np.where(((t1 > 4) & (t1 < 11))[:, None], 0.1, 0.0) * np.ones(5)
    one = simulate_truth(example_vehicle, t1, u1, d1, extra_states=(0.3, 0.8, 5.0), slips=slips1, oversample=8)
    t = np.arange(t1.size * cycles) / rate
    rng = np.random.default_rng(1)
    channels = {k: np.tile(v, cycles) for k, v in one.channels.items()}
    for j, name in enumerate(MEASUREMENT_CHANNELS):
        channels[name] = channels[name] + rng.standard_normal(t.size) * np.sqrt(tuning.r[j])
    for name, n_cycles in (("kf", cycles), ("laukfe", cycles), ("fukf", cycles), ("laekf", 1)):
        # the LAEKF (analytic Jacobians through RK4, the slowest per step) over one cycle only
        N = n_cycles * t1.size
        runs, P = run_filter(Observer(name, [example_vehicle], tuning), t[:N], {k: v[:N] for k, v in channels.items()},
                             full_covariance=True, engine="numpy")
        P = P[0]
        np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
        sd = np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))
        corr = P / (sd[:, :, None] * sd[:, None, :])
        assert np.linalg.eigvalsh(corr).min() > 0, name
        np.linalg.cholesky(P)          # every one of the 960 (kf, laukfe, fukf; 480 laekf) factorises
        assert runs[0].diagnostics["held_samples"] == n_cycles * int((u1 < 2.0).sum())
        assert runs[0].diagnostics["resets"] == 0
        assert np.all(np.isfinite(runs[0].states)), name


def test_bad_input_raises_sideslip_errors(example_vehicle, tuning, stop_and_go):
    t, ch = stop_and_go.time_s, stop_and_go.channels
    with pytest.raises(UsageError, match="unknown observer"):
        run_observer("ekf2", example_vehicle, tuning, t, ch, engine="numpy")
    with pytest.raises(EstimationError, match="speed"):
        run_observer("kf", example_vehicle, tuning, t, {k: v for k, v in ch.items() if k != "speed"}, engine="numpy")
    with pytest.raises(EstimationError, match="increasing"):
        run_observer("kf", example_vehicle, tuning, t[::-1], ch, engine="numpy")
    with pytest.raises(EstimationError, match="shape"):
        run_observer("kf", example_vehicle, tuning, t, {**ch, "steer": ch["steer"][:-1]}, engine="numpy")
    with pytest.raises(EstimationError, match="no measurement"):
        run_observer("kf", example_vehicle, tuning, t, {"speed": ch["speed"], "steer": ch["steer"]}, engine="numpy")
    with pytest.raises(EstimationError, match="min_speed|speed >="):
        run_observer("kf", example_vehicle, tuning, t, {**ch, "speed": np.full_like(t, 0.5)}, engine="numpy")
    with pytest.raises(UsageError):
        run_observer("kf", example_vehicle, tuning, t, ch, min_speed_m_s=0.0, engine="numpy")
    assert issubclass(EstimationError, SideslipError)


def test_a_speed_negative_throughout_is_said_to_be_inverted_or_reversing(example_vehicle, tuning, stop_and_go):
    t, ch = stop_and_go.time_s, stop_and_go.channels
    with pytest.raises(EstimationError, match=r"the speed is negative \(median -[0-9.]+ m/s\): an inverted source") as info:
        run_observer("kf", example_vehicle, tuning, t, {**ch, "speed": -np.abs(ch["speed"]) - 1.0}, engine="numpy")
    assert "lower min_speed" not in str(info.value)           # not the advice for a slow log
    with pytest.raises(EstimationError) as slow:
        run_observer("kf", example_vehicle, tuning, t, {**ch, "speed": np.full_like(t, 0.5)}, engine="numpy")
    assert "negative" not in str(slow.value) and "lower min_speed" in str(slow.value)


def test_nan_inputs_are_held_not_propagated(example_vehicle, tuning, stop_and_go):
    ch = dict(stop_and_go.channels)
    speed = ch["speed"].copy()
    steer = ch["steer"].copy()
    speed[100:110] = np.nan
    steer[300:305] = np.nan
    run = run_observer("laukf", example_vehicle, tuning, stop_and_go.time_s, {**ch, "speed": speed, "steer": steer}, engine="numpy")
    assert run.held[100:110].all() and run.held[300:305].all()
    assert np.all(np.isfinite(run.states))


def test_slip_channels_change_only_the_fukf(example_vehicle, tuning, stop_and_go, stop_and_go_run):
    ch = dict(stop_and_go.channels)
    assert any(k.startswith("slip_") for k in ch)
    no_slip = {k: v for k, v in ch.items() if not k.startswith("slip_")}
    t = stop_and_go.time_s
    for name, changes in (("laukf", False), ("fukf", True)):
        a = stop_and_go_run(name)
        b = run_observer(name, example_vehicle, tuning, t, no_slip, engine="numpy")
        assert (not np.array_equal(a.states, b.states)) == changes, name


def test_batch_of_logs_with_different_holds_equals_single_runs(example_vehicle, tuning, stop_and_go):
    """B logs of equal length whose speeds cross min_speed at different samples: per-variant hold and
    re-entry inside one vectorised pass give the single-run results."""
    t, ch = stop_and_go.time_s[:900], {k: v[:900] for k, v in stop_and_go.channels.items()}
    other = dict(ch)
    other["speed"] = np.where((t > 3.0) & (t < 3.6), 1.0, ch["speed"] + 1.5)  # a short stop of its own
    rows = {k: np.stack([ch[k], other[k]]) for k in ch}
    for name in ("kf", "laukf"):
        both = run_observer_batch(name, [example_vehicle] * 2, tuning, t, rows, engine="numpy")
        for b, single_ch in enumerate((ch, other)):
            single = run_observer(name, example_vehicle, tuning, t, single_ch, engine="numpy")
            np.testing.assert_array_equal(both[b].held, single.held)
            np.testing.assert_allclose(both[b].states, single.states, rtol=1e-9, atol=1e-12, err_msg=name)
    assert both[0].held.sum() != both[1].held.sum()


@pytest.mark.parametrize("engine", ["numpy", pytest.param("auto", marks=pytest.mark.xdist_group("numba-lanes-ekf"))])
def test_channels_shared_by_every_variant_equal_the_same_rows_given_per_variant(example_vehicle, tuning,
                                                                                 stop_and_go, engine):
    """(N,) channels are one row seen by every variant (the driver tests and looks them up once);
    the same values as (B, N) rows give the same run, diagnostics included. NaNs in a measurement
    and in a slip, a stop below min_speed and 9 variants (the lanes kernel with engine auto)."""
    t, ch = stop_and_go.time_s[:900], {k: np.array(v[:900]) for k, v in stop_and_go.channels.items()}
    ch["tractor_roll_rate"][200:230] = np.nan
    ch["slip_1r"] = np.where(np.arange(t.size) % 50 == 0, np.nan, 0.02)
    vehicles = [example_vehicle.with_changes(**{"tractor.mass": example_vehicle.tractor.mass * f})
                for f in np.linspace(0.8, 1.2, 9)]
    shared = run_observer_batch("laukf", vehicles, tuning, t, ch, engine=engine)
    rows = run_observer_batch("laukf", vehicles, tuning, t, {k: np.tile(v, (9, 1)) for k, v in ch.items()},
                              engine=engine)
    for a, b in zip(shared, rows):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.held, b.held)
        keep = {k: v for k, v in a.diagnostics.items() if k != "elapsed_s"}
        assert keep == {k: v for k, v in b.diagnostics.items() if k != "elapsed_s"}
    assert shared[0].diagnostics["held_samples"] > 0 and shared[0].diagnostics["skipped_measurements"] == 30
    assert not np.array_equal(shared[0].states, shared[-1].states)     # the variants differ


def test_speed_rate_terms_act_only_when_the_speed_changes(example_vehicle, tuning, stop_and_go, stop_and_go_run):
    """speed_rate_terms = true (u' beta in a_i, tested in test_observer_model.py) changes the estimate
    while braking and leaves a constant-speed run exactly as it was."""
    from dataclasses import replace

    with_terms = replace(tuning, speed_rate_terms=True)
    t, ch = stop_and_go.time_s, stop_and_go.channels
    braking = (t > 2.0) & (t < 5.0)
    a = stop_and_go_run("laukf")
    b = run_observer("laukf", example_vehicle, with_terms, t, ch, engine="numpy")
    assert np.abs(a.beta1_rad[braking] - b.beta1_rad[braking]).max() > 1e-4
    # 15 m/s before braking, and a constant-speed run: the same to rounding
    np.testing.assert_allclose(a.beta1_rad[t < 1.4], b.beta1_rad[t < 1.4], rtol=1e-10, atol=1e-15)
    steady = {**ch, "speed": np.full_like(t, 15.0)}
    np.testing.assert_allclose(run_observer("kf", example_vehicle, tuning, t, steady, engine="numpy").states,
                               run_observer("kf", example_vehicle, with_terms, t, steady, engine="numpy").states, rtol=1e-10, atol=1e-15)


@pytest.mark.parametrize("name", ["kf", "laekf", "laukf"])
def test_innovation_gate_rejects_a_yaw_rate_glitch_only_when_enabled(example_vehicle, tuning, stop_and_go, name):
    """One 10 ms sample of 3 rad/s yaw rate: with the presets' gate the row is taken at a variance
    raised to the gate (counted) and the estimate barely moves; with the gate off (0, the paper) it
    is taken at face value. The first 4 s of the log (the glitch at 1.0 s, at constant speed, judged
    over the next 1 s)."""
    from dataclasses import replace

    t, ch = stop_and_go.time_s[:400], {k: v[:400] for k, v in stop_and_go.channels.items()}
    clean = run_observer(name, example_vehicle, tuning, t, ch, engine="numpy")
    k = 100
    glitch = {**ch, "tractor_yaw_rate": ch["tractor_yaw_rate"].copy()}
    glitch["tractor_yaw_rate"][k] = 3.0
    off = run_observer(name, example_vehicle, replace(tuning, innovation_gate=0.0), t, glitch, engine="numpy")
    on = run_observer(name, example_vehicle, tuning, t, glitch, engine="numpy")
    assert tuning.innovation_gate > 0
    after = slice(k, k + 100)
    dev_off = np.abs(off.beta1_rad[after] - clean.beta1_rad[after]).max()
    dev_on = np.abs(on.beta1_rad[after] - clean.beta1_rad[after]).max()
    assert off.diagnostics["gated_measurements"] == 0
    assert on.diagnostics["gated_measurements"] >= 1
    assert dev_on < 0.1 * dev_off, (dev_on, dev_off)
    assert np.degrees(dev_off) > 0.2
