"""``import_log``: any supported log + its sideslip.toml -> aligned SI / ISO 8855 channels.

This is the one place where units, scale and sign are converted (``si = value * unit factor *
scale``, negated when ``invert``; a linear wheel speed is then divided by the rolling radius).
See ``formats.align`` for the time base and interpolation rules and ``docs/formats.md`` for
what each format reads.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from filters.errors import ClockJumpError, ConfigError, LogError, MissingChannelError
from filters.layout import CANONICAL_CHANNELS, REQUIRED_CHANNELS, canonical_unit
from filters.ranges import outside_range, physical_range

from formats.align import (MAX_GRID_SAMPLES, AlignInfo, GridTooLongError, align_series, find_clock_jump,
                           looks_like_unix_time, make_grid)
from formats.can_frames import asc_zone_shift_s, is_python_can_csv, trc_head, trc_zone_shift_s
from formats.config import ChannelSource, SideslipConfig
from formats.suffixes import (CAN_SUFFIXES, MCAP_SUFFIXES, PARQUET_SUFFIXES, TABLE_SUFFIXES, is_compressed,
                              log_suffix, signature_suffix)
from formats.units import SPEED, UNITS, is_wheel_speed, unit_contradiction



@dataclass
class AlignedLog:
    """Channels of one log on one uniform grid (SI units, ISO 8855 signs, NaN = no sample).

    ``time_s`` (N,) s from the log's first timestamp; ``start_time_unix_s`` that first timestamp
    as Unix time when the log's clock is absolute (else None). ``resolution``: canonical name ->
    where it came from; ``missing``: canonical name -> why not, with the nearest names found.
    """

    path: Path
    time_s: np.ndarray
    start_time_unix_s: float | None
    channels: dict[str, np.ndarray]
    resolution: dict[str, str]
    missing: dict[str, str]
    warnings: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    @property
    def rate_hz(self) -> float:
        return float(self.stats.get("rate_hz", np.nan))


@dataclass
class RawChannel:
    """One resolved canonical channel before alignment (log time, log units)."""

    time_s: np.ndarray
    values: np.ndarray
    where: str
    discrete: bool = False
    declared_unit: str | None = None     # the log's own unit text for it (DBC signal, table header), if any


@dataclass
class RawLog:
    """What a reader found for the configured channels."""

    kind: str
    first_s: float
    last_s: float
    channels: dict[str, RawChannel] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def log_kind(path: Path) -> str:
    """"can", "mcap" or "table" from the name (a .csv by its header); LogError if unknown."""
    path = Path(path)
    suffix = log_suffix(path)
    if suffix in MCAP_SUFFIXES:
        return "mcap"
    if suffix == ".csv":
        return "can" if is_python_can_csv(path) else "table"
    if suffix in TABLE_SUFFIXES:
        return "table"
    if suffix in CAN_SUFFIXES:
        return "can"
    raise LogError(f"unknown log format {suffix or '(no suffix)'!r}", path=path,
                   hint="expected a CAN log (.blf .asc .log .trc .csv .mf4, optionally .gz), .mcap, or a .csv/.parquet table")


def check_clock(path: Path, t_file_order: np.ndarray, log_first_s: float, what: str, *,
                values: np.ndarray | None = None, locate=None) -> None:
    """:class:`ClockJumpError` if ``t_file_order`` (s, one channel's or the table's clock) jumps back.

    The time base is one clock: a log whose clock jumps back (a logger resync) would put samples
    of two moments at one time, so it is refused with the time and the size of the jump rather
    than sorted or averaged (see ``formats.align.find_clock_jump`` for what counts as a jump).
    ``values``: the samples' values ((n,) or (n, k)), so that a block written twice is not taken
    for a jump. ``locate``: sample index -> where it is in the file (e.g. "line 12"), for the message.
    """
    jump = find_clock_jump(t_file_order, values)
    if jump is None:
        return
    where = f" ({locate(jump.index)})" if locate is not None else ""
    if jump.lone:
        raise LogError(
            f"a damaged timestamp in {what}: one sample{where} is at t = {jump.to_s - log_first_s:.6g} s after the "
            f"log's start while its neighbours are near t = {jump.from_s - log_first_s:.6g} s (log clock "
            f"{jump.to_s:.6f} s); its time cannot be trusted", path=path,
            hint="the log is damaged there; copy it again from the logger")
    raise ClockJumpError(
        f"the clock jumps back {jump.back_s:.6g} s in {what}: from t = {jump.from_s - log_first_s:.6g} s to "
        f"{jump.to_s - log_first_s:.6g} s after the log's start{where} (log clock {jump.from_s:.6f} -> "
        f"{jump.to_s:.6f} s); samples of two moments would share one time base",
        path=path, hint="split the log at the jump (each part is then one clock) or correct the logger's clock")


def log_start_unix_s(path: Path, kind: str, first_s: float, config: SideslipConfig) -> float | None:
    """The log's first timestamp as Unix time (s), or None when the log's clock is not Unix time.

    An ASC ``date`` line and a TRC ``$STARTTIME`` are the logging PC's wall clock without a zone:
    read in sideslip.toml's ``[asc]``/``[trc] time_zone`` (python-can reads the first as the reading
    machine's local time, the second as UTC). Times within the log are not affected.
    """
    start = first_s
    suffix = log_suffix(path)
    if kind == "can" and suffix == ".asc":
        start = first_s + asc_zone_shift_s(first_s, config.asc_time_zone)
    elif kind == "can" and suffix == ".trc" and looks_like_unix_time(first_s):
        start = first_s + trc_zone_shift_s(first_s, config.trc_time_zone, trc_head(path))
    return start if looks_like_unix_time(start) else None


def _nearest(name: str, pool, n: int = 3) -> str:
    close = difflib.get_close_matches(name, list(pool), n=n, cutoff=0.4)
    return ", ".join(close) if close else "none close"


# -- CAN ---------------------------------------------------------------------------------------
def _read_can(path: Path, config: SideslipConfig, sources: dict[str, ChannelSource], fail_fast=None) -> RawLog:
    from formats.can_db import load_databases
    from formats.can_log import scan_can_log

    database = load_databases(config.databases)
    missing: dict[str, str] = {}
    candidates: dict[str, list] = {}
    wanted: dict[str, set[str]] = {}
    if sources and not database.messages:
        raise ConfigError(f"{path.name} is a CAN log but no CAN database is given",
                          path=config.path, hint='add databases = ["your.dbc"] to sideslip.toml')
    for canonical, src in sources.items():
        found = database.with_signal(src.signal, src.message)
        if not found:
            near = database.nearest(src.signal, src.message)
            missing[canonical] = (f"signal {src.describe()} is in none of the databases "
                                  f"({', '.join(p.name for p in database.paths)}); nearest: {', '.join(near) or 'none close'}")
            continue
        candidates[canonical] = found
        for m in found:
            wanted.setdefault(m.name, set()).add(src.signal)
    if fail_fast is not None:
        fail_fast(missing)  # a required signal in no database: say so before reading the log
    scan = scan_can_log(path, database, wanted)
    raw = RawLog(kind="can", first_s=scan.first_s, last_s=scan.last_s, missing=missing, warnings=list(scan.warnings))
    raw.stats.update(format=scan.format, reader=scan.reader, frames=scan.frames, error_frames=scan.error_frames,
                     remote_frames=scan.remote_frames, unknown_frames=scan.unknown_frames,
                     short_frames=scan.short_frames, ids=len(scan.ids))
    if scan.frames == 0:
        raise LogError("the CAN log holds no frames", path=path)
    matched = scan.frames - scan.error_frames - scan.remote_frames - scan.unknown_frames
    if matched == 0 and sources:
        ids = sorted(scan.ids.values(), key=lambda s: -s.count)[:6]
        raise LogError(
            f"no frame of the log matches the CAN databases ({', '.join(p.name for p in database.paths)}): "
            f"the log's ids are {', '.join(s.label for s in ids)}{' ...' if len(scan.ids) > 6 else ''}",
            path=path, hint="wrong DBC? check databases in sideslip.toml")
    present_ids = {st.message for st in scan.ids.values() if st.message}
    for canonical, found in candidates.items():
        src = sources[canonical]
        with_samples = []
        for m in found:
            t, v = scan.series(m.name, src.signal, src.bus)
            if t.size:
                with_samples.append((m, t, v))
        if not with_samples and src.bus is not None and any(scan.buses(m.name, src.signal) for m in found):
            on = sorted({b for m in found for b in scan.buses(m.name, src.signal)})
            missing[canonical] = (f"signal {src.describe()}: its message arrives on bus {', '.join(map(str, on))}, "
                                  f"not on bus {src.bus}")
            continue
        if not with_samples:
            names = ", ".join(f"{m.name} (0x{m.frame_id:X})" for m in found)
            log_msgs = sorted(present_ids)
            missing[canonical] = (f"signal {src.describe()} is in message {names}, which the log does not contain; "
                                  f"messages in the log: {', '.join(log_msgs[:8]) or 'none decodable'}"
                                  + _same_pgn_note(found, scan))
            continue
        if len(with_samples) > 1:
            raise ConfigError(f"[channels] {canonical}: signal {src.signal!r} is in several messages of the log "
                              f"({', '.join(m.name for m, _, _ in with_samples)})", path=config.path,
                              hint='add message = "..." to choose one')
        m, t, v = with_samples[0]
        buses = scan.buses(m.name, src.signal)
        for b in buses if (src.bus is None and len(buses) > 1) else (None,):
            t_bus, v_bus = (t, v) if b is None else scan.series(m.name, src.signal, b)
            check_clock(path, t_bus, scan.first_s, f"{canonical} (CAN {m.name}{'' if b is None else f', bus {b}'})",
                        values=v_bus)
        if src.bus is None and len(buses) > 1:
            raw.warnings.append(f"{canonical}: {m.name} arrives on buses {', '.join(map(str, buses))}; their samples "
                                f"are merged (add bus = N to the channel source to pick one)")
        short = scan.short_frames_for(m.name, src.signal, src.bus)
        if short is not None and short.count == v.size:
            missing[canonical] = f"signal {src.describe()}: {_short_frames_text(short, v.size, m, src.signal)}"
            continue
        if not np.isfinite(v).any():
            missing[canonical] = (f"{m.name}.{src.signal}: every one of its {v.size} samples is 'not available' "
                                  f"(J1939 N/A or error, or a value-table code such as SNA) or in another multiplexer branch")
            continue
        if short is not None:
            raw.warnings.append(f"{canonical}: {_short_frames_text(short, v.size, m, src.signal)}; those samples "
                                "are dropped, never read from bytes the frame does not have")
        sig = m.signals[src.signal]
        bus = f", bus {src.bus}" if src.bus is not None else ""
        raw.channels[canonical] = RawChannel(
            t, v, f"CAN {m.name}.{src.signal} (id 0x{m.frame_id:X}{', J1939 PGN match' if m.j1939 else ''}{bus}; "
                  f"{m.database_name})", discrete=sig.discrete, declared_unit=sig.unit)
    return raw


def _short_frames_text(short, frames: int, message, signal: str) -> str:
    """Words for the frames of ``message`` too short for ``signal`` (:class:`formats.can_log.ShortFrames`)."""
    lengths = "/".join(str(n) for n in sorted(short.lengths))
    every = "every one" if short.count == frames else f"{short.count}"
    return (f"{every} of the {frames} {message.name} frames (id 0x{message.frame_id:X}) carry {lengths} data bytes, "
            f"fewer than the {short.need_bytes} bytes signal {signal} needs (the database gives the message "
            f"{message.length} bytes): "
            "frames cut short by the logger, or a database for another version of the message")


def _same_pgn_note(messages, scan) -> str:
    """For extended-id messages the log lacks: the unknown ids of the log that differ only in priority
    or source address (the same J1939 PGN), which a database without J1939 marking does not match."""
    from formats.can_decode import j1939_pgn_key

    hits = []
    for m in messages:
        if not m.is_extended or m.j1939:
            continue
        hits += [st.label for st in scan.ids.values() if st.extended and st.message is None
                 and j1939_pgn_key(st.can_id) == j1939_pgn_key(m.frame_id)]
    if not hits:
        return ""
    return (f"; the log has {', '.join(sorted(set(hits))[:4])}, the same J1939 PGN from another source address or "
            "priority: mark the message J1939 in the database (BA_ \"VFrameFormat\" ... J1939PG) to match it whatever "
            "its source address, or correct its id")


# -- MCAP --------------------------------------------------------------------------------------
def _read_mcap(path: Path, config: SideslipConfig, sources: dict[str, ChannelSource], fail_fast=None) -> RawLog:
    from formats.mcap_log import scan_mcap_log

    wanted: dict[str, set[str]] = {}
    for src in sources.values():
        wanted.setdefault(src.topic, set()).add(src.field)
    scan = scan_mcap_log(path, wanted, time_source=config.mcap_time)
    if scan.messages == 0:
        raise LogError("the MCAP file holds no messages", path=path)
    raw = RawLog(kind="mcap", first_s=scan.first_s, last_s=scan.last_s, warnings=list(scan.warnings))
    raw.stats.update(format="mcap", reader="mcap StreamReader", messages=scan.messages, topics=len(scan.topics),
                     time_source=config.mcap_time)
    for canonical, src in sources.items():
        topic = scan.topics.get(src.topic)
        if topic is None:
            raw.missing[canonical] = f"topic {src.topic} is not in the log; nearest topics: {_nearest(src.topic, scan.topics)}"
            continue
        if topic.undecodable:
            raw.missing[canonical] = f"topic {src.topic} ({topic.schema}) cannot be decoded: {topic.undecodable}"
            continue
        t, v = scan.series(src.topic, src.field)
        err = scan.field_errors.get((src.topic, src.field))
        if t.size == 0:
            raw.missing[canonical] = f"topic {src.topic} has no messages"
            continue
        if config.mcap_time == "publish" and t.size > 1 and t.min() == t.max():
            raw.missing[canonical] = (f"topic {src.topic}: every one of its {t.size} messages has the publish time "
                                      f"{t[0] * 1e9:.0f} ns (its writer did not set it per message), and [mcap] time = \"publish\" "
                                      "puts them all at one instant: use the log time (remove that line)")
            continue
        failed = scan.field_failures.get((src.topic, src.field), 0)
        if not np.isfinite(v).any():
            why = f"field {src.field!r} {err}" if err else f"field {src.field!r} is never a number"
            raw.missing[canonical] = f"{src.topic}: {why}; nearest fields: {_nearest(src.field, topic.fields)}"
            continue
        if failed:
            raw.warnings.append(f"{canonical}: {failed} of the {t.size} messages on {src.topic} give no number for "
                                f"{src.field!r} (in the first, it {err}); those samples are dropped (does the "
                                "topic's message layout change within the file?)")
        check_clock(path, t, scan.first_s, f"{canonical} (MCAP topic {src.topic})", values=v)
        raw.channels[canonical] = RawChannel(t, v, f"MCAP {src.topic}:{src.field} ({topic.schema}, {topic.encoding})")
    return raw


# -- tables ------------------------------------------------------------------------------------
def _read_table(path: Path, config: SideslipConfig, sources: dict[str, ChannelSource], fail_fast=None) -> RawLog:
    from formats.table_log import read_table

    table = read_table(path, time_column=config.table_time_column, time_unit=config.table_time_unit,
                       config_path=config.path)
    t = table.time_s
    finite = t[np.isfinite(t)]
    if finite.size == 0:
        raise LogError(f"the table has no rows with a valid time (column {table.time_column!r})", path=path)
    mapped = [table.columns[s.column] for s in sources.values() if s.column in table.columns]
    check_clock(path, t, float(finite.min()), f"the time column {table.time_column!r}", locate=table.locate,
                values=np.column_stack(mapped) if mapped else None)
    raw = RawLog(kind="table", first_s=float(finite.min()), last_s=float(finite.max()), warnings=list(table.warnings))
    raw.stats.update(format=path.suffix.lstrip(".").lower(), reader="table", rows=table.rows,
                     time_column=table.time_column, time_unit=table.time_unit, columns=len(table.columns))
    for canonical, src in sources.items():
        if src.column not in table.columns:
            raw.missing[canonical] = f"column {src.column!r} is not in the table; nearest: {', '.join(table.nearest(src.column)) or 'none close'}"
            continue
        v = table.columns[src.column]
        if not np.isfinite(v).any():
            raw.missing[canonical] = f"column {src.column!r} holds no numbers"
            continue
        raw.channels[canonical] = RawChannel(t, v, f"column {src.column}", declared_unit=table.unit_of(src.column))
    return raw


_READERS = {"can": (_read_can, "signal"), "mcap": (_read_mcap, "topic"), "table": (_read_table, "column")}


def to_si(values: np.ndarray, source: ChannelSource, canonical: str, wheel_radius_m: float | None) -> np.ndarray:
    """Log units -> SI / ISO 8855: ``value * unit factor * scale``, sign flipped when ``invert``."""
    unit = UNITS[source.unit]
    out = np.asarray(values, dtype=np.float64) * (unit.factor * source.scale)
    if source.invert:
        out = -out
    if is_wheel_speed(canonical) and unit.dimension == SPEED:
        out = out / wheel_radius_m  # omega = v / R (rolling radius), rad/s
    return out


def drop_out_of_range(canonical: str, values_si: np.ndarray) -> tuple[np.ndarray, dict]:
    """Samples outside the channel's physical range (``filters.ranges``) become NaN, i.e. missing.

    Returns the values (a copy when any was dropped) and, when any was, what was dropped:
    ``{"samples", "of", "largest_abs", "low", "high", "unit"}`` (SI); else ``{}``. Alignment then
    treats them like any missing sample (see ``formats.align``), so they never reach the observers.
    """
    bad = outside_range(canonical, values_si)
    if not bad.any():
        return values_si, {}
    rng = physical_range(canonical)
    worst = float(np.max(np.abs(values_si[bad])))
    values = np.where(bad, np.nan, values_si)
    return values, {"samples": int(np.count_nonzero(bad)), "of": int(values_si.size), "largest_abs": worst,
                    "low": rng.low, "high": rng.high, "unit": rng.unit}


def shared_source_warnings(sources: dict[str, ChannelSource]) -> list[str]:
    """One warning per source that several canonical channels read (canonical -> ChannelSource): a
    line copied in [channels] and left unchanged gives, say, the trailer the tractor's gyro, which
    no check can see (the two then agree perfectly)."""
    by_source: dict[tuple[str, str], list[str]] = {}
    for canonical, src in sources.items():
        by_source.setdefault((src.kind, src.describe()), []).append(canonical)
    return [f"{', '.join(names)} read the same source ({where}): a line copied in [channels] of sideslip.toml "
            "and not changed? each needs its own sensor, or the observers take one reading for two"
            for (_kind, where), names in by_source.items() if len(names) > 1]


def _sniff(path: Path, kind: str) -> None:
    """Cheap checks that the file is what its name says, before any config-level complaint."""
    size = path.stat().st_size
    if size == 0:
        raise LogError("the file is empty", path=path)
    with open(path, "rb") as fh:
        head = fh.read(64)
    suffix = log_suffix(path)
    actual = signature_suffix(head)
    expected = ".gz" if is_compressed(path) else ".parquet" if suffix in PARQUET_SUFFIXES else suffix
    # a text log may begin with a signature's letters (a CSV column "LOGGER_TIME"): only a file with
    # control bytes in its first 64 is taken for the binary format (each signature has them there)
    binary = any(b < 9 or 13 < b < 32 or b > 126 for b in head)
    if actual is not None and actual != expected and binary:
        what = "gzip-compressed" if actual == ".gz" else f"a {actual} log"
        rename = ("add .gz after its format's suffix (a.csv.gz, a.blf.gz)" if actual == ".gz"
                  else f"rename it to end in {actual}")
        raise LogError(f"the file is {what} by its first bytes ({head[:4]!r}), not what its name says",
                       path=path, hint=f"{rename}, or check that the right file was copied")
    if kind == "mcap" and head[:5] != b"\x89MCAP":
        raise LogError(f"not an MCAP file: expected the magic bytes 0x89 'MCAP' at the start, found {head[:5]!r}",
                       path=path, hint="check the file; a ROS 1 .bag or a db3 bag needs converting to MCAP")
    if suffix == ".blf" and not is_compressed(path) and head[:4] != b"LOGG":
        raise LogError(f"not a BLF log: expected the signature 'LOGG' at the start, found {head[:4]!r}", path=path,
                       hint="check the file; rename it if it is another format")


def _raise_missing_required(path: Path, config: SideslipConfig, missing: dict[str, str], absent: list[str]) -> None:
    """MissingChannelError naming the first absent required channel, the config and the nearest names."""
    if not absent:
        return
    first = absent[0]
    others = "".join(f"; also missing {c!r}: {missing.get(c, 'not mapped in [channels]')}" for c in absent[1:])
    cfg = config.path if config.path is not None else "no sideslip.toml"
    raise MissingChannelError(
        f"required channel {first!r} not found: {missing.get(first, 'not mapped in [channels]')}{others}; config {cfg}",
        path=path, hint="map it in [channels] of sideslip.toml (see sideslip-cli inspect LOG)"
        + ("; unit 1's sensors may also be named yaw_rate, lat_accel, roll_rate" if first.startswith("tractor_") else ""))


# More grid samples than this per frame, message or row of the whole log means a damaged timestamp
# (one frame days away from the rest) or a wrong time unit, not a test log: a 1 Hz table on a
# 100 Hz grid has 100.
MAX_GRID_PER_RECORD = 1000


def _check_density(path: Path, raw: RawLog, rate: float) -> None:
    """LogError when the log's time span would give far more grid samples than it has records."""
    records = raw.stats.get("frames") or raw.stats.get("messages") or raw.stats.get("rows") or 0
    span = raw.last_s - raw.first_s
    if not (records and np.isfinite(span)) or span * rate <= MAX_GRID_PER_RECORD * max(records, 1000):
        return
    raise LogError(
        f"the log's timestamps span {span:.6g} s ({span / 86400:.3g} days, {span * rate:,.0f} samples at "
        f"{rate:g} Hz) but it holds {records} records: more than {MAX_GRID_PER_RECORD} grid samples each, "
        f"so a timestamp is damaged (or the time unit is wrong); first {raw.first_s:.6f} s, last {raw.last_s:.6f} s",
        path=path, hint="check the log's timestamps (sideslip-cli inspect LOG shows each id's span)")


def import_log(path: Path, config: SideslipConfig, *, rate_hz: float | None = None,
               wheel_radius_m: float | None = None, require_channels: bool = True) -> AlignedLog:
    """Read, decode, convert and align the configured channels of one log.

    Raises :class:`MissingChannelError` when a required channel does not resolve (unless
    ``require_channels`` is False, as for ``inspect``), :class:`ConfigError` for a linear
    wheel-speed unit without ``wheel_radius_m`` (m), :class:`LogError` for unreadable logs.
    """
    path = Path(path)
    if not path.is_file():
        raise LogError("log file not found", path=path)
    rate = float(rate_hz if rate_hz is not None else config.rate_hz)
    if not rate > 0:
        raise ConfigError(f"rate must be > 0 Hz, found {rate}", path=config.path)
    kind = log_kind(path)
    reader, source_kind = _READERS[kind]

    sources: dict[str, ChannelSource] = {}
    missing: dict[str, str] = {}
    for canonical, src in config.channels.items():
        if src.kind != kind:
            missing[canonical] = (f"its source ({src.kind}: {src.describe()}) cannot come from a {kind} log; "
                                  f"give a {source_kind} source for {path.name}")
            continue
        if is_wheel_speed(canonical) and UNITS[src.unit].dimension == SPEED:
            if (wheel_radius_m is None or not wheel_radius_m > 0) and not require_channels:
                missing[canonical] = (f"{src.describe()} is in {src.unit} (a linear speed): the rolling radius "
                                      "of vehicle.toml is needed to convert it to rad/s")
                continue
            if wheel_radius_m is None or not wheel_radius_m > 0:
                raise ConfigError(f"[channels] {canonical} is in {src.unit} (a linear speed) but no rolling radius "
                                  f"is known to turn it into rad/s", path=config.path,
                                  hint="set [tyre] rolling_radius in vehicle.toml or give the wheel speed in rad/s")
        sources[canonical] = src
    def check_required(found_missing: dict[str, str]) -> None:
        if require_channels:
            _raise_missing_required(path, config, {**missing, **found_missing},
                                    [c for c in REQUIRED_CHANNELS if c not in sources or c in found_missing])

    _sniff(path, kind)
    check_required({})
    raw = reader(path, config, sources, check_required)
    missing.update(raw.missing)
    for canonical in CANONICAL_CHANNELS:
        if canonical not in config.channels and canonical not in missing:
            missing[canonical] = "not mapped in [channels]"

    _check_density(path, raw, rate)
    try:
        grid = make_grid(raw.first_s, raw.last_s, rate)
    except GridTooLongError as exc:
        raise LogError(
            f"the log's timestamps span {exc.span_s:.4g} s ({exc.span_s / 86400:.3g} days), more than "
            f"{MAX_GRID_SAMPLES:,} samples at {rate:g} Hz",
            path=path, hint="check the time unit (e.g. [table] time_unit = \"ns\" for nanosecond stamps)",
        ) from None
    channels: dict[str, np.ndarray] = {}
    resolution: dict[str, str] = {}
    infos: dict[str, AlignInfo] = {}
    out_of_range: dict[str, dict] = {}
    warnings = list(raw.warnings)
    for canonical in list(raw.channels):
        rc = raw.channels.pop(canonical)  # free each channel's raw samples once aligned
        src = sources[canonical]
        values = to_si(rc.values, src, canonical, wheel_radius_m)
        contradiction = unit_contradiction(rc.declared_unit, src.unit, canonical)
        if contradiction is not None:
            warnings.append(contradiction)
        values, dropped = drop_out_of_range(canonical, values)
        if dropped:
            out_of_range[canonical] = dropped
        aligned, info = align_series(rc.time_s - raw.first_s, values, grid, rate, discrete=rc.discrete,
                                     max_gap_s=config.max_gap_s)
        channels[canonical] = aligned
        infos[canonical] = info
        conversion = f"{src.unit}" + (f" x {src.scale:g}" if src.scale != 1 else "") + (", inverted" if src.invert else "")
        if is_wheel_speed(canonical) and UNITS[src.unit].dimension == SPEED:
            conversion += f", / {wheel_radius_m:g} m rolling radius"
        resolution[canonical] = f"{rc.where} [{conversion} -> {canonical_unit(canonical)}; {info.method}]"
        if info.gaps:
            longest = max(info.gaps, key=lambda g: g[1] - g[0])
            warnings.append(f"{canonical}: {len(info.gaps)} gap(s) longer than {info.gap_limit_s:.3g} s "
                            f"(longest {longest[1] - longest[0]:.3g} s from t = {longest[0]:.3f} s); NaN there")
        if info.unsorted:
            warnings.append(f"{canonical}: {info.unsorted} timestamps out of order; samples were sorted by time")
        if info.conflicting:
            warnings.append(f"{canonical}: {info.conflicting} timestamps carry samples with different values "
                            f"(up to {info.conflict_max:.4g} {canonical_unit(canonical)} apart); the first in "
                            f"the file was kept at each, not an average")
        if info.samples and np.isnan(aligned).all():
            warnings.append(f"{canonical}: no aligned sample (its {info.samples} samples fall outside the grid)")

    if require_channels:
        _raise_missing_required(path, config, missing, [c for c in REQUIRED_CHANNELS if c not in channels])
    warnings.extend(shared_source_warnings({c: sources[c] for c in channels}))
    for canonical in channels:
        missing.pop(canonical, None)
    for canonical in config.channels:  # mapped in [channels], optional, and not found: say so once
        if canonical in missing and canonical not in REQUIRED_CHANNELS:
            warnings.append(f"optional channel {canonical} not used: {missing[canonical]}")

    start_unix_s = log_start_unix_s(path, kind, raw.first_s, config)
    stats = dict(raw.stats)
    stats.update(kind=kind, rate_hz=rate, samples=int(grid.size), duration_s=float(grid[-1]) if grid.size else 0.0,
                 first_timestamp_s=raw.first_s, last_timestamp_s=raw.last_s,
                 time_base="s from the first timestamp in the log",
                 channels={c: {"samples": i.samples, "median_period_s": i.median_period_s, "method": i.method,
                               "gap_limit_s": i.gap_limit_s, "gaps": len(i.gaps), "duplicates": i.duplicates,
                               "conflicting_duplicates": i.conflicting, "unsorted": i.unsorted,
                               "nan_dropped": i.nan_dropped,
                               "out_of_range": out_of_range.get(c, {}).get("samples", 0)} for c, i in infos.items()},
                 out_of_range=out_of_range)
    return AlignedLog(
        path=path,
        time_s=grid,
        start_time_unix_s=start_unix_s,
        channels=channels,
        resolution=resolution,
        missing={**{c: missing[c] for c in CANONICAL_CHANNELS if c in missing},
                 **{c: why for c, why in missing.items() if c not in CANONICAL_CHANNELS}},
        warnings=warnings,
        stats=stats,
    )
