"""Batched small-matrix linear algebra, (B, n, n) stacks.

numpy's ``linalg`` gufuncs cost 4-15 us of overhead per call on 6x6 to 11x11 matrices, which is
most of a filter step for one log. For small batches (B <= SMALL_BATCH) these helpers call LAPACK
per matrix through scipy (about 1-3 us each); for larger batches numpy's vectorised routines win.
Results are the same to rounding (measured when written; no test compares the two paths yet).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

SMALL_BATCH = 4


class NotPositiveDefinite(Exception):
    """A matrix of the stack has no Cholesky factor; ``index`` says which (first found)."""

    def __init__(self, index: int):
        super().__init__(f"matrix {index} of the stack is not positive definite")
        self.index = index


def cholesky(P: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a stack (B, n, n); raises NotPositiveDefinite."""
    if P.shape[0] <= SMALL_BATCH:
        out = np.empty_like(P)
        for b in range(P.shape[0]):
            c, info = lapack.dpotrf(P[b], lower=1, clean=1)
            if info != 0:
                raise NotPositiveDefinite(b)
            out[b] = c
        return out
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        for b in range(P.shape[0]):
            if lapack.dpotrf(P[b], lower=1)[1] != 0:
                raise NotPositiveDefinite(b) from None
        raise NotPositiveDefinite(0) from None


def solve(A: np.ndarray, Bm: np.ndarray) -> np.ndarray:
    """A^-1 Bm for stacks A (B, n, n) (general, LU) and Bm (B, n, k)."""
    if A.shape[0] <= SMALL_BATCH:
        out = np.empty(Bm.shape, dtype=float)
        for b in range(A.shape[0]):
            _, _, x, info = lapack.dgesv(A[b], Bm[b])
            if info != 0:
                raise np.linalg.LinAlgError(f"singular matrix {b} of the stack")
            out[b] = x
        return out
    return np.linalg.solve(A, Bm)


def solve_spd(S: np.ndarray, Bm: np.ndarray) -> np.ndarray:
    """S^-1 Bm for symmetric positive definite S (B, m, m), Bm (B, m, k); LU if S is not PD."""
    if S.shape[0] <= SMALL_BATCH:
        out = np.empty(Bm.shape, dtype=float)
        for b in range(S.shape[0]):
            _, x, info = lapack.dposv(S[b], Bm[b], lower=1)
            if info != 0:
                x = np.linalg.solve(S[b], Bm[b])
            out[b] = x
        return out
    return np.linalg.solve(S, Bm)


def eigh(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (B, n) ascending and eigenvectors (B, n, n) (columns) of symmetric P (B, n, n)."""
    if P.shape[0] <= SMALL_BATCH:
        w = np.empty(P.shape[:-1])
        V = np.empty_like(P)
        for b in range(P.shape[0]):
            wb, vb, info = lapack.dsyevd(P[b], compute_v=1, lower=1)
            if info != 0:
                return np.linalg.eigh(P)
            w[b], V[b] = wb, vb
        return w, V
    return np.linalg.eigh(P)
