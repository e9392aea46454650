"""``calibrate`` on the real passenger car (UAHL-RevStED's OBD_Sample.csv, docs/real-car.md) as the
tool is judged: calibrated on the log's first half, scored by ``run`` on its second half.

The halves are cut from the real file into the test's own folder (the file is never copied into the
repository). Calibrate takes the first half with the files of tests/integration/data/uahl-revsted/;
the calibrated vehicle.toml and tuning.toml must load, ``run`` must take them, and the calibrated
observer's RMS against the Correvit on the second half must be no worse than the start files'.
The observer is the laekf, the best of the five on this log (docs/real-car.md). A short budget
(two folds, two iterations) keeps it to seconds of CPU; the documented figures use the defaults.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from filters.tuning import load_tuning
from filters.vehicle import load_vehicle
from sideslip_cli.cli import main

from .conftest import engine_for

DATA = Path(__file__).resolve().parent / "data" / "uahl-revsted"
OBSERVER = "laekf"


@pytest.fixture(scope="module")
def halves(realdata: Path, tmp_path_factory) -> tuple[Path, Path]:
    log = realdata / "uahl-revsted" / "OBD_Sample.csv"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    rows = list(csv.reader(log.open(newline="")))
    header, body = rows[0], rows[1:]
    folder = tmp_path_factory.mktemp("halves")
    out = []
    for name, part in (("first.csv", body[:len(body) // 2]), ("second.csv", body[len(body) // 2:])):
        with (folder / name).open("w", newline="") as f:
            csv.writer(f).writerows([header] + part)
        out.append(folder / name)
    return out[0], out[1]


def _run_rms(log: Path, config: Path, tuning: str, out: Path) -> dict[str, float]:
    result = CliRunner().invoke(main, ["run", str(log), "--config", str(config), "--tuning", tuning,
                                       "--observers", OBSERVER, "--engine", engine_for(), "--out", str(out)])
    assert result.exit_code == 0, result.output
    with (out / log.stem / "rms.csv").open(newline="") as f:
        return {row["observer"]: float(row["rms_deg"]) for row in csv.DictReader(f)}


def test_calibrated_on_the_first_half_no_worse_on_the_second(halves, tmp_path: Path) -> None:
    first, second = halves
    cal = tmp_path / "cal"
    result = CliRunner().invoke(main, ["calibrate", str(first), "--config", str(DATA / "sideslip.toml"),
                                       "--out", str(cal), "--observers", OBSERVER, "--folds", "2",
                                       "--iterations", "2", "--engine", engine_for()])
    assert result.exit_code == 0, result.output
    record = json.loads((cal / "calibration.json").read_text())
    assert record["folds"]["kind"] == "time blocks"
    assert [s["name"] for s in record["stiffness"]] == ["1f", "1r"]          # the car's adaptive groups
    assert [q["name"] for q in record["q_scales"][OBSERVER]] == ["sideslip", "yaw", "stiffness"]   # planar: no roll
    # the files load, and run takes them
    vehicle = load_vehicle(cal / "vehicle.toml")
    assert vehicle.layout.state_names == ("beta1", "r1")
    load_tuning(cal / "tuning.toml")
    config = tmp_path / "sideslip.toml"
    config.write_text((DATA / "sideslip.toml").read_text().replace('vehicle = "vehicle.toml"',
                                                                  f'vehicle = "{(cal / "vehicle.toml").as_posix()}"'))
    start = _run_rms(second, DATA / "sideslip.toml", "experiment", tmp_path / "start")
    fitted = _run_rms(second, config, str(cal / "tuning.toml"), tmp_path / "fitted")
    assert fitted[OBSERVER] <= start[OBSERVER], (start, fitted)


def test_calibrate_start_rms_is_runs_rms(halves, tmp_path: Path) -> None:
    """One source of truth for the reference: calibrate's start RMS over the log is run's."""
    from filters.calibration import start_errors
    from sideslip_cli.calibrate import CalibrateOptions, load_logs
    import math

    import numpy as np

    first, _ = halves
    logs, setup, _ = load_logs([first], CalibrateOptions(out_dir=tmp_path, config_path=DATA / "sideslip.toml",
                                                         observers=("kf",)))
    err = start_errors("kf", setup.vehicle, setup.tuning, logs, engine="numpy")[0][0]
    rms = math.degrees(math.sqrt(float(np.mean(err[logs[0].valid] ** 2))))
    ran = CliRunner().invoke(main, ["run", str(first), "--config", str(DATA / "sideslip.toml"), "--observers", "kf",
                                    "--engine", "numpy", "--out", str(tmp_path / "run")])
    assert ran.exit_code == 0, ran.output
    with (tmp_path / "run" / "first" / "rms.csv").open(newline="") as f:
        row = next(csv.DictReader(f))
    assert rms == pytest.approx(float(row["rms_deg"]), rel=1e-6)
