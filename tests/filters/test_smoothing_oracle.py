"""Independent oracles for the nonlinear smoothers of filters/smoothing.py, on a record at the limit.

The unscented RTS smoother (laukf, fukf) against filterpy's ``UnscentedKalmanFilter`` and its
``rts_smoother``, and the extended RTS smoother (laekf) against the textbook ERTS with a
finite-difference Jacobian. Both oracles get only the observer's f and h (filters.discrete, with
the transition k -> k+1 driven by the inputs of sample k: speed, steer, slips, zero-order hold),
Q_d, R, x0, P0 and the sigma-point set; the time indexing, the gain, the process noise in it and
the state written out are theirs. A J-turn at mu 0.2 from the observer's own model (Fancher tyre,
filters.truth) so that the tyres saturate and the adaptive states move, 1 s at 100 Hz.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from filters.driver import run_filter
from filters.kalman import sigma_factor
from filters.layout import State
from filters.observers import Observer
from filters.smoothing import PredictionRecorder, rts_backward, run_smoother
from filters.truth import j_turn_steer, simulate_truth
from filters.tuning import load_tuning
from filters.tyres import Friction

DT = 0.01
SPEED_M_S = 20.0


@pytest.fixture(scope="module")
def tuning():
    # no innovation gate: the oracles are the textbook filters (no gated row occurs here anyway)
    return dataclasses.replace(load_tuning("experiment"), innovation_gate=0.0)


@pytest.fixture(scope="module")
def j_turn(example_vehicle, tuning):
    t = np.arange(0.0, 1.0, DT)
    d = j_turn_steer(t, start_s=0.2, ramp_s=0.5, amplitude_rad=0.04)
    return simulate_truth(example_vehicle, t, np.full(t.size, SPEED_M_S), d, extra_states=(0.2, 0.8, 5.0),
                          r_variances=tuning.resolve(example_vehicle).r, seed=5)


def _ours(obs: Observer, truth):
    """Our filtered run (x_f (N, n), P_f (N, n, n)) and smoothed run (x_s, P_s) of one variant."""
    rec = PredictionRecorder(obs, truth.time_s.size)
    runs, P_f = run_filter(obs, truth.time_s, truth.channels, full_covariance=True, engine="numpy", on_predict=rec)
    x_f = runs[0].states[None]
    x_s, P_s, counts = rts_backward(obs, x_f, P_f, rec)
    return runs[0], x_f[0], P_f[0], x_s[0], P_s[0], counts


def _transition(obs: Observer, truth):
    """The oracles' f(x, k) (x_k -> x_k+1 with the inputs of sample k held over the step) and h(x, k)
    of one point, and ``last`` (a list): where the point is a row of the set last[0] (S, n), f and
    h of the whole set are evaluated in one call of the model and cached for the other rows (the
    same values, ~20x faster than a call per point)."""
    ch = truth.channels
    slips = np.stack([ch[name] for name in obs.layout.slip_channels], axis=-1)
    cache: dict = {}
    last: list = [np.empty((0, obs.model.n))]

    def lookup(x, k, which):
        x, k = np.asarray(x, float), int(k)
        if (k, x.tobytes()) not in cache:
            X = last[0] if (last[0] == x).all(axis=1).any() else x[None]
            terms, steer, slip = obs.model.terms(np.array([ch["speed"][k]])), np.array([ch["steer"][k]]), slips[k][None]
            F = obs.model.f(terms, X[None], steer, slip, DT, 1)[0]
            H = obs.model.h(terms, X[None], steer, slip)[0]
            cache.update({(k, row.tobytes()): (fx, hx) for row, fx, hx in zip(X, F, H)})
        return cache[k, x.tobytes()][which]

    return (lambda x, k: lookup(x, k, 0)), (lambda x, k: lookup(x, k, 1)), last


def _moved(a, b, P, j):
    """max |a_j - b_j| / sd_j over the record, sd from P (N, n, n)."""
    return np.max(np.abs(a[:, j] - b[:, j]) / np.sqrt(P[:, j, j]))


def _scaled_error(a, b, P):
    sd = np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))
    return np.max(np.abs(a - b) / sd)


@pytest.mark.parametrize("name", ["laukf", "fukf"])
def test_unscented_rts_equals_filterpys_filter_and_rts_smoother(example_vehicle, tuning, j_turn, name):
    """filterpy's UKF (our sigma-point set and square root, the points redrawn for the update as
    ours does, the observer's clamps on the estimate) and its ``rts_smoother`` give our filtered
    and smoothed means and covariances to rounding (the fukf's friction clamps act on both here)."""
    from filterpy import kalman     # in the [test] extra: a missing one fails, never skips
    obs = Observer(name, [example_vehicle], tuning)
    (causal, smoothed), = run_smoother(obs, j_turn.time_s, j_turn.channels)
    assert causal.diagnostics["gated_measurements"] == 0 and causal.diagnostics["covariance_repairs"] == 0
    assert smoothed.diagnostics["smoothing_breaks"] == 0
    n, nv, N = obs.model.n, obs.nv, j_turn.time_s.size
    f, h, last = _transition(obs, j_turn)

    class Points:          # filters/sigma_points.py with filters.kalman.sigma_factor, as filterpy's points_fn
        Wm, Wc, gamma = obs.points.weights(n)

        def num_sigmas(self):
            return 2 * n + 1

        def sigma_points(self, x, P):
            U, _ = sigma_factor(np.asarray(P, float)[None])
            last[0] = obs.points.points(np.asarray(x, float)[None], U, self.gamma)[0]
            return last[0]

    def clamp(x):          # the observer's constraints on the estimate (filters/observers.py docstring)
        if obs.dC_range is not None:
            x[nv:] = np.clip(x[nv:], obs.dC_range[0][0], obs.dC_range[1][0])
        if obs.clamp is not None:
            c = obs.clamp
            x[nv + Friction.MU0] = max(x[nv + Friction.MU0], c["mu0_min"])
            x[nv + Friction.MU_RATIO] = np.clip(x[nv + Friction.MU_RATIO], c["mu_ratio_min"], c["mu_ratio_max"])

    points = Points()
    ukf = kalman.UnscentedKalmanFilter(dim_x=n, dim_z=obs.layout.nz, dt=DT, fx=f, hx=h, points=points)
    ukf.x, ukf.P, ukf.R = obs.x0[0].copy(), obs.P0[0].copy(), obs.R.copy()
    ukf.Q = obs.tuning.discrete_q(obs.q, DT)[0]     # (rts_smoother takes this Q at every step, too)
    z = np.stack([j_turn.channels[c] for c in obs.layout.measurement_channels], axis=-1)
    X, P = np.empty((N, n)), np.empty((N, n, n))
    for k in range(N):
        if k > 0:
            ukf.predict(dt=k - 1)          # filterpy passes dt to fx: here the index of the inputs
            clamp(ukf.x)
        ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        ukf.update(z[k], k=k)
        clamp(ukf.x)
        X[k], P[k] = ukf.x, ukf.P
    assert _scaled_error(causal.states, X, P) < 1e-8
    var = np.diagonal(P, axis1=-2, axis2=-1)
    np.testing.assert_allclose(causal.covariance_diag, var, rtol=1e-8)
    X_s, P_s, _ = ukf.rts_smoother(X, P, dts=np.arange(N))
    # the recursion carries the regression's mean; the clamps apply to the estimate written out
    shown = X_s.copy()
    for row in shown:
        clamp(row)
    assert _scaled_error(smoothed.states, shown, P_s) < 1e-8
    np.testing.assert_allclose(smoothed.covariance_diag, np.diagonal(P_s, axis1=-2, axis2=-1), rtol=1e-8)
    # what is written out is the smoothed state beta1 itself
    assert np.max(np.abs(smoothed.beta1_rad - X_s[:, State.BETA1]) / np.sqrt(var[:, State.BETA1])) < 1e-8
    # the record exercises the smoother: smoothing moved beta by a good part of its standard deviation
    assert _moved(X_s, X, P, State.BETA1) > 0.5


def test_extended_rts_equals_the_textbook_erts(example_vehicle, tuning, j_turn):
    """The LAEKF's smoother against the textbook ERTS on the same filtered run: m^- = f(x_k),
    F by central differences of f at x_k, P^- = F P_k F^T + Q_d, G = P_k F^T (P^-)^-1."""
    obs = Observer("laekf", [example_vehicle], tuning)
    run, x_f, P_f, x_s, P_s, counts = _ours(obs, j_turn)
    assert counts["smoothing_breaks"][0] == 0
    n, N = obs.model.n, j_turn.time_s.size
    f, _, last = _transition(obs, j_turn)
    Qd = obs.tuning.discrete_q(obs.q, DT)[0]
    X_s, P_os = x_f.copy(), P_f.copy()
    for k in range(N - 2, -1, -1):
        # x_k and x_k +- h_j e_j as one set of points (one call of the model)
        h = 1e-4 * np.sqrt(np.diag(P_f[k]))
        X = x_f[k] + np.concatenate([np.zeros((1, n)), np.diag(h), -np.diag(h)])
        last[0] = X
        fX = np.array([f(row, k) for row in X])
        F = ((fX[1:n + 1] - fX[n + 1:]) / (2 * h)[:, None]).T     # F[:, j] = df/dx_j
        P_pred = F @ P_f[k] @ F.T + Qd
        G = np.linalg.solve(P_pred, F @ P_f[k]).T
        X_s[k] = x_f[k] + G @ (X_s[k + 1] - fX[0])
        P_os[k] = P_f[k] + G @ (P_os[k + 1] - P_pred) @ G.T
    # (to the finite differences' error)
    assert _scaled_error(x_s, X_s, P_os) < 1e-6
    sd = np.sqrt(np.diagonal(P_os, axis1=-2, axis2=-1))
    assert np.max(np.abs(P_s - P_os) / (sd[:, :, None] * sd[:, None, :])) < 1e-6
    assert _moved(X_s, x_f, P_f, State.BETA1) > 0.5
