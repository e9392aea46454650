"""Fixed-interval smoothing for offline analysis: the backward pass over an observer's filtered run.

The causal estimate (what an observer on the truck would see) stays the default; ``--smooth``
adds the smoothed one beside it. One smoother per filter kind, each the textbook backward pass
x_s,k = x_k + G_k (x_s,k+1 - m_k+1),  P_s,k = P_k + G_k (P_s,k+1 - P^-_k+1) G_k^T,
G_k = C_k+1 (P^-_k+1)^-1, with (m, P^-) the filter's own prediction into k+1 and C its cross
covariance with the filtered state at k:

| observer            | smoother                                  | C_k+1 = cov(x_k, x^-_k+1)          |
|---------------------|-------------------------------------------|------------------------------------|
| kf                  | Rauch-Tung-Striebel (RTS)                 | P_k Phi_k^T (the discrete transition) |
| laekf               | extended RTS (ERTS)                       | P_k F_k^T (the predict's Jacobian)  |
| laukf, laukfe, fukf | unscented RTS (URTSS, Sarkka 2008)        | sum_i w_i (X_i - x_k)(Y_i - m)^T, Y = f(X) |

The smoother can never disagree with the filter: the forward pass is the filter itself
(``filters.driver.run_filter``, numpy code) and its recorder (:class:`PredictionRecorder`) stores,
after every predict, the predicted (m, P^-) the update then used (after the filter's clamps and
eigenvalue cap) and the gain G = C P_t^-1 from the very (x_k, P_k), inputs, sub-steps and sigma
points that predict used, with C and P_t = P^- before the constraints both from that transform.
(Only the LAUKFe's cap makes P_t differ from P^-: a gain from the capped P^- and the uncapped C
is not a regression coefficient of any joint Gaussian and grew P_s without bound in the J-turn at
mu 0.2; with P_t it is, and P_s = P_k + G (P_s - P^-) G^T stays on the side of caution, P^- <= P_t.) The compiled kernels return neither P nor these, so a smoothed run always runs its
forward pass on the numpy code.

Steps without a predict into k+1 pass the smoothed estimate through (x_s,k = x_s,k+1, P_s,k =
P_s,k+1): a held sample (below min speed, step rule 1 of filters.driver) freezes the state, an
identity transition without noise, so G = I; the samples before the first filtered one hold the
prior (x0, P0) the first update started from, the same identity.

Constraints: the recursion carries the smoothed mean the regression gives; the filter's mean
clamps (stiffness range, friction clamps: ``Observer._post``) apply to the estimate returned, not
to the mean carried back. A clamp moves one state (a dC onto its bound) and leaves the states
correlated with it where they were; inside the recursion the next step's dx then held the clamped
dC's whole distance from its prediction, every step, and the cross gains turned it into a beta
that ran away (6 s plant records at the limit: laekf in the slip-control braking corner 0.60 ->
55.6 deg RMS, laukf in the ASD one 0.76 -> 43.5; carried unclamped, the laekf's is 0.48). P_s
gets the eigenvalue cap (LAUKFe) inside the recursion, is symmetrised and, if its Cholesky
factorisation fails, repaired as the filter repairs P (filters.kalman.robust_cholesky). Counts: ``smoothing_covariance_repairs``,
``smoothing_clamps`` (samples whose returned smoothed mean a clamp moved), ``smoothing_breaks``
(a prediction covariance that was not finite or positive definite, or a smoothed step that was
not finite: the smoothed estimate restarts from the filtered one there).

G is solved in the correlation scaling of P^- (D^-1 P^- D^-1, D = sqrt(diag P^-)): P mixes rad^2
~1e-8 with N^2 ~1e10, and an unscaled solve would lose the small states.

Memory: the forward pass keeps P, P^- and G for every sample, 3 n^2 doubles (n = 11: 2.9 kB) per
sample and variant, e.g. 170 MB for a 10-minute log at 100 Hz.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from filters.driver import ObserverRun, run_filter
from filters.errors import UsageError
from filters.kalman import robust_cholesky, sigma_factor, symmetrise
from filters.layout import OBSERVERS
from filters.observers import Observer
from filters.tuning import Tuning
from filters.vehicle import Vehicle

SMOOTHERS: dict[str, str] = {"kf": "RTS", "ekf": "ERTS", "ukf": "URTSS"}   # per filter kind


def smoother_kind(obs: Observer) -> str:
    """"RTS" | "ERTS" | "URTSS" for a bound observer."""
    return SMOOTHERS[obs.definition.filter]


def transition_moments(obs: Observer, x, P, terms, delta, slips, dt: float, substeps,
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(C, P^-) (B, n, n) of the observer's predict from (x (B, n), P (B, n, n)) with these inputs,
    before its post-stage constraints: C = cov(x_k, x^-_k+1) and P^- = cov(x^-_k+1), by the same
    transition, Jacobian or sigma points as ``Observer.predict`` (so the joint covariance
    [[P, C], [C^T, P^-]] is positive semi-definite, which the gain needs: the LAUKFe's cap lowers
    the P^- the filter goes on with but not C)."""
    kind = obs.definition.filter
    Qd = obs.tuning.discrete_q(obs.q, dt)
    if kind in ("kf", "ekf"):
        if kind == "kf":
            F, _ = obs._kf_discrete(terms, dt, substeps)
        else:
            _, F = obs.model.f_and_jacobian(terms, x, delta, slips, dt, substeps)
        C = P @ F.mT
        return C, symmetrise(F @ C + Qd)
    wm, wc, gamma, offsets = obs.weights
    U, _ = sigma_factor(P)
    X = obs.points.points(x, U, gamma, offsets)
    Y = obs.model.f(terms, X, delta, slips, dt, substeps)
    dY = Y - (wm @ Y)[:, None, :]
    dYw = (dY * wc[:, None]).mT
    return ((X - x[:, None, :]) * wc[:, None]).mT @ dY, symmetrise(dYw @ dY + Qd)


def cross_covariance(obs: Observer, x, P, terms, delta, slips, dt: float, substeps) -> np.ndarray:
    """C = cov(x_k, x^-_k+1) (B, n, n) (:func:`transition_moments`)."""
    return transition_moments(obs, x, P, terms, delta, slips, dt, substeps)[0]


class PredictionRecorder:
    """``run_filter``'s ``on_predict``: per sample k the prediction into k (m, P^-) the filter's
    update used, the smoother gain G of the step into k, whether there was a predict
    (``predicted`` (B, N) bool) and whether its gain could be formed (``gain_ok``)."""

    def __init__(self, obs: Observer, N: int):
        B, n = obs.model.batch, obs.model.n
        self.obs = obs
        self.x_pred = np.zeros((B, N, n))
        self.P_pred = np.zeros((B, N, n, n))
        self.G = np.zeros((B, N, n, n))
        self.predicted = np.zeros((B, N), dtype=bool)
        self.gain_ok = np.zeros((B, N), dtype=bool)

    def __call__(self, k, x_prev, P_prev, x_pred, P_pred, terms, delta, slips, dt, substeps, mask) -> None:
        C, P_joint = transition_moments(self.obs, x_prev, P_prev, terms, delta, slips, dt, substeps)
        G, ok = _gain(C, P_joint)
        if mask.all():
            self.x_pred[:, k], self.P_pred[:, k], self.G[:, k] = x_pred, P_pred, G
        else:
            self.x_pred[mask, k], self.P_pred[mask, k], self.G[mask, k] = x_pred[mask], P_pred[mask], G[mask]
        self.predicted[:, k] = mask
        self.gain_ok[:, k] = ok & mask


def _gain(C: np.ndarray, P_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """G = C (P^-)^-1 (B, n, n), solved in the correlation scaling of P^-; and ok (B,) where P^-
    was finite and positive definite (elsewhere G is 0)."""
    d = np.sqrt(np.abs(np.diagonal(P_pred, axis1=-2, axis2=-1)))
    ok = np.isfinite(P_pred).all(axis=(-1, -2)) & np.isfinite(C).all(axis=(-1, -2)) & (d > 0).all(axis=-1)
    G = np.zeros_like(C)
    for b in np.flatnonzero(ok):
        inv_d = 1.0 / d[b]
        corr = P_pred[b] * inv_d[:, None] * inv_d[None, :]
        try:
            L = np.linalg.cholesky(symmetrise(corr))
        except np.linalg.LinAlgError:
            ok[b] = False
            continue
        # G = C D^-1 corr^-1 D^-1  ->  G^T = D^-1 corr^-1 (D^-1 C^T)
        rhs = inv_d[:, None] * C[b].T
        sol = np.linalg.solve(L.T, np.linalg.solve(L, rhs))
        G[b] = (inv_d[:, None] * sol).T
    return G, ok


def rts_backward(obs: Observer, x_f: np.ndarray, P_f: np.ndarray, rec: PredictionRecorder,
                 ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The backward pass. x_f (B, N, n), P_f (B, N, n, n) the filtered run, ``rec`` its predictions.

    The recursion carries the smoothed mean as the regression gives it; the filter's mean clamps
    (stiffness range, friction) apply to the estimate it returns only (module docstring,
    "Constraints"). Returns (x_s (B, N, n), P_s (B, N, n, n), counts: dict of (B,) int arrays).
    """
    B, N, n = x_f.shape
    xs = np.empty_like(x_f)             # the estimate returned (clamped)
    Ps = np.empty_like(P_f)
    xs[:, N - 1], Ps[:, N - 1] = x_f[:, N - 1], P_f[:, N - 1]
    x_next = x_f[:, N - 1]              # the recursion's smoothed mean at k + 1 (not clamped)
    counts = {k: np.zeros(B, dtype=int) for k in ("smoothing_covariance_repairs", "smoothing_clamps",
                                                  "smoothing_breaks")}
    saved = {k: v.copy() for k, v in obs.counts.items()}
    everyone = np.ones(B, dtype=bool)
    for k in range(N - 2, -1, -1):
        pred = rec.predicted[:, k + 1]
        P_next = Ps[:, k + 1]
        if not pred.any():
            xs[:, k], Ps[:, k] = xs[:, k + 1], P_next
            continue
        G = rec.G[:, k + 1]
        dx = x_next - rec.x_pred[:, k + 1]
        dP = P_next - rec.P_pred[:, k + 1]
        with np.errstate(over="ignore", invalid="ignore"):
            x_k = x_f[:, k] + (G @ dx[..., None])[..., 0]
            P_k = symmetrise(P_f[:, k] + G @ dP @ G.mT)
        finite = np.isfinite(x_k).all(axis=-1) & np.isfinite(P_k).all(axis=(-1, -2))
        use = pred & rec.gain_ok[:, k + 1] & finite
        counts["smoothing_breaks"] += pred & ~use
        if not finite.all():
            x_k = np.where(finite[:, None], x_k, x_f[:, k])
            P_k = np.where(finite[:, None, None], P_k, P_f[:, k])
        _, P_k, repaired = robust_cholesky(P_k)
        counts["smoothing_covariance_repairs"] += repaired & use
        before = obs.counts["stiffness_clamps"] + obs.counts["friction_clamps"]
        shown, P_k = obs._post(x_k, P_k, everyone)
        counts["smoothing_clamps"] += (obs.counts["stiffness_clamps"] + obs.counts["friction_clamps"] - before) * use
        # no predict into k+1 (held / before the first update): pass through; a break: the filtered
        x_next = np.where(use[:, None], x_k, np.where(pred[:, None], x_f[:, k], x_next))
        xs[:, k] = np.where(use[:, None], shown, np.where(pred[:, None], x_f[:, k], xs[:, k + 1]))
        Ps[:, k] = np.where(use[:, None, None], P_k, np.where(pred[:, None, None], P_f[:, k], P_next))
    for key, value in saved.items():       # the smoother's clamps are not the filter's
        obs.counts[key] = value
    return xs, Ps, counts


def run_smoother(obs: Observer, time_s, channels: Mapping[str, Any], *, min_speed_m_s: float = 2.0,
                 ) -> list[tuple[ObserverRun, ObserverRun]]:
    """Filter (numpy code) and smooth: per variant (causal run, smoothed run).

    The smoothed run has the causal run's name, time, held, nis and state names, the smoothed states and
    covariance diagonal, and diagnostics ``smoother`` ("RTS" | "ERTS" | "URTSS"), the counts of the
    module docstring and ``smoothing_elapsed_s``.
    """
    started = time.perf_counter()
    N = np.asarray(time_s).size
    rec = PredictionRecorder(obs, N)
    runs, P_f = run_filter(obs, time_s, channels, min_speed_m_s=min_speed_m_s, full_covariance=True,
                           started=started, engine="numpy", on_predict=rec)
    x_f = np.stack([r.states for r in runs])
    t0 = time.perf_counter()
    xs, Ps, counts = rts_backward(obs, x_f, P_f, rec)
    elapsed = time.perf_counter() - t0
    out = []
    kind = smoother_kind(obs)
    for b, run in enumerate(runs):
        diagnostics = {
            "smoother": kind,
            **{key: int(value[b]) for key, value in counts.items()},
            "smoothing_elapsed_s": elapsed / len(runs),
            "forward_engine": "numpy",
        }
        smoothed = replace(run, states=xs[b],
                           covariance_diag=np.diagonal(Ps[b], axis1=-2, axis2=-1).copy(), diagnostics=diagnostics)
        out.append((run, smoothed))
    return out


def smooth_observer_batch(name: str, vehicles: Sequence[Vehicle], tuning: Tuning, time_s,
                          channels: Mapping[str, Any], *, min_speed_m_s: float = 2.0,
                          ) -> list[tuple[ObserverRun, ObserverRun]]:
    """``run_observer_batch`` with smoothing: per variant (causal run, smoothed run)."""
    if name not in OBSERVERS:
        raise UsageError(f"unknown observer {name!r}", hint=f"choose from {', '.join(OBSERVERS)}")
    vehicles = list(vehicles)
    if not vehicles:
        raise UsageError("smooth_observer_batch needs at least one vehicle")
    return run_smoother(Observer(name, vehicles, tuning), time_s, channels, min_speed_m_s=min_speed_m_s)


def smooth_observer(name: str, vehicle: Vehicle, tuning: Tuning, time_s, channels: Mapping[str, Any],
                    *, min_speed_m_s: float = 2.0) -> tuple[ObserverRun, ObserverRun]:
    """``run_observer`` with smoothing: (causal run, smoothed run) of one log."""
    return smooth_observer_batch(name, [vehicle], tuning, time_s, channels, min_speed_m_s=min_speed_m_s)[0]
