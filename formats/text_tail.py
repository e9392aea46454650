"""The end of a text log: was its last line cut off mid-record?

A logger or a copy that stops part way leaves a text log (ASC, TRC, candump ``.log``, CSV) whose
last line has no line end. Such a line cannot be trusted: cut inside a number it still parses,
to another value (``12.345`` -> ``12.3``, data byte ``F5`` -> ``F``, id ``602`` -> ``60``). So a
last line without a line end is not read, and a warning gives its line number
(:func:`find_cut_last_line`, :func:`open_text_prefix`). A writer that leaves the final line end
out costs that one line, said in the warning, never a wrong value.

Compressed (``.gz``) text logs are not checked here: a cut gzip stream fails to decompress,
and the reader's warning says where reading stopped.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

TAIL_BYTES = 1 << 16
_BLOCK = 1 << 20


@dataclass(frozen=True)
class CutLine:
    """The last line of a text file that ends inside it: 1-based ``number``, start ``offset`` (bytes)."""

    number: int
    offset: int
    text: str

    def warning(self, path: Path) -> str:
        shown = self.text if len(self.text) <= 40 else self.text[:37] + "..."
        return (f"{Path(path).name}: the file ends inside line {self.number} (no line end after {shown!r}): "
                f"cut mid-record (truncated); that line was not read")


def find_cut_last_line(path: Path) -> CutLine | None:
    """The last line of ``path`` if the file ends without a line end after it (and it is not blank)."""
    path = Path(path)
    size = path.stat().st_size
    if size == 0:
        return None
    with open(path, "rb") as fh:
        fh.seek(max(0, size - TAIL_BYTES))
        tail = fh.read()
        if tail.endswith((b"\n", b"\r")):
            return None
        cut = max(tail.rfind(b"\n"), tail.rfind(b"\r"))
        if cut < 0 and size > len(tail):  # a last line longer than the tail: find its start
            offset = _last_line_start(fh, size)
        else:
            offset = size - len(tail) + cut + 1
        fh.seek(offset)
        last = fh.read(min(size - offset, 200))
        if not last.strip():
            return None
        number = _count_newlines(fh, offset) + 1
    return CutLine(number=number, offset=offset, text=last.decode("utf-8", "replace").strip())


def _last_line_start(fh, size: int) -> int:
    start = 0
    fh.seek(0)
    pos = 0
    while pos < size:
        block = fh.read(_BLOCK)
        if not block:
            break
        i = max(block.rfind(b"\n"), block.rfind(b"\r"))
        if i >= 0:
            start = pos + i + 1
        pos += len(block)
    return start


def _count_newlines(fh, upto: int) -> int:
    fh.seek(0)
    count = 0
    left = upto
    while left > 0:
        block = fh.read(min(_BLOCK, left))
        if not block:
            break
        count += block.count(b"\n")
        left -= len(block)
    return count


class _Prefix(io.RawIOBase):
    """The first ``limit`` bytes of a binary file, as a raw stream."""

    def __init__(self, path: Path, limit: int):
        self._fh = open(path, "rb")
        self._left = limit

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        if self._left <= 0:
            return 0
        view = memoryview(buffer)[: self._left]
        n = self._fh.readinto(view)
        self._left -= n or 0
        return n or 0

    def close(self) -> None:
        self._fh.close()
        super().close()


def open_text_prefix(path: Path, limit: int, *, encoding: str, errors: str = "strict",
                     newline: str | None = None) -> io.TextIOWrapper:
    """A text stream over the first ``limit`` bytes of ``path`` (the complete lines before a cut one)."""
    return io.TextIOWrapper(io.BufferedReader(_Prefix(Path(path), limit)), encoding=encoding, errors=errors,
                            newline=newline)


def missing_asc_end(path: Path) -> bool:
    """True if an ASC log has a measurement (``Begin Triggerblock``) but no ``End TriggerBlock`` at its end."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(TAIL_BYTES).lower()
        fh.seek(max(0, size - 4096))
        tail = fh.read().lower()
    return b"begin triggerblock" in head and b"end triggerblock" not in tail
