"""numba UKF kernel for many variants at once: one SIMD lane per variant.

``kernels`` runs one variant at a time (the sigma points vectorise); for a batch of B variants
(a sensitivity sweep) this kernel keeps the variant axis innermost in every array, so each
arithmetic line below runs over B contiguous numbers and the compiler vectorises across variants.
It also evaluates the speed-dependent model terms itself, per step (``filters.model.speed_terms``:
one LU solve with partial pivoting of M(u) [S0(u) | G] per variant), which for large batches cost
more in numpy than the filter.

Same filter as ``filters.kalman.ukf_predict`` / ``ukf_update`` and ``filters.observers`` (post
constraints), same results to rounding (``tests/filters/test_compiled.py``). Layouts, B last:
x (n, B), P (n, n, B), sigma points (n, S, B), model arrays (rows, cols, B). A step in which any
variant would need the reference code (no Cholesky factor, non-finite state) is undone for all
variants and reported; the driver runs it in numpy. The kernel releases the GIL, so chunks of
lanes run in parallel threads (``filters.compiled.engine``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.core.compiler import Compiler

from filters.compiled.kernels import cap_eigen, capped_states, copy_matrix, COUNT_EIGEN, COUNT_FRICTION, COUNT_GATED, COUNT_STIFFNESS, ERRORS, FAST, LAW_ADAPTIVE, \
    LAW_FANCHER, LAW_LINEAR, FR_MU0, FR_MU_RATIO, FR_VF, BOUND_DMU, BOUND_MUF, BOUND_RATE
from filters.compiled.laws import adaptive_stiffness, fancher_lateral_force, fancher_slip_terms, friction_terms, \
    linear_force
from filters.tyres import CLAMP_COUNT_REL, MU0_MIN, MU_RATIO_MAX, MU_RATIO_MIN, SLIP_MAX, SLIP_MIN, VF_MIN_M_S
from filters.layout import N_AXLES, N_MEASUREMENTS, N_VEHICLE_STATES

# The sizes are module constants: the sums below (over states, axles, sigma points, measurements)
# run inside the loop over the lanes with a trip count fixed at compile time, so the compiler
# unrolls them and vectorises the lane loop around them. A sum over a runtime count inside the lane
# loop does not vectorise, and the same sum written as one lane loop per term pays the loop's
# set-up and an accumulator in memory once per term (measured: an 8 x 8 product per lane 61 against
# 98 ns at 32 lanes). filters.compiled.engine uses this kernel only for observers of these sizes.
# The sizes are those of the paper's tractor-semitrailer (and of any layout with its counts: a
# 2-unit vehicle with roll, 5 axles, 3 adaptive groups): filters.compiled.engine.fits_lanes. Every
# other layout runs its batches in filters.compiled.kernels, one variant at a time (sizes from the
# arrays there).
NV = N_VEHICLE_STATES        # vehicle states
N_EXTRA = 3                  # the tyre law's extra states (dC groups; the friction states)
NX = NV + N_EXTRA            # states
NS = 2 * NX + 1              # sigma points
NF = 1 + 2 * N_EXTRA         # points the linear laws integrate in full (mean, +- the extra columns)
NM = N_MEASUREMENTS


class UnaliasedArrays(Compiler):
    """numba's compiler with the array arguments of a function marked as not aliasing each other
    (LLVM's noalias, C's restrict; numba sets it for its own parallel loops only). Without it every
    loop over the lanes checks at run time whether its stores overlap its loads, and below 32
    lanes skips its vector code. So no function here may write through one argument memory that it
    reaches through another: the call sites pass distinct arrays (an array passed twice is only
    read)."""

    def define_pipelines(self):
        self.state.flags.noalias = True
        return super().define_pipelines()
# A row of a model matrix with at most two nonzero columns (a slip angle, a kinematic rate, most
# measurements) is summed over those two only: ``sparse`` (filters.compiled.engine.sparse_rows)
# holds, per matrix, the row's two columns, or -1 for a row summed in full.
DENSE = -1


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def dot_nv(A, i, X, s, b):
    """sum_j A[i, j, b] X[j, s, b] over the vehicle states j < NV (a scalar of lane b)."""
    acc = 0.0
    for j in range(NV):
        acc += A[i, j, b] * X[j, s, b]
    return acc


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def dot_two(A, i, j0, j1, X, s, b):
    """A[i, j0, b] X[j0, s, b] + A[i, j1, b] X[j1, s, b]: a row with nonzeros in columns j0, j1 only."""
    return A[i, j0, b] * X[j0, s, b] + A[i, j1, b] * X[j1, s, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def dot_axles(A, i, j0, X, s, b):
    """sum_a A[i, j0 + a, b] X[a, s, b] over the axles a < N_AXLES (a scalar of lane b)."""
    acc = 0.0
    for a in range(N_AXLES):
        acc += A[i, j0 + a, b] * X[a, s, b]
    return acc


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def dot_full_points(D, i, k, b):
    """sum_s D[i, s, b] D[k, s, b] over the fully integrated points after the mean, 1 <= s < NF."""
    acc = 0.0
    for s in range(1, NF):
        acc += D[i, s, b] * D[k, s, b]
    return acc


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def dot_columns_nv(E, i, k, b):
    """sum_j E[i, j, b] E[k, j, b] over the columns j < NV."""
    acc = 0.0
    for j in range(NV):
        acc += E[i, j, b] * E[k, j, b]
    return acc


@njit(cache=True, fastmath=FAST, error_model=ERRORS, inline="always")
def dot_measurements(G, i, j, b):
    """sum_r G[r, i, b] G[r, j, b] over the measurements r < NM."""
    acc = 0.0
    for r in range(NM):
        acc += G[r, i, b] * G[r, j, b]
    return acc


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_cholesky(A, L, ok, reverse):
    """Lower factors L (n, n, B) of A (n, n, B), A = L L^T; with ``reverse`` the upper factors,
    A = L L^T with L upper-triangular: the lower factor of A with the order of its rows and columns
    reversed (kernels.cholesky). ok (B,) is cleared where A is not PD."""
    n, B = A.shape[0], A.shape[2]
    d = np.empty(B)
    for jj in range(n):                      # positions in the factorisation order
        j = n - 1 - jj if reverse else jj
        for b in range(B):
            d[b] = A[j, j, b]
        for kk in range(jj):
            k = n - 1 - kk if reverse else kk
            for b in range(B):
                d[b] -= L[j, k, b] * L[j, k, b]
        for b in range(B):
            good = d[b] > 0.0
            ok[b] = ok[b] and good
            d[b] = math.sqrt(d[b]) if good else 1.0
            L[j, j, b] = d[b]
            d[b] = 1.0 / d[b]
        for ii in range(jj + 1, n):
            i = n - 1 - ii if reverse else ii
            for b in range(B):
                L[i, j, b] = A[i, j, b]
            for kk in range(jj):
                k = n - 1 - kk if reverse else kk
                for b in range(B):
                    L[i, j, b] -= L[i, k, b] * L[j, k, b]
            for b in range(B):
                L[i, j, b] *= d[b]
        for ii in range(jj):
            i = n - 1 - ii if reverse else ii
            for b in range(B):
                L[i, j, b] = 0.0


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_forward_solve(L, G, r):
    """G <- L^-1 G in place, L (m, m, B) lower-triangular, G (m, k, B); r (B,) scratch."""
    m, k, B = G.shape
    for i in range(m):
        for b in range(B):
            r[b] = 1.0 / L[i, i, b]
        for c in range(k):
            for j in range(i):
                for b in range(B):
                    G[i, c, b] -= L[i, j, b] * G[j, c, b]
            for b in range(B):
                G[i, c, b] *= r[b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_any_nonzero(A, i, j):
    """Whether any lane of A[i, j] (A (r, c, B)) is nonzero (indexed, not a view: a view of an
    array the kernel allocated costs a reference count)."""
    for b in range(A.shape[2]):
        if A[i, j, b] != 0.0:
            return True
    return False


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_affine(out, const, coef, scale, pattern):
    """out (r, c, B) = const + scale (B,) * coef (r, c, B), coef read only where pattern (r, c) is
    set (const elsewhere). One loop over the lanes per entry: numba's slice copy (out[:] = const)
    runs element by element, several times slower."""
    r, c, B = coef.shape
    for i in range(r):
        for j in range(c):
            if pattern[i, j]:
                for b in range(B):
                    out[i, j, b] = const[i, j, b] + scale[b] * coef[i, j, b]
            else:
                for b in range(B):
                    out[i, j, b] = const[i, j, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_speed_terms(model, mpat, u, work, sol, Lm, Vm, Wm):
    """Model terms at speeds u (B,) (filters.model.speed_terms, column-vector forms):
    sol (8, 13, B) = M(u)^-1 [S0(u) | G] = [A0 | BG], Lm (5, 8, B), Vm, Wm (6, 8, B).
    mpat = nonzero patterns of (Mu, Mi, Ru, Li, Vu, Wu): the speed terms are sparse; work =
    scratch (M (8, 8, B), then four (B,) arrays, the last int64)."""
    Mc, Mu, Mi, Rc, Ru, Lc, Li, Vc, Vu, Wc, Wu, _ = model
    pMu, pMi, pRu, pLi, pVu, pWu = mpat
    nv, nc, B = Rc.shape
    M, inv_u, f, inv_p, best, piv = work
    for b in range(B):
        inv_u[b] = 1.0 / u[b]
    # M(u) = Mc + u Mu + Mi / u ; rhs = [Sc + u Su | G]
    lane_affine(M, Mc, Mu, u, pMu)
    for i in range(nv):
        for j in range(nv):
            if pMi[i, j]:
                for b in range(B):
                    M[i, j, b] += inv_u[b] * Mi[i, j, b]
    lane_affine(sol, Rc, Ru, u, pRu)
    # Gaussian elimination with partial pivoting, each variant its own pivots (as LAPACK's dgesv;
    # the variants of a batch usually agree, then the rows swap for all lanes at once)
    for col in range(nv):
        for b in range(B):
            best[b] = abs(M[col, col, b])
            piv[b] = col
        for r in range(col + 1, nv):
            for b in range(B):
                a = abs(M[r, col, b])
                if a > best[b]:
                    best[b] = a
                    piv[b] = r
        same = True
        for b in range(B):
            same = same and piv[b] == piv[0]
        if same:
            p = piv[0]
            if p != col:
                for j in range(nv):
                    for b in range(B):
                        M[col, j, b], M[p, j, b] = M[p, j, b], M[col, j, b]
                for j in range(nc):
                    for b in range(B):
                        sol[col, j, b], sol[p, j, b] = sol[p, j, b], sol[col, j, b]
        else:
            for b in range(B):
                p = piv[b]
                if p != col:
                    for j in range(nv):
                        M[col, j, b], M[p, j, b] = M[p, j, b], M[col, j, b]
                    for j in range(nc):
                        sol[col, j, b], sol[p, j, b] = sol[p, j, b], sol[col, j, b]
        for b in range(B):
            inv_p[b] = 1.0 / M[col, col, b]
        for r in range(col + 1, nv):
            if not lane_any_nonzero(M, r, col):
                continue                 # M is sparse: most rows have nothing to eliminate
            for b in range(B):
                f[b] = M[r, col, b] * inv_p[b]
            for j in range(col + 1, nv):
                for b in range(B):
                    M[r, j, b] -= f[b] * M[col, j, b]
            for j in range(nc):
                for b in range(B):
                    sol[r, j, b] -= f[b] * sol[col, j, b]
    for r in range(nv - 1, -1, -1):
        for c in range(r + 1, nv):
            if lane_any_nonzero(M, r, c):
                for j in range(nc):
                    for b in range(B):
                        sol[r, j, b] -= M[r, c, b] * sol[c, j, b]
        for b in range(B):
            f[b] = 1.0 / M[r, r, b]
        for j in range(nc):
            for b in range(B):
                sol[r, j, b] *= f[b]
    # L(u) = Lc + Li / u ; V(u) = Vc + u Vu ; W(u) = Wc + u Wu
    lane_affine(Lm, Lc, Li, inv_u, pLi)
    lane_affine(Vm, Vc, Vu, u, pVu)
    lane_affine(Wm, Wc, Wu, u, pWu)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_bind(law, X, u, lp, bound):
    """Tyre data per point that does not depend on alpha (kernels.bind_law), bound (5, S, B)."""
    C0, share, group, lo, hi = lp.stiffness, lp.share, lp.group, lp.min_fraction, lp.max_fraction
    nf, S, B = bound.shape
    if law == LAW_LINEAR:
        for a in range(nf):
            for s in range(S):
                for b in range(B):
                    bound[a, s, b] = C0[a, b]
    elif law == LAW_ADAPTIVE:
        for a in range(nf):
            row = NV + group[a]
            for s in range(S):
                for b in range(B):
                    bound[a, s, b] = adaptive_stiffness(C0[a, b], share[a, b], X[row, s, b], lo, hi)
    else:
        for s in range(S):
            for b in range(B):
                muf, dmu, rate = friction_terms(X[NV + FR_MU0, s, b], X[NV + FR_MU_RATIO, s, b], X[NV + FR_VF, s, b],
                                                u[b], MU0_MIN, MU_RATIO_MIN, MU_RATIO_MAX, VF_MIN_M_S)
                bound[BOUND_MUF, s, b] = muf
                bound[BOUND_DMU, s, b] = dmu
                bound[BOUND_RATE, s, b] = rate


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_rates(law, xv, sol, Lm, e, delta, bound, slips, lp, rows, sparse, alpha, F, out):
    """out (8, S, B) = A0 xv + BG F(L xv - e delta) (paper Eq. 2) in the rows where rows (8,) is
    set (the others are left as they were); sparse = the two-column rows (lane_ukf_block)."""
    nv, S, B = xv.shape
    nf = alpha.shape[0]
    sL, sA = sparse[0], sparse[1]
    for a in range(nf):
        j0, j1 = sL[a, 0], sL[a, 1]
        if j0 == DENSE:
            for s in range(S):
                for b in range(B):
                    alpha[a, s, b] = dot_nv(Lm, a, xv, s, b) - e[a] * delta[b]
        else:
            for s in range(S):
                for b in range(B):
                    alpha[a, s, b] = dot_two(Lm, a, j0, j1, xv, s, b) - e[a] * delta[b]
    if law != LAW_FANCHER:
        for a in range(nf):
            for s in range(S):
                for b in range(B):
                    F[a, s, b] = linear_force(bound[a, s, b], alpha[a, s, b])
    else:
        c1, c2, load, tyres = lp.c1, lp.c2, lp.load, lp.tyres
        for a in range(nf):
            for s in range(S):
                for b in range(B):
                    fz = load[a, b]
                    _, lam2, sx2, half_fz, inv_one_m = fancher_slip_terms(slips[a, b], c2[b], fz, SLIP_MIN, SLIP_MAX)
                    F[a, s, b] = tyres[a, b] * fancher_lateral_force(
                        alpha[a, s, b], lam2, sx2, c1[b], fz, half_fz, inv_one_m, bound[BOUND_MUF, s, b],
                        bound[BOUND_DMU, s, b], bound[BOUND_RATE, s, b])
    for i in range(nv):
        if not rows[i]:
            continue
        j0, j1 = sA[i, 0], sA[i, 1]
        if j0 == DENSE and S == NF:
            # the points inside the lane loop at a compile-time count: row i of sol is loaded once
            # per lane for all of them (this vectorises only with UnaliasedArrays)
            for b in range(B):
                for s in range(NF):
                    out[i, s, b] = dot_nv(sol, i, xv, s, b) + dot_axles(sol, i, NV, F, s, b)
        elif j0 == DENSE:
            for s in range(S):
                for b in range(B):
                    out[i, s, b] = dot_nv(sol, i, xv, s, b) + dot_axles(sol, i, NV, F, s, b)
        else:                        # no tyre force in this row (a kinematic rate)
            for s in range(S):
                for b in range(B):
                    out[i, s, b] = dot_two(sol, i, j0, j1, xv, s, b)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_rk4(law, xv, sol, Lm, e, delta, bound, slips, lp, rows, sparse, h, subs_k, nmax, alpha, F, tmp, k1r, k2r, k3r,
             k4r):
    """xv (nv, S, B) <- RK4 over subs_k[b] sub-steps h[b] of lane_rates, inputs held
    (filters.discrete.AugmentedModel.f); the scratch arrays have xv's point count S."""
    nv, S, B = xv.shape
    for j in range(nmax):
        lane_rates(law, xv, sol, Lm, e, delta, bound, slips, lp, rows, sparse, alpha, F, k1r)
        for i in range(nv):
            for s in range(S):
                for b in range(B):
                    tmp[i, s, b] = xv[i, s, b] + (0.5 * h[b]) * k1r[i, s, b]
        lane_rates(law, tmp, sol, Lm, e, delta, bound, slips, lp, rows, sparse, alpha, F, k2r)
        for i in range(nv):
            for s in range(S):
                for b in range(B):
                    tmp[i, s, b] = xv[i, s, b] + (0.5 * h[b]) * k2r[i, s, b]
        lane_rates(law, tmp, sol, Lm, e, delta, bound, slips, lp, rows, sparse, alpha, F, k3r)
        for i in range(nv):
            for s in range(S):
                for b in range(B):
                    tmp[i, s, b] = xv[i, s, b] + h[b] * k3r[i, s, b]
        lane_rates(law, tmp, sol, Lm, e, delta, bound, slips, lp, rows, sparse, alpha, F, k4r)
        for i in range(nv):
            for s in range(S):
                for b in range(B):
                    if j < subs_k[b]:
                        xv[i, s, b] = xv[i, s, b] + (h[b] / 6.0) * (
                            k1r[i, s, b] + 2.0 * (k2r[i, s, b] + k3r[i, s, b]) + k4r[i, s, b])


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_predict_points(law, X, U, gamma, sol, Lm, e, delta, bound, slips, lp, rows, sparse, h, subs_k, nmax, pA, pB,
                        pL, Ac, Xf, bound_f, Xd, alpha, F, tmp, k1r, k2r, k3r, k4r, alpha_f, F_f, tmp_f, k1f, k2f,
                        k3f, k4f, tmp_d, k1d):
    """RK4 of the vehicle rows of every sigma point X: the Fancher law in full; the linear laws
    with the points along the vehicle columns as the mean's +- T4(h Ac) d (see lane_ukf_block)."""
    if law == LAW_FANCHER:
        lane_rk4(law, X[:NV], sol, Lm, e, delta, bound, slips, lp, rows, sparse, h, subs_k, nmax, alpha, F, tmp,
                 k1r, k2r, k3r, k4r)
    else:
        lane_split_points(X, bound, U, gamma, Xf, bound_f, Xd)
        lane_rk4(law, Xf, sol, Lm, e, delta, bound_f, slips, lp, rows, sparse, h, subs_k, nmax, alpha_f, F_f, tmp_f,
                 k1f, k2f, k3f, k4f)
        lane_stiffness_matrix(sol, Lm, bound, pA, pB, pL, Ac)
        lane_rk4_linear(Ac, sparse[4], Xd, h, subs_k, nmax, tmp_d, k1d)
        lane_join_points(Xf, Xd, X)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_sigma_full(x, U, gamma, nv, Xn):
    """Xn (n, nF, B): the sigma points integrated in full by the linear laws: x, then x + gamma U_j
    and x - gamma U_j for the extra states' columns j >= nv (the order of lane_split_points)."""
    n, nF, B = Xn.shape
    ne = n - nv
    for i in range(n):
        for b in range(B):
            Xn[i, 0, b] = x[i, b]
        for jj in range(ne):
            for b in range(B):
                Xn[i, 1 + jj, b] = x[i, b] + gamma * U[i, nv + jj, b]
                Xn[i, 1 + ne + jj, b] = x[i, b] - gamma * U[i, nv + jj, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_moments_shared(Xn, nv, wm, mean, dev):
    """mean (n, B) and dev = Xn - mean (n, nF, B) of the sigma set whose points along the vehicle
    columns are the mean point's +- a deviation (pairs of equal weight wm_1 that sum to twice the
    mean point): mean = (wm_0 + 2 nv wm_1) X_0 + wm_1 sum of the points in Xn after the first."""
    n, nF, B = Xn.shape
    c0 = wm[0] + 2.0 * nv * wm[1]
    w = wm[1]
    for i in range(n):
        for b in range(B):
            acc = 0.0
            for s in range(1, NF):
                acc += Xn[i, s, b]
            mean[i, b] = c0 * Xn[i, 0, b] + w * acc
        for s in range(nF):
            for b in range(B):
                dev[i, s, b] = Xn[i, s, b] - mean[i, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_split_points(X, bound, U, gamma, Xf, bound_f, Xd):
    """Split the sigma points X (n, S, B) of the factor U for the linear laws: Xf (nv, nF, B) the
    vehicle rows of the points integrated in full (the mean, then the + and - points along the
    extra states' columns) with their tyre data bound_f; Xd (nv, nv, B) = gamma U[:nv, :nv], the
    deviations of the points along the vehicle columns (which share the mean's tyre data)."""
    nv, nF, B = Xf.shape
    n = X.shape[0]
    ne = n - nv
    nf = bound.shape[0]
    for i in range(nv):
        for b in range(B):
            Xf[i, 0, b] = X[i, 0, b]
        for jj in range(ne):
            for b in range(B):
                Xf[i, 1 + jj, b] = X[i, 1 + nv + jj, b]
                Xf[i, 1 + ne + jj, b] = X[i, 1 + n + nv + jj, b]
        for j in range(nv):
            for b in range(B):
                Xd[i, j, b] = gamma * U[i, j, b]
    for a in range(nf):
        for b in range(B):
            bound_f[a, 0, b] = bound[a, 0, b]
        for jj in range(ne):
            for b in range(B):
                bound_f[a, 1 + jj, b] = bound[a, 1 + nv + jj, b]
                bound_f[a, 1 + ne + jj, b] = bound[a, 1 + n + nv + jj, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_join_points(Yf, Yd, Y):
    """The inverse of lane_split_points for values Y (r, S, B) of the points: Y_0 = Yf_0,
    Y_{1+j}, Y_{1+n+j} = Yf_0 +- Yd_j for j < nv, the others from Yf. Only the first r rows."""
    r, nF, B = Yf.shape
    nv = Yd.shape[1]
    ne = (nF - 1) // 2
    n = nv + ne
    for i in range(r):
        for b in range(B):
            Y[i, 0, b] = Yf[i, 0, b]
        for j in range(nv):
            for b in range(B):
                Y[i, 1 + j, b] = Yf[i, 0, b] + Yd[i, j, b]
                Y[i, 1 + n + j, b] = Yf[i, 0, b] - Yd[i, j, b]
        for jj in range(ne):
            for b in range(B):
                Y[i, 1 + nv + jj, b] = Yf[i, 1 + jj, b]
                Y[i, 1 + n + nv + jj, b] = Yf[i, 1 + ne + jj, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_measure_linear(V, W, sparse, rates, xv, Z):
    """Z (m, P, B) = V rates + W xv for points (.., P, B): the measurement without its gravity term
    (sparse: the two-column rows, lane_ukf_block)."""
    m, P, B = Z.shape
    sV, sW = sparse[2], sparse[3]
    for r in range(m):
        v0, v1, w0, w1 = sV[r, 0], sV[r, 1], sW[r, 0], sW[r, 1]
        if v0 != DENSE and w0 != DENSE:
            for s in range(P):
                for b in range(B):
                    Z[r, s, b] = dot_two(V, r, v0, v1, rates, s, b) + dot_two(W, r, w0, w1, xv, s, b)
        else:
            for s in range(P):
                for b in range(B):
                    Z[r, s, b] = dot_nv(V, r, rates, s, b) + dot_nv(W, r, xv, s, b)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_stiffness_matrix(sol, Lm, bound, pA, pB, pL, Ac):
    """Ac (nv, nv, B) = A0 - BG C L, C the tyre stiffnesses of point 0 (bound[:, 0]): the linear
    laws' state matrix (paper Eq. 1 in Eq. 2) at the mean's stiffnesses."""
    nv, _, B = Ac.shape
    nf = Lm.shape[0]
    for i in range(nv):
        for j in range(nv):
            for b in range(B):
                Ac[i, j, b] = sol[i, j, b] if pA[i, j] else 0.0
        for a in range(nf):
            if pB[i, a]:
                for j in range(nv):
                    if pL[a, j]:
                        for b in range(B):
                            Ac[i, j, b] -= sol[i, nv + a, b] * bound[a, 0, b] * Lm[a, j, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_horner_stage(Ac, sparse_rows, D, X, c, h, out):
    """out (NV, NV, B) = D + c h Ac X for D, X (NV, NV, B) (the deviations along the vehicle
    columns), h (B,): one Horner stage of lane_rk4_linear (sparse_rows: the two-column rows of Ac,
    lane_ukf_block)."""
    B = D.shape[2]
    for i in range(NV):
        j0, j1 = sparse_rows[i, 0], sparse_rows[i, 1]
        if j0 == DENSE:          # the points inside the lane loop: row i of Ac once per lane for all
            for b in range(B):
                for s in range(NV):
                    out[i, s, b] = D[i, s, b] + (c * h[b]) * dot_nv(Ac, i, X, s, b)
        else:
            for s in range(NV):
                for b in range(B):
                    out[i, s, b] = D[i, s, b] + (c * h[b]) * dot_two(Ac, i, j0, j1, X, s, b)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_rk4_linear(Ac, sparse_rows, D, h, subs_k, nmax, va, vb):
    """D (NV, NV, B) <- T4(h Ac)^subs_k D: RK4 of x' = Ac x over subs_k[b] sub-steps h[b], as the
    polynomial it is for a linear map, T4(hA) = I + hA (I + hA/2 (I + hA/3 (I + hA/4)));
    va, vb scratch like D (the Horner stages alternate between them)."""
    nv, P, B = D.shape
    for rep in range(nmax):
        # v = D + h/4 Ac D, v = D + h/3 Ac v, v = D + h/2 Ac v, D += h Ac v (where rep < subs_k)
        lane_horner_stage(Ac, sparse_rows, D, D, 0.25, h, va)
        lane_horner_stage(Ac, sparse_rows, D, va, 1.0 / 3.0, h, vb)
        lane_horner_stage(Ac, sparse_rows, D, vb, 0.5, h, va)
        lane_horner_stage(Ac, sparse_rows, D, va, 1.0, h, vb)
        for i in range(nv):
            for s in range(P):
                for b in range(B):
                    if rep < subs_k[b]:
                        D[i, s, b] = vb[i, s, b]


SIN_POLY_MAX = 0.6   # rad: below it sin_poly is within one ulp of sin (tests/filters/test_compiled.py)


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def sin_poly(v):
    """sin(v) for |v| <= SIN_POLY_MAX by its Taylor series to v^15 (truncation < 1e-17 relative);
    a polynomial vectorises where a call to libm's sin does not."""
    v2 = v * v
    return v * (1.0 + v2 * (-1.0 / 6.0 + v2 * (1.0 / 120.0 + v2 * (-1.0 / 5040.0 + v2 * (
        1.0 / 362880.0 + v2 * (-1.0 / 39916800.0 + v2 * (1.0 / 6227020800.0 - v2 / 1307674368000.0)))))))


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_add_sin(v, g, out):
    """out += g sin(v), v and out (S, B): the polynomial for every roll angle, then libm's sin for
    the rare ones beyond SIN_POLY_MAX (a unit rolled by more than 34 degrees)."""
    S, B = v.shape
    big = False
    for s in range(S):
        for b in range(B):
            out[s, b] += g * sin_poly(v[s, b])
            big = big or abs(v[s, b]) > SIN_POLY_MAX
    if big:
        for s in range(S):
            for b in range(B):
                if abs(v[s, b]) > SIN_POLY_MAX:
                    out[s, b] += g * (math.sin(v[s, b]) - sin_poly(v[s, b]))


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_sigma_points(x, L, gamma, X):
    n, B = x.shape
    for i in range(n):
        for b in range(B):
            X[i, 0, b] = x[i, b]
        for j in range(n):
            for b in range(B):
                X[i, 1 + j, b] = x[i, b] + gamma * L[i, j, b]
                X[i, 1 + n + j, b] = x[i, b] - gamma * L[i, j, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_moments(X, w_mean, w_cov, mean, dev):
    """mean (r, B) = sum_s wm X; dev = X - mean (in ``dev``, (r, S, B))."""
    r, S, B = X.shape
    for i in range(r):
        for b in range(B):
            acc = 0.0
            for s in range(NS):
                acc += w_mean[s] * X[i, s, b]
            mean[i, b] = acc
        for s in range(S):
            for b in range(B):
                dev[i, s, b] = X[i, s, b] - mean[i, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_cross(D1, D2, wc, out, symmetric):
    """out (r1, r2, B) = sum_s wc_s D1[:, s] D2[:, s]^T."""
    r1, S, B = D1.shape
    r2 = D2.shape[0]
    for i in range(r1):
        for j in range(i if symmetric else 0, r2):
            for b in range(B):
                out[i, j, b] = 0.0
            for s in range(S):
                for b in range(B):
                    out[i, j, b] += wc[s] * D1[i, s, b] * D2[j, s, b]
            if symmetric:
                for b in range(B):
                    out[j, i, b] = out[i, j, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_cross_pairs(U, Zs, g, D, out):
    """out (NX, NM, B) = sum_s wc_s (X_s - x)(Z_s - z)^T for the points X = x, x +- gamma U[:, j]
    when wc_s = w for s >= 1 (g = gamma w): g sum_j U[:, j] (Z_{1+j} - Z_{1+n+j})^T, the factor
    upper-triangular. Same sum as lane_cross on the deviations, a third of the work."""
    B = out.shape[2]
    for r in range(NM):
        for j in range(NX):
            for b in range(B):
                D[r, j, b] = g * (Zs[r, 1 + j, b] - Zs[r, 1 + NX + j, b])
    # over every column (the factor is zero left of its diagonal), the measurements inside the lane
    # loop: row i of U is loaded once per lane for all of them
    for i in range(NX):
        for b in range(B):
            for r in range(NM):
                acc = 0.0
                for j in range(NX):
                    acc += U[i, j, b] * D[r, j, b]
                out[i, r, b] = acc


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_cov_shared(dev, E, wc, out):
    """out (n, n, B) = sum_s wc_s dev_s dev_s^T over the whole sigma set from the deviations from
    the mean of its mean point and of its points along the extra states' columns, dev (n, nF, B),
    and the propagated deviations E (nv, nv, B) of the points along the vehicle columns, which are
    X_0 +- E_j (zero in the extra states). With wc_s = w for s >= 1 each such pair adds
    2 w (d0 d0^T + E_j E_j^T), d0 = X_0 - x: out = (wc_0 + 2 nv w) d0 d0^T + 2 w sum_j E_j E_j^T
    + w sum over the points in dev after the first. The same sum as lane_cross, a third of the work."""
    n, nF, B = dev.shape
    nv = E.shape[0]
    w = wc[1]
    c0 = wc[0] + 2.0 * nv * w
    for i in range(n):
        for k in range(i, n):
            if k < nv:
                for b in range(B):
                    v = c0 * dev[i, 0, b] * dev[k, 0, b] + w * dot_full_points(dev, i, k, b) + \
                        (2.0 * w) * dot_columns_nv(E, i, k, b)
                    out[i, k, b] = v
                    out[k, i, b] = v
            else:
                for b in range(B):
                    v = c0 * dev[i, 0, b] * dev[k, 0, b] + w * dot_full_points(dev, i, k, b)
                    out[i, k, b] = v
                    out[k, i, b] = v


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def lane_post(x, P, pp, counts):
    """Observer._post for every lane: dC clamp, eigenvalue cap, friction clamps."""
    use_dc, dc_lo, dc_hi, use_cap, cap_of_state = pp.use_dc, pp.dc_lo, pp.dc_hi, pp.use_cap, pp.cap_of_state
    use_clamp, mu0_min, r_min, r_max = pp.use_clamp, pp.mu0_min, pp.ratio_min, pp.ratio_max
    n, B = x.shape
    if use_dc:
        for b in range(B):
            changed = False
            for g in range(dc_lo.shape[0]):
                v = x[NV + g, b]
                c = min(max(v, dc_lo[g, b]), dc_hi[g, b])
                changed = changed or abs(c - v) > CLAMP_COUNT_REL * abs(c)
                x[NV + g, b] = c
            if changed:
                counts[COUNT_STIFFNESS, b] += 1
    if use_cap:
        Pb = np.empty((n, n))
        w, V = np.empty(n), np.empty((n, n))
        cols = capped_states(cap_of_state)
        for b in range(B):
            finite = True
            for i in range(n):
                for j in range(n):
                    Pb[i, j] = P[i, j, b]
                    finite = finite and math.isfinite(Pb[i, j])
            if not finite:
                continue
            capped = cap_eigen(Pb, cap_of_state, cols, w, V)
            if capped:
                for i in range(n):
                    for k in range(n):
                        P[i, k, b] = Pb[i, k]
                for i in range(n):
                    for k in range(i + 1, n):
                        v = 0.5 * (P[i, k, b] + P[k, i, b])
                        P[i, k, b] = v
                        P[k, i, b] = v
                counts[COUNT_EIGEN, b] += capped
    if use_clamp:
        for b in range(B):
            new0 = max(x[NV + FR_MU0, b], mu0_min)
            newr = min(max(x[NV + FR_MU_RATIO, b], r_min), r_max)
            if abs(new0 - x[NV + FR_MU0, b]) > CLAMP_COUNT_REL * abs(new0) or \
                    abs(newr - x[NV + FR_MU_RATIO, b]) > CLAMP_COUNT_REL * abs(newr):
                counts[COUNT_FRICTION, b] += 1
            x[NV + FR_MU0, b] = new0
            x[NV + FR_MU_RATIO, b] = newr


@njit(cache=True, fastmath=FAST, error_model=ERRORS, pipeline_class=UnaliasedArrays)
def copy_cube(src, dst):
    """dst[:] = src for (r, c, B) arrays by loops (numba's slice assignment of arrays of more than
    one dimension compiles its shape-mismatch message's string formatting: seconds)."""
    r, c, B = src.shape
    for i in range(r):
        for j in range(c):
            for b in range(B):
                dst[i, j, b] = src[i, j, b]


@njit(cache=True, fastmath=FAST, error_model=ERRORS, nogil=True, pipeline_class=UnaliasedArrays)
def lane_ukf_block(law, k0, k1, x, P, model, pat, data, lp, pp, fp, out):
    """Usual steps k0 <= k < k1 of the UKF (laukf, laukfe, fukf) for all B lanes.

    model = (Mc, Mu, Mi, Rc, Ru, Lc, Li, Vc, Vu, Wc, Wu, gravity) with B last; pat = (the nonzero
    patterns (any lane) of (A0, BG, L, V), those of the speed terms (Mu, Mi, Ru, Li, Vu, Wu), the
    two-column rows (columns (rows, 2), DENSE for a row summed in full) of L, [A0 | BG], V, W, Ac);
    data = (speed, steer (B, N), slips (B, N, 5), z, mask (B, N, 6), dt (N-1,), subs (B, N)): the
    driver's arrays, variant axis first; fp = (qdiag (n, B), q_per_dt, R (m, m), wm, wc, gamma, e,
    small_angle, gate); out = (states (B, N, n), cov (B, N, n), nis (B, N), counts (4, B)).
    Returns the first step not done (k1 if all were done); x, P are then as before that step.
    """
    grav = model[11]
    speed, steer, slips, z, mask, dt, subs = data.speed, data.steer, data.slips, data.z, data.mask, data.dt, data.subs
    qdiag, q_per_dt, R, wm, wc, gamma, e = fp.q, fp.q_per_dt, fp.R, fp.wm, fp.wc, fp.gamma, fp.e
    small_angle, gate = fp.small_angle, fp.gate
    states, cov, nis_out, counts = out.states, out.cov, out.nis, out.counts
    (pA, pB, pL, pV), mpat, sparse = pat
    n, B = x.shape
    S = 2 * n + 1
    m = R.shape[0]
    nv, nc = model[3].shape[0], model[3].shape[1]
    nf = model[5].shape[0]
    work = (np.empty((nv, nv, B)), np.empty(B), np.empty(B), np.empty(B), np.empty(B), np.empty(B, dtype=np.int64))
    sol_p, sol_k = np.empty((nv, nc, B)), np.empty((nv, nc, B))
    L_p, L_k = np.empty((nf, nv, B)), np.empty((nf, nv, B))
    V_p, V_k = np.empty((m, nv, B)), np.empty((m, nv, B))
    W_p, W_k = np.empty((m, nv, B)), np.empty((m, nv, B))
    Lc = np.empty((n, n, B))
    X = np.empty((n, S, B))
    dev = np.empty((n, S, B))
    xv = X[:nv]                      # the vehicle rows of the sigma points, integrated in place
    tmp = np.empty((nv, S, B))
    k1r, k2r, k3r, k4r = np.empty((nv, S, B)), np.empty((nv, S, B)), np.empty((nv, S, B)), np.empty((nv, S, B))
    bound, alpha, F = np.empty((nf, S, B)), np.empty((nf, S, B)), np.empty((nf, S, B))
    Zs, dZ = np.empty((m, S, B)), np.empty((m, S, B))
    zp = np.empty((m, B))
    Szz, Pxz = np.empty((m, m, B)), np.empty((n, m, B))
    Sm, Ls = np.empty((m, m, B)), np.empty((m, m, B))
    G = np.empty((m, n + 1, B))
    msk = np.empty((m, B), dtype=np.bool_)
    ok = np.empty(B, dtype=np.bool_)
    # each step writes its x, P into the other pair of buffers: the state before the step stays
    # as it was, for the step the kernel hands back undone (no copy per step)
    x_in, P_in = x, P
    x_new, P_new = np.empty((n, B)), np.empty((n, n, B))
    c_save = np.empty_like(counts)
    nis = np.empty(B)
    present = np.empty(B, dtype=np.bool_)
    acc = np.empty(B)
    delta = np.empty(B)
    h = np.empty(B)
    nF = 1 + 2 * (n - nv)               # points integrated in full by the linear laws' predict
    Xf, Xd = np.empty((nv, nF, B)), np.empty((nv, nv, B))
    bound_f = np.empty((nf, nF, B))
    alpha_f, F_f = np.empty((nf, nF, B)), np.empty((nf, nF, B))
    tmp_f, k1f, k2f, k3f, k4f = (np.empty((nv, nF, B)), np.empty((nv, nF, B)), np.empty((nv, nF, B)),
                                 np.empty((nv, nF, B)), np.empty((nv, nF, B)))
    tmp_d, k1d = np.empty((nv, nv, B)), np.empty((nv, nv, B))
    Ac = np.empty((nv, nv, B))
    Zf, Zd = np.empty((m, nF, B)), np.empty((m, nv, B))
    Dz = np.empty((m, n, B))
    every_row = np.ones(nv, dtype=np.bool_)
    measured_rows = np.zeros(nv, dtype=np.bool_)    # the rates the measurements read (V's columns)
    for r in range(m):
        for j in range(nv):
            measured_rows[j] = measured_rows[j] or pV[r, j]
    Xn, dev_n = np.empty((n, nF, B)), np.empty((n, nF, B))
    pair_weights = True              # the usual UKF weights: every point but the mean weighs the same
    for s in range(2, S):
        pair_weights = pair_weights and wc[s] == wc[1] and wm[s] == wm[1]
    u_p, u_k = np.empty(B), np.empty(B)            # speeds, slips and sub-steps of k-1 and k, lanes last
    sl_p, sl_k = np.empty((slips.shape[2], B)), np.empty((slips.shape[2], B))
    sub_k = np.empty(B, dtype=np.int64)
    for b in range(B):
        u_p[b] = speed[b, k0 - 1]
        for a in range(slips.shape[2]):
            sl_p[a, b] = slips[b, k0 - 1, a]
    lane_speed_terms(model, mpat, u_p, work, sol_p, L_p, V_p, W_p)
    for k in range(k0, k1):
        for b in range(B):
            u_k[b] = speed[b, k]
            sub_k[b] = subs[b, k]
            for a in range(slips.shape[2]):
                sl_k[a, b] = slips[b, k, a]
        lane_speed_terms(model, mpat, u_k, work, sol_k, L_k, V_k, W_k)
        x_old, P_old = x, P
        x, P = x_new, P_new
        copy_matrix(counts, c_save)
        for b in range(B):
            ok[b] = True
        d = dt[k - 1]
        # ---- predict (kalman.ukf_predict) with the terms and inputs of k-1
        lane_cholesky(P_old, Lc, ok, True)      # the upper factor (kalman.sigma_factor)
        for b in range(B):
            delta[b] = steer[b, k - 1]
            h[b] = d / sub_k[b]
        nmax = 1
        for b in range(B):
            nmax = max(nmax, sub_k[b])
        if law != LAW_FANCHER and pair_weights:
            # the points along the vehicle states' columns (j < NV) carry the extra states of the
            # mean (the factor is upper-triangular), so the mean's tyre stiffnesses C; with them the
            # model is x' = Ac x + c delta, Ac = A0 - BG C L, and RK4 affine in x:
            # RK4(x0 + d) = RK4(x0) + T4(h Ac) d, T4 the RK4 polynomial of the linear map.
            # Only the mean and the points along the extra states' columns are drawn and integrated
            # in full (Xn); the 2 NV others are the mean's +- T4(h Ac) gamma U_j, which the moments
            # and the covariance take as such.
            lane_sigma_full(x_old, Lc, gamma, nv, Xn)
            lane_bind(law, Xn, u_p, lp, bound_f)
            lane_rk4(law, Xn[:nv], sol_p, L_p, e, delta, bound_f, sl_p, lp, every_row, sparse, h, sub_k, nmax,
                     alpha_f, F_f, tmp_f, k1f, k2f, k3f, k4f)
            lane_stiffness_matrix(sol_p, L_p, bound_f, pA, pB, pL, Ac)
            for i in range(nv):
                for j in range(nv):
                    for b in range(B):
                        Xd[i, j, b] = gamma * Lc[i, j, b]
            lane_rk4_linear(Ac, sparse[4], Xd, h, sub_k, nmax, tmp_d, k1d)
            lane_moments_shared(Xn, nv, wm, x, dev_n)
            lane_cov_shared(dev_n, Xd, wc, P)
        else:
            lane_sigma_points(x_old, Lc, gamma, X)
            lane_bind(law, X, u_p, lp, bound)
            lane_predict_points(law, X, Lc, gamma, sol_p, L_p, e, delta, bound, sl_p, lp, every_row, sparse, h,
                                sub_k, nmax, pA, pB, pL, Ac, Xf, bound_f, Xd, alpha, F, tmp, k1r, k2r, k3r,
                                k4r, alpha_f, F_f, tmp_f, k1f, k2f, k3f, k4f, tmp_d, k1d)
            lane_moments(X, wm, wc, x, dev)
            lane_cross(dev, dev, wc, P, True)
        for i in range(n):
            for b in range(B):
                P[i, i, b] += qdiag[i, b] * d if q_per_dt else qdiag[i, b]
        lane_post(x, P, pp, counts)
        # ---- update (kalman.ukf_update) with the terms and inputs of k
        lane_cholesky(P, Lc, ok, True)          # the upper factor (kalman.sigma_factor)
        lane_sigma_points(x, Lc, gamma, X)
        for b in range(B):
            delta[b] = steer[b, k]
        # z = V x_dot + W x + g sin(phi)
        if law == LAW_FANCHER:
            lane_bind(law, X, u_k, lp, bound)
            lane_rates(law, xv, sol_k, L_k, e, delta, bound, sl_k, lp, measured_rows, sparse, alpha, F, k1r)
            lane_measure_linear(V_k, W_k, sparse, k1r, xv, Zs)
        else:
            # as in the predict, x_dot(x0 +- d) = x_dot(x0) +- Ac d for the points along the vehicle
            # columns: V x_dot + W x is affine in them, the gravity term is added for every point
            lane_sigma_full(x, Lc, gamma, nv, Xn)
            lane_bind(law, Xn, u_k, lp, bound_f)
            for i in range(nv):
                for j in range(nv):
                    for b in range(B):
                        Xd[i, j, b] = gamma * Lc[i, j, b]
            lane_rates(law, Xn[:nv], sol_k, L_k, e, delta, bound_f, sl_k, lp, measured_rows, sparse, alpha_f, F_f,
                       k1f)
            lane_measure_linear(V_k, W_k, sparse, k1f, Xn[:nv], Zf)
            lane_stiffness_matrix(sol_k, L_k, bound_f, pA, pB, pL, Ac)
            sAc = sparse[4]
            for i in range(nv):
                if measured_rows[i]:
                    j0, j1 = sAc[i, 0], sAc[i, 1]
                    for s in range(nv):
                        for b in range(B):
                            k1d[i, s, b] = dot_nv(Ac, i, Xd, s, b) if j0 == DENSE else \
                                dot_two(Ac, i, j0, j1, Xd, s, b)
            lane_measure_linear(V_k, W_k, sparse, k1d, Xd, Zd)
            lane_join_points(Zf, Zd, Zs)
        for r in range(m):
            for j in range(nv):
                if grav[r, j] != 0.0:
                    g = grav[r, j]
                    if small_angle:
                        for s in range(S):
                            for b in range(B):
                                Zs[r, s, b] += g * xv[j, s, b]
                    else:
                        lane_add_sin(xv[j], g, Zs[r])
        lane_moments(Zs, wm, wc, zp, dZ)
        lane_cross(dZ, dZ, wc, Szz, True)
        for r in range(m):
            for c in range(m):
                for b in range(B):
                    Szz[r, c, b] += R[r, c]
        if pair_weights:
            lane_cross_pairs(Lc, Zs, gamma * wc[1], Dz, Pxz)
        else:
            for i in range(n):
                for s in range(S):
                    for b in range(B):
                        dev[i, s, b] = X[i, s, b] - x[i, b]
            lane_cross(dev, dZ, wc, Pxz, False)
        # masked update (kalman.masked_update; gate_rows first: raise the variance of a row beyond
        # the gate to (y / gate)^2, drop it where that is not finite)
        for b in range(B):
            present[b] = False
            for r in range(m):
                y = z[b, k, r] - zp[r, b]
                keep = mask[b, k, r]
                if keep and gate > 0.0 and not abs(y) <= gate * math.sqrt(Szz[r, r, b]):
                    counts[COUNT_GATED, b] += 1
                    raised = (y / gate) ** 2
                    if math.isfinite(raised):
                        Szz[r, r, b] = raised
                    else:
                        keep = False
                msk[r, b] = keep
                present[b] = present[b] or keep
                G[r, n, b] = y if keep else 0.0
        for r in range(m):
            for c in range(m):
                for b in range(B):
                    Sm[r, c, b] = Szz[r, c, b] if (msk[r, b] and msk[c, b]) else (1.0 if r == c else 0.0)
            for i in range(n):
                for b in range(B):
                    G[r, i, b] = Pxz[i, r, b] if msk[r, b] else 0.0
        # with S = Ls Ls^T and Y = Ls^-1 [PxzD^T | y] (G's rows of missing measurements are zero):
        # x += PxzD S^-1 y = Y[:, :n]^T Y[:, n], P -= PxzD S^-1 PxzD^T = Y[:, :n]^T Y[:, :n],
        # NIS = y^T S^-1 y = |Y[:, n]|^2
        lane_cholesky(Sm, Ls, ok, False)
        lane_forward_solve(Ls, G, acc)
        for b in range(B):
            t = 0.0
            for r in range(m):
                t += G[r, n, b] * G[r, n, b]
            nis[b] = t if present[b] else np.nan
        for i in range(n):
            for b in range(B):
                x[i, b] += dot_measurements(G, i, n, b)
        for i in range(n):
            for j in range(i, n):
                for b in range(B):
                    v = P[i, j, b] - dot_measurements(G, i, j, b)
                    P[i, j, b] = v
                    P[j, i, b] = v
        lane_post(x, P, pp, counts)
        for b in range(B):
            acc[b] = 0.0
        for i in range(n):
            for b in range(B):
                acc[b] += x[i, b]
            for j in range(n):
                for b in range(B):
                    acc[b] += P[i, j, b]
        all_ok = True
        for b in range(B):
            all_ok = all_ok and ok[b] and math.isfinite(acc[b])
        if not all_ok:
            copy_matrix(c_save, counts)
            if x_old is not x_in:
                copy_matrix(x_old, x_in)
                copy_cube(P_old, P_in)
            return k
        for b in range(B):
            for i in range(n):
                states[b, k, i] = x[i, b]
                cov[b, k, i] = P[i, i, b]
            nis_out[b, k] = nis[b]
        # the terms of k are the predict's terms of k+1
        sol_p, sol_k = sol_k, sol_p
        L_p, L_k = L_k, L_p
        V_p, V_k = V_k, V_p
        W_p, W_k = W_k, W_p
        u_p, u_k = u_k, u_p
        sl_p, sl_k = sl_k, sl_p
        x_new, P_new = x_old, P_old
    if x is not x_in:
        copy_matrix(x, x_in)
        copy_cube(P, P_in)
    return k1

