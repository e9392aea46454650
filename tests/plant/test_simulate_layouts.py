"""``sideslip-cli simulate --vehicle FILE`` on every example layout: the logs, channel maps and
vehicle.toml fit the layout and read back; braking runs on a three-unit vehicle."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from filters.vehicle import load_vehicle
from plant.scenarios import scenario_from_options
from plant.sensors import SensorOptions
from plant.simulate import nominal_cornering_stiffness, simulate
from sideslip_cli.cli import main
from test_export_fixtures import channel_map, decode_can, decode_mcap, to_si

REPO = Path(__file__).resolve().parents[2]
# every layout once, every format at least once
CASES = {"vehicle": "blf", "car": "mcap", "rigid-truck": "csv", "tractor-6x4-tandem": "asc", "b-double": "mcap"}
PATHS = {"vehicle": REPO / "examples" / "vehicle.toml",
         **{n: REPO / "examples" / "vehicles" / f"{n}.toml" for n in CASES if n != "vehicle"}}


def _decode(folder: Path, fmt: str) -> dict[str, np.ndarray]:
    (log,) = [p for p in folder.glob(f"*.{fmt}") if p.name != "truth.csv"]
    config = folder / "sideslip.toml"
    if fmt in ("blf", "asc"):
        return {k: v[1] for k, v in decode_can(log, folder / "sideslip-sim.dbc", config).items()}
    if fmt == "mcap":
        return {k: v for k, (_, v) in decode_mcap(log, config).items()}
    table = pd.read_csv(log)
    return {k: to_si(e, table[e["column"]].to_numpy()) for k, e in channel_map(config).items()}


@pytest.mark.parametrize("name", sorted(CASES))
def test_simulate_vehicle_writes_logs_that_fit_the_layout(tmp_path: Path, name: str) -> None:
    fmt = CASES[name]
    out = tmp_path / name
    result = CliRunner().invoke(main, ["--quiet", "simulate", "lane-change", "--vehicle", str(PATHS[name]),
                                       "--duration", "0.4", "--turn-in", "0.1", "--format", fmt, "--no-noise",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    vehicle = load_vehicle(PATHS[name])
    lay = vehicle.layout
    expected = {"speed", "lateral_speed", "steer", *lay.measurement_channels,
                *(c for t in lay.axle_tags for c in lay.wheel_speed_channels[t])}
    decoded = _decode(out, fmt)
    assert set(decoded) == expected
    truth = pd.read_csv(out / "truth.csv")
    for i, unit in enumerate(lay.units):
        # the yaw gyro reads r cos(phi): the unit's true yaw rate within a CAN LSB / the tiny roll
        got = decoded[f"{unit.prefix}_yaw_rate"]
        np.testing.assert_allclose(got, truth[f"r{i + 1}_rad_s"].to_numpy()[:len(got)], atol=2e-4)
    # the written vehicle is the simulated one, with the plant's stiffnesses and static loads
    written = load_vehicle(out / "vehicle.toml")
    assert written.axle_tags == vehicle.axle_tags and written.layout_name == vehicle.layout_name
    assert written.nominal_cornering_stiffness == pytest.approx(nominal_cornering_stiffness(vehicle), rel=1e-15)
    assert written.static_loads == pytest.approx(vehicle.static_loads, rel=1e-15)
    assert (written.legacy is not None) == (name == "vehicle")     # the paper vehicle keeps its form


@pytest.mark.parametrize("name", ["car", "b-double"])
def test_a_braking_corner_runs_on_a_car_and_a_b_double(name: str) -> None:
    vehicle = load_vehicle(PATHS[name])
    sc = scenario_from_options("corner", braking="sc", entry="early", turn_in_s=0.2, duration_s=0.8)
    run = simulate(sc, vehicle, sensor_rate_hz=50.0, max_step_s=5e-3, sensors=SensorOptions(noise=False))
    t = run.truth
    assert run.stats["end"] == "duration"
    decel = (t["speed_m_s"][-1] - t["speed_m_s"][10]) / (run.time_s[-1] - run.time_s[10])
    assert decel < -0.5, f"braking: {decel:.2f} m/s^2"
    # every wheel is braked; the brake torques stay within their limits
    brakes = np.array([t[f"brake_torque_{w}_N_m"][-1] for t_ in [t] for w in
                       (f"{a}{s}" for a in vehicle.axle_tags for s in "lr")])
    assert np.all(brakes > 0)
    assert np.all(np.abs(t["beta1_rad"]) < math.radians(10))
