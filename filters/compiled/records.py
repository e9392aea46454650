"""The named records the engine hands the kernels (numba takes named tuples as arguments and reads
their fields by name, at no cost over a plain tuple), instead of positional tuples.

Each record holds the arrays of a batch of B variants. In the per-variant kernels
(``filters.compiled.kernels``) the variant axis comes first; in the lanes kernel
(``filters.compiled.lanes``) it comes last. ``PER_VARIANT`` names the fields that carry the
variant axis; ``cut(b0, b1)`` gives the record of variants b0:b1 (views, the variant axis first),
``cut_lanes(b0, b1)`` that of lanes b0:b1 (contiguous copies, the variant axis last).
Sizes: nv vehicle states, n = nv + extra states, nf axles, m measurements, J steps of a block,
N steps of the log.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def _cut(self, b0: int, b1: int):
    """The record of variants b0:b1 (the variant axis first; views)."""
    return self._replace(**{f: getattr(self, f)[b0:b1] for f in self.PER_VARIANT})


def _cut_lanes(self, b0: int, b1: int):
    """The record of lanes b0:b1 (the variant axis last; contiguous copies)."""
    return self._replace(**{f: np.ascontiguousarray(getattr(self, f)[..., b0:b1]) for f in self.PER_VARIANT})


class TyreData(NamedTuple):
    """The tyre laws' data (filters.tyres.TyreContext and the adaptive law's guard)."""

    stiffness: np.ndarray        # C0 (B, nf) N/rad
    share: np.ndarray            # (B, nf) the axle's share of its adaptive group's C0
    group: np.ndarray            # (nf,) int64 the adaptive group of each axle (TyreContext.group)
    min_fraction: float          # adaptive guard: C held within [min_fraction, max_fraction] x C0
    max_fraction: float
    c1: np.ndarray               # (B,) Fancher C1 per tyre N/rad (NaN without [tyre])
    c2: np.ndarray               # (B,) Fancher C2 per tyre N/unit slip
    load: np.ndarray             # (B, nf) static load per tyre N
    tyres: np.ndarray            # (B, nf) tyres per axle

    PER_VARIANT = ("stiffness", "share", "c1", "c2", "load", "tyres")
    cut = _cut
    cut_lanes = _cut_lanes


class PostData(NamedTuple):
    """The observer's post-stage constraints (filters.observers.Observer._post)."""

    use_dc: bool                 # the adaptive laws' dC clamp
    dc_lo: np.ndarray            # (B, G) N/rad, G adaptive groups
    dc_hi: np.ndarray            # (B, G)
    use_cap: bool                # the eigenvalue cap (laukfe)
    cap_of_state: np.ndarray     # (n,) the cap of each state's eigenvalues (inf: none)
    use_clamp: bool              # the friction clamps (fukf)
    mu0_min: float
    ratio_min: float
    ratio_max: float

    PER_VARIANT = ("dc_lo", "dc_hi")
    cut = _cut
    cut_lanes = _cut_lanes


class FilterData(NamedTuple):
    """Noise, sigma-point weights and the model's steer ratios and gravity terms."""

    q: np.ndarray                # (B, n, n) process noise (lanes: its diagonal (n, B))
    q_per_dt: bool               # Q is a spectral density: Q dt per step
    R: np.ndarray                # (m, m) measurement noise
    wm: np.ndarray               # (2n+1,) sigma-point weights of the mean
    wc: np.ndarray               # (2n+1,) and of the covariance
    gamma: float                 # sigma-point spread
    e: np.ndarray                # (nf,) steer ratios
    gt: np.ndarray               # (B, nv, m) gravity terms, transposed (lanes: unused, the model's)
    small_angle: bool            # sin(phi) = phi
    gate: float                  # innovation gate, sigmas (0: off)

    PER_VARIANT = ("q", "gt")
    cut = _cut
    cut_lanes = _cut_lanes


class BlockTerms(NamedTuple):
    """The model terms of a block of J steps (filters.model.SpeedTerms, transposed), index k - j0:
    the KF's (its Phi, Gam, C, D come from filters.observers.Observer.prepare_block). The EKF and
    UKF kernels evaluate their terms per step from ModelData and get (B, 1, ...) dummies here."""

    A0t: np.ndarray              # (B, J, nv, nv)
    BGt: np.ndarray              # (B, J, nf, nv)
    Lt: np.ndarray               # (B, J, nv, nf)
    Vt: np.ndarray               # (B, J, nv, m)
    Wt: np.ndarray               # (B, J, nv, m)
    u: np.ndarray                # (B, J) speed m/s
    Phi: np.ndarray              # (B, J, n, n) the KF's transition (others: a (B, 1, 1, 1) dummy)
    Gam: np.ndarray              # (B, J, n) the KF's steer input
    Cm: np.ndarray               # (B, J, m, n) the KF's measurement matrix
    Dm: np.ndarray               # (B, J, m) the KF's steer feed-through

    PER_VARIANT = ("A0t", "BGt", "Lt", "Vt", "Wt", "u", "Phi", "Gam", "Cm", "Dm")
    cut = _cut
    cut_lanes = _cut_lanes


class ModelData(NamedTuple):
    """The model's speed-independent arrays (filters.model.ModelArrays), from which the kernels
    evaluate the speed terms of each step themselves (kernels.speed_terms_into, the same formulas
    as filters.model.speed_terms): M(u) = Mc + u Mu + Mi / u, [S0(u) | G] = Rc + u Ru and the
    transposed maps L^T = Lct + Lit / u, V^T = Vct + u Vut, W^T = Wct + u Wut."""

    Mc: np.ndarray               # (B, nv, nv)
    Mu: np.ndarray               # (B, nv, nv)
    Mi: np.ndarray               # (B, nv, nv)
    Rc: np.ndarray               # (B, nv, nv + nf) [Sc | G]
    Ru: np.ndarray               # (B, nv, nv + nf) [Su | 0]
    Lct: np.ndarray              # (B, nv, nf)
    Lit: np.ndarray              # (B, nv, nf)
    Vct: np.ndarray              # (B, nv, m)
    Vut: np.ndarray              # (B, nv, m)
    Wct: np.ndarray              # (B, nv, m)
    Wut: np.ndarray              # (B, nv, m)
    accelerometers: np.ndarray   # (units, 2) int64: (measurement row, beta state) of each unit
    use_rate: bool               # add the u' beta terms (Tuning.speed_rate_terms) from LogData.rate

    PER_VARIANT = ("Mc", "Mu", "Mi", "Rc", "Ru", "Lct", "Lit", "Vct", "Vut", "Wct", "Wut")
    cut = _cut


class LogData(NamedTuple):
    """The log's inputs and measurements per step (the driver's arrays, variant axis first)."""

    speed: np.ndarray            # (B, N) m/s
    steer: np.ndarray            # (B, N) rad
    slips: np.ndarray            # (B, N, nf)
    z: np.ndarray                # (B, N, m)
    mask: np.ndarray             # (B, N, m) bool: measurement present
    dt: np.ndarray               # (N-1,) s
    subs: np.ndarray             # (B, N) int64 RK4 sub-steps into step k
    rate: np.ndarray             # (B, N) du/dt m/s^2 for the u' beta terms (zeros without them)

    PER_VARIANT = ("speed", "steer", "slips", "z", "mask", "subs", "rate")
    cut = _cut


class Outputs(NamedTuple):
    """The driver's output arrays, written in place (variant axis first)."""

    states: np.ndarray           # (B, N, n)
    cov: np.ndarray              # (B, N, n) covariance diagonal
    nis: np.ndarray              # (B, N)
    counts: np.ndarray           # (B, N_COUNTS) int64 (lanes: (N_COUNTS, B))

    PER_VARIANT = ("states", "cov", "nis", "counts")
    cut = _cut
