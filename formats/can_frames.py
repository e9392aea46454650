"""CAN frames from any log python-can reads, as columnar chunks (numpy arrays, not objects).

:func:`open_frames` picks the reader from the file name: BLF (plain or ``.blf.gz``) through the
streaming parser of :mod:`formats.blf`, every other format (``.asc``, ``.log`` candump, ``.trc``,
``.csv``, ``.mf4``, and their ``.gz`` variants where python-can supports them) through python-can's
own reader, whose Message objects are packed into the same chunks. Memory stays bounded: a chunk
holds at most ``chunk_frames`` frames.
"""

from __future__ import annotations

import gc
import gzip
import io
import locale
import logging
import math
import re
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from filters.errors import LogError

from formats.config import asc_tzinfo
from formats.suffixes import CAN_SUFFIXES, is_compressed, log_suffix  # noqa: F401 (re-exported)

DEFAULT_CHUNK_FRAMES = 262_144


@dataclass
class FrameChunk:
    """``n`` frames in file order. ``data`` (n, width) uint8 is zero-padded beyond ``length``."""

    time_s: np.ndarray        # (n,) float64, the log's own timestamps (s)
    can_id: np.ndarray        # (n,) uint32, 11- or 29-bit identifier
    extended: np.ndarray      # (n,) bool
    length: np.ndarray        # (n,) int16, payload bytes
    data: np.ndarray          # (n, width) uint8
    fd: np.ndarray            # (n,) bool
    remote: np.ndarray        # (n,) bool
    error: np.ndarray         # (n,) bool, error frames (no id/data to decode)
    channel: np.ndarray       # (n,) int16, bus channel as the log states it (-1 unknown)

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    def take(self, index) -> "FrameChunk":
        return FrameChunk(*(getattr(self, f)[index] for f in (
            "time_s", "can_id", "extended", "length", "data", "fd", "remote", "error", "channel")))


@dataclass
class FrameSource:
    """An open CAN log: iterate :meth:`chunks`; ``warnings`` fills while reading."""

    path: Path
    format: str
    reader: str
    warnings: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    _chunks: Iterator[FrameChunk] | None = None

    def chunks(self) -> Iterator[FrameChunk]:
        if self._chunks is None:
            return iter(())
        return self._chunks


PYTHON_CAN_CSV_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"


def is_python_can_csv(path: Path) -> bool:
    """True if ``path`` is a python-can CSV CAN log (by its header), not a table of channels."""
    try:
        with open(path, "r", encoding="utf-8", errors="replace", newline="") as fh:
            first = fh.readline().strip().lstrip("\ufeff")
    except OSError:
        return False
    return first.replace(" ", "").lower().startswith(PYTHON_CAN_CSV_HEADER)


def chunk_from_messages(messages: list, width: int | None = None, channel_of=None) -> FrameChunk:
    """Pack python-can Message objects into a :class:`FrameChunk`.

    ``channel_of``: python-can channel -> bus number (default :func:`_channel_int`; a reader's
    :class:`BusNumbers`, so that two interface names never share one number)."""
    channel_of = _channel_int if channel_of is None else channel_of
    n = len(messages)
    lengths = np.fromiter((len(m.data) if m.data is not None else 0 for m in messages), np.int16, n)
    if width is None:
        width = 8 if n == 0 or int(lengths.max(initial=0)) <= 8 else 64
    buf = b"".join(bytes(m.data or b"")[:width].ljust(width, b"\0") for m in messages)
    data = np.frombuffer(buf, np.uint8).reshape(n, width) if n else np.zeros((0, width), np.uint8)
    channel = np.fromiter((channel_of(m.channel) for m in messages), np.int16, n)
    return FrameChunk(
        time_s=np.fromiter((m.timestamp for m in messages), np.float64, n),
        can_id=np.fromiter((m.arbitration_id for m in messages), np.uint32, n),
        extended=np.fromiter((m.is_extended_id for m in messages), bool, n),
        length=np.minimum(lengths, width).astype(np.int16),
        data=data,
        fd=np.fromiter((m.is_fd for m in messages), bool, n),
        remote=np.fromiter((m.is_remote_frame for m in messages), bool, n),
        error=np.fromiter((m.is_error_frame for m in messages), bool, n),
        channel=channel,
    )


MAX_CAN_ID = 0x1FFFFFFF
_INT16 = (-(1 << 15), (1 << 15) - 1)


def sane_messages(messages: list) -> tuple[list, int]:
    """The messages a damaged text line cannot have produced, and how many others were dropped.

    A text reader turns a damaged line into whatever it parses to: an identifier beyond 29 bits
    (a hex digit too many) or a timestamp that is not a finite number is no frame of the bus.
    """
    kept = [m for m in messages
            if isinstance(m.arbitration_id, int) and 0 <= m.arbitration_id <= MAX_CAN_ID
            and isinstance(m.timestamp, (int, float)) and math.isfinite(m.timestamp)]
    return kept, len(messages) - len(kept)


def _channel_int(channel) -> int:
    if isinstance(channel, str):
        digits = "".join(ch for ch in channel if ch.isdigit())
        channel = int(digits) if digits else -1
    if isinstance(channel, int) and _INT16[0] <= channel <= _INT16[1]:
        return channel
    return -1  # unknown (or a damaged number no bus channel has)


RENUMBERED_FROM = 100


class BusNumbers:
    """Bus numbers for the channels of one log, as python-can gives them (an int, or an interface
    name such as candump's ``can0``).

    A name's number is its digits (``can1`` -> 1, as inspect shows it and ``bus = N`` takes it), but
    two names never share one: ``can0`` and ``vcan0`` (or ``slcan0``) are two buses, and merged as one
    their frames of one id would interleave without the warning that a merge of two buses gets. The
    later name gets the lowest free number from ``RENUMBERED_FROM`` on (above the digits interface
    names have), and :attr:`renumbered` says so.
    """

    def __init__(self):
        self._by_name: dict[str, int] = {}
        self._used: set[int] = set()
        self.renumbered: dict[str, int] = {}    # interface name -> the number it got instead of its digits

    def __call__(self, channel) -> int:
        if not isinstance(channel, str):
            number = _channel_int(channel)
            self._used.add(number)
            return number
        number = self._by_name.get(channel)
        if number is not None:
            return number
        number = _channel_int(channel)
        if number != -1 and number in self._by_name.values():
            number = next(i for i in range(RENUMBERED_FROM, _INT16[1]) if i not in self._used)
            self.renumbered[channel] = number
        self._by_name[channel] = number
        self._used.add(number)
        return number

    def warning(self, path: Path) -> str | None:
        if not self.renumbered:
            return None
        names = {v: k for k, v in self._by_name.items()}
        parts = [f"{name} is bus {number} (its digits are those of {names.get(_channel_int(name), '?')})"
                 for name, number in self.renumbered.items()]
        return (f"{path.name}: two interfaces end in the same number, so they are told apart: "
                f"{'; '.join(parts)} (use bus = N to take one)")


TEXT_CAN_SUFFIXES = (".asc", ".log", ".trc", ".csv")

# What a text log whose first frame python-can cannot parse should look like
TEXT_FORMAT_HINTS = {
    ".log": ("a .log is read as a candump log file (candump -l / -L): lines like "
             "'(1718530200.000000) can0 601#6A22EDFF'; candump's screen output ('can0  601   [8]  6A 22 ...') "
             "is not one: record with candump -l, or check that the file is not truncated"),
    ".trc": ("a .trc is read as a PEAK trace (PCAN-View, versions 1.0 to 2.1; 1.1 and later need their "
             ";$STARTTIME line): check the header and that the file is not truncated"),
}


def _python_can_reader(path: Path, warnings: list[str] | None = None):
    """python-can's reader for ``path``; a text log whose last line is cut is read without that line
    (a warning, with the line number, goes to ``warnings``; see :mod:`formats.text_tail`)."""
    import can

    suffix = log_suffix(path)
    readers = {".asc": can.ASCReader, ".log": can.CanutilsLogReader, ".trc": can.TRCReader,
               ".csv": can.CSVReader, ".blf": can.BLFReader}
    if suffix == ".mf4":
        try:
            import asammdf  # noqa: F401  (MF4Reader needs it)
        except ImportError:
            raise LogError("MF4 logs need the optional asammdf package", path=path,
                           hint="pip install 'sideslip-cli[mf4]'") from None
        if is_compressed(path):
            raise LogError("compressed MF4 (.mf4.gz) is not supported", path=path, hint="gunzip it first")
        reader = can.MF4Reader.__new__(can.MF4Reader)
        try:
            reader.__init__(str(path))
        except BaseException as exc:
            # python-can and asammdf each opened the file before asammdf failed on it: close both
            # now (else they wait for the garbage collector, with a ResourceWarning)
            handle = getattr(reader, "file", None)
            if handle is not None:
                handle.close()
            _close_files_in_traceback(exc, path)
            raise
        return reader
    cls = readers.get(suffix)
    if cls is None:
        raise LogError(f"not a CAN log format python-can reads (suffix {suffix or 'none'!r})", path=path,
                       hint=f"expected one of {', '.join(CAN_SUFFIXES)} (optionally .gz)")
    # ASC: absolute times (the header's "date" plus the offsets), so start_time_unix_s is known
    kwargs = {"relative_timestamp": False} if suffix == ".asc" else {}
    head = asc_head(path) if suffix in (".asc", ".log") else ""
    deltas = asc_timestamps_relative(head) if suffix == ".asc" else False
    lines = None
    if suffix == ".asc" and asc_unpadded_milliseconds(head):
        lines = (lambda stream: AscDeltaLines(AscDateLines(stream))) if deltas else AscDateLines  # noqa: E731
    elif deltas:
        lines = AscDeltaLines
    elif suffix == ".log":
        bare = candump_without_interface(head)
        lines = lambda stream: CandumpLines(stream, add_interface=bare)  # noqa: E731
    if suffix == ".asc":
        unreadable = asc_unreadable_date(head)
        if unreadable is not None:  # python-can would refuse the whole log; its times are still good
            kwargs = {"relative_timestamp": True}
            if warnings is not None:
                warnings.append(f"{path.name}: the date {unreadable!r} of its header is in no format python-can "
                                "reads (English or German month names, 24-hour or am/pm clock); times are read "
                                "from the log's start and its start date and time are unknown")
    if is_compressed(path):
        binary = suffix == ".blf"
        stream = gzip.open(path, "rb" if binary else "rt")
        return cls(lines(stream) if lines else stream, **kwargs)
    if suffix in TEXT_CAN_SUFFIXES:
        from formats.text_tail import find_cut_last_line, missing_asc_end, open_text_prefix

        cut = find_cut_last_line(path)
        if cut is not None and _is_complete_frame_line(cls, path, suffix, CandumpLines.line(cut.text) if
                                                       suffix == ".log" else cut.text, kwargs):
            cut = None  # only the final line end is missing: the record itself is whole
        if cut is not None:
            if warnings is not None:
                warnings.append(cut.warning(path))
            # the encoding python-can itself opens text logs with
            stream = open_text_prefix(path, cut.offset, encoding=locale.getpreferredencoding(False))
            return cls(lines(stream) if lines else stream, **kwargs)
        if suffix == ".asc" and warnings is not None and missing_asc_end(path):
            warnings.append(f"{path.name}: no 'End TriggerBlock' line at the end: the log may stop early "
                            "(the logger stopped without closing it, or the file was cut at a line end)")
    if lines:
        return cls(lines(open(path, "r", encoding=locale.getpreferredencoding(False))), **kwargs)
    return cls(str(path), **kwargs)


_ASC_RELATIVE = re.compile(r"^\s*base\s+(?:hex|dec)\s+timestamps\s+relative\b", re.IGNORECASE | re.MULTILINE)
_LEADING_TIME = re.compile(r"^(\s*)(\d+\.\d+)(?=\s)")


def asc_head(path: Path, limit: int = 1 << 16) -> str:
    """The first ``limit`` characters of an ASC log (gzip or not), where its header lines are; "" when
    it cannot be read (the reader then says why)."""
    opener = gzip.open if is_compressed(path) else open
    try:
        with opener(path, "rt", encoding="utf-8", errors="replace") as fh:
            return fh.read(limit)
    except (OSError, EOFError):
        return ""


def asc_timestamps_relative(head: str) -> bool:
    """True if an ASC log's header (:func:`asc_head`) says ``timestamps relative``: each line's time is
    the interval since the line before (Vector's alternative to ``absolute``), which python-can reads
    as absolute."""
    return _ASC_RELATIVE.search(head) is not None


_ASC_DATES = (re.compile(r"^\s*date\s+\w+\s+(?P<datetime_string>.+)$", re.IGNORECASE | re.MULTILINE),
              re.compile(r"^\s*begin\s+triggerblock\s+\w+\s+(?P<datetime_string>.+)$", re.IGNORECASE | re.MULTILINE))


def asc_unreadable_date(head: str) -> str | None:
    """The ``date`` or ``Begin Triggerblock`` date of an ASC header (:func:`asc_head`) that python-can
    cannot parse (it raises on it and reads no frame), or None. Vector's loggers write the logging
    PC's locale: ``Di Jun 16 09:30:00.000 vorm. 2026`` is not one of python-can's formats."""
    import can

    for pattern in _ASC_DATES:
        match = pattern.search(head)
        if match is None:
            continue
        text = match.group("datetime_string").strip()
        try:
            can.ASCReader._datetime_to_timestamp(text)
        except ValueError:
            return text
    return None


_CANDUMP_NO_INTERFACE = re.compile(r"^\s*\(\s*[\d.]+\s*\)\s+[0-9A-Fa-f]+#\S*(\s+[RrTt])?\s*$")


def candump_without_interface(head: str) -> bool:
    """True if the first line of a candump log (:func:`asc_head`) has no interface name: ``(t) 123#...``
    (``candump -l`` writes ``(t) can0 123#...``, and python-can's reader needs the name)."""
    for line in head.splitlines():
        if line.strip():
            return _CANDUMP_NO_INTERFACE.match(line) is not None
    return False


CAN_ERR_FLAG = 0x20000000       # SocketCAN: the id of an error frame carries this bit (linux/can.h)
CAN_ERR_BUSERROR = 0x00000080   # the one error class python-can's candump reader takes for an error frame
_ERROR_ID_DIGITS = frozenset("2367abefABEF")   # first of 8 hex digits with the CAN_ERR_FLAG bit set


class CandumpLines:
    """The lines of a candump log as python-can's reader needs them.

    * An error frame's id is ``CAN_ERR_FLAG`` | its error classes (``20000004``: controller problems,
      ``20000040``: bus off). python-can takes only ids with the bus-error class for error frames and
      reads the others as data frames of id ``class & 0x1FFFFFFF`` (``0x00000004``, which a J1939
      database matches as PGN 0, TSC1): the bus-error bit is added, so every one is an error frame.
    * A line without an interface name (``(t) 123#...``; ``candump -l`` writes ``(t) can0 123#...``)
      is given the name ``-`` (no bus number: inspect shows no channel).
    """

    def __init__(self, stream, *, add_interface: bool = False):
        self._stream = stream
        self._add_interface = add_interface

    @staticmethod
    def line(text: str, add_interface: bool = True) -> str:
        if add_interface and _CANDUMP_NO_INTERFACE.match(text) is not None:
            stamp_end = text.index(")") + 1
            text = f"{text[:stamp_end]} -{text[stamp_end:]}"
        hash_at = text.find("#")
        if hash_at >= 8 and text[hash_at - 8] in _ERROR_ID_DIGITS and text[hash_at - 9:hash_at - 8].isspace():
            try:
                can_id = int(text[hash_at - 8:hash_at], 16)
            except ValueError:
                return text
            if can_id & CAN_ERR_FLAG and not can_id & CAN_ERR_BUSERROR:
                text = f"{text[:hash_at - 8]}{can_id | CAN_ERR_BUSERROR:08X}{text[hash_at:]}"
        return text

    def __iter__(self):
        return self

    def __next__(self) -> str:
        return self.line(next(self._stream), self._add_interface)

    def close(self) -> None:
        self._stream.close()


# python-can's ASCWriter (4.x) writes the milliseconds of its date lines without leading zeros
# ("Begin Triggerblock Tue Nov 14 22:13:20.1 2023" for 20.001 s), and its reader takes ".1" for
# 0.1 s. Vector writes three digits; one or two can only be python-can's milliseconds.
_ASC_UNPADDED_MS = re.compile(r"^(\s*(?:date|begin\s+triggerblock)\s.*?\d\d:\d\d:\d\d\.)(\d{1,2})(?=\s)",
                              re.IGNORECASE | re.MULTILINE)


def asc_unpadded_milliseconds(head: str) -> bool:
    """True if an ASC header (:func:`asc_head`) has a date whose fraction of a second has one or two
    digits: python-can's ASCWriter's milliseconds without their leading zeros."""
    return _ASC_UNPADDED_MS.search(head) is not None


class AscDateLines:
    """The lines of an ASC log python-can wrote, its date lines' milliseconds given their leading
    zeros (``20.1`` -> ``20.001``), so the log's start is not up to 99 ms late."""

    def __init__(self, stream):
        self._stream = stream

    def __iter__(self):
        return self

    def __next__(self) -> str:
        line = next(self._stream)
        if line[:1] in "dDbB \t":
            line = _ASC_UNPADDED_MS.sub(lambda m: m.group(1) + m.group(2).zfill(3), line, count=1)
        return line

    def close(self) -> None:
        self._stream.close()


class AscDeltaLines:
    """The lines of an ASC log written with ``timestamps relative``, each event's time replaced by the
    running sum of the intervals (every timed line counts: frames, error frames, statistics, comments
    with a time), so python-can's reader sees the ``absolute`` form it parses."""

    def __init__(self, stream):
        self._stream = stream
        self._elapsed_s = 0.0

    def __iter__(self):
        return self

    def __next__(self) -> str:
        line = next(self._stream)
        match = _LEADING_TIME.match(line)
        if match is None:
            if line.lstrip()[:18].lower() == "begin triggerblock":
                self._elapsed_s = 0.0  # a new block: python-can adds its date; its times count from it
            return line
        self._elapsed_s += float(match.group(2))
        return f"{match.group(1)}{self._elapsed_s:.9f}{line[match.end():]}"

    def close(self) -> None:
        self._stream.close()


def asc_zone_shift_s(local_unix_s: float, zone: str) -> float:
    """Seconds to add to an ASC log's absolute times to read its ``date`` line in ``zone``.

    An ASC header's date has no time zone: Vector's loggers write the logging PC's wall clock, and
    python-can reads it as the local time of the machine doing the reading. ``local_unix_s`` is a
    time python-can gave (the log's first timestamp); ``zone`` is sideslip.toml's ``[asc] time_zone``:
    "local" (no shift), "UTC" or an IANA name. The shift is that of the first timestamp: a log
    that spans a daylight-saving change keeps one offset throughout, as its date line does.
    """
    from datetime import datetime

    tz = asc_tzinfo(zone)
    if tz is None or not math.isfinite(local_unix_s):
        return 0.0
    wall_clock = datetime.fromtimestamp(local_unix_s)      # naive: the date line as python-can parsed it
    return wall_clock.replace(tzinfo=tz).timestamp() - local_unix_s


# python-can's TRCWriter states the zone of the $STARTTIME it writes (UTC) in its header comment:
# ";   Start time: 2023-11-14 22:13:20.001000+00:00". PCAN-View writes ";   Start time: 18.12.2021
# 14:28:07.062.0", the logging PC's wall clock, with no zone.
_TRC_START_WITH_OFFSET = re.compile(r"^;\s*Start time:\s*\d{4}-\d\d-\d\d[ T][\d:.]+(?:[+-]\d\d:\d\d|Z)\s*$",
                                    re.IGNORECASE | re.MULTILINE)


def trc_head(path: Path, limit: int = 1 << 14) -> str:
    """The first ``limit`` characters of a TRC log (gzip or not), where its header is; "" if unreadable."""
    return asc_head(path, limit)


def trc_zone_shift_s(utc_read_s: float, zone: str, head: str) -> float:
    """Seconds to add to a PEAK TRC log's absolute times to read its ``$STARTTIME`` in ``zone``.

    ``$STARTTIME`` (days since 1899-12-30) has no zone: PCAN-View writes the logging PC's wall
    clock, and python-can reads it as UTC (``utc_read_s``, a time python-can gave). ``zone`` is
    sideslip.toml's ``[trc] time_zone``: "local" (the reading machine's), "UTC" or an IANA name.
    A header (:func:`trc_head`) whose ``Start time:`` comment states a UTC offset (python-can's own
    TRCWriter, which writes $STARTTIME in UTC) needs no shift, whatever ``zone`` says.
    """
    from datetime import datetime, timezone

    if not math.isfinite(utc_read_s) or _TRC_START_WITH_OFFSET.search(head):
        return 0.0
    wall_clock = datetime.fromtimestamp(utc_read_s, tz=timezone.utc).replace(tzinfo=None)
    tz = asc_tzinfo(zone)
    if tz is None:
        return wall_clock.timestamp() - utc_read_s          # naive: the reading machine's local time
    return wall_clock.replace(tzinfo=tz).timestamp() - utc_read_s


_HEX = set("0123456789abcdefABCDEF")


def _is_complete_frame_line(cls, path: Path, suffix: str, line: str, kwargs: dict) -> bool:
    """True if ``line`` (a text log's last line, without its line end) is a whole frame record.

    The line is read alone by python-can's reader, after the file's header lines: whole means one
    frame comes out and it is a remote or error frame, or carries as many data bytes as its DLC
    says with the last not cut to a single hex digit. An ASC ``End TriggerBlock`` is whole too.
    A cut at a byte boundary of a candump line (which has no DLC) cannot be told from a short frame.
    """
    import io
    import logging

    if suffix == ".asc" and line.strip().lower().startswith("end triggerblock"):
        return True
    header = header_lines(path, suffix)
    if header is None:
        return False
    can_logger = logging.getLogger("can")
    level = can_logger.level
    can_logger.setLevel(logging.ERROR)  # the reader's own "failed to parse" notes: the answer is here
    try:
        messages = list(cls(io.StringIO("".join(header) + line + "\n"), **kwargs))
    except Exception:  # noqa: BLE001 - python-can raises whatever its parser hits on a cut line
        return False
    finally:
        can_logger.setLevel(level)
    if len(messages) != 1:
        return False
    msg = messages[0]
    if msg.is_remote_frame or msg.is_error_frame:
        return True
    last = line.split()[-1] if line.split() else ""
    return len(msg.data) == msg.dlc and not (len(last) == 1 and last in _HEX)


def header_lines(path: Path, suffix: str, limit: int = 1 << 16) -> list[str] | None:
    """The lines before a text CAN log's first frame that its reader needs (None if none is found)."""
    with open(path, "r", encoding="utf-8", errors="replace", newline="") as fh:
        head = fh.read(limit).splitlines(keepends=True)
    if suffix == ".log":
        return []
    if suffix == ".csv":
        return head[:1]
    out = []
    for line in head:
        text = line.strip()
        if suffix == ".trc" and not text.startswith(";"):
            return out
        if suffix == ".asc" and text[:1].isdigit():
            return out
        out.append(line)
    return None


@contextmanager
def _quiet_readers():
    """While a third-party reader runs: its own log output and asammdf's failed-destructor noise
    stay off stderr (asammdf prints its errors with tracebacks through its own handler, python-can
    logs parse notes). What went wrong reaches the user as our one warning or error instead."""
    loggers = [logging.getLogger(name) for name in ("can", "asammdf")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    previous_hook = sys.unraisablehook

    def hook(unraisable):
        if not getattr(unraisable.object, "__module__", "").startswith("asammdf"):
            previous_hook(unraisable)

    sys.unraisablehook = hook
    state = {"failed": False}
    try:
        yield state
    finally:
        if state["failed"]:
            gc.collect()  # a half-built reader of a damaged file is finalised here, while the hook is on
        sys.unraisablehook = previous_hook
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _close_files_in_traceback(exc: BaseException, path: Path) -> None:
    """Close the open binary files on ``path`` held by the frames an exception unwound through, and
    delete asammdf's working copy of it.

    asammdf copies an unfinalised MF4 (as CANedge loggers write them) to the temporary folder as
    ``<12 hex digits>_<name>`` and deletes the copy when the file is closed; when reading the copy
    fails, nothing closes it and the copy stays behind, one per broken log.
    """
    name = str(path)
    tb = exc.__traceback__
    while tb is not None:
        for value in tb.tb_frame.f_locals.values():
            if isinstance(value, io.BufferedReader) and not value.closed and str(getattr(value, "name", "")) == name:
                value.close()
            copy = getattr(value, "name", None) if getattr(value, "_delete_on_close", False) is True else None
            if (isinstance(copy, Path) and copy.name.endswith(f"_{path.name}") and copy.resolve() != path.resolve()
                    and copy.parent.resolve() != path.parent.resolve()):
                copy.unlink(missing_ok=True)
        tb = tb.tb_next


def _next_batch(iterator, size: int, finalise: bool) -> tuple[list, str | None, bool]:
    """Up to ``size`` messages; (messages, what stopped the reader or None, reader exhausted).

    ``finalise``: collect garbage after a failure (asammdf leaves half-built objects behind)."""
    batch: list = []
    with _quiet_readers() as state:
        try:
            for _ in range(size):
                batch.append(next(iterator))
        except StopIteration:
            return batch, None, True
        except Exception as exc:  # noqa: BLE001 - damage in the middle of the file: keep what was read
            state["failed"] = finalise
            return batch, f"{type(exc).__name__}: {exc}", True
    return batch, None, False


def _iter_python_can(path: Path, source: FrameSource, chunk_frames: int) -> Iterator[FrameChunk]:
    failure = None
    with _quiet_readers() as state:
        try:
            reader = _python_can_reader(path, source.warnings)
            iterator = iter(reader)
        except LogError:
            raise
        except Exception as exc:  # noqa: BLE001 - python-can raises whatever its parser hits on a non-log
            state["failed"] = log_suffix(path) == ".mf4"  # asammdf leaves objects to finalise
            failure = f"{type(exc).__name__}: {exc}"
    if failure is not None:  # raised here, not in the except: the reader's traceback is not kept alive
        raise LogError(f"cannot open as a {log_suffix(path)} CAN log ({failure})",
                       path=path, hint="check that the file is a complete log of that format")
    count = insane = 0
    buses = BusNumbers()
    try:
        while True:
            batch, failure, done = _next_batch(iterator, chunk_frames, log_suffix(path) == ".mf4")
            if failure is not None and count + len(batch) == 0:
                raise LogError(f"not a readable {log_suffix(path)} CAN log ({failure})", path=path,
                               hint=TEXT_FORMAT_HINTS.get(log_suffix(path),
                                                          "check the file format and that it is not truncated"))
            if failure is not None:
                source.warnings.append(f"{path.name}: reading stopped after {count + len(batch)} frames "
                                       f"({failure}); the rest of the file is ignored")
            batch, dropped = sane_messages(batch)
            insane += dropped
            if batch:
                count += len(batch)
                yield chunk_from_messages(batch, channel_of=buses)
            if done:
                break
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            with _quiet_readers():
                try:
                    stop()
                except Exception:  # noqa: BLE001 - closing a half-read file must not mask the real error
                    pass
    source.stats["frames_read"] = count
    renumbered = buses.warning(path)
    if renumbered is not None:
        source.warnings.append(renumbered)
    if insane:
        source.warnings.append(f"{path.name}: {insane} frames with an identifier beyond 29 bits or a timestamp that "
                               "is not a number were skipped (damaged lines)")


def open_frames(path: Path, *, chunk_frames: int = DEFAULT_CHUNK_FRAMES, fast_blf: bool = True) -> FrameSource:
    """Open a CAN log for chunked reading (raises :class:`LogError` for a missing or unknown file)."""
    path = Path(path)
    if not path.is_file():
        raise LogError("log file not found", path=path)
    suffix = log_suffix(path)
    if suffix not in CAN_SUFFIXES:
        raise LogError(f"not a CAN log (suffix {suffix or 'none'!r})", path=path,
                       hint=f"expected one of {', '.join(CAN_SUFFIXES)}, optionally gzip-compressed (.gz)")
    if suffix == ".blf" and fast_blf:
        from formats.blf import BLFFrameReader

        reader = BLFFrameReader(path, chunk_frames=chunk_frames)
        source = FrameSource(path=path, format="blf", reader="sideslip BLF parser", warnings=reader.warnings,
                             stats=reader.stats)
        source._chunks = reader.chunks()
        return source
    source = FrameSource(path=path, format=suffix.lstrip("."), reader=f"python-can {suffix} reader")
    source._chunks = _iter_python_can(path, source, chunk_frames)
    return source
