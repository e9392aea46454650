"""The top of a results folder: summary.csv, table.csv, table.md, failures.csv and report.pdf.

What a results folder holds is defined once, by :func:`current_result_folders`: when ``batch``
wrote it, the finished per-log folders of the logs in that batch's list (``batch.json``, written
by :func:`write_manifest`: a log deleted from the batch folder or left out by ``--pattern`` is
not in it); without ``batch.json`` (folders written by ``run`` only), every finished per-log
folder. ``batch`` and ``report`` both build their files with :func:`rebuild_report`, so they
agree by construction; the finished folders left out are named, never dropped silently.
``write_batch_outputs`` writes the same files from frames a caller already has. A per-log folder without summary.json is
unfinished (summary.json is written last) and ignored; hidden folders (``.name.tmp-...``, an
atomic write in progress) are never looked at.

report.pdf: page 1 the comparison table (the paper's Table 1 layout) and the provenance read
from the per-log summary.json files; then a grouped bar chart of the RMS by manoeuvre and
observer (horizontal bars, CHART_ROWS_PER_PAGE manoeuvres a page); then the failures, if any; then one page per log with the tractor sideslip of every
observer against the reference and the error.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd

from filters.errors import SideslipError, UsageError
from reports.atomic import atomic_write_bytes, atomic_write_text
from reports.plots import A4_LANDSCAPE_IN, EM_PER_CHAR
from reports.log_results import (FAILURE_COLUMN, RMS_COLUMNS, RMS_FILE, SMOOTHED_SUFFIX, SPEC_RMS_COLUMNS, SUMMARY_FILE,
                                 TIMESERIES_FILE, base_observer, estimate_columns, read_rms_csv, read_summary,
                                 with_failure_column)
from reports.tables import (
    CHECKS_HEADING, FINDING_MARK, GROUP_LEVEL, MANOEUVRE_LEVEL, check_mark, display_rows, instance_keys,
    observer_order, paper_table, row_labels, table_csv_text, table_markdown, with_log_instances,
)

SUMMARY_CSV = "summary.csv"
TABLE_CSV = "table.csv"
TABLE_MD = "table.md"
FAILURES_CSV = "failures.csv"
REPORT_PDF = "report.pdf"
MANIFEST_JSON = "batch.json"
FAILURE_COLUMNS: tuple[str, ...] = ("log", "stage", "reason")
FLOAT_FORMAT = "%.9g"

TABLE_ROWS_PER_PAGE = 18
FAILURES_PER_PAGE = 28


# --- reading results -----------------------------------------------------------------------------

def finished_folders(results_dir: Path) -> list[Path]:
    """Per-log folders under ``results_dir`` holding summary.json and rms.csv (hidden ones skipped)."""
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        return []
    return sorted(p for p in results_dir.iterdir()
                  if p.is_dir() and not p.name.startswith(".")
                  and (p / SUMMARY_FILE).is_file() and (p / RMS_FILE).is_file())


def write_manifest(out_dir: Path, batch_folder: Path, entries: Sequence[tuple[str, str]]) -> Path:
    """Write ``batch.json``: the batch folder and, per log of the batch in order, its label and result folder.

    ``entries``: (log path relative to the batch folder, result folder name under ``out_dir``).
    """
    import json

    data = {"batch_folder": str(batch_folder),
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "logs": [{"log": label, "result": name} for label, name in entries]}
    return atomic_write_text(Path(out_dir) / MANIFEST_JSON, json.dumps(data, indent=2, ensure_ascii=False) + "\n")


def read_manifest(results_dir: Path) -> list[dict] | None:
    """The ``logs`` entries of ``batch.json`` (None when there is none); SideslipError when unreadable."""
    import json

    path = Path(results_dir) / MANIFEST_JSON
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        entries = [e for e in data["logs"] if isinstance(e, dict) and isinstance(e.get("result"), str)]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SideslipError(f"cannot read {MANIFEST_JSON}: expected the list of a batch's logs, found "
                            f"{type(exc).__name__}: {exc}", path=path,
                            hint="rerun the batch, or delete it to report every finished folder") from exc
    return entries


@dataclass(frozen=True)
class ResultFolders:
    """What a results folder holds (:func:`current_result_folders`).

    included: the finished per-log folders that count, in the batch's order (else by name);
    left_out: finished folders that do not count (not in the last batch's list);
    unfinished: result folders of the batch's list without a finished result (failed, or not run);
    from_batch: whether ``batch.json`` decided.
    """

    included: list[Path]
    left_out: list[Path]
    unfinished: list[str]
    from_batch: bool


def current_result_folders(results_dir: Path) -> ResultFolders:
    """The one definition of what ``results_dir`` holds, used by ``batch`` and ``report`` alike."""
    results_dir = Path(results_dir)
    finished = finished_folders(results_dir)
    entries = read_manifest(results_dir)
    if entries is None:
        return ResultFolders(finished, [], [], False)
    by_name = {p.name: p for p in finished}
    names = list(dict.fromkeys(e["result"] for e in entries))
    included = [by_name[n] for n in names if n in by_name]
    wanted = set(names)
    return ResultFolders(included, [p for p in finished if p.name not in wanted],
                         [n for n in names if n not in by_name], True)


def missing_results(results_dir: Path) -> list[tuple[str, str]]:
    """(log, result folder name) of every log of the last batch (batch.json) that has no finished
    result folder and is not in failures.csv: a folder deleted by hand, which the tables would
    otherwise leave out without a word. Empty without batch.json."""
    results_dir = Path(results_dir)
    folders = current_result_folders(results_dir)
    if not folders.from_batch or not folders.unfinished:
        return []
    failed: list[str] = []
    try:
        failed = list(pd.read_csv(results_dir / FAILURES_CSV, keep_default_na=False, dtype=str)["log"])
    except (OSError, ValueError, KeyError, pd.errors.ParserError):
        pass
    unfinished = set(folders.unfinished)
    return [(str(e.get("log")), e["result"]) for e in (read_manifest(results_dir) or [])
            if e["result"] in unfinished and not any(_same_log(str(e.get("log") or ""), f) for f in failed)]


@dataclass
class _LogResult:
    """One finished per-log folder as the report needs it."""

    folder: Path
    rms: pd.DataFrame
    summary: dict = field(default_factory=dict)


def unit1_name(summary: dict) -> str:
    """Unit 1's name from a summary.json's layout section ("tractor" for results written before it)."""
    try:
        return str(summary["layout"]["units"][0]["name"])
    except (KeyError, IndexError, TypeError):
        return "tractor"


# what reading a finished per-log folder's rms.csv or summary.json may raise when it is damaged
_UNREADABLE = (SideslipError, OSError, ValueError, pd.errors.ParserError)


def _load(folder: Path) -> _LogResult | None:
    try:
        rms = read_rms_csv(folder / RMS_FILE)
        summary = read_summary(folder)
    except _UNREADABLE:
        return None
    return _LogResult(folder, rms, summary)


def unreadable_results(folders: Sequence[Path]) -> list[tuple[Path, str]]:
    """(folder, why) for each finished per-log folder whose rms.csv or summary.json cannot be read:
    the report leaves it out (as :func:`rebuild_report` does), so the caller can say so."""
    out: list[tuple[Path, str]] = []
    for folder in folders:
        try:
            read_rms_csv(Path(folder) / RMS_FILE)
            read_summary(Path(folder))
        except _UNREADABLE as exc:
            out.append((Path(folder), f"{type(exc).__name__}: {exc}"))
    return out


def _key_and_values(rms: pd.DataFrame) -> tuple[tuple, np.ndarray]:
    """(log names, observers) of an rms table, and its rms_deg in that sorted order."""
    order = sorted(zip(rms["log"].astype(str), rms["observer"].astype(str),
                       pd.to_numeric(rms["rms_deg"], errors="coerce")))
    key = tuple((log, obs) for log, obs, _v in order)
    return key, np.array([v for _l, _o, v in order], dtype=float)


def _match_folders(summary: pd.DataFrame, results: Sequence[_LogResult]) -> dict[tuple[str, int], _LogResult]:
    """Find the per-log folder of each log instance in ``summary`` by its rms rows.

    A folder matches when it holds the same (log, observer) rows with the same RMS values
    (to 1e-7 relative: the CSV keeps 9 digits); failing that, the only folder with those rows.
    """
    by_key: dict[tuple, list[tuple[np.ndarray, _LogResult]]] = {}
    for result in results:
        key, values = _key_and_values(result.rms)
        by_key.setdefault(key, []).append((values, result))
    matched = {}
    frame = summary.copy()
    frame["_instance"] = instance_keys(frame)
    for instance, rows in frame.groupby("_instance", sort=False):
        key, values = _key_and_values(rows)
        candidates = by_key.get(key, [])
        best = next((i for i, (v, _r) in enumerate(candidates)
                     if np.allclose(v, values, rtol=1e-7, atol=1e-12, equal_nan=True)), None)
        if best is None and len(candidates) == 1:
            best = 0
        if best is not None:
            matched[instance] = candidates.pop(best)[1]
    return matched


# --- provenance ----------------------------------------------------------------------------------

def _get(mapping, *path, default=None):
    value = mapping
    for key in path:
        if not isinstance(value, dict) or key not in value:
            return default
        value = value[key]
    return value


def _distinct(values, limit: int = 3) -> str:
    counts = Counter(str(v) for v in values if v is not None and v != "")
    if not counts:
        return "not recorded"
    items = [f"{value} ({n})" if len(counts) > 1 else value for value, n in counts.most_common()]
    text = "; ".join(items[:limit])
    return text + (f"; and {len(items) - limit} more" if len(items) > limit else "")


def provenance_lines(summaries: Sequence[dict], *, n_logs: int, n_failed: int, now: datetime | None = None) -> list[str]:
    """Text lines saying how the results were made, from the per-log summary.json contents."""
    now = now or datetime.now(timezone.utc)
    created = sorted(str(s.get("created_utc")) for s in summaries if s.get("created_utc"))
    lines = [
        f"Report written {now.strftime('%Y-%m-%d %H:%M UTC')}",
        f"Logs: {n_logs} with results" + (f", {n_failed} failed (see {FAILURES_CSV})" if n_failed else ", none failed"),
        f"Results created: {created[0]} to {created[-1]}" if created else "Results created: not recorded",
        f"Software: sideslip-cli {_distinct(s.get('sideslip_cli_version') for s in summaries)}",
        f"Config: {_distinct(_get(s, 'config', 'path') for s in summaries)}",
        f"Tuning: {_distinct(_get(s, 'tuning', 'name') for s in summaries)}",
        f"Observers: {_distinct(', '.join(map(str, s.get('observers') or [])) for s in summaries)}",
        f"Rate: {_distinct(_fmt_rate(_get(s, 'config', 'rate_hz')) for s in summaries)}",
    ]
    versions = [s.get("versions") for s in summaries if isinstance(s.get("versions"), dict)]
    if versions:
        parts = [f"{k} {_distinct([v.get(k) for v in versions], limit=2)}" for k in list(versions[0])[:6]]
        lines.append("Versions: " + ", ".join(parts))
    lines.append("RMS over the samples marked valid (speed above min_speed, inside the manoeuvre window).")
    return lines


def _fmt_rate(value) -> str | None:
    try:
        return f"{float(value):.0f} Hz"
    except (TypeError, ValueError):
        return None


# --- the PDF -------------------------------------------------------------------------------------

def _figure(title: str, *, constrained: bool = True):
    """An A4 landscape page titled ``title``. ``constrained=False``: no layout engine, for pages
    whose axes are placed by the caller (a layout engine draws a page twice to place it)."""
    from matplotlib.figure import Figure

    from reports.plots import TITLE_PT

    fig = Figure(figsize=A4_LANDSCAPE_IN, layout="constrained" if constrained else None)
    fig.suptitle(title, fontsize=TITLE_PT)
    return fig


# the RMS table's page: one axes (off) under the title, as figure fractions (left, bottom, width,
# height), the table's rows TABLE_ROW_HEIGHT of it each, its heading TABLE_HEADING_ROWS rows; fixed,
# so the page is drawn once (a layout engine draws a page twice to place it)
TABLE_PAGE_AXES = (0.005, 0.01, 0.99, 0.925)
TABLE_ROW_HEIGHT = 0.0345
TABLE_HEADING_ROWS = 1.7
# characters per line of the provenance text under the first table (10.5 pt on A4 landscape),
# wrapped here rather than by matplotlib's wrap=True, which measures the text word by word
PROVENANCE_WRAP_CHARS = 150


# the table's fixed columns as fractions of its width: the Checks column, and each observer's at
# least TABLE_MIN_OBSERVER_WIDTH (the group and manoeuvre share what is left, 1 : 2)
TABLE_CHECKS_WIDTH = 0.08
TABLE_OBSERVERS_WIDTH = 0.46
TABLE_MIN_OBSERVER_WIDTH = 0.05
TABLE_FONT_PT = 11
# characters are estimated at reports.plots.EM_PER_CHAR of the font size (the headings are
# measured: _heading_font); a cell's text gets at most CELL_FILL of the cell's width (the rest is
# its padding). What is estimated here is measured in tests/reports/test_batch_report.py: every
# text inside its cell, drawn.
CELL_FILL = 0.84


def table_heading_lines(name: str) -> list[str]:
    """report.pdf's heading of an observer column, one line per item: "KF", "RMS (°)"; a smoothed
    estimate "LAUKF", "+RTS", "RMS (°)". (table.md and table.csv keep :func:`observer_heading`.)"""
    observer, smoothed = base_observer(name)
    return [observer.upper()] + ([SMOOTHED_SUFFIX.upper()] if smoothed else []) + ["RMS (°)"]


def middle_shorten(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters with "…" in the middle (a log name keeps its start and
    its end, where copies and repeats differ)."""
    if len(text) <= limit:
        return text
    limit = max(limit, 3)
    head = limit // 2
    tail = limit - 1 - head
    return text[:head] + "…" + (text[-tail:] if tail else "")


def _fit_chars(width_pt: float, font_pt: float) -> int:
    """How many characters of ``font_pt`` text fit a cell ``width_pt`` wide."""
    return max(int(CELL_FILL * width_pt / (EM_PER_CHAR * font_pt)), 1)


def _fit_font(width_pt: float, chars: int, largest: float = TABLE_FONT_PT) -> float:
    """The font size (pt, at most ``largest``) at which ``chars`` characters fit ``width_pt``."""
    return min(largest, CELL_FILL * width_pt / (EM_PER_CHAR * max(chars, 1)))


def _heading_font(width_pt: float, lines: Sequence[str], largest: float = TABLE_FONT_PT) -> float:
    """The bold font size (pt, at most ``largest``) at which the widest of ``lines`` fits a column
    ``width_pt`` wide, from the font's metrics (a handful of headings: cheap, and exact where the
    per-character estimate of the body cells would be too coarse)."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextToPath

    measure, font = TextToPath(), FontProperties(size=10.0, weight="bold")
    widest = max(measure.get_text_width_height_descent(line, font, ismath=False)[0] for line in lines)
    return min(largest, 10.0 * CELL_FILL * width_pt / max(widest, 1e-9))


def table_column_widths(n_observers: int, checks: bool) -> list[float]:
    """Fractions of the table's width: group, manoeuvre, each observer, (Checks)."""
    n = max(n_observers, 1)
    each = max(TABLE_OBSERVERS_WIDTH / n, TABLE_MIN_OBSERVER_WIDTH)
    rest = 1.0 - n * each - (TABLE_CHECKS_WIDTH if checks else 0.0)
    if not checks:
        rest += TABLE_CHECKS_WIDTH
    widths = [rest / 3.0, 2.0 * rest / 3.0] + [each] * n_observers
    return widths + [TABLE_CHECKS_WIDTH] if checks else widths


def _table_pages(table: pd.DataFrame, provenance: list[str],
                 checks: Sequence[int | None] | None = None) -> list[tuple[str, object]]:
    n_obs = len(table.columns)
    heading_lines = [["Group"], ["Manoeuvre"]] + [table_heading_lines(o) for o in table.columns]
    if checks is not None:
        heading_lines.append([CHECKS_HEADING])
    widths = table_column_widths(n_obs, checks is not None)
    # each column's width in points on the page, and the font sizes that fit it
    width_pt = [w * TABLE_PAGE_AXES[2] * A4_LANDSCAPE_IN[0] * 72.0 for w in widths]
    heading_rows = max(len(lines) for lines in heading_lines) + 0.4
    # each heading at the size that fits its column, the observers' all at the size the widest needs
    heading_pt = [_heading_font(w, lines) for w, lines in zip(width_pt, heading_lines)]
    if n_obs:
        heading_pt[2:2 + n_obs] = [min(heading_pt[2:2 + n_obs])] * n_obs
    number_pt = min(_fit_font(w, len("99.99")) for w in width_pt[2:2 + n_obs]) if n_obs else TABLE_FONT_PT
    headings = ["\n".join(lines) for lines in heading_lines]
    rows = display_rows(table)
    if checks is not None:
        rows = [row + [check_mark(n)] for row, n in zip(rows, checks)]
    name_chars = [_fit_chars(w, TABLE_FONT_PT) for w in width_pt[:2]]
    rows = [[middle_shorten(row[0], name_chars[0]), middle_shorten(row[1], name_chars[1])] + row[2:] for row in rows]
    chunks = [rows[i:i + TABLE_ROWS_PER_PAGE] for i in range(0, len(rows), TABLE_ROWS_PER_PAGE)] or [[]]
    pages = []
    for index, chunk in enumerate(chunks):
        title = "RMS sideslip estimation error by manoeuvre and observer" + (" (continued)" if index else "")
        fig = _figure(title, constrained=False)
        ax = fig.add_axes(TABLE_PAGE_AXES)
        ax.axis("off")
        below = 1.0        # where the table ends, in the axes' fractions
        if chunk:
            # show the group again at the top of a continued page
            if index and not chunk[0][0]:
                group_of_first = middle_shorten(table.index[index * TABLE_ROWS_PER_PAGE][0], name_chars[0])
                chunk = [[group_of_first] + chunk[0][1:]] + chunk[1:]
            # the table's box from its row count (placed, not fitted by a layout engine)
            height = TABLE_ROW_HEIGHT * (len(chunk) + heading_rows)
            below = 1.0 - height
            cells = ax.table(cellText=chunk, colLabels=headings, colWidths=widths, cellLoc="center",
                             bbox=(0.0, below, 1.0, height))
            cells.auto_set_font_size(False)
            cells.set_fontsize(TABLE_FONT_PT)
            for (r, c), cell in cells.get_celld().items():
                if c < 2:
                    cell.set_text_props(ha="left")
                    cell.PAD = 0.03
                if r == 0:
                    cell.set_text_props(weight="bold", fontsize=heading_pt[c])
                    cell.set_facecolor("0.92")
                    cell.set_height(cell.get_height() * heading_rows)  # headings of several lines
                elif 2 <= c < 2 + n_obs:
                    cell.set_text_props(fontsize=number_pt)
        else:
            below = 0.85
            ax.text(0.5, 0.9, "no results", ha="center", va="center", fontsize=14)
        if index == 0:
            lines = [wrapped for line in provenance
                     for wrapped in textwrap.wrap(line, PROVENANCE_WRAP_CHARS, subsequent_indent="    ") or [""]]
            ax.text(0.0, below - 0.025, "\n".join(lines), ha="left", va="top", fontsize=10.5,
                    family="DejaVu Sans", linespacing=1.5)
        pages.append((title, fig))
    return pages


# the chart: horizontal bars, CHART_ROWS_PER_PAGE manoeuvres a page (each page the same row height
# and the same RMS axis, so pages compare), their labels in CHART_AXES' left margin
CHART_TITLE = "RMS sideslip error by manoeuvre and observer (chart)"
CHART_ROWS_PER_PAGE = 15
CHART_AXES = (0.30, 0.08, 0.67, 0.80)     # left, bottom, width, height as figure fractions
CHART_LABEL_PT = 9.5


def _chart_pages(table: pd.DataFrame) -> list[tuple[str, object]]:
    """The RMS of every manoeuvre (rows, top down in the table's order) and observer (bars), on as
    many pages as CHART_ROWS_PER_PAGE needs; a missing result is marked "n/a", never a zero bar."""
    from reports.plots import LABEL_PT, LEGEND_PT, TICK_PT, observer_colour

    observers = list(table.columns)
    n_obs = max(len(observers), 1)
    values = table.to_numpy(dtype=float) if len(table) else np.zeros((0, n_obs))
    finite = values[np.isfinite(values)]
    x_max = 1.05 * float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    colours = [observer_colour(base_observer(o)[0], [base_observer(p)[0] for p in observers]) for o in observers]
    label_chars = _fit_chars(CHART_AXES[0] * A4_LANDSCAPE_IN[0] * 72.0, CHART_LABEL_PT)
    groups = [g for g, _m in table.index]
    height = 0.8 / n_obs
    pages = []
    for index, start in enumerate(range(0, len(table), CHART_ROWS_PER_PAGE)):
        stop = min(start + CHART_ROWS_PER_PAGE, len(table))
        title = CHART_TITLE if index == 0 else CHART_TITLE.replace("(chart)", "(chart, continued)")
        fig = _figure(title, constrained=False)
        ax = fig.add_axes(CHART_AXES)
        y = np.arange(stop - start, dtype=float)
        for k, name in enumerate(observers):
            column = values[start:stop, k]
            offsets = y - 0.4 + height * (k + 0.5)
            smoothed = base_observer(name)[1]       # a smoothed estimate: its observer's colour, hatched
            ax.barh(offsets, np.where(np.isfinite(column), column, 0.0), height, label=name.upper(),
                    color=colours[k], edgecolor="white", linewidth=0.5, hatch="//" if smoothed else None)
            for yo, v in zip(offsets, column):
                if not np.isfinite(v):
                    ax.text(0.0, yo, " n/a", ha="left", va="center", fontsize=7, color="0.4")
        labels = []
        for i in range(start, stop):
            group, manoeuvre = table.index[i]
            label = middle_shorten(str(manoeuvre), label_chars)
            if group and (i == start or groups[i] != groups[i - 1]):    # the group on its first row
                label += "\n[" + middle_shorten(str(group), label_chars - 2) + "]"
            labels.append(label)
        ax.set_yticks(y, labels, fontsize=CHART_LABEL_PT)
        ax.set_ylim(CHART_ROWS_PER_PAGE - 0.5, -0.5)          # the same row height on every page
        for i in range(start + 1, stop):                       # a line between groups
            if groups[i] != groups[i - 1]:
                ax.axhline(i - start - 0.5, color="0.6", linewidth=0.8)
        ax.set_xlim(0.0, x_max)
        ax.set_xlabel("RMS sideslip error (deg)", fontsize=LABEL_PT)
        ax.tick_params(axis="x", labelsize=TICK_PT)
        ax.grid(True, axis="x", color="0.85")
        ax.set_axisbelow(True)
        if observers:   # above the axes, at a fixed place (no search for the best one)
            ax.legend(fontsize=LEGEND_PT, ncols=min(n_obs, 6), loc="lower left", bbox_to_anchor=(0.0, 1.0),
                      frameon=False, borderaxespad=0.3)
        pages.append((title, fig))
    return pages


def _failure_pages(failures: pd.DataFrame) -> list[tuple[str, object]]:
    widths = [0.22, 0.08, 0.70]
    log_chars, stage_chars, reason_chars = (_fit_chars(w * _TEXT_PAGE_WIDTH_PT, 9.0) for w in widths)
    pages = []
    rows = [[middle_shorten(str(r.log), log_chars), _shorten(str(r.stage), stage_chars),
             _shorten(str(r.reason), reason_chars)] for r in failures.itertuples(index=False)]
    for index in range(0, len(rows), FAILURES_PER_PAGE):
        title = f"Failed logs ({len(rows)})" + (" (continued)" if index else "")
        fig = _figure(title)
        ax = fig.subplots()
        ax.axis("off")
        cells = ax.table(cellText=rows[index:index + FAILURES_PER_PAGE], colLabels=["log", "stage", "reason"],
                         colWidths=widths, loc="upper center", cellLoc="left")
        cells.auto_set_font_size(False)
        cells.set_fontsize(9)
        cells.scale(1.0, 1.3)
        for (r, _c), cell in cells.get_celld().items():
            cell.PAD = 0.01  # a fraction of the cell width: keep the wide reason column flush left
            if r == 0:
                cell.set_text_props(weight="bold")
                cell.set_facecolor("0.92")
        pages.append((title, fig))
    return pages


# the width (pt) of the tables on the failures and findings pages: the A4 landscape page less the
# margins constrained layout leaves (a table with loc="upper center" spans its axes)
_TEXT_PAGE_WIDTH_PT = 0.94 * A4_LANDSCAPE_IN[0] * 72.0


def _shorten(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


class _LogPageFigure:
    """The one figure every log's page of report.pdf is drawn on, one page after the other (each is
    written before the next is drawn): the same two axes and ticks, cleared between pages, instead
    of a new figure per log (most of a page's cost, and every page held in memory at once)."""

    def __init__(self) -> None:
        self.fig = None
        self.axes: list = []

    def page(self, title: str):
        from reports.plots import clear_page, new_page, set_page_title

        if self.fig is None:
            self.fig, self.axes = new_page(title, 2, height_ratios=[3, 2])
        else:
            clear_page(self.axes)
            set_page_title(self.fig, title)
        return self.fig, self.axes


def _log_page(label: str, group: str, result: _LogResult | None, observers: Sequence[str],
              figure: _LogPageFigure | None = None) -> tuple[str, object] | None:
    """The page of one log (its sideslip and error traces), drawn on ``figure`` (default: a new one)."""
    from reports.plots import (
        LABEL_PT, LEGEND_PT, REFERENCE_COLOUR, SMOOTHED_LABEL, SMOOTHED_STYLE, display_name, draw_trace,
        observer_colour, reference_label, shade_window,
    )

    if result is None or not (result.folder / TIMESERIES_FILE).is_file():
        return None
    columns = {o: estimate_columns(o) for o in observers}     # "<observer>+rts": its smoothed columns
    # the reference's sources only say which it was (the legend); their values are not read
    sources = ("sideslip_rad", "lateral_speed_m_s")
    wanted = {"time", "valid", "beta_ref_deg", *sources} | {c for pair in columns.values() for c in pair}
    try:
        ts = pd.read_csv(result.folder / TIMESERIES_FILE, usecols=lambda c: c in wanted)
    except (OSError, ValueError, pd.errors.ParserError):
        return None
    if "time" not in ts.columns:
        return None
    title = f"{group}: {label}" if group else label
    # fixed margins, not constrained layout (which draws a page several times to place it), and
    # traces decimated for display as in plots.pdf: a page per log is most of report.pdf's time
    fig, (ax_beta, ax_err) = (figure or _LogPageFigure()).page(title)
    t = ts["time"].to_numpy(dtype=float)
    valid = ts["valid"].fillna(0).to_numpy().astype(bool) if "valid" in ts.columns else None
    for ax in (ax_beta, ax_err):
        shade_window(ax, t, valid, label=ax is ax_beta)
    if "beta_ref_deg" in ts.columns:
        draw_trace(ax_beta, t, ts["beta_ref_deg"].to_numpy(float), color=REFERENCE_COLOUR, linewidth=2.0,
                   label=reference_label(sources[0] in ts.columns, sources[1] in ts.columns), zorder=3)
    rms = dict(zip(result.rms["observer"].astype(str), pd.to_numeric(result.rms["rms_deg"], errors="coerce")))
    for name in observers:
        observer, smoothed = base_observer(name)
        colour = observer_colour(observer, [base_observer(o)[0] for o in observers])
        style = SMOOTHED_STYLE if smoothed else {}
        value = rms.get(name, float("nan"))
        suffix = f" (RMS {value:.2f} deg)" if np.isfinite(value) else " (no RMS)"
        beta_col, error_col = columns[name]
        if beta_col in ts.columns:
            draw_trace(ax_beta, t, ts[beta_col].to_numpy(float), **{"color": colour, "linewidth": 1.3, **style},
                       label=(SMOOTHED_LABEL.format(name=display_name(observer)) if smoothed else display_name(name))
                       + suffix)
        if error_col in ts.columns:
            draw_trace(ax_err, t, ts[error_col].to_numpy(float), **{"color": colour, "linewidth": 1.2, **style})
    ax_err.axhline(0.0, color=REFERENCE_COLOUR, linewidth=0.8)
    ax_beta.set_ylabel(f"{unit1_name(result.summary)} sideslip β1 (deg)", fontsize=LABEL_PT)
    ax_err.set_ylabel("error (deg)", fontsize=LABEL_PT)
    handles, _labels = ax_beta.get_legend_handles_labels()
    if handles:
        ax_beta.legend(fontsize=LEGEND_PT, ncols=min(len(handles), 3))
    return title, fig


def check_marks(labelled: pd.DataFrame, results: dict[tuple[str, int], _LogResult]
                ) -> tuple[list[int | None] | None, list[tuple[str, list[str]]]]:
    """Per table row (the order of :func:`row_labels`): the number of plausibility findings its log's
    summary.json records (None: not recorded), and (manoeuvre label, finding lines) of flagged logs.
    None instead of the list when no log records its checks (no Checks column then)."""
    if not len(labelled):
        return None, []
    labels = row_labels(labelled)
    instance_of = dict(zip(labelled["log"], labelled["_instance"]))
    marks: list[int | None] = []
    notes: list[tuple[str, list[str]]] = []
    for log, label in zip(labels["log"], labels[MANOEUVRE_LEVEL]):
        result = results.get(instance_of[log])
        checks = result.summary.get("checks") if result is not None else None
        if not isinstance(checks, dict) or not isinstance(checks.get("findings"), int):
            marks.append(None)
            continue
        marks.append(checks["findings"])
        if checks["findings"]:
            notes.append((label, [str(m) for m in checks.get("messages") or []]))
    if all(m is None for m in marks):
        return None, notes      # results made before the checks existed: the table as it was
    return marks, notes


def _findings_pages(notes: Sequence[tuple[str, Sequence[str]]]) -> list[tuple[str, object]]:
    # a finding ends with its fix: wrapped onto more lines, never cut
    label_chars, message_chars = (_fit_chars(w * _TEXT_PAGE_WIDTH_PT, 8.0) for w in (0.15, 0.85))
    rows = [[middle_shorten(label, label_chars), "\n".join(textwrap.wrap(message, message_chars))]
            for label, messages in notes for message in messages]
    per_page = FAILURES_PER_PAGE // 2
    pages = []
    for index in range(0, len(rows), per_page):
        title = f"{FINDING_MARK} Plausibility findings ({len(notes)} logs)" + (" (continued)" if index else "")
        fig = _figure(title)
        ax = fig.subplots()
        ax.axis("off")
        chunk = rows[index:index + per_page]
        cells = ax.table(cellText=chunk, colLabels=["manoeuvre", "finding"],
                         colWidths=[0.15, 0.85], loc="upper center", cellLoc="left")
        cells.auto_set_font_size(False)
        cells.set_fontsize(8)
        cells.scale(1.0, 1.3)
        for (r, _c), cell in cells.get_celld().items():
            cell.PAD = 0.01
            if r > 0:
                cell.set_height(cell.get_height() * chunk[r - 1][1].count("\n") + cell.get_height())
            if r == 0:
                cell.set_text_props(weight="bold")
                cell.set_facecolor("0.92")
        pages.append((title, fig))
    return pages


def _report_pdf(table: pd.DataFrame, labelled: pd.DataFrame, failures: pd.DataFrame,
                results: dict[tuple[str, int], _LogResult], provenance: list[str]) -> tuple[bytes, list[str]]:
    from reports.plots import pdf_pages

    marks, notes = check_marks(labelled, results)
    pages: list[tuple[str, object]] = []
    pages += _table_pages(table, provenance, marks)
    pages += _chart_pages(table)
    if notes:
        pages += _findings_pages(notes)
    if len(failures):
        pages += _failure_pages(failures)
    labels = row_labels(labelled) if len(labelled) else pd.DataFrame(columns=["log", GROUP_LEVEL, MANOEUVRE_LEVEL])
    instance_of = dict(zip(labelled["log"], labelled["_instance"]))
    buffer = io.BytesIO()
    titles = [title for title, _fig in pages]
    figure = _LogPageFigure()
    with pdf_pages(buffer, {"Title": "Sideslip observer comparison", "Creator": "sideslip-cli"}) as pdf:
        for _title, fig in pages:
            pdf.savefig(fig)
        for log, group, label in labels[["log", GROUP_LEVEL, MANOEUVRE_LEVEL]].itertuples(index=False):
            observers = observer_order(labelled.loc[labelled["log"] == log, "observer"])
            page = _log_page(label, group, results.get(instance_of[log]), observers, figure)
            if page is not None:       # written now: the next log's page is drawn on the same figure
                pdf.savefig(page[1])
                titles.append(page[0])
    return buffer.getvalue(), titles


# --- the public entry points ---------------------------------------------------------------------

def _check_frames(summary: pd.DataFrame, failures: pd.DataFrame | None) -> tuple[pd.DataFrame, pd.DataFrame]:
    missing = [c for c in SPEC_RMS_COLUMNS if c not in summary.columns]
    if missing:
        raise SideslipError(f"batch summary lacks columns {missing}: expected {', '.join(RMS_COLUMNS)}",
                            hint="this is a bug in the caller; please report it")
    summary = with_failure_column(summary).loc[:, list(RMS_COLUMNS)].reset_index(drop=True)
    for column in ("log", "manoeuvre", "group", "observer"):
        summary[column] = summary[column].map(lambda v: "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
    if failures is None:
        failures = pd.DataFrame(columns=list(FAILURE_COLUMNS))
    missing = [c for c in FAILURE_COLUMNS if c not in failures.columns]
    if missing:
        raise SideslipError(f"failures table lacks columns {missing}: expected {', '.join(FAILURE_COLUMNS)}",
                            hint="this is a bug in the caller; please report it")
    return summary, failures.loc[:, list(FAILURE_COLUMNS)].reset_index(drop=True)


def _write_all(out_dir: Path, summary: pd.DataFrame, failures: pd.DataFrame,
               results: dict[tuple[str, int], _LogResult]) -> list[str]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    labelled = with_log_instances(summary)
    table = paper_table(labelled)
    summaries = [r.summary for r in results.values()]
    n_logs = len(dict.fromkeys(labelled["log"]))
    provenance = provenance_lines(summaries, n_logs=n_logs, n_failed=len(failures))
    pdf_bytes, titles = _report_pdf(table, labelled, failures, results, provenance)
    atomic_write_text(out_dir / SUMMARY_CSV, summary.to_csv(index=False, float_format=FLOAT_FORMAT, na_rep="",
                                                            lineterminator="\n"))
    marks, notes = check_marks(labelled, results)
    atomic_write_text(out_dir / TABLE_CSV, table_csv_text(table, marks))
    atomic_write_text(out_dir / TABLE_MD, table_markdown(table, checks=marks, notes=notes))
    atomic_write_text(out_dir / FAILURES_CSV, failures.to_csv(index=False, na_rep="", lineterminator="\n"))
    atomic_write_bytes(out_dir / REPORT_PDF, pdf_bytes)
    return titles


def write_batch_outputs(out_dir: Path, summary: pd.DataFrame, failures: pd.DataFrame) -> list[str]:
    """Write summary.csv, table.csv, table.md, failures.csv and report.pdf at the top of ``out_dir``.

    ``summary``: every rms.csv row of the logs in this batch (columns of
    :data:`reports.log_results.RMS_COLUMNS`); ``failures``: ``log, stage, reason`` per failed
    log (empty: failures.csv is the header alone). The per-log folders under ``out_dir`` are
    read for the provenance (summary.json) and the sideslip pages (timeseries.csv). Each file is
    written atomically. Returns the page titles of report.pdf (the contract says None; callers
    may ignore it).
    """
    summary, failures = _check_frames(summary, failures)
    loaded = [r for r in (_load(f) for f in finished_folders(out_dir)) if r is not None]
    results = _match_folders(summary, loaded)
    return _write_all(out_dir, summary, failures, results)


def _same_log(result_log: str, failure_log: str) -> bool:
    """True when a failure's ``log`` (a path relative to the batch folder) names a result's log."""
    if not result_log or not failure_log:
        return False
    result_parts = PurePosixPath(Path(result_log).as_posix()).parts
    failure_parts = PurePosixPath(Path(failure_log).as_posix()).parts
    return 0 < len(failure_parts) <= len(result_parts) and result_parts[-len(failure_parts):] == failure_parts


def _recorded_time(text: object) -> float | None:
    """A ``created_utc`` as written by batch.json and summary.json, as a POSIX time; None if absent."""
    try:
        stamp = datetime.fromisoformat(str(text))
    except (TypeError, ValueError):
        return None
    if stamp.tzinfo is None:
        stamp = stamp.replace(tzinfo=timezone.utc)
    return stamp.timestamp()


def _batch_time(results_dir: Path) -> float | None:
    """When the last batch into ``results_dir`` ended (batch.json's ``created_utc``), or None."""
    import json

    try:
        return _recorded_time(json.loads((Path(results_dir) / MANIFEST_JSON).read_text(encoding="utf-8"))
                              .get("created_utc"))
    except (OSError, ValueError, AttributeError):
        return None


def _reconcile(failures: pd.DataFrame, failures_path: Path,
               loaded: list[_LogResult]) -> tuple[pd.DataFrame, list[_LogResult]]:
    """Settle logs that are both in failures.csv and have a finished folder, by which is newer.

    A result written after the failure (the log was fixed and rerun) drops the failure; a result
    older than it (the last batch failed on that log) is left out of the table, as the batch itself
    would have done. The times are the recorded ones when a batch wrote the folder (batch.json's
    ``created_utc``, written as the batch ends, against each summary.json's): they travel with
    the files, where a copy (``cp -r``, an archive) gives every file a new mtime in the order it
    copies them. Without batch.json, the files' mtimes (failures.csv against summary.json).
    """
    if not len(failures) or not failures_path.is_file():
        return failures, loaded
    batch_time = _batch_time(failures_path.parent)

    def written_after_failure(result: _LogResult) -> bool:
        if batch_time is not None:
            created = _recorded_time(result.summary.get("created_utc"))
            if created is not None:
                return created > batch_time
            return (result.folder / SUMMARY_FILE).stat().st_mtime > batch_time
        return (result.folder / SUMMARY_FILE).stat().st_mtime > failures_path.stat().st_mtime

    keep_failure = []
    stale: set[Path] = set()
    for failure_log in failures["log"].astype(str):
        same = [r for r in loaded if _same_log(str(r.summary.get("log") or ""), failure_log)]
        newer = [r for r in same if written_after_failure(r)]
        keep_failure.append(not newer)
        if not newer:
            stale.update(r.folder for r in same)
    return (failures.loc[keep_failure].reset_index(drop=True),
            [r for r in loaded if r.folder not in stale])


def _sort_key(result: _LogResult) -> tuple[str, str]:
    return (str(result.summary.get("log") or ""), result.folder.name)


def rebuild_report(results_dir: Path) -> list[str]:
    """Rebuild the top-level files of ``results_dir`` from its finished per-log folders.

    Takes the folders of :func:`current_result_folders`: reads their ``rms.csv`` and
    ``summary.json`` (and ``timeseries.csv`` for the sideslip pages) and an existing
    ``failures.csv``; nothing is re-run. A log both failed and finished counts as whichever is
    newer (see :func:`_reconcile`). Logs are taken in the batch's order (``batch.json``), else in
    the order of their input paths. Raises :class:`UsageError` (exit 2) when ``results_dir`` is
    not a folder and :class:`SideslipError` (exit 1) when it holds no finished result and no
    batch wrote it. Returns the page titles of report.pdf.
    """
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise UsageError("results folder not found: expected a folder written by run or batch, found nothing",
                         path=results_dir, hint="give the --out folder of an earlier run or batch")
    folders = current_result_folders(results_dir)
    loaded = [r for r in (_load(f) for f in folders.included) if r is not None]
    if not folders.from_batch:
        loaded.sort(key=_sort_key)
    if not loaded and not folders.from_batch:
        unfinished = [p.name for p in results_dir.iterdir() if p.is_dir() and not p.name.startswith(".")]
        found = f"{len(unfinished)} folder(s) without summary.json" if unfinished else "no per-log folders"
        raise SideslipError(f"no finished results: expected per-log folders with summary.json and rms.csv, found {found}",
                            path=results_dir, hint="run sideslip-cli run or batch with this --out first")
    failures_path = results_dir / FAILURES_CSV
    failures = pd.DataFrame(columns=list(FAILURE_COLUMNS))
    if failures_path.is_file():
        try:
            failures = pd.read_csv(failures_path, keep_default_na=False, dtype=str)
        except (OSError, ValueError, pd.errors.ParserError) as exc:
            raise SideslipError(f"cannot read failures.csv: expected columns {', '.join(FAILURE_COLUMNS)}, "
                                f"found {type(exc).__name__}: {exc}", path=failures_path,
                                hint="delete it to rebuild the report without failures") from exc
        if any(c not in failures.columns for c in FAILURE_COLUMNS):
            raise SideslipError(f"failures.csv has columns {list(failures.columns)}: expected {', '.join(FAILURE_COLUMNS)}",
                                path=failures_path, hint="delete it to rebuild the report without failures")
    failures, loaded = _reconcile(failures, failures_path, loaded)
    summary = (pd.concat([r.rms for r in loaded], ignore_index=True) if loaded
               else pd.DataFrame(columns=list(RMS_COLUMNS)))
    summary, failures = _check_frames(summary, failures)
    # instances follow the folder order, so the i-th log of a name is the i-th folder holding it
    results: dict[tuple[str, int], _LogResult] = {}
    seen: Counter = Counter()
    for result in loaded:
        for log in dict.fromkeys(result.rms["log"].astype(str)):
            results[(log, seen[log])] = result
            seen[log] += 1
    return _write_all(results_dir, summary, failures, results)
