"""The tyre laws, written once: the numpy reference (``filters.tyres``) calls them on arrays, the
compiled kernels (``filters.compiled.laws``) inline them on scalars.

Plain functions of numbers: arithmetic, ``np.tan``, ``np.sqrt``, ``np.exp``, ``np.minimum``,
``np.maximum`` and nothing else (no ``np.where``, no ``np.clip``, no indexing, no keyword
arguments), which numpy evaluates element-wise on arrays that broadcast and numba in nopython mode
on scalars, with the same IEEE results. Every argument is a number or an array of them; none is
modified. The physics and the open points of each law are in ``filters.tyres``' module docstring
and docs/fancher.md; signs ISO 8855 (a positive slip angle gives a negative lateral force).

Changing a law here changes both engines. numba's on-disk cache tracks the source file of a kernel,
not this file: after editing it, delete ``filters/compiled/__pycache__`` (or touch
``filters/compiled/kernels.py``) so that the kernels are rebuilt.
"""

from __future__ import annotations

import numpy as np

TINY = 1e-300      # a divisor's floor: only ever divides a zero numerator (see fancher_factors)


# ---- linear (paper Eq. 1) and linear adaptive (Eq. 4) -----------------------------------------

def linear_force(stiffness, alpha):
    """F = -C alpha: axle lateral force N from the (secant) cornering stiffness C N/rad and the
    slip angle alpha rad."""
    return -stiffness * alpha


def adaptive_raw_stiffness(c0, share, dc):
    """C = C0 + w dC (Eq. 4): the axle's nominal stiffness C0 N/rad plus its share w (of its
    adaptive group's nominal stiffness) of the group's stiffness change dC N/rad, before the guard."""
    return c0 + share * dc


def adaptive_stiffness(c0, share, dc, min_fraction, max_fraction):
    """adaptive_raw_stiffness held within [min_fraction, max_fraction] x C0 (the guard of
    filters.tyres.AdaptiveLinearTyres), N/rad."""
    return np.minimum(np.maximum(c0 + share * dc, min_fraction * c0), max_fraction * c0)


# ---- Fancher (Eq. 6) --------------------------------------------------------------------------

def friction_terms(mu0, ratio, vf, speed, mu0_min, ratio_min, ratio_max, vf_min):
    """(mu_f, mu0 - mu_f, -u / V_f) of the friction states mu0, mu_f/mu0, V_f m/s at the speed u m/s,
    after the guards mu0 >= mu0_min, ratio_min <= mu_f/mu0 <= ratio_max, V_f >= vf_min: the
    friction law mu = mu_f + (mu0 - mu_f) exp(-V_s / V_f) is then muf + dmu exp(rate V_s / u)."""
    mu0 = np.maximum(mu0, mu0_min)
    muf = mu0 * np.minimum(np.maximum(ratio, ratio_min), ratio_max)
    return muf, mu0 - muf, -speed / np.maximum(vf, vf_min)


def fancher_slip_terms(slip, c2, normal_load, slip_min, slip_max):
    """The terms of a tyre that depend on its longitudinal slip only (constant over a step):
    (lambda, lambda^2, (C2 lambda)^2, F_z (1 - lambda) / 2, 1 / (1 - lambda)) for the slip
    lambda = 1 - omega R / u clipped to [slip_min, slip_max], C2 N/unit slip, F_z N.
    At lambda = 1 the last is 1 / TINY: it only multiplies x_n^2 = 0 there."""
    lam = np.minimum(np.maximum(slip, slip_min), slip_max)
    one_m = 1.0 - lam
    sx = c2 * lam
    return lam, lam * lam, sx * sx, 0.5 * normal_load * one_m, 1.0 / np.maximum(one_m, TINY)


def fancher_factors(tan_alpha, lam2, sx2, c1, normal_load, half_load, inv_one_m, muf, dmu, rate):
    """(elastic / S', sliding / |(lambda, tan alpha)|) of one tyre: the forces are
    F_x = -(k_e C2 lambda + k_s lambda), F_y = -(k_e C1 tan alpha + k_s tan alpha).

    With S' = |(C2 lambda, C1 tan alpha)| (the elastic terms times 1 - lambda), the sliding speed
    V_s = u sqrt(lambda^2 + tan^2 alpha), mu = mu_f + (mu0 - mu_f) exp(-V_s / V_f) and the adhesion
    length x_n = mu F_z (1 - lambda) / (2 S') held at 1: the elastic (adhesion) force S x_n^2 =
    S' x_n^2 / (1 - lambda) along the stiffness-weighted slip, the sliding force mu F_z (1 - x_n)
    along the sliding velocity (filters.tyres, the open points settled). The slip terms come from
    fancher_slip_terms, (muf, dmu, rate) from friction_terms; c1 N/rad, normal_load F_z N.
    No slip at all (S' = 0) gives (0, 0): every divisor is held at TINY where its numerator is 0.
    """
    ta2 = tan_alpha * tan_alpha
    s = np.sqrt(sx2 + c1 * c1 * ta2)
    s_safe = np.maximum(s, TINY)
    slide = np.sqrt(lam2 + ta2)
    mu = muf + dmu * np.exp(rate * slide)
    xc = np.minimum(mu * half_load / s_safe, 1.0)
    elastic = s * xc * xc * inv_one_m
    sliding = mu * normal_load * (1.0 - xc)
    return elastic / s_safe, sliding / np.maximum(slide, TINY)


def fancher_lateral_force(alpha, lam2, sx2, c1, normal_load, half_load, inv_one_m, muf, dmu, rate):
    """F_y N of one tyre at the slip angle alpha rad (fancher_factors for the other arguments)."""
    ta = np.tan(alpha)
    k_e, k_s = fancher_factors(ta, lam2, sx2, c1, normal_load, half_load, inv_one_m, muf, dmu, rate)
    return -(k_e * (c1 * ta) + k_s * ta)


# The laws in the order filters.compiled.laws compiles them (a law calls only the ones before it).
LAWS = ("linear_force", "adaptive_raw_stiffness", "adaptive_stiffness", "friction_terms", "fancher_slip_terms",
        "fancher_factors", "fancher_lateral_force")
