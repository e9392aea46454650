"""The 5-DoF model against the paper's Appendix 1 and against physics.

Appendix 1 reached us garbled (matrix columns run together, I_sxz printed as I_sxx, a stray column
in V, W's -g). Every legible entry is written out below from the paper's text, with the vehicle's
numbers, and compared with ``filters.model``; the garbled or wrong ones are named where they occur.
"""

from __future__ import annotations

import numpy as np
import pytest

from filters.layout import Measurement as Z
from filters.layout import State as X
from filters.model import Row, linear_output_matrices, linear_state_space, paper_matrices
from filters.vehicle import GRAVITY_M_S2 as g

U = 24.4  # m/s (88 km/h, the paper's simulation speed)


def _symbols(v):
    t, s = v.tractor, v.trailer
    return dict(
        m1=t.mass, m1s=t.sprung_mass, I1zz=t.yaw_inertia, I1sxx=t.roll_inertia, I1sxz=t.yaw_roll_product,
        l1f=t.front_axle, l1r=t.rear_axle, l1c=t.hitch, h1sr=t.roll_axis_to_cog, h1cr=t.roll_axis_to_hitch,
        K1=t.roll_stiffness, C1=t.roll_damping, Cf=t.front_cornering_stiffness, Cr=t.rear_cornering_stiffness,
        m2=s.mass, m2s=s.sprung_mass, I2zz=s.yaw_inertia, I2sxx=s.roll_inertia, I2sxz=s.yaw_roll_product,
        l2c=s.hitch, h2sr=s.roll_axis_to_cog, h2cr=s.roll_axis_to_hitch, K2=s.roll_stiffness, C2=s.roll_damping,
        K12=v.hitch.roll_stiffness,
    )


def test_appendix1_M_legible_entries(example_vehicle):
    p = _symbols(example_vehicle)
    M = paper_matrices(example_vehicle, U).M
    u = U
    # Paper M, columns 1-4 (rows 1-8 as printed). The printed "I_1sxx" in row 1 col 2 and row 2 col 4
    # is I_1sxz (the yaw-roll product): the roll inertia cannot couple yaw (docs/model.md eq. 1, 2).
    expected = {
        (0, 1): -(p["I1sxz"] + p["m1s"] * p["l1c"] * p["h1sr"]), (0, 2): p["m1"] * p["l1c"] * u, (0, 3): p["I1zz"],
        (1, 1): p["I1sxx"] + p["m1s"] * p["h1sr"] * (p["h1sr"] - p["h1cr"]),
        (1, 2): (p["m1"] * p["h1cr"] - p["m1s"] * p["h1sr"]) * u, (1, 3): -p["I1sxz"],
        (2, 1): -p["m1s"] * p["h1sr"], (2, 2): p["m1"] * u, (2, 3): 0.0,
        (3, 0): 0.0, (3, 1): 0.0, (3, 2): 0.0, (3, 3): 0.0,
        (4, 0): 0.0, (4, 1): 0.0, (4, 2): 0.0, (4, 3): 0.0,
        (5, 1): p["h1cr"] / u, (5, 2): -1.0, (5, 3): p["l1c"] / u,
        (6, 0): 1.0, (6, 1): 0.0, (6, 2): 0.0, (6, 3): 0.0,
        (7, 0): 0.0, (7, 1): 0.0, (7, 2): 0.0, (7, 3): 0.0,
        # columns 5-8, printed below (one all-zero row of the eight is missing from the print):
        (2, 5): -p["m2s"] * p["h2sr"], (2, 6): p["m2"] * u, (2, 7): 0.0,
        (3, 5): -(p["I2sxz"] - p["m2s"] * p["l2c"] * p["h2sr"]), (3, 6): -p["m2"] * p["l2c"] * u, (3, 7): p["I2zz"],
        (4, 5): p["I2sxx"] + p["m2s"] * p["h2sr"] * (p["h2sr"] - p["h2cr"]),
        (4, 6): (p["m2"] * p["h2cr"] - p["m2s"] * p["h2sr"]) * u, (4, 7): -p["I2sxz"],
        (5, 5): -p["h2cr"] / u, (5, 6): 1.0, (5, 7): p["l2c"] / u,
        (6, 4): 0.0, (7, 4): 1.0, (0, 4): 0.0, (1, 4): 0.0,
    }
    for (i, j), value in expected.items():
        assert M[i, j] == pytest.approx(value, rel=1e-12, abs=1e-12), (i, j)


def test_appendix1_S_and_E_legible_entries(example_vehicle):
    v = example_vehicle
    p = _symbols(v)
    pm = paper_matrices(v, U)
    S, E, u = pm.S, pm.E, U
    Cf, Cr = p["Cf"], p["Cr"]
    l1f, l1r, l1c = p["l1f"], p["l1r"], p["l1c"]
    # S = (1/u) [ ... ] as printed; columns 1-3 rows 1-8, then columns 4-5.
    expected = {
        (0, 0): 0.0, (0, 1): 0.0, (0, 2): l1r * Cr - l1f * Cf - (Cf + Cr) * l1c,
        (1, 0): p["m1s"] * g * p["h1sr"] - p["K1"] - p["K12"], (1, 1): -p["C1"], (1, 2): -p["h1cr"] * (Cf + Cr),
        (2, 0): 0.0, (2, 1): 0.0, (2, 2): -(Cf + Cr),
        (3, 0): 0.0, (3, 1): 0.0, (3, 2): 0.0,
        (4, 0): p["K12"], (4, 1): 0.0, (4, 2): 0.0,
        (5, 0): 0.0, (5, 1): 0.0, (5, 2): 0.0,
        (6, 0): 0.0, (6, 1): 1.0, (6, 2): 0.0,
        (7, 0): 0.0, (7, 1): 0.0, (7, 2): 0.0,
        (0, 3): (l1c * (l1r * Cr - l1f * Cf - p["m1"] * u**2) - (l1f**2 * Cf + l1r**2 * Cr)) / u, (0, 4): 0.0,
        (1, 3): (p["h1cr"] * (l1r * Cr - l1f * Cf - p["m1"] * u**2) + p["m1s"] * u**2 * p["h1sr"]) / u,
        (1, 4): p["K12"],
        (2, 3): (l1r * Cr - l1f * Cf - p["m1"] * u**2) / u, (2, 4): 0.0,
        (3, 3): 0.0, (3, 4): 0.0,
        (4, 3): 0.0, (4, 4): p["m2s"] * g * p["h2sr"] - p["K2"] - p["K12"],
        (5, 3): 1.0, (5, 4): 0.0,
        (6, 3): 0.0, (6, 4): 0.0,
        (7, 3): 0.0,
        # the last printed row "u1 0" of this block (after a run of zero rows) is S[7, phi2_dot] = u/u:
        (7, 5): 1.0,
    }
    for (i, j), value in expected.items():
        assert S[i, j] == pytest.approx(value, rel=1e-12, abs=1e-9), (i, j)
    # The trailer columns 6-8 of S are not legible in the print: checked against docs/model.md in
    # test_trailer_columns_follow_model_md below.
    np.testing.assert_allclose(E, [(l1c + l1f) * Cf, p["h1cr"] * Cf, Cf, 0, 0, 0, 0, 0], rtol=1e-12)


def test_trailer_columns_follow_model_md(example_vehicle):
    v = example_vehicle
    p = _symbols(v)
    S, u = paper_matrices(v, U).S, U
    C2 = v.trailer.axle_cornering_stiffness
    l2k = np.array(v.trailer.axle_positions)
    l2c = p["l2c"]
    sumC, sumCl = 3 * C2, C2 * l2k.sum()
    # docs/model.md (3)-(6) with F2k = -C2 (beta2 - l2k r2 / u)
    assert S[Row.LATERAL, X.BETA2] == pytest.approx(-sumC)
    assert S[Row.LATERAL, X.R2] == pytest.approx((sumCl - p["m2"] * u**2) / u)
    assert S[Row.TRAILER_YAW, X.BETA2] == pytest.approx(C2 * (l2c + l2k).sum())
    assert S[Row.TRAILER_YAW, X.R2] == pytest.approx((p["m2"] * l2c * u**2 - C2 * ((l2c + l2k) * l2k).sum()) / u)
    assert S[Row.TRAILER_ROLL, X.PHI2_DOT] == pytest.approx(-p["C2"])
    assert S[Row.TRAILER_ROLL, X.BETA2] == pytest.approx(-p["h2cr"] * sumC)
    assert S[Row.TRAILER_ROLL, X.R2] == pytest.approx((p["h2cr"] * sumCl - (p["m2"] * p["h2cr"] - p["m2s"] * p["h2sr"]) * u**2) / u)
    assert S[Row.HITCH, X.R2] == pytest.approx(-1.0)


def test_appendix1_V_and_W(example_vehicle):
    p = _symbols(example_vehicle)
    pm = paper_matrices(example_vehicle, U)
    V = np.zeros((6, 8))
    # printed V has 9 columns (a stray one). Row 1 [0, -h1sr m1s/m1, u1, 0, ...] puts its entries on
    # phi1'' and beta1'; row 4 [0 x6, -h2sr m2s/m2, u1, 0] prints them one column to the right of the
    # same pattern for the trailer (phi2'', beta2' are columns 6, 7 of 8), so the stray column sits
    # at the start of row 4 there. a_y = u (beta' + r) - (ms hsr / m) phi'' + g sin(phi) fixes which.
    V[0, 1], V[0, 2] = -p["h1sr"] * p["m1s"] / p["m1"], U
    V[3, 5], V[3, 6] = -p["h2sr"] * p["m2s"] / p["m2"], U
    np.testing.assert_allclose(pm.V, V, rtol=1e-12, atol=0)
    W = np.zeros((6, 8))
    # printed W row 1 is [-g, 0, 0, u1, 0...]: the -g is WRONG for ISO 8855 roll (positive right side
    # down): the accelerometer reads a_y + g sin(phi) -- see test_at_rest_on_cross_slope. We carry +g.
    W[0, 0], W[0, 3] = +g, U
    W[1, 3] = 1.0
    W[2, 1] = 1.0
    W[3, 4], W[3, 7] = +g, U
    W[4, 7] = 1.0
    W[5, 5] = 1.0
    np.testing.assert_allclose(pm.W, W, rtol=1e-12, atol=0)


def test_state_space_is_appendix_composition(example_vehicle):
    pm = paper_matrices(example_vehicle, U)
    A, B = linear_state_space(example_vehicle, U)
    np.testing.assert_allclose(pm.M @ A, pm.S, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(pm.M @ B, pm.E, rtol=1e-9, atol=1e-6)
    C, D = linear_output_matrices(example_vehicle, U)
    np.testing.assert_allclose(C, pm.V @ A + pm.W, rtol=1e-12)
    np.testing.assert_allclose(D, pm.V @ B, rtol=1e-12)


def test_at_rest_on_cross_slope(example_vehicle):
    """A vehicle at rest on a cross-slope (right side down by phi): no motion, a_y reads +g sin(phi).

    Body y axis after a roll phi about x (y toward z) is (0, cos phi, sin phi); the specific force at
    rest is (0, 0, +g) (the ground pushes up), so the reading is +g sin(phi) > 0: the accelerometer
    "feels" the downhill side as if the body accelerated left (uphill). Paper W prints -g: wrong sign.
    """
    C, _ = linear_output_matrices(example_vehicle, 10.0)
    slope = np.radians(3.0)
    x = np.zeros(8)
    x[X.PHI1] = x[X.PHI2] = slope
    # pure gravity part: V A x would add the sprung-mass roll-back acceleration, so take W alone
    W = paper_matrices(example_vehicle, 10.0).W
    z = W @ x
    assert z[Z.TRACTOR_LAT_ACCEL] == pytest.approx(g * np.sin(slope), rel=2e-3)
    assert z[Z.TRAILER_LAT_ACCEL] == pytest.approx(g * np.sin(slope), rel=2e-3)
    assert z[Z.TRACTOR_LAT_ACCEL] > 0


@pytest.mark.parametrize("u", [0.2, 1.0])
def test_low_speed_steady_turn_is_kinematic(example_vehicle, u):
    """With one trailer axle (no tandem scrub) r -> u delta / (l1f + l1r) as u -> 0."""
    v = example_vehicle.with_changes(**{"trailer.axle_spacing": 0.0})
    A, B = linear_state_space(v, u)
    delta = 0.05
    xs = -np.linalg.solve(A, B * delta)
    wheelbase = v.tractor.front_axle + v.tractor.rear_axle
    assert xs[X.R1] == pytest.approx(u * delta / wheelbase, rel=1e-3)
    assert xs[X.R2] == pytest.approx(xs[X.R1], rel=1e-9)
    assert xs[X.PHI1] > 0 and xs[X.PHI2] > 0  # outward roll in a left turn (docs/model.md sign)


def test_steady_turn_understeer_and_outward_roll(example_vehicle):
    """Steady left turn: r = u delta / (wheelbase + K u^2) with K > 0 growing with speed; roll outward."""
    v = example_vehicle
    delta = 0.02
    wheelbase = v.tractor.front_axle + v.tractor.rear_axle
    gains = []
    for u in (5.0, 15.0, 25.0):
        A, B = linear_state_space(v, u)
        xs = -np.linalg.solve(A, B * delta)
        gains.append(u * delta / xs[X.R1] - wheelbase)  # effective wheelbase excess
        C, D = linear_output_matrices(v, u)
        z = C @ xs + D * delta
        assert xs[X.PHI1] > 0 and xs[X.PHI2] > 0
        # steady state: a_y = u r + g phi, the accelerometer reads more than u r (outward roll)
        assert z[Z.TRACTOR_LAT_ACCEL] == pytest.approx(u * xs[X.R1] + g * xs[X.PHI1], rel=1e-6)
    assert gains[0] < gains[1] < gains[2]
    # understeer gradient: excess grows ~ u^2 at speed
    assert gains[2] > 0



@pytest.mark.parametrize("udot", [-3.0, 1.5])
def test_speed_rate_terms_conserve_lateral_momentum_without_tyre_forces(example_vehicle, udot):
    """With u' beta in a_i (tuning speed_rate_terms): no tyre force, no roll, no yaw -> the lateral
    velocity u beta stays constant, so beta' = -(u'/u) beta, and the accelerometers read 0."""
    from filters.model import measurement, model_arrays, speed_terms

    arrays = model_arrays(example_vehicle)
    u = 12.0
    terms = speed_terms(arrays, np.array([u]), np.array([udot]))
    x = np.zeros((1, 1, 8))
    x[..., X.BETA1] = x[..., X.BETA2] = 0.05          # both units sliding sideways, no articulation rate
    xdot = x @ terms.A0t                               # the dynamics with every tyre force zero
    assert xdot[0, 0, X.BETA1] == pytest.approx(-udot / u * 0.05, rel=1e-9)
    assert xdot[0, 0, X.BETA2] == pytest.approx(-udot / u * 0.05, rel=1e-9)
    for s in (X.R1, X.R2, X.PHI1_DOT, X.PHI2_DOT):
        assert abs(xdot[0, 0, s]) < 1e-12
    z = measurement(terms, x, xdot)[0, 0]
    assert abs(z[Z.TRACTOR_LAT_ACCEL]) < 1e-12 and abs(z[Z.TRAILER_LAT_ACCEL]) < 1e-12
    # the paper's constant-speed model keeps beta constant instead
    plain = speed_terms(arrays, np.array([u]))
    assert abs((x @ plain.A0t)[0, 0, X.BETA1]) < 1e-12
