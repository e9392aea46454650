"""Kalman filter steps over a batch: linear KF / EKF predict, UKF predict, masked measurement update.

Everything is batched over a leading axis B (vehicle variants or logs): x (B, n), P (B, n, n).
A measurement row that is missing (mask False, e.g. NaN after alignment: docs/model.md, trap 5) is left
out of the update exactly: with D = diag(mask), the innovation covariance used is
D S D + (I - D), whose inverse is block-diagonal, so the gain columns of missing rows are zero and
the present rows are updated as if the missing ones did not exist.

Positive definiteness (docs/model.md, trap 4): P is symmetrised after every stage, and factored by
Cholesky where a factor is needed (UKF sigma points) or checked (KF/EKF after each stage). If the
factorisation fails, the defined fallback is an eigenvalue floor applied to the *correlation*
matrix D^-1 P D^-1 (D = sqrt(diag P)), which is scale-invariant: P mixes rad^2 ~1e-8 with N^2 ~1e10
and an unscaled floor would wipe the vehicle states' covariance. Each repair is counted.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from filters import linalg
from filters.sigma_points import ScaledSigmaPoints

EIGEN_FLOOR_REL = 1e-10  # smallest eigenvalue of the repaired correlation matrix, relative to its largest


def symmetrise(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.mT)


def _floor_repair(P: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.maximum(np.diagonal(P, axis1=-2, axis2=-1), 1e-300))
    corr = P / (d[..., :, None] * d[..., None, :])
    w, V = np.linalg.eigh(symmetrise(corr))
    w = np.maximum(w, EIGEN_FLOOR_REL * np.max(w, axis=-1, keepdims=True))
    corr = (V * w[..., None, :]) @ V.mT
    return symmetrise(corr * (d[..., :, None] * d[..., None, :]))


def robust_cholesky(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower Cholesky factors of P (B, n, n), repairing the members that are not positive definite.

    Returns (L, P, repaired (B,) bool); P is returned repaired where it had to be.
    """
    try:
        return linalg.cholesky(P), P, np.zeros(P.shape[0], dtype=bool)
    except linalg.NotPositiveDefinite:
        pass
    L = np.empty_like(P)
    P = P.copy()
    repaired = np.zeros(P.shape[0], dtype=bool)
    for b in range(P.shape[0]):
        try:
            L[b] = np.linalg.cholesky(P[b])
        except np.linalg.LinAlgError:
            repaired[b] = True
            try:
                P[b] = _floor_repair(P[b][None])[0]
                L[b] = np.linalg.cholesky(P[b])
                continue
            except np.linalg.LinAlgError:
                pass
            # last resort (non-finite or hopeless P): its diagonal, floored; the driver resets a
            # variant whose P is not finite after the stage
            diag = np.diag(P[b]).copy()
            diag = np.where(np.isfinite(diag) & (diag > 0), diag, 1.0)
            P[b] = np.diag(diag)
            L[b] = np.diag(np.sqrt(diag))
    return L, P, repaired


def sigma_factor(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upper-triangular square roots U of P (B, n, n), P = U U^T, for the sigma points; repaired
    as robust_cholesky does. Returns (U, repaired (B,)).

    U is the lower Cholesky factor of P with the state order reversed, read back in the state's
    order. Any square root gives the same unscented transform to second order; this one keeps
    column j in states 0..j, so the points along the vehicle states (which come first) carry the
    tyre law's extra states at their mean: for the linear tyre laws the compiled kernels then
    propagate those points as one linear map (filters.compiled.lanes).
    """
    L, _, repaired = robust_cholesky(np.ascontiguousarray(P[:, ::-1, ::-1]))
    return np.ascontiguousarray(L[:, ::-1, ::-1]), repaired


def linear_predict(x, P, Phi, w, Qd):
    """x <- Phi x + w, P <- Phi P Phi^T + Qd (KF and EKF time update)."""
    x = (Phi @ x[..., None])[..., 0] + w
    P = symmetrise(Phi @ P @ Phi.mT + Qd)
    return x, P


def ukf_predict(x, P, fx: Callable[[np.ndarray], np.ndarray], Qd, points: ScaledSigmaPoints, weights=None):
    """Unscented time update. fx maps sigma points (B, 2n+1, n) to (B, 2n+1, n).

    ``weights`` = (*points.weights(n), points.offsets(n, gamma)), precomputed once per run.
    Returns (x, P, repaired (B,)): ``repaired`` flags a P that had to be repaired before sampling.
    """
    wm, wc, gamma, *rest = weights if weights is not None else points.weights(x.shape[-1])
    U, repaired = sigma_factor(P)
    Y = fx(points.points(x, U, gamma, *rest))
    x_new = (wm @ Y)                                             # (B, n)
    dY = Y - x_new[:, None, :]
    P_new = symmetrise((dY * wc[:, None]).mT @ dY + Qd)
    return x_new, P_new, repaired


def masked_update(x, P, y, Pxz, Szz, mask, *, H=None, R=None):
    """Update with innovation y (B, m), cross covariance Pxz (B, n, m), innovation covariance Szz (B, m, m).

    mask (B, m) True where the row is present. With H and R given the covariance update is Joseph's
    form (KF/EKF); otherwise P - K S K^T (UKF). Returns (x, P, nis (B,), NaN where nothing present).
    """
    m, n = y.shape[-1], x.shape[-1]
    if mask.all():
        S, PxzD, present = Szz, Pxz, np.full(y.shape[0], m)
    else:
        d = mask.astype(float)
        y = np.where(mask, y, 0.0)
        # D S D + (I - D): block-diagonal, exact for the present rows
        S = Szz * (d[:, :, None] * d[:, None, :]) + np.eye(m) * (1.0 - d)[:, None, :]
        PxzD = Pxz * d[:, None, :]
        present = d.sum(axis=1)
    # one solve for the gain and the NIS: S^-1 [PxzD^T | y]
    sol = linalg.solve_spd(S, np.concatenate([PxzD.mT, y[..., None]], axis=-1))
    K = sol[..., :n].mT                       # (B, n, m) = PxzD S^-1
    Siy = sol[..., n]
    x = x + (PxzD @ Siy[..., None])[..., 0]
    if H is not None:
        IKH = np.eye(n) - K @ H
        P = IKH @ P @ IKH.mT + K @ R @ K.mT
    else:
        P = P - K @ PxzD.mT                   # K S K^T = PxzD S^-1 PxzD^T
    nis = np.where(present > 0, np.einsum("bm,bm->b", y, Siy), np.nan)
    return x, symmetrise(P), nis


def gate_rows(y, S, mask, sigmas: float):
    """The innovation gate, a covariance-inflating (robust) update of each measurement row.

    A present row whose innovation lies beyond ``sigmas`` predicted standard deviations,
    |y_i| > sigmas sqrt(S_ii), is kept with its variance raised to S_ii' = (y_i / sigmas)^2, so that
    its normalised innovation is exactly ``sigmas``: the row still pulls the state, by less the
    larger the outlier (its correction falls as 1 / |y_i|: a 3 rad/s yaw-rate glitch, some 600
    standard deviations, moves the state ~1/100 as far as a 5-sigma innovation), and P shrinks by
    less, so a real change whose innovations stay large is never locked out: P grows and the rows
    come back inside the gate. A row whose inflated variance would not be finite (|y_i| ~ 1e154 and
    beyond, or a non-finite prediction) is dropped.

    y (B, m), S (B, m, m), mask (B, m) present rows. Returns (S', mask', gated (B, m) bool: rows
    inflated or dropped); S' is S itself when no row was inflated. For a Joseph-form update the
    measurement noise is R + (S' - S) (the raise is on the diagonal only).
    """
    with np.errstate(invalid="ignore", over="ignore"):
        a = np.abs(y)
        gated = mask & ~(a <= sigmas * np.sqrt(np.diagonal(S, axis1=-2, axis2=-1)))
        if not gated.any():
            return S, mask, gated
        raised = (a / sigmas) ** 2
    drop = gated & ~np.isfinite(raised)
    b, r = np.nonzero(gated & ~drop)
    if b.size:
        S = S.copy()
        S[b, r, r] = raised[b, r]
    return S, mask & ~drop, gated


def ukf_update(x, P, z, mask, hx: Callable[[np.ndarray], np.ndarray], R, points: ScaledSigmaPoints, weights=None,
               gate: float = 0.0):
    """Unscented measurement update; sigma points redrawn from the predicted (x, P).

    z (B, m) with NaN where missing, mask (B, m), hx maps (B, 2n+1, n) -> (B, 2n+1, m), R (m, m) or
    (B, m, m); ``gate`` > 0: rows beyond that many innovation standard deviations are inflated
    (:func:`gate_rows`). Returns (x, P, nis, repaired, gated (B, m) or None).
    """
    wm, wc, gamma, *rest = weights if weights is not None else points.weights(x.shape[-1])
    U, repaired = sigma_factor(P)
    X = points.points(x, U, gamma, *rest)
    Zs = hx(X)
    z_pred = wm @ Zs                                             # (B, m)
    dZ = Zs - z_pred[:, None, :]
    dXw = ((X - x[:, None, :]) * wc[:, None]).mT  # (B, n, S)
    Szz = (dZ * wc[:, None]).mT @ dZ + R
    Pxz = dXw @ dZ
    y = z - z_pred
    rejected = None
    if gate > 0:
        Szz, mask, rejected = gate_rows(y, Szz, mask, gate)
    x, P, nis = masked_update(x, P, y, Pxz, Szz, mask)
    return x, P, nis, repaired, rejected


def check_positive_definite(P):
    """Cholesky check after a KF/EKF stage; returns (P, repaired (B,))."""
    _, P, repaired = robust_cholesky(P)
    return P, repaired
