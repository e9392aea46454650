"""The small generated logs shipped in ``examples/``, and how to regenerate them.

``python -m plant.export --examples examples/`` rewrites every example folder from the plant with
the example vehicle (``examples/vehicle.toml``) and fixed seeds, so the files are reproducible;
``tests/plant/test_export_examples.py`` regenerates them and compares the decoded signals with the
committed files. Each folder is what ``sideslip-cli simulate`` writes for the same options.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from filters.errors import UsageError
from filters.vehicle import load_vehicle

from plant.export import write_run


@dataclass(frozen=True)
class Example:
    """One example folder: the scenario options of ``plant.scenarios.scenario_from_options``."""

    folder: str
    fmt: str
    kind: str
    options: dict[str, Any] = field(default_factory=dict)
    seed: int = 0

    def command(self) -> str:
        """The equivalent ``sideslip-cli simulate`` invocation."""
        flags = {"speed_kmh": "--speed", "mu": "--mu", "braking": "--braking", "radius_m": "--radius",
                 "width_m": "--width", "length_m": "--length", "turn_in_s": "--turn-in", "duration_s": "--duration"}
        parts = ["sideslip-cli simulate", self.kind.replace("_", "-")]
        parts += [f"{flags[k]} {v:g}" if isinstance(v, float) else f"{flags[k]} {v}" for k, v in self.options.items()]
        parts += [f"--format {self.fmt}", f"--seed {self.seed}", f"--out examples/{self.folder}"]
        return " ".join(parts)


EXAMPLES: tuple[Example, ...] = (
    # the paper's low-friction lane change (Section 4.1), as a Vector BLF with its DBC
    Example("blf-lane-change", "blf", "lane_change",
            {"speed_kmh": 88.0, "mu": 0.2, "turn_in_s": 2.0, "duration_s": 10.0}, seed=1),
    # the paper's high-friction J-turn (Section 4.1), as MCAP with JSON messages
    Example("mcap-j-turn", "mcap", "j_turn",
            {"speed_kmh": 88.0, "mu": 0.8, "radius_m": 300.0, "turn_in_s": 2.0, "duration_s": 12.0}, seed=2),
    # a Table 1 field-test manoeuvre: SC braking in a low-friction constant-radius corner, as ASC
    Example("asc-braking-corner", "asc", "corner",
            {"speed_kmh": 35.0, "mu": 0.15, "radius_m": 100.0, "braking": "sc", "turn_in_s": 2.0,
             "duration_s": 12.0}, seed=3),
)


def write_example(example: Example, root: Path, vehicle: Any) -> list[Path]:
    """Simulate and write one example into ``root / example.folder``; return the files written."""
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate

    scenario = scenario_from_options(example.kind, **example.options)
    run = simulate(scenario, vehicle, seed=example.seed)
    return list(write_run(run, Path(root) / example.folder, example.fmt).values())


def write_examples(root: Path, *, vehicle_path: Path | None = None,
                   only: tuple[str, ...] | None = None) -> dict[str, list[Path]]:
    """(Re)write the examples under ``root``; the vehicle is ``root / "vehicle.toml"`` unless given."""
    root = Path(root)
    vehicle_path = Path(vehicle_path) if vehicle_path is not None else root / "vehicle.toml"
    if not vehicle_path.is_file():
        raise UsageError("the example vehicle is missing", path=vehicle_path,
                         hint="run from the repository root: python -m plant.export --examples examples/")
    vehicle = load_vehicle(vehicle_path)
    return {e.folder: write_example(e, root, vehicle) for e in EXAMPLES if only is None or e.folder in only}
