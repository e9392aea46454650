"""Logs nobody has seen yet: simulated runs re-written with other loggers' units, signs and timing.

The plant (``plant.simulate``) gives canonical SI/ISO channels; :func:`write_table_log` writes them
as a CSV table in whatever units, scales and signs a test asks for, with the ``sideslip.toml`` that
undoes them, beside a ``vehicle.toml`` and ``truth.csv`` written by ``plant.export.write_run``.
Simulations are short (4-6 s) and made once per session.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
import pytest

from filters.layout import ALL_WHEEL_SPEED_CHANNELS, CANONICAL_CHANNELS, OBSERVERS
from suite_engine import engine_for  # noqa: F401 - re-exported: the integration tests import it from here

# Unit factors to SI, written out here independently of formats.units (an oracle, not a copy):
# mph = 1609.344 m / 3600 s, g = 9.80665 m/s^2 (ISO 80000-3), rpm = 2 pi / 60 rad/s.
FACTOR = {"m/s": 1.0, "km/h": 1 / 3.6, "mph": 1609.344 / 3600.0, "rad": 1.0, "deg": math.pi / 180,
          "rad/s": 1.0, "deg/s": math.pi / 180, "rpm": 2 * math.pi / 60, "m/s^2": 1.0, "g": 9.80665}
LINEAR = {"m/s", "km/h", "mph"}
SI_UNIT = {"m/s": "m/s", "rad": "rad", "rad/s": "rad/s", "m/s^2": "m/s^2"}
DEFAULT_START_UNIX_S = 1_781_602_200.0


@dataclass(frozen=True)
class Source:
    """How one canonical channel is logged: unit, scale and sign (``invert``) of the logger."""

    unit: str
    scale: float = 1.0
    invert: bool = False


def si_sources(channels) -> dict[str, Source]:
    return {c: Source(SI_UNIT[CANONICAL_CHANNELS[c]]) for c in channels}


def to_logged(si: np.ndarray, canonical: str, src: Source, rolling_radius_m: float) -> np.ndarray:
    """Inverse of the import conversion: what the logger writes for the SI/ISO value ``si``."""
    value = np.asarray(si, dtype=float)
    if canonical in ALL_WHEEL_SPEED_CHANNELS and src.unit in LINEAR:
        value = value * rolling_radius_m  # rad/s -> m/s at the rolling radius
    value = value / (FACTOR[src.unit] * src.scale)
    return -value if src.invert else value


def toml_source(column: str, src: Source) -> str:
    parts = [f'column = "{column}"', f'unit = "{src.unit}"']
    if src.scale != 1.0:
        parts.append(f"scale = {src.scale!r}")
    if src.invert:
        parts.append("invert = true")
    return "{ " + ", ".join(parts) + " }"


def write_table_log(folder: Path, run, *, stem: str = "log", sources: Mapping[str, Source] | None = None,
                    start_unix_s: float = DEFAULT_START_UNIX_S, ins_x_m: float = 0.0, window=None,
                    keep_rows: np.ndarray | None = None, time_s: np.ndarray | None = None,
                    extra_toml: str = "", vehicle_toml: str | None = None) -> Path:
    """Write ``<folder>/<stem>.csv`` with its sideslip.toml, vehicle.toml and truth.csv; return the log.

    ``sources``: canonical -> Source (default: every simulated channel in SI). Columns are named
    ``x_<canonical>``. ``keep_rows`` drops rows (a logger losing samples); ``time_s`` replaces the
    time stamps (s from the start). The INS z offset of the plant's export is kept; ``ins_x_m``
    is what sideslip.toml claims for x.
    """
    from plant.export import write_run

    folder.mkdir(parents=True, exist_ok=True)
    written = write_run(run, folder, "csv", stem="plant_export")
    written["log"].unlink()  # the plant's own log; ours replaces it
    plant_cfg = written["config"].read_text()
    z_line = next(line for line in plant_cfg.splitlines() if line.startswith("z ="))
    if vehicle_toml is not None:
        written["vehicle"].write_text(vehicle_toml)
    radius = run.vehicle.tyre.rolling_radius
    sources = dict(sources) if sources is not None else si_sources(run.sensors)
    t = np.asarray(run.time_s if time_s is None else time_s, dtype=float)
    t = t - t[0]
    columns = {"time_s": start_unix_s + t}
    lines = []
    for canonical, src in sources.items():
        col = f"x_{canonical}"
        columns[col] = to_logged(run.sensors[canonical], canonical, src, radius)
        lines.append(f"{canonical} = {toml_source(col, src)}")
    frame = pd.DataFrame(columns)
    frame["time_s"] = [f"{value:.6f}" for value in frame["time_s"]]  # microseconds of a Unix time
    if keep_rows is not None:
        frame = frame[keep_rows]
    log = folder / f"{stem}.csv"
    frame.to_csv(log, index=False, float_format="%.10g")
    manoeuvre = ""
    if window is not None:
        manoeuvre = f'\n[[manoeuvre]]\nfile = "{log.name}"\nname = "{stem}"\ngroup = "QA"\nwindow = [{window[0]}, {window[1]}]\n'
    config = (f'vehicle = "vehicle.toml"\nrate = 100\nmin_speed = 2.0\n{extra_toml}\n'
              f"[ins]\nx = {ins_x_m!r}\ny = 0.0\n{z_line}\n\n"
              f'[table]\ntime_column = "time_s"\ntime_unit = "s"\n\n'
              "[channels]\n" + "\n".join(lines) + "\n" + manoeuvre)
    (folder / "sideslip.toml").write_text(config)
    return log


def run_pipeline(log: Path, out: Path, *, observers=OBSERVERS, rate_hz: float | None = None, config=None,
                 engine: str | None = None):
    """``process_log`` without plots -> (outcome, rms by observer as a Series, timeseries frame, summary).
    ``engine``: default :func:`engine_for`."""
    import json

    from sideslip_cli.pipeline import RunOptions, process_log

    outcome = process_log(log, RunOptions(out_dir=out, plots=False, observers=tuple(observers),
                                          rate_hz=rate_hz, config_path=config,
                                          engine=engine_for() if engine is None else engine))
    if outcome.status != "done":
        return outcome, None, None, None
    folder = outcome.result_dir
    rms = pd.read_csv(folder / "rms.csv").set_index("observer")
    ts = pd.read_csv(folder / "timeseries.csv")
    summary = json.loads((folder / "summary.json").read_text())
    return outcome, rms, ts, summary


@pytest.fixture(scope="session")
def example_vehicle_path() -> Path:
    return Path(__file__).resolve().parents[2] / "examples" / "vehicle.toml"


@pytest.fixture(scope="session")
def base_run(tmp_path_factory, example_vehicle):
    """A 5 s, 60 km/h, mu 0.8 lane change of the example vehicle (the reference for unit tests)."""
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate
    from suite_shared import once_per_session

    scenario = scenario_from_options("lane_change", speed_kmh=60.0, mu=0.8, width_m=3.5, length_m=50.0,
                                     turn_in_s=1.0, duration_s=5.0, name="QA lane change", group="QA")
    return once_per_session(tmp_path_factory, "integration-base-run",
                            lambda: simulate(scenario, example_vehicle, seed=11))


@pytest.fixture(scope="session")
def base_result(tmp_path_factory, base_run):
    """The SI log of ``base_run`` through the pipeline: (log, rms, timeseries, summary)."""
    folder = tmp_path_factory.mktemp("si")
    log = write_table_log(folder / "logs", base_run, stem="si")
    outcome, rms, ts, summary = run_pipeline(log, folder / "out")
    assert outcome.status == "done", outcome.reason
    return log, rms, ts, summary


@pytest.fixture(scope="session")
def blf_folder(tmp_path_factory, base_run) -> Path:
    """``base_run`` as the simulator writes it for a test engineer: BLF, DBC, sideslip.toml, vehicle.toml."""
    from plant.export import write_run

    folder = tmp_path_factory.mktemp("blf")
    write_run(base_run, folder, "blf", stem="lc60")
    return folder


@pytest.fixture()
def blf_copy(tmp_path, blf_folder) -> Path:
    """A private copy of ``blf_folder`` that a test may break."""
    import shutil

    target = tmp_path / "logs"
    shutil.copytree(blf_folder, target)
    return target


def cli(*args: str):
    """Run the click command in-process -> click Result (exit_code, stdout, stderr)."""
    from click.testing import CliRunner

    from sideslip_cli.cli import main

    try:
        runner = CliRunner(mix_stderr=False)
    except TypeError:  # click >= 8.2 keeps stderr apart by default
        runner = CliRunner()
    return runner.invoke(main, [str(a) for a in args], catch_exceptions=False)


def files_under(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).rglob("*") if p.is_file()) if Path(folder).exists() else []
