"""The result folder of one log: ``timeseries.csv``, ``rms.csv``, ``plots.pdf``, ``summary.json``.

Columns are the contract of ``docs/architecture.md`` ("reports") and ``docs/interfaces.md``
("Results"). The folder is built under a temporary name and renamed into place in one step
(:func:`reports.atomic.atomic_directory`); inside it ``summary.json`` is written last, so a
folder with a ``summary.json`` is a finished result and nothing else is.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from filters.errors import SideslipError
from reports.atomic import atomic_directory

if TYPE_CHECKING:
    import pandas as pd

# pandas is imported only where a frame is read or made (read_rms_csv, a DataFrame given to the
# writers): `run` writes its results from plain columns and rows without it (its import is about a
# second of a warm run's few).
# A timeseries: a pandas DataFrame, or a mapping column name -> (N,) array, in column order.
Columns = Union["pd.DataFrame", Mapping[str, Any]]
# An rms table: a pandas DataFrame, or one mapping column -> value per row.
Rows = Union["pd.DataFrame", Sequence[Mapping[str, Any]]]


def is_frame(value: Any) -> bool:
    """True for a pandas DataFrame (without importing pandas: none can exist before it is)."""
    pd = sys.modules.get("pandas")
    return pd is not None and isinstance(value, pd.DataFrame)

TIMESERIES_FILE = "timeseries.csv"
RMS_FILE = "rms.csv"
SUMMARY_FILE = "summary.json"
PLOTS_FILE = "plots.pdf"

# the interface spec's columns of rms.csv, then ours: ``failure`` is empty for an observer that ran
# and the reason for one that failed numerically (its rms_deg is then empty: sideslip_cli.pipeline)
SPEC_RMS_COLUMNS: tuple[str, ...] = (
    "log", "manoeuvre", "group", "observer", "rms_deg", "max_abs_deg", "samples",
    "window_start_s", "window_end_s",
)
FAILURE_COLUMN = "failure"
RMS_COLUMNS: tuple[str, ...] = SPEC_RMS_COLUMNS + (FAILURE_COLUMN,)


def with_failure_column(rms: pd.DataFrame) -> pd.DataFrame:
    """``rms`` with an empty ``failure`` column where it has none (rows made or written before it)."""
    if FAILURE_COLUMN in rms.columns:
        return rms.assign(**{FAILURE_COLUMN: rms[FAILURE_COLUMN].map(_failure_text)})
    return rms.assign(**{FAILURE_COLUMN: ""})


def _failure_text(value: Any) -> str:
    """The ``failure`` field: "" for none (None, NaN), else the text."""
    return "" if value is None or value != value else str(value)


# An observer's smoothed estimate (``--smooth``, filters.smoothing): rms.csv / table rows and
# columns "<observer>+rts", timeseries.csv columns beta_<observer>_smoothed_deg, error_..._deg
SMOOTHED_SUFFIX = "+rts"
SMOOTHED_TAG = "smoothed"


def smoothed_observer(observer: str) -> str:
    """The rms.csv ``observer`` of ``observer``'s smoothed estimate ("laukf+rts")."""
    return observer + SMOOTHED_SUFFIX


def base_observer(name: str) -> tuple[str, bool]:
    """(observer, smoothed) of an rms.csv ``observer`` value: "laukf+rts" -> ("laukf", True)."""
    if name.endswith(SMOOTHED_SUFFIX):
        return name[: -len(SMOOTHED_SUFFIX)], True
    return name, False


def estimate_columns(name: str) -> tuple[str, str]:
    """timeseries.csv (sideslip, error) columns, deg, of an rms.csv ``observer`` value (causal or smoothed)."""
    observer, smoothed = base_observer(name)
    return smoothed_columns(observer) if smoothed else (f"beta_{observer}_deg", f"error_{observer}_deg")


def smoothed_columns(observer: str) -> tuple[str, str]:
    """(``beta_<observer>_smoothed_deg``, ``error_<observer>_smoothed_deg``): the smoothed sideslip
    and its error against the reference, deg, beside the causal ``beta_<observer>_deg``."""
    return f"beta_{observer}_{SMOOTHED_TAG}_deg", f"error_{observer}_{SMOOTHED_TAG}_deg"


def sd_column(name: str) -> str:
    """timeseries.csv column of the estimate's own standard deviation of its sideslip, deg, of an
    rms.csv ``observer`` value: ``beta_<observer>_sd_deg``, ``beta_<observer>_smoothed_sd_deg``."""
    observer, smoothed = base_observer(name)
    return f"beta_{observer}_{SMOOTHED_TAG}_sd_deg" if smoothed else f"beta_{observer}_sd_deg"


# Numeric columns: an empty field is NaN (no sample counted). Every other column is text, and an
# empty text field stays "" (a log without a group), never NaN.
RMS_NUMERIC_COLUMNS: frozenset[str] = frozenset(
    {"rms_deg", "max_abs_deg", "samples", "window_start_s", "window_end_s"})

# 9 significant digits: float32 round-trips exactly, float64 to 5e-10 relative, far below any
# sensor's resolution, and the files stay about half the size of full float64 precision.
FLOAT_FORMAT = "%.9g"


def to_json_value(value: Any) -> Any:
    """``value`` made JSON-safe: NaN/inf -> None, numpy scalars/arrays -> Python, Path -> str.

    Mappings keep their order (keys become strings), tuples/sets become lists (sets sorted),
    dates become ISO 8601 text, enums their value, dataclass-like objects are not guessed at:
    anything else unknown becomes ``str(value)``.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, Enum):
        return to_json_value(value.value)
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat()
    if isinstance(value, np.ndarray):
        return [to_json_value(v) for v in value.tolist()]
    pd = sys.modules.get("pandas")      # a pandas value exists only once pandas is imported
    if pd is not None:
        if isinstance(value, (pd.Series, pd.Index)):
            return [to_json_value(v) for v in value.tolist()]
        if isinstance(value, pd.DataFrame):
            return [to_json_value(row) for row in value.to_dict(orient="records")]
        if value is pd.NaT:
            return None
        if isinstance(value, pd.Timestamp):
            return value.isoformat()
    if isinstance(value, Mapping):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if isinstance(value, (set, frozenset)):
        items = [to_json_value(v) for v in value]
        try:
            return sorted(items)
        except TypeError:
            return items
    if isinstance(value, (list, tuple)):
        return [to_json_value(v) for v in value]
    return str(value)


def summary_json_text(summary: Mapping[str, Any]) -> str:
    """The text of a summary.json: indented, NaN as null, strictly valid JSON (no NaN tokens)."""
    return json.dumps(to_json_value(summary), indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def _check_rms(rms: Rows, out_dir: Path) -> list[dict[str, Any]]:
    """``rms`` (a DataFrame or rows) as rows with exactly :data:`RMS_COLUMNS` in order (``failure``
    "" where absent or empty), each a dict in column order."""
    if is_frame(rms):
        columns = list(rms.columns)
        rows = rms.to_dict(orient="records")
        checked = True                  # a frame's columns are known even without rows
    else:
        rows = list(rms)
        columns = list(dict.fromkeys(key for row in rows for key in row))
        checked = bool(columns)
    missing = [c for c in SPEC_RMS_COLUMNS if c not in columns] if checked else []
    extra = [c for c in columns if c not in RMS_COLUMNS]
    if missing or extra:
        raise SideslipError(
            f"rms table for {out_dir.name} has the wrong columns: expected {', '.join(RMS_COLUMNS)}; "
            f"missing {missing or 'none'}, unexpected {extra or 'none'}",
            path=out_dir, hint="this is a bug in the pipeline; please report it")
    return [{**{c: row.get(c) for c in SPEC_RMS_COLUMNS}, FAILURE_COLUMN: _failure_text(row.get(FAILURE_COLUMN))}
            for row in rows]


def rms_csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """The text of an rms.csv of ``rows`` (each a mapping with :data:`RMS_COLUMNS`), byte for byte
    what ``pandas.DataFrame(rows, columns=RMS_COLUMNS).to_csv(index=False, float_format=FLOAT_FORMAT,
    na_rep="", lineterminator="\\n")`` writes, without pandas.

    As pandas does per column: a column whose numbers include a float is a float column (its
    integers too are written with :data:`FLOAT_FORMAT`), NaN and None are empty fields, integers and
    text are written as they are, fields quoted only where they must be (``csv.QUOTE_MINIMAL``).
    """
    names = list(RMS_COLUMNS)
    def number(value: Any) -> bool:
        return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))

    floats = set()
    for c in names:
        values = [row.get(c) for row in rows]
        numbers = [v for v in values if number(v)]
        if numbers and all(v is None or number(v) for v in values) and (
                len(numbers) < len(values) or any(isinstance(v, (float, np.floating)) for v in numbers)):
            floats.add(c)      # pandas: a float64 column (an integer column with a None in it too)

    def field(column: str, value: Any) -> str:
        if value is None or (isinstance(value, (float, np.floating)) and value != value):
            return ""
        if column in floats:
            return FLOAT_FORMAT % value
        return str(value)

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n", quoting=csv.QUOTE_MINIMAL)
    writer.writerow(names)
    writer.writerows([field(c, row.get(c)) for c in names] for row in rows)
    return buffer.getvalue()


def _check_timeseries(timeseries: Columns, out_dir: Path) -> Columns:
    """``timeseries`` with ``time`` first and ``valid`` as 0/1 int8: a DataFrame for a DataFrame,
    else a dict column -> (N,) numpy array (every column of one length)."""
    columns = list(timeseries.columns) if is_frame(timeseries) else list(timeseries)
    if "time" not in columns:
        raise SideslipError(
            f"timeseries for {out_dir.name} has no 'time' column: expected time first, found "
            f"{columns[:5]}", path=out_dir, hint="this is a bug in the pipeline; please report it")
    ordered = ["time"] + [c for c in columns if c != "time"]
    if is_frame(timeseries):
        import pandas as pd

        frame = timeseries.copy()
        if "valid" in frame.columns:
            valid = frame["valid"]
            frame["valid"] = np.where(pd.isna(valid), 0, valid).astype(bool).astype(np.int8)
        return frame.loc[:, ordered]
    out = {c: np.asarray(timeseries[c]) for c in ordered}
    lengths = {c: v.shape for c, v in out.items() if v.ndim != 1 or len(v) != len(out["time"])}
    if lengths:
        raise SideslipError(
            f"timeseries for {out_dir.name} has columns of another shape than time's ({len(out['time'])},): "
            f"{lengths}", path=out_dir, hint="this is a bug in the pipeline; please report it")
    if "valid" in out:
        valid = out["valid"]
        if valid.dtype.kind == "f":
            valid = np.where(np.isnan(valid), 0, valid)
        elif valid.dtype.kind == "O":
            valid = np.array([0 if v is None or v != v else v for v in valid.tolist()])
        out["valid"] = valid.astype(bool).astype(np.int8)
    return out


CSV_ROWS_PER_BLOCK = 20_000   # rows formatted at once: bounds the memory of a long log's CSV text


def write_timeseries_csv(path: Path, frame: Columns) -> None:
    """``frame`` (a DataFrame, or a mapping column -> (N,) array) as CSV, byte for byte what
    ``pandas.DataFrame(frame).to_csv(path, index=False, float_format=FLOAT_FORMAT, na_rep="",
    lineterminator="\\n")`` writes, about four times faster.

    Floats are formatted with :data:`FLOAT_FORMAT` (NaN as an empty field), integers and booleans
    as pandas writes them. A frame with other columns (text, dates) or column names that need
    quoting is written by pandas itself.
    """
    if is_frame(frame):
        names = list(frame.columns)
        plain = all(frame[c].dtype.kind in "fiub" for c in names)
        columns = [frame[c].to_numpy() for c in names] if plain else []
    else:
        names = list(frame)
        columns = [np.asarray(frame[c]) for c in names]
        plain = all(values.dtype.kind in "fiub" for values in columns)
    plain = plain and not any(any(ch in str(c) for ch in ',"\r\n') for c in names)
    if not plain:
        import pandas as pd

        table = frame if is_frame(frame) else pd.DataFrame(dict(zip(names, columns)))
        table.to_csv(path, index=False, float_format=FLOAT_FORMAT, na_rep="", lineterminator="\n")
        return
    rows = len(columns[0]) if columns else 0
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(str(c) for c in names) + "\n")
        for start in range(0, rows, CSV_ROWS_PER_BLOCK):
            block = [_csv_fields(values[start:start + CSV_ROWS_PER_BLOCK]) for values in columns]
            fh.write("\n".join(map(",".join, zip(*block))))
            fh.write("\n")


def _csv_fields(values: np.ndarray) -> list[str]:
    """The CSV text of one column's values (pandas' spelling: floats by FLOAT_FORMAT, NaN empty)."""
    if values.dtype.kind == "f":
        fields = [FLOAT_FORMAT % v for v in values.tolist()]
        for i in np.flatnonzero(np.isnan(values)).tolist():
            fields[i] = ""
        return fields
    return [str(v) for v in values.tolist()]


def write_log_results(out_dir: Path, timeseries: Columns, rms: Rows, summary: dict, *,
                      plots: bool, observers: Sequence[str], title: str,
                      nominal_stiffness_N_per_rad: Mapping[str, float],
                      progress: Callable[[str], None] | None = None,
                      labels: Mapping | None = None) -> Path:
    """Write one log's result folder ``out_dir`` whole, replacing any previous one; return it.

    ``timeseries``: one row per aligned sample, columns as in docs/architecture.md ("reports")
    with ``time`` in s first and ``valid`` 0/1; NaN is written as an empty field. A DataFrame, or a
    mapping column -> (N,) array in column order (no pandas needed: what ``run`` passes).
    ``rms``: one row per observer with :data:`RMS_COLUMNS` (degrees, seconds; ``failure`` may be
    left out: empty): a DataFrame, or a sequence of rows (mappings column -> value).
    ``summary``: anything JSON-like; numpy values, paths and NaN are converted (NaN -> null).
    A ``"files"`` entry (file names written) and, with ``plots``, ``"plot_pages"`` (page
    titles of plots.pdf) are added to the copy written. ``observers`` and
    ``nominal_stiffness_N_per_rad`` (keys: the adaptive groups' ``dC_<key>`` suffixes, ``1f``, ``1r``,
    ``2`` on the paper's vehicle) and ``labels`` (reports.plots.PlotLabels fields: the names of unit 1,
    the groups and the axles; default the paper's) go to the plots. ``progress``,
    when given, is called with the name of each file as its writing starts.
    """
    out_dir = Path(out_dir)
    say = progress or (lambda _what: None)
    rms_out = _check_rms(rms, out_dir)
    ts_out = _check_timeseries(timeseries, out_dir)
    summary_out = dict(summary)
    with atomic_directory(out_dir) as tmp:
        say(TIMESERIES_FILE)
        write_timeseries_csv(tmp / TIMESERIES_FILE, ts_out)
        with open(tmp / RMS_FILE, "w", encoding="utf-8", newline="") as fh:
            fh.write(rms_csv_text(rms_out))
        files = [TIMESERIES_FILE, RMS_FILE]
        if plots:
            say(PLOTS_FILE)
            pages = _write_plots(tmp / PLOTS_FILE, ts_out, observers, title, nominal_stiffness_N_per_rad, labels)
            files.append(PLOTS_FILE)
            summary_out["plot_pages"] = pages
        files.append(SUMMARY_FILE)
        summary_out["files"] = files
        # written last: its presence marks the folder as a finished result
        (tmp / SUMMARY_FILE).write_text(summary_json_text(summary_out), encoding="utf-8")
    return out_dir


def read_rms_csv(path: Path) -> pd.DataFrame:
    """An rms.csv as written, by the one NA rule: empty numbers are NaN, empty text stays "".

    Returns exactly :data:`RMS_COLUMNS`, in order; raises :class:`SideslipError` naming the file
    when one is missing or the file cannot be read.
    """
    import pandas as pd

    path = Path(path)
    numeric = [c for c in RMS_COLUMNS if c in RMS_NUMERIC_COLUMNS]
    text = {c: str for c in RMS_COLUMNS if c not in RMS_NUMERIC_COLUMNS}
    try:
        frame = pd.read_csv(path, keep_default_na=False, na_values={c: [""] for c in numeric}, dtype=text)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise SideslipError(f"cannot read rms.csv: expected columns {', '.join(RMS_COLUMNS)}, found "
                            f"{type(exc).__name__}: {exc}", path=path, hint="rerun that log with --force") from exc
    missing = [c for c in SPEC_RMS_COLUMNS if c not in frame.columns]
    if missing:
        raise SideslipError(f"rms.csv lacks columns {missing}: expected {', '.join(RMS_COLUMNS)}",
                            path=path, hint="rerun that log with --force")
    return with_failure_column(frame).loc[:, list(RMS_COLUMNS)]   # files written before `failure`


def _write_plots(path: Path, timeseries: Columns, observers: Sequence[str], title: str,
                 nominal_stiffness_N_per_rad: Mapping[str, float], labels: Mapping | None = None) -> list[str]:
    """plots.pdf; matplotlib is imported here, only when plots are asked for."""
    from reports.plots import write_log_plots

    return write_log_plots(path, timeseries, observers, title=title,
                           nominal_stiffness_N_per_rad=nominal_stiffness_N_per_rad, labels=labels)


def is_finished(log_dir: Path) -> bool:
    """True when ``log_dir`` is a finished result folder (it holds a summary.json)."""
    return (Path(log_dir) / SUMMARY_FILE).is_file()


def read_summary(log_dir: Path) -> dict:
    """The summary.json of a finished result folder, as a dict."""
    path = Path(log_dir) / SUMMARY_FILE
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SideslipError(f"cannot read result summary: expected JSON, found {type(exc).__name__}: {exc}",
                            path=path, hint="rerun the log with --force") from exc
