"""The plant's Fancher tyre against the sanity values of docs/fancher.md and physics.

Every force test runs on both spellings of the tyre: vectorised (``fancher_forces``) and one
tyre on floats (``fancher_force``, what the equations of motion call).
"""

from __future__ import annotations

import numpy as np
import pytest

from plant.tyre import fancher_force, fancher_forces, peak_slip

FZ = 30e3
C1, C2 = 7 * FZ, 10 * FZ
DRY = dict(mu0=0.85, muf=0.65, vf=5.0)


def _one_at_a_time(alpha_tan, slip, fz, speed, c1, c2, mu0, muf, vf):
    """fancher_force on each element of array inputs (c1, c2 scalars), as arrays (fx, fy)."""
    forces = [fancher_force(a, s, f, v, c1, c2, mu0, muf, vf)
              for a, s, f, v in zip(alpha_tan.tolist(), slip.tolist(), fz.tolist(), speed.tolist())]
    return np.array([f[0] for f in forces]), np.array([f[1] for f in forces])


@pytest.fixture(params=["vectorised", "per tyre"])
def tyre(request):
    return fancher_forces if request.param == "vectorised" else _one_at_a_time


def _forces(tyre, alpha_deg, slip, speed=20.0, **friction):
    a = np.atleast_1d(np.radians(alpha_deg)).astype(float)
    lam = np.broadcast_to(np.asarray(slip, float), a.shape)
    f = friction or DRY
    return tyre(np.tan(a), lam, np.full(a.shape, FZ), np.full(a.shape, speed), C1, C2, f["mu0"], f["muf"], f["vf"])


def test_lateral_curve_matches_the_sanity_values_of_fancher_md(tyre) -> None:
    _, fy = _forces(tyre, [1, 2, 4, 8, 15], 0.0)
    np.testing.assert_allclose(-fy / FZ, [0.12, 0.24, 0.47, 0.62, 0.65], atol=0.006)


def test_small_slip_is_linear_with_the_stiffnesses(tyre) -> None:
    fx, fy = _forces(tyre, 0.05, 0.0)
    np.testing.assert_allclose(-fy, C1 * np.tan(np.radians(0.05)), rtol=1e-9)
    fx, fy = _forces(tyre, 0.0, 1e-4)
    np.testing.assert_allclose(-fx, C2 * 1e-4 / (1 - 1e-4), rtol=1e-9)


def test_forces_are_odd_in_slip_angle_and_bounded_by_friction(tyre) -> None:
    alpha = np.linspace(-20, 20, 41)
    for lam in (0.0, 0.1, 0.5, 1.0):
        fx, fy = _forces(tyre, alpha, lam)
        np.testing.assert_allclose(fy, -fy[::-1], atol=1e-9)
        np.testing.assert_allclose(fx, fx[::-1], atol=1e-9)
        assert np.all(np.hypot(fx, fy) <= DRY["mu0"] * FZ * (1 + 1e-12))


def test_locked_wheel_slides_opposite_its_sliding_velocity_with_sliding_friction(tyre) -> None:
    # lambda = 1 (locked) is finite; the force is mu(Vs) Fz along -(lambda, tan alpha)
    alpha = 10.0
    fx, fy = _forces(tyre, alpha, 1.0, speed=20.0)
    ta = np.tan(np.radians(alpha))
    vs = 20.0 * np.hypot(1.0, ta)
    mu = DRY["muf"] + (DRY["mu0"] - DRY["muf"]) * np.exp(-vs / DRY["vf"])
    np.testing.assert_allclose(np.hypot(fx, fy), mu * FZ, rtol=1e-9)
    np.testing.assert_allclose(fy / fx, ta, rtol=1e-9)


def test_no_load_no_force_and_no_slip_no_force(tyre) -> None:
    fx, fy = tyre(np.array([0.1]), np.array([0.2]), np.array([-5.0]), np.array([20.0]), C1, C2, 0.8, 0.6, 5.0)
    assert fx[0] == 0.0 and fy[0] == 0.0
    fx, fy = _forces(tyre, 0.0, 0.0)
    assert fx[0] == 0.0 and fy[0] == 0.0


def test_peak_slip_agrees_with_a_fine_search() -> None:
    for speed in (3.0, 10.0, 25.0):
        lam = np.linspace(0.04, 0.35, 3101)
        fx, _ = fancher_forces(np.zeros_like(lam), lam, np.full_like(lam, FZ), np.full_like(lam, speed), C1, C2, 0.15, 0.1125, 5.0)
        best = lam[np.argmax(-fx)]
        found = peak_slip(np.array([FZ]), np.array([speed]), np.array([C2]), 0.15, 0.1125, 5.0, 0.04, 0.35)[0]
        assert abs(found - best) <= 0.31 / 59 + 1e-9
        fx_found, _ = fancher_forces(np.zeros(1), np.array([found]), np.array([FZ]), np.array([speed]), C1, C2, 0.15, 0.1125, 5.0)
        assert -fx_found[0] >= 0.995 * -fx.min()


def test_both_spellings_of_the_tyre_agree_in_every_branch() -> None:
    """Adhesive and sliding, locked (lambda = 1), beyond the clip (|lambda| > 1), no slip, no load."""
    ta, lam = np.meshgrid(np.tan(np.radians([-30, -5, -0.01, 0, 1e-14, 0.3, 8, 40])),
                          [-1.5, -1, -0.2, -1e-4, 0, 1e-15, 0.05, 0.3, 1 - 1e-13, 1, 1.2])
    ta, lam = ta.ravel(), lam.ravel()
    for fz in (FZ, 0.0, -100.0):
        for speed in (0.0, 0.7, 25.0):
            args = (ta, lam, np.full(ta.shape, fz), np.full(ta.shape, speed), C1, C2, 0.9, 0.7, 5.0)
            for a, b in zip(fancher_forces(*args), _one_at_a_time(*args)):
                np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-9)
