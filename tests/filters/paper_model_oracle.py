"""The paper's tractor-semitrailer equations written out by hand, row by row (an oracle).

This is the model as it stood before the layout became data: the equations of docs/model.md for
the one vehicle of the paper, with the hitch force eliminated by hand (Appendix 1). The general
assembly (``filters.model._vehicle_arrays``) must give these arrays for the legacy vehicle;
tests/filters/test_layouts.py compares them. Kept in tests only, never imported by the tool.
"""

from __future__ import annotations

import numpy as np

from filters.layout import Axle, Measurement, State
from filters.model import Row
from filters.vehicle import GRAVITY_M_S2

NX, NF, NZ = len(State), len(Axle), len(Measurement)


def paper_vehicle_arrays(v) -> dict[str, np.ndarray]:
    """Coefficient arrays of the legacy vehicle ``v`` (its ``tractor``/``trailer``/``hitch`` sections)."""
    t, s, g = v.tractor, v.trailer, GRAVITY_M_S2
    m1, m1s, I1zz, I1xx, I1xz = t.mass, t.sprung_mass, t.yaw_inertia, t.roll_inertia, t.yaw_roll_product
    l1f, l1r, l1c, h1sr, h1cr = t.front_axle, t.rear_axle, t.hitch, t.roll_axis_to_cog, t.roll_axis_to_hitch
    K1, C1 = t.roll_stiffness, t.roll_damping
    m2, m2s, I2zz, I2xx, I2xz = s.mass, s.sprung_mass, s.yaw_inertia, s.roll_inertia, s.yaw_roll_product
    l2c, h2sr, h2cr = s.hitch, s.roll_axis_to_cog, s.roll_axis_to_hitch
    K2, C2 = s.roll_stiffness, s.roll_damping
    K12 = v.hitch.roll_stiffness
    l2k = s.axle_positions  # front, middle, rear axle behind the trailer CoG

    R, X, A = Row, State, Axle
    Mc, Mu, Mi = (np.zeros((NX, NX)) for _ in range(3))
    Sc, Su = np.zeros((NX, NX)), np.zeros((NX, NX))
    G = np.zeros((NX, NF))

    # docs/model.md (1): I1zz r1' + m1 l1c a1 - (I1xz + m1s l1c h1sr) phi1'' = (l1f + l1c) F1f - (l1r - l1c) F1r,
    # a1 = u (beta1' + r1)
    Mc[R.TRACTOR_YAW, X.PHI1_DOT] = -(I1xz + m1s * l1c * h1sr)
    Mu[R.TRACTOR_YAW, X.BETA1] = m1 * l1c
    Mc[R.TRACTOR_YAW, X.R1] = I1zz
    Su[R.TRACTOR_YAW, X.R1] = -m1 * l1c
    G[R.TRACTOR_YAW, A.TRACTOR_FRONT] = l1f + l1c
    G[R.TRACTOR_YAW, A.TRACTOR_REAR] = -(l1r - l1c)

    # docs/model.md (2): [I1xx + m1s h1sr (h1sr - h1cr)] phi1'' - I1xz r1' + (m1 h1cr - m1s h1sr) a1
    #   = (m1s g h1sr - K1 - K12) phi1 - C1 phi1' + K12 phi2 + h1cr (F1f + F1r)
    Mc[R.TRACTOR_ROLL, X.PHI1_DOT] = I1xx + m1s * h1sr * (h1sr - h1cr)
    Mc[R.TRACTOR_ROLL, X.R1] = -I1xz
    Mu[R.TRACTOR_ROLL, X.BETA1] = m1 * h1cr - m1s * h1sr
    Su[R.TRACTOR_ROLL, X.R1] = -(m1 * h1cr - m1s * h1sr)
    Sc[R.TRACTOR_ROLL, X.PHI1] = m1s * g * h1sr - K1 - K12
    Sc[R.TRACTOR_ROLL, X.PHI1_DOT] = -C1
    Sc[R.TRACTOR_ROLL, X.PHI2] = K12
    G[R.TRACTOR_ROLL, A.TRACTOR_FRONT] = h1cr
    G[R.TRACTOR_ROLL, A.TRACTOR_REAR] = h1cr

    # docs/model.md (3): m1 a1 - m1s h1sr phi1'' + m2 a2 - m2s h2sr phi2'' = sum of all axle forces
    Mc[R.LATERAL, X.PHI1_DOT] = -m1s * h1sr
    Mu[R.LATERAL, X.BETA1] = m1
    Su[R.LATERAL, X.R1] = -m1
    Mc[R.LATERAL, X.PHI2_DOT] = -m2s * h2sr
    Mu[R.LATERAL, X.BETA2] = m2
    Su[R.LATERAL, X.R2] = -m2
    G[R.LATERAL, :] = 1.0

    # docs/model.md (4): I2zz r2' - m2 l2c a2 - (I2xz - m2s l2c h2sr) phi2'' = -sum_k (l2c + l2k) F2k
    Mc[R.TRAILER_YAW, X.PHI2_DOT] = -(I2xz - m2s * l2c * h2sr)
    Mu[R.TRAILER_YAW, X.BETA2] = -m2 * l2c
    Mc[R.TRAILER_YAW, X.R2] = I2zz
    Su[R.TRAILER_YAW, X.R2] = m2 * l2c
    for axle, lk in zip((A.TRAILER_FRONT, A.TRAILER_MIDDLE, A.TRAILER_REAR), l2k):
        G[R.TRAILER_YAW, axle] = -(l2c + lk)
        G[R.TRAILER_ROLL, axle] = h2cr

    # docs/model.md (5): [I2xx + m2s h2sr (h2sr - h2cr)] phi2'' - I2xz r2' + (m2 h2cr - m2s h2sr) a2
    #   = K12 phi1 + (m2s g h2sr - K2 - K12) phi2 - C2 phi2' + h2cr sum_k F2k
    Mc[R.TRAILER_ROLL, X.PHI2_DOT] = I2xx + m2s * h2sr * (h2sr - h2cr)
    Mc[R.TRAILER_ROLL, X.R2] = -I2xz
    Mu[R.TRAILER_ROLL, X.BETA2] = m2 * h2cr - m2s * h2sr
    Su[R.TRAILER_ROLL, X.R2] = -(m2 * h2cr - m2s * h2sr)
    Sc[R.TRAILER_ROLL, X.PHI1] = K12
    Sc[R.TRAILER_ROLL, X.PHI2] = m2s * g * h2sr - K2 - K12
    Sc[R.TRAILER_ROLL, X.PHI2_DOT] = -C2

    # docs/model.md (6) divided by -u (paper App. 1 row 6):
    # h1cr phi1''/u - (beta1' + r1) + l1c r1'/u - h2cr phi2''/u + (beta2' + r2) + l2c r2'/u = 0
    Mi[R.HITCH, X.PHI1_DOT] = h1cr
    Mc[R.HITCH, X.BETA1] = -1.0
    Mi[R.HITCH, X.R1] = l1c
    Mi[R.HITCH, X.PHI2_DOT] = -h2cr
    Mc[R.HITCH, X.BETA2] = 1.0
    Mi[R.HITCH, X.R2] = l2c
    Sc[R.HITCH, X.R1] = 1.0
    Sc[R.HITCH, X.R2] = -1.0

    # docs/model.md (7), (8): d/dt phi_i = phi_i_dot (M's column is the derivative of phi_i)
    Mc[R.PHI1, X.PHI1] = 1.0
    Sc[R.PHI1, X.PHI1_DOT] = 1.0
    Mc[R.PHI2, X.PHI2] = 1.0
    Sc[R.PHI2, X.PHI2_DOT] = 1.0

    # Axle slip angles (docs/model.md): a1f = b1 + l1f r1/u - delta, a1r = b1 - l1r r1/u, a2k = b2 - l2k r2/u
    Lc, Li = np.zeros((NF, NX)), np.zeros((NF, NX))
    e = np.zeros(NF)
    Lc[A.TRACTOR_FRONT, X.BETA1] = 1.0
    Li[A.TRACTOR_FRONT, X.R1] = l1f
    e[A.TRACTOR_FRONT] = 1.0
    Lc[A.TRACTOR_REAR, X.BETA1] = 1.0
    Li[A.TRACTOR_REAR, X.R1] = -l1r
    for axle, lk in zip((A.TRAILER_FRONT, A.TRAILER_MIDDLE, A.TRAILER_REAR), l2k):
        Lc[axle, X.BETA2] = 1.0
        Li[axle, X.R2] = -lk

    # Measurements (paper Eq. 3; docs/model.md "Measurement model"), sensors at each unit's CoG:
    # a_yi = u (beta_i' + r_i) - (mis hisr / mi) phi_i'' + g sin(phi_i);  r_i;  phi_i'
    Z = Measurement
    Vc, Vu, Wc, Wu, grav = (np.zeros((NZ, NX)) for _ in range(5))
    Vu[Z.TRACTOR_LAT_ACCEL, X.BETA1] = 1.0
    Vc[Z.TRACTOR_LAT_ACCEL, X.PHI1_DOT] = -m1s * h1sr / m1
    Wu[Z.TRACTOR_LAT_ACCEL, X.R1] = 1.0
    grav[Z.TRACTOR_LAT_ACCEL, X.PHI1] = g
    Wc[Z.TRACTOR_YAW_RATE, X.R1] = 1.0
    Wc[Z.TRACTOR_ROLL_RATE, X.PHI1_DOT] = 1.0
    Vu[Z.TRAILER_LAT_ACCEL, X.BETA2] = 1.0
    Vc[Z.TRAILER_LAT_ACCEL, X.PHI2_DOT] = -m2s * h2sr / m2
    Wu[Z.TRAILER_LAT_ACCEL, X.R2] = 1.0
    grav[Z.TRAILER_LAT_ACCEL, X.PHI2] = g
    Wc[Z.TRAILER_YAW_RATE, X.R2] = 1.0
    Wc[Z.TRAILER_ROLL_RATE, X.PHI2_DOT] = 1.0

    return dict(Mc=Mc, Mu=Mu, Mi=Mi, Sc=Sc, Su=Su, G=G, Lc=Lc, Li=Li, e=e, Vc=Vc, Vu=Vu, Wc=Wc, Wu=Wu,
                gravity_rows=grav, nominal_stiffness=np.asarray(v.nominal_cornering_stiffness, dtype=float))

