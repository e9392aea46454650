"""Sigma-point sets for the unscented transform (a choice, kept apart from the UKF).

The paper refers to Julier & Uhlmann (1997) [24] for the UT without giving its parameters. We use
the scaled symmetric set of Wan & van der Merwe (2000) [25]: 2n + 1 points
x, x +- sqrt(n + lambda) S_i (S a square root of P, P = S S^T: the UKF takes the upper-triangular
one, filters.kalman.sigma_factor), lambda = alpha^2 (n + kappa) - n,
weights Wm_0 = lambda/(n + lambda), Wc_0 = Wm_0 + 1 - alpha^2 + beta, Wm_i = Wc_i = 1/(2(n + lambda)).
Default alpha = 1, beta = 0, kappa = 0: lambda = 0, so no negative weights (which can break the
positive definiteness of P for n = 11) and points at +-sqrt(n) sigma; for any parameters the set
matches mean and covariance exactly, so the UKF is exact on a linear model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScaledSigmaPoints:
    alpha: float = 1.0
    beta: float = 0.0
    kappa: float = 0.0

    def weights(self, n: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(Wm (2n+1,), Wc (2n+1,), gamma = sqrt(n + lambda)) for an n-dimensional state."""
        lam = self.alpha**2 * (n + self.kappa) - n
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = wm[0] + 1.0 - self.alpha**2 + self.beta
        return wm, wc, float(np.sqrt(n + lam))

    @staticmethod
    def offsets(n: int, gamma: float) -> np.ndarray:
        """[0; gamma I; -gamma I] (2n+1, n): sigma points are x + offsets @ S^T."""
        eye = np.eye(n) * gamma
        return np.concatenate([np.zeros((1, n)), eye, -eye])

    @staticmethod
    def points(x: np.ndarray, chol: np.ndarray, gamma: float, offsets: np.ndarray | None = None) -> np.ndarray:
        """Sigma points (B, 2n+1, n) from means x (B, n) and square roots of P (B, n, n).

        Rows x, x + gamma S_i, x - gamma S_i (S_i the columns of the factor), in one matmul.
        """
        if offsets is None:
            offsets = ScaledSigmaPoints.offsets(x.shape[-1], gamma)
        return x[:, None, :] + offsets @ chol.mT
