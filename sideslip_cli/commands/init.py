"""``sideslip-cli init [DIR] [--layout NAME]``: a commented sideslip.toml and vehicle.toml to start from.

The vehicle templates ship in the wheel (``sideslip_cli/templates/vehicle*.toml``); the example
vehicles of ``examples/`` are byte-for-byte copies of them (tests/cli/test_init.py). The
sideslip.toml's ``[channels]`` are written for the chosen layout (:func:`channel_lines`): one
sensor set per unit, the roll rate only for units with roll, and the wheel speeds of its axles.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import click

from filters.errors import UsageError
from filters.layout import wheel_speed_channels
from sideslip_cli import console

TEMPLATES = ("sideslip.toml", "vehicle.toml")
CHANNELS_MARKER = "# @CHANNELS@"
# --layout name -> vehicle template (sideslip_cli/templates/), and its example copy in the repository
LAYOUTS: dict[str, str] = {
    "car": "vehicle-car.toml",
    "rigid": "vehicle-rigid-truck.toml",
    "tractor-semitrailer": "vehicle.toml",
    "tractor-6x4-tandem": "vehicle-tractor-6x4-tandem.toml",
    "b-double": "vehicle-b-double.toml",
}
DEFAULT_LAYOUT = "tractor-semitrailer"
EXAMPLE_COPIES: dict[str, str] = {   # repository path of each template's example copy
    "car": "examples/vehicles/car.toml",
    "rigid": "examples/vehicles/rigid-truck.toml",
    "tractor-semitrailer": "examples/vehicle.toml",
    "tractor-6x4-tandem": "examples/vehicles/tractor-6x4-tandem.toml",
    "b-double": "examples/vehicles/b-double.toml",
}
# Illustrative CAN signal names of each unit's IMU, by channel prefix (replace with the log's own)
_IMU_SIGNALS = {"tractor": ("AccelLateral", "AngRateZ", "AngRateX"),
                "trailer": ("TrlAccelY", "TrlRateZ", "TrlRateX"),
                "trailer2": ("Trl2AccelY", "Trl2RateZ", "Trl2RateX")}


def template_text(name: str) -> str:
    return (resources.files("sideslip_cli") / "templates" / name).read_text(encoding="utf-8")


def channel_lines(vehicle) -> list[str]:
    """The [channels] lines of sideslip.toml for ``vehicle``'s layout (``filters.layout.ModelLayout``)."""
    layout = vehicle.layout
    lines = [
        'speed             = { signal = "VelForward", unit = "km/h" }',
        'lateral_speed     = { signal = "VelLateral", unit = "m/s", invert = true }',
        '# sideslip        = { signal = "Correvit_Angle", unit = "deg" }   # used when lateral_speed is absent',
        'steer             = { signal = "RoadWheelAngle", unit = "deg" }',
    ]
    for unit_spec, unit in zip(vehicle.units, layout.units):
        accel, yaw, roll = _IMU_SIGNALS[unit.prefix]
        lines.append(f'# unit {layout.units.index(unit) + 1}, "{unit_spec.name}": {unit.prefix}_*')
        prefix = unit.prefix
        first = prefix == "tractor"
        comment = "" if first else "# "
        lines.append(f'{comment}{prefix + "_lat_accel":<17} = {{ signal = "{accel}", unit = '
                     + ('"g", invert = true' if first else '"m/s^2"') + ' }')
        lines.append(f'{comment}{prefix + "_yaw_rate":<17} = {{ signal = "{yaw}", unit = "deg/s" }}')
        if unit.roll_rate is not None:
            lines.append(f'{comment}{prefix + "_roll_rate":<17} = {{ signal = "{roll}", unit = "deg/s" }}')
        else:
            lines.append(f"# ({prefix}_roll_rate: this unit is planar, a roll-rate channel would be unused)")
    tags = [tag for tag in vehicle.axle_tags]
    lines.append(f"# wheel speeds (slips, the FUKF when braking), wheel_speed_<axle tag><l|r>; axles {', '.join(tags)}:")
    for tag in tags:
        for name, side in zip(wheel_speed_channels(tag), ("L", "R")):
            lines.append(f'# {name:<17} = {{ signal = "WheelSpeed{tag.upper()}{side}", unit = "rpm" }}')
    lines.append("")
    return lines


def sideslip_toml_text(vehicle) -> str:
    """The sideslip.toml template with the channel map of ``vehicle``'s layout."""
    text = template_text("sideslip.toml")
    marker = next(line for line in text.splitlines() if line.startswith(CHANNELS_MARKER))
    return text.replace(marker, "\n".join(channel_lines(vehicle)))


def with_databases(text: str, directory: Path) -> str:
    """The template's ``databases = []`` line naming the CAN databases already in ``directory``
    (a test day's folder with its DBC): ``run`` then finds them without an edit."""
    from formats.can_db import DATABASE_SUFFIXES

    found = sorted(p.name for p in directory.iterdir() if p.is_file() and p.suffix.lower() in DATABASE_SUFFIXES)
    if not found:
        return text
    line = next(line for line in text.splitlines() if line.startswith("databases = []"))
    listed = "[" + ", ".join(f'"{name}"' for name in found) + "]"
    return text.replace(line, f"databases = {listed}" + " " * max(1, len(line.split("#")[0]) - len(listed) - 12)
                        + "# CAN databases found beside it; DBC, ARXML, KCD or SYM", 1)


def backup_path(path: Path) -> Path:
    """Where ``init --force`` keeps a user's file: ``<name>.bak``, else the first free ``<name>.bak<N>``."""
    candidate, n = path.with_name(path.name + ".bak"), 1
    while candidate.exists():
        candidate, n = path.with_name(f"{path.name}.bak{n}"), n + 1
    return candidate


def vehicle_of_template(layout: str):
    from filters.vehicle import vehicle_from_mapping

    return vehicle_from_mapping(tomllib.loads(template_text(LAYOUTS[layout])), LAYOUTS[layout])


@click.command("init")
@click.argument("directory", required=False, type=click.Path(path_type=Path, file_okay=False), default=Path("."))
@click.option("--layout", "layout", type=click.Choice(list(LAYOUTS)), default=DEFAULT_LAYOUT, show_default=True,
              help="The vehicle layout of vehicle.toml (and of the channel map of sideslip.toml).")
@click.option("--force", is_flag=True, help="Overwrite existing files.")
@console.handle_errors
def command(directory: Path, layout: str, force: bool) -> int:
    """Write a commented sideslip.toml and vehicle.toml into DIRECTORY (default: here)."""
    from formats.suffixes import COMPRESSED_SUFFIX, LOG_SUFFIXES

    log_like = directory.name.lower().removesuffix(COMPRESSED_SUFFIX)
    if not directory.exists() and Path(log_like).suffix in LOG_SUFFIXES + (".toml",):
        raise UsageError(f"{directory} does not exist and is named like a file, not a folder",
                         hint=f"init takes the log's folder: sideslip-cli init {directory.parent}")
    directory.mkdir(parents=True, exist_ok=True)
    existing = [name for name in TEMPLATES if (directory / name).exists()]
    if existing and not force:
        raise UsageError(
            f"{', '.join(existing)} already exist in {directory}",
            hint="nothing was written; pass --force to write the templates (yours are kept as <name>.bak)",
        )
    vehicle_text = template_text(LAYOUTS[layout])
    texts = {"sideslip.toml": with_databases(sideslip_toml_text(vehicle_of_template(layout)), directory),
             "vehicle.toml": vehicle_text}
    for name in existing:           # --force: the user's files are kept beside the templates, never lost
        if (directory / name).read_bytes() == texts[name].encode("utf-8"):
            continue                # the template itself, unchanged: nothing of the user's to keep
        kept = backup_path(directory / name)
        (directory / name).replace(kept)
        console.info(f"kept your {name} as {kept}")
    for name in TEMPLATES:
        (directory / name).write_text(texts[name], encoding="utf-8")
        console.info(f"wrote {directory / name}")
    console.info(f"edit the [channels] of sideslip.toml to name your log's signals, and vehicle.toml ({layout}) "
                 "for your vehicle")
    return 0
