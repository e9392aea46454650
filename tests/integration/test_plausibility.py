"""The mistakes of a test day, end to end: each one is found, named and printed, never silent.

Every faulty log is the 5 s lane change of ``base_run`` (conftest) with one mistake made in its
sideslip.toml, its DBC or its values. Before the plausibility checks (docs/checks.md) each of
these printed a confident table with exit 0 and no warning, or (the bit error) failed the log.
The clean logs must give no finding at all.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from .conftest import Source, cli, engine_for, si_sources, write_table_log


FAST = ("--no-plots", "--engine", "numpy", "--observers", "kf,laukf")   # what the checks need, quickly


def _run(log: Path, out: Path, *extra: str, options=FAST):
    return cli("run", log, "--out", out, *options, *extra)


def _summary(out: Path, stem: str) -> dict:
    return json.loads((out / stem / "summary.json").read_text())


def _findings(summary: dict) -> list[dict]:
    return [f for check in summary["checks"]["checks"] for f in check["findings"]]


def _finding_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("finding: ")]


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{old!r} not in {path}"
    path.write_text(text.replace(old, new))


@pytest.fixture()
def inverted_yaw_log(tmp_path, base_run) -> Path:
    """The yaw gyro logged z-down, and the config forgets ``invert = true``."""
    sources = si_sources(base_run.sensors)
    sources["tractor_yaw_rate"] = Source("rad/s", invert=True)
    log = write_table_log(tmp_path / "logs", base_run, stem="yaw", sources=sources)
    _edit(log.parent / "sideslip.toml", 'column = "x_tractor_yaw_rate", unit = "rad/s", invert = true',
          'column = "x_tractor_yaw_rate", unit = "rad/s"')
    return log


def test_a_forgotten_yaw_rate_invert_is_named_with_its_fix(inverted_yaw_log, tmp_path):
    result = _run(inverted_yaw_log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    lines = _finding_lines(result.stderr)
    assert any("yaw.csv" in line and "tractor_yaw_rate looks inverted" in line and "set invert = true" in line
               for line in lines), result.stderr
    findings = _findings(_summary(tmp_path / "out", "yaw"))
    assert {f["channel"] for f in findings} >= {"tractor_yaw_rate"}
    assert not any(f["channel"] in ("tractor_lat_accel", "steer") for f in findings), findings


def test_strict_turns_the_finding_into_a_failure_and_keeps_the_result(inverted_yaw_log, tmp_path):
    out = tmp_path / "out"
    result = _run(inverted_yaw_log, out, "--strict")
    assert result.exit_code == 1
    assert re.search(r"error: .*yaw\.csv: checks: 1 plausibility finding", result.stderr), result.stderr
    summary = _summary(out, "yaw")               # written whole, so the numbers can be looked at
    assert summary["checks"]["findings"] == 1 and (out / "yaw" / "rms.csv").is_file()


def test_speed_in_kmh_read_as_m_s_is_named_by_the_wheel_slips(tmp_path, base_run):
    sources = si_sources(base_run.sensors)
    sources["speed"] = Source("km/h")
    log = write_table_log(tmp_path / "logs", base_run, stem="kmh", sources=sources)
    _edit(log.parent / "sideslip.toml", 'column = "x_speed", unit = "km/h"', 'column = "x_speed", unit = "m/s"')
    result = _run(log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    lines = _finding_lines(result.stderr)
    assert any("speed reads 3.6 x the wheel speeds" in line and 'unit = "km/h"' in line for line in lines), result.stderr
    slips = next(c for c in _summary(tmp_path / "out", "kmh")["checks"]["checks"] if c["name"] == "wheel_slip")
    assert slips["status"] == "finding"
    assert all(s == pytest.approx(1 - 1 / 3.6, abs=0.02) for s in slips["numbers"]["median_slip"].values())


def test_a_dbc_with_the_wrong_byte_order_is_found(blf_copy, tmp_path):
    """The yaw rate's signal declared big-endian (Motorola) over the same two bytes."""
    dbc = blf_copy / "sideslip-sim.dbc"
    text = dbc.read_text()
    swapped = re.sub(r"SG_ AngRateZ : 16\|16@1-", "SG_ AngRateZ : 23|16@0-", text)
    assert swapped != text
    dbc.write_text(swapped)
    log = next(blf_copy.glob("*.blf"))
    result = _run(log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    summary = _summary(tmp_path / "out", log.stem)
    findings = _findings(summary)
    assert findings and _finding_lines(result.stderr)
    nis = next(c for c in summary["checks"]["checks"] if c["name"] == "nis")
    assert nis["status"] == "finding"
    assert any(f["channel"] == "tractor_yaw_rate" for f in findings), findings


def test_a_speed_source_that_stops_early_is_found(tmp_path, base_run):
    log = write_table_log(tmp_path / "logs", base_run, stem="dies")
    frame = pd.read_csv(log, dtype={"time_s": str})
    t = frame["time_s"].astype(float) - float(frame["time_s"].iloc[0])
    frame.loc[t > 1.0, "x_speed"] = np.nan
    frame.to_csv(log, index=False)
    result = _run(log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    assert any("speed stops at 1.00 s" in line for line in _finding_lines(result.stderr)), result.stderr
    coverage = next(c for c in _summary(tmp_path / "out", "dies")["checks"]["checks"] if c["name"] == "coverage")
    assert coverage["numbers"]["channels"]["speed"]["covered"] == pytest.approx(0.2, abs=0.01)


@pytest.fixture(scope="module")
def clean_result(tmp_path_factory, base_run):
    """The clean SI table log of ``base_run`` through ``run``: (out folder, result)."""
    folder = tmp_path_factory.mktemp("clean")
    log = write_table_log(folder / "logs", base_run, stem="si")
    return folder / "out", _run(log, folder / "out", options=("--no-plots", "--engine", engine_for()))


def test_one_absurd_value_is_dropped_counted_and_the_log_still_runs(tmp_path, base_run, clean_result):
    log = write_table_log(tmp_path / "logs", base_run, stem="bit")
    frame = pd.read_csv(log, dtype={"time_s": str})
    frame.loc[250, "x_tractor_yaw_rate"] = 1e30
    frame.to_csv(log, index=False)
    result = _run(log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    assert any("tractor_yaw_rate: 1 of 501 samples outside the physical range" in line
               for line in _finding_lines(result.stderr)), result.stderr
    summary = _summary(tmp_path / "out", "bit")
    assert summary["import"]["out_of_range"]["tractor_yaw_rate"]["samples"] == 1
    assert summary["import"]["channels"]["tractor_yaw_rate"]["out_of_range"] == 1
    ts = pd.read_csv(tmp_path / "out" / "bit" / "timeseries.csv")
    assert np.nanmax(np.abs(ts["tractor_yaw_rate_rad_s"])) < 1.0     # never passed on
    rms = pd.read_csv(tmp_path / "out" / "bit" / "rms.csv").set_index("observer")["rms_deg"]
    clean = pd.read_csv(clean_result[0] / "si" / "rms.csv").set_index("observer")["rms_deg"]
    assert np.all(np.abs(rms - clean[rms.index]) < 0.05)            # as if the sample had been missing


def test_clean_logs_give_no_finding(clean_result, blf_folder, tmp_path):
    out, result = clean_result
    assert result.exit_code == 0 and not _finding_lines(result.stderr), result.stderr
    summary = _summary(out, "si")
    assert summary["checks"]["findings"] == 0, summary["checks"]["messages"]
    ran = {c["name"]: c["status"] for c in summary["checks"]["checks"]}
    assert ran["lat_accel_vs_yaw.tractor"] == ran["yaw_vs_steer"] == ran["wheel_slip"] == ran["nis"] == "ok"
    result = _run(next(blf_folder.glob("*.blf")), tmp_path / "out")
    assert result.exit_code == 0 and not _finding_lines(result.stderr), result.stderr


def test_batch_marks_the_log_with_findings_and_counts_it_last(inverted_yaw_log, base_run, tmp_path):
    folder = inverted_yaw_log.parent
    write_table_log(folder / "clean", base_run, stem="clean")
    out = tmp_path / "out"
    result = cli("batch", folder, "--out", out, *FAST, "--jobs", "1")
    assert result.exit_code == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1].startswith("2 processed, 0 skipped (results current), 0 failed, "
                                                             "1 with plausibility findings")
    table = pd.read_csv(out / "table.csv", keep_default_na=False)
    marks = dict(zip(table["manoeuvre"], table["check_findings"]))
    assert marks == {"yaw": 1, "clean": 0}
    assert "⚠" in (out / "table.md").read_text()
    strict = cli("batch", folder, "--out", out, *FAST, "--jobs", "1", "--strict")
    assert strict.exit_code == 1                                     # resumed, and still refused
    assert "1 skipped (results current), 1 failed, 1 with plausibility findings" in strict.stdout
    failures = pd.read_csv(out / "failures.csv")
    assert list(failures["stage"]) == ["checks"]
    assert list(pd.read_csv(out / "table.csv")["manoeuvre"]) == ["clean"]


@pytest.mark.parametrize("log", ["blf-lane-change/lane_change_88kmh_mu020.blf", "mcap-j-turn/j_turn_88kmh_mu080.mcap",
                                 "asc-braking-corner/corner_35kmh_mu015_sc.asc"])
def test_the_shipped_examples_give_no_finding_before_estimation(log):
    """The checks that need no observer, on the three shipped logs (the NIS check too is clean on
    them: docs/checks.md, measured with run --engine numpy)."""
    from filters.plausibility import findings_of, pre_estimation_checks
    from formats.importer import import_log
    from sideslip_cli.pipeline import RunOptions, check_data, prepare_setup

    path = Path(__file__).resolve().parents[2] / "examples" / log
    setup = prepare_setup(path, RunOptions())
    aligned = import_log(path, setup.config, wheel_radius_m=setup.vehicle.tyre.rolling_radius)
    results = pre_estimation_checks(check_data(aligned, setup))
    assert findings_of(results) == [], [f.text() for f in findings_of(results)]
    assert {r.name: r.status for r in results}["lat_accel_vs_yaw.tractor"] == "ok"


def test_a_forgotten_invert_of_the_ins_lateral_speed_is_named(tmp_path, base_run):
    """The INS logs y to the right and the config forgets ``invert``: the reference sideslip has the
    wrong sign, and the RMS would blame the observers for it."""
    sources = si_sources(base_run.sensors)
    sources["lateral_speed"] = Source("m/s", invert=True)
    log = write_table_log(tmp_path / "logs", base_run, stem="vy", sources=sources)
    _edit(log.parent / "sideslip.toml", 'column = "x_lateral_speed", unit = "m/s", invert = true',
          'column = "x_lateral_speed", unit = "m/s"')
    result = _run(log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    assert any("vy.csv" in line and "lateral_speed looks inverted" in line and "set invert = true" in line
               for line in _finding_lines(result.stderr)), result.stderr
    assert [f["channel"] for f in _findings(_summary(tmp_path / "out", "vy"))] == ["lateral_speed"]


def test_an_rms_over_less_than_two_seconds_is_said_to_be_the_start_transient(tmp_path, base_run):
    log = write_table_log(tmp_path / "logs", base_run, stem="short", window=(0.0, 1.2))
    result = _run(log, tmp_path / "out")
    assert result.exit_code == 0, result.stderr
    assert "the RMS counts only 121 samples (1.21 s), under 2 s" in result.stderr, result.stderr
    assert any("under 2 s" in w for w in _summary(tmp_path / "out", "short")["warnings"])
