"""Filters: reduction to the KF, exact Jacobians, consistency, missing rows, batching, repairs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from filters.discrete import AugmentedModel
from filters.driver import run_filter, run_observer, run_observer_batch
from filters.kalman import masked_update, robust_cholesky, sigma_factor
from filters.layout import MEASUREMENT_CHANNELS, State
from filters.observers import Definition, Observer, cap_eigenvalues
from filters.truth import lane_change_steer, simulate_truth
from filters.tuning import load_tuning
from filters.tyres import CLAMP_COUNT_REL, AdaptiveLinearTyres, LinearTyres

DT = 0.01


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


@pytest.fixture(scope="module")
def braking_lane_change(example_vehicle, tuning):
    """6 s lane change at mu = 0.3 while braking from 22 to 16 m/s (speed changes every step)."""
    t = np.arange(0.0, 6.0, DT)
    u = 22.0 - 1.0 * t
    d = lane_change_steer(t, start_s=1.0, period_s=3.0, amplitude_rad=0.03)
    return simulate_truth(example_vehicle, t, u, d, extra_states=(0.3, 0.8, 5.0), r_variances=tuning.r, seed=3)


def _run(obs, truth, **kw):
    runs, P = run_filter(obs, truth.time_s, truth.channels, **kw, engine="numpy")
    return runs[0], P


def test_ekf_and_ukf_reduce_to_the_kf_on_the_linear_model(example_vehicle, tuning, braking_lane_change):
    kf, _ = _run(Observer("kf", [example_vehicle], tuning), braking_lane_change)
    for kind in ("ekf", "ukf"):
        obs = Observer("kf", [example_vehicle], tuning, definition=Definition(LinearTyres, kind))
        obs.small_angle = True   # the KF's Eq. 3 is linear in phi
        run, _ = _run(obs, braking_lane_change)
        scale = np.abs(kf.states).max(axis=0) + 1e-12
        np.testing.assert_allclose(run.states / scale, kf.states / scale, atol=1e-9, err_msg=kind)
        np.testing.assert_allclose(run.covariance_diag, kf.covariance_diag, rtol=1e-7, err_msg=kind)
        np.testing.assert_allclose(run.nis, kf.nis, rtol=1e-6, err_msg=kind)


@pytest.mark.parametrize("name", ["laekf", "laukf"])
def test_adaptive_filters_with_adaptive_noise_off_reduce_to_the_kf(example_vehicle, tuning, braking_lane_change, name):
    kf_t = tuning.for_observer("kf")
    off = replace(tuning.for_observer(name), q=kf_t.q, p0=kf_t.p0, q_dC=(1e-24,) * 3, p0_dC=(1e-24,) * 3)
    tun = replace(tuning, observers={**tuning.observers, name: off})
    kf, _ = _run(Observer("kf", [example_vehicle], tuning), braking_lane_change)
    obs = Observer(name, [example_vehicle], tun)
    obs.small_angle = True
    run, _ = _run(obs, braking_lane_change)
    scale = np.abs(kf.states).max(axis=0)
    np.testing.assert_allclose(run.states[:, :8] / scale, kf.states / scale, atol=1e-6)
    np.testing.assert_allclose(run.covariance_diag[:, :8], kf.covariance_diag, rtol=1e-5)
    assert np.abs(run.states[:, 8:]).max() < 1e-3  # dC stays at 0 N/rad


def _fd_jacobian(fun, x, steps):
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[..., i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("substeps", [1, 3])
def test_laekf_jacobians_match_central_finite_differences(example_vehicle, substeps):
    model = AugmentedModel.build([example_vehicle], AdaptiveLinearTyres())
    terms = model.terms(np.array([14.0]))
    delta, slips = np.array([0.03]), np.zeros((1, 5))
    x = np.array([[0.02, -0.05, 0.01, 0.12, 0.025, 0.04, -0.015, 0.1, -8e4, 5e4, -2e5]])
    fx, Phi = model.f_and_jacobian(terms, x, delta, slips, DT, substeps)
    f = lambda y: model.f(terms, y[:, None, :], delta, slips, DT, substeps)[:, 0]
    np.testing.assert_allclose(fx, f(x), rtol=1e-13, atol=1e-15)
    steps = [1e-5] * 8 + [10.0] * 3
    fd = _fd_jacobian(f, x, steps)
    np.testing.assert_allclose(Phi, fd, rtol=1e-6, atol=1e-10)
    # the specialised path for laws linear in alpha equals the generic chain rule
    fx_g, Phi_g = model._f_and_jacobian_generic(terms, x, delta, slips, DT, substeps)
    np.testing.assert_allclose(fx, fx_g, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(Phi, Phi_g, rtol=1e-10, atol=1e-14)
    z, H = model.h_and_jacobian(terms, x, delta, slips)
    h = lambda y: model.h(terms, y[:, None, :], delta, slips)[:, 0]
    np.testing.assert_allclose(z, h(x), rtol=1e-13)
    np.testing.assert_allclose(H, _fd_jacobian(h, x, steps), rtol=1e-6, atol=1e-9)


def test_cross_slope_reading_from_h(example_vehicle):
    """h(x) with phi = slope and no motion (x_dot = 0) reads +g sin(slope) on both accelerometers."""
    from filters.model import measurement
    model = AugmentedModel.build([example_vehicle], LinearTyres())
    terms = model.terms(np.array([5.0]))
    slope = np.radians(4.0)
    x = np.zeros((1, 1, 8))
    x[..., State.PHI1] = x[..., State.PHI2] = slope
    z = measurement(terms, x, np.zeros_like(x))[0, 0]
    assert z[MEASUREMENT_CHANNELS.index("tractor_lat_accel")] == pytest.approx(9.81 * np.sin(slope), rel=1e-12)
    assert z[MEASUREMENT_CHANNELS.index("trailer_lat_accel")] == pytest.approx(9.81 * np.sin(slope), rel=1e-12)


def test_kf_is_consistent_on_data_from_its_own_model(example_vehicle, tuning):
    """NEES of the KF on Monte-Carlo data drawn from its own discrete linear model is chi-square(8)."""
    runs_b, N = 24, 300
    rng = np.random.default_rng(7)
    obs = Observer("kf", [example_vehicle] * runs_b, tuning)
    t = np.arange(N) * DT
    u = 20.0 - 8.0 * t / t[-1]
    d = 0.02 * np.sin(2 * np.pi * 0.5 * t)
    Qd = tuning.discrete_q(obs.q[0], DT)
    Lq, Lp, Lr = np.linalg.cholesky(Qd), np.linalg.cholesky(obs.P0[0]), np.sqrt(np.diag(obs.R))
    x = rng.standard_normal((runs_b, 8)) @ Lp.T
    truth = np.empty((runs_b, N, 8))
    z = np.empty((runs_b, N, 6))
    for k in range(N):
        terms = obs.model.terms(np.full(runs_b, u[k]))
        A, b = obs._linear_matrices(terms)
        C = terms.V @ A + terms.W + terms.gravity_rows
        D = np.einsum("bij,bj->bi", terms.V, b)
        truth[:, k] = x
        z[:, k] = np.einsum("bij,bj->bi", C, x) + D * d[k] + rng.standard_normal((runs_b, 6)) * Lr
        Phi, Gam = obs._kf_discrete(terms, DT, 1)
        x = np.einsum("bij,bj->bi", Phi, x) + Gam * d[k] + rng.standard_normal((runs_b, 8)) @ Lq.T
    channels = {"speed": u, "steer": d, **{name: z[:, :, j] for j, name in enumerate(MEASUREMENT_CHANNELS)}}
    runs, P = run_filter(obs, t, channels, full_covariance=True, min_speed_m_s=1.0, engine="numpy")
    est = np.stack([r.states for r in runs])
    err = est - truth
    nees = np.einsum("bki,bki->bk", err, np.linalg.solve(P, err[..., None])[..., 0])   # (B, N)
    total = nees.sum(axis=0)                                                            # chi2(8 B) each k
    lo, hi = stats.chi2.ppf([0.025, 0.975], 8 * runs_b)
    inside = np.mean((total >= lo) & (total <= hi))
    assert inside >= 0.9, inside
    assert nees.mean() == pytest.approx(8.0, rel=0.08)
    nis = np.stack([r.nis for r in runs])
    assert np.nanmean(nis) == pytest.approx(6.0, rel=0.08)


def test_masked_update_equals_the_update_without_the_missing_rows():
    rng = np.random.default_rng(2)
    n, m = 5, 4
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    H = rng.normal(size=(m, n))
    R = np.diag(rng.uniform(0.5, 2, m))
    x = rng.normal(size=n)
    y = rng.normal(size=m)
    mask = np.array([True, False, True, False])
    y_nan = np.where(mask, y, np.nan)
    xs, Ps, nis = masked_update(x[None], P[None], y_nan[None], (P @ H.T)[None], (H @ P @ H.T + R)[None],
                                mask[None], H=H[None], R=R[None])
    Hp, Rp, yp = H[mask], R[np.ix_(mask, mask)], y[mask]
    S = Hp @ P @ Hp.T + Rp
    K = P @ Hp.T @ np.linalg.inv(S)
    np.testing.assert_allclose(xs[0], x + K @ yp, rtol=1e-12)
    np.testing.assert_allclose(Ps[0], (np.eye(n) - K @ Hp) @ P, rtol=1e-10, atol=1e-12)
    assert nis[0] == pytest.approx(yp @ np.linalg.solve(S, yp))
    _, _, nis_none = masked_update(x[None], P[None], y_nan[None], (P @ H.T)[None], (H @ P @ H.T + R)[None],
                                   np.zeros((1, m), bool))
    assert np.isnan(nis_none[0])


def test_missing_trailer_imu_equals_all_nan_trailer_channels(example_vehicle, tuning, braking_lane_change):
    ch = dict(braking_lane_change.channels)
    trailer = [c for c in MEASUREMENT_CHANNELS if c.startswith("trailer")]
    absent = {k: v for k, v in ch.items() if k not in trailer}
    nan = {**ch, **{c: np.full_like(ch[c], np.nan) for c in trailer}}
    a = run_observer("laukf", example_vehicle, tuning, braking_lane_change.time_s, absent, engine="numpy")
    b = run_observer("laukf", example_vehicle, tuning, braking_lane_change.time_s, nan, engine="numpy")
    np.testing.assert_array_equal(a.states, b.states)
    assert b.diagnostics["skipped_measurements"] == 3 * len(braking_lane_change.time_s)
    assert a.diagnostics["channels_used"] == [c for c in MEASUREMENT_CHANNELS if c not in trailer]
    # tractor IMU alone still estimates sideslip (the trailer follows through the hitch)
    err = np.degrees(a.beta1_rad - braking_lane_change.states[:, State.BETA1])
    assert np.sqrt(np.mean(err**2)) < 0.5


def test_random_missing_samples_are_skipped_not_zeroed(example_vehicle, tuning, braking_lane_change):
    rng = np.random.default_rng(5)
    ch = dict(braking_lane_change.channels)
    holes = 0
    for name in MEASUREMENT_CHANNELS:
        drop = rng.random(ch[name].size) < 0.2
        holes += int(drop.sum())
        ch[name] = np.where(drop, np.nan, ch[name])
    run = run_observer("laukf", example_vehicle, tuning, braking_lane_change.time_s, ch, engine="numpy")
    assert run.diagnostics["skipped_measurements"] == holes
    assert np.all(np.isfinite(run.states))
    err = np.degrees(run.beta1_rad - braking_lane_change.states[:, State.BETA1])
    # zero-filled holes would read as a straight-running vehicle; skipped ones keep the estimate
    zeroed = {k: (np.nan_to_num(v) if k in MEASUREMENT_CHANNELS else v) for k, v in ch.items()}
    bad = run_observer("laukf", example_vehicle, tuning, braking_lane_change.time_s, zeroed, engine="numpy")
    err_bad = np.degrees(bad.beta1_rad - braking_lane_change.states[:, State.BETA1])
    assert np.sqrt(np.mean(err**2)) < 0.5 * np.sqrt(np.mean(err_bad**2))


def test_batch_equals_single_runs(example_vehicle, tuning, braking_lane_change):
    variants = [example_vehicle.with_changes(**{"trailer.yaw_inertia": example_vehicle.trailer.yaw_inertia * f})
                for f in (0.4, 1.0, 1.6)]
    t = braking_lane_change.time_s[:200]
    ch = {k: v[:200] for k, v in braking_lane_change.channels.items()}
    for name in ("kf", "laukfe", "fukf"):
        batch = run_observer_batch(name, variants, tuning, t, ch, engine="numpy")
        for v, b in zip(variants, batch):
            single = run_observer(name, v, tuning, t, ch, engine="numpy")
            np.testing.assert_allclose(b.states, single.states, rtol=1e-9, atol=1e-12, err_msg=name)
            assert b.diagnostics["eigenvalue_caps"] == single.diagnostics["eigenvalue_caps"]
    # and B logs of equal length with one vehicle: rows of (B, N) channels
    rows = {k: np.stack([v, v[::-1]]) if k != "speed" else np.stack([v, v]) for k, v in ch.items()}
    two = run_observer_batch("laukf", [example_vehicle] * 2, tuning, t, rows, engine="numpy")
    rev = run_observer("laukf", example_vehicle, tuning, t, {k: (v[1]) for k, v in rows.items()}, engine="numpy")
    np.testing.assert_allclose(two[1].states, rev.states, rtol=1e-9, atol=1e-12)


def test_robust_cholesky_repairs_and_counts():
    good = np.diag([1e10, 1e-8, 3.0])
    bad = np.array([[1.0, 2.0], [2.0, 1.0]])
    L, P, repaired = robust_cholesky(np.stack([good]))
    assert not repaired.any()
    L, P, repaired = robust_cholesky(np.stack([bad, np.eye(2)]))
    assert repaired.tolist() == [True, False]
    np.testing.assert_allclose(L[0] @ L[0].T, P[0])
    assert np.all(np.linalg.eigvalsh(P[0]) > 0)
    # scale invariance: the same indefinite correlation on wildly different scales is repaired alike
    D = np.diag([1e5, 1e-4])
    _, P2, _ = robust_cholesky((D @ bad @ D)[None])
    np.testing.assert_allclose(np.linalg.inv(D) @ P2[0] @ np.linalg.inv(D), P[0], rtol=1e-8)


def test_eigenvalue_cap_caps_dC_eigenvalues_and_keeps_the_vehicle_block():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(8, 8)) * 1e-3
    Pv = A @ A.T + 1e-8 * np.eye(8)
    P = np.zeros((11, 11))
    P[:8, :8] = Pv
    P[8:, 8:] = np.diag([2e9, 4e9, 1e9])
    cross = rng.normal(size=(8, 3)) * 1e-2
    P[:8, 8:], P[8:, :8] = cross, cross.T
    Pc, capped = cap_eigenvalues(P[None], np.arange(8, 11), np.array([5e8, 1e9, 1.5e9]))
    assert capped[0] == 2
    w = np.linalg.eigvalsh(Pc[0])
    assert w.max() <= 1e9 * (1 + 1e-9)
    np.testing.assert_allclose(np.diag(Pc[0])[8:], [5e8, 1e9, 1e9], rtol=1e-6)
    np.testing.assert_allclose(Pc[0][:8, :8], Pv, rtol=1e-6, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(Pc[0][:8, :8]) > 0)


def test_fukf_friction_states_stay_clamped(example_vehicle, tuning, braking_lane_change):
    run = run_observer("fukf", example_vehicle, tuning, braking_lane_change.time_s, braking_lane_change.channels, engine="numpy")
    mu0, ratio = run.state("mu0"), run.state("mu_ratio")
    assert mu0.min() >= 0.01 and 0.2 <= ratio.min() and ratio.max() <= 1.0
    assert run.diagnostics["friction_clamps"] > 0
    assert run.state_names[8:] == ("mu0", "mu_ratio", "vf")
    assert run.states[0, 8] >= 0.01


def test_a_clamp_is_counted_when_the_estimate_went_past_its_bound_not_for_rounding(example_vehicle, tuning):
    obs = Observer("laukf", [example_vehicle] * 3, tuning)
    lo, hi = obs.dC_range
    x = np.zeros((3, obs.model.n))
    g = 1
    x[0, 8 + g] = hi[0, g] * (1.0 + 4e-16)           # on its bound, one ulp or so out
    x[1, 8 + g] = hi[1, g] * (1.0 + 0.01)            # pushed past it
    x[2, 8 + g] = lo[2, g] * (1.0 + 10 * CLAMP_COUNT_REL)
    P = np.broadcast_to(np.eye(obs.model.n), (3, obs.model.n, obs.model.n)).copy()
    x_c, _ = obs._post(x, P, np.ones(3, dtype=bool))
    np.testing.assert_array_equal(x_c[:, 8 + g], [hi[0, g], hi[1, g], lo[2, g]])   # clamped all the same
    np.testing.assert_array_equal(obs.counts["stiffness_clamps"], [0, 1, 1])


def test_sigma_factor_is_an_upper_square_root_whose_vehicle_columns_leave_the_extras_alone():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 11, 11))
    P = A @ A.mT + 11 * np.eye(11)
    U, repaired = sigma_factor(P)
    assert not repaired.any()
    np.testing.assert_allclose(U @ U.mT, P, rtol=1e-12, atol=1e-12)
    assert np.all(np.tril(U, -1) == 0.0)
    # column j < 8 (a vehicle state's) has nothing in rows 8..10 (the tyre law's extra states)
    assert np.all(U[:, 8:, :8] == 0.0)
