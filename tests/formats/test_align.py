"""Alignment onto the uniform grid: exact on what it must be exact on, NaN where it must be."""

from __future__ import annotations

import numpy as np
import pytest

from formats.align import align_series, make_grid


def test_grid_starts_at_zero_and_covers_the_span():
    grid = make_grid(1000.0, 1002.5, 100.0)
    assert grid[0] == 0.0 and grid[-1] == pytest.approx(2.5) and grid.size == 251
    np.testing.assert_allclose(np.diff(grid), 0.01, atol=1e-15)
    assert make_grid(5.0, 5.0, 100.0).tolist() == [0.0]


def test_linear_signals_are_reproduced_exactly_and_not_extrapolated():
    t = np.arange(0.003, 2.0, 0.02)       # 50 Hz, offset from the grid
    grid = make_grid(0.0, 2.0, 100.0)
    out, info = align_series(t, 3.0 * t - 1.0, grid, 100.0)
    assert info.method == "linear"
    inside = (grid >= t[0]) & (grid <= t[-1])
    np.testing.assert_allclose(out[inside], 3.0 * grid[inside] - 1.0, atol=1e-12)
    assert np.isnan(out[grid > t[-1] + 0.005]).all()
    assert np.isfinite(out[0])  # 3 ms before the first sample: within half a grid period, held


def test_fast_channels_are_averaged_over_each_grid_cell():
    """1 kHz samples of a 250 Hz sine + offset onto 100 Hz: the cell mean removes the sine."""
    t = np.arange(0.0, 1.0, 0.001) + 0.0005
    v = 2.0 + np.sin(2 * np.pi * 250 * t)
    grid = make_grid(0.0, 1.0, 100.0)
    out, info = align_series(t, v, grid, 100.0)
    assert info.method == "cell mean"
    np.testing.assert_allclose(out[1:-1], 2.0, atol=1e-9)   # plain interpolation would alias to +-1


def test_gap_longer_than_the_limit_is_nan_and_reported():
    t = np.concatenate([np.arange(0, 1.0, 0.01), np.arange(1.5, 3.0, 0.01)])
    grid = make_grid(0.0, 3.0, 100.0)
    out, info = align_series(t, np.ones_like(t), grid, 100.0)
    assert info.gap_limit_s == pytest.approx(0.03)  # 3 median periods (>= 2 grid periods)
    assert len(info.gaps) == 1 and info.gaps[0] == pytest.approx((0.99, 1.5))
    assert np.isnan(out[(grid > 0.995) & (grid < 1.495)]).all()
    assert np.isfinite(out[(grid <= 0.99) | (grid >= 1.5)][:-1]).all()
    # a stated limit: 1 s is then interpolated over
    out, info = align_series(t, np.ones_like(t), grid, 100.0, max_gap_s=1.0)
    assert info.gaps == [] and np.isfinite(out[:-1]).all()


def test_unsorted_duplicated_and_nan_samples():
    rng = np.random.default_rng(1)
    t = np.arange(0, 1.0, 0.01)
    v = 5.0 * t
    order = rng.permutation(t.size)
    t_dup = np.concatenate([t[order], [0.5, 0.5]])
    v_dup = np.concatenate([v[order], [2.5 + 1.0, 2.5 - 1.0]])  # later copies of t = 0.5: the first is kept
    t_dup = np.concatenate([t_dup, [0.7]])
    v_dup = np.concatenate([v_dup, [np.nan]])                    # a "not available" sample
    grid = make_grid(0.0, 0.99, 100.0)
    out, info = align_series(t_dup, v_dup, grid, 100.0)
    assert info.unsorted > 0 and info.duplicates == 2 and info.conflicting == 1 and info.nan_dropped == 1
    np.testing.assert_allclose(out, 5.0 * grid, atol=1e-9)


def test_discrete_signals_hold_the_previous_value():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    out, info = align_series(t, np.array([0.0, 1.0, 3.0, 2.0]), make_grid(0.0, 0.3, 100.0), 100.0, discrete=True)
    assert info.method == "previous value"
    assert set(np.unique(out)) <= {0.0, 1.0, 2.0, 3.0} and out[15] == 1.0 and out[25] == 3.0
