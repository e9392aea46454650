"""``sideslip-cli init [DIR]``: write a commented sideslip.toml and vehicle.toml to start from."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import click

from filters.errors import UsageError
from sideslip_cli import console

TEMPLATES = ("sideslip.toml", "vehicle.toml")


@click.command("init")
@click.argument("directory", required=False, type=click.Path(path_type=Path, file_okay=False), default=Path("."))
@click.option("--force", is_flag=True, help="Overwrite existing files.")
@console.handle_errors
def command(directory: Path, force: bool) -> int:
    """Write a commented sideslip.toml and vehicle.toml into DIRECTORY (default: here)."""
    directory.mkdir(parents=True, exist_ok=True)
    existing = [name for name in TEMPLATES if (directory / name).exists()]
    if existing and not force:
        raise UsageError(
            f"{', '.join(existing)} already exist in {directory}",
            hint="nothing was written; pass --force to overwrite them",
        )
    package = resources.files("sideslip_cli") / "templates"
    for name in TEMPLATES:
        text = (package / name).read_text(encoding="utf-8")
        (directory / name).write_text(text, encoding="utf-8")
        console.info(f"wrote {directory / name}")
    console.info("edit the [channels] of sideslip.toml to name your log's signals, and vehicle.toml for your vehicle")
    return 0
