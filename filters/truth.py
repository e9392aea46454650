"""Truth data from the observer's own model, for tests, benchmarks and choosing Q's meaning.

This is *not* the built-in plant (``plant/`` is the independent nonlinear simulator); it integrates
the yaw-roll model of ``filters.model`` (any vehicle layout) with a chosen tyre law (usually Fancher at a given friction) and
open-loop steering, at a fine step, then samples it and adds white measurement noise of variance R.
Because the observers share this model, agreement here shows the filters work, not that the model
is right: the plant tests do that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from filters.discrete import AugmentedModel
from filters.errors import ConfigError
from filters.tyres import FancherTyres
from filters.vehicle import Vehicle


@dataclass(frozen=True)
class TruthRun:
    """States and channels in the vehicle's layout (``vehicle.layout``): nx states, nz measurements."""

    time_s: np.ndarray            # (N,) s
    states: np.ndarray            # (N, nx) true vehicle states, layout.state_names order
    channels: dict                # canonical channels: speed, steer, the layout's noisy measurements, slip_<tag>
    clean: np.ndarray             # (N, nz) noise-free measurements, layout.measurement_channels order
    state_names: tuple[str, ...] = ()

    def state(self, name: str) -> np.ndarray:
        return self.states[:, self.state_names.index(name)]


def lane_change_steer(t, *, start_s=2.0, period_s=3.0, amplitude_rad=0.02):
    """One full sine period of road-wheel angle (a single lane change), rad."""
    phase = (t - start_s) / period_s
    return np.where((phase >= 0) & (phase <= 1), amplitude_rad * np.sin(2 * np.pi * phase), 0.0)


def j_turn_steer(t, *, start_s=2.0, ramp_s=1.5, amplitude_rad=0.02):
    """Straight, then a ramp to a constant road-wheel angle (a J-turn), rad."""
    return amplitude_rad * np.clip((t - start_s) / ramp_s, 0.0, 1.0)


def simulate_truth(vehicle: Vehicle, time_s: np.ndarray, speed_m_s: np.ndarray, steer_rad: np.ndarray, *,
                   law=None, extra_states=(0.8, 0.8, 5.0), slips: np.ndarray | None = None,
                   r_variances=None, seed: int = 0, oversample: int = 4, speed_rate_terms: bool = False) -> TruthRun:
    """Integrate the model (RK4 at dt/oversample, inputs linearly interpolated) and sample it.

    law: a tyre law (default Fancher) with its extra states ``extra_states`` (Fancher: mu0,
    mu_f/mu0, V_f; adaptive: one dC per group, at least as many values as the law has states,
    the first na used): fixed (na,), or one row per sample (N, na), held over each step (a step in
    friction). slips (N, nf) per axle (layout order). r_variances (nz,) in the layout's
    measurement order adds noise (e.g. ``tuning.resolve(vehicle).r``); None = clean.
    speed_rate_terms: include u' beta in the lateral accelerations
    (``filters.model._speed_rate_terms``), u' from the speed profile.
    """
    law = law if law is not None else FancherTyres()
    if isinstance(law, FancherTyres) and vehicle.tyre is None:
        raise ConfigError("the Fancher tyre law needs the vehicle's [tyre] table", path=vehicle.source,
                          hint="add [tyre] or simulate with another tyre law")
    model = AugmentedModel.build([vehicle], law)
    lay = model.layout
    nv, nf = model.nv, lay.nf
    t = np.asarray(time_s, float)
    N = t.size
    slips = np.zeros((N, nf)) if slips is None else np.asarray(slips, float)
    if slips.shape != (N, nf):
        raise ValueError(f"slips must be ({N}, {nf}) for this layout, found {slips.shape}")
    na = len(model.extra_names)
    given = np.asarray(extra_states, float)
    if given.shape[-1] < na:
        raise ValueError(f"extra_states needs {na} values for this tyre law ({', '.join(model.extra_names)}), "
                         f"found {given.shape[-1]}")
    aug = np.broadcast_to(given[..., :na], (N, na))
    x = np.concatenate([np.zeros(nv), aug[0]])[None, None, :]
    states = np.zeros((N, nv))
    clean = np.zeros((N, lay.nz))
    rate = np.gradient(np.asarray(speed_m_s, float), t) if speed_rate_terms and N > 1 else None

    last = [None, None]     # the model terms depend on the speed (and its rate) only: reused while they hold

    def terms_at(u, r):
        key = (float(u), float(r))
        if key != last[0]:
            last[:] = key, model.terms(np.array([u]), None if rate is None else np.array([r]))
        return last[1]

    for k in range(N):
        x[0, 0, nv:] = aug[k]
        terms = terms_at(speed_m_s[k], 0.0 if rate is None else rate[k])
        states[k] = x[0, 0, :nv]
        clean[k] = model.h(terms, x, np.array([steer_rad[k]]), slips[k][None])[0, 0]
        if k + 1 < N:
            h = (t[k + 1] - t[k]) / oversample
            for j in range(oversample):
                a = j / oversample
                u = (1 - a) * speed_m_s[k] + a * speed_m_s[k + 1]
                d = (1 - a) * steer_rad[k] + a * steer_rad[k + 1]
                r = 0.0 if rate is None else (1 - a) * rate[k] + a * rate[k + 1]
                x = model.f(terms_at(u, r), x, np.array([d]), slips[k][None], h, 1)
    rng = np.random.default_rng(seed)
    noisy = clean.copy()
    if r_variances is not None:
        r = np.asarray(r_variances, float)
        if r.shape != (lay.nz,):
            raise ValueError(f"r_variances must have the layout's {lay.nz} entries "
                             f"({', '.join(lay.measurement_channels)}), found shape {r.shape}")
        noisy = clean + rng.standard_normal(clean.shape) * np.sqrt(r)
    channels = {"speed": np.asarray(speed_m_s, float), "steer": np.asarray(steer_rad, float)}
    for j, name in enumerate(lay.measurement_channels):
        channels[name] = noisy[:, j]
    for j, name in enumerate(lay.slip_channels):
        channels[name] = slips[:, j]
    return TruthRun(t, states, channels, clean, lay.state_names)
