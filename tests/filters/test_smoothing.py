"""The fixed-interval smoothers (filters/smoothing.py): oracles, held samples, and RMS on the plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from filters.driver import run_filter
from filters.layout import MEASUREMENT_CHANNELS, State
from filters.observers import DEFINITIONS, Definition, Observer
from filters.smoothing import PredictionRecorder, cross_covariance, run_smoother, smooth_observer, transition_moments
from filters.truth import j_turn_steer, lane_change_steer, simulate_truth
from filters.tuning import load_tuning
from filters.tyres import LinearTyres

DT = 0.01


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


@pytest.fixture(scope="module")
def lane_change(example_vehicle, tuning):
    """1.2 s at 100 Hz of a lane change at 20 m/s, noisy measurements from the observer's model."""
    t = np.arange(0.0, 1.2, DT)
    u = np.full(t.size, 20.0)
    d = lane_change_steer(t, start_s=0.1, period_s=1.0, amplitude_rad=0.03)
    return simulate_truth(example_vehicle, t, u, d, extra_states=(0.6, 0.8, 5.0), r_variances=tuning.r, seed=3)


def _recording_kf(obs: Observer):
    """Wrap obs.update to record the linear measurement model of each update: (k-order list)."""
    updates = []
    original = obs.update

    def update(x, P, terms, delta, slips, z, mask, active):
        C, D = obs._output_matrices(terms)
        updates.append((C[0].copy(), (D[0] * delta[0]).copy(), z[0].copy(), mask[0].copy()))
        return original(x, P, terms, delta, slips, z, mask, active)

    obs.update = update
    return updates


def test_rts_equals_the_batch_least_squares_solution(example_vehicle, tuning, lane_change):
    """Oracle: on the linear-Gaussian model of the KF (its own Phi, Gamma, Qd, C, D, R, x0, P0) the
    RTS smoother's means and covariances are the dense information-form batch solution."""
    tun = dataclasses.replace(tuning, innovation_gate=0.0)
    obs = Observer("kf", [example_vehicle], tun)
    updates = _recording_kf(obs)
    transitions = []
    N = 40
    t = lane_change.time_s[:N]
    ch = {k: v[:N] for k, v in lane_change.channels.items()}
    # a missing yaw rate sample: the masked rows must be left out of both
    ch["tractor_yaw_rate"] = ch["tractor_yaw_rate"].copy()
    ch["tractor_yaw_rate"][10] = np.nan
    rec = PredictionRecorder(obs, N)

    def on_predict(k, x_prev, P_prev, x_pred, P_pred, terms, delta, slips, dt, substeps, mask):
        Phi, Gam = obs._kf_discrete(terms, dt, substeps)
        transitions.append((Phi[0].copy(), (Gam[0] * delta[0]).copy(), tun.discrete_q(obs.q, dt)[0]))
        rec(k, x_prev, P_prev, x_pred, P_pred, terms, delta, slips, dt, substeps, mask)

    runs, P_f = run_filter(obs, t, ch, full_covariance=True, engine="numpy", on_predict=on_predict)
    assert len(updates) == N and len(transitions) == N - 1
    from filters.smoothing import rts_backward
    xs, Ps, counts = rts_backward(obs, np.stack([r.states for r in runs]), P_f, rec)

    n = obs.model.n
    J = np.zeros((N * n, N * n))
    h = np.zeros(N * n)

    def add(rows_op, info, target):
        """Add the residual (rows_op @ X - target) with information matrix ``info``."""
        J[...] += rows_op.T @ info @ rows_op
        h[...] += rows_op.T @ info @ target

    E0 = np.zeros((n, N * n))
    E0[:, :n] = np.eye(n)
    add(E0, np.linalg.inv(obs.P0[0]), obs.x0[0])
    for k, (Phi, w, Q) in enumerate(transitions):
        op = np.zeros((n, N * n))
        op[:, (k + 1) * n:(k + 2) * n] = np.eye(n)
        op[:, k * n:(k + 1) * n] = -Phi
        add(op, np.linalg.inv(Q), w)
    R = obs.R
    for k, (C, Dd, z, mask) in enumerate(updates):
        rows = np.flatnonzero(mask)
        op = np.zeros((rows.size, N * n))
        op[:, k * n:(k + 1) * n] = C[rows]
        add(op, np.linalg.inv(R[np.ix_(rows, rows)]), z[rows] - Dd[rows])
    # scaled solve (the states' magnitudes differ)
    s = 1.0 / np.sqrt(np.diag(J))
    Js = J * s[:, None] * s[None, :]
    cov = np.linalg.inv(Js) * s[:, None] * s[None, :]
    X = cov @ h
    X = X.reshape(N, n)
    sd = np.sqrt(np.diagonal(Ps[0], axis1=-2, axis2=-1))
    np.testing.assert_allclose((xs[0] - X) / sd, 0.0, atol=1e-6)
    blocks = np.stack([cov[k * n:(k + 1) * n, k * n:(k + 1) * n] for k in range(N)])
    np.testing.assert_allclose(Ps[0], blocks, rtol=1e-6, atol=1e-6 * np.abs(blocks).max(axis=(1, 2))[:, None, None].min())
    np.testing.assert_allclose(np.diagonal(Ps[0], axis1=-2, axis2=-1), np.diagonal(blocks, axis1=-2, axis2=-1),
                               rtol=1e-6)
    # and the filtered estimate at the last sample is the smoothed one (nothing after it)
    np.testing.assert_array_equal(xs[0, -1], runs[0].states[-1])
    assert counts["smoothing_covariance_repairs"][0] == 0 and counts["smoothing_breaks"][0] == 0


def test_unscented_rts_on_the_linear_model_equals_rts(example_vehicle, tuning, lane_change):
    """URTSS of a UKF on the linear tyre law and the small-angle h equals the KF's RTS to rounding."""
    kf = Observer("kf", [example_vehicle], tuning)
    ukf = Observer("kf", [example_vehicle], tuning, definition=Definition(LinearTyres, "ukf"))
    kf.small_angle = ukf.small_angle = True
    (kc, ks), = run_smoother(kf, lane_change.time_s, lane_change.channels)
    (uc, us), = run_smoother(ukf, lane_change.time_s, lane_change.channels)
    assert ks.diagnostics["smoother"] == "RTS" and us.diagnostics["smoother"] == "URTSS"
    scale = np.sqrt(ks.covariance_diag)
    np.testing.assert_allclose((uc.states - kc.states) / scale, 0.0, atol=1e-6)
    np.testing.assert_allclose((us.states - ks.states) / scale, 0.0, atol=1e-6)
    np.testing.assert_allclose(us.covariance_diag, ks.covariance_diag, rtol=1e-6)
    # smoothing used the data after each sample: the variance fell everywhere but at the end
    assert np.all(ks.covariance_diag[:-1] <= kc.covariance_diag[:-1] * (1 + 1e-9))
    assert np.mean(ks.covariance_diag[:-1] < kc.covariance_diag[:-1]) > 0.9


@pytest.mark.parametrize("name", ["laekf", "laukf", "fukf"])
def test_cross_covariance_repeats_the_filters_own_prediction(example_vehicle, tuning, lane_change, name):
    """The recorder's predicted (m, P^-) are the filter's; the cross covariance's sigma points /
    Jacobian are those of the same predict: for the UKF C equals the unscented cross covariance
    recomputed from scratch, for the EKF P F^T with F by finite differences."""
    obs = Observer(name, [example_vehicle], tuning)
    N = 30
    rec = PredictionRecorder(obs, N)
    seen = []

    def on_predict(k, x_prev, P_prev, *rest):
        rec(k, x_prev, P_prev, *rest)
        if k == 20:
            seen.append((x_prev.copy(), P_prev.copy(), rest))

    runs, P_f = run_filter(obs, lane_change.time_s[:N], {k: v[:N] for k, v in lane_change.channels.items()},
                           full_covariance=True, engine="numpy", on_predict=on_predict)
    assert rec.predicted[0, 1:].all() and not rec.predicted[0, 0]
    x_prev, P_prev, (x_pred, P_pred, terms, delta, slips, dt, subs, mask) = seen[0]
    np.testing.assert_array_equal(x_prev[0], runs[0].states[19])
    np.testing.assert_array_equal(P_prev[0], P_f[0, 19])
    C, P_joint = transition_moments(obs, x_prev, P_prev, terms, delta, slips, dt, subs)
    # no eigenvalue cap here: the transform's P^- is the filter's (the clamps move the mean only)
    np.testing.assert_allclose(P_joint, P_pred, rtol=1e-9, atol=1e-12 * np.abs(P_pred).max())
    np.testing.assert_allclose(rec.G[:, 20] @ P_joint, C, rtol=1e-6, atol=1e-9 * np.abs(C).max())
    if name == "laekf":
        F = np.empty((obs.model.n, obs.model.n))
        for j in range(obs.model.n):
            step = 1e-6 * max(np.sqrt(P_prev[0, j, j]), 1e-9)
            xp, xm = x_prev.copy(), x_prev.copy()
            xp[0, j] += step
            xm[0, j] -= step
            fp = obs.model.f(terms, xp[:, None], delta, slips, dt, subs)[0, 0]
            fm = obs.model.f(terms, xm[:, None], delta, slips, dt, subs)[0, 0]
            F[:, j] = (fp - fm) / (2 * step)
        expected = P_prev[0] @ F.T
    else:
        wm, wc, gamma, _ = obs.weights
        L = np.linalg.cholesky(P_prev[0][::-1, ::-1])[::-1, ::-1]
        X = np.concatenate([x_prev, x_prev + gamma * L.T, x_prev - gamma * L.T])
        Y = obs.model.f(terms, X[None], delta, slips, dt, subs)[0]
        m = wm @ Y
        expected = ((X - x_prev) * wc[:, None]).T @ (Y - m)
        if not DEFINITIONS[name].friction_clamp:
            np.testing.assert_allclose(rec.x_pred[0, 20], m, rtol=1e-9, atol=1e-12)
    scale = np.sqrt(np.outer(np.diag(P_prev[0]), np.diag(P_pred[0])))
    np.testing.assert_allclose(C[0] / scale, expected / scale, atol=1e-6)


def test_held_samples_pass_through_and_the_last_sample_is_the_filter(example_vehicle, tuning):
    """A stop below min speed: the smoothed state is frozen over the held samples (at the value the
    re-entry's smoothing gives the last held one); the last sample equals the filter."""
    t = np.arange(0.0, 3.0, DT)
    u = np.interp(t, [0, 0.8, 1.2, 1.8, 2.2, 3.0], [12, 12, 1.0, 1.0, 10, 10])
    d = 0.03 * np.sin(2 * np.pi * t / 1.5)
    truth = simulate_truth(example_vehicle, t, u, d, extra_states=(0.6, 0.8, 5.0), r_variances=tuning.r, seed=5)
    for name in ("kf", "laukf"):
        causal, smoothed = smooth_observer(name, example_vehicle, tuning, t, truth.channels)
        held = np.flatnonzero(causal.held)
        assert held.size > 20
        first, last = held[0], held[-1]
        np.testing.assert_array_equal(smoothed.states[first - 1:last + 1],
                                      np.broadcast_to(smoothed.states[last], (last - first + 2, smoothed.states.shape[1])))
        np.testing.assert_array_equal(smoothed.held, causal.held)
        np.testing.assert_array_equal(smoothed.states[-1], causal.states[-1])
        assert smoothed.name == name and smoothed.diagnostics["smoother"] == ("RTS" if name == "kf" else "URTSS")
        assert np.all(np.isfinite(smoothed.states)) and np.all(smoothed.covariance_diag > 0)


def test_a_single_sample_smooths_to_the_filter(example_vehicle, tuning, lane_change):
    ch = {k: v[:1] for k, v in lane_change.channels.items()}
    for name in ("kf", "laekf", "fukf"):
        causal, smoothed = smooth_observer(name, example_vehicle, tuning, lane_change.time_s[:1], ch)
        np.testing.assert_array_equal(smoothed.states, causal.states)
        np.testing.assert_array_equal(smoothed.covariance_diag, causal.covariance_diag)


def test_cross_covariance_of_the_kf_is_p_phi_transpose(example_vehicle, tuning):
    obs = Observer("kf", [example_vehicle], tuning)
    terms = obs.model.terms(np.array([15.0]))
    rng = np.random.default_rng(1)
    A = rng.normal(size=(8, 8))
    P = (A @ A.T + np.eye(8))[None] * 1e-4
    x = rng.normal(size=(1, 8)) * 0.01
    Phi, _ = obs._kf_discrete(terms, DT, np.array([1]))
    C = cross_covariance(obs, x, P, terms, np.array([0.01]), np.zeros((1, 5)), DT, np.array([1]))
    np.testing.assert_allclose(C, P @ Phi.mT, rtol=1e-12)


def test_smoothing_lowers_the_error_on_data_from_the_observers_model(example_vehicle, tuning):
    """A lane change at 20 m/s, mu 0.8 (the Fancher tyre of filters.truth, well below the limit),
    four noise draws as one batch of variants: every smoother lowers the mean square error of the
    tractor sideslip over the draws, the KF's and the FUKF's (whose tyre laws fit these small slips
    best) by at least 20 %; the linear-adaptive observers' gain varies with the draw (0.4-0.95 of
    the causal MSE over seeds 8-10). On the independent plant near the limit smoothing does not
    always lower it: docs/observers.md, "Smoothing"."""
    t = np.arange(0.0, 3.0, DT)
    u = np.full(t.size, 20.0)
    d = lane_change_steer(t, start_s=0.3, period_s=2.0, amplitude_rad=0.015)
    clean = simulate_truth(example_vehicle, t, u, d, extra_states=(0.8, 0.8, 5.0))
    draws = 4
    rng = np.random.default_rng(8)
    channels = {k: np.broadcast_to(v, (draws, t.size)) for k, v in clean.channels.items()}
    for j, name in enumerate(MEASUREMENT_CHANNELS):
        channels[name] = clean.clean[:, j] + rng.standard_normal((draws, t.size)) * np.sqrt(tuning.r[j])
    beta = clean.states[:, State.BETA1]
    for name in ("kf", "laekf", "laukf", "laukfe", "fukf"):
        pairs = run_smoother(Observer(name, [example_vehicle] * draws, tuning), t, channels)
        causal = np.mean([np.mean((c.beta1_rad - beta) ** 2) for c, _ in pairs])
        smoothed = np.mean([np.mean((s.beta1_rad - beta) ** 2) for _, s in pairs])
        assert smoothed < (0.8 if name in ("kf", "fukf") else 1.0) * causal, (name, np.sqrt(causal), np.sqrt(smoothed))


def test_the_eigenvalue_cap_keeps_the_smoothed_covariance_bounded(example_vehicle):
    """LAUKFe in a J-turn at mu 0.2 (observer-model truth), `simulation` tuning: its cap lowers the
    P^- the filter goes on with, not the cross covariance; the gain is formed from the transform's
    own (uncapped) P^-, so P_s stays positive definite and below the filtered P (a gain from the
    capped P^- needed 250 covariance repairs here and, over 8 s, reached variances of 1e194)."""
    tun = load_tuning("simulation")
    t = np.arange(0.0, 4.0, DT)
    d = j_turn_steer(t, start_s=1.0, ramp_s=1.0, amplitude_rad=0.03)
    truth = simulate_truth(example_vehicle, t, np.full(t.size, 24.0), d, extra_states=(0.2, 0.8, 5.0),
                           r_variances=tun.r, seed=2)
    causal, smoothed = smooth_observer("laukfe", example_vehicle, tun, t, truth.channels)
    assert causal.diagnostics["eigenvalue_caps"] > 0
    assert smoothed.diagnostics["smoothing_covariance_repairs"] == 0
    assert smoothed.diagnostics["smoothing_breaks"] == 0
    assert np.all(smoothed.covariance_diag <= causal.covariance_diag * (1 + 1e-6))
    assert np.all(np.isfinite(smoothed.states))


def test_a_stiffness_on_its_bound_does_not_drag_the_smoothed_sideslip_away(example_vehicle, tuning):
    """J-turn at mu 0.2 (observer-model truth, Fancher tyre) with the stiffness floor raised to 0.7
    C0, which the sliding tyres' secant stiffness falls below: the filter sits on the floor (200
    clamps) and so does the smoothed estimate. The recursion carries the unclamped mean: clamping
    it there moved dC onto the bound without the states correlated with it, and the cross gains
    pushed beta further every step (the LAEKF's smoothed RMS 6x the causal, the LAUKF's 1.7x; now
    1.2x and 0.96x: the floor is a model error the smoother cannot remove)."""
    observers = {k: (dataclasses.replace(v, stiffness_range=(0.7, 3.0)) if k in ("laekf", "laukf") else v)
                 for k, v in tuning.observers.items()}
    tun = dataclasses.replace(tuning, observers=observers)
    t = np.arange(0.0, 3.0, DT)
    d = j_turn_steer(t, start_s=0.5, ramp_s=0.5, amplitude_rad=0.04)
    truth = simulate_truth(example_vehicle, t, np.full(t.size, 20.0), d, extra_states=(0.2, 0.8, 5.0),
                           r_variances=tun.r, seed=4)
    beta = truth.states[:, State.BETA1]
    for name in ("laekf", "laukf"):
        causal, smoothed = smooth_observer(name, example_vehicle, tun, t, truth.channels)
        assert causal.diagnostics["stiffness_clamps"] > 100 and smoothed.diagnostics["smoothing_clamps"] > 100
        rms_c, rms_s = (float(np.sqrt(np.mean((r.beta1_rad - beta) ** 2))) for r in (causal, smoothed))
        assert rms_s < 1.3 * rms_c, (name, np.degrees(rms_c), np.degrees(rms_s))
        lo = observers[name].stiffness_range[0]
        dC = smoothed.states[:, len(smoothed.state_names) - 3:]
        c0 = Observer(name, [example_vehicle], tun).model.tyres.adaptive_group_stiffness()[0]
        assert np.all(dC >= (lo - 1.0) * c0 * (1 + 1e-9))        # the written estimate is clamped
