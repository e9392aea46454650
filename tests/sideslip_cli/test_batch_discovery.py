"""Which files a batch treats as logs, and how result folders are named."""

from __future__ import annotations

from pathlib import Path

from sideslip_cli.batch import SKIP_CONFIG, SKIP_HIDDEN, SKIP_RESULT, SKIP_SUFFIX, SKIP_TRUTH, find_logs, scan_logs
from sideslip_cli.pipeline import result_folder_names as result_names


def _touch(root: Path, *names: str) -> None:
    for name in names:
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"x")


TRUTH_HEADER = "time_s,time_unix_s,beta1_rad,beta2_rad\n0.0,1781602200.0,0.0,0.0\n"


def _truth(root: Path, *names: str) -> None:
    """Truth tables as ``simulate`` writes them (plant.export_csv.write_truth_csv's header)."""
    for name in names:
        (root / name).write_text(TRUTH_HEADER)


def test_logs_are_found_by_suffix_and_other_files_ignored(tmp_path: Path) -> None:
    _touch(tmp_path, "a.blf", "b.asc.gz", "c.mcap", "notes.txt", "sideslip.toml", "vehicle.dbc",
           "d.csv", "sub/e.trc", ".hidden/f.blf", "out/g/timeseries.csv", "out/h.blf")
    _truth(tmp_path, "a.truth.csv", "truth.csv")
    logs = find_logs(tmp_path, exclude=[tmp_path / "out"])
    assert [p.relative_to(tmp_path).as_posix() for p in logs] == ["a.blf", "b.asc.gz", "c.mcap", "d.csv", "sub/e.trc"]


def test_every_suffix_run_reads_is_a_log_suffix_of_batch(tmp_path: Path) -> None:
    # today .pq was read by run (formats.importer) and skipped by batch
    _touch(tmp_path, "a.pq", "b.parquet", "c.csv.gz", "d.MF4", "e.log")
    logs = find_logs(tmp_path)
    assert [p.name for p in logs] == ["a.pq", "b.parquet", "c.csv.gz", "d.MF4", "e.log"]


def test_a_log_named_truth_is_a_log_and_a_simulator_truth_file_is_not(tmp_path: Path) -> None:
    # today any name holding "truth" was skipped, whatever the file was
    _touch(tmp_path, "truth_lap.blf", "ground_truth_run.mcap")
    (tmp_path / "truth_logger.csv").write_text("time,speed,steer\n0.0,1.0,0.0\n")
    _truth(tmp_path, "lap.truth.csv")
    logs = find_logs(tmp_path)
    assert [p.name for p in logs] == ["ground_truth_run.mcap", "truth_lap.blf", "truth_logger.csv"]


def test_what_is_left_out_is_said_with_a_count_and_an_example(tmp_path: Path) -> None:
    _touch(tmp_path, "a.blf", "notes.txt", "photo.jpg", "readme", "sideslip.toml", "db.dbc", "old/rms.csv",
           ".git/config", ".DS_Store")
    _truth(tmp_path, "a.truth.csv", "b.truth.csv", "c.truth.csv")
    scan = scan_logs(tmp_path)
    assert [p.name for p in scan.logs] == ["a.blf"]
    assert {reason: len(paths) for reason, paths in scan.skipped.items()} == {
        SKIP_TRUTH: 3, SKIP_SUFFIX: 3, SKIP_CONFIG: 2, SKIP_RESULT: 1, SKIP_HIDDEN: 2}
    lines = scan.skipped_lines(tmp_path)
    assert lines[0] == f"not taken as logs: 3 {SKIP_TRUTH} (a.truth.csv, b.truth.csv and 1 more)"
    assert any(line.startswith(f"not taken as logs: 1 {SKIP_RESULT} (old/rms.csv)") for line in lines)
    assert len(lines) == 5


def test_pattern_selects_by_glob(tmp_path: Path) -> None:
    _touch(tmp_path, "lc_1.blf", "crc_1.blf", "sub/lc_2.blf", "lc.txt")
    logs = find_logs(tmp_path, pattern="lc_*.blf")
    assert [p.relative_to(tmp_path).as_posix() for p in logs] == ["lc_1.blf", "sub/lc_2.blf"]


def test_a_later_log_with_a_taken_stem_gets_its_folder_in_the_name(tmp_path: Path) -> None:
    _touch(tmp_path, "day1/lc.blf", "day2/lc.blf", "crc.mcap")
    logs = find_logs(tmp_path)
    names = result_names(logs, tmp_path)
    assert sorted(names.values()) == ["crc", "day2__lc", "lc"]


def test_the_same_file_twice_has_one_result_folder_name(tmp_path: Path) -> None:
    _touch(tmp_path, "a/lc.blf", "b/lc.blf")
    log = tmp_path / "a" / "lc.blf"
    again = tmp_path / "b" / ".." / "a" / "lc.blf"         # the same file by another path
    names = result_names([log, again, tmp_path / "b" / "lc.blf"])
    assert names[log] == "lc" and names[again] == "lc"
    assert names[tmp_path / "b" / "lc.blf"] == "b__lc"


def test_a_copy_of_a_log_under_another_name_is_noted_once(tmp_path: Path) -> None:
    import json

    from sideslip_cli.batch import duplicate_log_notes
    from sideslip_cli.pipeline import LogOutcome

    def result(name: str, digest: str, status: str = "done") -> LogOutcome:
        folder = tmp_path / "out" / name
        folder.mkdir(parents=True)
        (folder / "summary.json").write_text(json.dumps({"inputs": [
            {"role": "log", "path": str(tmp_path / "logs" / f"{name}.blf"), "sha256": digest},
            {"role": "config", "path": "sideslip.toml", "sha256": "c" * 64}]}))
        return LogOutcome(log=tmp_path / "logs" / f"{name}.blf", status=status, result_dir=folder)

    outcomes = [result("lc", "a" * 64), result("lc_copy", "a" * 64, "skipped"), result("jturn", "b" * 64),
                LogOutcome(log=tmp_path / "logs" / "bad.blf", status="failed")]
    notes = duplicate_log_notes(outcomes, tmp_path / "logs")
    assert notes == [notes[0]] and notes[0].startswith("lc.blf, lc_copy.blf are the same log (identical SHA-256)")
    assert duplicate_log_notes(outcomes[2:], tmp_path / "logs") == []


def test_long_names_are_cut_to_fit_the_file_system_and_stay_apart(tmp_path: Path) -> None:
    # a 244-byte log name failed at the write ("File name too long": the hidden temporary folder
    # adds ~40-90 bytes); two long names that share their start must not share a folder
    from sideslip_cli.pipeline import MAX_RESULT_FOLDER_BYTES
    a, b = tmp_path / ("ä" * 120 + "_a.csv"), tmp_path / ("ä" * 120 + "_b.csv")
    short = tmp_path / "lc.csv"
    names = result_names([a, b, short])
    assert all(len(n.encode("utf-8")) <= MAX_RESULT_FOLDER_BYTES for n in names.values()), names
    assert names[a] != names[b] and names[a].startswith("ää") and names[short] == "lc"


def test_a_pattern_that_also_matches_config_and_truth_files_takes_the_logs_only(tmp_path: Path) -> None:
    # before: --pattern "lc70/*" took the folder's sideslip.toml, vehicle.toml and truth.csv as logs:
    # three failures and exit 1 for one good log
    _touch(tmp_path, "lc70/lc.csv", "lc70/sideslip.toml", "lc70/vehicle.toml", "lc70/sim.dbc", "lc70/lc.dat",
           "lc70/out/rms.csv")
    _truth(tmp_path, "lc70/truth.csv")
    scan = scan_logs(tmp_path, pattern="lc70/*")
    assert [p.relative_to(tmp_path).as_posix() for p in scan.logs] == ["lc70/lc.csv", "lc70/lc.dat"]
    # (a glob's * matches across folders: lc70/out/rms.csv too)
    assert {reason: len(paths) for reason, paths in scan.skipped.items()} == {SKIP_CONFIG: 3, SKIP_TRUTH: 1,
                                                                              SKIP_RESULT: 1}
