"""``sideslip-cli init`` writes templates that load, for every layout, and refuses to overwrite without --force."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from filters.vehicle import load_vehicle
from formats.config import load_config
from sideslip_cli.cli import main
from sideslip_cli.commands.init import EXAMPLE_COPIES, LAYOUTS

REPO = Path(__file__).resolve().parents[2]


def test_init_writes_loadable_templates(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["init", str(tmp_path)])
    assert result.exit_code == 0, result.output
    vehicle = load_vehicle(tmp_path / "vehicle.toml")
    assert vehicle.tractor.mass == 7500.0
    config = load_config(tmp_path / "sideslip.toml")
    assert config.rate_hz == 100
    assert {"speed", "steer", "tractor_yaw_rate", "tractor_lat_accel", "tractor_roll_rate"} <= set(config.channels)


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_init_layout_channel_map_fits_the_vehicle(tmp_path: Path, layout: str) -> None:
    result = CliRunner().invoke(main, ["init", "--layout", layout, str(tmp_path)])
    assert result.exit_code == 0, result.output
    vehicle = load_vehicle(tmp_path / "vehicle.toml")
    config = load_config(tmp_path / "sideslip.toml")
    text = (tmp_path / "sideslip.toml").read_text(encoding="utf-8")
    layout_ = vehicle.layout
    # the mapped channels are the layout's unit-1 sensors (roll rate only with roll) and the inputs
    assert set(config.channels) == {"speed", "lateral_speed", "steer", "tractor_lat_accel", "tractor_yaw_rate"} | (
        {"tractor_roll_rate"} if layout_.units[0].roll_rate is not None else set())
    # every other unit's sensors and every axle's wheel speeds are offered (commented), nothing beyond
    for unit in layout_.units[1:]:
        assert f"# {unit.prefix}_yaw_rate " in text and f"# {unit.prefix}_lat_accel " in text
        assert (f"# {unit.prefix}_roll_rate " in text) == (unit.roll_rate is not None)
    for prefix in ("trailer", "trailer2")[len(layout_.units) - 1:]:
        assert f"{prefix}_yaw_rate " not in text
    offered = {line.split()[1] for line in text.splitlines() if line.startswith("# wheel_speed_")}
    assert offered == {name for tag in vehicle.axle_tags for name in layout_.wheel_speed_channels[tag]}
    if layout == "car":
        assert "tractor_roll_rate: this unit is planar" in text


def test_init_rejects_an_unknown_layout(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["init", "--layout", "road-train", str(tmp_path)])
    assert result.exit_code == 2 and "road-train" in result.output
    assert not (tmp_path / "vehicle.toml").exists()


def test_init_refuses_to_overwrite(tmp_path: Path) -> None:
    (tmp_path / "vehicle.toml").write_text("# mine\n")
    result = CliRunner().invoke(main, ["init", str(tmp_path)])
    assert result.exit_code == 2
    assert "already exist" in result.output
    assert (tmp_path / "vehicle.toml").read_text() == "# mine\n", "a user's file must not be changed"
    assert not (tmp_path / "sideslip.toml").exists()
    forced = CliRunner().invoke(main, ["init", "--force", str(tmp_path)])
    assert forced.exit_code == 0


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_template_vehicles_are_the_example_vehicles(layout: str) -> None:
    """One source of truth: each shipped template and its example in examples/ are the same bytes."""
    template = (REPO / "sideslip_cli" / "templates" / LAYOUTS[layout]).read_bytes()
    assert template == (REPO / EXAMPLE_COPIES[layout]).read_bytes()


def test_every_example_vehicle_has_a_layout() -> None:
    examples = {str(p.relative_to(REPO)) for p in (REPO / "examples" / "vehicles").glob("*.toml")}
    assert examples <= set(EXAMPLE_COPIES.values())


def test_init_names_the_can_databases_already_in_the_folder(tmp_path: Path) -> None:
    """A test day's folder with its DBC: before, databases = [] and `run` refused the CAN logs."""
    (tmp_path / "vehicle_bus.dbc").write_text('VERSION ""\n')
    (tmp_path / "ins.DBC").write_text('VERSION ""\n')
    result = CliRunner().invoke(main, ["init", str(tmp_path)])
    assert result.exit_code == 0, result.output
    config = load_config(tmp_path / "sideslip.toml")
    assert config.databases == (tmp_path / "ins.DBC", tmp_path / "vehicle_bus.dbc")


def test_init_force_keeps_the_users_files_as_bak(tmp_path: Path) -> None:
    """Before: --force overwrote a hand-written sideslip.toml; nothing of it was left."""
    (tmp_path / "sideslip.toml").write_text("# my channel map\n", encoding="utf-8")
    (tmp_path / "sideslip.toml.bak").write_text("# an older backup\n", encoding="utf-8")
    forced = CliRunner().invoke(main, ["init", "--force", "--layout", "car", str(tmp_path)])
    assert forced.exit_code == 0, forced.output
    assert (tmp_path / "sideslip.toml.bak1").read_text(encoding="utf-8") == "# my channel map\n"
    assert (tmp_path / "sideslip.toml.bak").read_text(encoding="utf-8") == "# an older backup\n"
    assert "sideslip.toml.bak1" in forced.output
    load_config(tmp_path / "sideslip.toml")                       # the template, loadable
    again = CliRunner().invoke(main, ["init", "--force", "--layout", "car", str(tmp_path)])
    assert again.exit_code == 0 and not (tmp_path / "sideslip.toml.bak2").exists()   # an unchanged template: no copy


def test_init_on_a_log_name_that_does_not_exist_yet_makes_no_folder(tmp_path: Path) -> None:
    """Before: `init day1/lc.blf` (the log not copied yet) made a folder named lc.blf."""
    result = CliRunner().invoke(main, ["init", str(tmp_path / "lc.blf")])
    assert result.exit_code == 2 and f"sideslip-cli init {tmp_path}" in result.output
    assert not (tmp_path / "lc.blf").exists()
    assert CliRunner().invoke(main, ["init", str(tmp_path / "day1")]).exit_code == 0
