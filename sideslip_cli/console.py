"""How the click layer talks to the user: one-line errors, warnings, exit statuses.

No Python traceback reaches the user unless ``--verbose`` is given. A :class:`SideslipError`
becomes one line on stderr and its class's exit status. What is the user's environment and not a
fault of the tool is said as such, in one line: an ``OSError`` (disk full, permissions) names the
path and the system's reason (exit 1); output piped into a reader that stopped (``| head``)
ends the command quietly (exit 141, as a process killed by SIGPIPE); SIGINT/SIGTERM say
"interrupted" (exit 130/143). Anything else is reported as an internal error (exit 1) with a
hint to rerun with ``--verbose``. :func:`configure_streams` makes stdout and stderr print what
an encoding cannot show as replacement characters instead of failing.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import sys
import traceback
from dataclasses import dataclass
from typing import Any, Callable

import click

from filters.errors import SideslipError, os_error_text

# exit status of a command whose output reader went away (128 + SIGPIPE, what a shell reports)
BROKEN_PIPE_STATUS = 141


@dataclass(frozen=True)
class Settings:
    """Global options of the ``sideslip-cli`` group, stored on the click context (``ctx.obj``)."""

    verbose: bool = False
    quiet: bool = False


def settings() -> Settings:
    ctx = click.get_current_context(silent=True)
    obj = ctx.find_root().obj if ctx is not None else None
    return obj if isinstance(obj, Settings) else Settings()


def error(message: str) -> None:
    """One line on stderr."""
    click.echo(f"error: {message}", err=True)


def warn(message: str) -> None:
    if not settings().quiet:
        click.echo(f"warning: {message}", err=True)


def finding(message: str) -> None:
    """A plausibility finding (filters.plausibility): one line on stderr, ``finding: LOG: ...``."""
    if not settings().quiet:
        click.echo(f"finding: {message}", err=True)


def info(message: str) -> None:
    if not settings().quiet:
        click.echo(message)


def note(message: str) -> None:
    """A remark on stderr (what was left out and why), silent with -q."""
    if not settings().quiet:
        click.echo(f"note: {message}", err=True)


def configure_streams() -> None:
    """Let stdout and stderr replace what their encoding cannot show (a latin-1 or ASCII terminal).

    Log names, manoeuvre names and table headings may hold any character; printing them must
    never fail after the work is done. Streams already writing UTF-8 are left as they are.
    """
    for stream in (sys.stdout, sys.stderr):
        encoding = (getattr(stream, "encoding", None) or "").lower().replace("-", "").replace("_", "")
        reconfigure = getattr(stream, "reconfigure", None)
        if encoding != "utf8" and callable(reconfigure):
            with contextlib.suppress(Exception):
                reconfigure(errors="replace")


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: unwinds like KeyboardInterrupt, so that partial writes are removed."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = signum

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


@contextlib.contextmanager
def interrupts_unwind():
    """While the block runs (main thread only), SIGTERM and SIGINT raise :class:`Interrupted`."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise Interrupted(signum)

    previous = {}
    for name in ("SIGTERM", "SIGINT"):
        signum = getattr(signal, name, None)
        if signum is not None:
            with contextlib.suppress(ValueError, OSError):
                previous[signum] = signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(signum, old)


def _quiet_broken_pipe() -> int:
    """After EPIPE on stdout: point it at /dev/null so the interpreter's final flush stays silent."""
    with contextlib.suppress(Exception):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return BROKEN_PIPE_STATUS


# said on stderr (not with -q) when numba starts compiling an observer kernel the run needs
COMPILE_NOTE = ("note: compiling the observer kernels this run uses with numba (once after an install or upgrade: "
                "a minute or two; later runs load them from numba's cache in about a second)")


@contextlib.contextmanager
def kernel_compilation_notice(engine: str = "auto"):
    """While the block runs, say once on stderr (COMPILE_NOTE) when numba starts compiling an
    observer kernel: the first run after an install or upgrade; then they come from numba's cache."""
    listener = None
    if engine != "numpy" and not settings().quiet:
        try:
            from numba.core import event
        except Exception:      # no numba (the numpy code runs) or a numba that does not import
            event = None
        if event is not None:
            said: list[bool] = []

            class Notice(event.Listener):
                def on_start(self, ev) -> None:
                    dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
                    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
                    if not said and module.startswith("filters.compiled"):
                        said.append(True)
                        click.echo(COMPILE_NOTE, err=True)

                def on_end(self, ev) -> None:
                    pass

            listener = (event, Notice())
    if listener is None:
        yield
        return
    event, notice = listener
    with event.install_listener("numba:compile", notice):
        yield


def report_exception(exc: BaseException) -> int:
    """Print ``exc`` the way users see it and return the exit status it maps to."""
    if settings().verbose:
        traceback.print_exception(exc, file=sys.stderr)
    if isinstance(exc, SideslipError):
        error(str(exc))
        return exc.exit_status
    if isinstance(exc, OSError):  # the user's environment: disk full, permissions, a vanished file
        error(os_error_text(exc))
        return 1
    error(f"internal error: {type(exc).__name__}: {exc} (rerun with --verbose for the traceback)")
    return 1


def handle_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator for command callbacks: errors become one line and an exit status.

    A callback may return an int, used as the exit status (0 when it returns None).
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            with interrupts_unwind():
                status = func(*args, **kwargs)
                with contextlib.suppress(AttributeError, ValueError):
                    sys.stdout.flush()      # a closed pipe shows here, not at interpreter exit
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except BrokenPipeError:
            sys.exit(_quiet_broken_pipe())
        except Interrupted as exc:
            error("interrupted")
            sys.exit(exc.exit_status)
        except KeyboardInterrupt:
            error("interrupted")
            sys.exit(130)
        except Exception as exc:  # noqa: BLE001 - the one place that turns errors into exit codes
            sys.exit(report_exception(exc))
        sys.exit(int(status or 0))

    return wrapper
