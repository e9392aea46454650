"""``batch`` and ``report`` agree on what a results folder holds; rms.csv is read by one rule.

Faults measured on the code before this: after a log was deleted from the batch folder, a new
batch left it out of summary.csv while ``report`` put it back in; a resumed (skipped) log's rms
rows came back with an empty group read as NaN, unlike the rows of the run that wrote them.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pandas as pd
from click.testing import CliRunner

from reports.log_results import RMS_COLUMNS, RMS_NUMERIC_COLUMNS, read_rms_csv, write_log_results
from sideslip_cli.cli import main
from sideslip_cli.pipeline import RunOptions, process_log

FAST = ["--observers", "kf", "--no-plots", "--engine", "numpy"]


def _batch(folder: Path, out: Path):
    return CliRunner().invoke(main, ["batch", str(folder), "--out", str(out), "--jobs", "1", *FAST])


def test_report_and_batch_agree_after_a_log_is_deleted(log_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _batch(log_folder, out).exit_code == 0
    deleted = sorted(log_folder.glob("*.blf"))[0]
    deleted.unlink()
    second = _batch(log_folder, out)
    assert second.exit_code == 0, second.output
    batch_summary = (out / "summary.csv").read_bytes()
    assert pd.read_csv(out / "summary.csv")["log"].tolist() == [p.name for p in sorted(log_folder.glob("*.blf"))]
    report = CliRunner().invoke(main, ["report", str(out)])
    assert report.exit_code == 0, report.output
    assert (out / "summary.csv").read_bytes() == batch_summary
    assert "1 finished result(s)" in report.stdout
    # the result folder of the deleted log is left out with a word, by both commands
    for said in (second.stderr, report.stderr):
        assert re.search(rf"1 finished result folder\(s\) .* left out of the report: {deleted.stem}", said), said


def test_every_rms_column_is_written_and_read_by_one_rule(tmp_path: Path) -> None:
    rows = [{"log": "a.blf", "manoeuvre": "", "group": "", "observer": "kf", "rms_deg": float("nan"),
             "max_abs_deg": float("nan"), "samples": 0, "window_start_s": float("nan"),
             "window_end_s": float("nan")},
            {"log": "NA", "manoeuvre": "None", "group": "nan", "observer": "laukf", "rms_deg": 0.5,
             "max_abs_deg": 1.0, "samples": 10, "window_start_s": 0.0, "window_end_s": 0.09}]
    ts = pd.DataFrame({"time": [0.0, 0.01], "valid": [1, 1]})
    write_log_results(tmp_path / "a", ts, pd.DataFrame(rows, columns=list(RMS_COLUMNS)), {}, plots=False,
                      observers=["kf"], title="a", nominal_stiffness_N_per_rad={})
    frame = read_rms_csv(tmp_path / "a" / "rms.csv")
    assert tuple(frame.columns) == RMS_COLUMNS
    for column in RMS_COLUMNS:
        first, second = frame[column].tolist()
        if column in RMS_NUMERIC_COLUMNS:
            assert (math.isnan(first) if column != "samples" else first == 0) and second == rows[1][column]
        else:
            assert first == rows[0].get(column, "") and second == rows[1].get(column, ""), column   # text stays text


def test_a_skipped_log_reports_the_rows_its_run_wrote(log_folder: Path, tmp_path: Path) -> None:
    config = log_folder / "sideslip.toml"
    config.write_text("\n".join(line for line in config.read_text().splitlines()
                                if not line.startswith("group")) + "\n")
    log = sorted(log_folder.glob("*.blf"))[0]
    options = RunOptions(out_dir=tmp_path / "out", observers=("kf",), plots=False, force=False, engine="numpy")
    done = process_log(log, options)
    skipped = process_log(log, options)
    assert (done.status, skipped.status) == ("done", "skipped")
    assert done.rms[0]["group"] == "" and skipped.rms[0]["group"] == ""
    for was, now in zip(done.rms, skipped.rms, strict=True):
        for column in RMS_COLUMNS:
            if column in RMS_NUMERIC_COLUMNS:
                assert math.isclose(now[column], was[column], rel_tol=1e-8), column
            else:
                assert now[column] == was[column], column
