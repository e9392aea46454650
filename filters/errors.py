"""The one error hierarchy of sideslip-cli.

Every error the tool raises on purpose derives from :class:`SideslipError`. It lives in
``filters`` because ``filters`` is the bottom layer: it imports numpy and scipy only, so
``formats``, ``reports``, ``plant`` and the click layer can all import this module without
pulling anything else in.

A message says what failed, what was expected, what was found and what to do. The click
layer prints ``str(error)`` as one line on stderr and maps the class to an exit status:
:class:`ConfigError` and :class:`UsageError` give 2, every other :class:`SideslipError` 1.
"""

from __future__ import annotations

from pathlib import Path


class SideslipError(Exception):
    """Base class. ``path`` names the file the error is about, ``hint`` what to do."""

    exit_status = 1

    def __init__(self, message: str, *, path: str | Path | None = None, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.path = Path(path) if path is not None else None
        self.hint = hint

    def __str__(self) -> str:
        text = self.message
        if self.path is not None:
            text = f"{self.path}: {text}"
        if self.hint:
            text = f"{text}; {self.hint}"
        return text.replace("\n", " ")


class UsageError(SideslipError):
    """The command line asks for something that cannot be done (exit status 2)."""

    exit_status = 2


class ConfigError(SideslipError):
    """sideslip.toml, vehicle.toml or a tuning file is missing, malformed or non-physical (exit 2)."""

    exit_status = 2


class UnitError(ConfigError):
    """A channel map names a unit the tool does not know, or one that does not fit the channel."""


class LogError(SideslipError):
    """A log file cannot be read or decoded (exit status 1; a batch carries on)."""


class ClockJumpError(LogError):
    """A log's clock jumps back (a logger resync): samples of two moments would share one time."""


class TruncatedLogError(LogError):
    """A log ends in the middle of a record and nothing before the damage could be read."""


class DecodeError(LogError):
    """Frames or messages could not be decoded with the given database or schema."""


class MissingChannelError(LogError):
    """A required canonical channel is not in the log (or resolves to no samples)."""


class EstimationError(SideslipError):
    """An observer could not run on the data it was given (for example no samples above min_speed)."""


class ObserverUnavailable(EstimationError):
    """One observer cannot run on this vehicle (the fukf without the vehicle's [tyre] table). It
    concerns that observer only: a caller running several observers records ``str(error)`` (one
    line) as that observer's failure and carries on with the others."""


def os_error_text(exc: OSError) -> str:
    """One line for an ``OSError`` of the user's environment: the path(s), then the system's reason.

    ``[Errno 28] No space left on device: 'out/x.csv'`` -> ``out/x.csv: No space left on device``.
    """
    reason = exc.strerror or str(exc) or type(exc).__name__
    paths = [str(p) for p in (exc.filename, getattr(exc, "filename2", None)) if p is not None]
    return f"{' -> '.join(paths)}: {reason}" if paths else f"{type(exc).__name__}: {reason}"

