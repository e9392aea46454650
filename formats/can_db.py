"""CAN databases (DBC, ARXML, KCD, SYM; several at once) and frame-to-message matching.

A frame matches a database message by its exact identifier (and id kind: 11 or 29 bit); an
extended frame without an exact match matches a J1939 message (``protocol == "j1939"`` in
cantools, from ``VFrameFormat = J1939PG``) of the same PGN, whatever its priority and source
address (``id & 0x03FFFF00``; for PDU1 PGNs, PF < 240, also whatever the destination address,
``id & 0x03FF0000``; SAE J1939-21).

Parsing a database with cantools (and importing cantools, which imports python-can and asammdf)
takes most of a second; a batch did it once per log. :func:`load_databases` therefore keeps the
compiled messages of each database file in a cache keyed by the SHA-256 of the file's bytes (plus
the cantools version and this package's decoder source), in the user's cache folder
(:func:`user_cache_dir`), never beside the user's file, and in memory for the rest of the process.
An edited file has another hash and is parsed again; a cache that cannot be read or written is
skipped (the file is parsed, as without it). Cached messages carry no cantools object
(``CompiledMessage.message`` is None); everything the decoder and the lookups use is there.
"""

from __future__ import annotations

import difflib
import hashlib
import logging
import os
import pickle
import sys
import tempfile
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


def load_databases(paths, *, cache: bool = True) -> CanDatabase:
    """Load and compile CAN databases; a missing or unreadable one is a :class:`ConfigError`.

    ``cache``: take the compiled messages of a file parsed before from the cache (see the module
    docstring) and keep those of a newly parsed one there; False always parses with cantools.
    """
    db = CanDatabase(paths=tuple(Path(p) for p in paths))
    for path in db.paths:
        if not path.is_file():
            raise ConfigError("CAN database not found", path=path, hint="check databases in sideslip.toml or --database")
        if path.suffix.lower() not in DATABASE_SUFFIXES:
            raise ConfigError(f"not a CAN database (suffix {path.suffix!r}); expected {', '.join(DATABASE_SUFFIXES)}",
                              path=path)
        messages = _cached_messages(path) if cache else None
        if messages is None:
            messages = _parse(path)
            if cache:
                _store(path, messages)
        for message in messages:
            db.add(message)
    return db


def _parse(path: Path) -> list[CompiledMessage]:
    """The compiled messages of one database file, parsed by cantools."""
    import cantools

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
    return [CompiledMessage(message, database_name=path.name) for message in messages]


# -- the cache of compiled databases ------------------------------------------------------------
CACHE_ENV = "SIDESLIP_CLI_CACHE_DIR"   # overrides the cache folder (tests, read-only homes)
_CACHE_FORMAT = 1
_memory: dict[tuple[str, str], list[CompiledMessage]] = {}   # (cache key, file name) -> messages
_stamps: dict[tuple[str, int, int], str] = {}                # (path, size, mtime ns) -> cache key


def user_cache_dir() -> Path:
    """sideslip-cli's folder in the user's cache folder: ``$SIDESLIP_CLI_CACHE_DIR`` when set, else
    ``%LOCALAPPDATA%\\sideslip-cli\\Cache`` (Windows), ``~/Library/Caches/sideslip-cli`` (macOS),
    ``$XDG_CACHE_HOME/sideslip-cli`` or ``~/.cache/sideslip-cli``."""
    override = os.environ.get(CACHE_ENV)
    if override:
        return Path(override)
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA")
        return (Path(base) if base else Path.home() / "AppData" / "Local") / "sideslip-cli" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "sideslip-cli"
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "sideslip-cli"


def _code_version() -> str:
    """What else a compiled database depends on: the cantools version and the decoder's source."""
    from importlib import metadata

    try:
        cantools_version = metadata.version("cantools")
    except metadata.PackageNotFoundError:
        cantools_version = "none"
    digest = hashlib.sha256(f"{_CACHE_FORMAT}:{cantools_version}".encode())
    for module in ("can_decode.py", "can_db.py"):
        try:
            digest.update((Path(__file__).with_name(module)).read_bytes())
        except OSError:
            digest.update(module.encode())
    return digest.hexdigest()


_code_key: list[str] = []


def _cache_key(path: Path) -> str:
    """SHA-256 of the file's bytes and of :func:`_code_version` (remembered per size and mtime)."""
    stat = path.stat()
    stamp = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if stamp in _stamps:
        return _stamps[stamp]
    if not _code_key:
        _code_key.append(_code_version())
    digest = hashlib.sha256(_code_key[0].encode())
    digest.update(path.read_bytes())
    key = digest.hexdigest()
    _stamps[stamp] = key
    return key


def _cache_file(key: str) -> Path:
    return user_cache_dir() / "can-databases" / f"{key}.pickle"


def _cached_messages(path: Path) -> list[CompiledMessage] | None:
    """The compiled messages of ``path`` from memory or the cache folder, or None."""
    try:
        key = _cache_key(path)
    except OSError:
        return None
    found = _memory.get((key, path.name))
    if found is not None:
        return found
    try:
        with _cache_file(key).open("rb") as fh:
            stored = pickle.load(fh)
        if stored.get("key") != key:
            return None
        messages = [_restore(state, path.name) for state in stored["messages"]]
    except Exception:  # noqa: BLE001 - absent, unreadable, another version: parse the file again
        return None
    _memory[(key, path.name)] = messages
    return messages


def _store(path: Path, messages: list[CompiledMessage]) -> None:
    """Keep ``messages`` in memory and, when the cache folder can be written, on disk."""
    try:
        key = _cache_key(path)
    except OSError:
        return
    _memory[(key, path.name)] = messages
    target = _cache_file(key)
    states = [{k: v for k, v in vars(m).items() if k != "message"} for m in messages]
    written: str | None = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("wb", dir=target.parent, prefix=".tmp-", delete=False) as fh:
            written = fh.name
            pickle.dump({"key": key, "messages": states}, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(written, target)
    except Exception:  # noqa: BLE001 - no cache folder (read-only home, ...): parse next time
        if written is not None:
            try:
                os.unlink(written)
            except OSError:
                pass


def _restore(state: dict, database_name: str) -> CompiledMessage:
    """A :class:`CompiledMessage` from its cached attributes (no cantools object)."""
    message = CompiledMessage.__new__(CompiledMessage)
    message.__dict__.update(state)
    message.message = None
    message.database_name = database_name
    return message
