"""The model discretised for the filters: f(x, u, p, dt), h(x, u, p) and their analytic Jacobians.

The state is augmented, x = [vehicle states (nx, the vehicle's ``ModelLayout``: 8 for the paper's
tractor-semitrailer, 2 for a planar car, 12 for a B-double), extra states of the tyre law (na)]; the extra
states are random walks (d/dt = 0, their noise comes from Q). Inputs per step: road-wheel angle
delta and forward speed u (held over the step, changing every step), the axle slips lambda (FUKF).

Discretisation: classical Runge-Kutta 4 over ``substeps`` equal sub-steps of the step dt, inputs
held (zero-order hold). For the linear tyre law RK4 is exactly the 4th-order Taylor polynomial of
exp(A dt) (error (A dt)^5/120: < 1e-4 relative at 100 Hz for |A| < 80 1/s); the driver picks the
number of sub-steps from the spectral radius rho of A (nominal tyres, tabulated over the log's
speeds) so that rho m dt / substeps < 2 (RK4's stable region reaches 2.8 on both axes), m the
largest stiffness/nominal the tyre law allows (3 for the adaptive law, 1 otherwise). At 100 Hz and
above ~3 m/s that is one sub-step; the fast modes it guards are the heavily damped tyre lags of
low speed (rho ~ C/(m u)).

The EKF Jacobian is the exact derivative of this discrete map, chained through the RK4 stages from
the analytic continuous Jacobian (tyre-law partials), not a finite difference.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np

from filters.model import (ModelArrays, SpeedTerms, measurement, model_arrays, slip_angles, speed_terms,
                           speed_terms_block, vehicle_derivative)
from filters.tyres import TyreContext
from filters.vehicle import Vehicle


@dataclass(frozen=True)
class AugmentedModel:
    """One vehicle model (B variants of one layout) with one tyre law: the 'model describes' half.

    Sizes: ``nv`` vehicle states (``arrays.layout``), ``extra_names`` the law's extra states (from
    the tyre context), n = nv + na; nf axles, nz measurements."""

    arrays: ModelArrays
    tyres: TyreContext
    law: object

    @classmethod
    def build(cls, vehicles: Sequence[Vehicle], law) -> "AugmentedModel":
        return cls(model_arrays(list(vehicles)), TyreContext.from_vehicles(list(vehicles)), law)

    @property
    def layout(self):
        """The vehicles' ``filters.layout.ModelLayout``."""
        return self.arrays.layout

    @property
    def nv(self) -> int:
        """Vehicle states (the layout's nx)."""
        return self.arrays.nx

    @cached_property
    def extra_names(self) -> tuple[str, ...]:
        """Names of the tyre law's extra states (after the vehicle states)."""
        return tuple(self.law.extra_state_names(self.tyres))

    @property
    def n(self) -> int:
        return self.nv + len(self.extra_names)

    @property
    def batch(self) -> int:
        return self.arrays.batch

    def terms(self, speed_m_s: np.ndarray, speed_rate_m_s2=None) -> SpeedTerms:
        return speed_terms(self.arrays, speed_m_s, speed_rate_m_s2)

    def terms_block(self, speed_m_s: np.ndarray, speed_rate_m_s2=None) -> SpeedTerms:
        """Terms of K steps at once, speeds (B, K); ``.step(j)`` gives step j."""
        return speed_terms_block(self.arrays, speed_m_s, speed_rate_m_s2)

    # ---- continuous dynamics -------------------------------------------------------------------
    def vehicle_rates(self, terms: SpeedTerms, x: np.ndarray, delta: np.ndarray, slips: np.ndarray) -> np.ndarray:
        """d/dt of the vehicle states (B,S,nv) for augmented states x (B,S,n) (paper Eq. 2, 5, 7)."""
        nv = self.nv
        forces = self.law.bind(x[..., nv:], self.tyres, terms.u, slips)
        return self._rates(terms, x[..., :nv], forces, delta[:, None, None] * terms.e)

    @staticmethod
    def _rates(terms, xv, forces, e_delta):
        # alpha = L x - e delta (docs/model.md);  x_dot = M^-1 (S0 x + G F(alpha))  (Eq. 2)
        return xv @ terms.A0t + forces(xv @ terms.Lt - e_delta) @ terms.BGt

    def continuous_jacobian(self, terms, x, delta, slips) -> tuple[np.ndarray, np.ndarray]:
        """(x_dot_v (B,S,nv), J (B,S,nv,n)) with J = d x_dot_v / d x, analytic (LAEKF)."""
        xv, aug = x[..., :self.nv], x[..., self.nv:]
        alpha = slip_angles(terms, xv, delta)
        forces = self.law.forces(alpha, aug, self.tyres, terms.u, slips)
        dF_da, dF_daug = self.law.jacobians(alpha, aug, self.tyres, terms.u, slips)
        rates = vehicle_derivative(terms, xv, forces)
        BG = terms.BG[:, None]                                          # (B,1,nv,nf)
        # d/dxv = A0 + BG diag(dF/dalpha) L ;  d/daug = BG dF/daug
        Jv = terms.A0[:, None] + (BG * dF_da[..., None, :]) @ terms.L[:, None]
        Ja = BG @ dF_daug
        return rates, np.concatenate([Jv, Ja], axis=-1)

    # ---- discrete transition --------------------------------------------------------------------
    def f(self, terms: SpeedTerms, x: np.ndarray, delta, slips, dt: float, substeps=1) -> np.ndarray:
        """x_{k+1} = f(x_k, u_k, p, dt): RK4, inputs held. x (B,S,n) -> (B,S,n).

        ``substeps``: an int, or (B,) per variant (each variant takes its own number of equal
        sub-steps, so a batch gives each member exactly its single-run result).
        """
        n_b, n_max, h = _substep_plan(substeps, dt, self.batch)
        hb = h[:, None, None]
        xv, aug = x[..., :self.nv], x[..., self.nv:]
        forces = self.law.bind(aug, self.tyres, terms.u, slips)
        e_delta = delta[:, None, None] * terms.e
        rates = self._rates
        for j in range(n_max):
            k1 = rates(terms, xv, forces, e_delta)
            k2 = rates(terms, xv + (0.5 * hb) * k1, forces, e_delta)
            k3 = rates(terms, xv + (0.5 * hb) * k2, forces, e_delta)
            k4 = rates(terms, xv + hb * k3, forces, e_delta)
            new = xv + (hb / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            xv = new if n_b is None or (n_b > j).all() else np.where((n_b > j)[:, None, None], new, xv)
        return np.concatenate([xv, aug], axis=-1)

    def f_and_jacobian(self, terms, x: np.ndarray, delta, slips, dt: float, substeps: int = 1):
        """(f(x) (B,n), F = df/dx (B,n,n)) for x (B,n): RK4 and its exact chain-rule derivative."""
        if hasattr(self.law, "linear_stiffness"):
            return self._f_and_jacobian_linear_law(terms, x, delta, dt, substeps)
        return self._f_and_jacobian_generic(terms, x, delta, slips, dt, substeps)

    def _f_and_jacobian_linear_law(self, terms, x, delta, dt, substeps):
        """The same for laws F = -C(aug) alpha (linear, adaptive): over a step the vehicle part is
        x_v' = A_th x_v + b_th delta with A_th = A0 - BG diag(C) L, b_th = BG (C e) fixed, and
        d x_v'/d aug = -BG (dC/daug * alpha) depends on the stage's alpha only."""
        n, NV = self.n, self.nv
        n_b, n_max, h = _substep_plan(substeps, dt, self.batch)
        h = h[:, None]
        aug = x[:, NV:]
        C, dC = self.law.linear_stiffness(aug, self.tyres)                 # (B,nf), (B,nf,na)
        A_th = terms.A0 - (terms.BG * C[:, None, :]) @ terms.L            # (B,nv,nv)
        b_d = (terms.BG @ (C * terms.e)[..., None])[..., 0] * delta[:, None]   # (B,nv)
        e_d = terms.e * delta[:, None]                                      # (B,nf)
        minus_BG = -terms.BG

        def stage(v, T):
            alpha = (terms.L @ v[..., None])[..., 0] - e_d                  # (B,nf)
            k = (A_th @ v[..., None])[..., 0] + b_d
            D = A_th @ T
            D[:, :, NV:] += minus_BG @ (dC * alpha[..., None])               # (B,nv,na)
            return k, D

        xv = x[:, :NV]
        Phi = np.broadcast_to(np.eye(n), (self.batch, n, n)).copy()
        T0 = np.broadcast_to(np.eye(NV, n), (self.batch, NV, n))
        hm = h[..., None]
        for j in range(n_max):
            k1, D1 = stage(xv, T0)
            k2, D2 = stage(xv + 0.5 * h * k1, T0 + 0.5 * hm * D1)
            k3, D3 = stage(xv + 0.5 * h * k2, T0 + 0.5 * hm * D2)
            k4, D4 = stage(xv + h * k3, T0 + hm * D3)
            new = xv + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            step = np.broadcast_to(np.eye(n), (self.batch, n, n)).copy()
            step[:, :NV, :] = T0 + (hm / 6.0) * (D1 + 2.0 * (D2 + D3) + D4)
            new_Phi = step if j == 0 else step @ Phi
            if n_b is None or (n_b > j).all():
                xv, Phi = new, new_Phi
            else:
                go = n_b > j
                xv, Phi = np.where(go[:, None], new, xv), np.where(go[:, None, None], new_Phi, Phi)
        return np.concatenate([xv, aug], axis=-1), Phi

    def _f_and_jacobian_generic(self, terms, x: np.ndarray, delta, slips, dt: float, substeps: int = 1):
        """Any law with ``jacobians``: chain rule through the RK4 stages of the full dynamics."""
        n, NV = self.n, self.nv
        n_b, n_max, h = _substep_plan(substeps, dt, self.batch)
        h = h[:, None, None]
        hm = h
        x = x[:, None, :]
        aug = x[..., NV:]
        eye_v = np.eye(NV, n)                                           # d xv / d x
        aug_rows = np.broadcast_to(np.eye(n)[NV:], (self.batch, n - NV, n))
        Phi = np.broadcast_to(np.eye(n), (self.batch, n, n)).copy()
        xv = x[..., :NV]
        T0 = np.broadcast_to(eye_v, (self.batch, NV, n))

        def stage(v, T):
            rates, J = self.continuous_jacobian(terms, np.concatenate([v, aug], axis=-1), delta, slips)
            # chain rule: d rates / d x = J [d v/dx ; d aug/dx] = J [T ; 0 I]
            return rates, J[:, 0] @ np.concatenate([T, aug_rows], axis=-2)

        for j in range(n_max):
            k1, D1 = stage(xv, T0)
            k2, D2 = stage(xv + 0.5 * h * k1, T0 + 0.5 * hm * D1)
            k3, D3 = stage(xv + 0.5 * h * k2, T0 + 0.5 * hm * D2)
            k4, D4 = stage(xv + h * k3, T0 + hm * D3)
            new = xv + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            step = np.broadcast_to(np.eye(n), (self.batch, n, n)).copy()
            step[:, :NV, :] = T0 + (hm / 6.0) * (D1 + 2.0 * D2 + 2.0 * D3 + D4)
            new_Phi = step @ Phi
            go = np.ones(self.batch, bool) if n_b is None else n_b > j
            xv = np.where(go[:, None, None], new, xv)
            Phi = np.where(go[:, None, None], new_Phi, Phi)
        return np.concatenate([xv, aug], axis=-1)[:, 0], Phi

    # ---- measurement ---------------------------------------------------------------------------
    def h(self, terms: SpeedTerms, x: np.ndarray, delta, slips, *, small_angle: bool = False) -> np.ndarray:
        """z = h(x, u, p) (B,S,nz): paper Eq. 3 with x_dot from the dynamics and +g sin(phi)."""
        rates = self.vehicle_rates(terms, x, delta, slips)
        return measurement(terms, x[..., :self.nv], rates, small_angle=small_angle)

    def h_and_jacobian(self, terms, x: np.ndarray, delta, slips, *, small_angle: bool = False):
        """(h(x) (B,nz), H = dh/dx (B,nz,n)) for x (B,n)."""
        NV = self.nv
        xs = x[:, None, :]
        rates, J = self.continuous_jacobian(terms, xs, delta, slips)
        z = measurement(terms, xs[..., :NV], rates, small_angle=small_angle)[:, 0]
        n = self.n
        Wfull = np.zeros((self.batch, terms.W.shape[1], n))
        Wfull[:, :, :NV] = terms.W
        # d/dphi of g sin(phi) = g cos(phi)
        Wfull[:, :, :NV] += terms.gravity_rows if small_angle else terms.gravity_rows * np.cos(x[:, None, :NV])
        H = terms.V @ J[:, 0] + Wfull
        return z, H


def _substep_plan(substeps, dt: float, batch: int):
    """(per-variant counts (B,) or None if uniform, the largest count, sub-step lengths (B,))."""
    n = np.asarray(substeps)
    if n.ndim == 0:
        return None, int(n), np.full(batch, dt / int(n))
    n_max = int(n.max())
    return (None if (n == n_max).all() else n), n_max, dt / n


def spectral_radius_table(arrays: ModelArrays, tyres: TyreContext, speeds: np.ndarray) -> np.ndarray:
    """Largest |eigenvalue| of A(u) with nominal linear tyres, (B, len(speeds)) 1/s."""
    out = np.empty((arrays.batch, len(speeds)))
    for j, u in enumerate(speeds):
        t = speed_terms(arrays, u)
        C = tyres.nominal_stiffness
        A = t.A0 - (t.BG * C[:, None, :]) @ t.L
        out[:, j] = np.max(np.abs(np.linalg.eigvals(A)), axis=-1)
    return out

