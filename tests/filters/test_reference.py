"""Slips, reference sideslip and the RMS window against exact hand-worked cases."""

from __future__ import annotations

import numpy as np
import pytest

from filters.reference import axle_slips, reference_sideslip, rms_mask, rms_stats, wrap_angle_rad


def test_free_rolling_wheels_have_zero_slip_and_a_locked_wheel_has_one() -> None:
    u = np.array([20.0, 20.0, 10.0])
    R = 0.5
    wheels = {
        "wheel_speed_1fl": np.array([40.0, 0.0, 20.0]),   # free rolling, locked, free rolling
        "wheel_speed_1fr": np.array([40.0, 0.0, 16.0]),   # free, locked, 20 % braking slip
    }
    slips = axle_slips(u, wheels, R)
    np.testing.assert_allclose(slips["1f"], [0.0, 1.0, 0.1])
    assert np.all(np.isnan(slips["2r"])), "an axle without wheel-speed channels has no slip"


def test_slip_is_the_mean_of_the_wheels_present_and_nan_at_standstill() -> None:
    u = np.array([10.0, 10.0, 0.0])
    wheels = {"wheel_speed_2ml": np.array([18.0, np.nan, 1.0]), "wheel_speed_2mr": np.array([16.0, 16.0, 1.0])}
    slips = axle_slips(u, wheels, 0.5)
    np.testing.assert_allclose(slips["2m"][:2], [1 - 0.5 * 17.0 / 10.0, 1 - 0.5 * 16.0 / 10.0])
    assert np.isnan(slips["2m"][2])


def test_driving_slip_is_negative() -> None:
    slips = axle_slips(np.array([10.0]), {"wheel_speed_1rl": np.array([22.0])}, 0.5)
    assert slips["1r"][0] == pytest.approx(-0.1)


def test_reference_sideslip_at_the_cog_is_atan2_of_the_speeds() -> None:
    beta = reference_sideslip(np.array([20.0, 20.0]), np.array([1.0, -1.0]), None, None)
    np.testing.assert_allclose(beta, np.arctan2([1.0, -1.0], 20.0))


def test_ins_ahead_of_the_cog_sees_extra_lateral_speed_in_a_left_turn() -> None:
    # A rigid body in a steady left turn with zero sideslip at the CoG: a point x ahead moves
    # left at r*x. The INS there reads v_y = r x, and the reference must come back to zero.
    r = np.array([0.2])
    x = 3.0
    beta = reference_sideslip(np.array([15.0]), r * x, r, np.array([0.0]), (x, 0.0, 0.0))
    np.testing.assert_allclose(beta, 0.0, atol=1e-15)


def test_ins_above_the_roll_axis_sees_roll_rate_lateral_speed() -> None:
    # Rolling right-side-down (p > 0) moves a point at height z to the right: v_y = -p z.
    p = np.array([0.1])
    z = 1.5
    beta = reference_sideslip(np.array([15.0]), -p * z, np.array([0.0]), p, (0.0, 0.0, z))
    np.testing.assert_allclose(beta, 0.0, atol=1e-15)


def test_rms_mask_respects_speed_reference_and_window() -> None:
    t = np.arange(6) * 1.0
    u = np.array([1.0, 5.0, 5.0, 5.0, 5.0, 5.0])
    beta = np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0])
    mask = rms_mask(t, u, beta, 2.0, (1.0, 4.0))
    np.testing.assert_array_equal(mask, [False, True, False, True, True, False])


def test_rms_stats() -> None:
    stats = rms_stats(np.array([3.0, -4.0, 100.0, np.nan]), np.array([True, True, False, True]))
    assert stats.rms_deg == pytest.approx(np.sqrt(12.5))
    assert stats.max_abs_deg == 4.0
    assert stats.samples == 2
    empty = rms_stats(np.array([1.0]), np.array([False]))
    assert empty.samples == 0 and np.isnan(empty.rms_deg)


def test_wrap_angle() -> None:
    np.testing.assert_allclose(wrap_angle_rad(np.array([np.pi + 0.1, -np.pi - 0.1, 0.3])), [-np.pi + 0.1, np.pi - 0.1, 0.3])


def test_slips_per_axle_tag_of_any_layout() -> None:
    """A 6x4 tractor's axles 1f, 1m, 1r: each axle's slip from its own wheels; an axle without wheels is NaN."""
    u = np.full(3, 20.0)
    radius = 0.5
    wheels = {"wheel_speed_1ml": np.full(3, 36.0), "wheel_speed_1mr": np.full(3, 36.0),   # 18 m/s: slip 0.1
              "wheel_speed_1rl": np.full(3, 40.0)}                                         # free rolling
    slips = axle_slips(u, wheels, radius, ("1f", "1m", "1r"))
    assert list(slips) == ["1f", "1m", "1r"]
    assert np.isnan(slips["1f"]).all()
    np.testing.assert_allclose(slips["1m"], 0.1)
    np.testing.assert_allclose(slips["1r"], 0.0)
