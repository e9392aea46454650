"""``sideslip-cli init`` writes templates that load, and refuses to overwrite without --force."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from filters.vehicle import load_vehicle
from sideslip_cli.cli import main

REPO = Path(__file__).resolve().parents[2]


def test_init_writes_loadable_templates(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["init", str(tmp_path)])
    assert result.exit_code == 0, result.output
    vehicle = load_vehicle(tmp_path / "vehicle.toml")
    assert vehicle.tractor.mass == 7500.0
    from formats.config import load_config

    config = load_config(tmp_path / "sideslip.toml")
    assert config.rate_hz == 100
    assert {"speed", "steer", "tractor_yaw_rate", "tractor_lat_accel"} <= set(config.channels)


def test_init_refuses_to_overwrite(tmp_path: Path) -> None:
    (tmp_path / "vehicle.toml").write_text("# mine\n")
    result = CliRunner().invoke(main, ["init", str(tmp_path)])
    assert result.exit_code == 2
    assert "already exist" in result.output
    assert (tmp_path / "vehicle.toml").read_text() == "# mine\n", "a user's file must not be changed"
    assert not (tmp_path / "sideslip.toml").exists()
    forced = CliRunner().invoke(main, ["init", "--force", str(tmp_path)])
    assert forced.exit_code == 0


def test_template_vehicle_is_the_example_vehicle() -> None:
    template = (REPO / "sideslip_cli" / "templates" / "vehicle.toml").read_bytes()
    assert template == (REPO / "examples" / "vehicle.toml").read_bytes()
