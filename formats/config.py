"""``sideslip.toml``: where a log's canonical channels come from, and how to read it.

Paths inside the file are relative to the file. Every key is checked on load: a wrong or
unknown key is a :class:`ConfigError` (exit status 2) that names the file and the key.
See ``docs/interfaces.md`` ("sideslip.toml") for the format and ``docs/formats.md`` for the
additions (``[table]``, ``[align]``, ``[mcap]``).
"""

from __future__ import annotations

import difflib
import glob
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from filters.errors import ConfigError
from filters.toml_text import toml_from_bytes
from filters.layout import CANONICAL_CHANNELS, UNIT1_ALIASES, canonical_name, canonical_unit

from formats.units import Unit, parse_unit

CONFIG_NAME = "sideslip.toml"

DEFAULT_RATE_HZ = 100.0
# The aligned grid's rate at most, Hz: ten times the paper's highest (200 Hz), a 1 kHz IMU's own.
# Above it a 10 min log is millions of observer steps per observer (minutes to hours on numpy) for
# nothing the vehicle's dynamics (a few Hz) need.
MAX_RATE_HZ = 2000.0
DEFAULT_MIN_SPEED_M_S = 2.0
# [[manoeuvre]] mu above this is taken for a percentage (80 for 0.8): no tyre on a road grips harder.
MAX_MU = 2.0
# [ins] x, y, z beyond this many m from the tractor CoG are taken for mm: a tractor-semitrailer is
# at most about 25 m long, and the INS sits on the tractor.
MAX_INS_OFFSET_M = 25.0

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
MCAP_TIME_SOURCES = ("log", "publish")

_TOP_KEYS = ("vehicle", "databases", "rate", "min_speed", "ins", "channels", "manoeuvre", "table",
             "align", "mcap", "asc", "trc")
# [asc] time_zone / [trc] time_zone: the zone of an ASC file's `date` line or a PEAK TRC file's
# $STARTTIME, both the logging PC's wall clock without a zone ("local": the reading machine's;
# "UTC"; or an IANA name such as "Europe/Berlin")
ASC_LOCAL_TIME_ZONE = "local"
_SOURCE_KEYS = ("signal", "message", "bus", "topic", "field", "column", "unit", "scale", "invert")
_MANOEUVRE_KEYS = ("file", "name", "group", "mu", "window")


MANOEUVRE_TYPO_EDITS = 2   # a [[manoeuvre]] file this many keystrokes from a log's name is taken for a typo


def _edits(a: str, b: str) -> int:
    """Levenshtein distance (insertions, deletions, substitutions) between two names."""
    row = list(range(len(b) + 1))
    for i, ca in enumerate(a, start=1):
        prev, row[0] = row[0], i
        for j, cb in enumerate(b, start=1):
            prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (ca != cb))
    return row[-1]


@dataclass(frozen=True)
class ChannelSource:
    """Where one canonical channel comes from and how to bring it to SI / ISO 8855.

    Exactly one kind of source is set: ``signal`` (CAN, ``message`` optional to disambiguate;
    J1939 messages match by PGN; ``bus`` optionally picks one bus channel, numbered as
    ``inspect`` shows it, when the message arrives on several), ``topic`` + ``field`` (MCAP, dotted path into the decoded
    message) or ``column`` (CSV/Parquet table). ``si = value * unit.factor * scale``, negated
    when ``invert``; a linear wheel speed is then divided by the rolling radius.
    """

    unit: str
    signal: str | None = None
    message: str | None = None
    topic: str | None = None
    field: str | None = None
    column: str | None = None
    scale: float = 1.0
    invert: bool = False
    bus: int | None = None

    @property
    def kind(self) -> str:
        """"can", "mcap" or "table"."""
        if self.signal is not None:
            return "can"
        if self.topic is not None:
            return "mcap"
        return "table"

    def describe(self) -> str:
        """Where it comes from, as a user reads it (``message.signal``, ``topic:field``, ``column``)."""
        if self.kind == "can":
            name = f"{self.message}.{self.signal}" if self.message else str(self.signal)
            return name if self.bus is None else f"{name} (bus {self.bus})"
        if self.kind == "mcap":
            return f"{self.topic}:{self.field}"
        return str(self.column)

    def unit_info(self) -> Unit:
        from formats.units import UNITS

        return UNITS[self.unit]


@dataclass(frozen=True)
class Manoeuvre:
    """Optional per-log metadata (``[[manoeuvre]]``); ``window`` in s from the log's start."""

    file: str
    name: str | None = None
    group: str | None = None
    mu: float | None = None
    window: tuple[float, float] | None = None


@dataclass(frozen=True)
class SideslipConfig:
    """A loaded ``sideslip.toml`` (paths resolved against its folder).

    ``rate_hz`` (Hz) is the aligned grid, ``min_speed_m_s`` (m/s) the observers' hold speed,
    ``ins_offset_m`` (x, y, z in m, from the tractor CoG, ISO 8855) the INS location.
    ``table_time_column``/``table_time_unit`` choose the time column of a CSV/Parquet table
    (None: detected); ``max_gap_s`` the longest gap interpolated over (None: automatic, see
    ``formats.align``); ``mcap_time`` "log" or "publish"; ``asc_time_zone`` the zone of an ASC
    log's ``date`` line ("local", "UTC" or an IANA name; ``formats.can_frames.asc_zone_shift_s``),
    ``trc_time_zone`` that of a PEAK TRC log's ``$STARTTIME`` (``formats.can_frames.trc_zone_shift_s``).
    """

    path: Path | None
    vehicle_path: Path | None = None
    databases: tuple[Path, ...] = ()
    rate_hz: float = DEFAULT_RATE_HZ
    min_speed_m_s: float = DEFAULT_MIN_SPEED_M_S
    ins_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    channels: dict[str, ChannelSource] = field(default_factory=dict)
    manoeuvres: tuple[Manoeuvre, ...] = ()
    table_time_column: str | None = None
    table_time_unit: str | None = None
    max_gap_s: float | None = None
    mcap_time: str = "log"
    asc_time_zone: str = ASC_LOCAL_TIME_ZONE
    trc_time_zone: str = ASC_LOCAL_TIME_ZONE

    def manoeuvre_for(self, log_path: Path) -> Manoeuvre | None:
        """The ``[[manoeuvre]]`` whose ``file`` is this log (relative to the config, or by name)."""
        log_path = Path(log_path)
        base = self.path.parent if self.path is not None else Path.cwd()
        try:
            log_resolved = log_path.resolve()
        except OSError:
            log_resolved = log_path
        for m in self.manoeuvres:
            candidate = Path(m.file)
            if not candidate.is_absolute():
                candidate = base / candidate
            try:
                if candidate.resolve() == log_resolved:
                    return m
            except OSError:
                pass
        for m in self.manoeuvres:  # a bare file name matches a log of that name anywhere below
            if Path(m.file).name == log_path.name and len(Path(m.file).parts) == 1:
                return m
        return None

    def manoeuvre_near_miss(self, log_path: Path) -> Manoeuvre | None:
        """For a log that no ``[[manoeuvre]]`` is: the one whose ``file`` names no existing file and
        is at most ``MANOEUVRE_TYPO_EDITS`` keystrokes from this log's name (a typo), else None."""
        if self.manoeuvre_for(log_path) is not None:
            return None
        base = self.path.parent if self.path is not None else Path.cwd()
        orphans = {}
        for m in self.manoeuvres:
            candidate = Path(m.file) if Path(m.file).is_absolute() else base / m.file
            bare = len(Path(m.file).parts) == 1          # a bare name matches a log of that name anywhere below
            if not candidate.is_file() and not (bare and next(base.rglob(glob.escape(m.file)), None) is not None):
                orphans.setdefault(Path(m.file).name, m)
        name = Path(log_path).name
        typos = sorted((_edits(name, orphan), orphan) for orphan in orphans)
        return orphans[typos[0][1]] if typos and typos[0][0] <= MANOEUVRE_TYPO_EDITS else None

    @classmethod
    def empty(cls, *, rate_hz: float = DEFAULT_RATE_HZ, databases: tuple[Path, ...] = ()) -> "SideslipConfig":
        """No sideslip.toml: nothing mapped (``inspect`` without a config)."""
        return cls(path=None, databases=tuple(Path(d) for d in databases), rate_hz=rate_hz)


def find_config(log_path: Path) -> Path | None:
    """The nearest ``sideslip.toml`` in the log's folder or its parents, or None."""
    log_path = Path(log_path).resolve()
    folder = log_path if log_path.is_dir() else log_path.parent
    for directory in (folder, *folder.parents):
        candidate = directory / CONFIG_NAME
        if candidate.is_file():
            return candidate
    return None


def _err(path: Path, key: str, what: str, hint: str | None = None) -> ConfigError:
    return ConfigError(f"{key}: {what}", path=path, hint=hint)


def _number(path: Path, key: str, value: Any, *, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _err(path, key, f"expected a finite number, found {value!r}", _unquote_hint(key, value, float))
    if positive and value <= 0:
        raise _err(path, key, f"expected a number > 0, found {value!r}")
    if non_negative and value < 0:
        raise _err(path, key, f"expected a number >= 0, found {value!r}")
    return float(value)


def _unquote_hint(key: str, value: Any, kind) -> str | None:
    """For a number or boolean written in quotes (rate = "100", invert = "true"): what to write."""
    if not isinstance(value, str):
        return None
    text = value.strip()
    if kind is bool:
        ok = text.lower() in ("true", "false")
        text = text.lower()
    else:
        try:
            ok = math.isfinite(float(text))
        except ValueError:
            ok = False
    name = key.rsplit(".", 1)[-1].rsplit(" ", 1)[-1]
    return f"write {name} = {text} without quotes" if ok else None


def _string(path: Path, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise _err(path, key, f"expected a non-empty string, found {value!r}")
    return value


# Where each key of the file belongs, for one typed under the wrong table (in TOML a key belongs to
# the [table] above it: `min_speed = 3` below [channels] is [channels] min_speed)
_KEY_HOME = {**{k: "top" for k in ("vehicle", "databases", "rate", "min_speed")},
             "x": "[ins]", "y": "[ins]", "z": "[ins]", "time_column": "[table]", "time_unit": "[table]",
             "max_gap": "[align]", "time": "[mcap]", "time_zone": "[asc] or [trc]",
             **{k: "[[manoeuvre]]" for k in ("file", "name", "group", "mu", "window")}}


def _misplaced_hint(key: str) -> str | None:
    """For a key typed under the wrong table: where it belongs, or None."""
    home = _KEY_HOME.get(key)
    if home is None:
        return None
    if home == "top":
        return (f"{key} is a top-level key: move it above the first [table] (a key belongs to the table "
                "above it)")
    return f"{key} belongs in {home}: move it below that table's header"


def _unknown_keys(path: Path, where: str, table: dict, known: tuple[str, ...], *, misplaced: bool = True) -> None:
    """Refuse a key not in ``known``: a key of another table says where it belongs (``misplaced``,
    not inside a channel source, whose keys are its own), else the nearest known key."""
    for key in table:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = ((_misplaced_hint(key) if misplaced else None)
                    or (f"did you mean {close[0]!r}?" if close else f"known keys: {', '.join(known)}"))
            raise _err(path, f"{where}{key}", "unknown key", hint)


def _channel_source(path: Path, name: str, value: Any) -> ChannelSource:
    key = f"[channels] {name}"
    if canonical_unit(canonical_name(name)) is None and (misplaced := _misplaced_hint(name)) is not None:
        raise _err(path, key, "not a canonical channel name", misplaced)
    if canonical_unit(canonical_name(name)) is None:
        known = list(CANONICAL_CHANNELS) + list(UNIT1_ALIASES)
        close = difflib.get_close_matches(name, known, n=1)
        raise _err(path, key, "not a canonical channel name",
                   (f"did you mean {close[0]!r}? " if close else "") + f"known: {', '.join(known)}; wheel speeds "
                   "of any layout are wheel_speed_<axle tag><l|r> (axle tags 1f, 1r, 1m, 2f, ...: docs/interfaces.md)")
    if not isinstance(value, dict):
        raise _err(path, key, f"expected an inline table such as {{ signal = \"...\", unit = \"...\" }}, found {value!r}")
    _unknown_keys(path, f"{key}.", value, _SOURCE_KEYS, misplaced=False)
    if "unit" not in value:
        raise _err(path, key, "no unit", 'add unit = "..." (m/s, km/h, mph, rad, deg, rad/s, deg/s, rpm, m/s^2, g)')
    unit = parse_unit(value["unit"], canonical=canonical_name(name), path=path)
    strings = {k: _string(path, f"{key}.{k}", value[k]) for k in ("signal", "message", "topic", "field", "column")
               if k in value}
    kinds = [k for k, present in (("signal", "signal" in strings), ("topic", "topic" in strings),
                                  ("column", "column" in strings)) if present]
    if len(kinds) != 1:
        raise _err(path, key, f"expected exactly one of signal, topic or column, found {kinds or 'none'}")
    if "message" in strings and "signal" not in strings:
        raise _err(path, key, "message is given without signal")
    if ("topic" in strings) != ("field" in strings):
        raise _err(path, key, "an MCAP source needs both topic and field (a dotted path)")
    scale = _number(path, f"{key}.scale", value.get("scale", 1.0))
    if scale == 0:
        raise _err(path, f"{key}.scale", "scale is 0")
    invert = value.get("invert", False)
    if not isinstance(invert, bool):
        raise _err(path, f"{key}.invert", f"expected true or false, found {invert!r}",
                   _unquote_hint(f"{key}.invert", invert, bool))
    if invert and scale < 0:
        raise _err(path, key, f"scale = {scale:g} and invert = true flip the sign twice (the value keeps its sign)",
                   f"keep one flip: scale = {-scale:g} with invert = true, or scale = {scale:g} alone")
    bus = value.get("bus")
    if bus is not None:
        if isinstance(bus, bool) or not isinstance(bus, int) or bus < -1:
            raise _err(path, f"{key}.bus", f"expected a bus channel number as inspect shows it, found {bus!r}")
        if "signal" not in strings:
            raise _err(path, f"{key}.bus", "bus is only for CAN sources (with signal)")
    return ChannelSource(unit=unit.name, scale=scale, invert=invert, bus=bus, **strings)


def _manoeuvre(path: Path, index: int, value: Any) -> Manoeuvre:
    key = f"[[manoeuvre]] #{index + 1}"
    if not isinstance(value, dict):
        raise _err(path, key, f"expected a table, found {value!r}")
    _unknown_keys(path, f"{key} ", value, _MANOEUVRE_KEYS)
    if "file" not in value:
        raise _err(path, key, "no file", 'add file = "<log file name>"')
    window = value.get("window")
    if window is not None:
        if (not isinstance(window, list) or len(window) != 2
                or not all(isinstance(w, (int, float)) and not isinstance(w, bool) for w in window)
                or not window[0] < window[1]):
            raise _err(path, f"{key} window", f"expected [start, end] in s with start < end, found {window!r}")
        window = (float(window[0]), float(window[1]))
    mu = value.get("mu")
    if mu is not None:
        mu = _number(path, f"{key} mu", mu, positive=True)
        if mu > MAX_MU:
            raise _err(path, f"{key} mu", f"expected a friction coefficient (0.1 ... {MAX_MU:g}), found {mu:g}",
                       f"write mu = {mu / 100:g} for {mu:g} %" if mu <= 100 else "write the peak friction coefficient")
    return Manoeuvre(
        file=_string(path, f"{key} file", value["file"]),
        name=_string(path, f"{key} name", value["name"]) if "name" in value else None,
        group=_string(path, f"{key} group", value["group"]) if "group" in value else None,
        mu=mu,
        window=window,
    )


def asc_tzinfo(zone: str):
    """The ``datetime.tzinfo`` of an ``[asc]``/``[trc] time_zone`` value, None for "local" (the
    reading machine's, as python-can reads ASC dates). An unknown name raises KeyError (zoneinfo's
    ZoneInfoNotFoundError), a malformed one ValueError."""
    if zone == ASC_LOCAL_TIME_ZONE:
        return None
    if zone == "UTC":
        from datetime import timezone

        return timezone.utc
    from zoneinfo import ZoneInfo

    return ZoneInfo(zone)


def _known_time_zone(name: str) -> bool:
    try:
        asc_tzinfo(name)
    except (ValueError, OSError, KeyError):
        return False
    return True


def load_config(path: Path) -> SideslipConfig:
    """Read and check a ``sideslip.toml``; :class:`ConfigError` names the file and the key."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError("config file not found", path=path, hint="give --config PATH or run sideslip-cli init") from None
    except OSError as exc:
        raise ConfigError(f"cannot read the config file ({exc})", path=path) from None
    data = toml_from_bytes(raw, path)   # a BOM dropped; not UTF-8 or not TOML: a ConfigError with the line
    _unknown_keys(path, "", data, _TOP_KEYS)
    base = path.parent

    vehicle_path = None
    if "vehicle" in data:
        vehicle_path = base / Path(_string(path, "vehicle", data["vehicle"])).expanduser()

    databases = data.get("databases", [])
    if isinstance(databases, str):
        databases = [databases]
    if not isinstance(databases, list):
        raise _err(path, "databases", f"expected a list of file names, found {databases!r}")
    db_paths = tuple(base / Path(_string(path, "databases", d)).expanduser() for d in databases)  # "~/dbc/x.dbc" too
    for db in db_paths:
        if not db.is_file():
            raise _err(path, "databases", f"database {db.name!r} not found at {db}",
                       "paths are relative to the sideslip.toml")

    rate = _number(path, "rate", data.get("rate", DEFAULT_RATE_HZ), positive=True)
    if rate > MAX_RATE_HZ:
        raise _err(path, "rate", f"expected at most {MAX_RATE_HZ:g} Hz, found {rate:g}",
                   "the rate of the aligned channels in Hz (100 for most logs)")
    # min_speed > 0: the observers' 1/u terms are undefined at a standstill (docs/model.md, trap 3).
    min_speed = _number(path, "min_speed", data.get("min_speed", DEFAULT_MIN_SPEED_M_S), positive=True)

    ins = data.get("ins", {})
    if not isinstance(ins, dict):
        raise _err(path, "ins", f"expected a table [ins], found {ins!r}")
    _unknown_keys(path, "[ins] ", ins, ("x", "y", "z"))
    ins_offset = tuple(_number(path, f"[ins] {k}", ins.get(k, 0.0)) for k in ("x", "y", "z"))
    for k, v in zip(("x", "y", "z"), ins_offset):
        if abs(v) > MAX_INS_OFFSET_M:
            raise _err(path, f"[ins] {k}", f"expected m from the tractor CoG (at most {MAX_INS_OFFSET_M:g}), "
                       f"found {v:g}", f"write {k} = {v / 1000:g} if {v:g} is in mm ({v / 100:g} if in cm)")

    channels_table = data.get("channels", {})
    if not isinstance(channels_table, dict):
        raise _err(path, "channels", f"expected a table [channels], found {channels_table!r}")
    channels: dict[str, ChannelSource] = {}
    given_as: dict[str, str] = {}
    for name, value in channels_table.items():
        source = _channel_source(path, name, value)
        canonical = canonical_name(name)   # unit 1's aliases are stored under the tractor_* name
        if canonical in channels:
            raise _err(path, f"[channels] {name}", f"maps the same channel as {given_as[canonical]} "
                       f"(both are {canonical}, unit 1's sensor)", f"keep one of {given_as[canonical]} and {name}")
        channels[canonical] = source
        given_as[canonical] = name

    manoeuvres = data.get("manoeuvre", [])
    if isinstance(manoeuvres, dict):
        manoeuvres = [manoeuvres]
    if not isinstance(manoeuvres, list):
        raise _err(path, "manoeuvre", "expected [[manoeuvre]] tables")
    manoeuvre_list = tuple(_manoeuvre(path, i, m) for i, m in enumerate(manoeuvres))

    table = data.get("table", {})
    if not isinstance(table, dict):
        raise _err(path, "table", "expected a table [table]")
    _unknown_keys(path, "[table] ", table, ("time_column", "time_unit"))
    time_column = _string(path, "[table] time_column", table["time_column"]) if "time_column" in table else None
    time_unit = table.get("time_unit")
    if time_unit is not None and time_unit not in TIME_UNITS:
        raise _err(path, "[table] time_unit", f"expected one of {', '.join(TIME_UNITS)}, found {time_unit!r}")

    align = data.get("align", {})
    if not isinstance(align, dict):
        raise _err(path, "align", "expected a table [align]")
    _unknown_keys(path, "[align] ", align, ("max_gap",))
    max_gap = _number(path, "[align] max_gap", align["max_gap"], positive=True) if "max_gap" in align else None

    mcap = data.get("mcap", {})
    if not isinstance(mcap, dict):
        raise _err(path, "mcap", "expected a table [mcap]")
    _unknown_keys(path, "[mcap] ", mcap, ("time",))
    mcap_time = mcap.get("time", "log")
    if mcap_time not in MCAP_TIME_SOURCES:
        raise _err(path, "[mcap] time", f"expected one of {', '.join(MCAP_TIME_SOURCES)}, found {mcap_time!r}")

    asc_zone, trc_zone = (_time_zone(path, data, table) for table in ("asc", "trc"))

    return SideslipConfig(
        path=path,
        vehicle_path=vehicle_path,
        databases=db_paths,
        rate_hz=rate,
        min_speed_m_s=min_speed,
        ins_offset_m=ins_offset,  # type: ignore[arg-type]
        channels=channels,
        manoeuvres=manoeuvre_list,
        table_time_column=time_column,
        table_time_unit=time_unit,
        max_gap_s=max_gap,
        mcap_time=mcap_time,
        asc_time_zone=asc_zone,
        trc_time_zone=trc_zone,
    )


def _time_zone(path: Path, data: dict, table: str) -> str:
    """``[asc] time_zone`` or ``[trc] time_zone``: "local" (default), "UTC" or an IANA name."""
    section = data.get(table, {})
    if not isinstance(section, dict):
        raise _err(path, table, f"expected a table [{table}]")
    _unknown_keys(path, f"[{table}] ", section, ("time_zone",))
    zone = section.get("time_zone", ASC_LOCAL_TIME_ZONE)
    if not isinstance(zone, str) or not _known_time_zone(zone):
        raise _err(path, f"[{table}] time_zone", f"expected \"local\", \"UTC\" or a time zone name such as "
                   f"\"Europe/Berlin\", found {zone!r}")
    return zone
