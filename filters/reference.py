"""Quantities the pipeline derives from measured speeds: wheel slips, reference sideslip, RMS window.

These are the measurement-side physics of the paper's Section 5.1: the FUKF's mean longitudinal
wheel slip per axle (inputs of Eq. 7) from wheel speeds and the INS forward speed, and the
reference sideslip from the INS forward and lateral speeds, moved to the tractor CoG.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from filters.layout import AXLE_TAGS, wheel_speed_channels

# Below this forward speed a slip ratio is meaningless (0/0); slips are NaN there.
SLIP_MIN_SPEED_M_S = 0.5


def axle_slips(
    speed_m_s: np.ndarray,
    wheel_speeds_rad_s: Mapping[str, np.ndarray],
    rolling_radius_m: float,
    axle_tags: tuple[str, ...] = AXLE_TAGS,
) -> dict[str, np.ndarray]:
    """Mean longitudinal slip of each axle, unitless, braking positive.

    Per wheel (docs/fancher.md): lambda = 1 - omega R / u, with omega the wheel's angular speed (rad/s),
    R the rolling radius (m) and u the vehicle's forward speed (m/s). The axle's value is the mean
    over those of its wheels that have a sample (paper Eq. 6: "mean longitudinal wheel slip of the
    tyres of that axle"). Wheels left and right of an axle see u -/+ r*track/2; their mean is u, so
    the yaw-rate terms cancel in the mean.

    ``axle_tags`` are the vehicle's axles (``vehicle.axle_tags``; default the paper's five), whose
    wheels are ``wheel_speed_<tag>l`` and ``wheel_speed_<tag>r``.
    Returns ``{tag: (N,)}`` for every tag (``{"1f": ..., "1r": ..., "2f": ..., "2m": ..., "2r": ...}``
    for the paper's vehicle); an axle with no wheel-speed
    channel at all, or a sample where none of its wheels has a value or u < 0.5 m/s, is NaN.
    Values are limited to [-1, 1] (a locked wheel is 1; spinning faster than twice the road speed
    is clipped at -1).
    """
    u = np.asarray(speed_m_s, dtype=float)
    slow = ~(np.abs(u) >= SLIP_MIN_SPEED_M_S)
    safe_u = np.where(slow, np.nan, u)
    slips: dict[str, np.ndarray] = {}
    for tag in axle_tags:
        per_wheel = [
            1.0 - np.asarray(wheel_speeds_rad_s[name], dtype=float) * rolling_radius_m / safe_u
            for name in wheel_speed_channels(tag)
            if name in wheel_speeds_rad_s
        ]
        if not per_wheel:
            slips[tag] = np.full(u.shape, np.nan)
            continue
        stacked = np.vstack(per_wheel)
        count = np.sum(np.isfinite(stacked), axis=0)
        total = np.nansum(stacked, axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        slips[tag] = np.clip(mean, -1.0, 1.0)
    return slips


def reference_sideslip(
    speed_m_s: np.ndarray,
    lateral_speed_m_s: np.ndarray,
    yaw_rate_rad_s: np.ndarray | None,
    roll_rate_rad_s: np.ndarray | None,
    ins_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Tractor sideslip at its CoG from INS velocities, rad (ISO 8855: positive left).

    The INS at r = (x, y, z) from the CoG measures v_ins = v_cog + omega x r with
    omega = (p, q, r) (roll, pitch, yaw rate). Hence, with the pitch rate q taken as zero,
        v_x,cog = v_x,ins + r y
        v_y,cog = v_y,ins - r x + p z
        beta    = atan2(v_y,cog, v_x,cog)
    A missing yaw or roll rate sample leaves its correction out only where the offset needs it.
    """
    x, y, z = (float(c) for c in ins_offset_m)
    vx = np.asarray(speed_m_s, dtype=float).copy()
    vy = np.asarray(lateral_speed_m_s, dtype=float).copy()
    if yaw_rate_rad_s is not None and (x != 0.0 or y != 0.0):
        r = np.asarray(yaw_rate_rad_s, dtype=float)
        vx = vx + r * y
        vy = vy - r * x
    if roll_rate_rad_s is not None and z != 0.0:
        vy = vy + np.asarray(roll_rate_rad_s, dtype=float) * z
    return np.arctan2(vy, vx)


@dataclass(frozen=True)
class RmsStats:
    rms_deg: float
    max_abs_deg: float
    samples: int


# An RMS over less than this much counted time is mostly the observers' start transient (they start
# from zero sideslip and p0, and the adaptive stiffnesses need seconds to move): it gets a warning.
SHORT_RMS_SPAN_S = 2.0


def rms_mask(
    time_s: np.ndarray,
    speed_m_s: np.ndarray,
    beta_ref_rad: np.ndarray,
    min_speed_m_s: float,
    window_s: tuple[float, float] | None = None,
) -> np.ndarray:
    """Samples that count for the RMS: speed >= min_speed, reference present, inside the window.

    ``window_s`` is (start, end) in seconds from the log's start, both ends included.
    """
    t = np.asarray(time_s, dtype=float)
    u = np.asarray(speed_m_s, dtype=float)
    mask = (u >= min_speed_m_s) & np.isfinite(np.asarray(beta_ref_rad, dtype=float))
    if window_s is not None:
        mask &= (t >= window_s[0]) & (t <= window_s[1])
    return mask


def rms_stats(error_deg: np.ndarray, valid: np.ndarray) -> RmsStats:
    """RMS and largest absolute error over the valid samples where the error is finite."""
    e = np.asarray(error_deg, dtype=float)[np.asarray(valid, dtype=bool)]
    e = e[np.isfinite(e)]
    if e.size == 0:
        return RmsStats(float("nan"), float("nan"), 0)
    return RmsStats(float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e))), int(e.size))


def wrap_angle_rad(angle: np.ndarray) -> np.ndarray:
    """Angle difference folded into (-pi, pi]."""
    return -((-np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi)
