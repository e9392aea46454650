"""Alignment of irregular samples onto one uniform time grid.

Time base (see ``docs/formats.md``): ``t = 0`` is the first timestamp anywhere in the log (the
earliest frame, message or row, whatever channel it belongs to); the grid is
``time_s[k] = k / rate_hz`` for ``k = 0 .. floor((t_last - t_first) * rate_hz)``.

Per channel (``align_series``):

* samples with a NaN value or a non-finite time are dropped (a J1939 "not available" sample
  is a missing sample, not a number);
* timestamps are sorted (stable); of several samples sharing one timestamp the first in the
  file is kept, never an average (identical copies are dropped silently, differing ones are
  counted in ``AlignInfo.conflicting`` for a warning): a second sample at the same instant is a
  copy (logger echo, replay, a second interface), and an average is a value no sensor reported;
* continuous signals: when the channel is sampled faster than twice the grid rate its samples
  are averaged over each grid cell ``[t - dt/2, t + dt/2)`` (a boxcar anti-alias filter),
  otherwise linearly interpolated; discrete signals (enumerations, multiplexers, flags) hold
  the previous value;
* no value is invented across a gap: where two consecutive samples are further apart than the
  gap limit, the grid points between them are NaN (and a warning says where). The limit is
  ``[align] max_gap`` when given, else ``max(3 x the channel's median sample period, 2 grid
  periods)``. Before a channel's first and after its last sample the grid is NaN, except
  within half a grid period (the nearest sample is held there).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GAP_PERIODS = 3.0         # gap limit in median sample periods (default)
GAP_MIN_GRID_PERIODS = 2  # and at least this many grid periods
UNIX_MIN_S = 315_532_800.0    # 1980-01-01: later timestamps are taken as Unix time
UNIX_MAX_S = 4_102_444_800.0  # 2100-01-01


def looks_like_unix_time(t: float) -> bool:
    return UNIX_MIN_S < t < UNIX_MAX_S


# A log longer than this many grid samples is refused: at 100 Hz it is 5.8 days, so a larger grid
# means a wrong time unit (ns stamps read as s), not a test log.
MAX_GRID_SAMPLES = 50_000_000


def make_grid(t_first: float, t_last: float, rate_hz: float) -> np.ndarray:
    """Uniform grid (s from ``t_first``) covering ``[t_first, t_last]`` at ``rate_hz`` -> (N,).

    The last sample is kept when ``t_last`` lies within 1e-3 of a period of a grid point: at Unix
    times of 1.8e9 s a float64 difference carries ~2e-7 s of round-off, so a tighter tolerance
    would drop the final sample of about half of all logs.
    Raises :class:`GridTooLongError` (a ValueError) above ``MAX_GRID_SAMPLES`` samples.
    """
    span = max(t_last - t_first, 0.0)
    count = span * rate_hz
    if not np.isfinite(count) or count >= MAX_GRID_SAMPLES:
        raise GridTooLongError(span, rate_hz)
    n = int(np.floor(count + 1e-3)) + 1
    return np.arange(n, dtype=np.float64) / rate_hz


class GridTooLongError(ValueError):
    """The log's time span at the grid rate exceeds ``MAX_GRID_SAMPLES``."""

    def __init__(self, span_s: float, rate_hz: float):
        super().__init__(f"span {span_s:.6g} s at {rate_hz:g} Hz")
        self.span_s = span_s
        self.rate_hz = rate_hz


@dataclass
class AlignInfo:
    """What happened to one channel: samples used, method, gaps (s from the log start)."""

    samples: int = 0
    median_period_s: float = float("nan")
    method: str = ""
    gap_limit_s: float = float("nan")
    gaps: list[tuple[float, float]] = field(default_factory=list)
    unsorted: int = 0
    duplicates: int = 0            # samples dropped because an earlier one has the same timestamp
    conflicting: int = 0           # timestamps whose samples disagree (the first was kept)
    conflict_max: float = 0.0      # the largest disagreement among them (the channel's unit)
    nan_dropped: int = 0


def clean_samples(t: np.ndarray, v: np.ndarray, info: AlignInfo) -> tuple[np.ndarray, np.ndarray]:
    """Drop NaN/inf, sort by time (stable) and keep the first of the samples sharing one timestamp."""
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    keep = np.isfinite(t) & np.isfinite(v)
    info.nan_dropped = int(np.count_nonzero(~keep))
    t, v = t[keep], v[keep]
    if t.size > 1:
        info.unsorted = int(np.count_nonzero(np.diff(t) < 0))
        if info.unsorted:
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        same = np.diff(t) == 0
        if same.any():
            info.duplicates = int(np.count_nonzero(same))
            first = np.concatenate(([True], ~same))       # the first sample of each timestamp
            group = np.cumsum(first) - 1
            spread = np.abs(v - v[first][group])           # each sample against its group's first
            differs = np.zeros(int(first.sum()), bool)
            np.logical_or.at(differs, group, spread > 0)
            info.conflicting = int(np.count_nonzero(differs))
            info.conflict_max = float(spread.max())
            t, v = t[first], v[first]
    return t, v


# A step back in time within one channel (file order) longer than this many of the channel's
# median sample periods, and than CLOCK_JUMP_MIN_S, is a clock jump if the samples after it
# overlap in time those before it (see find_clock_jump).
CLOCK_JUMP_PERIODS = 2.0
CLOCK_JUMP_MIN_S = 0.01
CLOCK_JUMP_CHECKED = 64   # the largest steps back examined for overlap


@dataclass(frozen=True)
class ClockJump:
    """The largest step back of one channel's clock: its sample ``index`` (file order, from 0) is
    at ``to_s``, ``back_s`` earlier than the (finite) sample before it at ``from_s`` (both in the
    log's own clock, s)."""

    index: int
    from_s: float
    to_s: float
    lone: bool = False   # one sample out of line with its neighbours (a damaged timestamp), not a jump

    @property
    def back_s(self) -> float:
        return self.from_s - self.to_s


def find_clock_jump(t_file_order: np.ndarray, values: np.ndarray | None = None) -> ClockJump | None:
    """The largest clock jump in ``t_file_order`` (s), or None (see CLOCK_JUMP_*).

    A step back is a clock jump when it is longer than the limit and the samples after it
    interleave in time with those before it: the clock was set back and then ran over times
    already logged, so two moments would share the time base. Left to the sort and de-duplication
    of :func:`clean_samples` instead: a step back shorter than the limit (two frames swapped,
    jitter), a block of samples written late whose times fill the hole it left (one clock, out of
    order), and a block written again (``values`` (n,) or (n, k), same time and same values as
    samples before it: a replayed buffer, two overlapping exports joined).
    One sample alone out of line with its neighbours (before and after it in the file, the times
    run on as if it were not there) and beyond every other sample is returned with ``lone=True``:
    a damaged timestamp, which sorted would stretch the time base. Inside the other samples' span
    (two lines swapped) it is left to the sort.
    """
    t_all = np.asarray(t_file_order, dtype=np.float64)
    finite = np.flatnonzero(np.isfinite(t_all))
    t = t_all[finite]
    rows = None if values is None else np.asarray(values, dtype=np.float64)[finite]
    if t.size < 2:
        return None
    steps = np.diff(t)
    if not (steps < 0).any():
        return None
    forward = steps[steps > 0]
    period = float(np.median(forward)) if forward.size else 0.0
    limit = max(CLOCK_JUMP_PERIODS * period, CLOCK_JUMP_MIN_S)
    back = np.flatnonzero(steps < -limit)
    for i in back[np.argsort(steps[back], kind="stable")][:CLOCK_JUMP_CHECKED]:  # largest first
        frm, to = t[i], t[i + 1]
        # one sample alone out of line, and beyond every other sample: sorted, it would stretch the
        # time base with a time its neighbours deny (a damaged timestamp)
        if i >= 1 and t[i - 1] <= to and frm > np.max(np.delete(t, i)):
            return ClockJump(index=int(finite[i]), from_s=float(t[i - 1]), to_s=float(frm), lone=True)
        if i + 2 < t.size and t[i + 2] >= frm and to < np.min(np.delete(t, i + 1)):
            return ClockJump(index=int(finite[i + 1]), from_s=float(frm), to_s=float(to), lone=True)
        in_a = np.flatnonzero((t[:i + 1] >= to) & (t[:i + 1] <= frm))
        in_b = i + 1 + np.flatnonzero((t[i + 1:] >= to) & (t[i + 1:] <= frm))
        if rows is not None and in_a.size and in_b.size:  # drop exact repeats of earlier samples
            seen = {(t[j], rows[j].tobytes()) for j in in_a}
            in_b = in_b[[(t[j], rows[j].tobytes()) not in seen for j in in_b]]
        a, b = t[in_a], t[in_b]
        if a.size and b.size and b.min() < a.max() and a.min() < b.max():
            return ClockJump(index=int(finite[i + 1]), from_s=float(frm), to_s=float(to))
    return None


def align_series(t_rel: np.ndarray, values: np.ndarray, grid: np.ndarray, rate_hz: float, *,
                 discrete: bool = False, max_gap_s: float | None = None) -> tuple[np.ndarray, AlignInfo]:
    """Put samples (``t_rel`` s from the log start, ``values``) onto ``grid`` -> ((N,), info)."""
    info = AlignInfo()
    t, v = clean_samples(t_rel, values, info)
    info.samples = int(t.size)
    out = np.full(grid.shape, np.nan)
    if t.size == 0:
        info.method = "none (no samples)"
        return out, info
    dt_grid = 1.0 / rate_hz
    if t.size == 1:
        info.method = "single sample"
        out[np.abs(grid - t[0]) <= dt_grid / 2] = v[0]
        return out, info
    periods = np.diff(t)
    info.median_period_s = float(np.median(periods))
    info.gap_limit_s = float(max_gap_s) if max_gap_s is not None else max(
        GAP_PERIODS * info.median_period_s, GAP_MIN_GRID_PERIODS * dt_grid)

    # left neighbour of each grid point (index into t); -1 before the first sample
    left = np.searchsorted(t, grid, side="right") - 1
    if discrete:
        info.method = "previous value"
        out = v[np.clip(left, 0, None)].astype(np.float64)
    elif info.median_period_s < dt_grid / 2:
        info.method = "cell mean"
        # mean over [g - dt/2, g + dt/2) from cumulative sums; empty cells interpolate linearly
        csum = np.concatenate(([0.0], np.cumsum(v)))
        lo = np.searchsorted(t, grid - dt_grid / 2, side="left")
        hi = np.searchsorted(t, grid + dt_grid / 2, side="left")
        count = hi - lo
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(count > 0, (csum[hi] - csum[lo]) / np.maximum(count, 1), np.interp(grid, t, v))
    else:
        info.method = "linear"
        out = np.interp(grid, t, v)

    # outside the samples: NaN beyond half a grid period
    out[(grid < t[0] - dt_grid / 2) | (grid > t[-1] + dt_grid / 2)] = np.nan
    # inside a gap longer than the limit: NaN strictly between the two samples
    gap_after = periods > info.gap_limit_s
    if gap_after.any():
        inside = (left >= 0) & (left < t.size - 1)
        li = np.clip(left, 0, t.size - 2)
        in_gap = inside & gap_after[li] & (grid > t[li]) & (grid < t[li + 1])
        out[in_gap] = np.nan
        starts = np.flatnonzero(gap_after)
        info.gaps = [(float(t[i]), float(t[i + 1])) for i in starts]
    return out, info
