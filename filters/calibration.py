"""Calibration: fit the adaptive groups' nominal cornering stiffness and each observer's Q scales
to logs with a reference sideslip (INS or measured), cross-validated, on any vehicle layout. Arrays in, fit out (numpy/scipy and filters only).

Objective: least squares over the samples that count for the RMS (``valid``) of the fitting
folds; the held-out folds are never fitted. What is fitted, as log-scale factors of the starting
values:

1. **vehicle** (inner model: the ``kf``): one factor per adaptive group's nominal stiffness
   (``filters.calibration_groups``). The KF is the observer whose sideslip depends on the nominal
   stiffness directly (the adaptive observers estimate dC and so partly hide it; on linear-range
   logs their RMS is nearly flat in C0 and its minimum is not at the true value), and it is the
   cheapest. Every following unit's measurement channels (trailers, dollies) are withheld from
   it, and the residuals are the first unit's sideslip error against the reference (rad) and, per
   following unit, the KF's yaw rate of that unit against its withheld gyro (rad/s), each kind
   divided by its RMS at the start: the first unit's sideslip alone barely depends on a trailer's
   stiffness, the trailer's yaw rate predicted from the tractor's motion does. A single unit (a
   car, a rigid truck) has the sideslip residual only. Bounds: [1/3, 3] x start.
2. **tuning**, per observer asked for, with that fit's vehicle, on the tractor sideslip error
   against the INS (rad) with every channel the observer uses: one factor per state kind of Q
   (:data:`Q_KINDS`: roll, sideslip, yaw, stiffness, friction; the vehicle states' kinds from the
   layout, ``ModelLayout.state_kinds``). Bounds: [1e-3, 1e3] x start.

R is not searched: it is the sensor noise estimated from the logs themselves (``filters.noise``,
the 10-30 Hz content), pooled over the logs (median per channel) and used throughout. Searching R
with Q would be degenerate: scaling Q and R together leaves the estimate unchanged, so the Q
scales with R fixed span what R and Q together can do.

Optimiser: Levenberg-Marquardt on the log factors with forward-difference Jacobians, every fit
(each cross-validation fold and the final fit on all data) in lockstep, so that one observer pass
over a log runs every variant of every fit at once (``filters.driver.run_filter`` on B vehicles,
with per-variant Q). An iteration is two passes: the current point and one step along each factor
(P + 1 variants per fit), then three damped Gauss-Newton steps (3 variants per fit; Marquardt's
damping plus a small ridge, RIDGE, so that a factor the logs barely see stays near its start);
the best point seen is kept. When no step descends, that fit's damping rises 100-fold for the next
iteration. A fixed budget of iterations per stage; a fit stops early when an accepted step
improves its objective by less than ``tol`` (relative), or when its damping passes MAX_BOOST.

Uncertainty: from the curvature of the objective at the final fit, sigma^2 (J^T J)^-1 with sigma^2
= SSR / (n - P) and n the effective number of independent samples (n (1 - rho) / (1 + rho), rho the
lag-one autocorrelation of the residuals: 100 Hz residuals are far from independent), and the
spread of the fitted values across the folds; both on the log factor (a relative uncertainty).

Cross-validation: by log when there are at least two logs (round-robin into ``folds`` folds, at
most one per log), or by contiguous time blocks with equal numbers of counted samples within one
log; or ("last") one fold that fits the first part of each log and holds out the rest (the last
``holdout`` fraction of its counted samples), as a calibration is judged: fitted on a drive's
first half, scored on its second. The observer runs over each whole log (its state is
continuous); only which samples enter the objective changes. Every counted sample is held out
exactly once (with "last": every sample of the last part), so the held-out RMS "before" (start
vehicle and tuning) and "after" (each fold's own fit) cover the same samples.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from filters.calibration_groups import group_stiffness, scaled_vehicle, stiffness_groups
from filters.errors import EstimationError, UsageError
from filters.layout import MEASUREMENT_CHANNELS, SENSOR_KINDS, ModelLayout
from filters.noise import noise_variance
from filters.reference import wrap_angle_rad
from filters.tuning import ObserverTuning, Tuning
from filters.tyres import ADAPTIVE_STATES, FRICTION_STATES
from filters.vehicle import Vehicle

# Q entries grouped by what they stand for; one scale factor per kind present in an observer. The
# vehicle states' kinds come from the layout (ModelLayout.state_kinds: phi, phi_dot, beta, r of
# every unit), the extra states' from the observer: dC_<group> (adaptive) and the fukf's friction.
Q_KINDS = ("roll", "sideslip", "yaw", "stiffness", "friction")
LAYOUT_KIND_TO_Q_KIND = {"phi": "roll", "phi_dot": "roll", "beta": "sideslip", "r": "yaw"}
# a state's kind by its name (a tuning file's vectors and named entries: phi3_dot, beta2, dC_drive)
_NAME_KIND = (("roll", re.compile(r"phi\d(_dot)?")), ("sideslip", re.compile(r"beta\d")),
              ("yaw", re.compile(r"r\d")), ("stiffness", re.compile(r"dC_[0-9a-z_]+")))
STIFFNESS_BOUNDS = (1.0 / 3.0, 3.0)      # factor on the starting nominal stiffness
Q_BOUNDS = (1e-3, 1e3)                   # factor on the starting Q of a kind
STIFFNESS_STEP = 0.03                    # finite-difference step, log factor
Q_STEP = 0.3
DAMPING = np.array([1e-3, 1e-1, 1.0])    # Levenberg-Marquardt lambda, relative to diag(J^T J)
BOOST_ON_FAILURE = 100.0                 # after an iteration whose steps all failed to descend
MAX_BOOST = 1e6
# a ridge of this fraction of the largest diag(J^T J) on every factor: a factor the logs barely
# see (a flat direction) stays near its start instead of taking a large step for nothing
RIDGE = 1e-3
INNER_OBSERVER = "kf"
# a stiffness whose relative uncertainty from the curvature is this or more is not determined by the
# logs (the objective is flat along it, e.g. a trailer without a yaw-rate gyro, or very short logs):
# it keeps its start value in every fit instead of a value it barely moves the residual for (x2.6 on
# the trailer of three 0.5 s simulated runs, "+-184 %")
UNDETERMINED_REL_SIGMA = 0.5
# lateral excitation: a log whose first unit never turns (straight-line driving) holds nothing on
# the cornering stiffness, and a fit to it is a fit to the sensors' noise (a "determined" stiffness
# x2.6 off on two straight simulated runs). Measured as the peak over the counted samples of the
# first unit's centripetal acceleration u r, its median over EXCITATION_WINDOW_S (the gyro's noise
# and spikes left out: ~0.03 m/s^2 on a straight simulated run, 0.45 m/s^2 on a gentle 3 m lane
# change at 40 km/h on ice, 1.5-2 m/s^2 on a 70-80 km/h lane change).
MIN_LATERAL_ACCELERATION_M_S2 = 0.2
EXCITATION_WINDOW_S = 0.5


class NothingToFit(EstimationError):
    """The logs hold no information on what calibrate fits (no cornering): nothing is fitted (exit 1)."""


def following_units(layout: ModelLayout):
    """The units behind the first (trailers, dollies): their sensors are withheld from the inner KF
    in stage 1, so that its yaw rate of each is the model's and that unit's gyro tests it (the first
    unit's sideslip alone hardly depends on a trailer's stiffness). None for a single unit."""
    return layout.units[1:]


def withheld_channels(layout: ModelLayout) -> tuple[str, ...]:
    """Every measurement channel of the following units (``following_units``)."""
    return tuple(f"{u.prefix}_{k}" for u in following_units(layout) for k in SENSOR_KINDS)


@dataclass(frozen=True)
class CalibrationLog:
    """One log made ready for the observers. Shapes (N,); ``channels`` canonical (speed, steer,
    measurements, slips; SI/ISO, NaN = missing); ``beta_ref_rad`` the INS reference; ``valid`` the
    samples that count for the RMS."""

    name: str
    time_s: np.ndarray
    channels: Mapping[str, np.ndarray]
    beta_ref_rad: np.ndarray
    valid: np.ndarray
    min_speed_m_s: float = 2.0


@dataclass(frozen=True)
class Folds:
    """``held_out[f][i]`` (N_i,) bool: the counted samples of log i that fold f holds out."""

    kind: str                              # "logs" | "time blocks" | "last part"
    held_out: tuple[tuple[np.ndarray, ...], ...]
    description: tuple[str, ...]           # per fold, what it holds out

    @property
    def count(self) -> int:
        return len(self.held_out)


@dataclass
class FittedValue:
    name: str
    start: float
    value: float
    factor: float
    rel_sigma_curvature: float             # of the factor, from the objective's curvature (inf: flat)
    rel_sigma_folds: float                 # spread of the folds' factors (log), nan with one fold
    fold_values: list[float]
    unit: str
    # a stiffness the logs do not determine (rel_sigma_curvature >= UNDETERMINED_REL_SIGMA) keeps its
    # start value in every fit: value/factor are then the start, fitted_factor what the fit found
    kept_start: bool = False
    fitted_factor: float | None = None


@dataclass
class CalibrationResult:
    vehicle: Vehicle                       # start vehicle with the fitted stiffnesses
    tuning: Tuning                         # start tuning with pooled R and fitted Q scales
    stiffness: list[FittedValue]
    q_scales: dict[str, list[FittedValue]]  # observer -> per state kind
    noise: dict[str, Any]                  # R per channel: pooled value, per-log values
    folds: Folds
    held_out_rms_deg: dict[str, dict[str, float]]   # observer -> {"start": .., "fitted": .., "samples": ..}
    training_rms_deg: dict[str, dict[str, float]]
    passes: int
    variant_runs: int
    notes: list[str] = field(default_factory=list)

    def worse_observers(self) -> list[str]:
        """Observers whose held-out RMS after the fit is above the start's (or not finite)."""
        out = []
        for name, rms in self.held_out_rms_deg.items():
            if not (math.isfinite(rms["fitted"]) and rms["fitted"] <= rms["start"]):
                out.append(name)
        return out


def lateral_excitation_m_s2(log: CalibrationLog, layout: ModelLayout) -> float:
    """Peak |u r| (m/s^2) of the first unit over ``log``'s counted samples, u the speed and r the
    first unit's yaw rate, as the median over EXCITATION_WINDOW_S around each sample (missing
    samples skipped; a median, so that a single spike of a gyro is no turn), evaluated every
    tenth of a window; 0.0 without a yaw rate or a counted sample."""
    import warnings

    rate = log.channels.get(f"{layout.units[0].prefix}_yaw_rate")
    speed = log.channels.get("speed")
    valid = np.asarray(log.valid, bool)
    if rate is None or speed is None or not valid.any():
        return 0.0
    t = np.asarray(log.time_s, float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    half = max(0, int(round(0.5 * EXCITATION_WINDOW_S / dt)))
    a = np.asarray(speed, float) * np.asarray(rate, float)
    padded = np.concatenate([np.full(half, np.nan), a, np.full(half, np.nan)])
    centres = np.arange(0, a.size, max(1, (2 * half + 1) // 10))
    centres = centres[valid[centres]]
    if centres.size == 0:
        return 0.0
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)[centres]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # a window of missing samples only: NaN
        level = np.abs(np.nanmedian(windows, axis=1))
    level = level[np.isfinite(level)]
    return float(level.max()) if level.size else 0.0


# ---- folds -------------------------------------------------------------------------------------
def make_folds(logs: Sequence[CalibrationLog], folds: int = 3, by: str = "auto", holdout: float = 0.5) -> Folds:
    """Cross-validation folds: by log (``by`` "logs", or "auto" with two logs or more), by
    contiguous time blocks of equal numbers of counted samples within each log ("time"), or one
    fold holding out the last ``holdout`` fraction of each log's counted samples ("last": the first
    part fits, the last part scores, as a calibration is judged on a later drive; ``folds`` unused)."""
    if by not in ("auto", "logs", "time", "last"):
        raise UsageError(f"cross-validation by {by!r}?", hint="choose auto, logs, time or last")
    if by == "last":
        if not 0.0 < holdout < 1.0:
            raise UsageError(f"--holdout must be a fraction between 0 and 1, found {holdout}",
                             hint="0.5: the first half fits, the second half scores")
        masks, spans = [], []
        for log in logs:
            valid = np.asarray(log.valid, bool)
            n = int(valid.sum())
            first_held = int(round((1.0 - holdout) * n))
            if first_held < 10 or n - first_held < 10:
                raise UsageError(f"{log.name}: {n} counted samples are too few to hold out the last {holdout:.0%}",
                                 hint="give a longer log, or another --holdout")
            rank = np.cumsum(valid) - 1
            mask = valid & (rank >= first_held)
            masks.append(mask)
            t = np.asarray(log.time_s)[mask]
            spans.append(f"{log.name} {t[0]:.1f}-{t[-1]:.1f} s")
        return Folds("last part", (tuple(masks),), ("; ".join(spans),))
    if folds < 2:
        raise UsageError(f"--folds must be at least 2, found {folds}", hint="cross-validation needs a held-out part")
    counted = [int(np.count_nonzero(log.valid)) for log in logs]
    if by == "auto":
        by = "logs" if len(logs) >= 2 else "time"
    if by == "logs":
        if len(logs) < 2:
            raise UsageError("cross-validation by log needs at least two logs", hint="use --cv time for one log")
        k = min(folds, len(logs))
        held = []
        desc = []
        for f in range(k):
            members = [i for i in range(len(logs)) if i % k == f]
            held.append(tuple(np.asarray(log.valid, bool) & (i in members) for i, log in enumerate(logs)))
            desc.append("logs " + ", ".join(logs[i].name for i in members))
        return Folds("logs", tuple(held), tuple(desc))
    for log, n in zip(logs, counted):
        if n < 10 * folds:
            raise UsageError(f"{log.name}: {n} counted samples are too few for {folds} time blocks",
                             hint="give a longer log, or fewer --folds")
    held, desc = [], []
    for f in range(folds):
        masks, spans = [], []
        for log in logs:
            valid = np.asarray(log.valid, bool)
            rank = np.cumsum(valid) - 1                        # index among the counted samples
            n = int(valid.sum())
            lo, hi = (f * n) // folds, ((f + 1) * n) // folds
            mask = valid & (rank >= lo) & (rank < hi)
            masks.append(mask)
            t = np.asarray(log.time_s)[mask]
            spans.append(f"{log.name} {t[0]:.1f}-{t[-1]:.1f} s")
        held.append(tuple(masks))
        desc.append("; ".join(spans))
    return Folds("time blocks", tuple(held), tuple(desc))


# ---- R from the data ---------------------------------------------------------------------------
def pooled_noise(logs: Sequence[CalibrationLog], tuning: Tuning,
                 vehicle: Vehicle | None = None) -> tuple[Tuning, dict[str, Any]]:
    """``tuning`` with every measurement channel of ``vehicle``'s layout (the paper vehicle's six
    without one) taking as R the median over the logs of its estimated noise variance
    (``filters.noise``); a channel no log can estimate keeps its R. Channels beyond the paper's
    six (trailer2_*) go into ``r_named``."""
    r = list(tuning.r)
    r_named = dict(tuning.r_named)
    report: dict[str, Any] = {}
    channels = MEASUREMENT_CHANNELS if vehicle is None else vehicle.layout.measurement_channels
    for name in channels:
        per_log = {}
        for log in logs:
            if name in log.channels:
                t = np.asarray(log.time_s)
                rate = float(1.0 / np.median(np.diff(t))) if t.size > 1 else 100.0
                est = noise_variance(np.asarray(log.channels[name], float), rate)
                if est is not None:
                    per_log[log.name] = est.variance
        j = MEASUREMENT_CHANNELS.index(name) if name in MEASUREMENT_CHANNELS else None
        if per_log:
            value = float(np.median(list(per_log.values())))
            if j is None:
                r_named[name] = value
            else:
                r[j] = value
            report[name] = {"variance": value, "source": "median of the logs' noise estimates (filters.noise)",
                            "per_log": per_log}
        else:
            value = r[j] if j is not None else r_named.get(name)
            report[name] = {"variance": value, "source": "start tuning (no log gives an estimate)", "per_log": {}}
    return replace(tuning, r=tuple(r), r_named=r_named, r_auto=()), report


# ---- evaluation --------------------------------------------------------------------------------
def kind_of_name(state: str) -> str:
    """The Q kind (:data:`Q_KINDS`) of a state by its name: phi1, phi2_dot -> roll; beta3 ->
    sideslip; r2 -> yaw; dC_<group> -> stiffness; mu0, mu_ratio, vf -> friction."""
    if state in FRICTION_STATES:
        return "friction"
    for kind, pattern in _NAME_KIND:
        if pattern.fullmatch(state):
            return kind
    raise UsageError(f"state {state!r} has no Q kind", hint="report it: filters/calibration.py knows the state names")


def observer_state_kinds(observer: str, vehicle: Vehicle) -> tuple[str, ...]:
    """Q kind of every state of ``observer`` on ``vehicle``, in the observer's state order: the
    layout's states (``ModelLayout.state_kinds``), then the observer's extra states."""
    from filters.tuning import observer_extra_states

    vehicle_kinds = tuple(LAYOUT_KIND_TO_Q_KIND[k] for k in vehicle.layout.state_kinds)
    return vehicle_kinds + tuple(kind_of_name(s) for s in observer_extra_states(observer, vehicle))


def q_kinds(observer: str, vehicle: Vehicle) -> tuple[str, ...]:
    """The state kinds of ``observer``'s Q on ``vehicle``'s layout (the kinds with at least one
    state), in :data:`Q_KINDS` order: a planar car has no roll."""
    present = set(observer_state_kinds(observer, vehicle))
    return tuple(k for k in Q_KINDS if k in present)


def _q_factor_rows(state_kinds: Sequence[str], kinds: Sequence[str], factors: np.ndarray) -> np.ndarray:
    """(B, n) multipliers of Q's diagonal from (B, len(kinds)) per-kind factors; ``state_kinds``
    (n,) the kind of each state."""
    out = np.ones((factors.shape[0], len(state_kinds)))
    for j, kind in enumerate(kinds):
        for i, s in enumerate(state_kinds):
            if s == kind:
                out[:, i] = factors[:, j]
    return out


PACK_CELLS = 4_000_000     # rows x samples of one packed observer run (memory: ~8 bytes x channels each)


def run_variants(observer: str, vehicles: Sequence[Vehicle], tuning: Tuning, logs: Sequence[CalibrationLog],
                 q_factors: np.ndarray | None = None, kinds: Sequence[str] = (), engine: str = "auto",
                 withhold_trailer: bool = False) -> list[np.ndarray]:
    """Sideslip error (B, N_i) rad of ``observer`` over each log for B vehicle variants, each with
    its Q scaled per kind by ``q_factors`` (B, len(kinds)) (None: the tuning's Q). NaN where a
    variant failed numerically.

    The logs of one sample interval are packed into one batched run (rows: log-major, B per log),
    each padded to the longest with missing speed, which the driver holds (step rule 1): a packed
    row runs as it would alone, and a pass over a dozen logs costs the interpreter one log's steps.

    ``withhold_trailer``: the following units' measurement channels (:func:`withheld_channels`)
    are not given to the observer, and each result is (B, (1 + U') N_i) for U' following units:
    the sideslip error, then per following unit the error of the observer's yaw rate of that unit
    (state r2, r3: predicted from the first unit's sensors through the model) against its
    withheld gyro, rad/s (NaN where the log has none). A single unit: the sideslip error alone."""
    from filters.driver import run_filter
    from filters.observers import Observer

    vehicles = list(vehicles)
    B = len(vehicles)
    out: list[np.ndarray | None] = [None] * len(logs)
    groups: dict[float, list[int]] = {}
    for i, log in enumerate(logs):
        t = np.asarray(log.time_s, float)
        dt = round(float(np.median(np.diff(t))) if t.size > 1 else 0.01, 9)
        groups.setdefault(dt, []).append(i)
    for dt, members in groups.items():
        members = sorted(members, key=lambda i: len(logs[i].time_s))
        chunk: list[int] = []
        chunks = []
        for i in members:     # chunks within the memory budget (longest log sets the width)
            if chunk and (len(chunk) + 1) * B * len(logs[i].time_s) > PACK_CELLS:
                chunks.append(chunk)
                chunk = []
            chunk.append(i)
        chunks.append(chunk)
        for chunk in chunks:
            _run_chunk(observer, vehicles, tuning, [logs[i] for i in chunk], dt, q_factors, kinds, engine,
                       withhold_trailer, run_filter, Observer, out, chunk)
    return out  # type: ignore[return-value]


def _run_chunk(observer, vehicles, tuning, chunk_logs, dt, q_factors, kinds, engine, withhold_trailer,
               run_filter, Observer, out, indices) -> None:
    B, L = len(vehicles), len(chunk_logs)
    n_max = max(len(log.time_s) for log in chunk_logs)
    obs = Observer(observer, vehicles * L, tuning)
    if q_factors is not None and len(kinds):
        # Observer.q (B, n, n) as built from the tuning resolved on this layout, scaled per state
        state_kinds = observer_state_kinds(observer, vehicles[0])
        if len(state_kinds) != obs.q.shape[1]:
            raise UsageError(f"{observer}: {obs.q.shape[1]} Q entries for {len(state_kinds)} states")
        rows = _q_factor_rows(state_kinds, kinds, np.tile(np.asarray(q_factors, float), (L, 1)))
        obs.q = obs.q * rows[:, :, None] * np.eye(rows.shape[1])[None]
    layout = vehicles[0].layout
    names = set().union(*(log.channels for log in chunk_logs))
    if withhold_trailer:
        names -= set(withheld_channels(layout))
    channels: dict[str, np.ndarray] = {}
    for name in names:
        padded = np.full((L, n_max), np.nan)
        for j, log in enumerate(chunk_logs):
            if name in log.channels:
                padded[j, :len(log.time_s)] = log.channels[name]
        if name.startswith("slip_"):
            padded = np.nan_to_num(padded, nan=0.0)
        # one log: a row every variant shares (the driver treats it once); several: one row each
        channels[name] = padded[0] if L == 1 else np.repeat(padded, B, axis=0)
    t0 = float(np.asarray(chunk_logs[0].time_s)[0])
    time_s = t0 + dt * np.arange(n_max)
    if L == 1:
        time_s = np.asarray(chunk_logs[0].time_s, float)
    min_speed = max(log.min_speed_m_s for log in chunk_logs)
    with np.errstate(all="ignore"):
        runs, _ = run_filter(obs, time_s, channels, min_speed_m_s=min_speed, engine=engine)
    for j, (log, index) in enumerate(zip(chunk_logs, indices)):
        n = len(log.time_s)
        part = runs[j * B:(j + 1) * B]
        beta = np.stack([run.beta1_rad[:n] for run in part])
        err = wrap_angle_rad(beta - np.asarray(log.beta_ref_rad)[None, :])
        if withhold_trailer:
            parts = [err]
            for u in following_units(layout):
                gyro = np.asarray(log.channels.get(f"{u.prefix}_yaw_rate", np.full(n, np.nan)), float)
                r_u = np.stack([run.state(layout.state_names[u.r])[:n] for run in part])
                parts.append(r_u - gyro[None, :])
            err = np.concatenate(parts, axis=1)
        bad = ~np.isfinite(beta).all(axis=1)
        err[bad] = np.nan
        out[index] = err


def _ssr(err: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Sum of squares (V,) over ``mask``; inf where a counted sample is not finite."""
    e = err[:, mask]
    out = np.sum(e * e, axis=1)
    return np.where(np.isfinite(out), out, np.inf)


# ---- the lockstep Levenberg-Marquardt ----------------------------------------------------------
@dataclass
class _Stage:
    name: str
    params: tuple[str, ...]
    lower: np.ndarray                      # log bounds (P,)
    upper: np.ndarray
    step: np.ndarray                       # finite-difference steps (P,)
    # (fits (F',), thetas (F', V, P)) -> errors per log, each (F', V, N_i); fits: which fits they are
    evaluate: Callable[[np.ndarray, np.ndarray], list[np.ndarray]]
    in_degrees: bool = True                # residuals in rad (progress in deg) or normalised


def _lm(stage: _Stage, train: Sequence[Sequence[np.ndarray]], iterations: int, tol: float,
        progress: Callable[[str], None] | None, counter: dict[str, int]) -> tuple[np.ndarray, np.ndarray, list]:
    """Fit every fold's theta (F, P) from 0. Returns (theta, ssr (F,), final Jacobian data per fit)."""
    F, P = len(train), len(stage.params)
    theta = np.zeros((F, P))
    best = np.full(F, np.inf)
    active = np.ones(F, dtype=bool)
    boost = np.ones(F)                     # per fit: factor on DAMPING, raised after a failed step
    moved = np.ones(F, dtype=bool)         # theta changed since its Jacobian was taken
    last_jac: list = [None] * F

    def run(which: np.ndarray, thetas: np.ndarray) -> list[np.ndarray]:
        counter["passes"] += 1
        counter["variant_runs"] += thetas.shape[0] * thetas.shape[1]
        return stage.evaluate(np.asarray(which), thetas)

    def stacked(errs: list[np.ndarray], f: int, v: int) -> np.ndarray:
        return np.concatenate([e[f, v][m] for e, m in zip(errs, train[f])])

    def refresh(fresh: np.ndarray) -> None:
        """Residuals and forward-difference Jacobian at the current theta of the fits ``fresh``."""
        if not fresh.size:
            return
        steps = np.where(theta[fresh] + stage.step > stage.upper, -stage.step, stage.step)   # (F', P)
        thetas = np.repeat(theta[fresh][:, None, :], P + 1, axis=1)
        for p in range(P):
            thetas[:, p + 1, p] += steps[:, p]
        errs = run(fresh, thetas)
        for a, f in enumerate(fresh):
            r0 = stacked(errs, a, 0)
            ssr0 = float(r0 @ r0) if np.isfinite(r0).all() else math.inf
            best[f] = min(best[f], ssr0)
            cols = [(stacked(errs, a, p + 1) - r0) / steps[a, p] for p in range(P)]
            J = np.stack(cols, axis=1) if cols else np.zeros((r0.size, 0))
            last_jac[f] = (J, r0)
            moved[f] = False

    for it in range(iterations + 1):
        fits = np.flatnonzero(active)
        if fits.size == 0:
            break
        # pass A: the current point and one step along each factor (only for the fits that
        # moved: a fit whose last steps all failed keeps its Jacobian and tries harder damping)
        refresh(np.asarray([f for f in fits if moved[f]], dtype=int))
        candidates = []
        for f in fits:
            J, r0 = last_jac[f]
            if it == iterations or not np.isfinite(J).all() or not np.isfinite(r0).all():
                candidates.append(None)
                continue
            JtJ, g = J.T @ J, J.T @ r0
            scale = np.maximum(np.diag(JtJ), 1e-30)
            ridge = RIDGE * float(scale.max()) * np.eye(P)
            cand = []
            for lam in DAMPING * np.asarray(boost[f]):
                try:
                    delta = -np.linalg.solve(JtJ + lam * np.diag(scale) + ridge, g)
                except np.linalg.LinAlgError:
                    delta = -g / (scale * (1 + lam))
                cand.append(np.clip(theta[f] + delta, stage.lower, stage.upper))
            candidates.append(np.stack(cand))
        if it == iterations:
            break
        go = [a for a, c in enumerate(candidates) if c is not None]
        if not go:
            break
        thetas_b = np.stack([candidates[a] for a in go])            # (F'', 3, P)
        errs_b = run(fits[go], thetas_b)
        for b, a in enumerate(go):
            f = fits[a]
            # (errs_b holds only the fits in `go`, in that order)
            ssr = [float(np.sum(np.concatenate([e[b, v][m] for e, m in zip(errs_b, train[f])]) ** 2))
                   for v in range(len(DAMPING))]
            ssr = [s if math.isfinite(s) else math.inf for s in ssr]
            v = int(np.argmin(ssr))
            previous = best[f]
            if not previous < math.inf:
                active[f] = False            # the start itself failed: nothing to descend from
            elif ssr[v] < previous:
                best[f] = ssr[v]
                theta[f] = candidates[a][v]
                moved[f] = True
                boost[f] = max(boost[f] / 10.0, 1.0)
                if previous - best[f] <= tol * previous:
                    active[f] = False        # converged
            else:
                # no step descended (too long for a curved valley): damp harder, stop at the limit
                boost[f] *= BOOST_ON_FAILURE
                if boost[f] > MAX_BOOST:
                    active[f] = False
        if progress is not None:
            n = [int(sum(m.sum() for m in train[f])) for f in range(F)]
            rms = [math.sqrt(best[f] / max(n[f], 1)) for f in range(F)]
            what = "training RMS (deg)" if stage.in_degrees else "normalised training RMS"
            rms = [math.degrees(x) for x in rms] if stage.in_degrees else rms
            progress(f"{stage.name}: iteration {it + 1}/{iterations}, {what} of the folds and all: "
                     + " ".join(f"{x:.3f}" for x in rms))
    # the final fit's Jacobian at its final point (for the curvature), if it moved since
    refresh(np.asarray([F - 1] if moved[F - 1] else [], dtype=int))
    return theta, best, last_jac


def _curvature_sigma(jac: tuple[np.ndarray, np.ndarray] | None, P: int) -> np.ndarray:
    """Standard error (P,) of the log factors from J^T J with an effective sample count."""
    if jac is None:
        return np.full(P, np.inf)
    J, r = jac
    n = r.size
    if n <= P + 1 or not np.isfinite(J).all():
        return np.full(P, np.inf)
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if n > 2 and np.std(r) > 0 else 0.0
    rho = min(max(rho if math.isfinite(rho) else 0.0, 0.0), 0.999)
    n_eff = max(n * (1 - rho) / (1 + rho), P + 2.0)
    sigma2 = float(r @ r) / (n_eff - P)
    # J^T J over n samples stands for n_eff independent ones
    info = (J.T @ J) * (n_eff / n)
    try:
        cov = np.linalg.pinv(info) * sigma2
    except np.linalg.LinAlgError:
        return np.full(P, np.inf)
    d = np.diag(cov)
    return np.where((d > 0) & np.isfinite(d), np.sqrt(np.abs(d)), np.inf)


def _at_bound(factor: float, bounds: tuple[float, float]) -> bool:
    """Whether a fitted factor stopped at a bound of its search."""
    return any(abs(math.log(factor / b)) < 1e-6 for b in bounds)


def _fitted_values(names, starts, theta, jac_final, unit) -> list[FittedValue]:
    F = theta.shape[0]
    sig = _curvature_sigma(jac_final, len(names))
    out = []
    for p, name in enumerate(names):
        folds = theta[:F - 1, p]
        out.append(FittedValue(
            name=name, start=float(starts[p]), value=float(starts[p] * math.exp(theta[-1, p])),
            factor=float(math.exp(theta[-1, p])),
            rel_sigma_curvature=float(math.expm1(sig[p])) if sig[p] < 50.0 else math.inf,
            rel_sigma_folds=float(np.std(folds, ddof=1)) if folds.size > 1 else math.nan,
            fold_values=[float(starts[p] * math.exp(x)) for x in folds], unit=unit))
    return out


def scaled_tuning(tuning: Tuning, observer: str, kinds: Sequence[str], factors: Sequence[float]) -> Tuning:
    """``tuning`` with ``observer``'s Q entries of each kind multiplied by its factor (q and, for the
    adaptive observers, q_dC_per_nominal_squared), the kind defaults (the paper vehicle's names,
    which ``Tuning.resolve`` maps onto any layout by kind) and the entries named for a layout
    (``ObserverTuning.named``) alike, so that the result resolves on the layout to the start's Q
    with each kind scaled."""
    from filters.layout import STATE_NAMES
    from filters.tuning import OBSERVER_EXTRA_STATES

    t: ObserverTuning = tuning.for_observer(observer)
    extra = OBSERVER_EXTRA_STATES[observer]
    adaptive = extra == ADAPTIVE_STATES
    q_names = STATE_NAMES + (() if adaptive else extra)
    factor_of = dict(zip(kinds, (float(f) for f in factors)))

    def scaled(name: str, value: float) -> float:
        return value * factor_of.get(kind_of_name(name), 1.0)

    q = tuple(scaled(s, v) for s, v in zip(q_names, t.q))
    q_dC = tuple(scaled(s, v) for s, v in zip(extra, t.q_dC)) if adaptive else t.q_dC
    named = {table: dict(entries) for table, entries in t.named.items()}
    for table in ("q", "q_dC"):
        if table in named:
            named[table] = {s: scaled(s, v) for s, v in named[table].items()}
    observers = dict(tuning.observers)
    observers[observer] = replace(t, q=q, q_dC=q_dC, named=named)
    return replace(tuning, observers=observers)


def start_errors(observer: str, vehicle: Vehicle, tuning: Tuning, logs: Sequence[CalibrationLog],
                 engine: str = "auto") -> list[np.ndarray]:
    """Sideslip error (1, N_i) rad of ``observer`` with the start vehicle and tuning over each log,
    exactly as ``run`` computes it: a tuning with ``R = "auto"`` entries has them estimated from
    each log's own channels (``filters.noise.resolve_auto_noise``, as the pipeline does), so the
    start's RMS over a log's counted samples is ``run``'s."""
    from filters.noise import resolve_auto_noise

    if not tuning.r_auto:
        return run_variants(observer, [vehicle], tuning, logs, engine=engine)
    out: list[np.ndarray] = []
    for log in logs:
        t = np.asarray(log.time_s, float)
        rate_hz = float(1.0 / np.median(np.diff(t))) if t.size > 1 else 100.0
        own, _, _ = resolve_auto_noise(tuning, log.channels, rate_hz, vehicle.layout.measurement_channels)
        out.extend(run_variants(observer, [vehicle], own, [log], engine=engine))
    return out


def calibrate(logs: Sequence[CalibrationLog], vehicle: Vehicle, tuning: Tuning, observers: Sequence[str] = ("laukf",),
              *, folds: int = 3, cv: str = "auto", holdout: float = 0.5, iterations: int = 6, tol: float = 1e-3,
              engine: str = "auto",
              fit_stiffness: bool = True, fit_q: bool = True,
              progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Fit the stiffness factors (stage 1, the KF) and the Q scales of each of ``observers``
    (stage 2) on every fold and on all data; score start and fits on the held-out samples.

    ``iterations``: Levenberg-Marquardt iterations per stage (two passes each, plus one for the
    final curvature): the fixed evaluation budget. Raises UsageError when no log has counted
    samples (no INS reference), :class:`NothingToFit` when no log turns (straight-line driving:
    ``lateral_excitation_m_s2`` below MIN_LATERAL_ACCELERATION_M_S2 on every log)."""
    logs = list(logs)
    if not logs:
        raise UsageError("calibrate needs at least one log")
    if not any(np.any(log.valid) for log in logs):
        raise UsageError("no log has samples that count for the RMS (an INS reference, speed above min_speed)",
                         hint="calibrate needs logs with the lateral_speed channel")
    excitation = [lateral_excitation_m_s2(log, vehicle.layout) for log in logs]
    straight = [log.name for log, a in zip(logs, excitation) if not a >= MIN_LATERAL_ACCELERATION_M_S2]
    if len(straight) == len(logs):
        raise NothingToFit(
            f"nothing to fit: no log turns (peak lateral acceleration u r {max(excitation):.2f} m/s^2, below "
            f"{MIN_LATERAL_ACCELERATION_M_S2} m/s^2: straight-line driving holds no information on the cornering "
            "stiffness); nothing fitted",
            hint="calibrate on lane changes and J-turns (docs/test-day-calibration.md)")
    plan = make_folds(logs, folds, cv, holdout)
    K = plan.count
    # training masks: fold f fits on every counted sample it does not hold out; the last fit on all
    train = [tuple(np.asarray(log.valid, bool) & ~plan.held_out[f][i] for i, log in enumerate(logs)) for f in range(K)]
    train.append(tuple(np.asarray(log.valid, bool) for log in logs))
    F = K + 1
    counter = {"passes": 0, "variant_runs": 0}
    notes: list[str] = []
    if straight:
        notes.append(f"{', '.join(straight)}: straight-line driving (peak lateral acceleration below "
                     f"{MIN_LATERAL_ACCELERATION_M_S2} m/s^2): no information on the stiffness; a fold fitted "
                     "on such logs alone is a fit to the sensors' noise")
    fitted_tuning, noise = pooled_noise(logs, tuning, vehicle)
    groups = stiffness_groups(vehicle)
    starts_c = [group_stiffness(vehicle, g) for g in groups]

    def vehicles_for(theta_c: np.ndarray) -> list[Vehicle]:
        """(F, V, Pc) -> F * V vehicles, fit-major."""
        return [scaled_vehicle(vehicle, np.exp(row)) for row in theta_c.reshape(-1, theta_c.shape[-1])]

    # stage 1: the stiffness factors, on the KF
    Pc = len(groups)
    theta_c = np.zeros((F, Pc))
    stiffness: list[FittedValue] = []
    if fit_stiffness:
        # residuals: sideslip error and, per following unit, its withheld yaw-rate error, each kind
        # divided by its RMS at the start over every counted sample (so that all count alike; a
        # scale only). A single unit: the sideslip error alone.
        start_errs = [e[0] for e in run_variants(INNER_OBSERVER, [vehicle], fitted_tuning, logs, engine=engine,
                                                 withhold_trailer=True)]
        counter["passes"] += 1
        counter["variant_runs"] += 1
        nk = 1 + len(following_units(vehicle.layout))
        weights = []
        for kind in range(nk):
            parts = [e.reshape(nk, -1)[kind][np.asarray(log.valid, bool)] for e, log in zip(start_errs, logs)]
            both = np.concatenate(parts)
            both = both[np.isfinite(both)]
            rms = float(np.sqrt(np.mean(both ** 2))) if both.size else 0.0
            weights.append(1.0 / rms if rms > 0 else 0.0)
        weight_row = [np.concatenate([np.full(len(log.time_s), w) for w in weights]) for log in logs]
        stage1_train = [tuple(np.concatenate([m] + [m & np.isfinite(e.reshape(nk, -1)[k]) & (weights[k] > 0)
                                                    for k in range(1, nk)])
                              for m, e in zip(fit, start_errs)) for fit in train]

        def eval_c(fits, thetas):
            vs = vehicles_for(thetas)
            errs = run_variants(INNER_OBSERVER, vs, fitted_tuning, logs, engine=engine, withhold_trailer=True)
            return [e.reshape(thetas.shape[0], thetas.shape[1], -1) * w for e, w in zip(errs, weight_row)]

        stage = _Stage("vehicle (kf)", tuple(g.name for g in groups), np.full(Pc, math.log(STIFFNESS_BOUNDS[0])),
                       np.full(Pc, math.log(STIFFNESS_BOUNDS[1])), np.full(Pc, STIFFNESS_STEP), eval_c,
                       in_degrees=False)
        if INNER_OBSERVER not in tuning.observers:
            raise UsageError(f"the tuning has no [{INNER_OBSERVER}] table, which calibrate fits the stiffness on",
                             hint="use a tuning file with every observer's table (see filters/tuning.toml)")
        theta_c, _, jac = _lm(stage, stage1_train, iterations, tol, progress, counter)
        stiffness = _fitted_values(stage.params, starts_c, theta_c, jac[-1], "N/rad")
        for g, fv in enumerate(stiffness):
            if not fv.rel_sigma_curvature < UNDETERMINED_REL_SIGMA and not _at_bound(fv.factor, STIFFNESS_BOUNDS):
                # (one stopped at a bound is pushed there by the logs, not free: its note below)
                # the objective is flat along it: every fit (folds too, so that the held-out RMS scores
                # what is written) keeps the start value
                notes.append(f"the {fv.name} stiffness is not determined by these logs (relative uncertainty "
                             f"{fv.rel_sigma_curvature:.0%}: it barely changes the residuals): kept at its start value "
                             f"{fv.start:.6g} {fv.unit} (the fit's x{fv.factor:.3g} is not applied)")
                stiffness[g] = replace(fv, value=fv.start, factor=1.0, kept_start=True, fitted_factor=fv.factor)
                theta_c[:, g] = 0.0
    fold_vehicles = [scaled_vehicle(vehicle, np.exp(theta_c[f])) for f in range(F)]

    # stage 2: Q scales per observer, with each fit's own vehicle
    q_scales: dict[str, list[FittedValue]] = {}
    q_theta: dict[str, np.ndarray] = {}
    for name in observers:
        kinds = q_kinds(name, vehicle)
        Pq = len(kinds)
        q_theta[name] = np.zeros((F, Pq))
        if not fit_q or Pq == 0:
            continue

        def eval_q(fits, thetas, name=name, kinds=kinds, Pq=Pq):
            Fp, V, _ = thetas.shape
            vs = [fold_vehicles[f] for f in fits for _ in range(V)]
            errs = run_variants(name, vs, fitted_tuning, logs, np.exp(thetas.reshape(-1, Pq)), kinds, engine=engine)
            return [e.reshape(Fp, V, -1) for e in errs]

        stage = _Stage(f"tuning ({name})", kinds, np.full(Pq, math.log(Q_BOUNDS[0])),
                       np.full(Pq, math.log(Q_BOUNDS[1])), np.full(Pq, Q_STEP), eval_q)
        theta_q, _, jac = _lm(stage, train, iterations, tol, progress, counter)
        q_theta[name] = theta_q
        starts_q = [1.0] * Pq
        q_scales[name] = _fitted_values(kinds, starts_q, theta_q, jac[-1], "factor on the start Q")

    # the tunings of every fit
    def tuning_of(f: int) -> Tuning:
        t = fitted_tuning
        for name in observers:
            t = scaled_tuning(t, name, q_kinds(name, vehicle), np.exp(q_theta[name][f]))
        return t

    # held-out and training RMS: start (vehicle and tuning as given) against each fold's fit
    held_out: dict[str, dict[str, float]] = {}
    training: dict[str, dict[str, float]] = {}
    tunings = [tuning_of(f) for f in range(F)]
    for name in observers:
        se_start = se_fit = 0.0
        n_held = 0
        tr_start = tr_fit = 0.0
        n_tr = 0
        start_errs = start_errors(name, vehicle, tuning, logs, engine)
        fit_errs_all = run_variants(name, fold_vehicles, fitted_tuning, logs, np.exp(q_theta[name]),
                                    q_kinds(name, vehicle), engine=engine)
        counter["passes"] += 2
        counter["variant_runs"] += 1 + F
        for i, log in enumerate(logs):
            start_err, fit_errs, all_err = start_errs[i][0], fit_errs_all[i][:K], fit_errs_all[i][K]
            for f in range(K):
                m = plan.held_out[f][i]
                se_start += float(np.sum(start_err[m] ** 2))
                se_fit += float(np.sum(fit_errs[f][m] ** 2))
                n_held += int(m.sum())
            m = np.asarray(log.valid, bool)
            tr_start += float(np.sum(start_err[m] ** 2))
            tr_fit += float(np.sum(all_err[m] ** 2))
            n_tr += int(m.sum())
        held_out[name] = {"start": math.degrees(math.sqrt(se_start / max(n_held, 1))),
                          "fitted": math.degrees(math.sqrt(se_fit / max(n_held, 1))), "samples": n_held}
        training[name] = {"start": math.degrees(math.sqrt(tr_start / max(n_tr, 1))),
                          "fitted": math.degrees(math.sqrt(tr_fit / max(n_tr, 1))), "samples": n_tr}
    for fv in stiffness:
        if _at_bound(fv.factor, STIFFNESS_BOUNDS):
            notes.append(f"the {fv.name} stiffness stopped at the bound of the search (x{fv.factor:.3g} the start): "
                         "the stiffness alone cannot fit these logs; check the axle positions, masses and the "
                         "sensors' signs and scales before trusting it")
    return CalibrationResult(vehicle=fold_vehicles[-1], tuning=tunings[-1], stiffness=stiffness, q_scales=q_scales,
                             noise=noise, folds=plan, held_out_rms_deg=held_out, training_rms_deg=training,
                             passes=counter["passes"], variant_runs=counter["variant_runs"], notes=notes)
