"""Atomic writes: results appear whole or not at all, even when the writer is killed."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import pytest

from filters.errors import SideslipError
from report_fixtures import kill_when_ready
from reports.atomic import atomic_directory, atomic_write_bytes, atomic_write_text, remove_stale_temporaries

REPO = Path(__file__).resolve().parents[2]


def _entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_write_text_creates_and_replaces(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    atomic_write_text(target, "first\n")
    assert target.read_text() == "first\n"
    atomic_write_text(target, "second, longer text\n")
    assert target.read_text() == "second, longer text\n"
    assert _entries(tmp_path) == ["a.txt"]  # no temporaries left behind


def test_write_bytes_gets_normal_permissions(tmp_path: Path) -> None:
    target = atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01\x02")
    assert target.read_bytes() == b"\x00\x01\x02"
    # mkstemp makes 0o600 files; a result file gets what open() would give it
    assert target.stat().st_mode & 0o777 == 0o666 & ~_current_umask()


def _current_umask() -> int:
    from reports.atomic import _umask

    return _umask()


def test_write_into_missing_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SideslipError, match="expected an existing folder"):
        atomic_write_text(tmp_path / "nope" / "a.txt", "x")


def test_failed_write_keeps_old_file(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "a.txt"
    atomic_write_text(target, "old")

    def boom(*_args, **_kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new content that never lands")
    assert target.read_text() == "old"
    assert _entries(tmp_path) == ["a.txt"]


def test_directory_appears_only_on_clean_exit(tmp_path: Path) -> None:
    final = tmp_path / "log1"
    with atomic_directory(final) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".log1.tmp-")
        (tmp / "x.csv").write_text("a\n1\n")
        assert not final.exists()  # nothing at the final path while writing
    assert _entries(final) == ["x.csv"]
    assert _entries(tmp_path) == ["log1"]


def test_exception_mid_write_leaves_old_result_untouched(tmp_path: Path) -> None:
    final = tmp_path / "log1"
    with atomic_directory(final) as tmp:
        (tmp / "summary.json").write_text('{"run": 1}')
    with pytest.raises(RuntimeError, match="observer diverged"):
        with atomic_directory(final) as tmp:
            (tmp / "timeseries.csv").write_text("half a fi")
            raise RuntimeError("observer diverged")
    assert _entries(final) == ["summary.json"]
    assert (final / "summary.json").read_text() == '{"run": 1}'
    assert _entries(tmp_path) == ["log1"]  # the temporary folder is gone


def test_exception_on_first_write_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt):
        with atomic_directory(tmp_path / "log1") as tmp:
            (tmp / "a").write_text("x")
            raise KeyboardInterrupt
    assert _entries(tmp_path) == []


def test_replace_swaps_whole_folder(tmp_path: Path) -> None:
    final = tmp_path / "log1"
    with atomic_directory(final) as tmp:
        (tmp / "plots.pdf").write_bytes(b"%PDF old")
        (tmp / "summary.json").write_text("old")
    with atomic_directory(final) as tmp:
        (tmp / "summary.json").write_text("new")
    # the new result replaces the old one entirely: no stale plots.pdf from the earlier run
    assert _entries(final) == ["summary.json"]
    assert (final / "summary.json").read_text() == "new"
    assert _entries(tmp_path) == ["log1"]


def test_a_file_at_the_final_path_is_refused(tmp_path: Path) -> None:
    (tmp_path / "log1").write_text("not a folder")
    with pytest.raises(SideslipError, match="found a file"):
        with atomic_directory(tmp_path / "log1"):
            pass
    assert (tmp_path / "log1").read_text() == "not a folder"


_KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    sys.path.insert(0, sys.argv[2])
    from reports.atomic import atomic_directory
    final = Path(sys.argv[1])
    with atomic_directory(final) as tmp:
        (tmp / "timeseries.csv").write_text("time,beta\\n0,0\\n")
        with open(tmp / "rms.csv", "w") as handle:
            handle.write("log,obs")
            handle.flush()
            print("writing", flush=True)
            time.sleep(60)            # killed here, mid-write
        (tmp / "summary.json").write_text("{}")
""")


def _start_and_kill(final: Path) -> None:
    kill_when_ready([_KILLED_WRITER, str(final), str(REPO)], "writing")


def test_sigkill_mid_write_leaves_no_result_and_next_writer_cleans_up(tmp_path: Path) -> None:
    final = tmp_path / "log1"
    _start_and_kill(final)
    assert not final.exists()
    leftovers = _entries(tmp_path)
    assert len(leftovers) == 1 and leftovers[0].startswith(".log1.tmp-")  # hidden, never a result
    with atomic_directory(final) as tmp:
        (tmp / "summary.json").write_text("{}")
    assert _entries(tmp_path) == ["log1"]  # the dead writer's temporary folder was removed


def test_sigkill_mid_rewrite_keeps_previous_result(tmp_path: Path) -> None:
    final = tmp_path / "log1"
    with atomic_directory(final) as tmp:
        (tmp / "summary.json").write_text('{"finished": true}')
    _start_and_kill(final)
    assert _entries(final) == ["summary.json"]
    assert (final / "summary.json").read_text() == '{"finished": true}'


def test_stale_cleanup_spares_live_writers(tmp_path: Path) -> None:
    final = tmp_path / "log1"
    with atomic_directory(final) as tmp:
        # our own (live) temporary folder must survive a cleanup run by someone else
        assert remove_stale_temporaries(final) == []
        assert tmp.is_dir()



_KILLED_FILE_WRITER = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, sys.argv[2])
    import reports.atomic as atomic

    def stall(fd):
        print("writing", flush=True)
        time.sleep(60)               # killed here: data written to the temp file, not yet renamed

    atomic.os.fsync = stall
    atomic.atomic_write_text(sys.argv[1], "new " * 100000)
""")


def test_sigkill_mid_file_write_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "table.md"
    atomic_write_text(target, "old table\n")
    kill_when_ready([_KILLED_FILE_WRITER, str(target), str(REPO)], "writing")
    assert target.read_text() == "old table\n"
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith(".")] == ["table.md"]
    assert len(list(tmp_path.iterdir())) == 2  # the dead writer's hidden temporary
    atomic_write_text(target, "next table\n")
    assert _entries(tmp_path) == ["table.md"]  # ... removed by the next writer


def test_several_files_appear_together_marker_last_or_the_old_ones_stay(tmp_path: Path, monkeypatch) -> None:
    from reports.atomic import atomic_write_files

    for name, text in (("a.toml", "old a"), ("b.toml", "old b"), ("done.json", "old done")):
        (tmp_path / name).write_text(text)
    written = atomic_write_files(tmp_path, {"done.json": b"new done", "a.toml": b"new a", "b.toml": b"new b"},
                                 marker="done.json")
    assert [p.name for p in written] == ["a.toml", "b.toml", "done.json"]     # the marker goes last
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.toml": "new a", "b.toml": "new b",
                                                                   "done.json": "new done"}
    # an interruption while writing the second file: every old file as it was, no temporary left
    import reports.atomic as atomic

    real = atomic.os.fsync
    calls = []

    def interrupted(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(fd)

    monkeypatch.setattr(atomic.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_files(tmp_path, {"a.toml": b"newer a", "b.toml": b"newer b", "done.json": b"newer"},
                           marker="done.json")
    monkeypatch.undo()
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.toml": "new a", "b.toml": "new b",
                                                                   "done.json": "new done"}
    with pytest.raises(SideslipError, match="existing folder"):
        atomic_write_files(tmp_path / "missing", {"a.toml": b"x"})
