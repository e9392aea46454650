"""Sensor imperfections: the paper's R variances, offsets, latency, dropped samples, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from filters.errors import ConfigError
from filters.layout import MEASUREMENT_CHANNELS
from plant.scenarios import scenario_from_options
from plant.sensors import PAPER_R, SensorOptions, apply_sensor_options
from plant.simulate import simulate


@pytest.fixture(scope="module")
def noisy_run(example_vehicle):
    sc = scenario_from_options("lane_change", duration_s=3.0, turn_in_s=0.5)
    return simulate(sc, example_vehicle, seed=7)


def test_noise_has_the_paper_r_variances(noisy_run) -> None:
    assert PAPER_R == dict(zip(MEASUREMENT_CHANNELS, (0.096, 1.5e-5, 4.5e-4, 0.049, 1.1e-5, 4.7e-5)))
    clean = noisy_run.stats["clean_sensors"]
    n = noisy_run.time_s.size
    for ch, var in PAPER_R.items():
        noise = noisy_run.sensors[ch] - clean[ch]
        # sample variance of n Gaussian draws: relative standard error sqrt(2 / n)
        assert noise.var() == pytest.approx(var, rel=4 * np.sqrt(2 / n)), ch
        # white: neighbouring samples uncorrelated
        assert abs(np.corrcoef(noise[:-1], noise[1:])[0, 1]) < 4 / np.sqrt(n), ch


def test_same_seed_same_run_other_seed_other_noise(noisy_run, example_vehicle) -> None:
    again = simulate(noisy_run.scenario, example_vehicle, seed=7)
    other = simulate(noisy_run.scenario, example_vehicle, seed=8)
    assert set(again.sensors) == set(noisy_run.sensors)
    for ch in noisy_run.sensors:
        np.testing.assert_array_equal(again.sensors[ch], noisy_run.sensors[ch])
    assert not np.allclose(other.sensors["tractor_lat_accel"], noisy_run.sensors["tractor_lat_accel"])
    np.testing.assert_array_equal(other.truth["beta1_rad"], noisy_run.truth["beta1_rad"])


def test_offsets_latency_and_dropouts() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    clean = {"tractor_yaw_rate": np.sin(t), "speed": 20.0 + 0.0 * t}
    opts = SensorOptions(noise=False, offsets={"tractor_yaw_rate": 0.01}, latencies={"tractor_yaw_rate": 0.05},
                         dropout=0.1)
    out = apply_sensor_options(t, clean, opts, seed=3)
    ok = ~np.isnan(out["tractor_yaw_rate"])
    assert 0.07 < 1 - ok.mean() < 0.13, "about 10 % of the samples are dropped"
    late = ok & (t > 0.05)
    np.testing.assert_allclose(out["tractor_yaw_rate"][late], np.sin(t[late] - 0.05) + 0.01, atol=1e-4)
    kept = ~np.isnan(out["speed"])
    np.testing.assert_array_equal(out["speed"][kept], 20.0)
    again = apply_sensor_options(t, clean, opts, seed=3)
    np.testing.assert_array_equal(np.isnan(again["speed"]), ~kept)


@pytest.mark.parametrize("kwargs, word", [
    ({"offsets": {"yaw": 1.0}}, "unknown channel"),
    ({"latency_s": -0.1}, "latency"),
    ({"dropout": 1.0}, "dropout"),
    ({"noise_scale": -1.0}, "noise_scale"),
])
def test_bad_sensor_options_raise_config_errors(kwargs, word) -> None:
    with pytest.raises(ConfigError, match=word):
        SensorOptions(**kwargs)


def test_sensor_options_are_frozen() -> None:
    opts = SensorOptions(offsets={"speed": 0.1})
    with pytest.raises(Exception):
        opts.noise = False  # type: ignore[misc]
    with pytest.raises(TypeError):
        opts.offsets["speed"] = 0.2  # type: ignore[index]
