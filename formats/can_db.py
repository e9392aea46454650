"""CAN databases (DBC, ARXML, KCD, SYM; several at once) and frame-to-message matching.

A frame matches a database message by its exact identifier (and id kind: 11 or 29 bit); an
extended frame without an exact match matches a J1939 message (``protocol == "j1939"`` in
cantools, from ``VFrameFormat = J1939PG``) of the same PGN, whatever its priority and source
address (``id & 0x03FFFF00``; for PDU1 PGNs, PF < 240, also whatever the destination address,
``id & 0x03FF0000``; SAE J1939-21).
"""

from __future__ import annotations

import difflib
import logging
from dataclasses import dataclass, field
from pathlib import Path

from filters.errors import ConfigError

from formats.can_decode import CompiledMessage, j1939_pgn_key

DATABASE_SUFFIXES = (".dbc", ".arxml", ".kcd", ".sym")


@dataclass
class CanDatabase:
    """Every message of the loaded databases, compiled, with lookups by id, PGN and name."""

    paths: tuple[Path, ...] = ()
    messages: list[CompiledMessage] = field(default_factory=list)
    _exact: dict[tuple[int, bool], CompiledMessage] = field(default_factory=dict)
    _pgn: dict[int, CompiledMessage] = field(default_factory=dict)
    _cache: dict[int, CompiledMessage | None] = field(default_factory=dict)

    def add(self, message: CompiledMessage) -> None:
        self.messages.append(message)
        self._exact.setdefault((message.frame_id, message.is_extended), message)
        if message.j1939 and message.is_extended:
            self._pgn.setdefault(message.pgn_key, message)

    def match(self, can_id: int, extended: bool) -> CompiledMessage | None:
        """The message for a frame id, or None (cached per id)."""
        key = int(can_id) | (int(bool(extended)) << 29)
        if key in self._cache:
            return self._cache[key]
        found = self._exact.get((int(can_id), bool(extended)))
        if found is None and extended:
            found = self._pgn.get(j1939_pgn_key(int(can_id)))
        self._cache[key] = found
        return found

    def by_name(self, name: str) -> list[CompiledMessage]:
        return [m for m in self.messages if m.name == name]

    def with_signal(self, signal: str, message: str | None = None) -> list[CompiledMessage]:
        return [m for m in self.messages if signal in m.signals and (message is None or m.name == message)]

    def signal_names(self) -> list[str]:
        """``MESSAGE.SIGNAL`` for every signal (for "did you mean" lists)."""
        return [f"{m.name}.{s}" for m in self.messages for s in m.signals]

    def nearest(self, signal: str, message: str | None = None, n: int = 3) -> list[str]:
        names = self.signal_names()
        target = f"{message}.{signal}" if message else signal
        pool = names if message else [x.split(".", 1)[1] for x in names]
        close = difflib.get_close_matches(target, pool, n=n, cutoff=0.5)
        if not message:
            full = {x.split(".", 1)[1]: x for x in names}
            close = [full[c] for c in close]
        return close


def load_databases(paths) -> CanDatabase:
    """Load and compile CAN databases; a missing or unreadable one is a :class:`ConfigError`."""
    import cantools

    db = CanDatabase(paths=tuple(Path(p) for p in paths))
    for path in db.paths:
        if not path.is_file():
            raise ConfigError("CAN database not found", path=path, hint="check databases in sideslip.toml or --database")
        if path.suffix.lower() not in DATABASE_SUFFIXES:
            raise ConfigError(f"not a CAN database (suffix {path.suffix!r}); expected {', '.join(DATABASE_SUFFIXES)}",
                              path=path)
        cantools_log = logging.getLogger("cantools")
        level = cantools_log.level
        cantools_log.setLevel(logging.CRITICAL + 1)  # its notes would reach stderr besides our one line
        try:
            loaded = cantools.database.load_file(str(path), strict=False)
        except Exception as exc:  # cantools raises parser-specific errors
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ConfigError(f"cannot parse the CAN database ({type(exc).__name__}: {first})", path=path,
                              hint="check that it is a valid DBC/ARXML/KCD/SYM file") from None
        finally:
            cantools_log.setLevel(level)
        messages = getattr(loaded, "messages", None)
        if messages is None:
            raise ConfigError("not a CAN database (no messages; a diagnostics database?)", path=path)
        seen: dict[tuple[int, bool], str] = {}
        for message in messages:
            key = (message.frame_id, bool(message.is_extended_frame))
            if key in seen:  # a frame could be decoded by either: say so rather than pick one
                raise ConfigError(f"messages {seen[key]} and {message.name} have the same id 0x{message.frame_id:X}",
                                  path=path, hint="a CAN database needs one message per id; remove or renumber one")
            seen[key] = message.name
            db.add(CompiledMessage(message, database_name=path.name))
    return db
