"""How the click layer talks to the user: one-line errors, warnings, exit statuses.

No Python traceback reaches the user unless ``--verbose`` is given. A :class:`SideslipError`
becomes one line on stderr and its class's exit status; anything else is reported as an internal
error (exit 1) with a hint to rerun with ``--verbose``.
"""

from __future__ import annotations

import contextlib
import functools
import sys
import traceback
from dataclasses import dataclass
from typing import Any, Callable

import click

from filters.errors import SideslipError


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


def info(message: str) -> None:
    if not settings().quiet:
        click.echo(message)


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
    error(f"internal error: {type(exc).__name__}: {exc} (rerun with --verbose for the traceback)")
    return 1


def handle_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator for command callbacks: errors become one line and an exit status.

    A callback may return an int, used as the exit status (0 when it returns None).
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            status = func(*args, **kwargs)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except KeyboardInterrupt:
            error("interrupted")
            sys.exit(130)
        except Exception as exc:  # noqa: BLE001 - the one place that turns errors into exit codes
            sys.exit(report_exception(exc))
        sys.exit(int(status or 0))

    return wrapper
