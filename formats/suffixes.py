"""Which file names are logs: the one list of log suffixes, and ``.gz`` handled once.

``run`` (through :func:`formats.importer.log_kind`) and ``batch`` (which files under a folder
it takes as logs) both read these. A log may be gzip-compressed: ``a.blf.gz`` has the format
suffix ``.blf``.
"""

from __future__ import annotations

from pathlib import Path

COMPRESSED_SUFFIX = ".gz"
CAN_SUFFIXES: tuple[str, ...] = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4")
MCAP_SUFFIXES: tuple[str, ...] = (".mcap",)
PARQUET_SUFFIXES: tuple[str, ...] = (".parquet", ".pq")
TABLE_SUFFIXES: tuple[str, ...] = (".csv",) + PARQUET_SUFFIXES
# every suffix a log may have (before an optional .gz), in the order users read them
LOG_SUFFIXES: tuple[str, ...] = tuple(dict.fromkeys(CAN_SUFFIXES + MCAP_SUFFIXES + TABLE_SUFFIXES))


# the first bytes of the binary formats a log may be in -> the suffix that format has; used to say
# what a file with the wrong suffix really is (a BLF saved as .csv, an MCAP as .blf, a gzip without .gz)
SIGNATURES: dict[bytes, str] = {
    b"LOGG": ".blf",
    b"\x89MCAP": ".mcap",
    b"MDF ": ".mf4",
    b"PAR1": ".parquet",
    b"\x1f\x8b": ".gz",
}


def signature_suffix(head: bytes) -> str | None:
    """The suffix of the format whose signature ``head`` (a file's first bytes) starts with, if any."""
    return next((suffix for magic, suffix in SIGNATURES.items() if head.startswith(magic)), None)


def is_compressed(path: str | Path) -> bool:
    """True for a gzip-compressed file (``.gz``)."""
    return Path(path).name.lower().endswith(COMPRESSED_SUFFIX)


def log_suffix(path: str | Path) -> str:
    """The format suffix without compression, lower case: ``a.BLF.gz`` -> ``.blf``; ``""`` if none."""
    name = Path(path).name.lower()
    if name.endswith(COMPRESSED_SUFFIX):
        name = name[: -len(COMPRESSED_SUFFIX)]
    return Path(name).suffix


def has_log_suffix(path: str | Path) -> bool:
    """True when the name ends in one of :data:`LOG_SUFFIXES` (optionally followed by ``.gz``)."""
    return log_suffix(path) in LOG_SUFFIXES
