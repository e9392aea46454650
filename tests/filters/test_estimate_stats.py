"""filters.estimate_stats: the estimates' own figures, against direct computations."""

from __future__ import annotations

import math

import numpy as np

from filters.estimate_stats import (DISAGREE_MIN_DEG, DISAGREE_SD_FACTOR, EstimateStats, Spread, beta_sd_deg,
                                    estimate_stats, observer_spread, observers_disagree)


def test_beta_sd_is_the_root_of_the_variance_in_degrees_and_nan_where_there_is_none():
    sd = beta_sd_deg(np.array([math.radians(0.5) ** 2, 0.0, -1e-12, np.nan]))
    np.testing.assert_allclose(sd[:2], [0.5, 0.0], rtol=1e-12)
    assert np.isnan(sd[2:]).all()


def test_estimate_stats_count_only_the_counted_finite_samples():
    beta = np.array([1.0, -3.0, 2.0, np.nan, 10.0])
    sd = np.array([0.1, 0.3, 0.2, 0.5, 9.0])
    counted = np.array([True, True, True, True, False])     # the 10 deg sample is outside the window
    s = estimate_stats(beta, sd, counted)
    assert s.samples == 3
    assert s.peak_abs_beta_deg == 3.0
    assert math.isclose(s.rms_beta_deg, math.sqrt((1 + 9 + 4) / 3))
    assert math.isclose(s.median_sd_deg, 0.2)


def test_estimate_stats_of_nothing_counted_are_nan_with_zero_samples():
    s = estimate_stats(np.ones(4), np.ones(4), np.zeros(4, bool))
    assert s.samples == 0 and all(math.isnan(v) for v in (s.peak_abs_beta_deg, s.rms_beta_deg, s.median_sd_deg))


def test_spread_is_the_largest_minus_smallest_per_sample_over_the_observers_that_ran_there():
    t = np.arange(6) * 0.01
    a = np.array([0.0, 1.0, 2.0, 0.0, 0.0, 5.0])
    b = np.array([0.5, 1.0, 0.0, np.nan, 0.0, -5.0])
    c = np.array([0.0, 2.0, 1.0, 0.3, np.nan, 0.0])
    counted = np.array([True, True, True, True, True, False])     # the 10 deg split is not counted
    s = observer_spread(t, [a, b, c], counted)
    expected = np.array([0.5, 1.0, 2.0, 0.3, 0.0])                # sample 3 from a and c, sample 4 from a and b
    assert s.samples == 5 and s.observers == 3
    assert math.isclose(s.max_deg, 2.0) and math.isclose(s.max_at_s, 0.02)
    assert math.isclose(s.p95_deg, float(np.percentile(expected, 95)))


def test_spread_needs_two_observers_at_a_sample():
    t = np.arange(3.0)
    assert observer_spread(t, [np.ones(3)], np.ones(3, bool)).samples == 0
    lone = observer_spread(t, [np.ones(3), np.full(3, np.nan)], np.ones(3, bool))
    assert lone.samples == 0 and math.isnan(lone.p95_deg)


def _stats(sd):
    return EstimateStats(1.0, 1.0, sd, 100)


def test_disagreement_needs_both_the_sd_factor_and_the_floor():
    spread = lambda p95: Spread(p95, p95, 0.0, 3, 100)     # noqa: E731
    sds = [_stats(0.1), _stats(0.3)]
    edge = DISAGREE_SD_FACTOR * 0.3                           # above the floor: the factor decides
    assert edge > DISAGREE_MIN_DEG
    assert not observers_disagree(spread(edge * 0.99), sds)
    assert observers_disagree(spread(edge * 1.01), sds)
    tiny = [_stats(0.01)]                                     # tiny sds: the floor decides
    assert not observers_disagree(spread(DISAGREE_MIN_DEG * 0.99), tiny)
    assert observers_disagree(spread(DISAGREE_MIN_DEG * 1.01), tiny)
    assert not observers_disagree(Spread(float("nan"), float("nan"), float("nan"), 1, 0), sds)
