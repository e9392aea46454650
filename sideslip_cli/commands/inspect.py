"""``sideslip-cli inspect LOG``: what a log holds and which canonical channels resolve."""

from __future__ import annotations

import json
from pathlib import Path

import click

from sideslip_cli import console


@click.command("inspect")
@click.argument("log", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--config", "config_path", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="sideslip.toml (default: the nearest one in the log's folder or its parents).")
@click.option("--no-config", is_flag=True, help="Ignore any sideslip.toml: list raw messages/topics/columns.")
@click.option("--database", "databases", multiple=True, type=click.Path(path_type=Path, dir_okay=False),
              help="CAN database (DBC, ARXML, KCD, SYM) to decode with; repeatable; added to the config's.")
@click.option("--wheel-radius", type=float, default=None,
              help="Rolling radius, m, for wheel speeds mapped in a linear unit (default: vehicle.toml's).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@console.handle_errors
def command(log: Path, config_path: Path | None, no_config: bool, databases: tuple[Path, ...],
            wheel_radius: float | None, as_json: bool) -> int:
    """Messages or topics with counts, rates and span, resolved channels, gaps."""
    from formats.config import find_config, load_config
    from formats.inspect import inspect_log

    config = None
    if not no_config:
        found = config_path if config_path is not None else find_config(log)
        if found is not None:
            config = load_config(found)
            if wheel_radius is None:
                wheel_radius = _rolling_radius(config.vehicle_path)
    report = inspect_log(log, config, databases=databases, wheel_radius_m=wheel_radius)
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2))
    else:
        console.info(report.to_text())
    return 0


def _rolling_radius(vehicle_path: Path | None) -> float | None:
    """The vehicle's rolling radius (m) if its vehicle.toml loads, else None (inspect stays usable)."""
    if vehicle_path is None or not vehicle_path.is_file():
        return None
    try:
        from filters.vehicle import load_vehicle

        radius = load_vehicle(vehicle_path).rolling_radius
        return None if radius is None else float(radius)
    except Exception:  # noqa: BLE001 - a broken vehicle.toml is run's business, not inspect's
        return None
