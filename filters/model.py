"""The 5-DoF linear yaw-roll model of a tractor-semitrailer (Morrison & Cebon 2016, Eq. 2-3, App. 1).

The model *describes*; the filters compute. One model with a pluggable tyre law:

    M(u) x_dot = S0(u) x + G F(alpha(x, delta, u))          (paper Eq. 2 with the tyre forces kept apart)
    alpha = L(u) x - e delta                                (axle slip angles, small angles)
    z     = V(u) x_dot + W(u) x + g sin(phi) terms          (paper Eq. 3, accelerometer includes +g sin phi)

x = [phi1, phi1_dot, beta1, r1, phi2, phi2_dot, beta2, r2] (``filters.layout.State``), F the five axle
lateral forces front to rear (``filters.layout.Axle``), z in ``filters.layout.Measurement`` order.
With the linear tyre law F = -C alpha this is the paper's M x_dot = S x + E delta, so
A = M^-1 S, B = M^-1 E, C = V A + W, D = V B (Appendix 1).

Rows of M, S0 and G are the equations of ``docs/model.md`` (re-derived and checked there
and in ``tests/filters/test_observer_model.py``): tractor yaw about the hitch, tractor roll, lateral (both
units), trailer yaw about the hitch, trailer roll, hitch constraint (divided by -u as in the paper),
and the two roll kinematics rows. The hitch force is eliminated.

Deviation from the printed Appendix 1 (which reached us garbled): the accelerometer rows of W carry
+g, not -g. A lateral accelerometer on a body rolled by phi (positive right side down, ISO 8855)
reads the specific force's body-y component, a_y + g sin(phi); a vehicle at rest on a cross-slope
proves the sign (``tests/filters/test_observer_model.py::test_at_rest_on_cross_slope``).

Every function accepts B vehicle variants at once (a leading batch axis) and many states per
variant (a sigma-point axis), so the UKF and batched sensitivity runs vectorise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from enum import IntEnum
from typing import Sequence

import numpy as np

from filters import linalg
from filters.layout import N_AXLES, N_MEASUREMENTS, N_VEHICLE_STATES, Axle, Measurement, State
from filters.vehicle import GRAVITY_M_S2, Vehicle


class Row(IntEnum):
    """The equations (rows of M, S, E), in the paper's order (Appendix 1)."""

    TRACTOR_YAW = 0     # yaw of the tractor, moments about the hitch
    TRACTOR_ROLL = 1    # roll of the tractor sprung mass (+ h1cr x tractor lateral)
    LATERAL = 2         # lateral force balance of both units together
    TRAILER_YAW = 3     # yaw of the semitrailer, moments about the hitch
    TRAILER_ROLL = 4    # roll of the semitrailer sprung mass (+ h2cr x trailer lateral)
    HITCH = 5           # equal lateral acceleration of the coupling point, divided by -u
    PHI1 = 6            # d/dt phi1 = phi1_dot
    PHI2 = 7            # d/dt phi2 = phi2_dot


NX = N_VEHICLE_STATES
NF = N_AXLES
NZ = N_MEASUREMENTS


@dataclass(frozen=True)
class ModelArrays:
    """Speed-independent coefficient arrays of B vehicle variants (leading axis B).

    M(u) = Mc + u Mu + Mi / u                (B, 8, 8)
    S0(u) = Sc + u Su                        (B, 8, 8)   non-tyre terms of S
    G                                        (B, 8, 5)   axle forces into the equations, m or 1
    L(u) = Lc + Li / u;  alpha = L x - e delta (B, 5, 8), e (5,)
    V(u) = Vu u + Vc;  W(u) = Wu u + Wc      (B, 6, 8)   W without gravity
    gravity_rows (B, 6, 8): g at [a_y1, phi1] and [a_y2, phi2] (multiplies sin(phi))
    nominal_stiffness (B, 5) N/rad, tyre-independent geometry for the tyre laws.
    """

    Mc: np.ndarray
    Mu: np.ndarray
    Mi: np.ndarray
    Sc: np.ndarray
    Su: np.ndarray
    G: np.ndarray
    Lc: np.ndarray
    Li: np.ndarray
    e: np.ndarray
    Vc: np.ndarray
    Vu: np.ndarray
    Wc: np.ndarray
    Wu: np.ndarray
    gravity_rows: np.ndarray
    nominal_stiffness: np.ndarray

    @property
    def batch(self) -> int:
        return self.Mc.shape[0]

    @cached_property
    def transposed(self):
        """Precomputed right-hand sides [Sc | G], [Su | 0] and transposed maps for speed_terms."""
        T = lambda a: np.ascontiguousarray(a.mT)
        rhs_c = np.concatenate([self.Sc, self.G], axis=-1)
        rhs_u = np.concatenate([self.Su, np.zeros_like(self.G)], axis=-1)
        return rhs_c, rhs_u, dict(Lct=T(self.Lc), Lit=T(self.Li), Vct=T(self.Vc), Vut=T(self.Vu),
                                  Wct=T(self.Wc), Wut=T(self.Wu), gt=T(self.gravity_rows))


def _vehicle_arrays(v: Vehicle) -> dict[str, np.ndarray]:
    """Coefficient arrays of one vehicle (docs/model.md "Equations of motion"; paper Appendix 1)."""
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


def model_arrays(vehicles: Vehicle | Sequence[Vehicle]) -> ModelArrays:
    """Stack the coefficient arrays of one or B vehicles (leading axis B)."""
    if isinstance(vehicles, Vehicle):
        vehicles = [vehicles]
    parts = [_vehicle_arrays(v) for v in vehicles]
    stacked = {k: np.stack([p[k] for p in parts]) for k in parts[0]}
    stacked["e"] = parts[0]["e"]
    return ModelArrays(**stacked)


@dataclass(frozen=True)
class SpeedTerms:
    """Everything of the model that depends on the forward speed u only, for one step.

    Stored transposed for row-vector states (x @ A0t): A0t = (M^-1 S0)^T (B,8,8) 1/s,
    BGt = (M^-1 G)^T (B,5,8), Lt (B,8,5) slip map, Vt, Wt (B,8,6) measurement maps (W without
    gravity), gravity_t (B,8,6); u (B,) m/s; e (5,) steer column of alpha. The properties A0, BG,
    L, V, W, gravity_rows give the column-vector forms.
    """

    u: np.ndarray
    A0t: np.ndarray
    BGt: np.ndarray
    Lt: np.ndarray
    Vt: np.ndarray
    Wt: np.ndarray
    gravity_t: np.ndarray
    e: np.ndarray
    cache: dict = field(default_factory=dict, compare=False, repr=False)  # filters' per-step matrices

    def step(self, j: int) -> "SpeedTerms":
        """Step j of a block made by ``speed_terms_block`` (leading axes (B, K) -> (B,))."""
        return SpeedTerms(u=self.u[:, j], A0t=self.A0t[:, j], BGt=self.BGt[:, j], Lt=self.Lt[:, j],
                          Vt=self.Vt[:, j], Wt=self.Wt[:, j], gravity_t=self.gravity_t, e=self.e,
                          cache={k: v[:, j] for k, v in self.cache.items()})

    A0 = property(lambda self: self.A0t.mT)
    BG = property(lambda self: self.BGt.mT)
    L = property(lambda self: self.Lt.mT)
    V = property(lambda self: self.Vt.mT)
    W = property(lambda self: self.Wt.mT)
    gravity_rows = property(lambda self: self.gravity_t.mT)


def _speed_rate_terms(M, rhs, Wt, udot, uc) -> None:
    """Add the u' beta part of a_i = u beta_i' + u' beta_i + u r_i (in place).

    The paper's model has constant speed (a_i = u (beta_i' + r_i)). While braking, d(u beta)/dt
    also carries u' beta: every equation that holds a_i gains -(u'/u) M[:, beta_i] beta_i (M's
    beta_i' column is u times a_i's coefficient, also in the hitch row divided by -u), and each
    accelerometer row gains u' beta_i.
    """
    beta = [State.BETA1, State.BETA2]
    rhs[..., :, beta] -= (udot[..., None, None] / uc) * M[..., :, beta]
    Wt[..., State.BETA1, Measurement.TRACTOR_LAT_ACCEL] += udot
    Wt[..., State.BETA2, Measurement.TRAILER_LAT_ACCEL] += udot


def speed_terms(arrays: ModelArrays, speed_m_s: np.ndarray | float, speed_rate_m_s2=None) -> SpeedTerms:
    """Evaluate the speed-dependent matrices at u (scalar or (B,)). u must be > 0.

    ``speed_rate_m_s2`` (B,) adds the u' beta terms (``_speed_rate_terms``); None keeps the paper's
    constant-speed model.
    """
    u = np.asarray(speed_m_s, dtype=float)
    if u.shape != (arrays.batch,):
        u = np.broadcast_to(u, (arrays.batch,))
    uc = u[:, None, None]
    # M(u) = Mc + u Mu + Mi/u ; one LU solve for M^-1 [S0(u) | G]
    M = arrays.Mc + uc * arrays.Mu + arrays.Mi / uc
    rhs_c, rhs_u, tr = arrays.transposed
    rhs = rhs_c + uc * rhs_u
    Wt = tr["Wct"] + uc * tr["Wut"]
    if speed_rate_m_s2 is not None:
        _speed_rate_terms(M, rhs, Wt, np.broadcast_to(np.asarray(speed_rate_m_s2, float), u.shape), uc)
    sol = linalg.solve(M, rhs)
    solt = np.ascontiguousarray(sol.mT)   # matmul is 3x slower on transposed views
    return SpeedTerms(u=u, A0t=solt[:, :NX], BGt=solt[:, NX:], Lt=tr["Lct"] + tr["Lit"] / uc,
                      Vt=tr["Vct"] + uc * tr["Vut"], Wt=Wt, gravity_t=tr["gt"], e=arrays.e)


def speed_terms_block(arrays: ModelArrays, speed_m_s: np.ndarray, speed_rate_m_s2=None) -> SpeedTerms:
    """``speed_terms`` for K steps at once: speeds (B, K) -> terms with leading axes (B, K).

    The inputs of a log are known before filtering, so the driver evaluates M(u)^-1 [S0 | G] for a
    block of steps in one vectorised solve instead of one small solve per step; ``.step(j)`` slices.
    """
    u = np.asarray(speed_m_s, dtype=float)
    uc = u[:, :, None, None]
    M = arrays.Mc[:, None] + uc * arrays.Mu[:, None] + arrays.Mi[:, None] / uc
    rhs_c, rhs_u, tr = arrays.transposed
    rhs = rhs_c[:, None] + uc * rhs_u[:, None]
    Wt = tr["Wct"][:, None] + uc * tr["Wut"][:, None]
    if speed_rate_m_s2 is not None:
        _speed_rate_terms(M, rhs, Wt, np.asarray(speed_rate_m_s2, float), uc)
    sol = np.linalg.solve(M, rhs)
    solt = np.ascontiguousarray(sol.mT)
    return SpeedTerms(u=u, A0t=solt[:, :, :NX], BGt=solt[:, :, NX:], Lt=tr["Lct"][:, None] + tr["Lit"][:, None] / uc,
                      Vt=tr["Vct"][:, None] + uc * tr["Vut"][:, None], Wt=Wt, gravity_t=tr["gt"], e=arrays.e)


def slip_angles(terms: SpeedTerms, xv: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Axle slip angles alpha = L(u) x - e delta, rad. xv (B,S,8), delta (B,) -> (B,S,5)."""
    # docs/model.md: alpha_1f = beta1 + l1f r1/u - delta, alpha_1r = beta1 - l1r r1/u, alpha_2k = beta2 - l2k r2/u
    return xv @ terms.Lt - delta[:, None, None] * terms.e


def vehicle_derivative(terms: SpeedTerms, xv: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """x_dot = M^-1 (S0 x + G F) (paper Eq. 2). xv (B,S,8), forces (B,S,5) N -> (B,S,8)."""
    return xv @ terms.A0t + forces @ terms.BGt


def measurement(terms: SpeedTerms, xv: np.ndarray, xdot: np.ndarray, *, small_angle: bool = False) -> np.ndarray:
    """z = V x_dot + W x + g sin(phi) (paper Eq. 3, +g: see module docstring). -> (B,S,6).

    ``small_angle=True`` uses g phi instead of g sin(phi) (the linear model of Eq. 3).
    """
    z = xdot @ terms.Vt + xv @ terms.Wt
    # accelerometers: + g sin(phi_i) (sin of the two roll angles only)
    for row, state in ((Measurement.TRACTOR_LAT_ACCEL, State.PHI1), (Measurement.TRAILER_LAT_ACCEL, State.PHI2)):
        phi = xv[..., state]
        z[..., row] += GRAVITY_M_S2 * (phi if small_angle else np.sin(phi))
    return z


@dataclass(frozen=True)
class PaperMatrices:
    """The matrices of paper Appendix 1 for one vehicle at one speed (linear nominal tyres).

    M, S (8,8), E (8,), V (6,8), W (6,8) with W's gravity entries +g (see module docstring).
    """

    M: np.ndarray
    S: np.ndarray
    E: np.ndarray
    V: np.ndarray
    W: np.ndarray


def paper_matrices(vehicle: Vehicle, speed_m_s: float, stiffness_N_per_rad: Sequence[float] | None = None) -> PaperMatrices:
    """M, S, E, V, W of Appendix 1 with linear tyres F = -C alpha (Eq. 1).

    ``stiffness_N_per_rad`` gives the five axle cornering stiffnesses (default: the nominal ones).
    """
    u = _check_speed(speed_m_s)
    arr = model_arrays(vehicle)
    C = np.asarray(vehicle.nominal_cornering_stiffness if stiffness_N_per_rad is None else stiffness_N_per_rad, float)
    M = arr.Mc[0] + u * arr.Mu[0] + arr.Mi[0] / u
    L = arr.Lc[0] + arr.Li[0] / u
    # Eq. 1 in Eq. 2: G F = -G C (L x - e delta)  =>  S = S0 - G C L,  E = G C e
    S = arr.Sc[0] + u * arr.Su[0] - arr.G[0] @ (C[:, None] * L)
    E = arr.G[0] @ (C * arr.e)
    V = arr.Vc[0] + u * arr.Vu[0]
    W = arr.Wc[0] + u * arr.Wu[0] + arr.gravity_rows[0]
    return PaperMatrices(M=M, S=S, E=E, V=V, W=W)


def linear_state_space(vehicle: Vehicle, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous x_dot = A x + B delta of paper Eq. 2 with the nominal linear tyres.

    Returns A (8,8) in 1/s (and dimensionless rows of the roll kinematics) and B (8,) per rad of
    road-wheel angle, in ``filters.layout.State`` order. ``speed_m_s`` > 0.
    """
    p = paper_matrices(vehicle, speed_m_s)
    # App. 1: A = M^-1 S, B = M^-1 E
    return np.linalg.solve(p.M, p.S), np.linalg.solve(p.M, p.E)


def linear_output_matrices(vehicle: Vehicle, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """z = C x + D delta of paper Eq. 3, z in ``filters.layout.Measurement`` order.

    Rows: tractor a_y (m/s^2, accelerometer reading incl. +g phi), r1, phi1_dot, trailer a_y, r2,
    phi2_dot. Returns C (6,8), D (6,).
    """
    p = paper_matrices(vehicle, speed_m_s)
    A = np.linalg.solve(p.M, p.S)
    B = np.linalg.solve(p.M, p.E)
    # App. 1: C = V A + W, D = V B
    return p.V @ A + p.W, p.V @ B


def _check_speed(speed_m_s: float) -> float:
    u = float(speed_m_s)
    if not np.isfinite(u) or u <= 0.0:
        from filters.errors import UsageError

        raise UsageError(f"the linear model needs a forward speed > 0 m/s, found {speed_m_s}",
                         hint="the 1/u terms of Eq. 2 are undefined at rest; hold the observer below min_speed")
    return u
