"""The five observers of the paper: model + tyre law + filter, bound to vehicles and a tuning.

| name   | tyre law        | filter                        | extra states          | paper      |
|--------|-----------------|-------------------------------|-----------------------|------------|
| kf     | linear          | linear KF                     | -                     | Sec. 2     |
| laekf  | linear adaptive | EKF, analytic Jacobians       | dC_<group> per group  | Sec. 3.1   |
| laukf  | linear adaptive | UKF                           | dC_<group> per group  | Sec. 3.2   |
| laukfe | linear adaptive | UKF + eigenvalue cap on P     | dC_<group> per group  | Sec. 4.3   |
| fukf   | Fancher         | UKF + friction clamps         | mu0, mu_ratio, vf     | Sec. 3.3   |

Any layout: every size comes from the vehicles' model layout (nx vehicle states, nz measurements,
nf axles, G adaptive groups: dC_1f, dC_1r, dC_2 for the paper's vehicle); the state is the layout's
states then the law's extra states (``Observer.state_names``); the tuning is resolved on the layout
by kind (``filters.tuning.Tuning.resolve``). The fukf needs the vehicle's [tyre] table: without it
the observer raises :class:`filters.errors.ObserverUnavailable` (that observer only).

The KF is written on its own (state-space matrices A, B, C, D of App. 1, discretised by the
4th-order Taylor polynomial of exp(A dt), which equals RK4 on a linear system) so that the tests can
show the EKF and UKF machinery reduce to it on the linear model.

Eigenvalue cap (LAUKFe): after each predict and update P = V diag(w) V^T is decomposed; an
eigenvector "belongs" to the state of its largest |component|; eigenvalues of vectors belonging to
dC states are capped at 5e8, 1e9, 1.5e9 N^2 (paper vehicle; per group by kind on any layout). P is
recomposed as P - V diag(w - cap)+ V^T (a rank-<=G
downdate), which keeps the small vehicle-state eigenvalues exactly as they were (recomposing all of
V diag(w) V^T would lose them: |P| ~ 1e10 N^2 against ~1e-8 rad^2).

Friction clamps (FUKF, Section 4.1): after each predict and update mu0 >= 0.01 and
0.2 <= mu_f/mu0 <= 1 on the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from filters import linalg
from filters.discrete import AugmentedModel
from filters.errors import ObserverUnavailable, UsageError
from filters.kalman import check_positive_definite, gate_rows, linear_predict, masked_update, ukf_predict, ukf_update
from filters.layout import OBSERVERS
from filters.sigma_points import ScaledSigmaPoints
from filters.tuning import ResolvedTuning, Tuning
from filters.tyres import CLAMP_COUNT_REL, AdaptiveLinearTyres, FancherTyres, Friction, LinearTyres
from filters.vehicle import Vehicle


@dataclass(frozen=True)
class Definition:
    law: type
    filter: str            # "kf" | "ekf" | "ukf"
    eigen_cap: bool = False
    friction_clamp: bool = False


DEFINITIONS: dict[str, Definition] = {
    "kf": Definition(LinearTyres, "kf"),
    "laekf": Definition(AdaptiveLinearTyres, "ekf"),
    "laukf": Definition(AdaptiveLinearTyres, "ukf"),
    "laukfe": Definition(AdaptiveLinearTyres, "ukf", eigen_cap=True),
    "fukf": Definition(FancherTyres, "ukf", friction_clamp=True),
}


def cap_eigenvalues(P: np.ndarray, states: np.ndarray, caps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cap the eigenvalues of P (B,n,n) whose eigenvectors belong to ``states`` at ``caps``.

    Returns (P, capped (B,) number of eigenvalues reduced).
    """
    w, V = linalg.eigh(P)
    owner = np.argmax(np.abs(V), axis=-2)                      # (B, n): state owning eigenvector j
    cap_of_state = np.full(P.shape[-1], np.inf)
    cap_of_state[states] = caps
    excess = np.maximum(w - cap_of_state[owner], 0.0)
    if not excess.any():
        return P, np.zeros(P.shape[0], dtype=int)
    P = P - (V * excess[..., None, :]) @ V.mT
    return 0.5 * (P + P.mT), (excess > 0).sum(axis=-1)


class Observer:
    """One observer over B vehicle variants. The driver calls predict/update; this class computes."""

    def __init__(self, name: str, vehicles: Sequence[Vehicle], tuning: Tuning | ResolvedTuning, *,
                 definition: Definition | None = None):
        """``definition`` overrides the law/filter of ``name`` (tests build e.g. a UKF on the linear law
        with the kf tuning); ``name`` still chooses the tuning table. ``vehicles`` share one layout;
        ``tuning`` is resolved on it (``Tuning.resolve``; a ResolvedTuning must be this layout's)."""
        if name not in DEFINITIONS:
            raise UsageError(f"unknown observer {name!r}", hint=f"choose from {', '.join(OBSERVERS)}")
        vehicles = list(vehicles)
        self.name = name
        self.definition = d = definition if definition is not None else DEFINITIONS[name]
        if d.law is FancherTyres and any(v.tyre is None for v in vehicles):
            raise ObserverUnavailable(f"observer {name} needs the vehicle's [tyre] table (the Fancher tyre's "
                                      f"lateral_stiffness and longitudinal_stiffness), which {vehicles[0].source} "
                                      "does not have", hint="add [tyre] to the vehicle file or leave this observer out")
        self.tuning = tuning = tuning.resolve(vehicles[0])
        t = tuning.for_observer(name)
        adaptive = d.law is AdaptiveLinearTyres
        law = d.law(*t.stiffness_range) if adaptive else d.law()
        self.model = AugmentedModel.build(vehicles, law)
        self.layout = self.model.layout
        self.nv = nv = self.model.nv
        # RK4 sub-step margin: the stiffest the tyres can get relative to nominal
        self.stiffness_margin = t.stiffness_range[1] if adaptive else 1.0
        B, n = self.model.batch, self.model.n
        self.state_names = tuple(self.layout.state_names) + self.model.extra_names
        q = np.broadcast_to(np.asarray(t.q, float), (B, len(t.q))).copy()
        p0 = np.broadcast_to(np.asarray(t.p0, float), (B, len(t.p0))).copy()
        if adaptive and t.q_dC:
            c0sq = self.model.tyres.adaptive_group_stiffness() ** 2      # (B,G) N^2/rad^2 -> N^2 per unit dC
            q = np.concatenate([q, np.asarray(t.q_dC) * c0sq], axis=1)
            p0 = np.concatenate([p0, np.asarray(t.p0_dC) * c0sq], axis=1)
        if q.shape[1] != n:
            raise UsageError(f"tuning {tuning.name!r} [{name}] gives {q.shape[1]} noise entries for the "
                             f"{n} states of this {self.definition.law.__name__} set-up")
        self.q = np.einsum("bi,ij->bij", q, np.eye(n))
        self.P0 = np.einsum("bi,ij->bij", p0, np.eye(n))
        self.x0 = np.zeros((B, n))
        if t.x0_extra and n > nv:
            self.x0[:, nv:] = t.x0_extra
        self.R = np.diag(np.asarray(tuning.r, float))
        self.points = ScaledSigmaPoints(tuning.sigma_alpha, tuning.sigma_beta, tuning.sigma_kappa)
        wm, wc, gamma = self.points.weights(n)
        self.weights = (wm, wc, gamma, self.points.offsets(n, gamma))
        n_groups = self.model.tyres.n_groups
        self.cap_states = np.arange(nv, nv + n_groups) if d.eigen_cap else None
        self.caps = np.asarray(t.eigenvalue_cap, float) if d.eigen_cap else None
        self.clamp = dict(t.clamp) if d.friction_clamp else None
        if adaptive:
            c0 = self.model.tyres.adaptive_group_stiffness()
            self.dC_range = ((t.stiffness_range[0] - 1.0) * c0, (t.stiffness_range[1] - 1.0) * c0)
        else:
            self.dC_range = None
        self.small_angle = False   # g phi instead of g sin(phi) in h (the linear Eq. 3); tests use it
        # per-variant counters (B,), read by the driver's diagnostics
        self.counts = {k: np.zeros(B, dtype=int) for k in ("covariance_repairs", "eigenvalue_caps", "friction_clamps",
                                                                   "stiffness_clamps", "resets",
                                                                   "gated_measurements")}

    # ---- post-stage constraints ----------------------------------------------------------------
    def _post(self, x, P, active):
        nv = self.nv
        if self.dC_range is not None:
            lo, hi = self.dC_range
            dC = x[:, nv:nv + lo.shape[1]]
            clipped = np.minimum(np.maximum(dC, lo), hi)
            changed = (np.abs(clipped - dC) > CLAMP_COUNT_REL * np.abs(clipped)).any(axis=1)
            if (clipped != dC).any():
                self.counts["stiffness_clamps"] += changed & active
                x = x.copy()
                x[:, nv:nv + lo.shape[1]] = clipped
        if self.cap_states is not None:
            P_c, capped = cap_eigenvalues(P, self.cap_states, self.caps)
            self.counts["eigenvalue_caps"] += np.where(active, capped, 0)
            P = P_c
        if self.clamp is not None:
            c = self.clamp
            i0, ir = nv + Friction.MU0, nv + Friction.MU_RATIO
            new0 = np.maximum(x[:, i0], c["mu0_min"])
            newr = np.clip(x[:, ir], c["mu_ratio_min"], c["mu_ratio_max"])
            changed = ((np.abs(new0 - x[:, i0]) > CLAMP_COUNT_REL * np.abs(new0))
                       | (np.abs(newr - x[:, ir]) > CLAMP_COUNT_REL * np.abs(newr)))
            self.counts["friction_clamps"] += changed & active
            x = x.copy()
            x[:, i0], x[:, ir] = new0, newr
        return x, P

    # ---- linear KF (paper Sec. 2) ---------------------------------------------------------------
    def _linear_matrices(self, terms):
        """A (.., nv, nv), b (.., nv) of x' = A x + b delta, nominal tyres (works on (B,) and (B, K) terms)."""
        if "A" in terms.cache:
            return terms.cache["A"], terms.cache["b"]
        C0 = self.model.tyres.nominal_stiffness
        C0 = C0[:, None, :] if terms.u.ndim == 1 else C0[:, None, None, :]
        # Eq. 1 in Eq. 2: A = M^-1 (S0 - G C L), B = M^-1 G C e
        A = terms.A0 - (terms.BG * C0) @ terms.L
        b = (terms.BG @ (C0 * terms.e).mT)[..., 0]
        terms.cache.update(A=A, b=b)   # the update at k and the predict from k share them
        return A, b

    def _output_matrices(self, terms):
        """C, D of z = C x + D delta (App. 1: C = V A + W with +g, D = V B)."""
        if "C" not in terms.cache:
            A, b = self._linear_matrices(terms)
            grav = terms.gravity_rows if terms.u.ndim == 1 else terms.gravity_rows[:, None]
            terms.cache.update(C=terms.V @ A + terms.W + grav, D=(terms.V @ b[..., None])[..., 0])
        return terms.cache["C"], terms.cache["D"]

    @staticmethod
    def _taylor(A, b, h):
        """Phi = I + Ah + (Ah)^2/2 + (Ah)^3/6 + (Ah)^4/24, Gamma = h (I + Ah/2 + (Ah)^2/6 + (Ah)^3/24) b
        (RK4 of a linear system, exactly). h broadcasts against A's leading axes."""
        Ah = A * h[..., None, None]
        Ah2 = Ah @ Ah
        Ah3 = Ah2 @ Ah
        eye = np.eye(A.shape[-1])
        Phi = eye + Ah + Ah2 / 2 + Ah3 / 6 + Ah3 @ Ah / 24
        Gam = h[..., None] * ((eye + Ah / 2 + Ah2 / 6 + Ah3 / 24) @ b[..., None])[..., 0]
        return Phi, Gam

    @staticmethod
    def _power(Phi_h, Gam_h, substeps):
        """n equal sub-steps: Phi = Phi_h^n, Gamma = sum_j Phi_h^j Gamma_h; substeps (B,) per variant."""
        n = np.asarray(substeps)
        Phi, Gam = Phi_h, Gam_h
        for j in range(1, int(n.max())):
            go = n > j
            new_Gam = (Phi_h @ Gam[..., None])[..., 0] + Gam_h
            new_Phi = Phi_h @ Phi
            Gam = np.where(go[..., None], new_Gam, Gam)
            Phi = np.where(go[..., None, None], new_Phi, Phi)
        return Phi, Gam

    def _kf_discrete(self, terms, dt, substeps):
        """Phi, Gamma of the step of length dt in ``substeps`` (B,) equal sub-steps per variant."""
        c = terms.cache
        if "Phi" in c and c["dt"][0] == dt and np.array_equal(c["substeps"], substeps):
            return c["Phi"], c["Gam"]
        A, b = self._linear_matrices(terms)
        n = np.broadcast_to(np.asarray(substeps), (A.shape[0],))
        Phi_h, Gam_h = self._taylor(A, b, dt / n)
        return self._power(Phi_h, Gam_h, n)

    def prepare_block(self, block, dt_next: np.ndarray, substeps_next: np.ndarray) -> None:
        """Precompute what depends on the inputs only, for K steps at once (the KF's A, b, C, D and
        Phi, Gamma of the step j -> j+1 of length dt_next[j] (K,) in substeps_next[:, j] (B, K)
        sub-steps)."""
        if self.definition.filter != "kf":
            return
        A, b = self._linear_matrices(block)
        self._output_matrices(block)
        Phi, Gam = self._taylor(A, b, dt_next / substeps_next)
        for bi, j in zip(*np.nonzero(substeps_next > 1)):
            Phi[bi, j], Gam[bi, j] = self._power(Phi[bi, j], Gam[bi, j], substeps_next[bi, j])
        B, K = A.shape[:2]
        block.cache.update(Phi=Phi, Gam=Gam, dt=np.broadcast_to(dt_next, (B, K)), substeps=substeps_next)

    # ---- stages ---------------------------------------------------------------------------------
    def predict(self, x, P, terms, delta, slips, dt, substeps, active):
        Qd = self.tuning.discrete_q(self.q, dt)
        kind = self.definition.filter
        repaired = np.zeros(x.shape[0], dtype=bool)
        if kind == "kf":
            Phi, Gam = self._kf_discrete(terms, dt, substeps)
            x, P = linear_predict(x, P, Phi, Gam * delta[:, None], Qd)
        elif kind == "ekf":
            fx, Phi = self.model.f_and_jacobian(terms, x, delta, slips, dt, substeps)
            P = Phi @ P @ Phi.mT + Qd
            x, P = fx, 0.5 * (P + P.mT)
        # KF/EKF: Phi P Phi^T + Q_d with Q_d > 0 is positive definite by construction; P is checked
        # (and repaired if rounding broke it) after every update, before it is used again
        else:
            def fx(X):
                return self.model.f(terms, X, delta, slips, dt, substeps)
            x, P, repaired = ukf_predict(x, P, fx, Qd, self.points, self.weights)
        self.counts["covariance_repairs"] += repaired & active
        return self._post(x, P, active)

    def update(self, x, P, terms, delta, slips, z, mask, active):
        kind = self.definition.filter
        repaired = np.zeros(x.shape[0], dtype=bool)
        gate = self.tuning.innovation_gate
        rejected = None
        if kind in ("kf", "ekf"):
            if kind == "kf":
                C, D = self._output_matrices(terms)
                y = z - (C @ x[..., None])[..., 0] - D * delta[:, None]
                H = C
            else:
                zp, H = self.model.h_and_jacobian(terms, x, delta, slips, small_angle=self.small_angle)
                y = z - zp
            Ht = H.mT
            PHt = P @ Ht
            S = H @ PHt + self.R
            R = self.R
            if gate > 0:
                S_gated, mask, rejected = gate_rows(y, S, mask, gate)
                if S_gated is not S:
                    R, S = R + (S_gated - S), S_gated   # Joseph's form with the raised noise
            x, P, nis = masked_update(x, P, y, PHt, S, mask, H=H, R=R)
            P, repaired = check_positive_definite(P)
        else:
            def hx(X):
                return self.model.h(terms, X, delta, slips, small_angle=self.small_angle)
            x, P, nis, repaired, rejected = ukf_update(x, P, z, mask, hx, self.R, self.points, self.weights, gate)
        if rejected is not None:
            self.counts["gated_measurements"] += rejected.sum(axis=1) * active
        self.counts["covariance_repairs"] += repaired & active
        x, P = self._post(x, P, active)
        return x, P, nis
