"""vehicle.toml and sideslip.toml written beside a simulated log, and suites in one folder."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from filters.errors import SideslipError, UsageError
from filters.vehicle import load_vehicle
from formats.config import load_config
from plant.export import SUITE_SPACING_S, write_run, write_suite
from plant.export_files import atomic_path, write_text_atomic
from test_export_fixtures import FAKE_STIFFNESS, fake_run


def test_vehicle_toml_is_the_plant_vehicle_with_the_nominal_stiffnesses(tmp_path: Path, example_vehicle) -> None:
    stiffness = (4.123456789e5, 7.65e5, 4.4e5, 4.4e5, 4.4e5)
    paths = write_run(fake_run(example_vehicle), tmp_path, "blf", nominal_stiffness_N_per_rad=stiffness)
    written = load_vehicle(paths["vehicle"])
    expected = example_vehicle.with_changes(**{
        "tractor.front_cornering_stiffness": stiffness[0], "tractor.rear_cornering_stiffness": stiffness[1],
        "trailer.axle_cornering_stiffness": stiffness[2]})
    assert written.legacy is not None     # the paper vehicle keeps the legacy form
    # bit for bit, static loads included (written out, so given in the file)
    assert (written.units, written.couplings, written.tyre) == (expected.units, expected.couplings, expected.tyre)
    assert written.static_loads == example_vehicle.static_loads


def test_unequal_trailer_stiffnesses_are_averaged_and_said(tmp_path: Path, example_vehicle) -> None:
    paths = write_run(fake_run(example_vehicle), tmp_path, "mcap",
                      nominal_stiffness_N_per_rad=(4e5, 7e5, 4.0e5, 4.3e5, 4.6e5))
    assert load_vehicle(paths["vehicle"]).trailer.axle_cornering_stiffness == pytest.approx(4.3e5, rel=1e-15)
    assert "mean is written" in paths["vehicle"].read_text()


@pytest.mark.parametrize("fmt", ["blf", "asc", "mcap", "csv"])
def test_sideslip_toml_loads_and_maps_every_channel(tmp_path: Path, example_vehicle, fmt: str) -> None:
    run = fake_run(example_vehicle)
    paths = write_run(run, tmp_path, fmt, stem="lc", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    config = load_config(paths["config"])
    assert config.vehicle_path == tmp_path / "vehicle.toml"
    assert config.rate_hz == 100.0
    assert set(config.channels) == set(run.sensors)
    assert config.databases == ((tmp_path / "sideslip-sim.dbc",) if fmt in ("blf", "asc") else ())
    m = config.manoeuvre_for(paths["log"])
    assert (m.name, m.group, m.mu) == ("Lane change (low mu)", "Constant speed", 0.2)
    assert m.window == (0.0, pytest.approx(run.time_s[-1]))
    # the units really are the logger's, not SI
    assert config.channels["speed"].unit == "km/h"
    assert config.channels["steer"].scale == 0.05
    assert config.channels["lateral_speed"].invert is True


def test_suite_writes_one_config_with_a_manoeuvre_per_log(tmp_path: Path, example_vehicle) -> None:
    runs = [fake_run(example_vehicle, duration_s=1.0) for _ in range(3)]
    runs[1].scenario.mu = 0.9
    runs[2].scenario.braking = "sc"
    runs[2].scenario.name = 'Corner "R100" (low mu)'
    written = write_suite(runs, tmp_path, "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    names = [p.name for p in written["logs"]]
    assert names == ["lane_change_88kmh_mu020.blf", "lane_change_88kmh_mu090.blf", "lane_change_88kmh_mu020_sc.blf"]
    assert [p.name for p in written["truths"]] == [n.replace(".blf", ".truth.csv") for n in names]
    data = tomllib.loads(written["config"].read_text())
    assert [m["file"] for m in data["manoeuvre"]] == names
    assert [m["mu"] for m in data["manoeuvre"]] == [0.2, 0.9, 0.2]
    assert data["manoeuvre"][2]["name"] == 'Corner "R100" (low mu)'
    config = load_config(written["config"])
    assert len(config.manoeuvres) == 3
    import can

    starts = [next(iter(can.BLFReader(str(p)))).timestamp for p in written["logs"]]
    assert starts[1] - starts[0] == pytest.approx(SUITE_SPACING_S, abs=1e-6)


def test_suite_stems_are_made_unique(tmp_path: Path, example_vehicle) -> None:
    runs = [fake_run(example_vehicle, duration_s=1.0) for _ in range(2)]
    written = write_suite(runs, tmp_path, "csv", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    assert [p.name for p in written["logs"]] == ["lane_change_88kmh_mu020.csv", "lane_change_88kmh_mu020_2.csv"]


def test_bad_requests_are_usage_errors(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle, duration_s=1.0)
    with pytest.raises(UsageError, match="unknown log format 'mf4'"):
        write_run(run, tmp_path, "mf4", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    other = fake_run(example_vehicle.with_changes(**{"trailer.yaw_inertia": 2.0e5}), duration_s=1.0)
    with pytest.raises(UsageError, match="share one vehicle"):
        write_suite([run, other], tmp_path, "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError, match="not a folder"):
        write_run(run, tmp_path / "file", "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"], "a refused request wrote nothing"


def test_files_appear_whole_or_not_at_all(tmp_path: Path) -> None:
    target = tmp_path / "sideslip.toml"
    write_text_atomic(target, "old\n")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sideslip.toml"]
    with pytest.raises(SideslipError, match="cannot write"):
        write_text_atomic(tmp_path / "sideslip.toml" / "x.toml", "x")
