"""A streaming, vectorised reader for Vector BLF logs (CAN, CAN FD and error frames).

Layout (the one python-can's ``BLFReader`` reads; checked frame for frame against it in
``tests/formats/test_blf.py``): a 144-byte file header ("LOGG", header size, ..., start time as
a SYSTEMTIME), then objects ("LOBJ", header size, header version, object size, object type).
Top-level objects are LOG_CONTAINERs (type 10) holding zlib-deflated (or stored) inner objects;
an inner object may continue in the next container. Inner objects read here: CAN_MESSAGE (1),
CAN_MESSAGE2 (86), CAN_FD_MESSAGE (100), CAN_FD_MESSAGE_64 (101) and CAN_ERROR_EXT (73, counted
as error frames); anything else is skipped and counted.

Speed comes from not walking objects one by one: a run of equally sized objects of one type
(the normal case) is located with one arithmetic progression, checked in one numpy comparison,
and its fields are gathered with fancy indexing. Decompressed data is parsed in slabs of a few
MiB, so memory stays bounded whatever the file size.
"""

from __future__ import annotations

import gzip
import struct
import zlib
from pathlib import Path
from typing import Iterator

import numpy as np

from filters.errors import LogError, TruncatedLogError

from formats.can_frames import FrameChunk
from formats.suffixes import is_compressed

FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
OBJ_BASE = struct.Struct("<4sHHLL")
CONTAINER = struct.Struct("<H6xL4x")

LOG_CONTAINER = 10
CAN_MESSAGE = 1
CAN_MESSAGE2 = 86
CAN_ERROR_EXT = 73
CAN_FD_MESSAGE = 100
CAN_FD_MESSAGE_64 = 101
FRAME_TYPES = (CAN_MESSAGE, CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64, CAN_ERROR_EXT)

# Object header after the 16-byte base: v1 (flags u32, client u16, version u16, timestamp u64),
# v2 (flags u32, status u8, pad, version u16, timestamp u64, original timestamp u64).
HEADER_BODY_OFFSET = {1: 32, 2: 40}
TIME_TEN_MICS = 1
CAN_MSG_EXT = 0x80000000
SIGNATURE = np.frombuffer(b"LOBJ", "<u4")[0]
SLAB_BYTES = 8 << 20

_DLC2LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], np.int16)


def _systemtime_to_unix(st) -> float:
    import datetime

    try:
        t = datetime.datetime(st[0], st[1], st[3], st[4], st[5], st[6], st[7] * 1000, tzinfo=datetime.timezone.utc)
    except ValueError:
        return 0.0
    return t.timestamp()


def _gather(arr: np.ndarray, offsets: np.ndarray, width: int, dtype: str) -> np.ndarray:
    """Little-endian fields of ``width`` bytes at ``offsets`` in the byte buffer ``arr``."""
    idx = offsets[:, None] + np.arange(width)
    return np.ascontiguousarray(arr[idx]).view(dtype).ravel()


class BLFFrameReader:
    """Iterate :meth:`chunks` of frames of one BLF file; ``warnings``/``stats`` fill while reading."""

    def __init__(self, path: Path, *, chunk_frames: int = 262_144):
        self.path = Path(path)
        self.chunk_frames = chunk_frames
        self.warnings: list[str] = []
        self.stats: dict = {"containers": 0, "other_objects": 0, "frames_read": 0}
        self.start_timestamp = 0.0

    # -- file level -------------------------------------------------------------------------
    def _open(self):
        if is_compressed(self.path):
            return gzip.open(self.path, "rb")
        return open(self.path, "rb")

    def _slabs(self) -> Iterator[bytes]:
        """Decompressed container payloads, joined into slabs of about SLAB_BYTES."""
        with self._open() as fh:
            try:
                head = fh.read(FILE_HEADER.size)
            except (OSError, EOFError, zlib.error) as exc:
                raise LogError(f"cannot read the BLF file ({exc})", path=self.path) from None
            if len(head) < FILE_HEADER.size or head[:4] != b"LOGG":
                raise LogError(f"not a BLF log: expected the signature 'LOGG' at the start, found {head[:4]!r}",
                               path=self.path, hint="check the file; rename it if it is another format")
            header = FILE_HEADER.unpack(head)
            self.start_timestamp = _systemtime_to_unix(header[14:22])
            self.stats["objects_in_header"] = header[12]
            try:
                fh.read(max(header[1] - FILE_HEADER.size, 0))
            except (OSError, EOFError, zlib.error) as exc:  # gzip.BadGzipFile is an OSError
                raise LogError(f"cannot read the BLF file header of {header[1]} bytes ({exc})", path=self.path,
                               hint="the file is damaged; copy the log again from the logger") from None
            pending: list[bytes] = []
            size = 0
            offset = header[1]
            while True:
                try:
                    base = fh.read(OBJ_BASE.size)
                except (OSError, EOFError, zlib.error) as exc:
                    self.warnings.append(f"{self.path.name}: compressed file damaged at byte {offset} ({exc}); "
                                         "frames after it are missing")
                    break
                if not base:
                    break
                if len(base) < OBJ_BASE.size:
                    self._truncated(offset, len(base), None)
                    break
                signature, _, _, obj_size, obj_type = OBJ_BASE.unpack(base)
                if signature != b"LOBJ":
                    self.warnings.append(f"{self.path.name}: no object signature at byte {offset}{self._where} "
                                         f"(found {signature!r}); the rest of the file is ignored")
                    break
                try:
                    body = fh.read(max(obj_size - OBJ_BASE.size, 0))
                    fh.read(obj_size % 4)
                except (OSError, EOFError, zlib.error) as exc:
                    self.warnings.append(f"{self.path.name}: compressed file damaged inside the object at byte "
                                         f"{offset} of the decompressed data ({exc}); frames after it are missing")
                    break
                truncated = len(body) < obj_size - OBJ_BASE.size
                start, offset = offset, offset + obj_size + obj_size % 4
                if obj_type == LOG_CONTAINER and len(body) >= CONTAINER.size:
                    method, _ = CONTAINER.unpack_from(body)
                    payload = body[CONTAINER.size:]
                    if method == 0:
                        data = payload
                    elif method == 2:
                        try:
                            data = zlib.decompressobj().decompress(payload)
                        except zlib.error as exc:
                            self.warnings.append(f"{self.path.name}: container at byte {start}{self._where} does "
                                                 f"not decompress ({exc}); skipped")
                            data = b""
                    else:
                        self.warnings.append(f"{self.path.name}: unknown compression method {method}; "
                                             "container skipped")
                        data = b""
                    self.stats["containers"] += 1
                    pending.append(data)
                    size += len(data)
                    if size >= SLAB_BYTES:
                        yield b"".join(pending)
                        pending, size = [], 0
                elif obj_type != LOG_CONTAINER:
                    self.stats["other_objects"] += 1
                if truncated:
                    self._truncated(start, OBJ_BASE.size + len(body), obj_size)
                    break
            if pending:
                yield b"".join(pending)

    @property
    def _where(self) -> str:
        return " of the decompressed data" if self.path.suffix.lower() == ".gz" else ""

    def _truncated(self, start: int, present: int, size: int | None) -> None:
        """The file ends ``present`` bytes into the object at byte ``start`` (``size`` long if known)."""
        whole = f" of {size}" if size is not None else ""
        self.warnings.append(f"{self.path.name}: the file ends at byte {start + present}{self._where}, "
                             f"{present}{whole} bytes into the object that starts at byte {start} (truncated); "
                             "the frames before the cut were read")
        self.stats["truncated"] = True
        self.stats["truncated_at_byte"] = start + present
        self.stats["truncated_object_at_byte"] = start

    # -- container level --------------------------------------------------------------------
    def chunks(self) -> Iterator[FrameChunk]:
        tail = b""
        any_frames = False
        pending: list[FrameChunk] = []
        pending_n = 0
        for slab in self._slabs():
            buf = tail + slab if tail else slab
            chunk, used = self._parse(buf)
            tail = buf[used:]
            if chunk is not None and len(chunk):
                any_frames = True
                pending.append(chunk)
                pending_n += len(chunk)
                if pending_n >= self.chunk_frames:
                    yield _concat(pending)
                    pending, pending_n = [], 0
        if pending:
            yield _concat(pending)
        if len(tail) >= OBJ_BASE.size and not self.stats.get("truncated"):
            self.warnings.append(f"{self.path.name}: {len(tail)} bytes after the last complete object "
                                 "(an object cut off at the end of the file)")
        if not any_frames and self.stats.get("truncated"):
            raise TruncatedLogError("BLF file is truncated before its first complete frame", path=self.path,
                                    hint="copy the log again from the logger")

    def _parse(self, buf: bytes) -> tuple[FrameChunk | None, int]:
        """Parse the complete objects of ``buf``; return them and the bytes consumed."""
        arr = np.frombuffer(buf, np.uint8)
        n = len(buf)
        runs: dict[tuple[int, int], list[np.ndarray]] = {}
        singles: dict[tuple[int, int], list[int]] = {}
        last_run, last_pos, run_length = None, -1, 0
        unpack = OBJ_BASE.unpack_from
        pos = 0
        while pos + OBJ_BASE.size <= n:
            if buf[pos:pos + 4] != b"LOBJ":
                found = buf.find(b"LOBJ", pos, pos + 12)
                if found < 0:
                    if pos + 12 > n:
                        break
                    self.warnings.append(f"{self.path.name}: lost object alignment inside a container; "
                                         "the rest of that data is skipped")
                    return self._finish(arr, runs, singles, n)
                pos = found
                if pos + OBJ_BASE.size > n:
                    break
            _, header_size, version, obj_size, obj_type = unpack(buf, pos)
            if obj_size < OBJ_BASE.size:
                self.warnings.append(f"{self.path.name}: object of impossible size {obj_size}; data skipped")
                return self._finish(arr, runs, singles, n)
            if pos + obj_size > n:
                break  # continues in the next slab
            key = (obj_type, version)
            wanted = obj_type in FRAME_TYPES and version in HEADER_BODY_OFFSET
            if wanted:
                singles.setdefault(key, []).append(pos)
            else:
                self.stats["other_objects"] += 1
            signature_run = (key, obj_size, pos - last_pos)
            run_length = run_length + 1 if signature_run == last_run else 1
            last_run, last_pos = signature_run, pos
            if run_length >= 8:
                # a run of equally sized objects of one type at a constant stride: probe it in
                # geometrically growing windows, each checked with one vectorised comparison
                stride = signature_run[2]
                count = (n - pos - obj_size) // stride  # further objects that could fit
                window = 64
                found = 0
                while found < count:
                    first = found + 1
                    k = min(count, first + window - 1) - first + 1
                    # the 16-byte base headers of the next k objects, as a zero-copy strided view
                    heads = np.lib.stride_tricks.as_strided(arr[pos + stride * first:], shape=(k, 16),
                                                            strides=(stride, 1), writeable=False)
                    ok = _col(heads, 0, 4, "<u4") == SIGNATURE
                    ok &= _col(heads, 8, 4, "<u4") == obj_size
                    ok &= _col(heads, 12, 4, "<u4") == obj_type
                    ok &= _col(heads, 6, 2, "<u2") == version
                    bad = np.flatnonzero(~ok)
                    if bad.size:
                        found += int(bad[0])
                        break
                    found += k
                    window *= 8
                offs = pos + stride * np.arange(1, found + 1, dtype=np.int64)
                if len(offs):
                    if wanted:
                        runs.setdefault(key, []).append((int(offs[0]), stride, len(offs), obj_size))
                    else:
                        self.stats["other_objects"] += len(offs)
                    last_pos = int(offs[-1])
                    pos = last_pos + obj_size
                    continue
            pos += obj_size
        return self._finish(arr, runs, singles, pos)

    def _finish(self, arr, runs, singles, consumed: int) -> tuple[FrameChunk | None, int]:
        for key, positions in singles.items():
            runs.setdefault(key, []).append(np.array(positions, np.int64))  # scattered objects
        return _frames(arr, runs, self.start_timestamp, self.stats), consumed


def _concat(chunks: list[FrameChunk]) -> FrameChunk:
    if len(chunks) == 1:
        return chunks[0]
    width = max(c.data.shape[1] for c in chunks)
    datas = [c.data if c.data.shape[1] == width else np.pad(c.data, ((0, 0), (0, width - c.data.shape[1])))
             for c in chunks]
    fields = {f: np.concatenate([getattr(c, f) for c in chunks]) for f in (
        "time_s", "can_id", "extended", "length", "fd", "remote", "error", "channel")}
    return FrameChunk(data=np.concatenate(datas), **fields)


def _rows(arr: np.ndarray, entry) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (k,), object bytes (k, width)) of a run (zero-copy strided view) or scattered objects."""
    if isinstance(entry, tuple):
        first, stride, count, obj_size = entry
        view = np.lib.stride_tricks.as_strided(arr[first:], shape=(count, obj_size), strides=(stride, 1),
                                               writeable=False)
        return first + stride * np.arange(count, dtype=np.int64), view
    offs = entry
    sizes = _gather(arr, offs + 8, 4, "<u4").astype(np.int64)
    width = int(sizes.max())
    idx = np.minimum(offs[:, None] + np.arange(width), len(arr) - 1)
    return offs, arr[idx]


def _col(rows: np.ndarray, offset: int, width: int, dtype: str) -> np.ndarray:
    """A little-endian field of every object row."""
    return np.ascontiguousarray(rows[:, offset:offset + width]).view(dtype).ravel()


def _frames(arr: np.ndarray, runs: dict, start: float, stats: dict) -> FrameChunk | None:
    """Vectorised field extraction for every run, merged back into file order."""
    parts = []
    for (obj_type, version), entries in runs.items():
        for entry in entries:
            offs, rows = _rows(arr, entry)
            parts.append((offs, _decode_rows(obj_type, HEADER_BODY_OFFSET[version], rows, start)))
    if not parts:
        return None
    if len(parts) == 1:
        chunk = parts[0][1]
    else:
        offsets = np.concatenate([p[0] for p in parts])
        chunk = _concat([p[1] for p in parts])
        order = np.argsort(offsets, kind="stable")
        chunk = chunk.take(order)
    stats["frames_read"] = stats.get("frames_read", 0) + len(chunk)
    return chunk


def _decode_rows(obj_type: int, b: int, rows: np.ndarray, start: float) -> FrameChunk:
    """Frames from object rows (k, width): ``b`` is where the object's body starts."""
    m = rows.shape[0]
    flags = _col(rows, 16, 4, "<u4")
    ticks = _col(rows, 24, 8, "<u8")
    # timestamp = ticks * (10 us if the TEN_MICS flag, else 1 ns) + file start (s)
    if np.all(flags == TIME_TEN_MICS):
        time_s = ticks / 1e5 + start
    elif not np.any(flags == TIME_TEN_MICS):
        time_s = ticks / 1e9 + start
    else:
        time_s = np.where(flags == TIME_TEN_MICS, ticks / 1e5, ticks / 1e9) + start
    error = np.zeros(m, bool)
    fd = np.zeros(m, bool)
    remote = np.zeros(m, bool)
    if obj_type in (CAN_MESSAGE, CAN_MESSAGE2):
        # channel u16, flags u8, dlc u8, id u32, data 8
        channel = _col(rows, b, 2, "<u2").astype(np.int16) - 1
        remote = (rows[:, b + 2] & 0x80) != 0
        length = np.minimum(rows[:, b + 3].astype(np.int16), 8)
        raw_id = _col(rows, b + 4, 4, "<u4")
        data = np.ascontiguousarray(rows[:, b + 8:b + 16])
    elif obj_type == CAN_FD_MESSAGE:
        # channel u16, flags u8, dlc u8, id u32, frame length u32, bit count u8, FD flags u8, valid bytes u8, 5x, data 64
        channel = _col(rows, b, 2, "<u2").astype(np.int16) - 1
        remote = (rows[:, b + 2] & 0x80) != 0
        raw_id = _col(rows, b + 4, 4, "<u4")
        fd = (rows[:, b + 13] & 0x1) != 0
        length = rows[:, b + 14].astype(np.int16)
        data = np.ascontiguousarray(rows[:, b + 20:b + 84])
    elif obj_type == CAN_FD_MESSAGE_64:
        # channel u8, dlc u8, valid bytes u8, tx count u8, id u32, frame length u32, flags u32, ...,
        # direction u8 @34, ext data offset u8 @35, crc u32; data from byte 40 of the body
        channel = rows[:, b].astype(np.int16) - 1
        length = rows[:, b + 2].astype(np.int16)
        raw_id = _col(rows, b + 4, 4, "<u4")
        fd_flags = _col(rows, b + 12, 4, "<u4")
        ext_off = rows[:, b + 35].astype(np.int64)
        obj_size = _col(rows, 8, 4, "<u4").astype(np.int64)
        header_size = _col(rows, 4, 2, "<u2").astype(np.int64)
        # python-can issue 1905: the data field may be shorter than valid_bytes; pad with zeros
        available = np.where(ext_off > 0, ext_off, obj_size) - header_size - 40
        present = np.clip(np.minimum(length, available), 0, 64)
        width = rows.shape[1]
        cols = np.minimum(b + 40 + np.arange(64), width - 1)
        data = np.where(np.arange(64)[None, :] < present[:, None], rows[:, cols], 0).astype(np.uint8)
        remote = (fd_flags & 0x0010) != 0
        fd = (fd_flags & 0x1000) != 0
    else:  # CAN_ERROR_EXT: channel u16, length u16, flags u32, ecc, position, dlc, pad, frame length u32, id u32, ...
        channel = _col(rows, b, 2, "<u2").astype(np.int16) - 1
        length = np.minimum(rows[:, b + 11].astype(np.int16), 8)
        raw_id = _col(rows, b + 16, 4, "<u4")
        data = np.ascontiguousarray(rows[:, b + 24:b + 32])
        error[:] = True
    length = np.where(remote, 0, length)  # a remote frame carries no data (python-can: data=[])
    width = data.shape[1]
    short = length < width
    if short.any():
        data = np.where(np.arange(width)[None, :] < length[:, None], data, 0).astype(np.uint8)
    return FrameChunk(time_s=time_s, can_id=(raw_id & 0x1FFFFFFF).astype(np.uint32),
                      extended=(raw_id & CAN_MSG_EXT) != 0, length=length.astype(np.int16), data=data, fd=fd,
                      remote=remote, error=error, channel=channel)
