"""MCAP logs: a channel is a topic plus a dotted field path into the decoded message.

The file is always read linearly with the mcap ``StreamReader`` (so an unindexed file reads
like any other, and a truncated or damaged one is read up to the damage, with a warning).
Messages are decoded by message encoding: ``json`` with the standard library, ``cdr`` (ROS 2,
via mcap-ros2-support) and ``protobuf`` (via mcap-protobuf-support). A topic whose schema
cannot be decoded is reported for that topic (``undecodable``) and never stops the others.
Times are the MCAP log time by default (``[mcap] time = "publish"`` for the publish time), s.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from filters.errors import LogError, TruncatedLogError


@dataclass
class TopicStats:
    topic: str
    schema: str | None
    encoding: str
    count: int = 0
    first_s: float = float("inf")
    last_s: float = float("-inf")
    undecodable: str | None = None     # why this topic cannot be decoded
    fields: list[str] = field(default_factory=list)  # numeric dotted paths of the first message
    max_gap_s: float = 0.0
    max_gap_at_s: float = float("nan")
    last_seen: float = float("nan")
    decode_failures: int = 0          # messages whose bytes the topic's decoder rejects (skipped)
    decode_error: str | None = None   # the first such rejection

    @property
    def rate_hz(self) -> float:
        span = self.last_s - self.first_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else float("nan")


@dataclass
class McapScan:
    path: Path
    messages: int = 0
    first_s: float = float("inf")
    last_s: float = float("-inf")
    topics: dict[str, TopicStats] = field(default_factory=dict)
    samples: dict[tuple[str, str], tuple[list, list]] = field(default_factory=dict)
    field_errors: dict[tuple[str, str], str] = field(default_factory=dict)   # the first failure, in words
    field_failures: dict[tuple[str, str], int] = field(default_factory=dict)  # messages where the field failed
    warnings: list[str] = field(default_factory=list)
    profile: str = ""
    library: str = ""

    def series(self, topic: str, path: str) -> tuple[np.ndarray, np.ndarray]:
        times, values = self.samples.get((topic, path), ([], []))
        return np.asarray(times, dtype=np.float64), np.asarray(values, dtype=np.float64)

    def field_names(self) -> list[str]:
        return [f"{t.topic}:{f}" for t in self.topics.values() for f in t.fields]


def _decoder_factories() -> list:
    factories = []
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        factories.append(Ros2DecoderFactory())
    except ImportError:  # optional at run time; then cdr topics are reported undecodable
        pass
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

        factories.append(ProtobufDecoderFactory())
    except ImportError:
        pass
    return factories


def _json_decoder(data: bytes) -> Any:
    return json.loads(data)


def make_decoder(message_encoding: str, schema, factories) -> Callable[[bytes], Any]:
    """A callable bytes -> decoded message; raises ``LookupError``/``ValueError`` with the reason."""
    if message_encoding == "json":
        return _json_decoder
    errors = []
    for factory in factories:
        try:
            sink = io.StringIO()  # mcap-ros2's schema parser prints its errors; they go into the reason
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                decoder = factory.decoder_for(message_encoding, schema)
        except Exception as exc:  # a broken schema text: the factory's parser raises its own errors
            errors.append(f"{type(exc).__name__}: {str(exc).strip() or 'no detail'}")
            continue
        if decoder is not None:
            return decoder
    if errors:
        raise ValueError(f"schema {getattr(schema, 'name', '?')!r} cannot be parsed ({'; '.join(errors)})")
    raise LookupError(f"no decoder for message encoding {message_encoding!r}"
                      f" (schema encoding {getattr(schema, 'encoding', None)!r})")


def get_field(message: Any, dotted: str) -> Any:
    """``message`` at a dotted path (``twist.twist.linear.x``, ``position[0]`` or ``covariance.0``)."""
    value = message
    for part in dotted.replace("[", ".").replace("]", "").split("."):
        if part == "":
            continue
        if isinstance(value, dict):
            value = value[part]
        elif isinstance(value, (list, tuple)) or (hasattr(value, "__getitem__") and part.isdigit()
                                                  and not hasattr(value, part)):
            value = value[int(part)]
        else:
            value = getattr(value, part)
    return value


class NotANumber(ValueError):
    """A message field that is present but holds no measurement (a flag, text, a list, a nested message)."""


def _child_names(value: Any) -> list[str]:
    if isinstance(value, dict):
        return [str(k) for k in value]
    if hasattr(value, "DESCRIPTOR") and hasattr(value.DESCRIPTOR, "fields"):  # protobuf
        return [f.name for f in value.DESCRIPTOR.fields]
    names = list(getattr(value, "__slots__", ()) or ())
    if not names and hasattr(value, "__dict__"):
        names = list(vars(value))
    return [n for n in names if not n.startswith("_")]


# JSON messages written from protobuf (the proto3 JSON mapping) carry 64-bit integers as decimal
# strings ("1700000000123") and non-finite doubles as "NaN", "Infinity", "-Infinity"
_PROTO3_JSON_NUMBER = re.compile(r"^-?\d{1,20}$|^(?:NaN|Infinity|-Infinity)$")


def field_number(value: Any, dotted: str, *, json: bool = False) -> float:
    """The number a decoded field holds, as float; :class:`NotANumber` saying what it holds instead.

    Integers and floats (also numpy scalars) are numbers. A boolean is refused, not read as 0/1: no
    canonical channel is a flag, and interpolated onto the grid a flag would become fractions of
    one. A string is refused even when it spells a number (text is not a measurement; ``"1.5"``,
    ``"nan"`` and ``"1e3"`` would pass ``float``), except, in a JSON message (``json``), the forms
    the proto3 JSON mapping writes numbers in: a 64-bit integer as decimal digits, ``"NaN"``,
    ``"Infinity"``, ``"-Infinity"``. A list needs an element index, a nested message a field.
    """
    if json and isinstance(value, str) and _PROTO3_JSON_NUMBER.match(value):
        return float(value.replace("Infinity", "inf"))
    if isinstance(value, (bool, np.bool_)):
        raise NotANumber(f"is a boolean ({str(bool(value)).lower()}), not a measurement: no channel is a "
                         "true/false flag")
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    if isinstance(value, str):
        raise NotANumber(f"is a string ({value[:24]!r}), not a number")
    if value is None:
        raise NotANumber("is null (no value)")
    if isinstance(value, (list, tuple, np.ndarray, bytes, bytearray)) or (
            hasattr(value, "__len__") and hasattr(value, "__getitem__") and not _child_names(value)):
        what = "bytes" if isinstance(value, (bytes, bytearray)) else "values"
        raise NotANumber(f"is a list of {len(value)} {what}: give one element, e.g. {dotted}[0]")
    children = _child_names(value)
    if children:
        example = (numeric_fields(value, limit=1) or children)[0]
        raise NotANumber(f"is a nested message (fields {', '.join(children[:6])}{' ...' if len(children) > 6 else ''}): "
                         f"give one, e.g. {dotted}.{example}")
    raise NotANumber(f"is a {type(value).__name__}, not a number")


def numeric_fields(message: Any, prefix: str = "", depth: int = 0, limit: int = 200) -> list[str]:
    """Dotted paths of the numeric leaves of a decoded message (for listings and suggestions)."""
    out: list[str] = []
    if depth > 8:
        return out
    if isinstance(message, bool):
        return out
    if isinstance(message, (int, float)):
        return [prefix]
    if hasattr(message, "DESCRIPTOR") and hasattr(message.DESCRIPTOR, "fields"):  # protobuf
        items = [(f.name, getattr(message, f.name)) for f in message.DESCRIPTOR.fields]
    elif isinstance(message, dict):
        items = list(message.items())
    elif isinstance(message, (list, tuple)):
        items = [(str(i), v) for i, v in enumerate(message[:9])]
    elif hasattr(message, "__slots__") or hasattr(message, "__dict__"):
        names = list(getattr(message, "__slots__", ()) or ()) or [k for k in vars(message) if not k.startswith("_")]
        if not names and hasattr(message, "DESCRIPTOR"):  # protobuf
            names = [f.name for f in message.DESCRIPTOR.fields]
        items = [(n, getattr(message, n, None)) for n in names if not n.startswith("_")]
    elif hasattr(message, "DESCRIPTOR"):
        items = [(f.name, getattr(message, f.name)) for f in message.DESCRIPTOR.fields]
    else:
        return out
    for key, value in items:
        path = f"{prefix}.{key}" if prefix else str(key)
        out.extend(numeric_fields(value, path, depth + 1, limit))
        if len(out) >= limit:
            break
    return out


def scan_mcap_log(path: Path, wanted: dict[str, set[str]] | None = None, *, time_source: str = "log",
                  list_fields: bool = True) -> McapScan:
    """Read ``path`` linearly once; keep samples of ``wanted`` topic -> dotted fields."""
    from mcap.records import Channel, Header, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    if not path.is_file():
        raise LogError("log file not found", path=path)
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if magic[:5] != b"\x89MCAP":
        raise LogError(f"not an MCAP file: expected the magic bytes 0x89 'MCAP' at the start, found {magic[:5]!r}",
                       path=path, hint="check the file; a ROS 1 .bag or a db3 bag needs converting to MCAP")
    wanted = wanted or {}
    use_publish = time_source == "publish"

    def consume(records) -> McapScan:
        scan = McapScan(path=path)
        state = {"schemas": {}, "channels": {}, "decoders": {}}
        factories = _decoder_factories()
        for record in records:
            if isinstance(record, Schema):
                state["schemas"][record.id] = record
            elif isinstance(record, Channel):
                state["channels"][record.id] = record
                schema = state["schemas"].get(record.schema_id)
                if record.topic not in scan.topics:
                    scan.topics[record.topic] = TopicStats(
                        record.topic, schema.name if schema is not None else None, record.message_encoding)
            elif isinstance(record, Header):
                scan.profile, scan.library = record.profile, record.library
            elif isinstance(record, Message):
                _on_message(scan, record, state["channels"], state["schemas"], state["decoders"], factories,
                            wanted, use_publish, list_fields)
        return scan

    checked = _CrcCheckedRecords(path)
    try:
        with open(path, "rb") as fh:
            scan = consume(checked.records(StreamReader(fh, skip_magic=False, emit_chunks=True, validate_crcs=True)))
        scan.warnings.extend(checked.warnings(path, scan.first_s))
    except Exception as exc:  # the stream reader raises its own errors at the damage
        detail = f"{type(exc).__name__}: {exc}".strip().rstrip(":")
        salvaged = _SalvageRecords(path)
        scan = consume(salvaged)
        if scan.messages == 0:
            raise TruncatedLogError(f"MCAP file is damaged or truncated before any complete message ({detail}): "
                                    f"{salvaged.damage}",
                                    path=path, hint="copy the recording again") from None
        scan.warnings.append(f"{path.name}: MCAP file is damaged or truncated ({detail}): {salvaged.damage}; "
                             f"the {scan.messages} messages before the damage were read")
    for topic in scan.topics.values():
        if topic.undecodable and (topic.topic in wanted):
            scan.warnings.append(f"{path.name}: topic {topic.topic} ({topic.schema}) cannot be decoded: "
                                 f"{topic.undecodable}")
        elif topic.decode_failures and topic.topic in wanted:
            scan.warnings.append(f"{path.name}: {topic.decode_failures} of the {topic.count} messages on {topic.topic} "
                                 f"do not decode as {topic.schema} ({topic.encoding}; the first: {topic.decode_error}) "
                                 "and are skipped")
    return scan


class _CrcCheckedRecords:
    """The records of an MCAP stream (a ``StreamReader`` with ``emit_chunks`` and ``validate_crcs``),
    every chunk's CRC checked before its messages are used.

    Neither the reader nor a chunk's compression (zstd frames carry no checksum unless asked, a
    stored chunk none at all) notices a damaged byte inside a chunk: a digit changed in a JSON
    message would be read as another number. A chunk whose uncompressed CRC (when the writer
    stored one) does not match is skipped whole and named in a warning; the chunks before and
    after it are read as usual. A data-section CRC that does not match (the damage is outside the
    chunks) is a warning too, since which record it hit cannot be told.

    A skipped chunk may hold the first Schema and Channel records of topics that later chunks use
    (writers put them in the chunk of a channel's first message): they are taken from the file's
    summary section instead (read once, at the first bad chunk), so later chunks still decode.
    """

    def __init__(self, path: Path):
        self.path = path
        self.bad_chunks: list[tuple[float, float]] = []   # (first, last) log time of each skipped chunk, s
        self.data_section_damaged = False
        self.unchunked_messages = 0
        self.summary_read: bool | None = None   # None: not needed; False: no summary section to take channels from

    def _summary_records(self) -> list:
        from mcap.reader import make_reader

        try:
            with open(self.path, "rb") as fh:
                summary = make_reader(fh).get_summary()
        except Exception:  # noqa: BLE001 - no (readable) summary section: a recording that was not closed
            summary = None
        self.summary_read = summary is not None
        if summary is None:
            return []
        return list(summary.schemas.values()) + list(summary.channels.values())

    def records(self, reader):
        from mcap.records import Chunk, DataEnd, Message
        from mcap.stream_reader import CRCValidationError, breakup_chunk

        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except CRCValidationError:
                        self.bad_chunks.append((record.message_start_time / 1e9, record.message_end_time / 1e9))
                        if self.summary_read is None:
                            yield from self._summary_records()
                        continue
                    yield from inner
                else:
                    if isinstance(record, Message):
                        self.unchunked_messages += 1
                    yield record
        except CRCValidationError as exc:
            if not isinstance(exc.record, DataEnd):
                raise
            self.data_section_damaged = True  # only the summary section follows DataEnd: nothing lost

    def warnings(self, path: Path, first_s: float) -> list[str]:
        out = []
        if self.bad_chunks:
            spans = ", ".join(f"{a - first_s:.3f} .. {b - first_s:.3f} s" for a, b in self.bad_chunks[:4])
            before = min(a for a, _ in self.bad_chunks) < first_s
            spans += " from the first message read (negative: before it)" if before else " (a gap there)"
            out.append(f"{path.name}: {len(self.bad_chunks)} chunk(s) fail their CRC check (damaged bytes), and "
                       f"their messages are skipped, never decoded: log times {spans}"
                       f"{' ...' if len(self.bad_chunks) > 4 else ''}"
                       + ("" if self.summary_read else "; the file has no summary section, so topics first declared in "
                          "a skipped chunk are not read after it either")
                       + "; copy the recording again")
        if self.data_section_damaged and not self.bad_chunks:
            where = (f"one of the {self.unchunked_messages} messages stored outside chunks may be wrong"
                     if self.unchunked_messages else "outside the chunks, which were all intact")
            out.append(f"{path.name}: the data section fails its CRC check (damaged bytes): {where}; "
                       "copy the recording again")
        return out


RECORD_NAMES = {0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message", 0x06: "Chunk",
                0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment", 0x0A: "AttachmentIndex",
                0x0B: "Statistics", 0x0C: "Metadata", 0x0D: "MetadataIndex", 0x0E: "SummaryOffset", 0x0F: "DataEnd"}


class _SalvageRecords:
    """Records of a damaged MCAP file up to the damage, including a partly written chunk.

    Walks the top-level records (opcode u8, length u64); a chunk whose bytes are cut off is
    decompressed as far as its data goes (zstd and lz4 decompress streams incrementally) and
    its complete inner records are kept.
    """

    CHUNK = 0x06
    FOOTER = 0x02

    def __init__(self, path: Path):
        self.path = path
        self.stopped_at = 0
        self.damage = "the damage is not located"   # where, in words, once iterated

    def __iter__(self):
        data = self.path.read_bytes()
        size = len(data)
        pos = 8
        first_bad_chunk = None
        while pos + 9 <= size:
            opcode = data[pos]
            length = int.from_bytes(data[pos + 1:pos + 9], "little")
            end = pos + 9 + length
            complete = end <= size
            if opcode == self.CHUNK:
                whole = yield from self._chunk(data[pos + 9:min(end, size)])
                if not whole and complete and first_bad_chunk is None:
                    first_bad_chunk = pos
            elif complete:
                yield from _records_from(data[pos:end])
            if not complete:
                name = RECORD_NAMES.get(opcode, f"opcode 0x{opcode:02X}")
                self.damage = (f"the file ends at byte {size}, {size - pos} of the {9 + length} bytes of the {name} "
                               f"record that starts at byte {pos}")
                break
            if opcode == self.FOOTER:
                break
            pos = end
        else:
            if pos < size and size - pos < 9:
                self.damage = f"the file ends at byte {size}, inside the header of the record that starts at byte {pos}"
        if first_bad_chunk is not None and self.damage.startswith("the damage"):
            self.damage = f"the chunk that starts at byte {first_bad_chunk} does not decode"
        self.stopped_at = min(pos, size)

    @staticmethod
    def _chunk(body: bytes):
        """Yield the records of a (possibly cut) chunk body; return True if every byte decoded."""
        # chunk: start u64, end u64, uncompressed size u64, crc u32, compression (u32 len + str), records (u64 len + bytes)
        if len(body) < 32:
            return False
        crc = int.from_bytes(body[24:28], "little")
        clen = int.from_bytes(body[28:32], "little")
        compression = body[32:32 + clen].decode("ascii", "replace")
        offset = 32 + clen + 8
        raw = body[offset:]
        try:
            if compression == "zstd":
                import zstandard

                records = zstandard.ZstdDecompressor().decompressobj().decompress(raw)
            elif compression == "lz4":
                import lz4.frame

                records = lz4.frame.LZ4FrameDecompressor().decompress(raw)
            elif compression == "":
                records = raw
            else:
                return False
        except Exception:  # noqa: BLE001 - a corrupt compressed stream: nothing more to salvage
            return False
        size = int.from_bytes(body[16:24], "little")
        if crc and len(records) == size and zlib.crc32(records) != crc:
            return False   # a whole chunk with damaged bytes: its messages are not used (a cut one cannot be checked)
        return (yield from _records_from(records))


def _records_from(data: bytes):
    """Complete records of a record stream without magic (stops quietly at a cut-off record).

    Returns True if the whole stream was read, False if it stopped at damage."""
    from mcap.stream_reader import StreamReader

    try:
        yield from StreamReader(io.BytesIO(data), skip_magic=True).records
    except Exception:  # noqa: BLE001 - the end of what survived
        return False
    return True


def _on_message(scan, record, channels, schemas, decoders, factories, wanted, use_publish, list_fields) -> None:
    channel = channels.get(record.channel_id)
    if channel is None:
        return
    t = (record.publish_time if use_publish else record.log_time) / 1e9
    scan.messages += 1
    scan.first_s = min(scan.first_s, t)
    scan.last_s = max(scan.last_s, t)
    stats = scan.topics[channel.topic]
    stats.count += 1
    if stats.last_seen == stats.last_seen and t - stats.last_seen > stats.max_gap_s:
        stats.max_gap_s, stats.max_gap_at_s = t - stats.last_seen, stats.last_seen
    stats.last_seen = t
    stats.first_s = min(stats.first_s, t)
    stats.last_s = max(stats.last_s, t)
    fields = wanted.get(channel.topic)
    need_fields_list = list_fields and not stats.fields and stats.undecodable is None
    if not fields and not need_fields_list:
        return
    if record.channel_id not in decoders:
        try:
            decoders[record.channel_id] = make_decoder(channel.message_encoding, schemas.get(channel.schema_id),
                                                       factories)
        except (LookupError, ValueError) as exc:
            decoders[record.channel_id] = None
            stats.undecodable = str(exc)
    decoder = decoders[record.channel_id]
    if decoder is None:
        return
    try:
        message = decoder(record.data)
    except Exception as exc:  # a corrupt message body: counted, the topic carries on
        if stats.undecodable is None and stats.count == 1:
            stats.undecodable = f"first message does not decode ({type(exc).__name__}: {exc})"
        stats.decode_failures += 1
        if stats.decode_error is None:
            stats.decode_error = f"{type(exc).__name__}: {str(exc)[:120]}"
        return
    if need_fields_list:
        stats.fields = numeric_fields(message)
    for dotted in fields or ():
        try:
            value = field_number(get_field(message, dotted), dotted, json=channel.message_encoding == "json")
        except NotANumber as exc:
            _field_failed(scan, channel.topic, dotted, str(exc))
            value = math.nan
        except (AttributeError, KeyError, IndexError, TypeError, ValueError) as exc:
            _field_failed(scan, channel.topic, dotted, f"is not in the message ({type(exc).__name__}: {exc})")
            value = math.nan
        times, values = scan.samples.setdefault((channel.topic, dotted), ([], []))
        times.append(t)
        values.append(value)


def _field_failed(scan: McapScan, topic: str, dotted: str, why: str) -> None:
    key = (topic, dotted)
    scan.field_errors.setdefault(key, why)
    scan.field_failures[key] = scan.field_failures.get(key, 0) + 1
