"""R = "auto": sensor noise variances estimated from a log's own high-frequency content."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from filters.errors import ConfigError
from filters.layout import MEASUREMENT_CHANNELS
from filters.noise import (MIN_SAMPLES, noise_band, noise_variance, quantisation_floor, resolve_auto_noise,
                           white_noise_gain)
from filters.tuning import load_tuning, tuning_from_mapping

RATE = 100.0


def manoeuvre(n: int, rate: float = RATE) -> np.ndarray:
    """A smooth handling-like signal: a lane change (0.3 Hz) and a 1.5 Hz roll-mode ripple."""
    t = np.arange(n) / rate
    return 0.3 * np.sin(2 * np.pi * 0.3 * t) + 0.05 * np.sin(2 * np.pi * 1.5 * t + 0.4)


@pytest.mark.parametrize("sigma", [1e-3, 0.05, 0.4])
def test_white_noise_on_a_manoeuvre_is_recovered(sigma):
    rng = np.random.default_rng(7)
    x = manoeuvre(6000) + rng.normal(0.0, sigma, 6000)
    est = noise_variance(x, RATE)
    assert est is not None and est.samples == 6000
    assert est.variance == pytest.approx(sigma ** 2, rel=0.1)


def test_the_filter_gain_is_the_passed_fraction_of_white_noise():
    # oracle: the variance ratio of white noise through the same forward-backward filter; and an
    # ideal band-pass from 10 to 30 Hz would pass 20/50 (the Butterworth's skirts lose a little)
    from scipy import signal

    assert noise_band(RATE) == (10.0, 30.0)
    noise = np.random.default_rng(1).normal(size=400_000)
    sos = signal.butter(4, noise_band(RATE), btype="bandpass", fs=RATE, output="sos")
    measured = np.var(signal.sosfiltfilt(sos, noise)) / np.var(noise)
    assert white_noise_gain(RATE) == pytest.approx(measured, rel=0.02)
    assert white_noise_gain(RATE) == pytest.approx(20.0 / 50.0, rel=0.15)


def test_glitches_and_gaps_do_not_inflate_the_estimate():
    rng = np.random.default_rng(3)
    x = manoeuvre(6000) + rng.normal(0.0, 0.02, 6000)
    x[[500, 2100, 4000]] += 3.0              # single-sample bit errors
    x[3000:3100] = np.nan                    # a dropout
    est = noise_variance(x, RATE)
    assert est.variance == pytest.approx(0.02 ** 2, rel=0.15)
    assert est.samples == 5900


def test_a_quiet_quantised_channel_gets_the_quantisation_floor():
    x = np.round(np.full(1000, 0.01) + 1e-6 * np.arange(1000), 3)   # changes by one step once
    assert quantisation_floor(x) == pytest.approx(1e-3 ** 2 / 12)
    assert noise_variance(x, RATE).variance == pytest.approx(1e-3 ** 2 / 12)


def test_too_few_samples_give_no_estimate():
    x = np.full(MIN_SAMPLES * 3, np.nan)
    x[:MIN_SAMPLES - 1] = np.random.default_rng(0).normal(size=MIN_SAMPLES - 1)
    assert noise_variance(x, RATE) is None


def test_the_cut_off_stays_below_nyquist_at_low_rates():
    rng = np.random.default_rng(5)
    est = noise_variance(manoeuvre(3000, 20.0) * 0.1 + rng.normal(0, 0.1, 3000), 20.0)
    assert est.band_hz[1] < 10.0
    assert est.variance == pytest.approx(0.01, rel=0.15)


def _preset_dict(name: str = "experiment") -> dict:
    import tomllib
    from importlib import resources

    return tomllib.loads(resources.files("filters").joinpath("tuning.toml").read_text())[name]


def test_r_auto_in_a_tuning_file():
    data = _preset_dict()
    data["R"] = "auto"
    tuning = tuning_from_mapping(data, "my.toml")
    assert tuning.r_auto == MEASUREMENT_CHANNELS
    assert tuning.r == load_tuning("experiment").r          # the fallback: the paper's values
    data["R"] = dict(_preset_dict()["R"], tractor_yaw_rate="auto")
    assert tuning_from_mapping(data, "my.toml").r_auto == ("tractor_yaw_rate",)
    data["R"] = "automatic"
    with pytest.raises(ConfigError, match='R must be "auto"'):
        tuning_from_mapping(data, "my.toml")
    assert load_tuning("experiment").r_auto == ()


def test_resolve_fills_auto_entries_and_falls_back_with_a_word():
    data = _preset_dict()
    data["R"] = "auto"
    tuning = tuning_from_mapping(data, "my.toml")
    rng = np.random.default_rng(11)
    channels = {"tractor_yaw_rate": manoeuvre(4000) * 0.2 + rng.normal(0, 0.01, 4000),
                "tractor_lat_accel": np.full(4000, np.nan)}
    resolved, report, warnings = resolve_auto_noise(tuning, channels, RATE, MEASUREMENT_CHANNELS)
    i = MEASUREMENT_CHANNELS.index("tractor_yaw_rate")
    assert resolved.r[i] == pytest.approx(1e-4, rel=0.1)
    assert report["tractor_yaw_rate"]["source"] == "estimated"
    assert report["tractor_yaw_rate"]["unit"] == "(rad/s)^2"
    j = MEASUREMENT_CHANNELS.index("tractor_lat_accel")
    assert resolved.r[j] == tuning.r[j] and report["tractor_lat_accel"]["source"].startswith("fallback")
    assert any("tractor_lat_accel" in w for w in warnings)
    assert resolve_auto_noise(load_tuning("experiment"), channels, RATE, MEASUREMENT_CHANNELS)[1] == {}


def test_r_auto_recovers_the_plants_sensor_noise(example_vehicle):
    """The plant adds white noise of known variance; at twice the paper's standard deviations the
    fallback is 4x off, so only a working estimate lands within the factor 1.5 of the truth."""
    from plant.scenarios import scenario_from_options
    from plant.sensors import SensorOptions, noise_std
    from plant.simulate import simulate

    scale = 2.0
    scenario = scenario_from_options("lane_change", speed_kmh=60.0, mu=0.8, duration_s=8.0)
    run = simulate(scenario, example_vehicle, seed=2, sensors=SensorOptions(noise_scale=scale))
    std = noise_std()
    for name in MEASUREMENT_CHANNELS:
        est = noise_variance(run.sensors[name], RATE)
        truth = (scale * std[name]) ** 2
        assert truth / 1.5 < est.variance < truth * 1.5, (name, est.variance, truth)


def test_run_with_r_auto_records_the_estimates(tmp_path):
    """End to end: a tuning file with R = "auto" through `run`; summary.json says what was used."""
    from click.testing import CliRunner

    from sideslip_cli.cli import main

    repo = Path(__file__).resolve().parents[2]
    import tomllib
    from importlib import resources
    text = resources.files("filters").joinpath("tuning.toml").read_text()
    preset = tomllib.loads(text)["experiment"]
    lines = ['q_meaning = "spectral_density"', 'R = "auto"', 'innovation_gate = %r' % preset.get("innovation_gate", 0.0)]
    lines.append("[sigma_points]")
    lines += [f"{k} = {v!r}" for k, v in preset["sigma_points"].items()]
    for obs in ("kf",):
        lines.append(f"[{obs}]")
        for key, table in preset[obs].items():
            lines.append(f"{key} = {{ " + ", ".join(f"{k} = {v!r}" for k, v in table.items()) + " }")
    tuning = tmp_path / "auto.toml"
    tuning.write_text("\n".join(lines) + "\n")
    log = repo / "examples" / "asc-braking-corner" / "corner_35kmh_mu015_sc.asc"
    result = CliRunner().invoke(main, ["-q", "run", str(log), "--out", str(tmp_path / "out"), "--observers", "kf",
                                       "--tuning", str(tuning), "--no-plots", "--engine", "numpy"])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "out" / log.stem / "summary.json").read_text())
    noise = summary["measurement_noise"]
    assert set(noise) == set(MEASUREMENT_CHANNELS)
    assert all(v["source"] == "estimated" and v["variance"] > 0 for v in noise.values())
    # the example's simulated sensors carry the paper's noise (its trailer IMU 2-3 ms off the grid,
    # interpolated onto it): the estimates are within the factor 1.5 of it
    paper = dict(zip(MEASUREMENT_CHANNELS, load_tuning("experiment").r))
    for name, v in noise.items():
        assert paper[name] / 1.5 < v["variance"] < paper[name] * 1.5, (name, v["variance"], paper[name])
