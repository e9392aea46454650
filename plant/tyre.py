"""The plant's own Fancher combined-slip tyre (docs/fancher.md): one tyre on floats
(``fancher_force``, what the equations of motion call per wheel: numpy's per-call cost exceeds
the arithmetic on a vehicle's 4-16 wheel positions) and vectorised over tyres
(``fancher_forces``, for the grid searches). Both spell out the same equations, branch for
branch; tests/plant/test_tyre.py runs every tyre test on both and checks that they agree.

Written independently of the observer side (``filters``). Choices where docs/fancher.md is open:

- friction law: exponential fall from mu0 to muf, mu = muf + (mu0 - muf) exp(-Vs / Vf);
- direction: the adhesion (elastic) part acts along the stiffness-weighted slip (Sx, Sy), the
  sliding part along the sliding velocity (lambda, tan alpha), so that a locked wheel slides
  opposite to its sliding velocity as a brush tyre does (the pure-slip curves are unaffected);
- 1/(1 - lambda) is never formed: with S' = sqrt((C2 lambda)^2 + (C1 tan alpha)^2) the
  adhesion fraction is xn = mu Fz (1 - lambda) / (2 S'), which is finite at lambda = 1 (locked);
- stiffnesses depend on load: C(Fz) = C_static (1 + a) x / (1 + a x), x = Fz / Fz_static.

Sign convention: braking slip lambda > 0 gives a force opposing the wheel's forward motion
(Fx < 0 in the wheel frame); a slip angle alpha > 0 (velocity left of the wheel heading) gives
Fy < 0.
"""

from __future__ import annotations

import math

import numpy as np


def friction_coefficient(sliding_speed, mu0, muf, vf):
    """mu(Vs) = muf + (mu0 - muf) exp(-Vs / Vf) (assumed form, see module docstring)."""
    return muf + (mu0 - muf) * np.exp(-sliding_speed / vf)


def load_factor(fz, fz_static, sensitivity):
    """C(Fz) / C(Fz_static) = (1 + a) x / (1 + a x), x = Fz / Fz_static (0 at Fz = 0); floats or arrays."""
    x = (np.maximum(fz, 0.0) if isinstance(fz, np.ndarray) else max(fz, 0.0)) / fz_static
    return (1.0 + sensitivity) * x / (1.0 + sensitivity * x)


def fancher_force(alpha_tan: float, slip: float, fz: float, speed: float, c1: float, c2: float,
                  mu0: float, muf: float, vf: float) -> tuple[float, float]:
    """Longitudinal and lateral force of one tyre, N (wheel frame): ``fancher_forces`` on floats.

    (Conditional expressions stand for min/max: the same values, NaN included, at less cost.)
    """
    lam = -1.0 if slip < -1.0 else slip         # clip to [-1, 1]
    lam = 1.0 if lam > 1.0 else lam
    fz = 0.0 if fz < 0.0 else fz
    one_minus = 1.0 - lam                       # >= 0; 0 for a locked wheel
    # Vs = V sqrt(lambda^2 + tan^2 alpha)  (sliding speed)
    slide = math.sqrt(lam * lam + alpha_tan * alpha_tan)
    mu = muf + (mu0 - muf) * math.exp(-(speed * slide) / vf)      # friction_coefficient
    # S' = (1 - lambda) S = sqrt((C2 lambda)^2 + (C1 tan alpha)^2)
    sx_p = c2 * lam
    sy_p = c1 * alpha_tan
    s_p = math.sqrt(sx_p * sx_p + sy_p * sy_p)
    mufz = mu * fz
    if s_p < 1e-12:                             # no slip: no direction, all adhesive
        xn, ex, ey = 1.0, 0.0, 0.0
    else:
        # xn = mu Fz / (2 S) = mu Fz (1 - lambda) / (2 S')
        xn = mufz * one_minus / (2.0 * s_p)
        ex, ey = sx_p / s_p, sy_p / s_p
    if xn >= 1.0:
        # F = S: all elastic, along (Sx, Sy) (0 for a locked wheel)
        f_el = s_p / one_minus if one_minus > 1e-12 else 0.0
        f_sl = 0.0
    else:
        # F = S xn^2 + mu Fz (1 - xn): elastic part S xn^2 = (mu Fz)^2 (1 - lambda) / (4 S')
        f_el = mufz * mufz * one_minus / (4.0 * s_p)
        f_sl = mufz * (1.0 - xn)
    if slide > 1e-12:                           # the sliding part acts along (lambda, tan alpha)
        gx, gy = lam / slide, alpha_tan / slide
    else:
        gx, gy = 0.0, 0.0
    return -(f_el * ex + f_sl * gx), -(f_el * ey + f_sl * gy)


def fancher_forces(alpha_tan, slip, fz, speed, c1, c2, mu0, muf, vf):
    """Longitudinal and lateral force of each tyre, N (wheel frame).

    alpha_tan: tan(alpha) (any shape); slip: lambda in [-1, 1], braking positive; fz: normal load
    of the tyre, N (negative is treated as 0: the wheel has lifted); speed: planar speed of the
    contact point, m/s (>= 0); c1, c2: lateral (N/rad) and longitudinal (N per unit slip)
    stiffness at this load; mu0, muf, vf: friction parameters. Returns (fx, fy), same shape.
    """
    lam = np.minimum(np.maximum(slip, -1.0), 1.0)   # clip to [-1, 1] (np.clip costs more on small arrays)
    fz = np.maximum(fz, 0.0)
    one_minus = 1.0 - lam                       # >= 0; 0 for a locked wheel
    # Vs = V sqrt(lambda^2 + tan^2 alpha)  (sliding speed)
    slide = np.sqrt(lam * lam + alpha_tan * alpha_tan)
    mu = friction_coefficient(speed * slide, mu0, muf, vf)
    # S' = (1 - lambda) S = sqrt((C2 lambda)^2 + (C1 tan alpha)^2)
    sx_p = c2 * lam
    sy_p = c1 * alpha_tan
    s_p = np.sqrt(sx_p * sx_p + sy_p * sy_p)
    tiny = s_p < 1e-12
    s_p_safe = np.where(tiny, 1.0, s_p)
    mufz = mu * fz
    # xn = mu Fz / (2 S) = mu Fz (1 - lambda) / (2 S')
    xn = np.where(tiny, 1.0, mufz * one_minus / (2.0 * s_p_safe))
    adhesive = xn >= 1.0
    rolling = one_minus > 1e-12                 # not locked
    one_minus_safe = np.where(rolling, one_minus, 1.0)
    # F = S (xn >= 1): all elastic, along (Sx, Sy) (0 for a locked wheel)
    # F = S xn^2 + mu Fz (1 - xn) (xn < 1): elastic part S xn^2 = (mu Fz)^2 (1 - lambda) / (4 S')
    f_el = np.where(adhesive, np.where(rolling, s_p / one_minus_safe, 0.0),
                    mufz * mufz * one_minus / (4.0 * s_p_safe))
    f_sl = np.where(adhesive, 0.0, mufz * (1.0 - xn))
    ex = np.where(tiny, 0.0, sx_p / s_p_safe)
    ey = np.where(tiny, 0.0, sy_p / s_p_safe)
    sliding = slide > 1e-12
    slide_safe = np.where(sliding, slide, 1.0)
    gx = np.where(sliding, lam / slide_safe, 0.0)
    gy = np.where(sliding, alpha_tan / slide_safe, 0.0)
    fx = -(f_el * ex + f_sl * gx)
    fy = -(f_el * ey + f_sl * gy)
    return fx, fy


def peak_slip(fz, speed, c2, mu0, muf, vf, slip_min, slip_max, n=60):
    """Longitudinal slip of peak braking force (alpha = 0) for each tyre, found on a grid.

    fz, speed, c2: arrays of one shape (per tyre); returns lambda* of that shape, clipped to
    [slip_min, slip_max].
    """
    grid = np.linspace(slip_min, slip_max, n)
    shape = np.shape(fz)
    lam = grid.reshape((n,) + (1,) * len(shape))
    fx, _ = fancher_forces(np.zeros_like(lam * fz), lam + 0.0 * fz, fz + 0.0 * lam, speed + 0.0 * lam,
                           1.0, c2 + 0.0 * lam, mu0, muf, vf)
    best = np.argmax(-fx, axis=0)
    return grid[best]


def peak_lateral_coefficient(fz, c1, speed, mu0, muf_ratio, vf, n=1200):
    """max over alpha of Fy / Fz in pure lateral slip at ``speed`` (scalar inputs).

    With the exponential friction law the lateral force never reaches mu0 Fz: the sliding speed
    grows with the slip angle and pulls mu towards muf. Used to set mu0 from a road friction
    coefficient defined as the peak lateral force coefficient (plant.simulate.road_friction).
    """
    alpha = np.linspace(1e-4, np.radians(45.0), n)
    _, fy = fancher_forces(np.tan(alpha), np.zeros(n), np.full(n, float(fz)), np.full(n, float(speed)),
                           float(c1), 0.0, float(mu0), float(mu0) * muf_ratio, vf)
    return float(np.max(-fy) / fz)
