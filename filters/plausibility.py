"""Plausibility checks of one aligned log: do its channels describe one vehicle, in SI and ISO 8855?

The mistakes of a test day (a sign convention missed, km/h read as m/s, a DBC with the wrong byte
order, a source that stops, a bit error) give an estimate that looks fine and is wrong. Each check
here compares channels through physics the tool already has, on the canonical channels (SI, ISO
8855: yaw rate, steer and lateral acceleration positive to the left, roll positive right side
down), and says which channel is the likely culprit and what to change:

``range``
    samples outside ``filters.ranges.PHYSICAL_RANGES``, dropped at import (counted there).
``coverage``
    each channel over the manoeuvre (its window, else the whole log): a channel that starts late,
    stops early or has a long gap.
``lat_accel_vs_yaw`` (every unit: tractor, trailer, trailer2 = units 1, 2, 3)
    the accelerometer reads a_y = u (r + beta') + g sin(phi): in quasi-steady driving, u r times
    (1 + the roll gain, 0.05-0.15 for an HGV). The least-squares slope of a_y on u r must be
    positive (sign) and within [0.5, 2] (scale: unit mix-ups are factors of 3.6, 9.8, 57).
``yaw_vs_steer``
    at low lateral acceleration the yaw rate follows the kinematic u delta / L with the same sign
    (L: unit 1's wheelbase from its steered axles to its rear axle group, :func:`unit1_wheelbase_m`)
    and a slope within ``STEER_SCALE_RANGE`` (scale: a steer in deg read as rad is a factor 57, a
    steering-wheel angle without its ratio a factor 12-30).
``trailer_yaw_vs_tractor_yaw`` (and ``trailer2_yaw_vs_trailer_yaw`` for a third unit)
    each following unit follows the one ahead: the two yaw rates have the same sign.
``roll_vs_lat_accel`` (every unit)
    the body rolls outward (phi ~ a_y), so the roll rate has the sign of d a_y / dt.
``wheel_slip``
    the median of omega R / u per wheel is near 1 (slip 1 - omega R / u within +-0.25): a
    km/h-vs-m/s mix-up gives 0.72 or -2.6, rpm-vs-rad/s 0.90 or -8.5.
``frozen``
    a channel repeating one value exactly for 0.5 s or longer while a partner says the quantity
    changed meanwhile (a stuck sensor or message; an unplugged sensor constant throughout), with its
    time span.
``clock_offset``
    the tractor yaw rate against unit 1's wheel speeds' left-right difference has no physical lag:
    a best lag of 0.1 s or more is two loggers on clocks that disagree (an INS behind the CAN).
``reference_vs_estimates`` (after estimation, :func:`reference_sign_check`)
    the reference sideslip (from ``lateral_speed`` or ``sideslip``) against the observers'
    estimates, both through a 0.25 s moving mean: when it turns against every one of them, the
    reference channel is inverted (an INS with y to the right mapped without ``invert``), which
    would otherwise give a large RMS that blames the observers; out of scale (deg vs rad, a lateral
    speed in km/h); lagging every estimate (the reference's logger on another clock).
``nis`` (after estimation, :func:`nis_check`)
    the observers' mean normalised innovation squared; for a model that fits the sensors it is
    about the number of measurements per update, m. Every observer far above (> ``NIS_FACTOR`` m)
    means the measurements do not fit the model: a unit, sign, byte order or a wrong vehicle.

A sign or scale check needs excitation (the manoeuvre must turn); without it it is "not
applicable", never a finding. Thresholds are physics with margin and give no finding on the
shipped examples, the simulated field suite and the real logs we have (docs/checks.md).
numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from filters.layout import (LATERAL_SPEED_CHANNEL, MEASUREMENT_CHANNELS, SIDESLIP_CHANNEL, UNIT_CHANNEL_PREFIXES,
                            WHEEL_SPEED_PATTERN, canonical_unit, is_wheel_speed_channel)

G_M_S2 = 9.80665

# -- thresholds (SI) --------------------------------------------------------------------------
SIGN_CORRELATION = -0.5        # a correlation below this is a sign error (clean logs: > +0.5)
UNRELATED_CORRELATION = 0.3    # |correlation| below this with excitation: the channel does not follow
# slope of tractor a_y on u r: 1 + the roll gain (~1.05) in quasi-steady turns, down to 0.65 in a
# sliding low-mu lane change (the u beta' term); unit mix-ups are factors of 3.6, 9.8, 57 (and 2.2).
# Judged on the tractor only: a swinging trailer's u beta2' term made the slope 0.39 on a clean log.
ACCEL_SCALE_RANGE = (0.35, 2.0)
# slope of the yaw rate on the kinematic u delta / L at low lateral acceleration: 1 at walking pace,
# L / (L + K u^2) for an understeering vehicle (0.52-0.98 on the shipped examples, the field suite and
# a simulated car); a steer in deg read as rad is a factor 57 below, a steering-wheel angle without
# its ratio (scale) a factor 12-30 below, a steer in rad read as deg a factor 57 above.
STEER_SCALE_RANGE = (0.2, 5.0)
# a steer too large by a factor (deg read as rad, a steering-wheel angle without its ratio) keeps its
# correlation with the yaw rate (clean logs: 0.84 and above); a vehicle at the limit (front tyres
# saturated: ploughing, spinning, locked wheels) also gives a small slope, but the yaw rate no longer
# follows the steer: 0.57 in a J-turn at 100 km/h on radius 15 m and mu 0.4, 0.61 in an ASD braking
# corner on mu 0.1 (both named "deg read as rad" / "without its ratio" before). Below this, a small
# slope is not judged.
STEER_SCALE_MIN_CORRELATION = 0.8
# slope of a following unit's yaw rate on the unit ahead's (0.61-1.60 on the field and paper suites,
# the shipped examples, the 6x4 tractor and the B-double: rearward amplification in lane changes), and
# of its a_y on u r_i (0.39-1.07: the swinging trailer's u beta_i' term); deg/s vs rad/s is a factor
# 57, g vs m/s^2 9.8
FOLLOWER_SCALE_RANGE = (0.2, 5.0)
MIN_EXCITATION_LAT_ACCEL_M_S2 = 0.15  # RMS of u r (smoothed) needed to judge a_y against it
ACCEL_SMOOTH_S = 0.25          # moving mean of a_y and u r before they are compared, s
MIN_EXCITATION_YAW_RATE_RAD_S = 0.02  # RMS of u delta / L (or of the tractor yaw rate) needed
MIN_EXCITATION_JERK_M_S3 = 0.5        # RMS of d a_y / dt (smoothed) needed for the roll check
LOW_LAT_ACCEL_M_S2 = 2.0       # "low lateral acceleration" of the kinematic yaw check (linear tyres)
SMOOTH_S = 0.5                 # moving-average length of the roll check (roll rate and d a_y/dt), s
ACCEL_LAG_S = 0.5              # a_y and u r may lead each other by this much (the u beta' term), s
MAX_LAG_S = 1.0                # the response may lag its cause by up to this (yaw to steer, trailer), s
MIN_CHECK_SAMPLES_S = 1.0      # at least this much usable data for a consistency check, s
SLIP_LIMIT = 0.25              # |1 - median(omega R / u)| above this is a unit or radius error
SLIP_MIN_SPEED_M_S = 3.0       # slips are judged above this speed only
# ... and only where the speed changes by less than this fraction of itself per second (over
# SLIP_SPEED_CHANGE_WINDOW_S): hard braking or traction slips the tyres by design (an ASD braking
# corner at mu 0.1 locks wheels: median omega R / u 0.55, named as a unit error before). The
# fraction is free of any speed unit mistake; a constant-speed J-turn at the limit loses 2-3 %/s
# to tyre drag, ASD braking at mu 0.1 6-40 %/s.
SLIP_STEADY_SPEED_CHANGE_PER_S = 0.03
SLIP_SPEED_CHANGE_WINDOW_S = 1.0
COVERAGE_MIN = 0.9             # a channel present for less of the manoeuvre than this: finding
GAP_FINDING_S = 1.0            # a run of missing samples this long inside the manoeuvre: finding
NIS_FACTOR = 20.0              # mean NIS above NIS_FACTOR x measurements per update: finding
GATED_FRACTION = 0.02   # share of measurement rows the innovation gate acted on, in every observer
# reference sideslip against the observers' estimates: clean logs give correlations down to -0.58 for
# one observer (the KF in a braking corner) and a median of -0.52 for two (laekf, laukf in the ASD
# corner), an inverted reference -0.57 ... -1.0 for each and a median below -0.85
REFERENCE_SMOOTH_S = 0.25
REFERENCE_MEDIAN_CORRELATION = -0.7
MIN_EXCITATION_SIDESLIP_RAD = 5e-4    # RMS (smoothed) of the median estimate needed, ~0.03 deg
# scale: the median over observers of the slope of the estimate on the reference, where the median
# correlation is above +0.5: 0.40-1.04 on the clean logs above, 1.22 on the real UAHL car (Correvit);
# a sideslip in deg read as rad gives 0.017, in rad read as deg 57; a lateral speed in km/h read as
# m/s (the reference 3.6 x too large) 0.27 on a clean 0.98 (0.11-0.34 from the clean range), so the
# lower end sits between the two
REFERENCE_SCALE_RANGE = (0.35, 10.0)
# the reference's best lag behind (or ahead of) every observer's estimate, both high-passed (minus
# their CLOCK_HIGHPASS_S moving mean: a steady corner's sideslip correlates with itself at any lag),
# searched within +-REFERENCE_MAX_LAG_S: a reference from a logger on another clock (an INS 0.2-0.5 s
# behind the CAN) lags every observer by that offset, within a few samples of each other. Observers
# at the limit lag a right reference too, each by its own amount (0.23-1.0 s on benchmarks/checks.py's
# clean ASD corner at mu 0.1), so the lags must agree within REFERENCE_LAG_SPREAD_S, and each observer
# must follow the reference at its lag (correlation >= REFERENCE_LAG_MIN_CORRELATION); a lag at the
# edge of the search is no lag found.
REFERENCE_LAG_S = 0.1
REFERENCE_MAX_LAG_S = 0.6
REFERENCE_LAG_SPREAD_S = 0.15
REFERENCE_LAG_MIN_CORRELATION = 0.6

# Unit mix-ups, as the factor by which the tool's value exceeds the true one: name -> factor.
UNIT_MIXUPS: dict[str, float] = {
    "km/h read as m/s": 3.6, "m/s read as km/h": 1 / 3.6,
    "mph read as m/s": 3600 / 1609.344, "m/s read as mph": 1609.344 / 3600,
    "g read as m/s^2": 1 / G_M_S2, "m/s^2 read as g": G_M_S2,
    "deg/s read as rad/s": 180 / math.pi, "rad/s read as deg/s": math.pi / 180,
    "rpm read as rad/s": 60 / (2 * math.pi), "rad/s read as rpm": 2 * math.pi / 60,
}

STATUS_OK = "ok"
STATUS_FINDING = "finding"
STATUS_NOT_APPLICABLE = "not applicable"


@dataclass(frozen=True)
class Finding:
    """One problem: the check that found it, the channel to blame, what is wrong and the likely fix."""

    check: str
    channel: str
    message: str
    fix: str

    def text(self) -> str:
        return f"{self.message}: {self.fix}"

    def to_dict(self) -> dict[str, str]:
        return {"check": self.check, "channel": self.channel, "message": self.message, "fix": self.fix}


@dataclass
class CheckResult:
    """A check that ran: ``status`` ok | finding | not applicable, its numbers (SI) and findings."""

    name: str
    status: str = STATUS_OK
    numbers: dict[str, Any] = field(default_factory=dict)
    findings: list[Finding] = field(default_factory=list)
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "status": self.status, "numbers": _plain(self.numbers)}
        if self.reason:
            out["reason"] = self.reason
        out["findings"] = [f.to_dict() for f in self.findings]
        return out


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return round(v, 6) if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


@dataclass(frozen=True)
class Fit:
    """z ~ slope x through the origin over usable samples: slope, correlation, RMS of x, count."""

    slope: float
    correlation: float
    rms_x: float
    samples: int

    def numbers(self) -> dict[str, float]:
        return {"slope": self.slope, "correlation": self.correlation, "rms_x": self.rms_x, "samples": self.samples}


def fit_through_origin(x: np.ndarray, z: np.ndarray, mask: np.ndarray | None = None) -> Fit:
    """Least-squares slope of z on x through the origin and their (uncentred) correlation."""
    x = np.asarray(x, dtype=float)
    z = np.asarray(z, dtype=float)
    use = np.isfinite(x) & np.isfinite(z)
    if mask is not None:
        use &= mask
    x, z = x[use], z[use]
    n = int(x.size)
    sxx, szz, sxz = float(x @ x), float(z @ z), float(x @ z)
    if n == 0 or sxx <= 0 or szz <= 0:
        return Fit(math.nan, math.nan, math.sqrt(sxx / n) if n else math.nan, n)
    return Fit(sxz / sxx, sxz / math.sqrt(sxx * szz), math.sqrt(sxx / n), n)


def lagged_fit(x: np.ndarray, z: np.ndarray, mask: np.ndarray | None, max_lag: int) -> tuple[Fit, int]:
    """:func:`fit_through_origin` of z(t + lag) on x(t) at the lag in [0, max_lag] samples with the
    largest |correlation| (z responds to x with a delay: yaw to steer, the trailer to the tractor);
    a negative ``max_lag`` searches [max_lag, -max_lag] (either may lead)."""
    x = np.asarray(x, dtype=float)
    z = np.asarray(z, dtype=float)
    best, best_lag = fit_through_origin(x, z, mask), 0
    lags = range(1, abs(int(max_lag)) + 1)
    for lag in (lags if max_lag >= 0 else [-k for k in lags] + list(lags)):
        if abs(lag) >= x.size:
            break
        if lag > 0:
            fit = fit_through_origin(x[:-lag], z[lag:], None if mask is None else mask[:-lag] & mask[lag:])
        else:
            fit = fit_through_origin(x[-lag:], z[:lag], None if mask is None else mask[-lag:] & mask[:lag])
        if abs(fit.correlation) > abs(best.correlation) or math.isnan(best.correlation):
            best, best_lag = fit, lag
    return best, best_lag


def moving_average(values: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples; NaN where the window holds a NaN."""
    v = np.asarray(values, dtype=float)
    if width <= 1 or v.size < width:
        return v.copy()
    finite = np.isfinite(v)
    csum = np.concatenate(([0.0], np.cumsum(np.where(finite, v, 0.0))))
    cnt = np.concatenate(([0], np.cumsum(finite)))
    out = np.full(v.shape, np.nan)
    half = width // 2
    lo = np.arange(v.size) - half
    hi = lo + width
    ok = (lo >= 0) & (hi <= v.size)
    lo_, hi_ = lo[ok], hi[ok]
    full = (cnt[hi_] - cnt[lo_]) == width
    out[np.flatnonzero(ok)[full]] = (csum[hi_] - csum[lo_])[full] / width
    return out


def factor_mixup(ratio: float) -> str | None:
    """"km/h vs m/s" etc. when ``ratio`` or its inverse is a unit mix-up's factor (direction unknown)."""
    name = unit_mixup(ratio)
    return name.replace(" read as ", " vs ") if name else None


def unit_mixup(ratio: float, tolerance: float = 0.12) -> str | None:
    """The unit mix-up whose factor is within ``tolerance`` (relative) of ``ratio``, if any."""
    if not (ratio > 0 and math.isfinite(ratio)):
        return None
    best = min(UNIT_MIXUPS.items(), key=lambda item: abs(math.log(ratio / item[1])))
    return best[0] if abs(math.log(ratio / best[1])) < tolerance else None


@dataclass(frozen=True)
class LogData:
    """What the checks look at: one aligned log.

    ``time_s`` (N,) s; ``channels`` canonical name -> (N,) SI/ISO (NaN missing); ``wheelbase_m``
    (unit 1's, :func:`unit1_wheelbase_m`: tractor l1f + l1r for the paper's vehicle), ``rolling_radius_m``
    (None or NaN: no [tyre], no wheel-slip check); ``unit_prefixes`` the channel prefixes of the
    vehicle's units (``ModelLayout.units[i].prefix``); ``min_speed_m_s``; ``window_s`` the manoeuvre's RMS
    window or None; ``out_of_range`` canonical -> what import dropped (``formats.importer``);
    ``inverted`` canonical -> whether sideslip.toml already sets invert (for the wording of a fix).
    """

    time_s: np.ndarray
    channels: Mapping[str, np.ndarray]
    wheelbase_m: float
    rolling_radius_m: float | None
    min_speed_m_s: float = 2.0
    window_s: tuple[float, float] | None = None
    out_of_range: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    inverted: Mapping[str, bool] = field(default_factory=dict)
    unit_prefixes: tuple[str, ...] = UNIT_CHANNEL_PREFIXES[:2]

    def get(self, name: str) -> np.ndarray | None:
        value = self.channels.get(name)
        return None if value is None else np.asarray(value, dtype=float)

    @property
    def rate_hz(self) -> float:
        t = np.asarray(self.time_s, dtype=float)
        return float(1.0 / np.median(np.diff(t))) if t.size > 1 else 1.0

    def moving(self) -> np.ndarray:
        """(N,) bool: speed at or above min_speed (the samples the observers filter)."""
        u = self.get("speed")
        if u is None:
            return np.zeros(np.shape(self.time_s), dtype=bool)
        with np.errstate(invalid="ignore"):
            return u >= max(self.min_speed_m_s, 0.5)


def _invert_fix(data: LogData, channel: str) -> str:
    if data.inverted.get(channel):
        return f"remove invert = true from {channel} in sideslip.toml"
    return f"set invert = true for {channel} in sideslip.toml"


def _enough(fit: Fit, data: LogData) -> bool:
    return fit.samples >= MIN_CHECK_SAMPLES_S * data.rate_hz


# -- the checks ---------------------------------------------------------------------------------
def range_check(data: LogData) -> CheckResult:
    result = CheckResult("range")
    dropped = {c: dict(v) for c, v in data.out_of_range.items() if v and v.get("samples")}
    result.numbers = {"dropped": dropped}
    for channel, info in dropped.items():
        share = info["samples"] / max(info.get("of", info["samples"]), 1)
        many = share > 0.01
        fix = ("check the unit, scale and the DBC's byte order of this signal" if many
               else "a bit error or a decoding glitch; the samples were treated as missing")
        result.findings.append(Finding(
            "range", channel,
            f"{channel}: {info['samples']} of {info.get('of', '?')} samples outside the physical range "
            f"[{info['low']:g}, {info['high']:g}] {info['unit']} (largest |value| {info['largest_abs']:.3g}) were dropped",
            fix))
    result.status = STATUS_FINDING if result.findings else STATUS_OK
    return result


def coverage_check(data: LogData) -> CheckResult:
    """Each present channel over the manoeuvre span: covered share, first/last sample, longest gap."""
    result = CheckResult("coverage")
    t = np.asarray(data.time_s, dtype=float)
    span = np.ones(t.shape, dtype=bool)
    if data.window_s is not None:
        span = (t >= data.window_s[0]) & (t <= data.window_s[1])
    if not span.any():
        result.status, result.reason = STATUS_NOT_APPLICABLE, "no sample inside the manoeuvre window"
        return result
    ts = t[span]
    dt = 1.0 / data.rate_hz
    per: dict[str, Any] = {}
    for name, values in data.channels.items():
        v = np.asarray(values, dtype=float)[span]
        have = np.isfinite(v)
        share = float(have.mean())
        missing_runs = _runs(~have)
        longest = max((b - a for a, b in missing_runs), default=0) * dt
        first = float(ts[have][0]) if have.any() else math.nan
        last = float(ts[have][-1]) if have.any() else math.nan
        per[name] = {"covered": share, "first_s": first, "last_s": last, "longest_gap_s": longest}
        if share >= COVERAGE_MIN and longest < GAP_FINDING_S:
            continue
        where = f"{ts[0]:.2f}-{ts[-1]:.2f} s"
        if not have.any():
            what = f"{name} has no sample in the manoeuvre ({where})"
        elif last < ts[-1] - GAP_FINDING_S + dt and share < COVERAGE_MIN:
            what = f"{name} stops at {last:.2f} s of the manoeuvre's {where} (covers {share:.0%})"
        elif first > ts[0] + GAP_FINDING_S - dt and share < COVERAGE_MIN:
            what = f"{name} starts at {first:.2f} s of the manoeuvre's {where} (covers {share:.0%})"
        else:
            what = f"{name} has a {longest:.2f} s gap in the manoeuvre's {where} (covers {share:.0%})"
        result.findings.append(Finding(
            "coverage", name, what,
            "the estimate and the RMS cover only the part where it is present; check its source in the logger "
            "(or give a [[manoeuvre]] window that it covers)"))
    result.numbers = {"span_s": [float(ts[0]), float(ts[-1])], "channels": per}
    if data.window_s is not None:
        # the log itself may cover only part of the window (a truncated file, a window for a longer
        # log): the part outside the log counts as missing for every channel, as a gap would
        start, end = (float(w) for w in data.window_s)
        before, after = max(float(ts[0]) - start, 0.0), max(end - float(ts[-1]), 0.0)
        covered = (end - start - before - after) / (end - start) if end > start else 1.0
        result.numbers["window_s"] = [start, end]
        result.numbers["window_outside_log_s"] = before + after
        if before + after > dt and (covered < COVERAGE_MIN or max(before, after) >= GAP_FINDING_S):
            result.findings.append(Finding(
                "coverage", "log",
                f"the log covers only {ts[0]:.2f}-{ts[-1]:.2f} s of its manoeuvre's window [{start:g}, {end:g}] s "
                f"({covered:.0%}): the RMS covers only that part",
                "check that the log is complete (cut short or truncated?) and the window of its [[manoeuvre]] in "
                "sideslip.toml"))
    result.status = STATUS_FINDING if result.findings else STATUS_OK
    return result


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the runs of True in ``flags``."""
    f = np.concatenate(([False], np.asarray(flags, dtype=bool), [False]))
    edges = np.flatnonzero(np.diff(f.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def lat_accel_fit(data: LogData, unit: str) -> tuple[Fit | None, str]:
    u, r, a = data.get("speed"), data.get(f"{unit}_yaw_rate"), data.get(f"{unit}_lat_accel")
    if u is None or r is None or a is None:
        return None, f"needs speed, {unit}_yaw_rate and {unit}_lat_accel"
    # both through the same moving mean (a linear filter keeps a proportional relation's slope):
    # the accelerometer's noise (0.3 m/s^2) would otherwise hide a gentle low-mu manoeuvre
    width = max(int(round(ACCEL_SMOOTH_S * data.rate_hz)), 1)
    return lagged_fit(moving_average(u * r, width), moving_average(a, width), data.moving(),
                      -int(round(ACCEL_LAG_S * data.rate_hz)))[0], ""


def yaw_steer_fit(data: LogData) -> tuple[Fit | None, str]:
    u, d, r = data.get("speed"), data.get("steer"), data.get("tractor_yaw_rate")
    if u is None or d is None or r is None:
        return None, "needs speed, steer and tractor_yaw_rate"
    mask = data.moving()
    a = data.get("tractor_lat_accel")
    if a is not None:
        with np.errstate(invalid="ignore"):
            mask = mask & (np.abs(a) < LOW_LAT_ACCEL_M_S2)
    return _lagged(data, u * d / data.wheelbase_m, r, mask), ""


def _lagged(data: LogData, x: np.ndarray, z: np.ndarray, mask: np.ndarray) -> Fit:
    return lagged_fit(x, z, mask, int(round(MAX_LAG_S * data.rate_hz)))[0]


def follower_yaw_fit(data: LogData, ahead: str, unit: str) -> tuple[Fit | None, str]:
    """The yaw rate of a following unit (prefix ``unit``) against that of the unit ahead of it."""
    r1, r2 = data.get(f"{ahead}_yaw_rate"), data.get(f"{unit}_yaw_rate")
    if r1 is None or r2 is None:
        return None, f"needs {ahead}_yaw_rate and {unit}_yaw_rate"
    return _lagged(data, r1, r2, data.moving()), ""


def trailer_yaw_fit(data: LogData) -> tuple[Fit | None, str]:
    return follower_yaw_fit(data, "tractor", "trailer")


def unit1_wheelbase_m(vehicle: Any) -> float:
    """Unit 1's kinematic wheelbase divided by its steer ratio, m: from the mean x of its steered
    axles to the mean x of its rear group (the axles that do not steer), over the steered axles'
    mean steer ratio, so that u * steer / L is the kinematic yaw rate. The paper's tractor: l1f + l1r.
    A unit 1 whose every axle steers uses its front and rear axles."""
    axles = vehicle.units[0].axles
    rear = [a for a in axles if a.steer_ratio == 0.0] or [axles[-1]]
    x_rear = sum(a.x for a in rear) / len(rear)
    front = [a for a in axles if a.steer_ratio != 0.0 and a.x > x_rear] or [axles[0]]
    x_front = sum(a.x for a in front) / len(front)
    ratio = sum(a.steer_ratio for a in front) / len(front) or 1.0
    return (x_front - x_rear) / ratio


def roll_fit(data: LogData, unit: str) -> tuple[Fit | None, str]:
    a, p = data.get(f"{unit}_lat_accel"), data.get(f"{unit}_roll_rate")
    if a is None or p is None:
        return None, f"needs {unit}_lat_accel and {unit}_roll_rate"
    width = max(int(round(SMOOTH_S * data.rate_hz)), 1)
    a_s = moving_average(a, width)
    jerk = np.gradient(a_s, 1.0 / data.rate_hz) if a_s.size > 1 else np.full(a_s.shape, np.nan)
    return _lagged(data, jerk, moving_average(p, width), data.moving()), ""


def _judge(name: str, fit: Fit | None, why: str, data: LogData, min_rms_x: float) -> CheckResult:
    result = CheckResult(name)
    if fit is None:
        result.status, result.reason = STATUS_NOT_APPLICABLE, why
        return result
    result.numbers = fit.numbers()
    if not _enough(fit, data):
        result.status, result.reason = STATUS_NOT_APPLICABLE, f"fewer than {MIN_CHECK_SAMPLES_S:g} s of usable samples"
    elif not fit.rms_x >= min_rms_x:
        result.status, result.reason = STATUS_NOT_APPLICABLE, f"too little excitation (RMS {fit.rms_x:.3g} < {min_rms_x:g})"
    elif not math.isfinite(fit.correlation):
        result.status, result.reason = STATUS_NOT_APPLICABLE, "the response is constant (see the frozen check)"
    return result


def _negative(result: CheckResult) -> bool:
    return result.status != STATUS_NOT_APPLICABLE and result.numbers.get("correlation", 0.0) < SIGN_CORRELATION


def _positive(result: CheckResult) -> bool:
    return result.status != STATUS_NOT_APPLICABLE and result.numbers.get("correlation", 0.0) > -SIGN_CORRELATION


def consistency_checks(data: LogData) -> list[CheckResult]:
    """The sign and scale checks, judged together so that a finding names the likely channel.

    Per unit (``data.unit_prefixes``): lat_accel_vs_yaw and roll_vs_lat_accel; yaw_vs_steer for
    unit 1; each following unit's yaw rate against the one ahead (``<unit>_yaw_vs_<ahead>_yaw``).
    """
    prefixes = tuple(data.unit_prefixes)
    acc = {p: _judge(f"lat_accel_vs_yaw.{p}", *lat_accel_fit(data, p), data, MIN_EXCITATION_LAT_ACCEL_M_S2)
           for p in prefixes}
    yaw_steer = _judge("yaw_vs_steer", *yaw_steer_fit(data), data, MIN_EXCITATION_YAW_RATE_RAD_S)
    follow = {p: _judge(f"{p}_yaw_vs_{ahead}_yaw", *follower_yaw_fit(data, ahead, p), data,
                        MIN_EXCITATION_YAW_RATE_RAD_S) for ahead, p in zip(prefixes, prefixes[1:])}
    roll = {p: _judge(f"roll_vs_lat_accel.{p}", *roll_fit(data, p), data, MIN_EXCITATION_JERK_M_S3)
            for p in prefixes}
    first = prefixes[0]
    tractor_acc = acc[first]

    def numbers(res: CheckResult) -> str:
        return f"{res.name}: correlation {res.numbers.get('correlation', math.nan):+.2f}"

    def flag(res: CheckResult, channel: str, message: str, fix: str) -> None:
        res.findings.append(Finding(res.name, channel, message, fix))

    # tractor yaw rate, steer, lateral acceleration: two relations, three channels
    if _negative(yaw_steer) and _negative(tractor_acc):
        flag(yaw_steer, "tractor_yaw_rate",
             f"tractor_yaw_rate looks inverted ({numbers(yaw_steer)}, {numbers(tractor_acc)})",
             _invert_fix(data, "tractor_yaw_rate"))
    elif _negative(yaw_steer) and tractor_acc.status == STATUS_NOT_APPLICABLE:
        flag(yaw_steer, "tractor_yaw_rate",
             f"tractor_yaw_rate or steer looks inverted: the yaw rate turns against the steer ({numbers(yaw_steer)}; "
             f"the lateral acceleration cannot tell which: {tractor_acc.reason})",
             _invert_fix(data, "tractor_yaw_rate") + ", or for steer if the yaw rate is right")
    elif _negative(yaw_steer) and _negative(roll[first]):
        # the yaw rate against the steer, the roll rate against the accelerometer: both turned, and
        # a_y against u r not. One device with y to the right and z down (SAE axes; its roll rate is
        # the same as ISO 8855's) explains all three; the steer and the roll rate both inverted would too
        imu = "y to the right and z down: an IMU in SAE axes?"
        flag(yaw_steer, "tractor_yaw_rate",
             f"tractor_yaw_rate and tractor_lat_accel look inverted together ({numbers(yaw_steer)}, "
             f"{numbers(roll[first])}, {numbers(tractor_acc)}; {imu})",
             _invert_fix(data, "tractor_yaw_rate") + " (or, if it and tractor_lat_accel are right, the same for steer "
             "and tractor_roll_rate)")
        flag(tractor_acc, "tractor_lat_accel",
             f"tractor_lat_accel looks inverted with tractor_yaw_rate ({numbers(roll[first])}; {imu})",
             _invert_fix(data, "tractor_lat_accel"))
    elif _negative(yaw_steer):
        flag(yaw_steer, "steer",
             f"steer looks inverted: the yaw rate turns against it ({numbers(yaw_steer)}, {numbers(tractor_acc)})",
             _invert_fix(data, "steer") + " (or, if steer is right, invert both tractor_yaw_rate and tractor_lat_accel)")
    elif _negative(tractor_acc):
        sure = _positive(yaw_steer)
        flag(tractor_acc, "tractor_lat_accel",
             f"tractor_lat_accel looks inverted ({numbers(tractor_acc)}"
             + (f"; {numbers(yaw_steer)}" if sure else "; the yaw-against-steer check could not run") + ")",
             _invert_fix(data, "tractor_lat_accel") + ("" if sure else " (or the same for tractor_yaw_rate)"))
    # each following unit's yaw rate against the one ahead, then its accelerometer against u r_i
    inverted_yaw = {first: any(f.channel == "tractor_yaw_rate" for f in yaw_steer.findings)}
    for ahead, unit in zip(prefixes, prefixes[1:]):
        res = follow[unit]
        channel = f"{unit}_yaw_rate"
        if inverted_yaw[ahead] and _positive(res):
            flag(res, channel, f"{channel} looks inverted as well: it turns with the inverted {ahead}_yaw_rate "
                 f"({numbers(res)})", _invert_fix(data, channel))
        elif _negative(res) and not inverted_yaw[ahead]:
            flag(res, channel, f"{channel} looks inverted: the {unit} unit turns against the {ahead} unit "
                 f"({numbers(res)})", _invert_fix(data, channel))
        elif _negative(acc[unit]):
            flag(acc[unit], f"{unit}_lat_accel", f"{unit}_lat_accel looks inverted ({numbers(acc[unit])})",
                 _invert_fix(data, f"{unit}_lat_accel"))
        inverted_yaw[unit] = any(f.channel == channel for f in res.findings)
        if inverted_yaw[unit] and _positive(acc[unit]):
            # a_y follows u r_i with r_i inverted: corrected, it would turn against it (both inverted:
            # the unit's IMU with y to the right and z down, SAE axes)
            flag(acc[unit], f"{unit}_lat_accel",
                 f"{unit}_lat_accel looks inverted as well: it turns with speed x the inverted {channel} "
                 f"({numbers(acc[unit])}; y to the right and z down: an IMU in SAE axes?)",
                 _invert_fix(data, f"{unit}_lat_accel"))
    # roll rates against the rate of change of their unit's lateral acceleration
    for unit in prefixes:
        accel_inverted = any(f.channel == f"{unit}_lat_accel" for f in acc[unit].findings)
        if _negative(roll[unit]) and not accel_inverted:
            flag(roll[unit], f"{unit}_roll_rate",
                 f"{unit}_roll_rate looks inverted: the body rolls inward ({numbers(roll[unit])}; ISO 8855: roll "
                 "positive right side down, outward in a left turn)", _invert_fix(data, f"{unit}_roll_rate"))
    # scale of the lateral accelerations against u r, and channels that follow nothing
    for unit in prefixes:
        res = acc[unit]
        if res.status == STATUS_NOT_APPLICABLE or res.findings:
            continue
        if unit != first and inverted_yaw.get(unit):
            continue
        slope, corr = res.numbers["slope"], res.numbers["correlation"]
        low, high = ACCEL_SCALE_RANGE
        if abs(corr) < UNRELATED_CORRELATION:
            flag(res, f"{unit}_lat_accel",
                 f"{unit}_lat_accel does not follow speed x {unit}_yaw_rate (correlation {corr:+.2f}): one of the "
                 "three is not the signal it claims", f"check the DBC (byte order, start bit, factor) or the "
                 f"source of {unit}_lat_accel, {unit}_yaw_rate and speed")
        elif unit == first and corr > 0 and not low <= slope <= high:
            mixup = factor_mixup(slope)
            hint = f" (a factor {max(slope, 1 / slope):.3g}, as {mixup} in one of them)" if mixup else ""
            flag(res, f"{unit}_lat_accel",
                 f"{unit}_lat_accel is {slope:.3g} x speed x {unit}_yaw_rate, expected {low:g}-{high:g}{hint}",
                 f"check the unit and scale of speed, {unit}_yaw_rate and {unit}_lat_accel in sideslip.toml")
    # scale of the steer: with the accelerometer agreeing with u r (speed and yaw rate consistent),
    # a yaw rate far from the kinematic u delta / L is the steer's unit or ratio
    _steer_scale(data, yaw_steer, tractor_acc, flag)
    # scale of each following unit: its yaw rate against the unit ahead's (judged only when the unit
    # ahead raised nothing), then its accelerometer against u r_i with its own yaw rate
    sound = {first: not (tractor_acc.findings or yaw_steer.findings)}     # its yaw rate raised nothing
    low, high = FOLLOWER_SCALE_RANGE
    for ahead, unit in zip(prefixes, prefixes[1:]):
        res, a, channel = follow[unit], acc[unit], f"{unit}_yaw_rate"
        sound[unit] = False
        if (not sound[ahead] or res.findings or a.findings or res.status == STATUS_NOT_APPLICABLE
                or not _positive(res)):
            continue
        slope = res.numbers["slope"]
        if not low <= slope <= high:
            flag(res, channel, f"{channel} is {slope:.3g} x {ahead}_yaw_rate, expected {low:g}-{high:g}"
                 + _mixup_hint(slope, RATE_MIXUPS), f"check the unit and scale of {channel} in sideslip.toml")
            continue
        sound[unit] = True
        if a.status == STATUS_NOT_APPLICABLE or not a.numbers.get("correlation", 0.0) > UNRELATED_CORRELATION:
            continue
        slope = a.numbers["slope"]
        if not low <= slope <= high:
            flag(a, f"{unit}_lat_accel", f"{unit}_lat_accel is {slope:.3g} x speed x {channel}, expected "
                 f"{low:g}-{high:g}" + _mixup_hint(slope, ACCEL_MIXUPS),
                 f"check the unit and scale of {unit}_lat_accel in sideslip.toml")
    # the paper vehicle's order: accelerometers, yaw vs steer, followers, roll
    results = [*acc.values(), yaw_steer, *follow.values(), *roll.values()]
    for res in results:
        if res.findings:
            res.status = STATUS_FINDING
    return results


SPEED_MIXUPS = ("km/h read as m/s", "m/s read as km/h", "mph read as m/s", "m/s read as mph")
RATE_MIXUPS = ("deg/s read as rad/s", "rad/s read as deg/s", "rpm read as rad/s", "rad/s read as rpm")
ACCEL_MIXUPS = ("g read as m/s^2", "m/s^2 read as g")


def _mixup_hint(slope: float, names: Sequence[str]) -> str:
    """' (a factor F, as X?)' for the mix-up among ``names`` (UNIT_MIXUPS keys) nearest ``slope``
    within a factor 1.65 (the clean slopes of the follower checks spread 0.4-1.6), else ''."""
    if not (slope > 0 and math.isfinite(slope)):
        return ""
    name = min(names, key=lambda n: abs(math.log(slope / UNIT_MIXUPS[n])))
    if abs(math.log(slope / UNIT_MIXUPS[name])) > 0.5:
        return ""
    return f" (a factor {max(slope, 1 / slope):.3g}: {name}?)"


def _steer_scale(data: LogData, yaw_steer: CheckResult, tractor_acc: CheckResult, flag: Any) -> None:
    """A scale finding on ``steer`` when the yaw rate is far from its kinematic value u delta / L.

    Judged only when the sign is right and the tractor's a_y against u r raised nothing (then speed
    and yaw rate agree, so the steer is the odd one out); with a_y not applicable the line names the
    yaw rate as the other suspect."""
    if yaw_steer.findings or not yaw_steer.numbers.get("correlation", math.nan) > -SIGN_CORRELATION:
        return
    if yaw_steer.status == STATUS_NOT_APPLICABLE:
        # a steer far too small (rad read as deg) leaves u delta / L below the excitation threshold:
        # judge it when the yaw rate itself turns enough (the correlation does not depend on scale)
        n = yaw_steer.numbers
        rms_yaw = n["slope"] * n["rms_x"] / n["correlation"]
        if not (_enough(Fit(**n), data) and rms_yaw >= MIN_EXCITATION_YAW_RATE_RAD_S):
            return
    if tractor_acc.findings:
        return
    slope = yaw_steer.numbers.get("slope", math.nan)
    low, high = STEER_SCALE_RANGE
    if not (slope > 0 and math.isfinite(slope)) or low <= slope <= high:
        return
    if slope < low and not yaw_steer.numbers.get("correlation", math.nan) >= STEER_SCALE_MIN_CORRELATION:
        return              # the tyres at the limit, not a unit: see STEER_SCALE_MIN_CORRELATION
    factor = 1.0 / slope
    if factor > 40:
        hint = ": a steer in deg read as rad (a factor 57)?"
    elif factor > 1 / low:
        hint = ": a steering-wheel angle without its ratio (scale = 1/ratio)?"
    elif factor < 1 / 20:
        hint = ": a steer in rad read as deg (a factor 57)?"
    else:
        hint = ": a scale applied twice, or a wrong steer_ratio or wheelbase in vehicle.toml?"
    sure = tractor_acc.status != STATUS_NOT_APPLICABLE
    channel = "steer" if sure else "steer or tractor_yaw_rate"
    flag(yaw_steer, "steer",
         f"{channel} is out of scale: tractor_yaw_rate is {slope:.3g} x the kinematic speed x steer / L, "
         f"expected {low:g}-{high:g} (steer reads {factor:.3g} x the road-wheel angle the yaw rate needs{hint})"
         + ("" if sure else f"; the lateral acceleration cannot tell which: {tractor_acc.reason}"),
         'check the unit and scale of steer in sideslip.toml (a road-wheel angle; unit = "deg" for degrees, '
         "scale = 1/ratio for a steering-wheel angle)"
         + ("" if sure else " and the unit of tractor_yaw_rate") + ", and steer_ratio in vehicle.toml")


def _steady_speed(u: np.ndarray, rate_hz: float) -> np.ndarray:
    """(N,) bool: where abs(du/dt) / u <= SLIP_STEADY_SPEED_CHANGE_PER_S, du/dt the central difference
    of u (N,) m/s over SLIP_SPEED_CHANGE_WINDOW_S (False at the ends and where u is missing)."""
    half = max(1, int(round(0.5 * SLIP_SPEED_CHANGE_WINDOW_S * rate_hz)))
    steady = np.zeros(u.shape, dtype=bool)
    if u.size <= 2 * half:
        return steady
    du_dt = (u[2 * half:] - u[:-2 * half]) * rate_hz / (2 * half)
    with np.errstate(invalid="ignore", divide="ignore"):
        steady[half:-half] = np.abs(du_dt) <= SLIP_STEADY_SPEED_CHANGE_PER_S * np.abs(u[half:-half])
    return steady


# log(a_y slope / wheels' ratio) when the speed alone is wrong (wheel_slip_check)
SPEED_SUSPECT_LOG_RANGE = (-0.5, 0.3)


def wheel_slip_check(data: LogData, lat_accel: CheckResult | None = None) -> CheckResult:
    """Median omega R / u per wheel above SLIP_MIN_SPEED_M_S; a slip beyond SLIP_LIMIT is a finding."""
    result = CheckResult("wheel_slip")
    u = data.get("speed")
    wheels = {c: data.get(c) for c in data.channels if is_wheel_speed_channel(c)}
    if u is None or not wheels:
        result.status, result.reason = STATUS_NOT_APPLICABLE, "needs speed and wheel speeds"
        return result
    if data.rolling_radius_m is None or not data.rolling_radius_m > 0:
        result.status, result.reason = STATUS_NOT_APPLICABLE, "needs the rolling radius ([tyre] of vehicle.toml)"
        return result
    with np.errstate(invalid="ignore", divide="ignore"):
        fast = u >= max(SLIP_MIN_SPEED_M_S, data.min_speed_m_s)
        steady = _steady_speed(u, data.rate_hz)
        ratios = {c: w * data.rolling_radius_m / u for c, w in wheels.items()}
    if np.count_nonzero(fast) >= MIN_CHECK_SAMPLES_S * data.rate_hz and \
            np.count_nonzero(fast & steady) < MIN_CHECK_SAMPLES_S * data.rate_hz:
        result.status, result.reason = STATUS_NOT_APPLICABLE, (
            f"fewer than {MIN_CHECK_SAMPLES_S:g} s above {SLIP_MIN_SPEED_M_S:g} m/s without hard braking or "
            f"acceleration (speed changing by more than {100 * SLIP_STEADY_SPEED_CHANGE_PER_S:g} %/s), where "
            "the tyres slip by design")
        return result
    fast &= steady
    medians = {}
    for c, q in ratios.items():
        q = q[fast & np.isfinite(q)]
        if q.size >= MIN_CHECK_SAMPLES_S * data.rate_hz:
            medians[c] = float(np.median(q))
    if not medians:
        result.status, result.reason = STATUS_NOT_APPLICABLE, f"fewer than {MIN_CHECK_SAMPLES_S:g} s above {SLIP_MIN_SPEED_M_S:g} m/s"
        return result
    slips = {c: 1.0 - q for c, q in medians.items()}
    result.numbers = {"median_wheel_over_speed": medians, "median_slip": slips}
    bad = {c: q for c, q in medians.items() if abs(1.0 - q) > SLIP_LIMIT}
    if not bad:
        return result
    result.status = STATUS_FINDING
    all_bad = len(bad) == len(medians) and len(medians) > 1
    ratio = float(np.median(list(bad.values())))
    speed_suspect = False
    if all_bad and lat_accel is not None and lat_accel.status != STATUS_NOT_APPLICABLE:
        slope = lat_accel.numbers.get("slope", math.nan)
        # speed wrong by a factor f: a_y / (u r) = k / f and omega R / u = 1 / f, k the accelerometer's
        # own slope on a right speed: 1.00-1.08 in quasi-steady turns, down to 0.66 sliding (the
        # u beta' term), so slope / ratio = k within exp(-0.5) = 0.61 ... exp(0.3) = 1.35
        speed_suspect = slope > 0 and SPEED_SUSPECT_LOG_RANGE[0] < math.log(slope / ratio) < SPEED_SUSPECT_LOG_RANGE[1]
    if speed_suspect:
        mixup = unit_mixup(1.0 / ratio)
        result.findings.append(Finding(
            "wheel_slip", "speed",
            f"speed reads {1 / ratio:.3g} x the wheel speeds (slip {1 - ratio:.2f} on every wheel) and "
            f"{1 / ratio:.3g} x a_y / r" + (f": {mixup}?" if mixup else ""),
            "check the unit of speed in sideslip.toml" + (' (unit = "km/h")' if mixup == "km/h read as m/s" else "")))
        return result
    names = sorted(bad) if not all_bad else ["every wheel speed"]
    mixup = unit_mixup(ratio)
    channel = "wheel_speed" if all_bad else names[0]
    result.findings.append(Finding(
        "wheel_slip", channel,
        f"{', '.join(names)}: median omega R / u {ratio:.3g} (slip {1 - ratio:.2f}, expected within "
        f"+-{SLIP_LIMIT:g})" + (f": {mixup}?" if mixup else ""),
        "check the unit of the wheel speeds (and of speed) in sideslip.toml and tyre.rolling_radius in vehicle.toml"))
    return result


# -- frozen channels ------------------------------------------------------------------------------
FROZEN_MIN_S = 0.5        # a run of exactly repeated samples this long is examined, s
FROZEN_THROUGHOUT = 0.9   # a run over this share of the moving samples: "constant throughout"
# A run is a finding only when a partner channel says the quantity changed meanwhile: the range
# (max - min, through the ACCEL_SMOOTH_S moving mean, inside the run) of what the partner says the channel
# missed. A quantised channel repeats its value while nothing happens (straight ahead, steady speed;
# the real UAHL car's 1.28 deg/s yaw-rate steps hold for 1.4 s at -35.8 deg/s while its noisy a_y / u
# moves by 0.1 rad/s), and then its partners stay within their noise.
FROZEN_ACCEL_RANGE_M_S2 = 0.5     # yaw rate or a_y frozen: a_y - u r (the accelerometer's own
                                  # u beta' + g sin(phi), near constant) moved by 0.05 g (the real
                                  # car's quantised yaw-rate runs: 0.19 m/s^2 at most; 1.0 missed the
                                  # gentle mu 0.12 lane changes of benchmarks/checks.py)
FROZEN_SPEED_RANGE_M_S = 1.0      # speed or a wheel frozen: the other moved by 3.6 km/h
FROZEN_WHEEL_MIN_M_S = 0.5        # a wheel repeating omega R below this is locked (braking), not frozen
# the steer: a steering robot holds a quantised steer exactly while the vehicle brakes or slides and
# its yaw rate changes; only a yaw rate turning both ways (beyond +-this) needs the steer to move
FROZEN_STEER_YAW_REVERSAL_RAD_S = 0.03
# ... or, with the steer frozen straight ahead (|steer| below FROZEN_STEER_STRAIGHT_RAD), a yaw rate
# turning in from below FROZEN_STEER_YAW_REVERSAL_RAD_S / 3 to above FROZEN_STEER_TURN_IN_RAD_S (a
# turn without steering; a steer stuck at the turn-in of a J-turn)
FROZEN_STEER_STRAIGHT_RAD = 0.005
FROZEN_STEER_TURN_IN_RAD_S = 0.05


def _frozen_runs(v: np.ndarray, min_samples: int) -> list[tuple[int, int]]:
    """[start, end) index pairs of the runs of at least ``min_samples`` exactly repeated finite values."""
    v = np.asarray(v, dtype=float)
    if v.size < 2:
        return []
    with np.errstate(invalid="ignore"):
        same = np.diff(v) == 0.0
    return [(a, b + 1) for a, b in _runs(same) if b + 1 - a >= min_samples]


def _frozen_partner(data: LogData, channel: str) -> tuple[str, Any, float, str] | None:
    """What says ``channel`` missed a change: (what, f(frozen value) -> (N,) what it missed, range
    threshold, unit), or None when nothing can tell (the steer: see :func:`frozen_check`)."""
    u = data.get("speed")
    if u is None:
        return None
    for unit in data.unit_prefixes:
        a, r = data.get(f"{unit}_lat_accel"), data.get(f"{unit}_yaw_rate")
        if channel == f"{unit}_yaw_rate" and a is not None:
            return (f"{unit}_lat_accel - speed x {unit}_yaw_rate", lambda value: a - u * value,
                    FROZEN_ACCEL_RANGE_M_S2, "m/s^2")
        if channel == f"{unit}_lat_accel" and r is not None:
            return f"speed x {unit}_yaw_rate", lambda value: u * r - value, FROZEN_ACCEL_RANGE_M_S2, "m/s^2"
    radius = data.rolling_radius_m
    if not (radius and radius > 0):
        return None
    if channel == "speed":
        wheels = [data.get(c) for c in data.channels if is_wheel_speed_channel(c)]
        if wheels:
            with np.errstate(invalid="ignore"):
                wheel_u = np.nanmax(np.vstack(wheels), axis=0) * radius    # braked wheels may lock
            return "the fastest wheel speed x R", lambda value: wheel_u - value, FROZEN_SPEED_RANGE_M_S, "m/s"
    elif is_wheel_speed_channel(channel):
        return "speed", lambda value: u - value * radius, FROZEN_SPEED_RANGE_M_S, "m/s"
    return None


def frozen_check(data: LogData) -> CheckResult:
    """Channels that repeat one value exactly for FROZEN_MIN_S or longer (while moving) when a partner
    channel says the quantity changed meanwhile: a sensor or its CAN message stuck, the logger
    repeating the last value; an unplugged sensor reading a constant throughout. Numbers: per channel
    its runs (start_s, end_s, value, partner, partner_range). The reference (lateral_speed,
    sideslip) is judged against the estimates instead; roll rates are not judged."""
    result = CheckResult("frozen")
    t = np.asarray(data.time_s, dtype=float)
    moving = data.moving()
    if not moving.any():
        result.status, result.reason = STATUS_NOT_APPLICABLE, "the vehicle does not move"
        return result
    width = max(int(round(ACCEL_SMOOTH_S * data.rate_hz)), 1)
    min_samples = max(int(round(FROZEN_MIN_S * data.rate_hz)), 2)
    r1 = data.get(f"{data.unit_prefixes[0]}_yaw_rate") if data.unit_prefixes else None
    per: dict[str, list[dict[str, Any]]] = {}
    for channel in data.channels:
        v = data.get(channel)
        runs = _frozen_runs(v, min_samples)
        if not runs or (partner := _frozen_partner(data, channel) if channel != "steer" else
                        (None if r1 is None else ("tractor_yaw_rate", lambda value: r1,
                                                  FROZEN_STEER_YAW_REVERSAL_RAD_S, "rad/s"))) is None:
            continue
        what_moved, missed, limit, unit = partner
        for a, b in runs:
            span = np.zeros(t.shape, dtype=bool)
            span[a:b] = True
            span &= moving
            value = float(v[a]) + 0.0       # no -0
            if np.count_nonzero(span) < min_samples:
                continue
            inner = span.copy()        # where the moving mean sees the run only
            inner[:a + width // 2] = False
            inner[max(b - width // 2, 0):] = False
            if is_wheel_speed_channel(channel) and abs(value) * float(data.rolling_radius_m) < FROZEN_WHEEL_MIN_M_S:
                continue    # a locked wheel
            q = moving_average(missed(value), width)[inner]
            q = q[np.isfinite(q)]
            if q.size < min_samples // 2:
                continue
            amount = float(q.max() - q.min())
            if channel == "steer":
                turn_in = (abs(value) <= FROZEN_STEER_STRAIGHT_RAD and np.abs(q).min() <= limit / 3
                           and np.abs(q).max() >= FROZEN_STEER_TURN_IN_RAD_S)
                moved = (q.max() >= limit and q.min() <= -limit) or turn_in
            else:
                moved = amount >= limit
            per.setdefault(channel, []).append({"start_s": float(t[a]), "end_s": float(t[b - 1]), "value": value,
                                                "partner": what_moved, "partner_range": amount})
            if not moved:
                continue
            own = canonical_unit(channel) or ""
            change = (f"{what_moved} turns (from {q.min():+.3g} to {q.max():+.3g} {unit})"
                      if channel == "steer" else f"{what_moved} changes by {amount:.3g} {unit}")
            if np.count_nonzero(span) >= FROZEN_THROUGHOUT * np.count_nonzero(moving):
                what = (f"{channel} is constant ({value:.4g} {own}) throughout the log "
                        f"({t[a]:.2f}-{t[b - 1]:.2f} s) while {change}")
                fix = f"an unplugged sensor or the wrong signal: check the sensor and the source of {channel} in sideslip.toml"
            else:
                what = (f"{channel} is frozen at {value:.4g} {own} over {t[a]:.2f}-{t[b - 1]:.2f} s "
                        f"({t[b - 1] - t[a]:.2f} s) while {change}")
                fix = ("a sensor or its message stuck (the logger repeating its last value): check the sensor and "
                       "the logger, or give a [[manoeuvre]] window without that span")
            result.findings.append(Finding("frozen", channel, what, fix))
            break           # one finding per channel: its first frozen run that matters
    result.numbers = {"runs": per}
    result.status = STATUS_FINDING if result.findings else STATUS_OK
    return result


# -- clock offset between sources ------------------------------------------------------------------
# Two loggers not synchronised (an INS recording the yaw rate, a_y and the reference, the vehicle CAN
# the steer and the wheel speeds): the yaw rate against the one the wheels give, (omega_right -
# omega_left) summed over unit 1's axles (proportional to r: the right wheels run faster in a left
# turn), has no physical lag; its best lag is the offset between the two sources.
# Both are compared high-passed (minus their CLOCK_HIGHPASS_S moving mean: a steady corner's constant
# yaw rate correlates with itself at any lag) over the samples of steady speed (_steady_speed: slip
# control and ABS make the wheels' difference follow the brakes; the shipped ASC slip-control braking
# corner gave a lag of 0.36 s on one clock before), and need a transient: an RMS of the high-passed
# yaw rate of CLOCK_MIN_YAW_CHANGE_RAD_S.
CLOCK_HIGHPASS_S = 2.0
CLOCK_MIN_YAW_CHANGE_RAD_S = 0.005
CLOCK_OFFSET_S = 0.1           # a best lag this large (10 samples at 100 Hz): finding
CLOCK_MAX_LAG_S = 1.0          # searched either way, s
CLOCK_MIN_CORRELATION = 0.8    # the lag is trusted only where the two agree this well at it


def wheel_yaw_signal(data: LogData) -> np.ndarray | None:
    """(N,) rad/s x track / R (unscaled): the sum over unit 1's axles with both wheel speeds of omega
    right - omega left, which is proportional to its yaw rate; None without such an axle."""
    tags = sorted({m.group(1) for c in data.channels if (m := WHEEL_SPEED_PATTERN.fullmatch(c)) and m.group(1)[0] == "1"})
    diffs = [data.get(f"wheel_speed_{tag}r") - data.get(f"wheel_speed_{tag}l") for tag in tags
             if f"wheel_speed_{tag}r" in data.channels and f"wheel_speed_{tag}l" in data.channels]
    return np.sum(diffs, axis=0) if diffs else None


def clock_check(data: LogData) -> CheckResult:
    """The tractor yaw rate against the wheel speeds' left-right difference, both through the
    ACCEL_SMOOTH_S moving mean and high-passed (CLOCK_HIGHPASS_S), at steady speed, best lag within
    +-CLOCK_MAX_LAG_S: a lag of CLOCK_OFFSET_S or more with correlation >= CLOCK_MIN_CORRELATION
    means the two come from clocks that disagree."""
    result = CheckResult("clock_offset")
    r = data.get(f"{data.unit_prefixes[0]}_yaw_rate") if data.unit_prefixes else None
    w = wheel_yaw_signal(data)
    if r is None or w is None:
        result.status, result.reason = STATUS_NOT_APPLICABLE, "needs tractor_yaw_rate and unit 1's left and right wheel speeds"
        return result
    width = max(int(round(ACCEL_SMOOTH_S * data.rate_hz)), 1)
    long = max(int(round(CLOCK_HIGHPASS_S * data.rate_hz)), width + 1)
    fast = data.moving()
    u = data.get("speed")
    with np.errstate(invalid="ignore"):
        fast &= (u >= SLIP_MIN_SPEED_M_S) & _steady_speed(u, data.rate_hz)
    r_s = moving_average(r, width) - moving_average(r, long)
    w_s = moving_average(w, width) - moving_average(w, long)
    fit, lag = lagged_fit(w_s, r_s, fast, -int(round(CLOCK_MAX_LAG_S * data.rate_hz)))
    lag_s = lag / data.rate_hz
    result.numbers = {**fit.numbers(), "lag_s": round(lag_s, 6)}
    rms_r = fit_through_origin(r_s, r_s, fast).rms_x
    result.numbers["rms_yaw_rate_change"] = rms_r
    if not _enough(fit, data):
        result.status, result.reason = STATUS_NOT_APPLICABLE, (
            f"fewer than {MIN_CHECK_SAMPLES_S:g} s above {SLIP_MIN_SPEED_M_S:g} m/s at steady speed")
    elif not rms_r >= CLOCK_MIN_YAW_CHANGE_RAD_S:
        result.status, result.reason = STATUS_NOT_APPLICABLE, (
            f"too little change of yaw rate at steady speed (RMS {rms_r:.3g} < {CLOCK_MIN_YAW_CHANGE_RAD_S:g} rad/s)")
    elif not abs(fit.correlation) >= CLOCK_MIN_CORRELATION:
        result.status, result.reason = STATUS_NOT_APPLICABLE, (
            f"the wheel speeds follow the yaw rate too loosely to time it (correlation {fit.correlation:+.2f})")
    elif abs(lag_s) >= CLOCK_OFFSET_S:
        behind = lag_s > 0
        result.status = STATUS_FINDING
        result.findings.append(Finding(
            "clock_offset", "tractor_yaw_rate",
            f"tractor_yaw_rate {'lags' if behind else 'leads'} the wheel speeds by {abs(lag_s):.2f} s "
            f"(cross-correlation of the yaw rate against the wheels' left-right difference, {fit.correlation:+.2f} "
            "at that lag; no lag is physical): the source of the yaw rate (an INS or a second logger) and the CAN "
            f"of the wheel speeds are on clocks {abs(lag_s):.2f} s apart",
            f"synchronise the loggers (or shift the timestamps of the {'yaw rate' if behind else 'wheel speed'}'s source "
            f"by {-lag_s:+.2f} s before the run): the observers see the steer and the responses out of step"))
    return result


def pre_estimation_checks(data: LogData) -> list[CheckResult]:
    """Every check that needs the aligned channels only, in a fixed order."""
    consistency = consistency_checks(data)
    slips = wheel_slip_check(data, consistency[0])
    tractor_acc = consistency[0]
    if any(f.channel == "speed" for f in slips.findings) and tractor_acc.findings:
        # the same factor, already named on speed by the wheel slips: one finding, not two
        tractor_acc.findings = [f for f in tractor_acc.findings if "x speed x" not in f.message]
        tractor_acc.status = STATUS_FINDING if tractor_acc.findings else STATUS_OK
    return [range_check(data), coverage_check(data), *consistency, slips, frozen_check(data), clock_check(data)]


def nis_check(diagnostics: Mapping[str, Mapping[str, Any]]) -> CheckResult:
    """Per observer: mean NIS against the mean number of measurements per update (``filters.driver``)."""
    result = CheckResult("nis")
    per: dict[str, Any] = {}
    for observer, diag in diagnostics.items():
        nis = diag.get("nis_mean")
        steps = int(diag.get("steps") or 0)
        if nis is None or steps <= 0:
            continue
        skipped = diag.get("skipped_by_channel") or {}
        used = [c for c in diag.get("channels_used", MEASUREMENT_CHANNELS)]
        updates = sum(max(steps - int(skipped.get(c, 0)), 0) for c in used)
        m = updates / steps
        gated = int(diag.get("gated_measurements") or 0)
        per[observer] = {"nis_mean": float(nis), "measurements_per_update": m,
                         "ratio": float(nis) / m if m > 0 else math.nan,
                         "gated_fraction": gated / updates if updates > 0 else 0.0}
    result.numbers = {"observers": per, "limit_ratio": NIS_FACTOR, "limit_gated_fraction": GATED_FRACTION}
    if not per:
        result.status, result.reason = STATUS_NOT_APPLICABLE, "no observer updated"
        return result
    # Only when even the best-fitting observer cannot explain the measurements: one observer far
    # above (the linear KF in a braking corner at the limit, ratio 5 on the field suite) is that
    # observer's model at its limits, which the RMS table shows; every observer far above is the data.
    # The innovation gate (on in the presets) caps each row's NIS near gate^2, so a share of gated
    # rows far above a clean log's (none at 10 sigma on the field and paper suites) says the same.
    misfit = lambda v: v["ratio"] > NIS_FACTOR or v["gated_fraction"] > GATED_FRACTION
    best = min(per.items(), key=lambda item: item[1]["ratio"])
    if all(misfit(v) for v in per.values()):
        result.status = STATUS_FINDING
        result.findings.append(Finding(
            "nis", "measurements",
            f"every observer's mean NIS is above {NIS_FACTOR:g} x its measurements per update or more than "
            f"{GATED_FRACTION:.0%} of its measurements were gated (lowest NIS: {best[0]} "
            f"{best[1]['nis_mean']:.3g} for {best[1]['measurements_per_update']:.1f} measurements, "
            f"{best[1]['gated_fraction']:.0%} gated): the measurements do not fit the vehicle model",
            "check the units, signs and DBC (byte order, factor) of the measurement channels, and vehicle.toml"))
    return result


def reference_sign_check(beta_ref_rad: np.ndarray, estimates_rad: Mapping[str, np.ndarray], valid: np.ndarray,
                         rate_hz: float, reference_channel: str,
                         inverted: Mapping[str, bool] | None = None, earlier_findings: int = 0) -> CheckResult:
    """The reference sideslip against each observer's estimate (all (N,) rad, ``valid`` (N,) bool the
    samples that count for the RMS), both through a 0.25 s moving mean.

    Sign: a finding on ``reference_channel`` when every observer with an estimate (at least two)
    turns against it (uncentred correlation below ``SIGN_CORRELATION``, their median below
    ``REFERENCE_MEDIAN_CORRELATION``); one observer may fail against a right reference (the KF in a
    braking corner), so one alone never makes a finding. Scale: with the median correlation above
    +0.5, the median slope of the estimates on the reference outside ``REFERENCE_SCALE_RANGE`` (deg vs
    rad). Not applicable after ``earlier_findings`` (the checks before estimation found something):
    the observers ran on channels already found wrong."""
    result = CheckResult("reference_vs_estimates")
    ref = np.asarray(beta_ref_rad, dtype=float)
    use = np.asarray(valid, dtype=bool) & np.isfinite(ref)
    width = max(int(round(REFERENCE_SMOOTH_S * rate_hz)), 1)
    ref_s = moving_average(ref, width)
    per: dict[str, Any] = {}
    slopes: dict[str, float] = {}
    rms_est: list[float] = []
    lags: dict[str, tuple[float, float]] = {}      # observer -> (s the reference lags it, correlation there)
    max_lag = int(round(REFERENCE_MAX_LAG_S * rate_hz))
    long = max(int(round(CLOCK_HIGHPASS_S * rate_hz)), width + 1)
    ref_hp = ref_s - moving_average(ref, long)
    for observer, beta in estimates_rad.items():
        est_s = moving_average(np.asarray(beta, dtype=float), width)
        fit = fit_through_origin(ref_s, est_s, use)
        if fit.samples == 0 or not math.isfinite(fit.correlation):
            continue
        per[observer], slopes[observer] = fit.correlation, fit.slope
        rms_est.append(abs(fit.slope * fit.rms_x / fit.correlation) if fit.correlation else 0.0)
        at, lag = lagged_fit(est_s - moving_average(np.asarray(beta, dtype=float), long), ref_hp, use, -max_lag)
        lags[observer] = (lag / rate_hz if abs(lag) < max_lag else math.nan, at.correlation)
    ref_fit = fit_through_origin(ref_s, ref_s, use)
    result.numbers = {"reference_channel": reference_channel, "correlation": per, "slope": slopes,
                      "lag_s": {o: v[0] for o, v in lags.items()},
                      "lag_correlation": {o: v[1] for o, v in lags.items()},
                      "rms_reference_rad": ref_fit.rms_x, "samples": ref_fit.samples}
    if reference_channel not in ("lateral_speed", "sideslip"):
        result.status, result.reason = STATUS_NOT_APPLICABLE, "no reference sideslip"
        return result
    if earlier_findings:
        result.status, result.reason = STATUS_NOT_APPLICABLE, "the checks before estimation had findings"
        return result
    if len(per) < 2:
        result.status, result.reason = STATUS_NOT_APPLICABLE, "needs the estimates of two observers or more"
        return result
    if ref_fit.samples < MIN_CHECK_SAMPLES_S * rate_hz:
        result.status, result.reason = STATUS_NOT_APPLICABLE, f"fewer than {MIN_CHECK_SAMPLES_S:g} s of counted samples"
        return result
    if not (ref_fit.rms_x > 0 and float(np.median(rms_est)) >= MIN_EXCITATION_SIDESLIP_RAD):
        result.status, result.reason = STATUS_NOT_APPLICABLE, "too little sideslip to judge the reference"
        return result
    median = float(np.median(list(per.values())))
    slope = float(np.median(list(slopes.values())))
    result.numbers.update({"median_correlation": median, "median_slope": slope})
    listed = ", ".join(f"{o} {c:+.2f}" for o, c in per.items())
    if all(c < SIGN_CORRELATION for c in per.values()) and median < REFERENCE_MEDIAN_CORRELATION:
        fix = (f"remove invert = true from {reference_channel} in sideslip.toml" if (inverted or {}).get(reference_channel)
               else f"set invert = true for {reference_channel} in sideslip.toml")
        what = "an INS with y to the right" if reference_channel == "lateral_speed" else "a sensor positive to the right"
        result.findings.append(Finding(
            "reference_vs_estimates", reference_channel,
            f"{reference_channel} looks inverted: the reference sideslip turns against every observer's estimate "
            f"(correlation {listed}), so the RMS measures the sign, not the observers",
            f"{fix} ({what}?)"))
    elif median > -SIGN_CORRELATION and not REFERENCE_SCALE_RANGE[0] <= slope <= REFERENCE_SCALE_RANGE[1]:
        low, high = REFERENCE_SCALE_RANGE
        factor = 1.0 / slope
        hint = (" (a factor 57: deg read as rad?)" if factor > 20 else " (a factor 57: rad read as deg?)" if factor < 1 / 20
                else "")
        unit = ('unit = "deg" for degrees, "rad" for radians' if reference_channel == "sideslip"
                else "its unit and scale, and [ins]")
        if reference_channel == "lateral_speed" and not hint:
            hint = _mixup_hint(factor, SPEED_MIXUPS)
            if "km/h read as m/s" in hint:
                unit = 'unit = "km/h" if the INS gives km/h'
            elif "mph read as m/s" in hint:
                unit = 'unit = "mph" if the INS gives mph'
        result.findings.append(Finding(
            "reference_vs_estimates", reference_channel,
            f"{reference_channel} is out of scale: the reference sideslip is {factor:.3g} x the observers' estimates "
            f"(median slope {slope:.3g}, expected {low:g}-{high:g}){hint}",
            f"check the unit of {reference_channel} in sideslip.toml ({unit})"))
    elif max(abs(c) for c in per.values()) < UNRELATED_CORRELATION:
        what = ("a lateral speed in the navigation frame (north/east) instead of the vehicle's, a wrong [ins] "
                "position, or another signal" if reference_channel == "lateral_speed" else "another signal")
        result.findings.append(Finding(
            "reference_vs_estimates", reference_channel,
            f"the reference sideslip from {reference_channel} follows none of the observers' estimates "
            f"(correlation {listed}): {what}, so the RMS says nothing about the observers",
            f"check the source, frame and unit of {reference_channel} in sideslip.toml"))
    if not result.findings and len(lags) >= 2:
        values = [v[0] for v in lags.values()]
        behind = all(v >= REFERENCE_LAG_S for v in values)
        if (behind or all(v <= -REFERENCE_LAG_S for v in values)) and \
                max(values) - min(values) <= REFERENCE_LAG_SPREAD_S and \
                all(c >= REFERENCE_LAG_MIN_CORRELATION for _lag, c in lags.values()):
            lag_s = float(np.median(values))
            listed = ", ".join(f"{o} {v[0]:+.2f} s" for o, v in lags.items())
            result.findings.append(Finding(
                "reference_vs_estimates", reference_channel,
                f"{reference_channel} {'lags' if behind else 'leads'} every observer's estimate by {abs(lag_s):.2f} s "
                f"(cross-correlation: {listed}): the reference's logger (an INS) and the CAN are on clocks "
                f"{abs(lag_s):.2f} s apart, so the RMS measures the offset too",
                f"synchronise the loggers (or shift the timestamps of {reference_channel}'s source by {-lag_s:+.2f} s "
                "before the run)"))
    if result.findings:
        result.status = STATUS_FINDING
    return result


def findings_of(results: Sequence[CheckResult]) -> list[Finding]:
    return [f for r in results for f in r.findings]


def checks_summary(results: Sequence[CheckResult]) -> dict[str, Any]:
    """The ``checks`` section of summary.json: every check, its status and numbers, and the findings."""
    findings = findings_of(results)
    return {
        "findings": len(findings),
        "messages": [f.text() for f in findings],
        "checks": [r.to_dict() for r in results],
    }
