"""The comparison table of the paper's Table 1: manoeuvres down, observers across, RMS in degrees.

Rows are grouped by ``group`` (for example "Constant speed", "ASD braking", "SC braking"),
groups and manoeuvres in the order they first appear in the summary; observers follow
:data:`filters.layout.OBSERVERS`. A missing value (observer not run on a log, or no valid
samples) stays NaN: blank in CSV, "–" in Markdown and PDF, never 0.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from filters.errors import SideslipError
from filters.layout import OBSERVERS
from reports.atomic import atomic_write_text
from reports.log_results import base_observer

MISSING = "–"  # en dash, as in the paper's tables
# Plausibility checks (docs/checks.md): an extra last column, the spec's columns stay as they are.
CHECKS_COLUMN = "check_findings"   # table.csv: findings of the log's checks, 0 none, blank not recorded
CHECKS_HEADING = "Checks"          # table.md / report.pdf: "ok", "⚠ N" (N findings) or "–"
FINDING_MARK = "⚠"
GROUP_LEVEL = "group"
MANOEUVRE_LEVEL = "manoeuvre"
TABLE_CSV_FLOAT_FORMAT = "%.9g"


def observer_order(names: Sequence[str]) -> list[str]:
    """Distinct ``names`` in the order of ``filters.layout.OBSERVERS``, unknown names after, as met;
    a smoothed estimate ("laukf+rts", ``--smooth``) right after its observer."""
    seen = list(dict.fromkeys(str(n) for n in names))
    base = {n: base_observer(n)[0] for n in seen}
    bases = [o for o in OBSERVERS if o in base.values()] + [b for b in dict.fromkeys(base.values()) if b not in OBSERVERS]
    return [n for b in bases for n in sorted((n for n in seen if base[n] == b), key=lambda n: n != b)]


def observer_heading(name: str) -> str:
    """Column heading of an observer, like the paper's "KF RMS error (°)"."""
    return f"{name.upper()} RMS error (°)"


def _text(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return str(value).strip()


def instance_keys(summary: pd.DataFrame) -> list[tuple[str, int]]:
    """(log, n) per row: the n-th result for the same log name and observer is log instance n.

    The ``log`` column holds a file name, so two logs of the same name in different sub-folders
    give rows with equal ``log``; counting repeats of (log, observer) tells them apart whatever
    the row order.
    """
    seen: Counter = Counter()
    keys = []
    for log, observer in zip(summary["log"].astype(str), summary["observer"].astype(str)):
        keys.append((log, seen[(log, observer)]))
        seen[(log, observer)] += 1
    return keys


def with_log_instances(summary: pd.DataFrame) -> pd.DataFrame:
    """``summary`` with its ``log`` made unique per log instance (``name``, ``name #2``, ...)."""
    frame = summary.copy()
    keys = instance_keys(frame)
    frame["log"] = [log if n == 0 else f"{log} #{n + 1}" for log, n in keys]
    frame["_instance"] = keys
    return frame


def row_labels(summary: pd.DataFrame) -> pd.DataFrame:
    """One row per (log) in first-appearance order with its ``group`` and table ``manoeuvre`` label.

    The label is the manoeuvre name, or the log name when there is none. When two logs carry the
    same group and manoeuvre (repeat runs), both labels get the log appended: "Lane change [run2.blf]".
    """
    logs = summary.drop_duplicates("log", keep="first")
    frame = pd.DataFrame({
        "log": logs["log"].map(_text).to_numpy(),
        GROUP_LEVEL: logs["group"].map(_text).to_numpy() if "group" in logs else "",
        MANOEUVRE_LEVEL: logs["manoeuvre"].map(_text).to_numpy() if "manoeuvre" in logs else "",
    })
    frame[MANOEUVRE_LEVEL] = [m or log for m, log in zip(frame[MANOEUVRE_LEVEL], frame["log"])]
    duplicated = frame.duplicated([GROUP_LEVEL, MANOEUVRE_LEVEL], keep=False)
    frame.loc[duplicated, MANOEUVRE_LEVEL] = [f"{m} [{log}]" for m, log in
                                              zip(frame.loc[duplicated, MANOEUVRE_LEVEL], frame.loc[duplicated, "log"])]
    # groups together, in the order each group first appears; manoeuvres keep their order inside
    group_rank = {g: i for i, g in enumerate(dict.fromkeys(frame[GROUP_LEVEL]))}
    frame["_rank"] = frame[GROUP_LEVEL].map(group_rank)
    return frame.sort_values("_rank", kind="stable").drop(columns="_rank").reset_index(drop=True)


def paper_table(summary: pd.DataFrame) -> pd.DataFrame:
    """The paper's Table 1 layout from summary rows (the rms.csv columns).

    Returns a frame indexed by (``group``, ``manoeuvre``), one column per observer (named as in
    ``filters.layout.OBSERVERS``, in that order), values ``rms_deg`` in degrees, NaN where an
    observer has no result for that manoeuvre. Two logs of the same file name (different
    sub-folders) stay two rows (see :func:`with_log_instances`).
    """
    needed = ("log", "observer", "rms_deg")
    missing = [c for c in needed if c not in summary.columns]
    if missing:
        raise SideslipError(f"summary has no {', '.join(missing)} column: expected the rms.csv columns, "
                            f"found {list(summary.columns)}", hint="rebuild it with sideslip-cli report")
    summary = with_log_instances(summary) if len(summary) else summary
    observers = observer_order(summary["observer"]) if len(summary) else []
    labels = row_labels(summary) if len(summary) else pd.DataFrame(columns=["log", GROUP_LEVEL, MANOEUVRE_LEVEL])
    rms = pd.to_numeric(summary["rms_deg"], errors="coerce")
    values = (pd.DataFrame({"log": summary["log"].map(_text), "observer": summary["observer"].astype(str), "rms": rms})
              .drop_duplicates(["log", "observer"], keep="last")
              .pivot(index="log", columns="observer", values="rms"))
    body = values.reindex(index=labels["log"].tolist(), columns=observers)
    body.index = pd.MultiIndex.from_arrays([labels[GROUP_LEVEL].tolist(), labels[MANOEUVRE_LEVEL].tolist()],
                                           names=[GROUP_LEVEL, MANOEUVRE_LEVEL])
    body.columns = pd.Index(observers, name="observer")
    return body.astype(float)


def format_rms(value, digits: int = 2) -> str:
    """An RMS for display: fixed digits, "–" for NaN/None."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return MISSING
    return MISSING if not np.isfinite(number) else f"{number:.{digits}f}"


# the group cell heading the rows of logs no [[manoeuvre]] gives a group (table.csv keeps it blank):
# a blank cell there would read as more rows of the group above
NO_GROUP_LABEL = "(no group)"


def display_rows(table: pd.DataFrame, digits: int = 2) -> list[list[str]]:
    """Rows of text cells ``[group, manoeuvre, rms...]``, the group shown only on its first row
    (:data:`NO_GROUP_LABEL` for logs without a group that follow a group's rows)."""
    rows = []
    previous = None
    for (group, manoeuvre), values in zip(table.index, table.itertuples(index=False)):
        shown = "" if group == previous else (group or (NO_GROUP_LABEL if previous is not None else ""))
        rows.append([shown, manoeuvre] + [format_rms(v, digits) for v in values])
        previous = group
    return rows


def check_mark(findings: int | None) -> str:
    """The Checks cell of one log: "ok", "⚠ N" or "–" (a result made before the checks existed)."""
    if findings is None:
        return MISSING
    return "ok" if findings == 0 else f"{FINDING_MARK} {findings}"


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table_markdown(table: pd.DataFrame, *, digits: int = 2, checks: Sequence[int | None] | None = None,
                   notes: Sequence[tuple[str, Sequence[str]]] = ()) -> str:
    """The table as GitHub Markdown, like the paper's Table 1.

    First column the group (shown once per group), then the manoeuvre, then one right-aligned
    column per observer headed "KF RMS error (°)" etc.; missing values as "–". ``checks`` (one per
    row: the number of plausibility findings, None if not recorded) adds a last column "Checks";
    ``notes`` ((manoeuvre label, finding lines) per flagged log) are listed under the table.
    """
    headings = ["Group", "Manoeuvre"] + [observer_heading(o) for o in table.columns]
    aligns = [" --- ", " --- "] + [" ---: "] * len(table.columns)
    if checks is not None:
        headings.append(CHECKS_HEADING)
        aligns.append(" :---: ")
    lines = ["| " + " | ".join(headings) + " |", "|" + "|".join(aligns) + "|"]
    for index, row in enumerate(display_rows(table, digits)):
        if checks is not None:
            row = row + [check_mark(checks[index])]
        lines.append("| " + " | ".join(_md_cell(c) for c in row) + " |")
    if notes:
        lines.append("")
        lines.append(f"{FINDING_MARK} Plausibility findings (see each log's summary.json, docs/checks.md):")
        lines.append("")
        for label, messages in notes:
            for message in messages:
                lines.append(f"- {_md_cell(label)}: {_md_cell(message)}")
    return "\n".join(lines) + "\n"


def table_csv_text(table: pd.DataFrame, checks: Sequence[int | None] | None = None) -> str:
    """CSV text: ``group, manoeuvre, <observer>...`` (observer names as columns), RMS in degrees, NaN blank;
    with ``checks`` a last column ``check_findings`` (findings per log, blank where not recorded)."""
    frame = table.reset_index()
    if checks is not None:
        frame[CHECKS_COLUMN] = pd.array(list(checks), dtype="Int64")
    return frame.to_csv(index=False, float_format=TABLE_CSV_FLOAT_FORMAT, na_rep="", lineterminator="\n")


def write_table_csv(table: pd.DataFrame, path: Path) -> Path:
    """Write :func:`table_csv_text` atomically to ``path``."""
    return atomic_write_text(path, table_csv_text(table))


def write_table_markdown(table: pd.DataFrame, path: Path, *, digits: int = 2) -> Path:
    """Write :func:`table_markdown` atomically to ``path``."""
    return atomic_write_text(path, table_markdown(table, digits=digits))
