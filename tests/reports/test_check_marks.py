"""The plausibility mark beside each log in table.csv, table.md and report.pdf (docs/checks.md)."""

from __future__ import annotations

import pandas as pd

from report_fixtures import make_rms, make_timeseries, pdf_has_text
from reports.batch_report import rebuild_report, write_batch_outputs
from reports.log_results import write_log_results
from reports.tables import CHECKS_COLUMN, check_mark, paper_table, table_csv_text, table_markdown

MESSAGE = "tractor_yaw_rate looks inverted (yaw_vs_steer: correlation -0.99): set invert = true"


def _write(out, name, manoeuvre, checks):
    observers = ("kf", "laukf")
    ts = make_timeseries(observers, n=200, seed=len(name), with_states=False, with_slips=False)
    rms = make_rms(ts, observers, log=f"{name}.blf", manoeuvre=manoeuvre, group="G")
    summary = {"log": f"/d/{name}.blf", "observers": list(observers), "created_utc": "2026-12-18T01:00:00+00:00"}
    if checks is not None:
        summary["checks"] = checks
    write_log_results(out / name, ts, rms, summary, plots=False, observers=observers, title=manoeuvre,
                      nominal_stiffness_N_per_rad={})
    return rms


def test_marks_follow_each_logs_summary_json(tmp_path):
    flagged = {"findings": 1, "messages": [MESSAGE], "checks": []}
    clean = {"findings": 0, "messages": [], "checks": []}
    summary = pd.concat([_write(tmp_path, "a", "Lane change", flagged), _write(tmp_path, "b", "J-turn", clean),
                         _write(tmp_path, "c", "Corner", None)], ignore_index=True)
    titles = write_batch_outputs(tmp_path, summary, pd.DataFrame(columns=["log", "stage", "reason"]))
    table = pd.read_csv(tmp_path / "table.csv", keep_default_na=False)
    assert list(table.columns) == ["group", "manoeuvre", "kf", "laukf", CHECKS_COLUMN]   # the spec's, then ours
    assert dict(zip(table["manoeuvre"], table[CHECKS_COLUMN].astype(str))) == {"Lane change": "1", "J-turn": "0",
                                                                                "Corner": ""}
    md = (tmp_path / "table.md").read_text()
    assert "| Checks |" in md.splitlines()[0]
    rows = {line.split("|")[2].strip(): line.split("|")[-2].strip() for line in md.splitlines()[2:5]}
    assert rows == {"Lane change": "⚠ 1", "J-turn": "ok", "Corner": "–"}
    assert f"- Lane change: {MESSAGE}" in md
    assert any("Plausibility findings" in t for t in titles)
    pdf = (tmp_path / "report.pdf").read_bytes()
    assert pdf_has_text(pdf, "Checks") and pdf_has_text(pdf, "ok") and pdf_has_text(pdf, MESSAGE)
    rebuild_report(tmp_path)                                   # the same from the folders alone
    assert pd.read_csv(tmp_path / "table.csv", keep_default_na=False)[CHECKS_COLUMN].astype(str).tolist() == ["1", "0", ""]


def test_results_without_checks_keep_the_table_as_it_was(tmp_path):
    summary = _write(tmp_path, "a", "Lane change", None)
    write_batch_outputs(tmp_path, summary, pd.DataFrame(columns=["log", "stage", "reason"]))
    assert CHECKS_COLUMN not in pd.read_csv(tmp_path / "table.csv").columns
    table = paper_table(summary)
    assert (tmp_path / "table.md").read_text() == table_markdown(table)
    assert table_csv_text(table) == (tmp_path / "table.csv").read_text()


def test_check_mark_cells():
    assert [check_mark(n) for n in (None, 0, 3)] == ["–", "ok", "⚠ 3"]
