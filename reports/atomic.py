"""Atomic writes: a result file or a result folder appears whole or not at all.

A batch resumes by looking for finished results. An interrupted run (Ctrl-C, an out-of-memory
kill, a power cut) must therefore never leave something at the final path that looks finished
but is not. Everything is written first under a temporary name *in the same folder* (so the
final ``os.replace`` is a rename within one file system, which POSIX makes atomic), flushed
to disk with ``fsync``, and only then renamed into place.

Temporary names start with a dot and carry the host name and process id
(``.<name>.tmp-<host>-<pid>-<random>``), so readers that skip hidden entries never see them
and a later run can recognise leftovers of a process that died and remove them
(:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path

from filters.errors import SideslipError

_TMP_TAG = ".tmp-"
_OLD_TAG = ".old-"


def _umask() -> int:
    """The process umask, read without changing it (``os.umask`` would be a global side effect)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def _owner_tag() -> str:
    host = socket.gethostname().replace(os.sep, "_").replace("-", "_") or "host"
    return f"{host}-{os.getpid()}-"


def _fsync_directory(folder: Path) -> None:
    """Make a rename inside ``folder`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: temp file beside it, fsync, ``os.replace``.

    An existing file at ``path`` is replaced in one step; readers see the old or the new
    content, never a mixture. Temporaries left by dead writers of ``path`` are removed first. The file gets the usual permissions (0o666 minus the umask).
    Returns ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise SideslipError(
            f"cannot write {path.name}: expected an existing folder, found none",
            path=folder, hint="create the output folder first or choose another --out")
    tmp = _write_temporary(path, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_directory(folder)
    return path


def _write_temporary(path: Path, data: bytes) -> Path:
    """``data`` fsync'd under a temporary name beside ``path`` (the naming of atomic_write_bytes)."""
    remove_stale_temporaries(path)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}{_TMP_TAG}{_owner_tag()}")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return tmp


def atomic_write_files(folder: str | Path, files: dict[str, bytes], *, marker: str | None = None) -> list[Path]:
    """Write several files of one result into ``folder`` together: every file is first written
    whole under a temporary name (the slow part: writing and fsync), and only when all are are they
    renamed into place, in the order given, ``marker`` (the file whose presence marks a finished
    result, e.g. calibration.json) last, an earlier ``marker`` removed just before the first
    rename. An interruption while writing (Ctrl-C, a full disk) leaves the folder exactly as it
    was, an earlier result whole; only one between the renames (microseconds) can leave a mix,
    and then without ``marker``, so never one that looks finished. Returns the final paths."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SideslipError("cannot write the results: expected an existing folder, found none",
                            path=folder, hint="create the output folder first or choose another --out")
    names = [n for n in files if n != marker] + ([marker] if marker in files else [])
    staged: list[tuple[Path, Path]] = []
    try:
        for name in names:
            final = folder / name
            staged.append((_write_temporary(final, files[name]), final))
        if marker is not None:
            (folder / marker).unlink(missing_ok=True)
        for tmp, final in staged:
            os.replace(tmp, final)
    finally:
        for tmp, _final in staged:
            with contextlib.suppress(OSError):
                tmp.unlink()
    _fsync_directory(folder)
    return [final for _tmp, final in staged]


def atomic_write_text(path: str | Path, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`); UTF-8, newlines as given."""
    return atomic_write_bytes(path, text.encode(encoding))


def _fsync_tree(root: Path) -> None:
    """fsync every regular file under ``root`` and every folder, deepest first."""
    for dirpath, _dirnames, filenames in os.walk(root, topdown=False):
        for name in filenames:
            file_path = os.path.join(dirpath, name)
            if os.path.islink(file_path):
                continue
            try:
                fd = os.open(file_path, os.O_RDONLY)
            except OSError:
                continue
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _fsync_directory(Path(dirpath))


def pid_alive(pid: object) -> bool:
    """Whether a process with this pid exists on this host (one owned by another user counts);
    anything but a positive int is no process. The one definition batch, the results-folder lock
    and the stale-temporary sweep use."""
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError and the like: it exists, it belongs to someone else
        return True
    return True
    return True


def remove_stale_temporaries(final: str | Path) -> list[Path]:
    """Remove leftovers of dead writers of ``final`` (temp and moved-aside copies); return them.

    Only entries named for ``final`` by a process on this host that no longer exists are
    removed, so a concurrent writer's work in progress is never touched.
    """
    final = Path(final)
    folder = final.parent
    if not folder.is_dir():
        return []
    host = _owner_tag().split("-", 1)[0]
    removed: list[Path] = []
    for tag in (_TMP_TAG, _OLD_TAG):
        prefix = f".{final.name}{tag}{host}-"
        for entry in folder.iterdir():
            if not entry.name.startswith(prefix):
                continue
            pid_text = entry.name[len(prefix):].split("-", 1)[0]
            if not pid_text.isdigit() or pid_alive(int(pid_text)):
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    entry.unlink()
            removed.append(entry)
    return removed


@contextlib.contextmanager
def atomic_directory(final: str | Path) -> Iterator[Path]:
    """Build a folder under a temporary sibling name and rename it to ``final`` on success.

    Yields a fresh, empty temporary folder beside ``final``. On a clean exit of the ``with``
    block every file in it is fsync'd and the folder is renamed to ``final`` in one step; an
    existing ``final`` is first renamed aside and removed afterwards. If the block raises, the
    temporary folder is removed and ``final`` is left exactly as it was.

    A process killed between the two renames leaves no ``final`` at all (never a partial one):
    the old copy is then under a hidden ``.old-`` name and is cleaned up by the next writer.
    """
    final = Path(final)
    parent = final.parent
    parent.mkdir(parents=True, exist_ok=True)
    if final.exists() and not final.is_dir():
        raise SideslipError(
            f"cannot write results folder {final.name}: expected a folder or nothing, found a file",
            path=final, hint="remove or rename that file, or choose another --out")
    remove_stale_temporaries(final)
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{final.name}{_TMP_TAG}{_owner_tag()}"))
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        yield tmp
        _fsync_tree(tmp)
        if final.exists():
            aside = Path(tempfile.mkdtemp(dir=parent, prefix=f".{final.name}{_OLD_TAG}{_owner_tag()}"))
            os.replace(final, aside)  # an empty folder may be replaced by rename on POSIX
            try:
                os.replace(tmp, final)
            except BaseException:
                with contextlib.suppress(OSError):
                    os.replace(aside, final)  # put the old result back
                raise
            _fsync_directory(parent)
            shutil.rmtree(aside, ignore_errors=True)
        else:
            os.replace(tmp, final)
            _fsync_directory(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
