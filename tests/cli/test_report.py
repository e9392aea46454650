"""``sideslip-cli report RESULTS_DIR`` rebuilds the comparison from finished results only."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pandas as pd
from click.testing import CliRunner

from reports.log_results import write_log_results
from sideslip_cli.cli import main

REPO = Path(__file__).resolve().parents[2]


def _fixtures():
    """tests/reports/report_fixtures.py (synthetic result frames), loaded by path."""
    if "report_fixtures" in sys.modules:
        return sys.modules["report_fixtures"]
    spec = importlib.util.spec_from_file_location("report_fixtures", REPO / "tests" / "reports" / "report_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["report_fixtures"] = module
    spec.loader.exec_module(module)
    return module


def _finished(out: Path, name: str, manoeuvre: str, group: str, observers=("kf", "laukf")) -> None:
    fx = _fixtures()
    ts = fx.make_timeseries(observers, n=120, with_states=False, with_slips=False)
    rms = fx.make_rms(ts, observers, log=f"{name}.blf", manoeuvre=manoeuvre, group=group)
    write_log_results(out / name, ts, rms, {"sideslip_cli_version": "0.1.0", "tuning": {"name": "experiment"}},
                      plots=False, observers=observers, title=manoeuvre, nominal_stiffness_N_per_rad={})


def test_report_rebuilds_from_finished_folders(tmp_path: Path) -> None:
    _finished(tmp_path, "lc_high", "Lane change (high mu)", "Constant speed")
    _finished(tmp_path, "crc_sc", "Constant radius corner (low mu)", "SC braking")
    (tmp_path / "unfinished").mkdir()  # no summary.json: ignored
    (tmp_path / "unfinished" / "rms.csv").write_text("log\nx\n")
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "2 finished result(s)" in result.stdout
    assert "| Constant speed | Lane change (high mu) |" in result.stdout  # the table is printed
    for name in ("summary.csv", "table.csv", "table.md", "failures.csv", "report.pdf"):
        assert (tmp_path / name).is_file(), name
    table = pd.read_csv(tmp_path / "table.csv")
    assert sorted(table["manoeuvre"]) == ["Constant radius corner (low mu)", "Lane change (high mu)"]


def test_a_damaged_finished_result_is_named_and_not_counted(tmp_path: Path) -> None:
    # before: "report rebuilt from 2 finished result(s)", exit 0, and the damaged one silently not in the table
    _finished(tmp_path, "lc_high", "Lane change (high mu)", "Constant speed")
    _finished(tmp_path, "crc_sc", "Constant radius corner (low mu)", "SC braking")
    (tmp_path / "crc_sc" / "summary.json").write_text("{cut short")
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 1, result.output
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "crc_sc: its rms.csv or summary.json cannot be read" in warnings[0], result.stderr
    assert "report rebuilt from 1 finished result(s)" in result.stdout
    assert list(pd.read_csv(tmp_path / "table.csv")["manoeuvre"]) == ["Lane change (high mu)"]


def test_report_without_results_exits_1(tmp_path: Path) -> None:
    (tmp_path / "half").mkdir()
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 1
    assert "no finished results" in result.stderr and "Traceback" not in result.output
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "report.pdf").exists()


def test_report_on_missing_folder_is_usage_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["report", str(tmp_path / "nowhere")])
    assert result.exit_code == 2
    assert "results folder not found" in result.stderr


def test_a_result_folder_deleted_by_hand_is_named_not_silently_left_out(tmp_path: Path) -> None:
    # before: "report rebuilt from 1 finished result(s)", exit 0, and the batch's lc_low missing from the
    # table without a word; a log the batch failed on is in failures.csv and report.pdf already
    from reports.batch_report import write_manifest

    _finished(tmp_path, "lc_high", "Lane change (high mu)", "Constant speed")
    write_manifest(tmp_path, tmp_path / "day", [("a/lc_high.blf", "lc_high"), ("a/lc_low.blf", "lc_low"),
                                                ("b/broken.blf", "broken")])
    (tmp_path / "failures.csv").write_text("log,stage,reason\nb/broken.blf,import,truncated\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 1, result.output
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1, result.stderr
    assert "a/lc_low.blf" in warnings[0] and "lc_low" in warnings[0] and "rerun the batch" in warnings[0]
    assert "broken" not in result.stderr
    assert list(pd.read_csv(tmp_path / "table.csv")["manoeuvre"]) == ["Lane change (high mu)"]
