"""One log's result folder: columns, round-trip, JSON conversion, whole-or-nothing."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from report_fixtures import kill_when_ready, make_rms, make_timeseries, pdf_page_count
from filters.errors import SideslipError
from reports.log_results import RMS_COLUMNS, is_finished, summary_json_text, write_log_results

OBS = ("kf", "laukf", "fukf")
NOMINAL = {"1f": 4.5e5, "1r": 8.0e5, "2": 1.4e6}


def _write(out: Path, *, plots: bool, ts=None, rms=None, summary=None, observers=OBS) -> Path:
    ts = make_timeseries(observers) if ts is None else ts
    rms = make_rms(ts, observers) if rms is None else rms
    return write_log_results(out, ts, rms, summary or {"input": {"sha256": "ab" * 32}}, plots=plots,
                             observers=observers, title="Lane change (high mu)",
                             nominal_stiffness_N_per_rad=NOMINAL)


def test_folder_holds_the_four_files(tmp_path: Path) -> None:
    out = _write(tmp_path / "lc_high_mu", plots=True)
    assert out == tmp_path / "lc_high_mu"
    assert sorted(p.name for p in out.iterdir()) == ["plots.pdf", "rms.csv", "summary.json", "timeseries.csv"]
    assert is_finished(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["files"][-1] == "summary.json"
    assert len(summary["plot_pages"]) == pdf_page_count((out / "plots.pdf").read_bytes()) == 5
    assert [p.name for p in tmp_path.iterdir()] == ["lc_high_mu"]


def test_no_plots_means_no_pdf(tmp_path: Path, monkeypatch) -> None:
    import reports.plots

    def quick_plots(path, *_args, **_kwargs):  # the real pages are tested in test_plots.py
        Path(path).write_bytes(b"%PDF-1.4 stand-in")
        return ["page"]

    monkeypatch.setattr(reports.plots, "write_log_plots", quick_plots)
    out = _write(tmp_path / "x", plots=True)
    assert (out / "plots.pdf").is_file()
    _write(out, plots=False)  # the rerun replaces the folder: no stale plots.pdf
    assert sorted(p.name for p in out.iterdir()) == ["rms.csv", "summary.json", "timeseries.csv"]
    assert "plot_pages" not in json.loads((out / "summary.json").read_text())


def test_csv_round_trip(tmp_path: Path) -> None:
    ts = make_timeseries(OBS)
    ts.loc[10:20, "beta_fukf_deg"] = np.nan  # a gap must come back as a gap, not 0
    out = _write(tmp_path / "x", plots=False, ts=ts)
    back = pd.read_csv(out / "timeseries.csv")
    assert list(back.columns) == list(ts.columns)
    assert back["beta_fukf_deg"].isna().sum() == 11
    assert back["valid"].dtype.kind == "i" and set(back["valid"].unique()) <= {0, 1}
    for column in ts.columns:
        np.testing.assert_allclose(back[column].to_numpy(float), ts[column].to_numpy(float),
                                   rtol=1e-8, atol=0, equal_nan=True, err_msg=column)
    # the RMS recomputed from the written file matches the rms.csv written beside it
    rms = pd.read_csv(out / "rms.csv")
    assert tuple(rms.columns) == RMS_COLUMNS
    valid = back["valid"].astype(bool)
    for _, row in rms.iterrows():
        err = back.loc[valid, f"error_{row['observer']}_deg"].dropna()
        assert row["rms_deg"] == pytest.approx(math.sqrt((err ** 2).mean()), rel=1e-7)
        assert row["samples"] == valid.sum()


def test_rms_columns_are_reordered_and_checked(tmp_path: Path) -> None:
    ts = make_timeseries(OBS)
    rms = make_rms(ts, OBS)
    out = _write(tmp_path / "x", plots=False, ts=ts, rms=rms[list(reversed(RMS_COLUMNS))])
    assert tuple(pd.read_csv(out / "rms.csv").columns) == RMS_COLUMNS
    with pytest.raises(SideslipError, match="missing \\['samples'\\]"):
        _write(tmp_path / "y", plots=False, ts=ts, rms=rms.drop(columns="samples"))
    assert not (tmp_path / "y").exists()


def test_summary_json_converts_numpy_nan_and_paths(tmp_path: Path) -> None:
    summary = {
        "rms": np.float64(0.25), "nan": float("nan"), "inf": np.float32("inf"), "n": np.int64(7),
        "flag": np.bool_(True), "array": np.array([1.0, np.nan]), "path": Path("logs") / "a.blf",
        "nested": {"tuple": (1, 2), 3: "int key"}, "set": {"b", "a"},
    }
    out = _write(tmp_path / "x", plots=False, summary=summary)
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["rms"] == 0.25 and back["nan"] is None and back["inf"] is None
    assert back["n"] == 7 and back["flag"] is True and back["array"] == [1.0, None]
    assert back["path"] == str(Path("logs") / "a.blf")
    assert back["nested"] == {"tuple": [1, 2], "3": "int key"} and back["set"] == ["a", "b"]
    assert json.loads(summary_json_text({"x": np.nan})) == {"x": None}


def test_failure_while_plotting_keeps_previous_result(tmp_path: Path, monkeypatch) -> None:
    out = _write(tmp_path / "x", plots=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def half_a_pdf_then_crash(path, *_args, **_kwargs):
        Path(path).write_bytes(b"%PDF-1.4 half")
        raise MemoryError("out of memory while plotting")

    import reports.plots

    monkeypatch.setattr(reports.plots, "write_log_plots", half_a_pdf_then_crash)
    with pytest.raises(MemoryError):
        _write(out, plots=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # old result, byte for byte
    assert [p.name for p in tmp_path.iterdir()] == ["x"]


_KILLED_DURING_PLOTS = """
import sys, time
from pathlib import Path
sys.path[:0] = [sys.argv[2], sys.argv[3]]
import reports.plots
from report_fixtures import make_rms, make_timeseries
from reports.log_results import write_log_results

def slow_plots(path, *args, **kwargs):
    Path(path).write_bytes(b"%PDF-1.4 partial")
    print("plotting", flush=True)
    time.sleep(60)

reports.plots.write_log_plots = slow_plots
ts = make_timeseries(("kf",), n=150)
write_log_results(Path(sys.argv[1]), ts, make_rms(ts, ("kf",)), {"run": 2}, plots=True, observers=("kf",),
                  title="t", nominal_stiffness_N_per_rad={})
"""


def test_sigkill_while_plotting_keeps_previous_result(tmp_path: Path) -> None:
    out = _write(tmp_path / "x", plots=False, summary={"run": 1})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    repo = Path(__file__).resolve().parents[2]
    # killed once the CSVs are written and the PDF is half-written
    kill_when_ready([_KILLED_DURING_PLOTS, str(out), str(repo), str(Path(__file__).parent)], "plotting")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert json.loads((out / "summary.json").read_text())["run"] == 1
    # the killed writer's half folder is hidden, so a resumed batch never takes it for a result
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith(".")] == ["x"]


def test_timeseries_csv_is_what_pandas_writes(tmp_path: Path) -> None:
    """The fast CSV writer against pandas' own to_csv (the oracle): NaN, inf, -0, tiny and huge
    values, integers, booleans, an empty frame, and more rows than one formatting block."""
    from reports import log_results
    from reports.log_results import FLOAT_FORMAT, write_timeseries_csv

    rng = np.random.default_rng(5)
    n = log_results.CSV_ROWS_PER_BLOCK + 7
    frame = pd.DataFrame({
        "time": np.arange(n) / 100.0,
        "x": rng.standard_normal(n) * 10.0 ** rng.integers(-12, 12, n),
        "valid": (np.arange(n) % 3 == 0).astype(np.int8),
        "flag": np.arange(n) % 2 == 0,
        "f32": rng.standard_normal(n).astype(np.float32),
    })
    frame.loc[[0, 5, n - 1], "x"] = [np.nan, np.inf, -0.0]
    frame.loc[3, "f32"] = np.nan
    for case in (frame, frame.iloc[:0], frame.assign(text="a,b")):
        ours, theirs = tmp_path / "ours.csv", tmp_path / "theirs.csv"
        write_timeseries_csv(ours, case)
        case.to_csv(theirs, index=False, float_format=FLOAT_FORMAT, na_rep="", lineterminator="\n")
        assert ours.read_bytes() == theirs.read_bytes()


def test_timeseries_columns_write_what_pandas_writes(tmp_path: Path) -> None:
    """A mapping column -> array (what `run` passes, no pandas frame) is written byte for byte as
    pandas writes the DataFrame of the same columns (the oracle), also with a text column."""
    from reports.log_results import FLOAT_FORMAT, write_timeseries_csv

    frame = make_timeseries(OBS, n=50)
    frame.loc[3:7, "beta_kf_deg"] = np.nan
    columns = {name: frame[name].to_numpy() for name in frame.columns}
    for case, oracle in ((columns, frame), ({**columns, "note": np.array(["a,b"] * 50, dtype=object)},
                                            frame.assign(note="a,b"))):
        ours, theirs = tmp_path / "ours.csv", tmp_path / "theirs.csv"
        write_timeseries_csv(ours, case)
        oracle.to_csv(theirs, index=False, float_format=FLOAT_FORMAT, na_rep="", lineterminator="\n")
        assert ours.read_bytes() == theirs.read_bytes()


def test_rms_rows_write_what_pandas_writes() -> None:
    """rms.csv from plain rows against pandas' to_csv of the same rows (the oracle): NaN and None,
    text that needs quoting, an integer column with a gap (pandas makes it float), big integers."""
    from reports.log_results import FLOAT_FORMAT, rms_csv_text

    ts = make_timeseries(OBS)
    rows = make_rms(ts, OBS, manoeuvre='J-turn, "fast" (µ 0.8)', group="").to_dict("records")
    rows[1].update(rms_deg=float("nan"), max_abs_deg=float("nan"), samples=0, window_start_s=float("nan"),
                   failure="numerical failure (LinAlgError: x, y)\nsecond line")
    rows[2].update(failure=None, samples=1_234_567_891)
    gap = [dict(row, samples=None if i == 0 else row["samples"]) for i, row in enumerate(rows)]
    for case in (rows, gap, rows[:0]):
        oracle = pd.DataFrame(case, columns=list(RMS_COLUMNS)).fillna({"failure": ""})
        expected = oracle.to_csv(index=False, float_format=FLOAT_FORMAT, na_rep="", lineterminator="\n")
        assert rms_csv_text(case) == expected


def test_result_folder_from_columns_and_rows_is_the_frames_one(tmp_path: Path) -> None:
    """write_log_results from plain columns and rows writes the same timeseries.csv, rms.csv and
    summary.json as from DataFrames (the pages from plain columns: test_plots.py)."""
    ts = make_timeseries(OBS)
    rms = make_rms(ts, OBS)
    frames = _write(tmp_path / "frames", plots=False, ts=ts, rms=rms)
    plain = _write(tmp_path / "plain", plots=False, ts={c: ts[c].to_numpy() for c in ts.columns},
                   rms=rms.to_dict("records"))
    for name in ("timeseries.csv", "rms.csv", "summary.json"):
        assert (plain / name).read_bytes() == (frames / name).read_bytes(), name


def test_columns_of_other_lengths_are_refused(tmp_path: Path) -> None:
    ts = make_timeseries(OBS)
    columns = {c: ts[c].to_numpy() for c in ts.columns}
    columns["beta_kf_deg"] = columns["beta_kf_deg"][:-1]
    with pytest.raises(SideslipError, match="another shape"):
        _write(tmp_path / "x", plots=False, ts=columns, rms=make_rms(ts, OBS))
    assert not (tmp_path / "x").exists()
