"""The comparison table: the paper's Table 1 layout, Markdown, CSV, missing values."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

from filters.layout import OBSERVERS
from reports.tables import MISSING, NO_GROUP_LABEL, paper_table, table_csv_text, table_markdown

# The paper's Table 1 (Morrison & Cebon 2016): group, manoeuvre, KF, LAUKF, FUKF RMS error in degrees.
PAPER_TABLE_1 = [
    ("Constant speed", "Constant radius corner (low μ)", 3.29, 0.26, 0.21),
    ("Constant speed", "Lane change (low μ)", 0.36, 0.14, 0.24),
    ("Constant speed", "Lane change (high μ)", 0.22, 0.15, 0.19),
    ("ASD braking", "Constant radius corner (low μ)", 1.62, 0.98, 5.05),
    ("ASD braking", "Lane change (low μ)", 0.33, 0.41, 3.30),
    ("SC braking", "Constant radius corner (low μ)", 8.21, 1.03, 3.01),
    ("SC braking", "Lane change (low μ)", 3.68, 1.27, 0.83),
]


def paper_summary(order: str = "by_log") -> pd.DataFrame:
    """rms.csv rows of seven logs carrying the paper's values; observers listed fukf first."""
    rows = []
    for i, (group, manoeuvre, kf, laukf, fukf) in enumerate(PAPER_TABLE_1):
        for observer, value in (("fukf", fukf), ("kf", kf), ("laukf", laukf)):
            rows.append({"log": f"run{i}.blf", "manoeuvre": manoeuvre, "group": group, "observer": observer,
                         "rms_deg": value, "max_abs_deg": 2 * value, "samples": 1000,
                         "window_start_s": 2.0, "window_end_s": 14.0})
    frame = pd.DataFrame(rows)
    if order == "by_observer":  # every log interleaved: groups must still come out together
        frame = frame.sort_values(["observer", "log"], kind="stable").reset_index(drop=True)
    return frame


@pytest.mark.parametrize("order", ["by_log", "by_observer"])
def test_layout_matches_paper_table_1(order: str) -> None:
    table = paper_table(paper_summary(order))
    assert list(table.index) == [(g, m) for g, m, *_ in PAPER_TABLE_1]
    assert table.index.names == ["group", "manoeuvre"]
    assert list(table.columns) == ["kf", "laukf", "fukf"]  # the order of filters.layout.OBSERVERS
    expected = np.array([row[2:] for row in PAPER_TABLE_1])
    np.testing.assert_array_equal(table.to_numpy(), expected)


def test_observer_columns_follow_layout_order() -> None:
    summary = paper_summary()
    extra = summary[summary.observer == "kf"].assign(observer="laukfe", rms_deg=0.5)
    extra2 = summary[summary.observer == "kf"].assign(observer="laekf", rms_deg=0.7)
    table = paper_table(pd.concat([extra, summary, extra2]))
    assert list(table.columns) == list(OBSERVERS)  # kf, laekf, laukf, laukfe, fukf whatever the row order


def test_markdown_shows_each_group_once() -> None:
    text = table_markdown(paper_table(paper_summary()))
    lines = text.strip().split("\n")
    assert len(lines) == 2 + 7
    assert lines[0] == ("| Group | Manoeuvre | KF RMS error (°) | LAUKF RMS error (°) | FUKF RMS error (°) |")
    assert lines[1] == "| --- | --- | ---: | ---: | ---: |"
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    assert [c[0] for c in cells] == ["Constant speed", "", "", "ASD braking", "", "SC braking", ""]
    assert cells[0][1:] == ["Constant radius corner (low μ)", "3.29", "0.26", "0.21"]
    assert cells[4][1:] == ["Lane change (low μ)", "0.33", "0.41", "3.30"]  # two decimals, like the paper
    assert cells[6][1:] == ["Lane change (low μ)", "3.68", "1.27", "0.83"]


def test_missing_observer_is_blank_not_zero() -> None:
    summary = paper_summary()
    # FUKF not run on the high-mu lane change, and KF had no valid sample on another log
    summary = summary[~((summary.log == "run2.blf") & (summary.observer == "fukf"))].copy()
    summary.loc[(summary.log == "run5.blf") & (summary.observer == "kf"), "rms_deg"] = np.nan
    table = paper_table(summary)
    assert np.isnan(table.loc[("Constant speed", "Lane change (high μ)"), "fukf"])
    assert np.isnan(table.loc[("SC braking", "Constant radius corner (low μ)"), "kf"])
    assert np.isfinite(table.drop(index=[("Constant speed", "Lane change (high μ)"),
                                         ("SC braking", "Constant radius corner (low μ)")]).to_numpy()).all()
    md = table_markdown(table).split("\n")
    assert md[4].endswith(f"| 0.22 | 0.15 | {MISSING} |")
    assert f"| {MISSING} | 1.03 | 3.01 |" in md[7]
    back = pd.read_csv(io.StringIO(table_csv_text(table)))
    assert back["fukf"].isna().sum() == 1 and back["kf"].isna().sum() == 1
    assert not (back[["kf", "laukf", "fukf"]] == 0).any().any()


def test_csv_round_trip() -> None:
    table = paper_table(paper_summary())
    back = pd.read_csv(io.StringIO(table_csv_text(table)))
    assert list(back.columns) == ["group", "manoeuvre", "kf", "laukf", "fukf"]
    assert list(back["group"]) == [g for g, *_ in PAPER_TABLE_1]
    np.testing.assert_array_equal(back[["kf", "laukf", "fukf"]].to_numpy(), table.to_numpy())


def test_repeat_runs_and_unnamed_logs_get_distinct_rows() -> None:
    summary = paper_summary()
    repeat = summary[summary.log == "run1.blf"].assign(log="run1b.blf", rms_deg=9.0)
    unnamed = summary[summary.log == "run0.blf"].assign(log="free.mcap", manoeuvre="", group="")
    table = paper_table(pd.concat([summary, repeat, unnamed], ignore_index=True))
    assert len(table) == 9
    labels = list(table.index)
    assert ("Constant speed", "Lane change (low μ) [run1.blf]") in labels
    assert ("Constant speed", "Lane change (low μ) [run1b.blf]") in labels
    assert labels[-1] == ("", "free.mcap")  # no manoeuvre name: the log's name stands in
    assert table.loc[("Constant speed", "Lane change (low μ) [run1b.blf]"), "kf"] == 9.0
    # in table.md the log without a group is not shown as one more row of the group above it
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in table_markdown(table).strip().split("\n")[2:]]
    assert cells[-1][:2] == [NO_GROUP_LABEL, "free.mcap"] and cells[-2][0] == ""
    assert "\n,free.mcap," in table_csv_text(table)      # table.csv keeps the group blank


def test_markdown_escapes_pipes() -> None:
    summary = paper_summary()
    summary["manoeuvre"] = summary["manoeuvre"].str.replace("Lane change", "LC | DLC")
    md = table_markdown(paper_table(summary))
    assert "LC \\| DLC" in md
    assert all(line.count("|") - line.count("\\|") == 6 for line in md.strip().split("\n"))


def test_same_file_name_twice_stays_two_rows() -> None:
    # two logs called lc.blf in different sub-folders: the rms rows carry the same log name
    first = paper_summary()[lambda f: f.log == "run1.blf"].assign(log="lc.blf")
    second = first.assign(rms_deg=first["rms_deg"] * 10)
    table = paper_table(pd.concat([first, second], ignore_index=True))
    assert list(table.index) == [("Constant speed", "Lane change (low μ) [lc.blf]"),
                                 ("Constant speed", "Lane change (low μ) [lc.blf #2]")]
    np.testing.assert_allclose(table.loc[("Constant speed", "Lane change (low μ) [lc.blf #2]")].to_numpy(),
                               [3.6, 1.4, 2.4])


def test_smoothed_estimates_are_their_own_columns_after_their_observer() -> None:
    """``--smooth`` rows "<observer>+rts" become columns right after their observer, in csv and md."""
    summary = paper_summary()
    smoothed = summary.assign(observer=summary["observer"] + "+rts", rms_deg=summary["rms_deg"] * 0.5)
    table = paper_table(pd.concat([smoothed, summary]))
    assert list(table.columns) == ["kf", "kf+rts", "laukf", "laukf+rts", "fukf", "fukf+rts"]
    np.testing.assert_array_equal(table["laukf+rts"].to_numpy(), 0.5 * table["laukf"].to_numpy())
    csv = pd.read_csv(io.StringIO(table_csv_text(table)))
    assert "laukf+rts" in csv.columns
    assert "LAUKF+RTS RMS error (°)" in table_markdown(table)
