"""What the observers' estimates say on their own, for the runs without a reference sideslip.

Most test runs have no INS: there is no RMS error to show, but the user still needs to know how
large the sideslip was and how far to trust it. Two figures answer that without a reference:

- each observer's own uncertainty: the standard deviation of its sideslip state, the square root
  of the covariance's diagonal entry (what the filter believes; it is only as honest as its model
  and noise tuning);
- the observers' spread: at each sample, the largest minus the smallest sideslip among the
  observers that ran. Observers built on different tyre laws and filters agree where the data pin
  the sideslip down and part where the model is stretched (at the limit, on ice, with a wrong
  vehicle file), so a spread well above their standard deviations says that at least one of them
  is wrong there.

Both are taken over the samples a reference would count: moving (speed >= min_speed) and inside
the manoeuvre's window (``filters.reference.rms_mask``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

SPREAD_PERCENTILE = 95.0    # the spread most samples stay within (the rest: transients, outliers)
# The observers disagree when their spread exceeds both this many times the largest of their own
# median standard deviations and an absolute floor (rounding-level spreads of well-tuned observers
# on an easy manoeuvre are not a disagreement). Measured on the three shipped examples with their
# reference: J-turn at mu 0.8, every observer within 0.2 deg RMS, spread 0.48 deg against 3 x 0.18;
# lane change at mu 0.2, the KF 0.47 deg RMS off, spread 1.22 against 3 x 0.17 (and the floor);
# slip-control braking corner at mu 0.15, KF and LAUKFe 1.5-1.9 deg off, spread 3.72 against 3 x 0.23.
DISAGREE_SD_FACTOR = 3.0
DISAGREE_MIN_DEG = 0.5


@dataclass(frozen=True)
class EstimateStats:
    """One observer's sideslip over the counted samples, degrees. NaN where no sample counts."""

    peak_abs_beta_deg: float       # largest |beta|
    rms_beta_deg: float            # RMS of beta itself (not an error)
    median_sd_deg: float           # median of the observer's own standard deviation of beta
    samples: int                   # samples counted (finite beta)

    def as_dict(self) -> dict[str, float | int]:
        return {"peak_abs_beta_deg": self.peak_abs_beta_deg, "rms_beta_deg": self.rms_beta_deg,
                "median_sd_deg": self.median_sd_deg, "samples": self.samples}


def beta_sd_deg(beta_variance_rad2: np.ndarray) -> np.ndarray:
    """The standard deviation of a sideslip estimate (N,) deg from its variance (N,) rad^2
    (a negative or non-finite variance, which a repaired covariance never has: NaN)."""
    v = np.asarray(beta_variance_rad2, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.degrees(np.sqrt(np.where(v >= 0.0, v, np.nan)))


def estimate_stats(beta_deg: np.ndarray, sd_deg: np.ndarray, counted: np.ndarray) -> EstimateStats:
    """:class:`EstimateStats` of one observer: beta_deg, sd_deg, counted (N,) (counted: bool mask)."""
    beta = np.asarray(beta_deg, dtype=float)
    sd = np.asarray(sd_deg, dtype=float)
    use = np.asarray(counted, dtype=bool) & np.isfinite(beta)
    if not use.any():
        return EstimateStats(float("nan"), float("nan"), float("nan"), 0)
    b = beta[use]
    s = sd[use]
    s = s[np.isfinite(s)]
    return EstimateStats(float(np.max(np.abs(b))), float(np.sqrt(np.mean(b * b))),
                         float(np.median(s)) if s.size else float("nan"), int(use.sum()))


@dataclass(frozen=True)
class Spread:
    """The observers' spread (largest minus smallest beta at a sample) over the counted samples
    where at least two observers have a finite beta, degrees; NaN where there are none."""

    p95_deg: float         # SPREAD_PERCENTILE percentile over the samples
    max_deg: float
    max_at_s: float        # time of the largest spread, s from the log's start
    observers: int         # observers compared
    samples: int

    def as_dict(self) -> dict[str, float | int]:
        return {"p95_deg": self.p95_deg, "max_deg": self.max_deg, "max_at_s": self.max_at_s,
                "observers": self.observers, "samples": self.samples}


def observer_spread(time_s: np.ndarray, betas_deg: Sequence[np.ndarray], counted: np.ndarray) -> Spread:
    """:class:`Spread` of the observers' sideslips betas_deg (each (N,) deg) over counted (N,)."""
    nothing = Spread(float("nan"), float("nan"), float("nan"), len(betas_deg), 0)
    if len(betas_deg) < 2:
        return nothing
    b = np.vstack([np.asarray(x, dtype=float) for x in betas_deg])        # (observers, N)
    finite = np.isfinite(b)
    use = np.asarray(counted, dtype=bool) & (finite.sum(axis=0) >= 2)
    if not use.any():
        return nothing
    bu = b[:, use]
    spread = np.nanmax(bu, axis=0) - np.nanmin(bu, axis=0)
    worst = int(np.argmax(spread))
    return Spread(float(np.percentile(spread, SPREAD_PERCENTILE)), float(spread[worst]),
                  float(np.asarray(time_s, dtype=float)[use][worst]), len(betas_deg), int(use.sum()))


def observers_disagree(spread: Spread, stats: Sequence[EstimateStats]) -> bool:
    """Whether the observers' spread (p95) says that at least one of them is wrong: above
    DISAGREE_SD_FACTOR x the largest median standard deviation among ``stats`` and above
    DISAGREE_MIN_DEG. False when there is no spread (fewer than two observers, nothing counted)."""
    sds = [s.median_sd_deg for s in stats if s.median_sd_deg == s.median_sd_deg]
    if not spread.p95_deg == spread.p95_deg:
        return False
    return spread.p95_deg > max(DISAGREE_SD_FACTOR * (max(sds) if sds else 0.0), DISAGREE_MIN_DEG)
