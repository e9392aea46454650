"""Which files a batch treats as logs, and how result folders are named."""

from __future__ import annotations

from pathlib import Path

from sideslip_cli.batch import find_logs
from sideslip_cli.pipeline import result_folder_names as result_names


def _touch(root: Path, *names: str) -> None:
    for name in names:
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"x")


def test_logs_are_found_by_suffix_and_other_files_ignored(tmp_path: Path) -> None:
    _touch(tmp_path, "a.blf", "b.asc.gz", "c.mcap", "notes.txt", "sideslip.toml", "vehicle.dbc",
           "a.truth.csv", "truth.csv", "d.csv", "sub/e.trc", ".hidden/f.blf", "out/g/timeseries.csv", "out/h.blf")
    logs = find_logs(tmp_path, exclude=[tmp_path / "out"])
    assert [p.relative_to(tmp_path).as_posix() for p in logs] == ["a.blf", "b.asc.gz", "c.mcap", "d.csv", "sub/e.trc"]


def test_pattern_selects_by_glob(tmp_path: Path) -> None:
    _touch(tmp_path, "lc_1.blf", "crc_1.blf", "sub/lc_2.blf", "lc.txt")
    logs = find_logs(tmp_path, pattern="lc_*.blf")
    assert [p.relative_to(tmp_path).as_posix() for p in logs] == ["lc_1.blf", "sub/lc_2.blf"]


def test_a_later_log_with_a_taken_stem_gets_its_folder_in_the_name(tmp_path: Path) -> None:
    _touch(tmp_path, "day1/lc.blf", "day2/lc.blf", "crc.mcap")
    logs = find_logs(tmp_path)
    names = result_names(logs, tmp_path)
    assert sorted(names.values()) == ["crc", "day2__lc", "lc"]
