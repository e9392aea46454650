"""numba kernels: the observers' usual step (predict + update) over a block of steps, per variant.

The numpy code of ``filters.kalman``, ``filters.discrete``, ``filters.tyres`` and
``filters.observers`` is the reference; these kernels compute the same thing in the same order
of operations where it matters, on one variant at a time, with the sigma-point axis innermost so
that the model's rates vectorise. Equality to the reference (to rounding) is tested for every
observer in ``tests/filters/test_compiled.py``.

A kernel never repairs anything: where the reference would repair a covariance (a Cholesky
factor fails) or reset a variant (non-finite state), the kernel stops that variant *before* the
step and reports the step index, and the driver runs that step with the numpy code
(``filters.compiled.engine``).

Shapes, for one variant: x (n,), P (n, n), sigma points (n, S) with S = 2n + 1; the model terms
of a step are stored transposed as in ``filters.model.SpeedTerms``: A0t (nv, nv), BGt (nf, nv),
Lt (nv, nf), Vt (nv, m), Wt (nv, m), gravity_t (nv, m), with nv vehicle states, nf axles and m
measurements of the vehicle's layout (filters.layout.ModelLayout; the paper vehicle: 8, 5, 6).
Every size is read from the arrays: one compiled kernel serves every layout (numba compiles per
array dimensionality and type, not per size). Units are those of the model (SI).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from filters.compiled.laws import adaptive_raw_stiffness, adaptive_stiffness, fancher_lateral_force, \
    fancher_slip_terms, friction_terms, linear_force
from filters.compiled.records import PostData, TyreData
from filters.tyres import CLAMP_COUNT_REL, MU0_MIN, MU_RATIO_MAX, MU_RATIO_MIN, SLIP_MAX, SLIP_MIN, VF_MIN_M_S, Friction

# the Fancher law's extra states after the nv vehicle states (filters.tyres.Friction): row nv + FR_*
FR_MU0 = int(Friction.MU0)
FR_MU_RATIO = int(Friction.MU_RATIO)
FR_VF = int(Friction.VF)
# rows of a step's bound tyre data for the Fancher law (bind_law): mu_f, mu0 - mu_f, -u / V_f
BOUND_MUF, BOUND_DMU, BOUND_RATE = 0, 1, 2
# rows the bound buffer needs at least: the linear laws use one per axle, Fancher three, so a
# vehicle with fewer than three axles (a car, a rigid truck) still needs three
N_BOUND_ROWS = 3

LAW_LINEAR = 0     # filters.tyres.LinearTyres
LAW_ADAPTIVE = 1   # filters.tyres.AdaptiveLinearTyres
LAW_FANCHER = 2    # filters.tyres.FancherTyres

KIND_KF = 0        # filters.observers.Definition.filter "kf"
KIND_EKF = 1       # "ekf"
KIND_UKF = 2       # "ukf"

# counters per variant, columns of ``counts``
COUNT_STIFFNESS = 0
COUNT_EIGEN = 1
COUNT_FRICTION = 2
COUNT_GATED = 3
N_COUNTS = 4

# LLVM may reorder sums and fuse multiply-adds (so reductions vectorise); it may *not* assume
# finite numbers: the kernels test for NaN and infinity to hand such steps back to numpy.
FAST = {"reassoc", "contract", "nsz"}
# a division by zero gives inf or NaN (which the finiteness checks hand to numpy) instead of
# raising: no test of every divisor, so loops with a division vectorise
ERRORS = "numpy"



# ---- small dense linear algebra ---------------------------------------------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def cholesky(A, L):
    """Lower factor L of A (n, n), A = L L^T (lower triangle read). False if A is not positive
    definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:       # also NaN
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def cholesky_upper(A, U):
    """Upper-triangular U with A = U U^T for A (n, n) (upper triangle read): the lower factor of A
    with the order of its rows and columns reversed (filters.kalman.sigma_factor), computed in
    place of that order (the sums run over contiguous rows). False if A is not positive definite."""
    n = A.shape[0]
    for j in range(n - 1, -1, -1):
        s = A[j, j]
        for k in range(j + 1, n):
            s -= U[j, k] * U[j, k]
        if not s > 0.0:       # also NaN
            return False
        d = math.sqrt(s)
        U[j, j] = d
        for i in range(j):
            t = A[i, j]
            for k in range(j + 1, n):
                t -= U[i, k] * U[j, k]
            U[i, j] = t / d
        for i in range(j + 1, n):
            U[i, j] = 0.0
    return True


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def forward_solve(L, Bm):
    """Bm <- L^-1 Bm in place, L (m, m) lower-triangular, Bm (m, k)."""
    m, k = Bm.shape
    for i in range(m):
        d = L[i, i]
        for j in range(i):
            c = L[i, j]
            for col in range(k):
                Bm[i, col] -= c * Bm[j, col]
        for col in range(k):
            Bm[i, col] /= d


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def cholesky_solve(L, Bm):
    """Bm <- (L L^T)^-1 Bm in place, Bm (m, k)."""
    m, k = Bm.shape
    for c in range(k):
        for i in range(m):
            t = Bm[i, c]
            for j in range(i):
                t -= L[i, j] * Bm[j, c]
            Bm[i, c] = t / L[i, i]
        for i in range(m - 1, -1, -1):
            t = Bm[i, c]
            for j in range(i + 1, m):
                t -= L[j, i] * Bm[j, c]
            Bm[i, c] = t / L[i, i]


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def symmetrise(P):
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def matmul(A, B, out):
    """out (n, k) = A (n, m) B (m, k), by loops (numba's @ compiles BLAS glue and its error
    messages' string formatting: seconds of compilation for 8 x 8 products)."""
    n, m = A.shape
    k = B.shape[1]
    for i in range(n):
        for j in range(k):
            t = 0.0
            for r in range(m):
                t += A[i, r] * B[r, j]
            out[i, j] = t


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def congruence(A, P, out, tmp):
    """out (n, n) = A P A^T for A (n, n), P (n, n); tmp (n, n) scratch (= A P afterwards)."""
    n = A.shape[0]
    matmul(A, P, tmp)
    for i in range(n):
        for j in range(n):
            t = 0.0
            for r in range(n):
                t += tmp[i, r] * A[j, r]
            out[i, j] = t


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def copy_vector(src, dst):
    """dst[:] = src by a loop (numba's slice assignment of a row view compiles its shape-mismatch
    message's string formatting: seconds of compilation)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def copy_matrix(src, dst):
    """dst[:, :] = src by loops (numba's 2-d slice assignment compiles its shape-mismatch message's
    string formatting: seconds of compilation)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def all_finite(x, P):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i]
        for j in range(P.shape[1]):
            s += P[i, j]
    return math.isfinite(s)


# ---- the speed-dependent model terms of one step ------------------------------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def speed_terms_into(md, b, u, udot, terms, M, sol):
    """The model terms of variant b at speed u m/s (filters.model.speed_terms, the same formulas):
    terms = (A0t (nv, nv), BGt (nf, nv), Lt (nv, nf), Vt (nv, m), Wt (nv, m)) written in place,
    [A0 | BG] = M(u)^-1 [S0(u) | G] by Gaussian elimination with partial pivoting (LAPACK's dgesv
    order); with md.use_rate the u' beta terms of the speed rate udot m/s^2
    (filters.model._speed_rate_terms). md: records.ModelData; M (nv, nv), sol (nv, nv + nf) scratch.
    Evaluated in the kernel, per step: numpy's batched solve of the same terms cost more than the
    UKF step itself (~11 us per step on one log)."""
    A0t, BGt, Lt, Vt, Wt = terms
    Mc, Mu, Mi, Rc, Ru = md.Mc[b], md.Mu[b], md.Mi[b], md.Rc[b], md.Ru[b]
    Lct, Lit, Vct, Vut, Wct, Wut = md.Lct[b], md.Lit[b], md.Vct[b], md.Vut[b], md.Wct[b], md.Wut[b]
    nv, nc = sol.shape
    nf = Lt.shape[1]
    m = Vt.shape[1]
    for i in range(nv):
        for j in range(nv):
            M[i, j] = Mc[i, j] + u * Mu[i, j] + Mi[i, j] / u
        for j in range(nc):
            sol[i, j] = Rc[i, j] + u * Ru[i, j]
        for r in range(m):
            Vt[i, r] = Vct[i, r] + u * Vut[i, r]
            Wt[i, r] = Wct[i, r] + u * Wut[i, r]
        for a in range(nf):
            Lt[i, a] = Lct[i, a] + Lit[i, a] / u
    if md.use_rate:
        f = udot / u
        acc = md.accelerometers
        for q in range(acc.shape[0]):
            row, beta = acc[q, 0], acc[q, 1]
            for i in range(nv):
                sol[i, beta] -= f * M[i, beta]
            Wt[beta, row] += udot
    for col in range(nv):
        p = col
        best = abs(M[col, col])
        for r in range(col + 1, nv):
            a = abs(M[r, col])
            if a > best:
                best = a
                p = r
        if p != col:
            for j in range(nv):
                M[col, j], M[p, j] = M[p, j], M[col, j]
            for j in range(nc):
                sol[col, j], sol[p, j] = sol[p, j], sol[col, j]
        piv = M[col, col]
        for r in range(col + 1, nv):
            f = M[r, col] / piv
            if f != 0.0:                 # M is sparse: most rows have nothing to eliminate
                for j in range(col + 1, nv):
                    M[r, j] -= f * M[col, j]
                for j in range(nc):
                    sol[r, j] -= f * sol[col, j]
    for r in range(nv - 1, -1, -1):
        for c in range(r + 1, nv):
            f = M[r, c]
            if f != 0.0:
                for j in range(nc):
                    sol[r, j] -= f * sol[c, j]
        d = M[r, r]
        for j in range(nc):
            sol[r, j] /= d
    for i in range(nv):
        for j in range(nv):
            A0t[j, i] = sol[i, j]
        for a in range(nf):
            BGt[a, i] = sol[i, nv + a]


def step_terms(kind, md, b, u, udot, terms, M, sol):
    """speed_terms_into for the EKF and UKF; nothing for the KF, whose Phi, Gam, C, D come in
    blocks from the numpy code (the overload below picks it at compile time from the literal)."""


@overload(step_terms, prefer_literal=True)
def _step_terms(kind, md, b, u, udot, terms, M, sol):
    if not isinstance(kind, types.IntegerLiteral):
        return None
    if kind.literal_value == KIND_KF:
        return lambda kind, md, b, u, udot, terms, M, sol: None
    return lambda kind, md, b, u, udot, terms, M, sol: speed_terms_into(md, b, u, udot, terms, M, sol)


# ---- tyre laws and the model's rates ----------------------------------------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def bind_law(law, X, u, slips, lp, bound, nv):
    """Per-step, per-point tyre data that does not depend on the slip angle (``Law.bind``).

    X (n, S) points (extra states from row nv), u m/s, slips (nf,). ``bound`` (max(nf, N_BOUND_ROWS),
    S) receives the secant stiffness (linear, adaptive: rows 0..nf-1) or, for Fancher, in rows 0-2
    mu_f, mu0 - mu_f and -u / V_f per point. lp: one variant's records.TyreData.
    """
    nf = lp.stiffness.shape[0]     # axles (bound may have more rows: N_BOUND_ROWS)
    C0, share, group, lo, hi = lp.stiffness, lp.share, lp.group, lp.min_fraction, lp.max_fraction
    S = X.shape[1]
    if law == LAW_LINEAR:
        for a in range(nf):
            for s in range(S):
                bound[a, s] = C0[a]
    elif law == LAW_ADAPTIVE:
        # Eq. 4: C_n = C0_n + w_n dC_g(n), held within [lo, hi] x C0_n
        for a in range(nf):
            row = nv + group[a]
            for s in range(S):
                bound[a, s] = adaptive_stiffness(C0[a], share[a], X[row, s], lo, hi)
    else:
        for s in range(S):
            # clamp_friction: mu0 >= 0.01, 0.2 <= mu_f/mu0 <= 1, V_f >= 0.1 m/s
            muf, dmu, rate = friction_terms(X[nv + FR_MU0, s], X[nv + FR_MU_RATIO, s], X[nv + FR_VF, s], u,
                                            MU0_MIN, MU_RATIO_MIN, MU_RATIO_MAX, VF_MIN_M_S)
            bound[BOUND_MUF, s] = muf
            bound[BOUND_DMU, s] = dmu
            bound[BOUND_RATE, s] = rate


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def axle_forces(law, alpha, bound, slips, lp, F):
    """Axle lateral forces F (nf, S) N for slip angles alpha (nf, S) rad (paper Eq. 1, 4, 6: the
    laws of filters.tyre_laws, inlined)."""
    nf = alpha.shape[0]
    S = alpha.shape[1]
    if law != LAW_FANCHER:
        for a in range(nf):
            for s in range(S):
                F[a, s] = linear_force(bound[a, s], alpha[a, s])
        return
    c1, c2, load, tyres = lp.c1, lp.c2, lp.load, lp.tyres
    for a in range(nf):
        fz = load[a]
        _, lam2, sx2, half_fz, inv_one_m = fancher_slip_terms(slips[a], c2, fz, SLIP_MIN, SLIP_MAX)
        n_tyres = tyres[a]
        for s in range(S):
            F[a, s] = n_tyres * fancher_lateral_force(alpha[a, s], lam2, sx2, c1, fz, half_fz, inv_one_m,
                                                      bound[BOUND_MUF, s], bound[BOUND_DMU, s], bound[BOUND_RATE, s])


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def rates(law, xv, A0t, BGt, Lt, e, delta, bound, slips, lp, alpha, F, out):
    """out (8, S) = d/dt of the vehicle states xv (8, S) (paper Eq. 2 with the tyre law)."""
    nv, nf = xv.shape[0], alpha.shape[0]
    S = xv.shape[1]
    # alpha = L x - e delta (docs/model.md)
    for a in range(nf):
        ed = e[a] * delta
        for s in range(S):
            alpha[a, s] = -ed
        for j in range(nv):
            c = Lt[j, a]
            if c != 0.0:
                for s in range(S):
                    alpha[a, s] += c * xv[j, s]
    axle_forces(law, alpha, bound, slips, lp, F)
    # x_dot = M^-1 (S0 x + G F) = A0 x + BG F
    for i in range(nv):
        for s in range(S):
            out[i, s] = 0.0
        for j in range(nv):
            c = A0t[j, i]
            if c != 0.0:
                for s in range(S):
                    out[i, s] += c * xv[j, s]
        for a in range(nf):
            c = BGt[a, i]
            if c != 0.0:
                for s in range(S):
                    out[i, s] += c * F[a, s]


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def measure(xv, xdot, Vt, Wt, gt, small_angle, Z):
    """Z (6, S) = V x_dot + W x + g sin(phi) (paper Eq. 3, +g: filters.model)."""
    nv = xv.shape[0]
    S = xv.shape[1]
    m = Z.shape[0]
    for r in range(m):
        for s in range(S):
            Z[r, s] = 0.0
        for j in range(nv):
            c = Vt[j, r]
            if c != 0.0:
                for s in range(S):
                    Z[r, s] += c * xdot[j, s]
            c = Wt[j, r]
            if c != 0.0:
                for s in range(S):
                    Z[r, s] += c * xv[j, s]
        for j in range(nv):
            g = gt[j, r]
            if g != 0.0:
                for s in range(S):
                    Z[r, s] += g * (xv[j, s] if small_angle else math.sin(xv[j, s]))


# ---- post-stage constraints (Observer._post) --------------------------------------------------

TOP_EIGEN_ITERATIONS = 4     # subspace iterations for the capped states' eigenpairs (top_eigenpairs)
TOP_EIGEN_RESIDUAL = 1e-13   # |P v - w v| allowed, relative to the largest eigenvalue


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def symmetric_jacobi(T, W):
    """Eigen-decompose the small symmetric T (k, k) in place by cyclic Jacobi rotations: T becomes
    diagonal (the eigenvalues), W (k, k) the eigenvectors (columns)."""
    k = T.shape[0]
    for i in range(k):
        for j in range(k):
            W[i, j] = 1.0 if i == j else 0.0
    for _ in range(60):
        off = 0.0
        diag = 0.0
        for i in range(k):
            diag += T[i, i] * T[i, i]
            for j in range(i + 1, k):
                off += T[i, j] * T[i, j]
        if off <= 1e-32 * diag:
            return
        for p in range(k):
            for q in range(p + 1, k):
                if T[p, q] == 0.0:
                    continue
                theta = (T[q, q] - T[p, p]) / (2.0 * T[p, q])
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(k):
                    a, b = T[r, p], T[r, q]
                    T[r, p] = c * a - sn * b
                    T[r, q] = sn * a + c * b
                for r in range(k):
                    a, b = T[p, r], T[q, r]
                    T[p, r] = c * a - sn * b
                    T[q, r] = sn * a + c * b
                for r in range(k):
                    a, b = W[r, p], W[r, q]
                    W[r, p] = c * a - sn * b
                    W[r, q] = sn * a + c * b


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def top_eigenpairs(P, cols, w, V):
    """The len(cols) largest eigenpairs of symmetric P (n, n): w (k,), V (n, k), by subspace
    iteration from the unit vectors of the states ``cols`` and Rayleigh-Ritz. True when they are
    accurate (every residual below TOP_EIGEN_RESIDUAL) and the other eigenvalues are at most
    ``trace(P) - sum(w)`` (P positive semi-definite); False otherwise (decompose fully then).

    The eigenvalue cap only lowers eigenvalues above a state's cap. When the capped states' variances
    dwarf the others' (N^2/rad^2 against rad^2), their eigenpairs separate from the rest by many
    orders of magnitude and a few iterations find them to rounding, at a tenth of a full LAPACK
    eigh; the caller checks with the trace bound that no other eigenvalue can reach a cap.
    """
    n, k = V.shape
    Q = np.zeros((n, k))
    Y = np.empty((n, k))
    for j in range(k):
        Q[cols[j], j] = 1.0
    for _ in range(TOP_EIGEN_ITERATIONS):
        for i in range(n):
            for j in range(k):
                t = 0.0
                for r in range(n):
                    t += P[i, r] * Q[r, j]
                Y[i, j] = t
        # modified Gram-Schmidt: Q = orthonormal basis of Y's columns
        for j in range(k):
            for q in range(j):
                d = 0.0
                for i in range(n):
                    d += Q[i, q] * Y[i, j]
                for i in range(n):
                    Y[i, j] -= d * Q[i, q]
            nrm = 0.0
            for i in range(n):
                nrm += Y[i, j] * Y[i, j]
            if not nrm > 0.0:
                return False
            nrm = 1.0 / math.sqrt(nrm)
            for i in range(n):
                Q[i, j] = Y[i, j] * nrm
    # Rayleigh-Ritz: T = Q^T P Q, T = W diag(w) W^T, V = Q W
    for i in range(n):
        for j in range(k):
            t = 0.0
            for r in range(n):
                t += P[i, r] * Q[r, j]
            Y[i, j] = t
    T = np.empty((k, k))
    W = np.empty((k, k))
    for a in range(k):
        for b in range(k):
            t = 0.0
            for i in range(n):
                t += Q[i, a] * Y[i, b]
            T[a, b] = t
    for a in range(k):
        for b in range(a + 1, k):
            T[a, b] = T[b, a] = 0.5 * (T[a, b] + T[b, a])
    symmetric_jacobi(T, W)
    top = 0.0
    total = 0.0
    for j in range(k):
        w[j] = T[j, j]
        top = max(top, abs(w[j]))
        total += w[j]
        for i in range(n):
            t = 0.0
            for a in range(k):
                t += Q[i, a] * W[a, j]
            V[i, j] = t
    # residuals |P v - w v|
    for j in range(k):
        res = 0.0
        for i in range(n):
            t = -w[j] * V[i, j]
            for a in range(k):
                t += Y[i, a] * W[a, j]          # P V = (P Q) W
            res += t * t
        if not math.sqrt(res) <= TOP_EIGEN_RESIDUAL * top:
            return False
    trace = 0.0
    for i in range(n):
        trace += P[i, i]
    rest = trace - total                            # the sum of the other eigenvalues
    for j in range(k):
        if rest >= w[j]:                           # not separated: some other could be as large
            return False
    return True


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def capped_states(cap_of_state):
    """Indices of the states with a finite cap."""
    k = 0
    for c in cap_of_state:
        if math.isfinite(c):
            k += 1
    cols = np.empty(k, dtype=np.int64)
    k = 0
    for i in range(cap_of_state.shape[0]):
        if math.isfinite(cap_of_state[i]):
            cols[k] = i
            k += 1
    return cols


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def cap_eigen(P, cap_of_state, cols, w, V):
    """The eigenvalue cap (filters.observers.cap_eigenvalues) on P (n, n) in place: an eigenvalue
    above the cap of the state its eigenvector belongs to (largest component) is lowered to it.
    Returns the number capped. The capped states' eigenpairs come from top_eigenpairs where they
    separate from the rest, else from LAPACK's eigh."""
    n = P.shape[0]
    k = cols.shape[0]
    cap_min = np.inf
    for j in range(k):
        cap_min = min(cap_min, cap_of_state[cols[j]])
    if k > 0 and top_eigenpairs(P, cols, w[:k], V[:, :k]):
        trace = 0.0
        for i in range(n):
            trace += P[i, i]
        for j in range(k):
            trace -= w[j]
        m = k if trace <= cap_min else -1          # no other eigenvalue can exceed a cap
    else:
        m = -1
    if m < 0:
        wf, Vf = np.linalg.eigh(P)
        m = n
        for j in range(n):
            w[j] = wf[j]
            for i in range(n):
                V[i, j] = Vf[i, j]
    capped = 0
    for j in range(m):
        owner = 0
        best = -1.0
        for i in range(n):
            a = abs(V[i, j])
            if a > best:
                best = a
                owner = i
        excess = w[j] - cap_of_state[owner]
        if excess > 0.0:
            capped += 1
            for i in range(n):
                vi = excess * V[i, j]
                for c in range(n):
                    P[i, c] -= vi * V[c, j]
    return capped

@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def cap_eigenvalues(P, cap_of_state):
    """cap_eigen on P (n, n) in place for the states with a finite cap; the number capped."""
    n = P.shape[0]
    return cap_eigen(P, cap_of_state, capped_states(cap_of_state), np.empty(n), np.empty((n, n)))


def eigen_cap(cap, P, cap_of_state):
    """cap_eigenvalues(P, cap_of_state) where the constant ``cap`` is True; where it is False
    nothing (0), and no eigen-decomposition is compiled (the overload below picks the code at
    compile time from the literal)."""


@overload(eigen_cap, prefer_literal=True)
def _eigen_cap(cap, P, cap_of_state):
    if not isinstance(cap, types.BooleanLiteral):
        return None
    if cap.literal_value:
        return lambda cap, P, cap_of_state: cap_eigenvalues(P, cap_of_state)
    return lambda cap, P, cap_of_state: 0


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def post(x, P, pp, counts, cap, nv):
    """dC clamp (adaptive), eigenvalue cap (laukfe), friction clamps (fukf); counts in place.
    nv: the vehicle states (the extra states follow them).
    ``cap``: the entry point's constant, whether it has the eigenvalue cap at all (eigen_cap)."""
    dc_lo, dc_hi, cap_of_state = pp.dc_lo, pp.dc_hi, pp.cap_of_state
    if pp.use_dc:
        changed = False
        for g in range(dc_lo.shape[0]):
            v = x[nv + g]
            c = min(max(v, dc_lo[g]), dc_hi[g])
            changed = changed or abs(c - v) > CLAMP_COUNT_REL * abs(c)
            x[nv + g] = c
        if changed:
            counts[COUNT_STIFFNESS] += 1
    if pp.use_cap and all_finite(x, P):      # a non-finite P is left to the reference (reset)
        capped = eigen_cap(cap, P, cap_of_state)
        if capped:
            symmetrise(P)
            counts[COUNT_EIGEN] += capped
    if pp.use_clamp:
        i0, ir = nv + FR_MU0, nv + FR_MU_RATIO
        new0 = max(x[i0], pp.mu0_min)
        newr = min(max(x[ir], pp.ratio_min), pp.ratio_max)
        if abs(new0 - x[i0]) > CLAMP_COUNT_REL * abs(new0) or abs(newr - x[ir]) > CLAMP_COUNT_REL * abs(newr):
            counts[COUNT_FRICTION] += 1
        x[i0] = new0
        x[ir] = newr


# ---- the masked measurement update (filters.kalman.masked_update) ----------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def masked_update(x, P, y, Pxz, Szz, mask, H, R, joseph, gate, counts, Sm, Ls, G, K):
    """Update x, P in place; returns (ok, nis). Pxz (n, m), Szz (m, m); H (m, n) for Joseph's form."""
    n, m = x.shape[0], y.shape[0]
    present = 0
    # D S D + (I - D); y and Pxz columns of missing rows zero
    for r in range(m):
        for c in range(m):
            Sm[r, c] = Szz[r, c] if (mask[r] and mask[c]) else (1.0 if r == c else 0.0)
    # the gate (kalman.gate_rows): a row beyond gate sigmas has its variance raised to (y / gate)^2,
    # or is dropped where that is not finite; Sm - Szz on the diagonal is the raise
    for r in range(m):
        if mask[r] and gate > 0.0 and not abs(y[r]) <= gate * math.sqrt(Szz[r, r]):
            counts[COUNT_GATED] += 1
            raised = (y[r] / gate) ** 2
            if math.isfinite(raised):
                Sm[r, r] = raised
            else:
                mask[r] = False
                for c in range(m):
                    Sm[r, c] = 1.0 if r == c else 0.0
                    Sm[c, r] = 1.0 if r == c else 0.0
        if mask[r]:
            present += 1
    if not cholesky(Sm, Ls):
        return False, np.nan
    for r in range(m):
        for i in range(n):
            G[r, i] = Pxz[i, r] if mask[r] else 0.0
        G[r, n] = y[r] if mask[r] else 0.0
    if not joseph:
        # with S = Ls Ls^T and Y = Ls^-1 [PxzD^T | y] (the rows of missing measurements zero):
        # x += PxzD S^-1 y = Y[:, :n]^T Y[:, n], P -= PxzD S^-1 PxzD^T = Y[:, :n]^T Y[:, :n],
        # NIS = y^T S^-1 y = |Y[:, n]|^2: half the solve, and P stays symmetric as it is updated
        forward_solve(Ls, G)
        nis = 0.0
        for r in range(m):
            nis += G[r, n] * G[r, n]
        for i in range(n):
            t = 0.0
            for r in range(m):
                t += G[r, i] * G[r, n]
            x[i] += t
        for i in range(n):
            for j in range(i, n):
                t = 0.0
                for r in range(m):
                    t += G[r, i] * G[r, j]
                v = P[i, j] - t
                P[i, j] = v
                P[j, i] = v
        return True, (nis if present > 0 else np.nan)
    cholesky_solve(Ls, G)                 # [S^-1 PxzD^T | S^-1 y]
    nis = 0.0
    for r in range(m):
        if mask[r]:
            nis += y[r] * G[r, n]
    for i in range(n):
        t = 0.0
        for r in range(m):
            if mask[r]:
                t += Pxz[i, r] * G[r, n]
        x[i] += t
    for i in range(n):
        for r in range(m):
            K[i, r] = G[r, i]
    # Joseph's form (the UKF's update returned above): P <- (I - K H) P (I - K H)^T + K R K^T
    IKH = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            t = 1.0 if i == j else 0.0
            for r in range(m):
                t -= K[i, r] * H[r, j]
            IKH[i, j] = t
    T = np.empty((n, n))
    matmul(IKH, P, T)
    KR = np.empty((n, m))
    matmul(K, R, KR)
    for i in range(n):
        for j in range(n):
            t = 0.0
            for k in range(n):
                t += T[i, k] * IKH[j, k]
            for r in range(m):
                t += KR[i, r] * K[j, r]
                if mask[r] and Sm[r, r] != Szz[r, r]:     # the gate's raise of R
                    t += (Sm[r, r] - Szz[r, r]) * K[i, r] * K[j, r]
            P[i, j] = t
    symmetrise(P)
    return True, (nis if present > 0 else np.nan)


# ---- UKF (laukf, laukfe, fukf) ----------------------------------------------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def sigma_points(x, L, gamma, X):
    """X (n, S): x, x + gamma L_j, x - gamma L_j (filters.sigma_points)."""
    n = x.shape[0]
    for i in range(n):
        X[i, 0] = x[i]
        for j in range(n):
            X[i, 1 + j] = x[i] + gamma * L[i, j]
            X[i, 1 + n + j] = x[i] - gamma * L[i, j]


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def ukf_predict(law, x, P, X, terms, delta, slips, h, nsub, q_d, wm, wc, gamma, lp, w):
    """Unscented time update in place (filters.kalman.ukf_predict). False if P has no factor."""
    nv = w[4].shape[0]
    A0t, BGt, Lt, u, e = terms
    L, bound, alpha, F, xv, tmp, k1, k2, k3, k4 = w
    n, S = x.shape[0], X.shape[1]
    if not cholesky_upper(P, L):       # the upper factor (filters.kalman.sigma_factor)
        return False
    sigma_points(x, L, gamma, X)
    bind_law(law, X, u, slips, lp, bound, nv)
    for i in range(nv):
        for s in range(S):
            xv[i, s] = X[i, s]
    # RK4 over nsub equal sub-steps h, inputs held (filters.discrete.AugmentedModel.f); the stages
    # in a loop, so that the inlined rates are compiled once
    ks = (k1, k2, k3, k4)
    for _ in range(nsub):
        for st in range(4):
            kst = ks[st]
            rates(law, xv if st == 0 else tmp, A0t, BGt, Lt, e, delta, bound, slips, lp, alpha, F, kst)
            if st < 3:
                c = h if st == 2 else 0.5 * h
                for i in range(nv):
                    for s in range(S):
                        tmp[i, s] = xv[i, s] + c * kst[i, s]
        for i in range(nv):
            for s in range(S):
                xv[i, s] = xv[i, s] + (h / 6.0) * (k1[i, s] + 2.0 * (k2[i, s] + k3[i, s]) + k4[i, s])
    for i in range(nv):
        for s in range(S):
            X[i, s] = xv[i, s]
    # mean, covariance + Q_d
    for i in range(n):
        t = 0.0
        for s in range(S):
            t += wm[s] * X[i, s]
        x[i] = t
    for i in range(n):
        for s in range(S):
            X[i, s] -= x[i]
    for i in range(n):
        for j in range(i, n):
            t = 0.0
            for s in range(S):
                t += wc[s] * X[i, s] * X[j, s]
            P[i, j] = t
            P[j, i] = t
        P[i, i] += q_d[i]
    return True


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def ukf_update(law, x, P, X, terms, delta, slips, z, mask, R, wm, wc, gamma, lp, small_angle, gate, counts, w, uw):
    """Unscented measurement update in place (filters.kalman.ukf_update). Returns (ok, nis)."""
    nv = w[4].shape[0]
    A0t, BGt, Lt, u, e, Vt, Wt, gt = terms
    L, bound, alpha, F, xv, tmp, k1, k2, k3, k4 = w
    Zs, zp, y, Szz, Pxz, Sm, Ls, G, K, msk = uw
    n, S = x.shape[0], X.shape[1]
    m = z.shape[0]
    if not cholesky_upper(P, L):       # the upper factor (filters.kalman.sigma_factor)
        return False, np.nan
    sigma_points(x, L, gamma, X)
    bind_law(law, X, u, slips, lp, bound, nv)
    for i in range(nv):
        for s in range(S):
            xv[i, s] = X[i, s]
    rates(law, xv, A0t, BGt, Lt, e, delta, bound, slips, lp, alpha, F, k1)
    measure(xv, k1, Vt, Wt, gt, small_angle, Zs)
    for r in range(m):
        t = 0.0
        for s in range(S):
            t += wm[s] * Zs[r, s]
        zp[r] = t
    for r in range(m):
        for s in range(S):
            Zs[r, s] -= zp[r]
    for i in range(n):
        for s in range(S):
            X[i, s] -= x[i]
    for r in range(m):
        for c in range(r, m):
            t = 0.0
            for s in range(S):
                t += wc[s] * Zs[r, s] * Zs[c, s]
            Szz[r, c] = t + R[r, c]
            Szz[c, r] = t + R[c, r]
    for i in range(n):
        for r in range(m):
            t = 0.0
            for s in range(S):
                t += wc[s] * X[i, s] * Zs[r, s]
            Pxz[i, r] = t
    for r in range(m):
        y[r] = z[r] - zp[r]
        msk[r] = mask[r]
    return masked_update(x, P, y, Pxz, Szz, msk, Szz, R, False, gate, counts, Sm, Ls, G, K)


# ---- EKF (laekf) and KF -----------------------------------------------------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def linear_law_stiffness(law, xa, lp, C, dC):
    """Secant stiffness C (5,) and dC/d(extra states) (5, na) for the linear and adaptive laws."""
    nf = C.shape[0]
    C0, share, group, lo, hi = lp.stiffness, lp.share, lp.group, lp.min_fraction, lp.max_fraction
    for a in range(nf):
        for g in range(dC.shape[1]):
            dC[a, g] = 0.0
        if law == LAW_LINEAR:
            C[a] = C0[a]
            continue
        raw = adaptive_raw_stiffness(C0[a], share[a], xa[group[a]])
        C[a] = adaptive_stiffness(C0[a], share[a], xa[group[a]], lo, hi)
        if raw >= lo * C0[a] and raw <= hi * C0[a]:
            dC[a, group[a]] = share[a]


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def ekf_predict(law, x, P, terms, delta, h, nsub, q_d, lp):
    """x <- f(x), P <- Phi P Phi^T + Q_d with Phi the exact derivative of the RK4 map
    (filters.discrete.AugmentedModel._f_and_jacobian_linear_law)."""
    A0t, BGt, Lt, u, e = terms
    nv, nf = A0t.shape[1], BGt.shape[0]
    n = x.shape[0]
    na = n - nv
    C = np.empty(nf)
    dC = np.empty((nf, na))
    linear_law_stiffness(law, x[nv:], lp, C, dC)
    # x_v' = A_th x_v + b delta, A_th = A0 - BG diag(C) L, b = BG (C e)
    A = np.empty((nv, nv))
    b = np.empty(nv)
    for i in range(nv):
        for j in range(nv):
            t = 0.0
            for a in range(nf):
                t += BGt[a, i] * C[a] * Lt[j, a]
            A[i, j] = A0t[j, i] - t
        t = 0.0
        for a in range(nf):
            t += BGt[a, i] * (C[a] * e[a])
        b[i] = t * delta
    xv = x[:nv].copy()
    Phi = np.eye(n)
    T0 = np.eye(nv, n)
    ks = np.empty((4, nv))
    Ds = np.empty((4, nv, n))
    v = np.empty(nv)
    T = np.empty((nv, n))
    alpha = np.empty(nf)
    step = np.eye(n)
    prod = np.empty((n, n))
    for j in range(nsub):
        for st in range(4):
            c = 0.0 if st == 0 else (h if st == 3 else 0.5 * h)
            for i in range(nv):
                v[i] = xv[i] if st == 0 else xv[i] + c * ks[st - 1, i]
                for col in range(n):
                    T[i, col] = T0[i, col] if st == 0 else T0[i, col] + c * Ds[st - 1, i, col]
            for a in range(nf):
                t = -e[a] * delta
                for jj in range(nv):
                    t += Lt[jj, a] * v[jj]
                alpha[a] = t
            for i in range(nv):
                t = 0.0
                for jj in range(nv):
                    t += A[i, jj] * v[jj]
                ks[st, i] = t + b[i]
                for col in range(n):
                    t = 0.0
                    for jj in range(nv):
                        t += A[i, jj] * T[jj, col]
                    Ds[st, i, col] = t
                for g in range(na):
                    t = 0.0
                    for a in range(nf):
                        t += -BGt[a, i] * (dC[a, g] * alpha[a])
                    Ds[st, i, nv + g] += t
        for i in range(nv):
            xv[i] = xv[i] + (h / 6.0) * (ks[0, i] + 2.0 * (ks[1, i] + ks[2, i]) + ks[3, i])
            for col in range(n):
                step[i, col] = T0[i, col] + (h / 6.0) * (Ds[0, i, col] + 2.0 * (Ds[1, i, col] + Ds[2, i, col]) + Ds[3, i, col])
        if j == 0:
            copy_matrix(step, Phi)
        else:
            matmul(step, Phi, prod)
            copy_matrix(prod, Phi)
    copy_vector(xv, x[:nv])
    Pn = np.empty((n, n))
    congruence(Phi, P, Pn, prod)
    for i in range(n):
        for k in range(n):
            P[i, k] = Pn[i, k]
        P[i, i] += q_d[i]
    symmetrise(P)


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def ekf_measurement(law, x, terms, delta, lp, small_angle, zp, H):
    """zp (6,) = h(x) and H (6, n) = dh/dx (filters.discrete.AugmentedModel.h_and_jacobian)."""
    A0t, BGt, Lt, u, e, Vt, Wt, gt = terms
    nv, nf = A0t.shape[1], BGt.shape[0]
    n = x.shape[0]
    na = n - nv
    m = zp.shape[0]
    C = np.empty(nf)
    dC = np.empty((nf, na))
    linear_law_stiffness(law, x[nv:], lp, C, dC)
    alpha = np.empty(nf)
    for a in range(nf):
        t = -delta * e[a]
        for j in range(nv):
            t += Lt[j, a] * x[j]
        alpha[a] = t
    # rates = A0 x + BG F, F = -C alpha; J = [A0 + BG diag(-C) L | BG dF/daug]
    xdot = np.empty(nv)
    J = np.empty((nv, n))
    for i in range(nv):
        t = 0.0
        for j in range(nv):
            t += A0t[j, i] * x[j]
        for a in range(nf):
            t += BGt[a, i] * (-C[a] * alpha[a])
        xdot[i] = t
        for j in range(nv):
            t = 0.0
            for a in range(nf):
                t += BGt[a, i] * (-C[a]) * Lt[j, a]
            J[i, j] = A0t[j, i] + t
        for g in range(na):
            t = 0.0
            for a in range(nf):
                t += BGt[a, i] * (-(dC[a, g] * alpha[a]))
            J[i, nv + g] = t
    for r in range(m):
        t = 0.0
        for j in range(nv):
            t += Vt[j, r] * xdot[j] + Wt[j, r] * x[j]
            g = gt[j, r]
            if g != 0.0:
                t += g * (x[j] if small_angle else math.sin(x[j]))
        zp[r] = t
        for c in range(n):
            t = 0.0
            for i in range(nv):
                t += Vt[i, r] * J[i, c]
            if c < nv:
                t += Wt[c, r] + (gt[c, r] if small_angle else gt[c, r] * math.cos(x[c]))
            H[r, c] = t


@njit(cache=True, fastmath=FAST, error_model=ERRORS)
def linear_update(x, P, y, H, z, mask, R, gate, counts, uw):
    """KF/EKF update with innovation y and H (6, n) (Joseph form), then the PD check."""
    Zs, zp, yy, Szz, Pxz, Sm, Ls, G, K, msk = uw
    n, m = x.shape[0], y.shape[0]
    # PHt = P H^T, S = H PHt + R
    for i in range(n):
        for r in range(m):
            t = 0.0
            for k in range(n):
                t += P[i, k] * H[r, k]
            Pxz[i, r] = t
    for r in range(m):
        for c in range(m):
            t = 0.0
            for k in range(n):
                t += H[r, k] * Pxz[k, c]
            Szz[r, c] = t + R[r, c]
        msk[r] = mask[r]
    ok, nis = masked_update(x, P, y, Pxz, Szz, msk, H, R, True, gate, counts, Sm, Ls, G, K)
    if not ok:
        return False, nis
    # check_positive_definite: a P without a Cholesky factor goes to the reference repair
    L = np.empty((n, n))
    return cholesky(P, L), nis


# ---- the runners: one block of usual steps, variant by variant --------------------------------

@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def ukf_step(cap, law, b, k, jp, jk, xb, Pb, cb, blk, data, fp, lpb, ppb, q_d, h, nsub, scratch, tp, tk):
    """The UKF's predict into step k (terms tp of k-1), post constraints, update (terms tk of k;
    each (A0t, BGt, Lt, Vt, Wt), speed_terms_into). Returns (ok, nis); not ok: the step must go to
    the reference code (variant_steps)."""
    speed, steer, slips, z, mask = data.speed, data.steer, data.slips, data.z, data.mask
    R, wm, wc, gamma, e, gt, small_angle, gate = fp.R, fp.wm, fp.wc, fp.gamma, fp.e, fp.gt, fp.small_angle, fp.gate
    X, w, uw, zp, y, H, xn, Pn, P_tmp = scratch
    ok = ukf_predict(law, xb, Pb, X, (tp[0], tp[1], tp[2], speed[b, k - 1], e), steer[b, k - 1],
                     slips[b, k - 1], h, nsub, q_d, wm, wc, gamma, lpb, w)
    if not ok:
        return False, np.nan
    post(xb, Pb, ppb, cb, cap, gt.shape[1])
    return ukf_update(law, xb, Pb, X, (tk[0], tk[1], tk[2], speed[b, k], e, tk[3], tk[4], gt[b]),
                      steer[b, k], slips[b, k], z[b, k], mask[b, k], R, wm, wc, gamma, lpb, small_angle, gate, cb, w,
                      uw)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def ekf_step(cap, law, b, k, jp, jk, xb, Pb, cb, blk, data, fp, lpb, ppb, q_d, h, nsub, scratch, tp, tk):
    """The EKF's predict, post constraints and update of step k (as ukf_step)."""
    speed, steer, slips, z, mask = data.speed, data.steer, data.slips, data.z, data.mask
    R, wm, wc, gamma, e, gt, small_angle, gate = fp.R, fp.wm, fp.wc, fp.gamma, fp.e, fp.gt, fp.small_angle, fp.gate
    X, w, uw, zp, y, H, xn, Pn, P_tmp = scratch
    ekf_predict(law, xb, Pb, (tp[0], tp[1], tp[2], speed[b, k - 1], e), steer[b, k - 1], h, nsub, q_d, lpb)
    post(xb, Pb, ppb, cb, cap, gt.shape[1])
    ekf_measurement(law, xb, (tk[0], tk[1], tk[2], speed[b, k], e, tk[3], tk[4], gt[b]),
                    steer[b, k], lpb, small_angle, zp, H)
    for r in range(zp.shape[0]):
        y[r] = z[b, k, r] - zp[r]
    return linear_update(xb, Pb, y, H, z[b, k], mask[b, k], R, gate, cb, uw)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def kf_step(cap, law, b, k, jp, jk, xb, Pb, cb, blk, data, fp, lpb, ppb, q_d, h, nsub, scratch, tp, tk):
    """The KF's predict x <- Phi x + Gam delta, P <- Phi P Phi^T + Q_d (Phi, Gam of the step
    k-1 -> k, block index jp), post constraints and update of step k (block index jk) (as ukf_step)."""
    Phi, Gam, Cm, Dm = blk.Phi, blk.Gam, blk.Cm, blk.Dm
    steer, z, mask = data.steer, data.z, data.mask
    R, gate = fp.R, fp.gate
    X, w, uw, zp, y, H, xn, Pn, P_tmp = scratch
    n, m = xb.shape[0], zp.shape[0]
    Ph = Phi[b, jp]
    for i in range(n):
        t = 0.0
        for c in range(n):
            t += Ph[i, c] * xb[c]
        xn[i] = t
    for i in range(n):
        xb[i] = xn[i] + Gam[b, jp, i] * steer[b, k - 1]
    congruence(Ph, Pb, Pn, P_tmp)
    for i in range(n):
        for c in range(n):
            Pb[i, c] = Pn[i, c]
        Pb[i, i] += q_d[i]
    symmetrise(Pb)
    post(xb, Pb, ppb, cb, cap, fp.gt.shape[1])
    Cb, Db = Cm[b, jk], Dm[b, jk]
    for r in range(m):
        t = 0.0
        for c in range(n):
            t += Cb[r, c] * xb[c]
            H[r, c] = Cb[r, c]
        zp[r] = t + Db[r] * steer[b, k]
    for r in range(m):
        y[r] = z[b, k, r] - zp[r]
    return linear_update(xb, Pb, y, H, z[b, k], mask[b, k], R, gate, cb, uw)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def variant_steps(kind, step, cap, law, k0, k1, j0, b, x, P, blk, md, data, lp, pp, fp, out):
    """Steps k0 <= k < k1 (all usual: every variant filtered at k-1 and k) of variant b.

    kind (KIND_*), step (kf_step, ekf_step or ukf_step) and cap (whether the eigenvalue cap's code
    is built at all; pp.use_cap switches it at run time) are the entry point's constants. Inlined
    into its entry point (numba IR), which calls ``step`` directly: each filter's code is then
    optimised and machine-compiled by LLVM in its entry point's library, not again in a chain of
    libraries (numba re-optimises and re-compiles every callee linked into a caller's library).
    The records (filters.compiled.records, variant axis first): blk BlockTerms over block steps
    (index k - j0; the KF's only), md ModelData (the EKF and UKF evaluate their speed terms from it,
    step_terms), data LogData over log steps, lp TyreData, pp PostData, fp FilterData, out Outputs.
    Returns the first step not done (k1 if all were done).
    """
    dt, subs = data.dt, data.subs
    q, q_per_dt, R = fp.q, fp.q_per_dt, fp.R
    states, cov, nis_out, counts = out.states, out.cov, out.nis, out.counts
    n = x.shape[1]
    m = R.shape[0]
    S = 2 * n + 1
    nv, nf = fp.gt.shape[1], lp.stiffness.shape[1]      # vehicle states, axles
    lpb = TyreData(lp.stiffness[b], lp.share[b], lp.group, lp.min_fraction, lp.max_fraction, lp.c1[b], lp.c2[b],
                   lp.load[b], lp.tyres[b])
    ppb = PostData(pp.use_dc, pp.dc_lo[b], pp.dc_hi[b], pp.use_cap, pp.cap_of_state, pp.use_clamp, pp.mu0_min,
                   pp.ratio_min, pp.ratio_max)
    xb, Pb, cb = x[b], P[b], counts[b]
    w = (np.empty((n, n)), np.empty((max(nf, N_BOUND_ROWS), S)), np.empty((nf, S)), np.empty((nf, S)), np.empty((nv, S)),
         np.empty((nv, S)), np.empty((nv, S)), np.empty((nv, S)), np.empty((nv, S)), np.empty((nv, S)))
    uw = (np.empty((m, S)), np.empty(m), np.empty(m), np.empty((m, m)), np.empty((n, m)), np.empty((m, m)),
          np.empty((m, m)), np.empty((m, n + 1)), np.empty((n, m)), np.empty(m, dtype=np.bool_))
    # X, w, uw, zp, y, H, then the KF's predict (x, P, a product)
    scratch = (np.empty((n, S)), w, uw, np.empty(m), np.empty(m), np.empty((m, n)), np.empty(n), np.empty((n, n)),
               np.empty((n, n)))
    x_save = np.empty(n)
    P_save = np.empty((n, n))
    c_save = np.empty(N_COUNTS, dtype=counts.dtype)
    q_d = np.empty(n)
    # the speed terms of k-1 (tp) and k (tk), (A0t, BGt, Lt, Vt, Wt); EKF and UKF only (step_terms)
    tp = (np.empty((nv, nv)), np.empty((nf, nv)), np.empty((nv, nf)), np.empty((nv, m)), np.empty((nv, m)))
    tk = (np.empty((nv, nv)), np.empty((nf, nv)), np.empty((nv, nf)), np.empty((nv, m)), np.empty((nv, m)))
    M_w, sol_w = np.empty((nv, nv)), np.empty((nv, md.Rc.shape[2]))
    speed, rate = data.speed, data.rate
    if k0 < k1:
        step_terms(kind, md, b, speed[b, k0 - 1], rate[b, k0 - 1], tp, M_w, sol_w)
    for k in range(k0, k1):
        jp, jk = k - 1 - j0, k - j0
        step_terms(kind, md, b, speed[b, k], rate[b, k], tk, M_w, sol_w)
        copy_vector(xb, x_save)
        copy_matrix(Pb, P_save)
        copy_vector(cb, c_save)
        d = dt[k - 1]
        for i in range(n):
            q_d[i] = q[b, i, i] * d if q_per_dt else q[b, i, i]
        nsub = subs[b, k]
        h = d / nsub
        ok, nis = step(cap, law, b, k, jp, jk, xb, Pb, cb, blk, data, fp, lpb, ppb, q_d, h, nsub, scratch, tp, tk)
        if ok:
            post(xb, Pb, ppb, cb, cap, nv)
            ok = all_finite(xb, Pb)
        if not ok:
            # leave the step to the reference code (repair or reset), as it was before the step
            copy_vector(x_save, xb)
            copy_matrix(P_save, Pb)
            copy_vector(c_save, cb)
            return k
        copy_vector(xb, states[b, k])
        for i in range(n):
            cov[b, k, i] = Pb[i, i]
        nis_out[b, k] = nis
        tp, tk = tk, tp                  # the terms of k are the predict's terms of k+1
    return k1


# ---- the entry points: one per filter kind ------------------------------------------------------
#
# Each passes its filter kind and step function to variant_steps as constants, so that an entry
# point holds the code of one filter (the KF's entry point no UKF, EKF or eigen-decomposition), and
# a run compiles, or loads from numba's cache, the entry points of its observers only. The UKF's
# holds the eigenvalue cap (laukfe), switched at run time by PostData.use_cap: one compile serves
# laukf, laukfe and fukf. The law (kernels.LAW_*) is an argument: its branches are small.
# The engine hands each thread a chunk of variants; the kernels release the GIL. Each returns
# stop (B,), the first step not done per variant.

@njit(cache=True, fastmath=FAST, error_model=ERRORS, nogil=True)
def run_kf(law, k0, k1, j0, x, P, blk, md, data, lp, pp, fp, out):
    stop = np.empty(x.shape[0], dtype=np.int64)
    for b in range(x.shape[0]):
        stop[b] = variant_steps(KIND_KF, kf_step, False, law, k0, k1, j0, b, x, P, blk, md, data, lp, pp, fp, out)
    return stop


@njit(cache=True, fastmath=FAST, error_model=ERRORS, nogil=True)
def run_ekf(law, k0, k1, j0, x, P, blk, md, data, lp, pp, fp, out):
    stop = np.empty(x.shape[0], dtype=np.int64)
    for b in range(x.shape[0]):
        stop[b] = variant_steps(KIND_EKF, ekf_step, False, law, k0, k1, j0, b, x, P, blk, md, data, lp, pp, fp, out)
    return stop


@njit(cache=True, fastmath=FAST, error_model=ERRORS, nogil=True)
def run_ukf(law, k0, k1, j0, x, P, blk, md, data, lp, pp, fp, out):
    stop = np.empty(x.shape[0], dtype=np.int64)
    for b in range(x.shape[0]):
        stop[b] = variant_steps(KIND_UKF, ukf_step, True, law, k0, k1, j0, b, x, P, blk, md, data, lp, pp, fp, out)
    return stop


# (filter kind, eigenvalue cap) -> the name of its entry point above
ENTRY_POINTS = {
    (KIND_KF, False): "run_kf",
    (KIND_EKF, False): "run_ekf",
    (KIND_UKF, False): "run_ukf",
    (KIND_UKF, True): "run_ukf",            # the cap at run time (PostData.use_cap)
}
