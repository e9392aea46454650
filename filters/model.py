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
from filters.layout import ModelLayout
from filters.vehicle import GRAVITY_M_S2, Vehicle


class Row(IntEnum):
    """The equations (rows of M, S, E) of the paper's vehicle, in the paper's order (Appendix 1).

    Other layouts have rows in the same order unit by unit (``_vehicle_arrays``)."""

    TRACTOR_YAW = 0     # yaw of the tractor, moments about the hitch
    TRACTOR_ROLL = 1    # roll of the tractor sprung mass (+ h1cr x tractor lateral)
    LATERAL = 2         # lateral force balance of both units together
    TRAILER_YAW = 3     # yaw of the semitrailer, moments about the hitch
    TRAILER_ROLL = 4    # roll of the semitrailer sprung mass (+ h2cr x trailer lateral)
    HITCH = 5           # equal lateral acceleration of the coupling point, divided by -u
    PHI1 = 6            # d/dt phi1 = phi1_dot
    PHI2 = 7            # d/dt phi2 = phi2_dot



@dataclass(frozen=True)
class ModelArrays:
    """Speed-independent coefficient arrays of B vehicle variants (leading axis B).

    M(u) = Mc + u Mu + Mi / u                (B, nx, nx)
    S0(u) = Sc + u Su                        (B, nx, nx)   non-tyre terms of S
    G                                        (B, nx, nf)   axle forces into the equations, m or 1
    L(u) = Lc + Li / u;  alpha = L x - e delta (B, nf, nx), e (nf,) steer ratios
    V(u) = Vu u + Vc;  W(u) = Wu u + Wc      (B, nz, nx)   W without gravity
    gravity_rows (B, nz, nx): g at [a_yi, phi_i] (multiplies sin(phi_i))
    nominal_stiffness (B, nf) N/rad, tyre-independent geometry for the tyre laws.
    layout: the vehicles' ``ModelLayout`` (8 states, 6 measurements, 5 axles for the paper's vehicle).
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
    layout: ModelLayout = field(compare=False, repr=False)

    @property
    def batch(self) -> int:
        return self.Mc.shape[0]

    @property
    def nx(self) -> int:
        return self.Mc.shape[-1]

    @cached_property
    def accelerometers(self) -> tuple[tuple[int, int, int | None], ...]:
        """(measurement row, beta state, phi state or None) of each unit's lateral accelerometer."""
        return tuple((u.lat_accel, u.beta, u.phi) for u in self.layout.units)

    @cached_property
    def transposed(self):
        """Precomputed right-hand sides [Sc | G], [Su | 0] and transposed maps for speed_terms."""
        T = lambda a: np.ascontiguousarray(a.mT)
        rhs_c = np.concatenate([self.Sc, self.G], axis=-1)
        rhs_u = np.concatenate([self.Su, np.zeros_like(self.G)], axis=-1)
        return rhs_c, rhs_u, dict(Lct=T(self.Lc), Lit=T(self.Li), Vct=T(self.Vc), Vut=T(self.Vu),
                                  Wct=T(self.Wc), Wut=T(self.Wu), gt=T(self.gravity_rows))


def _vehicle_arrays(v: Vehicle) -> dict[str, np.ndarray]:
    """Coefficient arrays of one vehicle, assembled unit by unit (docs/model.md "Equations of motion").

    Each unit i contributes Newton-Euler equations with the lateral force of each coupling j as an
    extra unknown F_cj (on the unit behind, leftward positive; minus that on the unit ahead):

      lateral:  m_i a_i - m_is h_isr phi_i'' - F_c(on i)                = sum_k F_k
      yaw:      I_izz r_i' - I_ixz phi_i'' - x_c F_c(on i)              = sum_k x_k F_k
      roll:     (I_ixx + m_is h_isr^2) phi_i'' - I_ixz r_i' - m_is h_isr a_i + h_c F_c(on i)
                = (m_is g h_isr - K_i) phi_i - C_i phi_i' - K_c (phi_i - phi_other)
      with a_i = u (beta_i' + r_i), x the position (forward of the CoG), h the height above the
      unit's roll axis of the coupling. Tyre forces act at the roll centre (no roll moment).

    The coupling forces are eliminated as the paper does (App. 1): a unit's yaw and roll rows take
    the sum of the lateral rows of the units on *its* side of each of its couplings (which holds
    that coupling's force alone); the lateral rows become one, the sum over all units. Then each
    coupling's velocity constraint, divided by -u (paper App. 1 row 6), and d/dt phi_i = phi_i_dot.
    Row order: unit 1 yaw, roll; total lateral; units 2.. yaw, roll; couplings; roll kinematics —
    for the paper's vehicle exactly ``Row`` and the printed Appendix 1 (tests/filters/
    test_observer_model.py checks the entries; tests/filters/test_layouts.py the legacy oracle).
    """
    lay = v.layout
    g = GRAVITY_M_S2
    nx, nf, nz, nu = lay.nx, lay.nf, lay.nz, len(v.units)
    nc = nu - 1
    ncol = nx + nc                     # unknowns: x_dot, then the coupling forces
    # raw equations: lateral (nu), yaw (nu), roll (units with roll)
    lat_row = {i: i for i in range(nu)}
    yaw_row = {i: nu + i for i in range(nu)}
    roll_row, r0 = {}, 2 * nu
    for i, ul in enumerate(lay.units):
        if ul.phi is not None:
            roll_row[i] = r0
            r0 += 1
    nraw = r0
    Mc_r, Mu_r = np.zeros((nraw, ncol)), np.zeros((nraw, ncol))
    Sc_r, Su_r = np.zeros((nraw, nx)), np.zeros((nraw, nx))
    G_r = np.zeros((nraw, nf))

    def accel(row: int, i: int, coef: float) -> None:
        """coef * a_i = coef * u (beta_i' + r_i): u beta_i' in M, -u r_i to the right-hand side."""
        Mu_r[row, lay.units[i].beta] += coef
        Su_r[row, lay.units[i].r] -= coef

    for i, (unit, ul) in enumerate(zip(v.units, lay.units)):
        roll = unit.roll
        # lateral: m_i a_i - m_is h_isr phi_i'' - F_c(on i) = sum_k F_k
        accel(lat_row[i], i, unit.mass)
        # yaw about the CoG: I_izz r_i' - I_ixz phi_i'' - x_c F_c(on i) = sum_k x_k F_k
        Mc_r[yaw_row[i], ul.r] = unit.yaw_inertia
        if roll is not None:
            Mc_r[lat_row[i], ul.phi_dot] = -roll.sprung_mass * roll.roll_axis_to_cog
            Mc_r[yaw_row[i], ul.phi_dot] = -roll.yaw_roll_product
            # roll of the sprung mass about the roll axis
            rr = roll_row[i]
            Mc_r[rr, ul.phi_dot] = roll.roll_inertia + roll.sprung_mass * roll.roll_axis_to_cog ** 2
            Mc_r[rr, ul.r] = -roll.yaw_roll_product
            accel(rr, i, -roll.sprung_mass * roll.roll_axis_to_cog)
            Sc_r[rr, ul.phi] = roll.sprung_mass * g * roll.roll_axis_to_cog - roll.roll_stiffness
            Sc_r[rr, ul.phi_dot] = -roll.roll_damping
        for k in range(nf):
            if lay.axle_unit[k] == i:
                G_r[lat_row[i], k] = 1.0
                G_r[yaw_row[i], k] = v.axles[k].x
    for j, coupling in enumerate(v.couplings):
        col = nx + j
        for i, sign, x, h in ((j, -1.0, v.units[j].rear_coupling,
                               v.units[j].roll.roll_axis_to_rear_coupling if v.units[j].roll else None),
                              (j + 1, 1.0, v.units[j + 1].front_coupling,
                               v.units[j + 1].roll.roll_axis_to_front_coupling if v.units[j + 1].roll else None)):
            # F_c(on i) = sign F_cj, moved to the left-hand side
            Mc_r[lat_row[i], col] -= sign
            Mc_r[yaw_row[i], col] -= sign * x
            if i in roll_row:
                Mc_r[roll_row[i], col] += sign * h
        a, b = lay.units[j], lay.units[j + 1]
        if a.phi is not None and b.phi is not None:
            K = coupling.roll_stiffness
            # -K_c (phi_a - phi_b) on a, -K_c (phi_b - phi_a) on b
            Sc_r[roll_row[j], a.phi] -= K
            Sc_r[roll_row[j], b.phi] += K
            Sc_r[roll_row[j + 1], b.phi] -= K
            Sc_r[roll_row[j + 1], a.phi] += K

    # Eliminate the coupling forces: T (nx - nc - n_roll, nraw) combines raw rows (docstring).
    def side_sum(j: int, i: int) -> np.ndarray:
        """Sum of the lateral rows of the units on unit i's side of coupling j (holds F_cj only)."""
        t = np.zeros(nraw)
        for k in (range(j + 1) if i <= j else range(j + 1, nu)):
            t[lat_row[k]] = 1.0
        return t

    def eliminated(row: int, i: int) -> np.ndarray:
        t = np.zeros(nraw)
        t[row] = 1.0
        for j in range(nc):
            coef = Mc_r[row, nx + j]
            if coef != 0.0:
                s = side_sum(j, i)
                t -= coef / (s @ Mc_r[:, nx + j]) * s
        return t

    total = np.zeros(nraw)
    total[[lat_row[i] for i in range(nu)]] = 1.0     # the couplings' forces cancel in the sum
    combos = []
    for i in range(nu):
        combos.append(eliminated(yaw_row[i], i))
        if i in roll_row:
            combos.append(eliminated(roll_row[i], i))
        if i == 0:
            combos.append(total)
    T = np.array(combos)
    Mc, Mu = np.zeros((nx, nx)), np.zeros((nx, nx))
    Mi = np.zeros((nx, nx))
    Sc, Su, G = np.zeros((nx, nx)), np.zeros((nx, nx)), np.zeros((nx, nf))
    ne = len(combos)
    Mc[:ne], Mu[:ne] = (T @ Mc_r)[:, :nx], (T @ Mu_r)[:, :nx]
    Sc[:ne], Su[:ne], G[:ne] = T @ Sc_r, T @ Su_r, T @ G_r
    # coupling j's velocity constraint, divided by -u (paper App. 1 row 6):
    # -(beta_a' + r_a) - x_a r_a'/u + h_a phi_a''/u + (beta_b' + r_b) + x_b r_b'/u - h_b phi_b''/u = 0
    row = ne
    for j in range(nc):
        a, b = lay.units[j], lay.units[j + 1]
        ua, ub = v.units[j], v.units[j + 1]
        Mc[row, a.beta], Mc[row, b.beta] = -1.0, 1.0
        Mi[row, a.r], Mi[row, b.r] = -ua.rear_coupling, ub.front_coupling
        if a.phi is not None:
            Mi[row, a.phi_dot] = ua.roll.roll_axis_to_rear_coupling
        if b.phi is not None:
            Mi[row, b.phi_dot] = -ub.roll.roll_axis_to_front_coupling
        Sc[row, a.r], Sc[row, b.r] = 1.0, -1.0
        row += 1
    # d/dt phi_i = phi_i_dot (M's column is the derivative of phi_i)
    for ul in lay.roll_units:
        Mc[row, ul.phi] = 1.0
        Sc[row, ul.phi_dot] = 1.0
        row += 1

    # Axle slip angles (docs/model.md): alpha_k = beta_i + x_k r_i / u - s_k delta
    Lc, Li = np.zeros((nf, nx)), np.zeros((nf, nx))
    e = np.zeros(nf)
    for k, axle in enumerate(v.axles):
        ul = lay.units[lay.axle_unit[k]]
        Lc[k, ul.beta] = 1.0
        Li[k, ul.r] = axle.x
        e[k] = axle.steer_ratio

    # Measurements (paper Eq. 3; docs/model.md "Measurement model"), sensors at each unit's CoG:
    # a_yi = u (beta_i' + r_i) - (m_is h_isr / m_i) phi_i'' + g sin(phi_i);  r_i;  phi_i'
    Vc, Vu, Wc, Wu, grav = (np.zeros((nz, nx)) for _ in range(5))
    for unit, ul in zip(v.units, lay.units):
        Vu[ul.lat_accel, ul.beta] = 1.0
        Wu[ul.lat_accel, ul.r] = 1.0
        Wc[ul.yaw_rate, ul.r] = 1.0
        if ul.phi is not None:
            Vc[ul.lat_accel, ul.phi_dot] = -unit.roll.sprung_mass * unit.roll.roll_axis_to_cog / unit.mass
            grav[ul.lat_accel, ul.phi] = g
            Wc[ul.roll_rate, ul.phi_dot] = 1.0

    return dict(Mc=Mc, Mu=Mu, Mi=Mi, Sc=Sc, Su=Su, G=G, Lc=Lc, Li=Li, e=e, Vc=Vc, Vu=Vu, Wc=Wc, Wu=Wu,
                gravity_rows=grav, nominal_stiffness=np.asarray(v.nominal_cornering_stiffness, dtype=float))


def model_arrays(vehicles: Vehicle | Sequence[Vehicle]) -> ModelArrays:
    """Stack the coefficient arrays of one or B vehicles (leading axis B)."""
    if isinstance(vehicles, Vehicle):
        vehicles = [vehicles]
    layout = vehicles[0].layout
    for v in vehicles[1:]:
        if v.layout != layout or v.layout.axle_tags != layout.axle_tags:
            from filters.errors import UsageError

            raise UsageError("vehicle variants of one batch must share one layout",
                             hint=f"found {vehicles[0].layout_name} and {v.layout_name}")
    parts = [_vehicle_arrays(v) for v in vehicles]
    stacked = {k: np.stack([p[k] for p in parts]) for k in parts[0]}
    if any(not np.array_equal(p["e"], parts[0]["e"]) for p in parts):
        from filters.errors import UsageError

        raise UsageError("vehicle variants of one batch must share their steer ratios")
    stacked["e"] = parts[0]["e"]
    return ModelArrays(layout=layout, **stacked)


@dataclass(frozen=True)
class SpeedTerms:
    """Everything of the model that depends on the forward speed u only, for one step.

    Stored transposed for row-vector states (x @ A0t): A0t = (M^-1 S0)^T (B,nx,nx) 1/s,
    BGt = (M^-1 G)^T (B,nf,nx), Lt (B,nx,nf) slip map, Vt, Wt (B,nx,nz) measurement maps (W without
    gravity), gravity_t (B,nx,nz); u (B,) m/s; e (nf,) steer column of alpha. The properties A0, BG,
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
    accelerometers: tuple = ()          # (row, beta, phi) per unit (ModelArrays.accelerometers)
    cache: dict = field(default_factory=dict, compare=False, repr=False)  # filters' per-step matrices

    def step(self, j: int) -> "SpeedTerms":
        """Step j of a block made by ``speed_terms_block`` (leading axes (B, K) -> (B,))."""
        return SpeedTerms(u=self.u[:, j], A0t=self.A0t[:, j], BGt=self.BGt[:, j], Lt=self.Lt[:, j],
                          Vt=self.Vt[:, j], Wt=self.Wt[:, j], gravity_t=self.gravity_t, e=self.e,
                          accelerometers=self.accelerometers, cache={k: v[:, j] for k, v in self.cache.items()})

    A0 = property(lambda self: self.A0t.mT)
    BG = property(lambda self: self.BGt.mT)
    L = property(lambda self: self.Lt.mT)
    V = property(lambda self: self.Vt.mT)
    W = property(lambda self: self.Wt.mT)
    gravity_rows = property(lambda self: self.gravity_t.mT)


def _speed_rate_terms(M, rhs, Wt, udot, uc, accelerometers) -> None:
    """Add the u' beta part of a_i = u beta_i' + u' beta_i + u r_i (in place).

    The paper's model has constant speed (a_i = u (beta_i' + r_i)). While braking, d(u beta)/dt
    also carries u' beta: every equation that holds a_i gains -(u'/u) M[:, beta_i] beta_i (M's
    beta_i' column is u times a_i's coefficient, also in the coupling rows divided by -u), and each
    accelerometer row gains u' beta_i.
    """
    beta = [b for _, b, _ in accelerometers]
    rhs[..., :, beta] -= (udot[..., None, None] / uc) * M[..., :, beta]
    for row, b, _ in accelerometers:
        Wt[..., b, row] += udot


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
        _speed_rate_terms(M, rhs, Wt, np.broadcast_to(np.asarray(speed_rate_m_s2, float), u.shape), uc,
                          arrays.accelerometers)
    sol = linalg.solve(M, rhs)
    solt = np.ascontiguousarray(sol.mT)   # matmul is 3x slower on transposed views
    nx = arrays.nx
    return SpeedTerms(u=u, A0t=solt[:, :nx], BGt=solt[:, nx:], Lt=tr["Lct"] + tr["Lit"] / uc,
                      Vt=tr["Vct"] + uc * tr["Vut"], Wt=Wt, gravity_t=tr["gt"], e=arrays.e,
                      accelerometers=arrays.accelerometers)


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
        _speed_rate_terms(M, rhs, Wt, np.asarray(speed_rate_m_s2, float), uc, arrays.accelerometers)
    sol = np.linalg.solve(M, rhs)
    solt = np.ascontiguousarray(sol.mT)
    nx = arrays.nx
    return SpeedTerms(u=u, A0t=solt[:, :, :nx], BGt=solt[:, :, nx:], Lt=tr["Lct"][:, None] + tr["Lit"][:, None] / uc,
                      Vt=tr["Vct"][:, None] + uc * tr["Vut"][:, None], Wt=Wt, gravity_t=tr["gt"], e=arrays.e,
                      accelerometers=arrays.accelerometers)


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
    # accelerometers: + g sin(phi_i) (sin of the roll angles of the units with roll only)
    for row, _, state in terms.accelerometers:
        if state is None:
            continue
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
