"""Sensor noise variances from the log itself: ``R = "auto"`` in a tuning file.

Method: the part of a measured channel above a cut-off frequency is taken as its noise. A vehicle's
handling motion (yaw, roll, lateral acceleration) lies below a few hertz (an HGV's yaw and roll
modes sit near 0.5-2 Hz, a car's near 1-3 Hz), so above ``LOW_CUTOFF_HZ`` = 10 Hz a channel holds
its sensor noise (electrical noise, quantisation) and vibration, which is noise to the observers
too. Each finite run of the channel is band-passed forward and backward (no phase shift) by a
4th-order Butterworth filter from 10 Hz to halfway between 10 Hz and the Nyquist frequency (30 Hz
at 100 Hz); the variance of the result is estimated robustly, (1.4826 MAD)^2, so a glitch or a
short transient does not inflate it; and it is divided by the fraction of white noise's power the
filter passes, the mean of |H(f)|^4 over 0..Nyquist (|H|^2 twice: forward and backward). For
white noise this recovers the variance.

Why not up to Nyquist: a sensor sampled off the 100 Hz grid is linearly interpolated onto it
(formats/align.py), which attenuates its noise most near Nyquist (to zero for a half-sample
offset). Stopping at the band's middle keeps that bias below a factor ~1.5 (measured in
tests/filters/test_noise.py on the shipped examples, whose trailer IMU is 3 ms off the grid).

Limits (said in docs/observers.md): noise that the logger already low-passed below the band (a
channel logged at 20 Hz and interpolated to 100 Hz) is underestimated; a floor of one quantisation
step squared over 12 keeps R above zero for a quantised, quiet channel.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from filters.layout import CANONICAL_CHANNELS

LOW_CUTOFF_HZ = 10.0      # lower edge of the noise band; at most NYQUIST_FRACTION of Nyquist
NYQUIST_FRACTION = 0.4    # the lower edge at low rates: 0.4 x Nyquist (e.g. 4 Hz at 20 Hz)
UPPER_FRACTION = 0.5      # upper edge: this far from the lower edge to Nyquist
FILTER_ORDER = 4
MIN_SAMPLES = 200         # finite samples (in runs of at least MIN_RUN) needed for an estimate
MIN_RUN = 50              # shorter finite runs are not filtered (edge transients)
MAD_TO_SIGMA = 1.4826     # sigma of a Gaussian per median absolute deviation
METHOD = "butterworth-bandpass-mad"


@dataclass(frozen=True)
class NoiseEstimate:
    """One channel's estimated noise variance (SI units squared) and how it was found."""

    variance: float
    samples: int
    band_hz: tuple[float, float]
    method: str = METHOD


def noise_band(rate_hz: float) -> tuple[float, float]:
    """(lower, upper) edge of the band taken as noise at ``rate_hz``, Hz."""
    nyquist = rate_hz / 2.0
    low = min(LOW_CUTOFF_HZ, NYQUIST_FRACTION * nyquist)
    return low, low + UPPER_FRACTION * (nyquist - low)


def _signal():
    """scipy.signal, imported on first use: it costs ~2 s of CPU (scipy.stats, .interpolate,
    .optimize), and a run imports this module whether or not its tuning has an ``auto`` R."""
    from scipy import signal

    return signal


def _band_filter(rate_hz: float) -> np.ndarray:
    return _signal().butter(FILTER_ORDER, noise_band(rate_hz), btype="bandpass", fs=rate_hz, output="sos")


def white_noise_gain(rate_hz: float) -> float:
    """Fraction of white noise's power passed by the forward-backward band-pass (mean |H|^4)."""
    _, h = _signal().sosfreqz(_band_filter(rate_hz), worN=8192, fs=rate_hz)
    return float(np.mean(np.abs(h) ** 4))


def _finite_runs(x: np.ndarray) -> list[np.ndarray]:
    finite = np.isfinite(x)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], finite.astype(np.int8), [0]])))
    return [x[a:b] for a, b in zip(edges[::2], edges[1::2]) if b - a >= MIN_RUN]


def quantisation_floor(x: np.ndarray) -> float:
    """Variance of a uniform quantisation error, step^2 / 12, with the step the smallest spacing of
    the channel's distinct values (0 where the values are not quantised or fewer than two)."""
    values = np.unique(x[np.isfinite(x)])
    if values.size < 2:
        return 0.0
    step = float(np.min(np.diff(values)))
    return step * step / 12.0


def noise_variance(x: np.ndarray, rate_hz: float) -> NoiseEstimate | None:
    """The noise variance of channel ``x`` (N,) sampled at ``rate_hz``; None when the channel has
    fewer than MIN_SAMPLES usable samples (runs of at least MIN_RUN finite samples)."""
    x = np.asarray(x, dtype=float)
    runs = _finite_runs(x)
    count = int(sum(r.size for r in runs))
    if count < MIN_SAMPLES:
        return None
    sos = _band_filter(rate_hz)
    sosfiltfilt = _signal().sosfiltfilt
    band = np.concatenate([sosfiltfilt(sos, r - np.median(r)) for r in runs])
    mad = float(np.median(np.abs(band - np.median(band))))
    variance = (MAD_TO_SIGMA * mad) ** 2 / white_noise_gain(rate_hz)
    variance = max(variance, quantisation_floor(x))
    if not variance > 0:
        return None
    return NoiseEstimate(variance=variance, samples=count, band_hz=noise_band(rate_hz))


def resolve_auto_noise(tuning: Any, channels: Mapping[str, np.ndarray], rate_hz: float,
                       measurement_names: tuple[str, ...]) -> tuple[Any, dict[str, Any], list[str]]:
    """The tuning with every ``auto`` R entry estimated from ``channels`` (canonical name -> (N,)).

    Returns (tuning with R filled in, a report for summary.json per auto channel, warnings). A
    channel that is absent or too short keeps the tuning's fallback value (the paper's R), said in
    a warning. A tuning without auto entries comes back as it is.

    ``measurement_names`` names the entries of ``tuning.r`` in order: on any layout pass
    ``tuning.resolve(vehicle)`` (a ResolvedTuning, R in the layout's order) with
    ``vehicle.layout.measurement_channels``; a plain Tuning holds the paper vehicle's six
    (filters.layout.MEASUREMENT_CHANNELS). Auto entries of channels not in ``measurement_names``
    are left to the resolution.
    """
    auto = tuple(n for n in getattr(tuning, "r_auto", ()) if n in measurement_names)
    if not auto:
        return tuning, {}, []
    r = list(tuning.r)
    report: dict[str, Any] = {}
    warnings: list[str] = []
    for name in auto:
        i = measurement_names.index(name)
        estimate = noise_variance(channels[name], rate_hz) if name in channels else None
        if estimate is None:
            report[name] = {"variance": r[i], "unit": f"({CANONICAL_CHANNELS[name]})^2",
                            "source": "fallback (paper Appendix 2)", "samples": 0}
            if name in channels:
                warnings.append(f"R = auto: {name} has fewer than {MIN_SAMPLES} usable samples; "
                                f"kept the fallback variance {r[i]:.3g}")
            continue
        r[i] = estimate.variance
        report[name] = {"variance": estimate.variance, "unit": f"({CANONICAL_CHANNELS[name]})^2",
                        "source": "estimated", "samples": estimate.samples,
                        "band_hz": list(estimate.band_hz), "method": estimate.method}
    return replace(tuning, r=tuple(r)), report, warnings
