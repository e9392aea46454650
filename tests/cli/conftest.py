"""Simulated test logs for the command-level tests, made once per session by the built-in plant."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


def _short_suite():
    from plant.scenarios import scenario_from_options

    return [
        # The paper's field manoeuvres, short: low-mu lane change at constant speed, and a
        # high-mu lane change at 88 km/h.
        scenario_from_options("lane_change", speed_kmh=40.0, mu=0.12, width_m=3.0, length_m=61.0,
                              turn_in_s=1.0, duration_s=8.0, name="Lane change (low mu)", group="Constant speed"),
        scenario_from_options("lane_change", speed_kmh=88.0, mu=0.9, width_m=4.4, length_m=61.0,
                              turn_in_s=1.0, duration_s=6.0, name="Lane change (high mu)", group="Constant speed"),
    ]


@pytest.fixture(scope="session")
def simulated_runs(tmp_path_factory, example_vehicle):
    from plant.simulate import simulate
    from suite_shared import once_per_session

    return once_per_session(tmp_path_factory, "cli-short-suite", lambda: [
        simulate(s, example_vehicle, seed=7 + i) for i, s in enumerate(_short_suite())])


@pytest.fixture(scope="session")
def simulated_blf_folder(tmp_path_factory, simulated_runs) -> Path:
    """A folder as a test engineer has it: two BLF logs, their DBC, sideslip.toml, vehicle.toml, truths."""
    from plant.export import write_suite

    folder = tmp_path_factory.mktemp("sim-blf")
    write_suite(simulated_runs, folder, "blf")
    return folder


@pytest.fixture()
def log_folder(tmp_path: Path, simulated_blf_folder: Path) -> Path:
    """A private copy of the simulated folder that a test may change."""
    target = tmp_path / "logs"
    shutil.copytree(simulated_blf_folder, target)
    return target
