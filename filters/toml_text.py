"""The hand-written TOML files (sideslip.toml, vehicle.toml, tuning files) from bytes to a mapping.

One place for what an editor does to them: a UTF-8 BOM (Windows editors) is dropped, CRLF line
endings are TOML already; text that is not UTF-8 (a Latin-1 "°") and TOML syntax errors are a
:class:`ConfigError` naming the file, the line and what to write.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from filters.errors import ConfigError

_AT_LINE = re.compile(r"at line (\d+)")


def toml_from_bytes(raw: bytes, path: Path | str) -> dict[str, Any]:
    """The parsed TOML of a file's bytes ``raw``; a :class:`ConfigError` naming ``path`` if not TOML."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ConfigError(f"not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at line {line}: {exc.reason})", path=path,
                          hint="save the file as UTF-8 (an editor's 'Save as' encoding)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", path=path, hint=_syntax_hint(str(exc), text)) from None


def _syntax_hint(message: str, text: str) -> str:
    """What to write for a TOML syntax error: a key given twice, an inline table over several lines."""
    if "Cannot overwrite" in message or "Cannot declare" in message:
        return "a key or table is given twice there: keep one"
    at = _AT_LINE.search(message)
    lines = text.splitlines()
    if at is not None:
        number = int(at.group(1))
        for line in lines[max(0, number - 2):number]:    # the error may be reported on the next line
            code = line.split("#", 1)[0]
            if code.count("{") > code.count("}"):
                return "an inline table { ... } must be on one line in TOML: join its lines"
    return "fix the syntax at that line"
