"""Top-level batch outputs and rebuilding them from the per-log folders alone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from filters.errors import SideslipError, UsageError
from report_fixtures import make_rms, make_timeseries, page_content, pdf_has_text, pdf_page_count, pdf_text_runs
from reports.batch_report import rebuild_report, write_batch_outputs
from reports.log_results import RMS_COLUMNS, write_log_results
from test_tables import PAPER_TABLE_1

TOP_FILES = ["failures.csv", "report.pdf", "summary.csv", "table.csv", "table.md"]


def _summary_json(i: int, observers) -> dict:
    return {"sideslip_cli_version": "0.1.0", "created_utc": f"2026-12-12T09:0{i}:00+00:00",
            "log": f"/data/tests/run{i}.blf", "config": {"path": "/data/tests/sideslip.toml", "rate_hz": 100.0},
            "tuning": {"name": "experiment"}, "observers": list(observers),
            "versions": {"python": "3.11.7", "numpy": "2.4.6"}}


def _write_results(out: Path, n_logs: int = 7) -> pd.DataFrame:
    """Finished per-log folders of the paper's seven manoeuvres (or the first n_logs); run2 has no FUKF."""
    frames = []
    for i, (group, manoeuvre, *_values) in enumerate(PAPER_TABLE_1[:n_logs]):
        observers = ("kf", "laukf") if i == 2 else ("kf", "laukf", "fukf")
        ts = make_timeseries(observers, n=120, seed=i, with_states=False, with_slips=False)
        rms = make_rms(ts, observers, log=f"run{i}.blf", manoeuvre=manoeuvre, group=group)
        write_log_results(out / f"run{i}", ts, rms, _summary_json(i, observers), plots=False,
                          observers=observers, title=manoeuvre, nominal_stiffness_N_per_rad={})
        frames.append(rms)
    return pd.concat(frames, ignore_index=True)


@pytest.fixture(scope="module")
def batch(tmp_path_factory) -> tuple[Path, pd.DataFrame, list[str]]:
    out = tmp_path_factory.mktemp("batch")
    summary = _write_results(out)
    failures = pd.DataFrame([{"log": "sub/broken.blf", "stage": "import", "reason": "truncated at byte 4096"}])
    titles = write_batch_outputs(out, summary, failures)
    return out, summary, titles


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, pd.DataFrame, list[str]]:
    """Two logs and one failure: for the tests that rebuild again and again."""
    out = tmp_path_factory.mktemp("small")
    summary = _write_results(out, n_logs=2)
    failures = pd.DataFrame([{"log": "sub/broken.blf", "stage": "import", "reason": "truncated at byte 4096"}])
    titles = write_batch_outputs(out, summary, failures)
    return out, summary, titles


def test_top_files_written(batch) -> None:
    out, summary, _titles = batch
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == TOP_FILES
    back = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values={"rms_deg": [""]})
    assert tuple(back.columns) == RMS_COLUMNS and len(back) == len(summary) == 20
    np.testing.assert_allclose(back["rms_deg"], summary["rms_deg"], rtol=1e-8)
    failures = pd.read_csv(out / "failures.csv")
    assert failures.to_dict("records") == [{"log": "sub/broken.blf", "stage": "import",
                                            "reason": "truncated at byte 4096"}]
    table = pd.read_csv(out / "table.csv")
    assert list(table.columns) == ["group", "manoeuvre", "kf", "laukf", "fukf"]
    assert len(table) == 7 and table["fukf"].isna().sum() == 1  # run2 had no FUKF: blank, not 0
    assert "| Lane change (high μ) |" in (out / "table.md").read_text()


def test_report_pages(batch) -> None:
    out, _summary, titles = batch
    data = (out / "report.pdf").read_bytes()
    # table + chart + failures + one page per log
    assert pdf_page_count(data) == len(titles) == 3 + 7
    assert titles[0] == "RMS sideslip estimation error by manoeuvre and observer"
    assert titles[2] == "Failed logs (1)"
    assert titles[3:] == [f"{g}: {m}" for g, m, *_ in PAPER_TABLE_1]
    for title in titles:
        assert pdf_has_text(data, title), title
    # provenance, read from the per-log summary.json files
    for line in ("Logs: 7 with results, 1 failed (see failures.csv)", "Software: sideslip-cli 0.1.0",
                 "Tuning: experiment", "Config: /data/tests/sideslip.toml", "Rate: 100 Hz",
                 "Results created: 2026-12-12T09:00:00+00:00 to 2026-12-12T09:06:00+00:00"):
        assert pdf_has_text(data, line), line
    assert pdf_has_text(data, "Observers: kf, laukf, fukf (6); kf, laukf (1)")
    # run2's missing FUKF: exactly one "–" cell in the PDF table (drawn as one extra glyph)
    assert sum(len(run) == 1 and ord(run) < 32 for run in pdf_text_runs(data)) == 1


def test_no_failures_gives_header_only(tmp_path: Path, small) -> None:
    out, summary, _titles = small
    work = tmp_path / "out"
    shutil.copytree(out, work)
    titles = write_batch_outputs(work, summary, pd.DataFrame(columns=["log", "stage", "reason"]))
    assert (work / "failures.csv").read_text() == "log,stage,reason\n"
    assert not any(t.startswith("Failed logs") for t in titles)
    assert pdf_page_count((work / "report.pdf").read_bytes()) == 2 + 2


def test_rebuild_reproduces_the_batch_outputs(tmp_path: Path, small) -> None:
    out, _summary, titles = small
    work = tmp_path / "out"
    shutil.copytree(out, work)
    # an unfinished folder (no summary.json) and an atomic write in progress must be ignored
    (work / "run9").mkdir()
    (work / "run9" / "rms.csv").write_text((out / "run0" / "rms.csv").read_text().replace("run0", "run9"))
    (work / ".run1.tmp-host-1-x").mkdir()
    (work / ".run1.tmp-host-1-x" / "summary.json").write_text("{}")
    for name in ("summary.csv", "table.csv", "table.md", "report.pdf"):
        (work / name).unlink()
    rebuilt = rebuild_report(work)
    assert rebuilt == titles
    for name in ("summary.csv", "table.csv", "table.md", "failures.csv"):
        assert (work / name).read_bytes() == (out / name).read_bytes(), name
    assert pdf_page_count((work / "report.pdf").read_bytes()) == 3 + 2


def test_rebuild_without_failures_csv(tmp_path: Path, small) -> None:
    out, _summary, _titles = small
    work = tmp_path / "out"
    shutil.copytree(out, work)
    (work / "failures.csv").unlink()
    rebuild_report(work)
    assert (work / "failures.csv").read_text() == "log,stage,reason\n"


def test_rebuild_with_nothing_finished(tmp_path: Path) -> None:
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "timeseries.csv").write_text("time\n0\n")
    with pytest.raises(SideslipError, match="no finished results") as info:
        rebuild_report(tmp_path)
    assert info.value.exit_status == 1 and info.value.path == tmp_path
    assert "1 folder(s) without summary.json" in str(info.value)
    with pytest.raises(UsageError):
        rebuild_report(tmp_path / "missing")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["half"]  # nothing written


def test_same_log_name_in_two_folders(tmp_path: Path) -> None:
    frames = []
    for k, folder in enumerate(("a__lc", "b__lc")):
        ts = make_timeseries(("kf",), n=150, seed=k, with_states=False)
        ts["error_kf_deg"] *= (k + 1)
        rms = make_rms(ts, ("kf",), log="lc.blf", manoeuvre="Lane change", group="Constant speed")
        summary = _summary_json(k, ("kf",)) | {"log": f"/data/{folder[0]}/lc.blf"}
        write_log_results(tmp_path / folder, ts, rms, summary, plots=False, observers=("kf",),
                          title="LC", nominal_stiffness_N_per_rad={})
        frames.append(rms)
    summary = pd.concat(frames, ignore_index=True)
    write_batch_outputs(tmp_path, summary, pd.DataFrame(columns=["log", "stage", "reason"]))
    table = pd.read_csv(tmp_path / "table.csv")
    assert list(table["manoeuvre"]) == ["Lane change [lc.blf]", "Lane change [lc.blf #2]"]
    np.testing.assert_allclose(table["kf"], summary["rms_deg"], rtol=1e-8)
    titles = rebuild_report(tmp_path)
    assert titles[2:] == ["Constant speed: Lane change [lc.blf]", "Constant speed: Lane change [lc.blf #2]"]


def test_a_failure_while_building_keeps_the_old_outputs(tmp_path: Path, batch, monkeypatch) -> None:
    out, summary, _titles = batch
    work = tmp_path / "out"
    shutil.copytree(out, work)
    before = {p.name: p.read_bytes() for p in work.iterdir() if p.is_file()}
    import reports.batch_report as batch_report

    def crash(*_args, **_kwargs):
        raise MemoryError("while drawing")

    monkeypatch.setattr(batch_report, "_log_page", crash)
    with pytest.raises(MemoryError):
        write_batch_outputs(work, summary.assign(rms_deg=0.0), pd.DataFrame(columns=["log", "stage", "reason"]))
    assert {p.name: p.read_bytes() for p in work.iterdir() if p.is_file()} == before


def test_missing_summary_column_is_reported(tmp_path: Path) -> None:
    with pytest.raises(SideslipError, match="lacks columns \\['samples'\\]"):
        write_batch_outputs(tmp_path, pd.DataFrame(columns=[c for c in RMS_COLUMNS if c != "samples"]),
                            pd.DataFrame(columns=["log", "stage", "reason"]))


@pytest.mark.parametrize("result_is_newer", [True, False])
def test_rebuild_settles_a_log_both_failed_and_finished(tmp_path: Path, small, result_is_newer: bool) -> None:
    import os

    out, _summary, _titles = small
    work = tmp_path / "out"
    shutil.copytree(out, work)
    ts = make_timeseries(("kf",), n=150, with_states=False)
    rms = make_rms(ts, ("kf",), log="broken.blf", manoeuvre="Lane change (repaired)", group="Constant speed")
    write_log_results(work / "broken", ts, rms, _summary_json(0, ("kf",)) | {"log": "/data/tests/sub/broken.blf"},
                      plots=False, observers=("kf",), title="x", nominal_stiffness_N_per_rad={})
    failed_at = (work / "failures.csv").stat().st_mtime
    stamp = failed_at + 60 if result_is_newer else failed_at - 60
    os.utime(work / "broken" / "summary.json", (stamp, stamp))
    rebuild_report(work)
    failures = pd.read_csv(work / "failures.csv")
    table = pd.read_csv(work / "table.csv")
    if result_is_newer:  # fixed and rerun after the batch: the failure is history
        assert failures.empty and "Lane change (repaired)" in set(table["manoeuvre"]) and len(table) == 3
    else:  # the last batch failed on it: its older result is not reported as current
        assert list(failures["log"]) == ["sub/broken.blf"] and len(table) == 2


@pytest.mark.parametrize("result_is_newer", [True, False])
def test_a_copied_results_folder_settles_by_the_recorded_times_not_the_copys_mtimes(
        tmp_path: Path, small, result_is_newer: bool) -> None:
    # before: a results folder copied file by file (cp -r, an unpacked archive) gave summary.json a
    # newer mtime than failures.csv, and the stale result of a log the last batch failed on came
    # back into the table as current; batch.json and summary.json record when they were written
    import os

    from reports.batch_report import write_manifest

    out, _summary, _titles = small
    work = tmp_path / "out"
    shutil.copytree(out, work)
    write_manifest(work, Path("/data/tests"), [("run0.blf", "run0"), ("run1.blf", "run1"),
                                               ("sub/broken.blf", "broken")])
    batch_created = json.loads((work / "batch.json").read_text(encoding="utf-8"))["created_utc"]
    created = "2999-01-01T00:00:00+00:00" if result_is_newer else "2000-01-01T00:00:00+00:00"
    assert (created > batch_created) == result_is_newer
    ts = make_timeseries(("kf",), n=150, with_states=False)
    rms = make_rms(ts, ("kf",), log="broken.blf", manoeuvre="Lane change (stale)", group="Constant speed")
    write_log_results(work / "broken", ts, rms, _summary_json(0, ("kf",)) | {"log": "/data/tests/sub/broken.blf",
                                                                             "created_utc": created},
                      plots=False, observers=("kf",), title="x", nominal_stiffness_N_per_rad={})
    # the copy's mtimes say the opposite of the recorded times
    failed_at = (work / "failures.csv").stat().st_mtime
    stamp = failed_at - 60 if result_is_newer else failed_at + 60
    os.utime(work / "broken" / "summary.json", (stamp, stamp))
    rebuild_report(work)
    failures = pd.read_csv(work / "failures.csv")
    table = pd.read_csv(work / "table.csv")
    if result_is_newer:
        assert failures.empty and "Lane change (stale)" in set(table["manoeuvre"]) and len(table) == 3
    else:
        assert list(failures["log"]) == ["sub/broken.blf"] and len(table) == 2
        assert "Lane change (stale)" not in set(table["manoeuvre"])


def test_long_tables_continue_on_further_pages(tmp_path: Path) -> None:
    # 25 logs with no per-log folders: table pages and the chart only, no sideslip pages
    rows = [{"log": f"r{i:02d}.blf", "manoeuvre": f"Manoeuvre {i}", "group": f"G{i // 10}", "observer": obs,
             "rms_deg": 0.1 * i, "max_abs_deg": 1.0, "samples": 10, "window_start_s": 0.0, "window_end_s": 1.0}
            for i in range(25) for obs in ("kf", "laukf")]
    titles = write_batch_outputs(tmp_path, pd.DataFrame(rows), pd.DataFrame(columns=["log", "stage", "reason"]))
    assert titles == ["RMS sideslip estimation error by manoeuvre and observer",
                      "RMS sideslip estimation error by manoeuvre and observer (continued)",
                      "RMS sideslip error by manoeuvre and observer (chart)",
                      "RMS sideslip error by manoeuvre and observer (chart, continued)"]  # 15 + 10 rows
    data = (tmp_path / "report.pdf").read_bytes()
    assert pdf_page_count(data) == 4
    assert pdf_has_text(data, "Manoeuvre 24")
    runs = pdf_text_runs(data)
    # G1 (rows 10-19) is named on its first row and again atop the continued page (row 18)
    assert runs.count("G1") == 2 and runs.count("G0") == 1 and runs.count("G2") == 1
    assert len(pd.read_csv(tmp_path / "table.csv")) == 25


def test_folder_without_timeseries_keeps_its_table_row(tmp_path: Path, small) -> None:
    out, _summary, _titles = small
    work = tmp_path / "out"
    shutil.copytree(out, work)
    (work / "run1" / "timeseries.csv").unlink()
    titles = rebuild_report(work)
    assert titles[-1] == "Constant speed: Constant radius corner (low μ)"  # run1's page is left out
    assert len(titles) == 3 + 1
    assert len(pd.read_csv(work / "table.csv")) == 2


def test_a_log_page_on_the_reused_figure_is_the_page_on_a_new_one(tmp_path: Path) -> None:
    """report.pdf draws every log's page on one figure, cleared between pages: a page drawn after
    another log's (with other observers, lengths and values) shows exactly what the page drawn on
    a new figure shows, nothing of the page before."""
    from reports.batch_report import _LogPageFigure, _log_page, _LogResult

    results = []
    for i, (observers, n) in enumerate(((("kf", "laukf", "fukf"), 300), (("kf",), 120))):
        ts = make_timeseries(observers, n=n, seed=i, with_states=False, with_slips=False)
        ts["beta_kf_deg"] *= 3.0 * (i + 1)
        rms = make_rms(ts, observers, log=f"run{i}.blf")
        write_log_results(tmp_path / f"run{i}", ts, rms, {}, plots=False, observers=observers, title="t",
                          nominal_stiffness_N_per_rad={})
        results.append((_LogResult(tmp_path / f"run{i}", rms, {}), observers))
    reused = _LogPageFigure()
    for first, second in ((0, 1), (1, 0)):
        _log_page("first", "g", results[first][0], results[first][1], reused)
        _title, page = _log_page("second", "", results[second][0], results[second][1], reused)
        _title, fresh = _log_page("second", "", results[second][0], results[second][1])
        assert page is reused.fig and fresh is not page
        assert page_content(page) == page_content(fresh)


def test_a_log_page_names_its_reference(tmp_path: Path) -> None:
    """The legend says what the reference was: the INS (lateral speed) or, where only a measured
    sideslip channel (a Correvit's) is in the log, that channel."""
    from reports.batch_report import _log_page, _LogResult

    legends = {}
    for source in ("lateral_speed_m_s", "sideslip_rad"):
        ts = make_timeseries(("kf",), n=200, with_states=False, with_slips=False)
        if source == "sideslip_rad":
            ts["sideslip_rad"] = ts.pop("lateral_speed_m_s") / ts["speed_m_s"]
        rms = make_rms(ts, ("kf",), log=f"{source}.blf")
        write_log_results(tmp_path / source, ts, rms, {}, plots=False, observers=("kf",), title="t",
                          nominal_stiffness_N_per_rad={})
        _title, page = _log_page(source, "", _LogResult(tmp_path / source, rms, {}), ("kf",))
        legends[source] = page_content(page)["axes"][0]["legend"]
    assert "reference (INS)" in legends["lateral_speed_m_s"]
    assert "reference (measured sideslip)" in legends["sideslip_rad"]
    assert "reference (INS)" not in legends["sideslip_rad"]


def _long_named_table(n_rows: int, observers: list[str]) -> pd.DataFrame:
    """A batch's table (group, manoeuvre) x observers with names longer than any column holds."""
    index = pd.MultiIndex.from_tuples(
        [(f"Emergency braking on the wet handling track, group {i // 7}",
          f"lane_change_88kmh_mu080_driver_b_repeat_{i:02d}_with_trailer_loaded_to_40_t_copy{i:02d}")
         for i in range(n_rows)], names=["group", "manoeuvre"])
    values = np.linspace(0.01, 12.34, n_rows * len(observers)).reshape(n_rows, len(observers))
    values[3, 1] = np.nan                                  # a missing result
    return pd.DataFrame(values, index=index, columns=observers)


@pytest.mark.parametrize("observers", [["kf", "laekf", "laukf", "laukfe", "fukf"],
                                       ["kf", "kf+rts", "laekf", "laekf+rts", "laukf", "laukf+rts",
                                        "laukfe", "laukfe+rts", "fukf", "fukf+rts"]])
def test_report_table_and_chart_texts_fit_where_they_are_drawn(observers) -> None:
    # drawn, not estimated: every text of the table pages inside its cell, every label of the chart
    # clear of the next one and inside the page (five observers, or ten with --smooth's columns)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from reports.batch_report import _chart_pages, _failure_pages, _findings_pages, _table_pages

    table = _long_named_table(20, observers)
    long_log = "2026-12-18 wet handling track/driver B/" + table.index[0][1] + ".blf"
    failures = pd.DataFrame({"log": [long_log, "a.blf"], "stage": ["import", "observers"],
                             "reason": ["x" * 300, "word " * 60]})
    findings = [(table.index[0][1], ["tractor_yaw_rate looks inverted " * 12])]
    pages = (_table_pages(table, ["provenance"], [0] * len(table)) + _chart_pages(table)
             + _failure_pages(failures) + _findings_pages(findings))
    assert [t for t, _f in pages].count("RMS sideslip error by manoeuvre and observer (chart)") == 1
    assert len(pages) == 6                          # 18 + 2 table rows, 15 + 5 chart rows, 1 + 1
    for title, fig in pages:
        renderer = FigureCanvasAgg(fig).get_renderer()
        fig.draw(renderer)
        page = fig.bbox
        for ax in fig.axes:
            for table_artist in ax.tables:
                for (r, c), cell in table_artist.get_celld().items():
                    box, text = cell.get_window_extent(renderer), cell.get_text().get_window_extent(renderer)
                    assert box.x0 - 0.5 <= text.x0 and text.x1 <= box.x1 + 0.5, (title, r, c, cell.get_text().get_text())
                    assert box.y0 - 0.5 <= text.y0 and text.y1 <= box.y1 + 0.5, (title, r, c, cell.get_text().get_text())
            if ax.tables:
                continue
            labels = [t for t in ax.get_yticklabels() if t.get_text()]
            assert labels
            boxes = sorted((t.get_window_extent(renderer) for t in labels), key=lambda b: -b.y1)
            for upper, lower in zip(boxes, boxes[1:]):
                assert lower.y1 <= upper.y0 + 0.5, title            # no two labels overlap
            for b in boxes + [ax.get_legend().get_window_extent(renderer)]:
                assert page.x0 <= b.x0 and b.x1 <= page.x1 and page.y0 <= b.y0 and b.y1 <= page.y1, title
