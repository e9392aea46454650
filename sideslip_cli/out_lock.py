"""The ``--out`` folder of run, batch and report: writable before any work, and one writer at a time.

:func:`locked_results_folder` creates the folder, proves it writable (it creates the lock file
in it) and takes an exclusive lock for as long as the command writes into it. The lock is
``fcntl.flock`` on ``<out>/.sideslip-cli.lock``, which holds one JSON line naming the holder
(pid, host, command, start time) so that a second command can say who it waits for. ``flock``
is released by the kernel when its holder dies, however it dies: a lock left by a dead process
never blocks. Where ``flock`` is missing or refused (Windows, some network file systems) the
holder line alone decides: a live pid on this host holds the folder, anything else is stale.

Both failures are :class:`UsageError` (exit 2): nothing was done, and the fix is a choice of
``--out`` (or waiting), not a change to a log.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
from collections.abc import Iterator
from datetime import datetime, timezone
from pathlib import Path

from filters.errors import UsageError
from reports.atomic import pid_alive

LOCK_FILE = ".sideslip-cli.lock"

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

# flock refused by the file system rather than held by someone else
_NO_FLOCK = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, getattr(errno, "ENOTSUP", errno.EOPNOTSUPP)}


def _holder_text(command: str) -> str:
    return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                       "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}) + "\n"


def _read_holder(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8").strip() or "{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _describe(holder: dict) -> str:
    if not holder:
        return "another sideslip-cli process"
    return (f"sideslip-cli {holder.get('command', '?')} (pid {holder.get('pid', '?')} on "
            f"{holder.get('host', '?')}, started {holder.get('started_utc', '?')})")


    return True


def _in_use(out_dir: Path, holder: dict) -> UsageError:
    return UsageError(f"results folder is in use by {_describe(holder)}", path=out_dir,
                      hint="wait for it to finish or choose another --out")


def _cannot_write(out_dir: Path, exc: OSError) -> UsageError:
    reason = exc.strerror or type(exc).__name__
    return UsageError(f"cannot write into the results folder: {reason}", path=out_dir,
                      hint="choose another --out or fix its permissions (nothing was run)")


def prepare_results_folder(out_dir: Path) -> Path:
    """Create ``out_dir`` (and its parents); a :class:`UsageError` naming it when that is impossible."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError("--out names a file, not a folder", path=out_dir, hint="give a folder for --out")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cannot_write(out_dir, exc) from None
    return out_dir


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.fstat(fd).st_ino == os.stat(path).st_ino
    except OSError:
        return False


@contextlib.contextmanager
def locked_results_folder(out_dir: Path, command: str) -> Iterator[Path]:
    """Hold ``out_dir`` for ``command`` (run, batch, report) while the block runs.

    Raises :class:`UsageError` before the block when the folder cannot be created or written
    into, or when another live process holds it. The lock file is removed on the way out.
    """
    out_dir = prepare_results_folder(out_dir)
    lock = out_dir / LOCK_FILE
    for _attempt in range(5):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise _cannot_write(out_dir, exc) from None
        use_flock = fcntl is not None
        if use_flock:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(lock)
                if holder.get("host") == socket.gethostname() and not pid_alive(holder.get("pid")):
                    # the holder named in the file is dead, and whatever still holds the flock
                    # (a forked worker on its way out after its batch was killed) writes nothing
                    # more: a stale lock does not block
                    use_flock = False
                else:
                    os.close(fd)
                    raise _in_use(out_dir, holder) from None
            except OSError as exc:
                if exc.errno not in _NO_FLOCK:
                    os.close(fd)
                    raise _cannot_write(out_dir, exc) from None
                use_flock = False
        if use_flock and not _same_file(fd, lock):
            os.close(fd)  # the file was removed by its last holder between our open and flock
            continue
        if not use_flock:
            holder = _read_holder(lock)
            if (holder.get("host") == socket.gethostname() and holder.get("pid") != os.getpid()
                    and pid_alive(holder.get("pid"))):
                os.close(fd)
                raise _in_use(out_dir, holder)
        break
    else:  # pragma: no cover - five removals in a row
        raise _in_use(out_dir, _read_holder(lock))
    try:
        try:
            os.ftruncate(fd, 0)
            os.write(fd, _holder_text(command).encode("utf-8"))
        except OSError as exc:  # a full disk or quota: nothing written yet
            raise _cannot_write(out_dir, exc) from None
        yield out_dir
    finally:
        with contextlib.suppress(OSError):
            if _same_file(fd, lock):
                lock.unlink()
        os.close(fd)
