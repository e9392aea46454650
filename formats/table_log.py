"""Tables of already-decoded channels: CSV (one header row) and Parquet.

Columns are addressed by name. A header with repeated names is made unique (``docs/formats.md``):
a vector component ``x``/``y``/``z`` is named after the column before it (``acc_body_hr,x,y,z``
-> ``acc_body_hr.x`` ...); a name that still repeats is prefixed, from its second occurrence
on, by the nearest earlier column whose name is unique (vector components excepted) (``poi_1,acc_body,...`` ->
``poi_1.acc_body``); anything left is suffixed ``#2``, ``#3``.

The delimiter is the one of ``,``, ``;`` and tab that splits the header into the most fields
(``,`` on a tie). In a ``;``- or tab-separated file (a spreadsheet export in a locale that writes
decimal commas) a column whose cells hold a comma is read with the comma as the decimal mark and
any ``.`` before it as a thousands separator (``-1.234,5`` -> -1234.5); other columns as written.

Rows wrapped in one more layer of CSV quoting (a row that parses to a single field while the
header has many) are unwrapped and parsed again; rows that still do not have the header's
number of fields are skipped and counted in a warning.

The time column is ``[table] time_column`` when given, else the first of ``time``, ``time_s``,
``t``, ``timestamp``, ``seconds`` present, else the column whose name contains "time", "stamp" or "zeit"
whose values increase most consistently and most regularly (fraction of increasing steps
minus half the relative median absolute deviation of the steps). Its unit is ``[table] time_unit``, else read from the
name (a unit in brackets or after "in" or "/": ``Time [ms]``, ``t (us)``, ``Zeit in s``; else the endings
``_ns``/``nsec``, ``_us``/``usec``, ``_ms``/``msec``, ``_s``/``sec``), else from a units row under the
header (its cell in the time column: ``ms``, ``[s]``), else (no hint) from the median step
(:data:`STEP_UNIT_BOUNDS`: <= 0.3 -> s, <= 300 -> ms, <= 3e5 -> us, else ns; a warning when the
guess puts the rows at 1 kHz or faster, or under 10 Hz). A text column of dates and times
is parsed as UTC (:func:`parse_datetimes`: dotted dates day first).
"""

from __future__ import annotations

import csv
import difflib
import io
import re
import warnings as py_warnings  # (read_table keeps a list called warnings)
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from filters.errors import ConfigError, LogError

from formats.config import TIME_UNITS
from formats.suffixes import PARQUET_SUFFIXES, log_suffix
from formats.text_tail import find_cut_last_line, open_text_prefix

from formats.can_frames import is_python_can_csv  # noqa: F401  (re-exported: tables and CAN CSV told apart here)
TIME_NAMES = ("time", "time_s", "t", "timestamp", "seconds")
TIME_WORDS = ("time", "stamp", "zeit")   # a column named with one of these may be the time (zeit: German exports)
COMPONENTS = ("x", "y", "z")


@dataclass
class TableLog:
    path: Path
    columns: dict[str, np.ndarray]       # unique name -> float64 values (NaN where not a number)
    time_column: str
    time_unit: str
    time_s: np.ndarray                   # (rows,) s, as in the file (absolute if the file is)
    rows: int
    original_names: list[str] = field(default_factory=list)
    renamed: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    lines: np.ndarray | None = None      # (rows,) 1-based line of the file each CSV row starts on
    units_row: dict[str, str] = field(default_factory=dict)  # unique name -> its cell in a units row under the header

    def unit_of(self, name: str) -> str | None:
        """The unit text the file gives for column ``name``: ``[km/h]`` in its name, else its units-row cell."""
        bracket = _BRACKET_UNIT.search(name.strip())
        if bracket is not None:
            return next(g for g in bracket.groups() if g is not None)
        return self.units_row.get(name) or None

    def locate(self, row: int) -> str:
        """Where row ``row`` (0-based, as in ``time_s``) is in the file, as a user looks for it."""
        if self.lines is not None:
            return f"line {int(self.lines[row])}"
        return f"row {row + 1} after the header"

    def nearest(self, name: str, n: int = 3) -> list[str]:
        return difflib.get_close_matches(name, list(self.columns), n=n, cutoff=0.4)


def unique_names(names: list[str]) -> list[str]:
    """Make repeated column names unique (see the module docstring)."""
    names = [n.strip() for n in names]
    out: list[str] = []
    component: list[bool] = []
    parent = ""
    for name in names:
        if name in COMPONENTS and parent:
            out.append(f"{parent}.{name}")
            component.append(True)
        else:
            out.append(name)
            component.append(False)
            parent = name
    counts = Counter(out)
    seen: Counter = Counter()
    result: list[str] = []
    for i, name in enumerate(out):
        seen[name] += 1
        if counts[name] > 1 and seen[name] > 1:
            section = next((out[j] for j in range(i - 1, -1, -1) if counts[out[j]] == 1 and not component[j]), "")
            name = f"{section}.{name}" if section else name
        result.append(name)
    final_counts: Counter = Counter()
    final: list[str] = []
    for name in result:
        final_counts[name] += 1
        final.append(name if final_counts[name] == 1 else f"{name}#{final_counts[name]}")
    return final


DELIMITERS = (",", ";", "\t")


def text_encoding(path: Path, limit: int = 1 << 20) -> str:
    """"utf-8-sig", or "cp1252" for a file whose first MiB is not UTF-8 (a Windows DAQ export:
    ``Lenkwinkel [°]`` written as the byte 0xB0, which UTF-8 would turn into U+FFFD)."""
    with open(path, "rb") as fh:
        data = fh.read(limit)
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        if not (len(data) == limit and exc.start >= len(data) - 3):  # not a character cut by the limit
            return "cp1252"
    return "utf-8-sig"


def _delimiter(path: Path) -> str:
    """The delimiter splitting the first non-empty line into the most fields (',' on a tie)."""
    with open(path, "r", encoding=text_encoding(path), errors="replace", newline="") as fh:
        first = next((line for line in fh if line.strip()), "")
    counts = {d: len(next(csv.reader([first], delimiter=d), [])) for d in DELIMITERS}
    return max(DELIMITERS, key=lambda d: (counts[d], d == ","))


def _read_csv_rows(path: Path, delimiter: str = ",", limit: int | None = None
                   ) -> tuple[list[str], list[list[str]], int, int, list[int]]:
    """Header and rows with csv, unwrapping doubly quoted rows; only the first ``limit`` bytes if given.

    Returns (header, rows, unwrapped, bad, lines): ``lines`` the 1-based line each row starts on.
    """
    encoding = text_encoding(path)
    if limit is None:
        stream = open(path, "r", encoding=encoding, errors="replace", newline="")
    else:
        stream = open_text_prefix(path, limit, encoding=encoding, errors="replace", newline="")
    with stream as fh:
        reader = csv.reader(fh, delimiter=delimiter)
        try:
            header = next(reader)
        except StopIteration:
            raise LogError("the CSV file is empty (no header row)", path=path) from None
        except csv.Error as exc:
            raise LogError(f"not a readable CSV table ({exc})", path=path) from None
        rows: list[list[str]] = []
        lines: list[int] = []
        unwrapped = bad = 0
        width = len(header)
        start = reader.line_num + 1
        try:
            for row in reader:
                line, start = start, reader.line_num + 1
                if not row:
                    continue
                if len(row) == 1 and width > 1:
                    row = next(csv.reader([row[0]], delimiter=delimiter), [])
                    unwrapped += 1
                if len(row) != width:
                    bad += 1
                    continue
                rows.append(row)
                lines.append(line)
        except csv.Error as exc:
            raise LogError(f"CSV table is malformed after {len(rows)} rows ({exc})", path=path) from None
    return header, rows, unwrapped, bad, lines


def _load_frame(path: Path) -> tuple[list[str], pd.DataFrame, list[str], list[int] | None]:
    """(header, cells, warnings, the 1-based line of each CSV row or None for Parquet)."""
    warnings: list[str] = []
    if log_suffix(path) in PARQUET_SUFFIXES:
        try:
            frame = pd.read_parquet(path)
        except ImportError:
            raise LogError("Parquet tables need the optional pyarrow package", path=path,
                           hint="pip install 'sideslip-cli[parquet]'") from None
        except Exception as exc:  # pyarrow raises ArrowInvalid and friends
            raise LogError(f"not a readable Parquet file ({type(exc).__name__}: {exc})", path=path) from None
        header = [str(c) for c in frame.columns]
        return header, frame, warnings, None
    delimiter = _delimiter(path)
    cut = find_cut_last_line(path)
    if cut is not None and _whole_last_row(path, cut, delimiter):
        cut = None
    if cut is not None:
        warnings.append(cut.warning(path))
    header, rows, unwrapped, bad, lines = _read_csv_rows(path, delimiter, None if cut is None else cut.offset)
    if unwrapped:
        warnings.append(f"{path.name}: {unwrapped} rows were wrapped in an extra layer of quotes and were unwrapped")
    if bad:
        warnings.append(f"{path.name}: {bad} rows do not have the header's {len(header)} fields and were skipped")
    if not rows:
        raise LogError(f"CSV table has a header of {len(header)} columns but no row with that many fields",
                       path=path, hint="check the delimiter (',', ';' or tab) and the quoting")
    frame = pd.DataFrame(rows, columns=range(len(header)))
    if delimiter != ",":
        comma_columns = []
        for c in frame.columns:
            if not frame[c].str.contains(",", regex=False).any():
                continue
            fixed = _decimal_comma(frame[c])
            # a column of dates ("16.06.2026 09:30:00,010") is no number either way: left as written
            if pd.to_numeric(fixed, errors="coerce").notna().sum() > pd.to_numeric(frame[c], errors="coerce").notna().sum():
                frame[c] = fixed
                comma_columns.append(c)
        grouped_columns = []
        if comma_columns:  # a decimal-comma file: a '.' in a column of whole numbers groups thousands
            for c in frame.columns:
                if c in comma_columns:
                    continue
                dotted = frame[c].str.contains(".", regex=False)
                if dotted.any() and frame[c][dotted].str.fullmatch(_THOUSANDS).all():
                    frame[c] = frame[c].str.replace(".", "", regex=False)
                    grouped_columns.append(c)
        shown = "tab" if delimiter == "\t" else repr(delimiter)
        warnings.append(f"{path.name}: read as {shown}-separated" + (
            f", with decimal commas in {len(comma_columns)} columns" if comma_columns else "") + (
            f" and '.' as the thousands separator in {len(grouped_columns)} columns of whole numbers "
            f"({', '.join(header[c] for c in grouped_columns[:3])}{' ...' if len(grouped_columns) > 3 else ''})"
            if grouped_columns else ""))
    return header, frame, warnings, lines


def _whole_last_row(path: Path, cut, delimiter: str) -> bool:
    """True if a last row without a line end looks whole: as many fields as the row before, its
    last field no shorter (a cut number is shorter: ``12.345`` -> ``12.3``)."""
    with open(path, "rb") as fh:
        fh.seek(max(0, cut.offset - (1 << 16)))
        before = fh.read(cut.offset - fh.tell()).decode("utf-8", "replace").splitlines()
        last = fh.read().decode("utf-8", "replace")
    previous = next((line for line in reversed(before) if line.strip()), None)
    if previous is None:
        return False
    prev_row = next(csv.reader([previous], delimiter=delimiter), [])
    last_row = next(csv.reader([last], delimiter=delimiter), [])
    return (len(last_row) == len(prev_row) > 0
            and len(last_row[-1].strip()) >= len(prev_row[-1].strip()) > 0)


_THOUSANDS = re.compile(r"\s*[+-]?\d{1,3}(?:\.\d{3})+\s*")    # 1.500, -12.345.678: grouped whole numbers


def _decimal_comma(cells: pd.Series) -> pd.Series:
    """'-1.234,5' -> '-1234.5': the comma is the decimal mark, a '.' before it groups thousands."""
    has_comma = cells.str.contains(",", regex=False)
    fixed = cells.str.replace(".", "", regex=False).str.replace(",", ".", regex=False)
    return cells.where(~has_comma, fixed)


def _numeric(series: pd.Series) -> np.ndarray:
    return pd.to_numeric(series, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)


# a unit written beside the name, as DAQ exports do: "Time [ms]", "t (us)", "Zeit in s", "time/ms"
_BRACKET_UNIT = re.compile(r"(?:\[\s*(?P<a>[^\]]+?)\s*\]|\(\s*(?P<b>[^)]+?)\s*\)|(?:\s+in\s+|/)(?P<c>\S+))\s*$")
_UNIT_WORDS = {"s": "s", "sec": "s", "secs": "s", "second": "s", "seconds": "s",
               "ms": "ms", "msec": "ms", "millisecond": "ms", "milliseconds": "ms",
               "us": "us", "\u00b5s": "us", "\u03bcs": "us", "usec": "us", "microsecond": "us", "microseconds": "us",
               "ns": "ns", "nsec": "ns", "nanosecond": "ns", "nanoseconds": "ns"}


def time_unit_word(text: str) -> str | None:
    """The time unit a unit cell or bracket names ("ms", "[s]", "µs", "msec"), or None."""
    return _UNIT_WORDS.get(text.strip().strip("[]()").strip().lower())


def _unit_from_name(name: str) -> str | None:
    low = name.strip().lower()
    bracket = _BRACKET_UNIT.search(low)
    if bracket is not None:
        unit = time_unit_word(next(g for g in bracket.groups() if g is not None))
        if unit is not None:
            return unit
    if re.search(r"(_ns|nsec|nanosec)$", low) or low.endswith("_nsec"):
        return "ns"
    if re.search(r"(_us|usec|microsec)$", low):
        return "us"
    if re.search(r"(_ms|msec|millisec)$", low):
        return "ms"
    if re.search(r"(_s|_sec|sec|seconds)$", low):
        return "s"
    return None


# The median step's unit when neither sideslip.toml, the name nor a units row gives one: the bounds
# sit between the units' steps at 3.3 Hz .. 3.3 kHz (a step of 1 is a 1 kHz logger's ms, not 1 Hz)
STEP_UNIT_BOUNDS = ((0.3, "s"), (300.0, "ms"), (3e5, "us"))


_DOTTED_DATE = re.compile(r"^\s*\d{1,2}\.\d{1,2}\.\d{2,4}\b")    # 16.06.2026: day first (German, ...)
_HAS_DATE = re.compile(r"\d{4}[-/.]\d{1,2}[-/.]\d{1,2}|\d{1,2}[-/.]\d{1,2}[-/.]\d{2,4}|[A-Za-z]{3,}\.?\s+\d{1,2}\b")
_COMMA_FRACTION = re.compile(r"(\d:\d{2}),(\d)")                     # 09:30:00,010 -> 09:30:00.010


def parse_datetimes(cells: pd.Series) -> tuple[np.ndarray, bool] | None:
    """(s, has a date) of a text column of dates and times, as UTC, or None if most cells are not.

    Dotted dates are day first (``01.06.2026`` is 1 June, not 6 January); a decimal comma in the
    seconds is read (``09:30:00,010``). A time of day without a date is s since midnight (no day is
    made up: the log's start date stays unknown)."""
    text = cells.astype(str).str.strip()
    text = text.str.replace(_COMMA_FRACTION, r"\1.\2", regex=True)
    sample = text.iloc[:50]
    dayfirst = bool(sample.str.match(_DOTTED_DATE).mean() > 0.5)
    has_date = bool(sample.str.contains(_HAS_DATE).mean() > 0.5)
    with py_warnings.catch_warnings():  # pandas warns (on stderr) when it cannot infer one date format
        py_warnings.filterwarnings("ignore", category=UserWarning)
        parsed = pd.to_datetime(text, errors="coerce", utc=True, dayfirst=dayfirst)
    if parsed.notna().sum() < max(1, len(text) // 2):
        return None
    if has_date:
        origin = pd.Timestamp("1970-01-01", tz="UTC")
    else:
        origin = parsed[parsed.notna()].iloc[0].normalize()
    return (parsed - origin).dt.total_seconds().to_numpy(np.float64, na_value=np.nan), has_date


def _unit_from_step(t: np.ndarray) -> tuple[str, float]:
    """(unit, median positive step in the column's own numbers)."""
    steps = np.diff(t[np.isfinite(t)])
    steps = steps[steps > 0]
    step = float(np.median(steps)) if steps.size else 1.0
    return next((unit for bound, unit in STEP_UNIT_BOUNDS if step <= bound), "ns"), step


def read_table(path: Path, *, time_column: str | None = None, time_unit: str | None = None,
               config_path: Path | None = None) -> TableLog:
    """Read a CSV/Parquet table and its time column (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise LogError("log file not found", path=path)
    header, frame, warnings, lines = _load_frame(path)
    names = unique_names(header)
    renamed = {new: old for new, old in zip(names, header) if new != old.strip()}
    columns_raw = {name: frame.iloc[:, i] for i, name in enumerate(names)}

    if time_column is not None:
        if time_column not in columns_raw:
            close = difflib.get_close_matches(time_column, names, n=3, cutoff=0.4)
            raise ConfigError(f"[table] time_column {time_column!r} is not a column of {path.name}; "
                              f"nearest: {', '.join(close) or 'none'}", path=config_path or path)
        chosen = time_column
    else:
        chosen = _detect_time_column(columns_raw)
        if chosen is None:
            raise LogError("no time column found in the table (looked for time, time_s, t, timestamp, seconds "
                           "and columns named *time*, *stamp* or *zeit*)", path=path,
                           hint="set [table] time_column = \"...\" in sideslip.toml")
    raw_time = columns_raw[chosen]
    unit = time_unit
    if pd.api.types.is_datetime64_any_dtype(raw_time):
        # A typed date column (Parquet timestamp, parsed CSV): Unix seconds, whatever its resolution.
        stamps = raw_time.dt.tz_localize("UTC") if raw_time.dt.tz is None else raw_time.dt.tz_convert("UTC")
        t = (stamps - pd.Timestamp("1970-01-01", tz="UTC")).dt.total_seconds().to_numpy(np.float64, na_value=np.nan)
        unit = "s"
    else:
        t = _numeric(raw_time)
    if np.isfinite(t).sum() < max(1, len(t) // 2):
        dates = parse_datetimes(raw_time)
        if dates is not None:
            t, has_date = dates
            unit = "s"
            if not has_date:
                warnings.append(f"{path.name}: time column {chosen!r} holds times of day without a date: "
                                "read as s since midnight (a log over midnight jumps back); the start date is unknown")
        else:
            raise LogError(f"time column {chosen!r} holds neither numbers nor dates", path=path,
                           hint="choose another with [table] time_column")
    if unit is None:
        unit = _unit_from_name(chosen) or _units_row_unit(raw_time)
    if unit is None:
        unit, step = _unit_from_step(t)
        if not 1e-3 < step * TIME_UNITS[unit] <= 0.1:  # 1 kHz or more, or under 10 Hz: the guess may be wrong
            # (a step of 1 is a 1 kHz logger's ms or a 1 Hz logger's s)
            warnings.append(f"{path.name}: the unit of time column {chosen!r} is not given; taken as {unit} from its "
                            f"median step of {step:g} (set [table] time_unit in sideslip.toml if that is wrong)")
    if unit not in TIME_UNITS:
        raise ConfigError(f"[table] time_unit {unit!r} unknown; expected one of {', '.join(TIME_UNITS)}",
                          path=config_path or path)
    time_s = t * TIME_UNITS[unit]
    columns = {name: _numeric(col) for name, col in columns_raw.items()}
    units_row = {}
    if lines is not None and len(time_s) and not np.isfinite(time_s[0]):
        first = {name: str(col.iloc[0]).strip() for name, col in columns_raw.items()}
        texts = [c for name, c in first.items() if c and not np.isfinite(columns[name][0])]
        if len(texts) * 2 >= max(1, sum(1 for c in first.values() if c)):  # mostly words: a units row
            units_row = {name: c for name, c in first.items() if c}
    bad_time = int(np.count_nonzero(~np.isfinite(time_s))) - (1 if units_row else 0)
    if units_row:
        warnings.append(f"{path.name}: {table_line(lines, 0)} is read as a units row ({', '.join(list(units_row.values())[:4])}"
                        f"{' ...' if len(units_row) > 4 else ''}), not as data")
    if bad_time:
        warnings.append(f"{path.name}: {bad_time} rows have no valid time in column {chosen!r} and are ignored")
    return TableLog(units_row=units_row, path=path, columns=columns, time_column=chosen, time_unit=unit, time_s=time_s,
                    rows=len(time_s), original_names=header, renamed=renamed, warnings=warnings,
                    lines=None if lines is None else np.asarray(lines, dtype=np.int64))


def table_line(lines, row: int) -> str:
    """'line N' of CSV row ``row`` (0-based), or 'row N' when the lines are not known."""
    return f"line {int(lines[row])}" if lines is not None else f"row {row + 1}"


def _units_row_unit(raw_time: pd.Series) -> str | None:
    """The time unit a units row under the header gives ("s", "[ms]", ...), if the first row is one."""
    if len(raw_time) == 0 or isinstance(raw_time.iloc[0], (int, float, np.number)):
        return None
    return time_unit_word(str(raw_time.iloc[0]))


def _detect_time_column(columns: dict[str, pd.Series]) -> str | None:
    lower: dict[str, str] = {}
    for name in columns:  # "Time [s]", "t (ms)": the name without its unit
        low = name.strip().lower()
        bare = _BRACKET_UNIT.sub("", low).strip() if _unit_from_name(name) else low
        lower.setdefault(low, name)
        lower.setdefault(bare, name)
    for candidate in TIME_NAMES:
        if candidate in lower:
            return lower[candidate]
    best, best_score = None, 0.0
    for name, col in columns.items():
        low = name.lower()
        if not any(word in low for word in TIME_WORDS):
            continue
        values = _numeric(col)
        finite = values[np.isfinite(values)]
        if finite.size < max(2, len(values) // 2):  # text: a column of dates and times?
            dates = parse_datetimes(col.iloc[:2000])
            if dates is not None:
                finite = dates[0][np.isfinite(dates[0])]
        if finite.size < 2:
            continue
        steps = np.diff(finite)
        positive = steps[steps > 0]
        if positive.size == 0:
            continue
        # increasing most consistently, then most regular (bursty receive stamps lose)
        spread = float(np.median(np.abs(positive - np.median(positive))) / np.median(positive))
        score = float(np.mean(steps > 0)) - min(spread, 1.0) * 0.5
        if score > best_score + 1e-12:
            best, best_score = name, score
    return best if best_score >= 0.5 else None


def table_columns_preview(path: Path) -> list[str]:
    """Column names only (for inspect on unreadable tables)."""
    with open(path, "r", encoding=text_encoding(path), errors="replace", newline="") as fh:
        return next(csv.reader(io.StringIO(fh.readline())), [])
