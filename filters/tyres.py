"""Tyre laws that plug into the one yaw-roll model (``filters.model``): linear, linear adaptive, Fancher.

A law maps axle slip angles alpha (B,S,nf) rad and its extra ("augmented") states (B,S,na) to the
nf axle lateral forces F (B,S,nf) N, ISO 8855 signs (a positive slip angle gives a negative force).
B is the vehicle-variant axis, S the sigma-point (or any) axis, nf the vehicle's axles (5 for the
paper's vehicle). Every size comes from the :class:`TyreContext` (built from the vehicle), never from
a module constant; ``law.extra_state_names(ctx)`` names the extra states. Laws with analytic partial
derivatives (``jacobians``) serve the EKF.

Linear (KF, paper Eq. 1): F_n = -C_alpha0,n alpha_n.

Linear adaptive (LAEKF/LAUKF/LAUKFe, Eq. 4): F_n = -(C_alpha0,n + w_n dC_g(n)) alpha_n with one state
per adaptive group of the vehicle (``ctx.group_state_names``; dC_1f, dC_1r, dC_2 for the paper's
vehicle). The paper defines C_alpha,2 = C_2f + C_2m + C_2r; we share a group's single dC between its
axles *in proportion to their nominal stiffness* (w_k = C0_k / sum over the group), so the group's
total stiffness is C0_g + dC_g as the paper's definition requires.

Fancher (FUKF, Eq. 6): F_n = N_n g_F(alpha_n, lambda_n, F_zs,n / N_n, u) per tyre, friction states
mu0, mu_f/mu0, V_f common to all axles. It needs the vehicle's [tyre] table (C1, C2): without it the
FUKF is unavailable (``filters.observers`` raises ObserverUnavailable for that observer only). The reconstruction of ``docs/fancher.md``, with
its open points settled as follows (each checked in ``tests/filters/test_tyre_laws.py``):

* friction law: mu = mu_f + (mu0 - mu_f) exp(-V_s / V_f). The exponential reproduces docs/fancher.md's
  sanity values (F_y/F_z = 0.12, 0.24, 0.47, 0.62, 0.65 at 1, 2, 4, 8, 15 deg) within 0.006; the rational
  alternative mu0 - (mu0 - mu_f) V_s/(V_s + V_f) gives 0.67 at 15 deg and misses them.
* direction: the elastic (adhesion) part S x_n^2 acts along the stiffness-weighted slip (S_x, S_y)/S,
  the sliding part mu F_z (1 - x_n) along the sliding velocity (lambda, tan alpha): Coulomb friction
  opposes the sliding velocity. Both agree at lambda = 0 (pure lateral slip, the FUKF's constant-speed
  case) and the split is exact in both limits (no sliding; fully sliding locked wheel, where the
  stiffness-weighted direction would under-predict the lateral force of a locked wheel by C1/C2).
* lambda -> 1: the 1/(1 - lambda) factor is never formed. With S' = S (1 - lambda):
  x_n = mu F_z (1 - lambda) / (2 S'), F = S'/(1 - lambda) only where x_n >= 1 (then finite),
  otherwise S x_n^2 = mu^2 F_z^2 (1 - lambda) / (4 S'). A locked wheel (lambda = 1) gives
  F = mu F_z, sliding. lambda is clipped to [-10, 1] (beyond 1 the wheel would turn backwards).
* guards for sigma points outside the physical range: mu0 >= 0.01, 0.2 <= mu_f/mu0 <= 1 (the
  paper's clamps of the estimate, Section 4.1) and V_f >= 0.1 m/s are applied inside the law.
* C1, C2 per tyre at static load and the static axle loads come from the vehicle file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Sequence

import numpy as np

from filters import tyre_laws
from filters.layout import Axle
from filters.vehicle import Vehicle

class Adaptive(IntEnum):
    """The PAPER vehicle's adaptive groups (dC states after its 8 vehicle states), N/rad. Sizes and
    indices on any layout come from the TyreContext (``ctx.group``, ``ctx.n_groups``)."""

    DC_1F = 0
    DC_1R = 1
    DC_2 = 2


class Friction(IntEnum):
    """Extra states of the Fancher law (after the vehicle states, whatever the layout)."""

    MU0 = 0        # static friction coefficient mu0
    MU_RATIO = 1   # mu_f / mu0
    VF = 2         # friction shaping velocity, m/s


# Augmented-state names (ObserverRun.state_names after the vehicle states). ADAPTIVE_STATES and
# ADAPTIVE_GROUP are the PAPER vehicle's (its default grouping, and the tuning presets' kind names);
# on any layout the adaptive law takes both from the TyreContext (vehicle.adaptive_state_names,
# vehicle.axle_group). The compiled engine's paper-size guard compares against ADAPTIVE_GROUP.
ADAPTIVE_STATES: tuple[str, ...] = ("dC_1f", "dC_1r", "dC_2")
FRICTION_STATES: tuple[str, ...] = ("mu0", "mu_ratio", "vf")

# Which adaptive state each axle of the paper vehicle uses (Eq. 4): 1f -> dC_1f, 1r -> dC_1r, 2f/2m/2r -> dC_2.
ADAPTIVE_GROUP: tuple[int, ...] = (Adaptive.DC_1F, Adaptive.DC_1R, Adaptive.DC_2, Adaptive.DC_2, Adaptive.DC_2)

MU0_MIN = 0.01          # paper Section 4.1 clamp
MU_RATIO_MIN = 0.2      # paper Section 4.1 clamp
MU_RATIO_MAX = 1.0
VF_MIN_M_S = 0.1        # our guard: V_f appears as exp(-V_s / V_f)
SLIP_MIN = -10.0
SLIP_MAX = 1.0
# A clamp (dC range, friction bounds) is counted when the estimate went past its bound by more
# than this fraction of the bound: an estimate that sits on its bound and moves by rounding
# (1 ulp after a predict) is clamped as usual but not counted, so the counts are the filter's, not
# the arithmetic's, and agree between the numpy and the compiled code.
CLAMP_COUNT_REL = 1e-9


@dataclass(frozen=True)
class TyreContext:
    """Per-variant tyre data (B variants, nf axles, G adaptive groups): nominal stiffness C0 (B,nf)
    N/rad, tyres per axle (B,nf), static load per tyre (B,nf) N, Fancher C1, C2 per tyre (B,) N/rad
    and N/unit slip (NaN without a [tyre] table), the adaptive group of each axle ``group`` (nf,)
    int64 and ``share`` (B,nf), the weight of an axle in its group (its share of the group's
    nominal stiffness)."""

    nominal_stiffness: np.ndarray
    tyres: np.ndarray
    load_per_tyre: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    share: np.ndarray = field(repr=False)
    group: np.ndarray = field(repr=False)
    group_state_names: tuple[str, ...]

    @classmethod
    def from_vehicles(cls, vehicles: Sequence[Vehicle]) -> "TyreContext":
        c0 = np.array([v.nominal_cornering_stiffness for v in vehicles], dtype=float)
        tyres = np.array([v.tyres_per_axle for v in vehicles], dtype=float)
        loads = np.array([v.static_loads for v in vehicles], dtype=float)
        group = np.asarray(vehicles[0].axle_group, dtype=np.int64)
        names = vehicles[0].adaptive_state_names
        share = np.empty_like(c0)
        for g in range(len(names)):
            cols = group == g
            share[:, cols] = c0[:, cols] / c0[:, cols].sum(axis=1, keepdims=True)
        nan = float("nan")
        return cls(
            nominal_stiffness=c0,
            tyres=tyres,
            load_per_tyre=loads / tyres,
            c1=np.array([v.tyre.lateral_stiffness if v.tyre else nan for v in vehicles], dtype=float),
            c2=np.array([v.tyre.longitudinal_stiffness if v.tyre else nan for v in vehicles], dtype=float),
            share=share,
            group=group,
            group_state_names=names,
        )

    @property
    def has_tyre_data(self) -> bool:
        """Whether every variant has the [tyre] table (C1, C2) the Fancher law needs."""
        return bool(np.isfinite(self.c1).all() and np.isfinite(self.c2).all())

    @property
    def n_groups(self) -> int:
        return len(self.group_state_names)

    def adaptive_group_stiffness(self) -> np.ndarray:
        """C0 of each adaptive group (the sum over its axles), (B,G) N/rad."""
        c0 = self.nominal_stiffness
        return np.stack([c0[:, self.group == g].sum(axis=1) for g in range(self.n_groups)], axis=1)


class LinearTyres:
    """F_n = -C_alpha0,n alpha_n (paper Eq. 1). No extra states."""

    def extra_state_names(self, ctx: TyreContext) -> tuple[str, ...]:
        return ()

    def bind(self, aug, ctx: TyreContext, speed, slips):
        """alpha -> F for one step (extra states and inputs fixed over the step)."""
        minus_c = -ctx.nominal_stiffness[:, None, :]
        return lambda alpha: minus_c * alpha

    def linear_stiffness(self, aug, ctx: TyreContext):
        """F = -C alpha with C (B,nf) independent of alpha; dC/daug (B,nf,0)."""
        c0 = ctx.nominal_stiffness
        return c0, np.zeros(c0.shape + (0,))

    def forces(self, alpha, aug, ctx: TyreContext, speed, slips):
        return -ctx.nominal_stiffness[:, None, :] * alpha

    def jacobians(self, alpha, aug, ctx: TyreContext, speed, slips):
        dF_dalpha = np.broadcast_to(-ctx.nominal_stiffness[:, None, :], alpha.shape)
        return dF_dalpha, np.zeros(alpha.shape + (0,))


class AdaptiveLinearTyres:
    """F_n = -(C_alpha0,n + w_n dC_g(n)) alpha_n (paper Eq. 4); one state per adaptive group in N/rad
    (``ctx.group_state_names``: dC_1f, dC_1r, dC_2 for the paper's vehicle), axle n in group
    ``ctx.group[n]``.

    Guard (ours, not the paper's): the total stiffness of a sigma point is kept within
    [min_fraction, max_fraction] x C_alpha0,n. A secant cornering stiffness below zero would mean a
    tyre pushing the wrong way and makes the model unstable, which is how an unguarded LAEKF
    diverges to overflow in long braking runs; the upper bound keeps RK4 in its stable region.
    The observers clamp the estimate to the same range (``filters.observers``).
    """

    def __init__(self, min_fraction: float = 0.0, max_fraction: float = np.inf):
        self.min_fraction = float(min_fraction)
        self.max_fraction = float(max_fraction)

    def extra_state_names(self, ctx: TyreContext) -> tuple[str, ...]:
        return tuple(ctx.group_state_names)

    def _raw(self, aug, ctx: TyreContext):
        # Eq. 4: C_alpha,n = C_alpha0,n + dC_alpha,n (a group's dC shared by nominal share)
        return tyre_laws.adaptive_raw_stiffness(ctx.nominal_stiffness[:, None, :], ctx.share[:, None, :],
                                                aug[..., ctx.group])

    def stiffness(self, aug, ctx: TyreContext):
        return tyre_laws.adaptive_stiffness(ctx.nominal_stiffness[:, None, :], ctx.share[:, None, :],
                                            aug[..., ctx.group], self.min_fraction, self.max_fraction)

    def bind(self, aug, ctx: TyreContext, speed, slips):
        minus_c = -self.stiffness(aug, ctx)
        return lambda alpha: minus_c * alpha

    def linear_stiffness(self, aug, ctx: TyreContext):
        """F = -C alpha: C (B,nf) for extra states aug (B,G), and dC/daug (B,nf,G) (zero where clamped)."""
        a = aug[:, None, :]
        raw, c0 = self._raw(a, ctx)[:, 0], ctx.nominal_stiffness
        inside = (raw >= self.min_fraction * c0) & (raw <= self.max_fraction * c0)
        dC = (ctx.share * inside)[..., None] * np.eye(ctx.n_groups)[ctx.group]
        return self.stiffness(a, ctx)[:, 0], dC

    def forces(self, alpha, aug, ctx: TyreContext, speed, slips):
        return -self.stiffness(aug, ctx) * alpha

    def jacobians(self, alpha, aug, ctx: TyreContext, speed, slips):
        """dF/dalpha (B,S,nf) (diagonal) and dF/daug (B,S,nf,G)."""
        onehot = np.eye(ctx.n_groups)[ctx.group]             # (nf,G)
        raw, c0 = self._raw(aug, ctx), ctx.nominal_stiffness[:, None, :]
        inside = (raw >= self.min_fraction * c0) & (raw <= self.max_fraction * c0)
        dF_daug = -(ctx.share[:, None, :, None] * alpha[..., None] * inside[..., None]) * onehot
        return -self.stiffness(aug, ctx), dF_daug


def friction_coefficient(sliding_speed, mu0, muf, vf):
    """mu = mu_f + (mu0 - mu_f) exp(-V_s / V_f) (see module docstring)."""
    return muf + (mu0 - muf) * np.exp(-sliding_speed / vf)


def fancher_tyre(alpha, slip, normal_load, c1, c2, mu0, muf, vf, speed):
    """Fancher combined-slip forces of one tyre, vectorised (every argument broadcasts).

    alpha rad, slip lambda = 1 - omega R / u (braking positive), normal_load F_z N, c1 N/rad,
    c2 N/unit slip, mu0, muf, vf m/s, speed V m/s. Returns (F_x, F_y) in N, ISO 8855: forces oppose
    the slip (braking slip gives F_x < 0, a positive slip angle F_y < 0).
    """
    # the law of filters.tyre_laws (the compiled kernels inline the same functions)
    lam, lam2, sx2, half_load, inv_one_m = tyre_laws.fancher_slip_terms(slip, c2, normal_load, SLIP_MIN, SLIP_MAX)
    tan_a = np.tan(alpha)
    k_e, k_s = tyre_laws.fancher_factors(tan_a, lam2, sx2, c1, normal_load, half_load, inv_one_m, muf, mu0 - muf,
                                         -speed / vf)
    fx = -(k_e * (c2 * lam) + k_s * lam)
    fy = -(k_e * (c1 * tan_a) + k_s * tan_a)
    return fx, fy


def clamp_friction(mu0, ratio, vf):
    """Apply the paper's friction clamps (Section 4.1) and our V_f guard."""
    return np.maximum(mu0, MU0_MIN), np.clip(ratio, MU_RATIO_MIN, MU_RATIO_MAX), np.maximum(vf, VF_MIN_M_S)


class FancherTyres:
    """F_n = N_n g_F(alpha_n, lambda_n, F_zs,n / N_n, u) (paper Eq. 6); states mu0, mu_f/mu0, V_f."""

    def extra_state_names(self, ctx: TyreContext) -> tuple[str, ...]:
        return FRICTION_STATES

    def bind(self, aug, ctx: TyreContext, speed, slips):
        """alpha -> axle F_y for one step: ``fancher_tyre``'s lateral force with everything that does
        not depend on alpha computed once (equal to it to rounding, tests/filters/test_tyre_laws.py)."""
        F = Friction
        # the guards and the slip terms of filters.tyre_laws (the compiled kernels inline the same)
        muf, dmu, rate = tyre_laws.friction_terms(aug[..., F.MU0:F.MU0 + 1], aug[..., F.MU_RATIO:F.MU_RATIO + 1],
                                                  aug[..., F.VF:F.VF + 1], speed[:, None, None], MU0_MIN,
                                                  MU_RATIO_MIN, MU_RATIO_MAX, VF_MIN_M_S)
        fz = ctx.load_per_tyre[:, None, :]
        _, lam2, sx2, half_fz, inv_one_m = tyre_laws.fancher_slip_terms(slips[:, None, :], ctx.c2[:, None, None], fz,
                                                                         SLIP_MIN, SLIP_MAX)
        c1 = ctx.c1[:, None, None]
        minus_n = -ctx.tyres[:, None, :]

        def forces(alpha):
            # tyre_laws.fancher_lateral_force per tyre (the compiled kernels inline the same function)
            # (-minus_n: the tyres per axle N_n, exactly)
            return (-minus_n) * tyre_laws.fancher_lateral_force(alpha, lam2, sx2, c1, fz, half_fz, inv_one_m, muf,
                                                                dmu, rate)

        return forces

    def forces(self, alpha, aug, ctx: TyreContext, speed, slips):
        """alpha (B,S,nf), aug (B,S,3), speed (B,), slips (B,nf) -> axle F_y (B,S,nf) N."""
        return self.bind(aug, ctx, speed, slips)(alpha)


LAWS = {"linear": LinearTyres, "adaptive": AdaptiveLinearTyres, "fancher": FancherTyres}
