"""Run an observer over aligned arrays: one log (``run_observer``) or B variants/logs (``run_observer_batch``).

Inputs: time (N,) s, strictly increasing; ``channels`` with canonical names (``filters.layout``):
``speed`` (m/s) and ``steer`` (rad) required, any subset of the vehicle layout's measurement channels
(``ModelLayout.measurement_channels``: six for the paper's vehicle, two for a planar car, nine for a
B-double; NaN = missing sample, an absent channel is a NaN row), optional ``slip_<tag>`` per axle
tag of the layout (``ModelLayout.slip_channels``: slip_1f ... slip_2r for the paper's vehicle;
braking positive, 0 when absent or NaN). Channels the layout has no row for (a planar unit's roll
rate) are not used.

Per sample k (the step rule):

1. held: u_k < min_speed_m_s, or u_k / delta_k not finite or outside the model's domain
   (u_k > MAX_SPEED_M_S, |delta_k| > MAX_STEER_RAD: an absurd value that reached the observer). A
   held sample is neither predicted into nor updated (docs/model.md, trap 3: every 1/u term blows up as
   the vehicle stops); the state and P stay as they were, ``held[k]`` is True and ``nis[k]`` NaN.
2. otherwise, if an earlier sample was filtered: predict from t_{k-1} to t_k with the inputs of
   k-1 held over the step (zero-order hold); if k-1 was held (re-entry after a stop, or the first
   sample after a gap in the inputs) the inputs of k are used instead, so no predict ever runs
   below min_speed.
3. update with the measurements of k that are present (NaN rows skipped, never zeros; trap 5).

Diagnostics: ``covariance_repairs`` (Cholesky failures repaired by the eigenvalue floor, trap 4),
``held_samples``, ``skipped_measurements`` (missing values among filtered samples),
``skipped_by_channel``, ``eigenvalue_caps`` (laukfe), ``friction_clamps`` (fukf),
``stiffness_clamps`` (laekf/laukf/laukfe: estimate held inside the tuning's stiffness_range; a
clamp counts when the estimate went past its bound by more than filters.tyres.CLAMP_COUNT_REL),
``resets`` (a stage produced a non-finite x or P: the variant restarts from x0, P0),
``gated_measurements`` (rows beyond the tuning's innovation_gate, taken at a raised variance or,
where that is not finite, dropped: filters.kalman.gate_rows), ``implausible_inputs`` (samples whose
speed or steer was held, or slip taken as 0, for being outside the model's domain), ``steps``
(filtered samples), ``substeps_max``, ``nis_mean``, ``elapsed_s``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from filters.compiled import ENGINES, numba_version
from filters.discrete import spectral_radius_table
from filters.errors import EstimationError, UsageError
from filters.layout import AXLE_TAGS, OBSERVERS, SPEED_CHANNEL, STEER_CHANNEL, ModelLayout
from filters.observers import Observer
from filters.tuning import ResolvedTuning, Tuning
from filters.vehicle import Vehicle

# The PAPER vehicle's slip channels; any layout's are ModelLayout.slip_channels (slip_<axle tag>).
SLIP_CHANNELS: tuple[str, ...] = tuple(f"slip_{tag}" for tag in AXLE_TAGS)
SPEED_GRID_TOP_M_S = 60.0  # top of the speed grid the spectral radius is tabulated on
BLOCK_STEPS = 128        # steps whose speed-dependent matrices are evaluated together
BLOCK_STEPS_ODD = 8      # the same where the kernels evaluate their own (numpy runs single steps)
RK4_STABLE_STEP = 2.0    # rho * h kept below this (RK4's stability region reaches ~2.8 on both axes)
# The model's domain for its inputs. A value beyond it is not a reading (a bit error, a unit slip)
# and is treated like a missing one: speed and steer hold the sample (step rule 1), a slip is 0.
# Import drops implausible values before this; these keep the filters alive if one gets through
# (a speed of 1e30 m/s asked RK4 for ~1e30 sub-steps, a steer of 1e30 rad drove the state to 1e29).
MAX_SPEED_M_S = 100.0            # 360 km/h
MAX_STEER_RAD = 0.5 * math.pi    # a road-wheel angle beyond 90 degrees is not one
MAX_ABS_SLIP = 1.0               # longitudinal slip 1 - omega R / u: 1 is a locked wheel


@dataclass
class ObserverRun:
    """One observer's estimates over one log. states/covariance_diag (N, nx) in ``state_names`` order."""

    name: str
    time_s: np.ndarray
    state_names: tuple[str, ...]
    states: np.ndarray
    covariance_diag: np.ndarray
    held: np.ndarray
    nis: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def beta1_rad(self) -> np.ndarray:
        """Sideslip estimate of the first unit (tractor, rigid, car) at its CoG (N,) rad."""
        return self.state("beta1")

    @property
    def beta1_variance_rad2(self) -> np.ndarray:
        """The estimate's own variance of beta1 (N,) rad^2 (its covariance's diagonal entry)."""
        return self.covariance_diag[:, self.state_names.index("beta1")]

    def state(self, name: str) -> np.ndarray:
        return self.states[:, self.state_names.index(name)]


def _as_rows(name: str, value: Any, B: int, N: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == N:
        return np.broadcast_to(arr, (B, N))
    if arr.ndim == 2 and arr.shape == (B, N):
        return arr
    raise EstimationError(f"channel {name!r} has shape {arr.shape}, expected ({N},) or ({B}, {N})",
                          hint="pass arrays aligned to time_s (one row per variant in a batch)")


def _prepare(time_s, channels: Mapping[str, Any], B: int, layout: ModelLayout):
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise EstimationError(f"time_s must be a 1-D array with samples, found shape {t.shape}")
    if not np.all(np.isfinite(t)) or (t.size > 1 and np.any(np.diff(t) <= 0)):
        raise EstimationError("time_s must be finite and strictly increasing",
                              hint="align the log on a uniform grid before running an observer")
    N = t.size
    for req in (SPEED_CHANNEL, STEER_CHANNEL):
        if req not in channels:
            raise EstimationError(f"required channel {req!r} missing from the observer input",
                                  hint="map it in sideslip.toml [channels]")
    speed = _as_rows(SPEED_CHANNEL, channels[SPEED_CHANNEL], B, N)
    steer = _as_rows(STEER_CHANNEL, channels[STEER_CHANNEL], B, N)
    z = np.empty((B, N, layout.nz))
    present = []
    for j, name in enumerate(layout.measurement_channels):
        if name in channels and channels[name] is not None:
            z[:, :, j] = _as_rows(name, channels[name], B, N)
            present.append(name)
        else:
            z[:, :, j] = np.nan
    if not present:
        raise EstimationError("no measurement channel for the observer",
                              hint=f"give at least one of {', '.join(layout.measurement_channels)}")
    slips = np.zeros((B, N, layout.nf))
    for j, name in enumerate(layout.slip_channels):
        if name in channels and channels[name] is not None:
            s = _as_rows(name, channels[name], B, N)
            # (a row shared by every variant is cleaned once)
            s = s[:1] if _shared_rows(s) else s
            slips[:, :, j] = np.where(np.abs(s) <= MAX_ABS_SLIP, s, 0.0)     # NaN and beyond: 0
    return t, speed, steer, z, slips, present


def _implausible_slips(channels: Mapping[str, Any], B: int, N: int, layout: ModelLayout) -> np.ndarray:
    """(B,) samples of the slip channels that are finite but beyond MAX_ABS_SLIP (taken as 0)."""
    count = np.zeros(B, dtype=np.int64)
    for name in layout.slip_channels:
        if name in channels and channels[name] is not None:
            s = np.broadcast_to(np.asarray(channels[name], dtype=float), (B, N))
            count += (np.isfinite(s) & (np.abs(s) > MAX_ABS_SLIP)).sum(axis=1)
    return count


def _negative_speed_note(speed: np.ndarray, min_speed_m_s: float) -> str:
    """'': the speed is not mostly negative; else a note that it is (an inverted source, or reversing)."""
    finite = np.asarray(speed, dtype=float)[np.isfinite(speed)]
    if finite.size == 0 or not np.median(finite) <= -min_speed_m_s:
        return ""
    return (f"; the speed is negative (median {np.median(finite):.3g} m/s): an inverted source (check invert for "
            "speed in sideslip.toml), or a reversing run, which the observers do not estimate")


def _shared_rows(a: np.ndarray) -> bool:
    """Whether the (B, ...) array ``a`` is one row seen by every variant (a broadcast view)."""
    return a.shape[0] > 1 and a.strides[0] == 0


def _substeps(obs: Observer, speed: np.ndarray, held: np.ndarray, dt: np.ndarray, min_speed: float) -> np.ndarray:
    """Sub-steps per variant and step (B, N) from the spectral radius of each variant's A(u),
    tabulated on a fixed speed grid from min_speed up (each variant its own and the grid independent
    of the other variants' data, so a batch member runs exactly as it would alone)."""
    B, N = speed.shape
    if _shared_rows(speed) and _shared_rows(held):
        speed, held = speed[:1], held[:1]      # one row seen by every variant: looked up once
    ok = ~held
    if not ok.any():
        return np.ones((B, N), dtype=int)
    hi = float(speed[ok].max())
    grid = np.geomspace(min_speed, max(SPEED_GRID_TOP_M_S, hi), 24)
    # rho falls with speed: take it at the next lower grid speed (conservative)
    u_step = np.where(ok, speed, hi)
    idx = np.clip(np.searchsorted(grid, u_step, side="right") - 1, 0, len(grid) - 1)   # (B or 1, N)
    # tabulated at the grid speeds the log reaches only (the grid itself stays fixed)
    used = np.flatnonzero(np.bincount(idx.ravel(), minlength=len(grid)))
    column = np.zeros(len(grid), dtype=int)
    column[used] = np.arange(used.size)
    rho = spectral_radius_table(obs.model.arrays, obs.model.tyres, grid[used])      # (B, used)
    r = np.take_along_axis(rho, np.broadcast_to(column[idx], (B, N)), axis=1) * obs.stiffness_margin
    dt_full = np.concatenate([[dt[0] if dt.size else 0.0], dt])
    return np.maximum(1, np.ceil(r * dt_full / RK4_STABLE_STEP)).astype(int)


SPEED_RATE_WINDOW_S = 0.2   # moving average of the speed derivative for the u' beta terms


def _speed_rate(t: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """du/dt (B, N) m/s^2: central differences of the speed, averaged over SPEED_RATE_WINDOW_S;
    0 where the speed is missing."""
    u = np.where(np.abs(speed) <= MAX_SPEED_M_S, speed, np.nan)
    if t.size < 3:
        return np.zeros_like(speed)
    rate = np.gradient(u, t, axis=1)
    rate = np.where(np.isfinite(rate), rate, 0.0)
    width = max(1, int(round(SPEED_RATE_WINDOW_S / float(np.median(np.diff(t))))))
    if width > 1:
        kernel = np.ones(width) / width
        rate = np.stack([np.convolve(r, kernel, mode="same") for r in rate])
    return rate


def _reset_diverged(obs: Observer, x, P, active):
    """A variant whose x or P stopped being finite restarts from x0, P0 (counted as a reset)."""
    if np.isfinite(x.sum() + P.sum()):          # one cheap test for the usual case
        return x, P
    ok = np.isfinite(x).all(axis=-1) & np.isfinite(P).all(axis=(-1, -2))
    if ok.all():
        return x, P
    obs.counts["resets"] += ~ok & active
    return np.where(ok[:, None], x, obs.x0), np.where(ok[:, None, None], P, obs.P0)


def run_observer_batch(name: str, vehicles: Sequence[Vehicle], tuning: Tuning | ResolvedTuning, time_s, channels: Mapping[str, Any],
                       *, min_speed_m_s: float = 2.0, engine: str = "auto") -> list[ObserverRun]:
    """The same observer over B vehicle variants (or B logs of equal length) in one vectorised pass.

    ``channels`` arrays are (N,) (shared by every variant) or (B, N) (one row per variant). The
    variants share one layout. Raises :class:`filters.errors.ObserverUnavailable` for an observer the
    vehicle cannot have (the fukf without [tyre]).
    """
    started = time.perf_counter()
    if name not in OBSERVERS:
        raise UsageError(f"unknown observer {name!r}", hint=f"choose from {', '.join(OBSERVERS)}")
    vehicles = list(vehicles)
    if not vehicles:
        raise UsageError("run_observer_batch needs at least one vehicle")
    obs = Observer(name, vehicles, tuning)
    runs, _ = run_filter(obs, time_s, channels, min_speed_m_s=min_speed_m_s, started=started, engine=engine)
    return runs


def _compiled_steps(obs: Observer, engine: str, full_covariance: bool):
    """The compiled kernels bound to ``obs``, or None where the numpy code runs (see filters.compiled)."""
    if engine not in ENGINES:
        raise UsageError(f"unknown engine {engine!r}", hint=f"choose from {', '.join(ENGINES)}")
    if engine == "numpy":
        return None
    if numba_version() is None:
        if engine == "compiled":
            raise UsageError("engine 'compiled' needs numba, which does not import here",
                             hint="pip install numba, or use engine 'auto' or 'numpy'")
        return None
    from filters.compiled.engine import CompiledSteps, supports

    if full_covariance or not supports(obs):
        if engine == "compiled":
            raise UsageError(f"the compiled kernels do not implement this {obs.name} set-up"
                             + (" with the full covariance" if full_covariance else ""),
                             hint="use engine 'auto' or 'numpy'")
        return None
    return CompiledSteps(obs)


def run_filter(obs: Observer, time_s, channels: Mapping[str, Any], *, min_speed_m_s: float = 2.0,
               full_covariance: bool = False, started: float | None = None, engine: str = "auto",
               on_predict: Callable[..., None] | None = None):
    """Run a bound :class:`Observer` over aligned arrays (the step rule of the module docstring).

    ``engine``: "auto" (numba kernels for the usual steps where available), "numpy" or "compiled"
    (``filters.compiled``). Returns (runs, P) with P (B, N, n, n) the covariance after each sample
    if ``full_covariance`` (always the numpy code).

    ``on_predict`` (the smoother's recorder, filters.smoothing; implies the numpy code): called
    after every predict into step k as ``on_predict(k, x_prev, P_prev, x_pred, P_pred, terms,
    delta, slips, dt, substeps, mask)`` with the filtered (x, P) it started from, the predicted
    (x, P) the update then used, the inputs of that predict and ``mask`` (B,) the variants it applied to.
    """
    started = time.perf_counter() if started is None else started
    if not (math.isfinite(min_speed_m_s) and min_speed_m_s > 0):
        raise UsageError(f"min_speed_m_s must be > 0, found {min_speed_m_s}",
                         hint="the model's 1/u terms need a positive minimum speed")
    compiled = _compiled_steps(obs, engine, full_covariance or on_predict is not None)
    engine_used = "numpy" if compiled is None else f"numba {numba_version()}"
    engine_note = None
    B = obs.model.batch
    name = obs.name
    layout = obs.layout
    t, speed, steer, z, slips, present = _prepare(time_s, channels, B, layout)
    N = t.size
    # (B, N); inputs shared by every variant are tested once
    rows = slice(0, 1) if _shared_rows(speed) and _shared_rows(steer) else slice(None)
    u_r, d_r = speed[rows], steer[rows]
    in_domain = (np.abs(u_r) <= MAX_SPEED_M_S) & (np.abs(d_r) <= MAX_STEER_RAD)      # False where NaN
    held = np.broadcast_to(~(in_domain & (u_r >= min_speed_m_s)), (B, N))
    beyond = (np.isfinite(u_r) & (np.abs(u_r) > MAX_SPEED_M_S)) | (np.isfinite(d_r) & (np.abs(d_r) > MAX_STEER_RAD))
    implausible = np.broadcast_to(beyond.sum(axis=1), (B,)) + _implausible_slips(channels, B, N, layout)
    if held.all():
        negative = _negative_speed_note(u_r, min_speed_m_s)
        raise EstimationError(f"no sample with speed >= {min_speed_m_s} m/s and a finite steer angle" + negative,
                              hint=None if negative else "lower min_speed in sideslip.toml or check the speed channel's unit")
    n = obs.model.n
    dt = np.diff(t)
    subs = _substeps(obs, speed, held, dt, min_speed_m_s)
    safe_speed = np.where(held, np.clip(np.nan_to_num(speed, nan=min_speed_m_s), min_speed_m_s, MAX_SPEED_M_S), speed)
    safe_steer = np.where(np.abs(steer) <= MAX_STEER_RAD, steer, 0.0)
    present_z = np.isfinite(z)

    states = np.empty((B, N, n))
    cov = np.empty((B, N, n))
    P_all = np.empty((B, N, n, n)) if full_covariance else None
    nis_out = np.full((B, N), np.nan)
    x, P = obs.x0.copy(), obs.P0.copy()
    started_filter = np.zeros(B, dtype=bool)     # has a sample been filtered yet
    rate = _speed_rate(t, speed) if obs.tuning.speed_rate_terms else None
    # inputs are known in advance: the speed-dependent matrices are evaluated for blocks of steps
    dt_next = np.concatenate([dt, [dt[-1] if dt.size else 0.0]])           # step k -> k+1
    subs_next = np.concatenate([subs[:, 1:], np.ones((B, 1), dtype=int)], axis=1)
    # per-step flags as Python lists and per-step slices up front: the loop body is mostly numpy
    # calls on tiny arrays, so every call saved counts
    act = ~held
    all_act = act.all(axis=0).tolist()
    any_act = act.any(axis=0).tolist()
    masks = present_z & act[:, :, None]
    # (contiguous copies for the numpy loop; with the kernels few steps use them: views will do)
    per_step = np.ascontiguousarray if compiled is None else np.asarray
    steer_t = per_step(safe_steer.T)             # (N, B)
    slips_t = per_step(np.moveaxis(slips, 1, 0))  # (N, B, nf)
    z_t = per_step(np.moveaxis(z, 1, 0))          # (N, B, nz)
    masks_t = per_step(np.moveaxis(masks, 1, 0))
    subs_t = per_step(subs.T)
    act_t = per_step(act.T)
    all_started = False
    # usual steps (every variant filtered at k-1 and k) end before the next index in `breaks`
    breaks = np.append(np.flatnonzero(~(act.all(axis=0)[1:] & act.all(axis=0)[:-1])) + 1, N)
    if compiled is not None:
        compiled.bind_data(safe_speed, safe_steer, slips, z, masks, dt, subs, rate, states, cov, nis_out)
    blk = {"lo": 0, "stop": 0, "terms": None}

    def terms_at(k: int, with_previous: bool = True):
        """Model terms of step k from the current block, evaluating a new block when k (and, with
        ``with_previous``, k-1) is not in it; blocks start one step early so that the predict into
        k finds the terms of k-1."""
        first = k - 1 if with_previous and k > 0 else k
        if not (blk["lo"] <= first and k < blk["stop"]):
            # the kernels that solve their own terms leave only the odd step to numpy: short blocks
            steps = BLOCK_STEPS if compiled is None or compiled.needs_terms else BLOCK_STEPS_ODD
            lo, stop = max(0, k - 1), min(N, k + steps)
            block = obs.model.terms_block(safe_speed[:, lo:stop], None if rate is None else rate[:, lo:stop])
            obs.prepare_block(block, dt_next[lo:stop], subs_next[:, lo:stop])
            blk.update(lo=lo, stop=stop, terms=block)
            if compiled is not None and compiled.needs_terms:
                compiled.bind_block(block, lo)
        return blk["terms"].step(k - blk["lo"])

    k = 0
    while k < N:
        usual = all_act[k] and all_started and all_act[k - 1]
        if compiled is not None and usual:
            end = int(breaks[np.searchsorted(breaks, k, side="right")])
            if compiled.needs_terms:
                terms_at(k)
                end = min(end, blk["stop"])
            try:
                x, P, k_next = compiled.run(k, end, x, P)
            except Exception as exc:     # a fault of ours in the kernels must not cost the log:
                # the state is as before the call, the numpy reference carries on from step k
                engine_note = f"numpy from step {k}: the compiled kernels failed ({type(exc).__name__}: {exc})"
                compiled, k_next = None, k
            if k_next > k:
                k = k_next
                continue
            # the kernels stopped before k: the numpy code below runs it (repair or reset)
        if usual:
            # the usual step: every variant filtered now and at k-1
            active = act_t[k]
            terms_k = terms_at(k)
            x_prev, P_prev, terms_p = x, P, terms_at(k - 1, False)
            x, P = obs.predict(x, P, terms_p, steer_t[k - 1], slips_t[k - 1], float(dt[k - 1]), subs_t[k], active)
            if on_predict is not None:
                on_predict(k, x_prev, P_prev, x, P, terms_p, steer_t[k - 1], slips_t[k - 1], float(dt[k - 1]),
                           subs_t[k], active)
            xu, Pu, nis = obs.update(x, P, terms_k, steer_t[k], slips_t[k], z_t[k], masks_t[k], active)
            x, P = _reset_diverged(obs, xu, Pu, active)
            nis_out[:, k] = nis
        elif any_act[k]:
            active = act_t[k]
            u_k, d_k, s_k = safe_speed[:, k], steer_t[k], slips_t[k]
            terms_k = terms_at(k)
            predict = active & started_filter
            if predict.any():
                prev_ok = act_t[k - 1]
                if prev_ok.all():
                    terms_p, d_p, s_p = terms_at(k - 1, False), steer_t[k - 1], slips_t[k - 1]
                else:
                    # re-entry: inputs of k for the variants whose k-1 was held
                    u_p = np.where(prev_ok, safe_speed[:, k - 1], u_k)
                    terms_p = obs.model.terms(u_p, None if rate is None else np.where(prev_ok, rate[:, k - 1], rate[:, k]))
                    d_p = np.where(prev_ok, steer_t[k - 1], d_k)
                    s_p = np.where(prev_ok[:, None], slips_t[k - 1], s_k)
                xp, Pp = obs.predict(x, P, terms_p, d_p, s_p, float(dt[k - 1]), subs_t[k], predict)
                if on_predict is not None:
                    on_predict(k, x, P, xp, Pp, terms_p, d_p, s_p, float(dt[k - 1]), subs_t[k], predict)
                if predict.all():
                    x, P = xp, Pp
                else:
                    x = np.where(predict[:, None], xp, x)
                    P = np.where(predict[:, None, None], Pp, P)
            x, P = _reset_diverged(obs, x, P, active)
            xu, Pu, nis = obs.update(x, P, terms_k, d_k, s_k, z_t[k], masks_t[k], active)
            xu, Pu = _reset_diverged(obs, xu, Pu, active)
            if all_act[k]:
                x, P = xu, Pu
                nis_out[:, k] = nis
            else:
                x = np.where(active[:, None], xu, x)
                P = np.where(active[:, None, None], Pu, P)
                nis_out[:, k] = np.where(active, nis, np.nan)
            started_filter |= active
            all_started = bool(started_filter.all())
        states[:, k] = x
        cov[:, k] = np.diagonal(P, axis1=-2, axis2=-1)
        if P_all is not None:
            P_all[:, k] = P
        k += 1
    elapsed = time.perf_counter() - started

    runs = []
    # (B, m): filtered steps without the row (masks: present and filtered)
    held_n, subs_max = held.sum(axis=1).tolist(), subs.max(axis=1).tolist()
    # (einsum over the bytes: the count along the time axis of a (B, N, m) mask at 2.5x the speed)
    present_n = np.einsum("bkj->bj", masks.view(np.uint8), dtype=np.int64)
    missing = ((N - np.asarray(held_n))[:, None] - present_n).tolist()
    nis_n = (~np.isnan(nis_out)).sum(axis=1)                               # np.nanmean per variant
    nis_mean = (np.nansum(nis_out, axis=1) / np.maximum(nis_n, 1)).tolist()
    nis_any = np.isfinite(nis_out).any(axis=1).tolist()
    for b in range(B):
        skipped = dict(zip(layout.measurement_channels, missing[b]))
        nis_b = nis_out[b]
        diagnostics = {
            "covariance_repairs": int(obs.counts["covariance_repairs"][b]),
            "held_samples": held_n[b],
            "skipped_measurements": int(sum(skipped.values())),
            "skipped_by_channel": skipped,
            "channels_used": list(present),
            "eigenvalue_caps": int(obs.counts["eigenvalue_caps"][b]),
            "friction_clamps": int(obs.counts["friction_clamps"][b]),
            "stiffness_clamps": int(obs.counts["stiffness_clamps"][b]),
            "resets": int(obs.counts["resets"][b]),
            "gated_measurements": int(obs.counts["gated_measurements"][b]),
            "implausible_inputs": int(implausible[b]),
            "steps": N - held_n[b],
            "substeps_max": subs_max[b],
            "nis_mean": nis_mean[b] if nis_any[b] else None,
            "elapsed_s": elapsed / B,
            "min_speed_m_s": float(min_speed_m_s),
            "batch_size": B,
            "engine": engine_used if engine_note is None else f"{engine_used}, then {engine_note}",
        }
        runs.append(ObserverRun(name, t.copy(), obs.state_names, states[b], cov[b], held[b].copy(), nis_b, diagnostics))
    return runs, P_all


def run_observer(name: str, vehicle: Vehicle, tuning: Tuning | ResolvedTuning, time_s, channels: Mapping[str, Any],
                 *, min_speed_m_s: float = 2.0, engine: str = "auto") -> ObserverRun:
    """Run one observer over one aligned log (see the module docstring for the step rule).

    ``engine``: "auto" | "numpy" | "compiled" (``filters.compiled``; same results to rounding).
    """
    return run_observer_batch(name, [vehicle], tuning, time_s, channels, min_speed_m_s=min_speed_m_s, engine=engine)[0]
