"""Tyre laws: docs/fancher.md's sanity values, limits, and the adaptive law's partial derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from filters.tyres import (AdaptiveLinearTyres, FancherTyres, LinearTyres, TyreContext, fancher_tyre,
                           friction_coefficient)

FZ = 30e3
ARGS = dict(normal_load=FZ, c1=7 * FZ, c2=10 * FZ, mu0=0.85, muf=0.65, vf=5.0, speed=20.0)


def test_fancher_sanity_values_of_fancher_md():
    alpha = np.radians([1.0, 2.0, 4.0, 8.0, 15.0])
    _, fy = fancher_tyre(alpha, 0.0, **ARGS)
    np.testing.assert_allclose(-fy / FZ, [0.12, 0.24, 0.47, 0.62, 0.65], atol=0.006)


def test_rational_friction_law_would_miss_the_sanity_values():
    """The open point 'friction law': the rational form gives ~0.67 at 15 deg, outside docs/fancher.md's 0.65."""
    a = np.radians(15.0)
    vs = 20.0 * np.tan(a)
    mu_rational = 0.85 - (0.85 - 0.65) * vs / (vs + 5.0)
    # the same tyre with the friction value the rational law gives at this sliding speed
    _, fy = fancher_tyre(a, 0.0, **{**ARGS, "mu0": mu_rational, "muf": mu_rational})
    assert -fy / FZ > 0.665
    _, fy_exp = fancher_tyre(a, 0.0, **ARGS)
    assert abs(-fy_exp / FZ - 0.65) < 0.006


def test_small_slip_gives_the_tyre_stiffnesses():
    _, fy = fancher_tyre(1e-5, 0.0, **ARGS)
    assert -fy / 1e-5 == pytest.approx(ARGS["c1"], rel=1e-6)
    fx, _ = fancher_tyre(0.0, 1e-5, **ARGS)
    assert -fx / 1e-5 == pytest.approx(ARGS["c2"], rel=1e-4)


def test_forces_oppose_slip_and_are_odd_in_alpha():
    a = np.radians(np.linspace(-12, 12, 25))
    fx, fy = fancher_tyre(a, 0.1, **ARGS)
    fx_m, fy_m = fancher_tyre(-a, 0.1, **ARGS)
    np.testing.assert_allclose(fy, -fy_m, atol=1e-9)
    np.testing.assert_allclose(fx, fx_m)
    assert np.all(fy[a > 0] < 0) and np.all(fx < 0)  # braking slip -> force backwards


def test_locked_wheel_slides_against_the_sliding_velocity():
    alpha = np.radians(5.0)
    fx, fy = fancher_tyre(alpha, 1.0, **ARGS)
    vs = 20.0 * np.hypot(1.0, np.tan(alpha))
    mu = friction_coefficient(vs, 0.85, 0.65, 5.0)
    assert np.hypot(fx, fy) == pytest.approx(mu * FZ, rel=1e-12)
    assert fy / fx == pytest.approx(np.tan(alpha), rel=1e-12)


def test_slip_approaching_one_is_continuous_and_finite():
    alpha = np.radians(4.0)
    lam = np.array([0.9, 0.99, 0.999, 0.99999, 1.0, 1.5])
    fx, fy = fancher_tyre(alpha, lam, **ARGS)
    assert np.all(np.isfinite(fx)) and np.all(np.isfinite(fy))
    assert abs(fy[3] - fy[4]) < 1.0 and abs(fx[3] - fx[4]) < 1.0
    assert fx[5] == fx[4]  # clipped at lambda = 1


def test_elastic_and_sliding_branches_meet():
    """At x_n = 1 the resultant is continuous (S = S x_n^2 + mu F_z (1 - x_n))."""
    a = np.radians(np.linspace(0.5, 6.0, 2000))
    _, fy = fancher_tyre(a, 0.0, **ARGS)
    assert np.max(np.abs(np.diff(fy))) < 30.0   # ~ C1 * d_alpha = 2e5 * 5e-5 = 10 N per step


def _ctx(example_vehicle):
    return TyreContext.from_vehicles([example_vehicle])


def test_adaptive_law_shares_trailer_dC_by_nominal_stiffness(example_vehicle):
    ctx = _ctx(example_vehicle)
    law = AdaptiveLinearTyres()
    aug = np.array([[[1e4, -2e4, 3e4]]])
    C = law.stiffness(aug, ctx)[0, 0]
    C0 = np.array(example_vehicle.nominal_cornering_stiffness)
    np.testing.assert_allclose(C[:2], C0[:2] + aug[0, 0, :2])
    assert C[2:].sum() == pytest.approx(C0[2:].sum() + 3e4)
    np.testing.assert_allclose((C - C0)[2:] / C0[2:], 3e4 / C0[2:].sum())


def test_adaptive_law_jacobians_match_finite_differences(example_vehicle):
    ctx = _ctx(example_vehicle)
    law = AdaptiveLinearTyres()
    rng = np.random.default_rng(1)
    alpha = rng.normal(0, 0.02, (1, 1, 5))
    aug = rng.normal(0, 5e4, (1, 1, 3))
    dF_da, dF_daug = law.jacobians(alpha, aug, ctx, np.array([20.0]), np.zeros((1, 5)))
    for i in range(5):
        e = np.zeros(5); e[i] = 1e-6
        fd = (law.forces(alpha + e, aug, ctx, None, None) - law.forces(alpha - e, aug, ctx, None, None)) / 2e-6
        np.testing.assert_allclose(fd[0, 0, i], dF_da[0, 0, i], rtol=1e-7)
        assert np.allclose(np.delete(fd[0, 0], i), 0.0)
    for j in range(3):
        e = np.zeros(3); e[j] = 10.0
        fd = (law.forces(alpha, aug + e, ctx, None, None) - law.forces(alpha, aug - e, ctx, None, None)) / 20.0
        np.testing.assert_allclose(fd[0, 0], dF_daug[0, 0, :, j], rtol=1e-7, atol=1e-12)


def test_fancher_law_is_linear_law_at_small_slip_and_saturates(example_vehicle):
    """FUKF axle forces: N_n C1 at small alpha; bounded by mu0 F_zs at large alpha."""
    ctx = _ctx(example_vehicle)
    aug = np.array([[[0.8, 0.8, 5.0]]])
    speed, slips = np.array([20.0]), np.zeros((1, 5))
    small = np.full((1, 1, 5), 1e-5)
    F = FancherTyres().forces(small, aug, ctx, speed, slips)
    np.testing.assert_allclose(-F[0, 0] / 1e-5, ctx.tyres[0] * ctx.c1[0], rtol=1e-6)
    big = np.full((1, 1, 5), np.radians(25.0))
    F = FancherTyres().forces(big, aug, ctx, speed, slips)
    loads = np.array(example_vehicle.static_loads)
    assert np.all(-F[0, 0] <= 0.8 * loads * (1 + 1e-9))
    assert np.all(-F[0, 0] > 0.6 * loads)


def test_fancher_law_guards_sigma_points_outside_the_clamps(example_vehicle):
    ctx = _ctx(example_vehicle)
    aug = np.array([[[-0.5, 3.0, -2.0]]])           # mu0 < 0, ratio > 1, V_f < 0
    F = FancherTyres().forces(np.full((1, 1, 5), 0.05), aug, ctx, np.array([20.0]), np.zeros((1, 5)))
    assert np.all(np.isfinite(F)) and np.all(F < 0)


def test_linear_law(example_vehicle):
    ctx = _ctx(example_vehicle)
    a = np.full((1, 2, 5), 0.01)
    np.testing.assert_allclose(LinearTyres().forces(a, None, ctx, None, None)[0, 0],
                               -0.01 * np.array(example_vehicle.nominal_cornering_stiffness))


def test_fancher_law_bind_equals_the_reference_tyre_function(example_vehicle):
    """The per-step specialised evaluation equals fancher_tyre (including lambda = 1 and alpha = 0)."""
    ctx = _ctx(example_vehicle)
    rng = np.random.default_rng(9)
    alpha = rng.normal(0, 0.08, (1, 40, 5))
    alpha[0, 0] = 0.0
    aug = np.column_stack([rng.uniform(0.05, 1.0, 40), rng.uniform(0.2, 1.0, 40), rng.uniform(1, 10, 40)])[None]
    for slip in (np.zeros(5), np.array([0.0, 0.05, 0.3, 0.99, 1.0]), np.array([-0.2, 1.0, 1.0, 0.5, 0.0])):
        got = FancherTyres().bind(aug, ctx, np.array([18.0]), slip[None])(alpha)
        _, fy = fancher_tyre(alpha, slip, ctx.load_per_tyre[0], ctx.c1[0], ctx.c2[0], aug[..., :1],
                             aug[..., :1] * aug[..., 1:2], aug[..., 2:3], 18.0)
        np.testing.assert_allclose(got, ctx.tyres[0] * fy, rtol=1e-12, atol=1e-9)
