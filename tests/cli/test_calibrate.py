"""``sideslip-cli calibrate``: files that run takes as they are, provenance, refusal, one log by time.

The session's two simulated logs (tests/cli/conftest.py) as CSV tables, with a vehicle file whose
cornering stiffnesses are 40 % too high; the KF at 25 Hz keeps it short.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from filters.tuning import load_tuning
from filters.vehicle import load_vehicle
from sideslip_cli.cli import main
from suite_engine import engine_for

STIFFNESS_KEYS = ("front_cornering_stiffness", "rear_cornering_stiffness", "axle_cornering_stiffness")


def _fast() -> list[str]:
    """The KF at 25 Hz, one iteration, two folds, on suite_engine's choice (the compiled kernels once
    they are cached): calibrate's behaviour is the subject, not the engine's."""
    return ["--observers", "kf", "--engine", engine_for(), "--rate", "25", "--iterations", "1", "--folds", "2"]


@pytest.fixture(scope="session")
def simulated_csv_folder(tmp_path_factory, simulated_runs) -> Path:
    from plant.export import write_suite

    folder = tmp_path_factory.mktemp("sim-csv")
    write_suite(simulated_runs, folder, "csv")
    return folder


def _scale_stiffness(text: str, factor: float) -> str:
    def scaled(m: re.Match) -> str:
        return f"{m.group(1)}{float(m.group(2)) * factor!r}"
    return re.sub(rf"^((?:{'|'.join(STIFFNESS_KEYS)})\s*=\s*)([0-9.eE+]+)", scaled, text, flags=re.M)


@pytest.fixture()
def wrong_folder(tmp_path: Path, simulated_csv_folder: Path) -> Path:
    """The CSV logs with a vehicle.toml 40 % too stiff (and a comment of the user's own)."""
    target = tmp_path / "day"
    shutil.copytree(simulated_csv_folder, target)
    vehicle = target / "vehicle.toml"
    vehicle.write_text("# my own note: tyres as fitted on the test day\n"
                       + _scale_stiffness(vehicle.read_text(encoding="utf-8"), 1.4), encoding="utf-8")
    return target


def _logs(folder: Path) -> list[str]:
    return [str(p) for p in sorted(folder.glob("*.csv")) if not p.name.endswith(".truth.csv")]


def test_calibrated_files_load_and_run_takes_them(wrong_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "cal"
    start_text = (wrong_folder / "vehicle.toml").read_text(encoding="utf-8")
    result = CliRunner().invoke(main, ["calibrate", *_logs(wrong_folder), "--out", str(out), *_fast()])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["calibration.json", "tuning.toml", "vehicle.toml"]
    start = load_vehicle(wrong_folder / "vehicle.toml")
    fitted = load_vehicle(out / "vehicle.toml")
    assert fitted.tractor.front_cornering_stiffness < start.tractor.front_cornering_stiffness
    # only the fitted keys changed: every other value and every comment of the user's file is kept
    before = tomllib.loads(start_text)
    after = tomllib.loads((out / "vehicle.toml").read_text(encoding="utf-8"))
    for table, keys in before.items():
        for key, value in keys.items():
            if key not in STIFFNESS_KEYS:
                assert after[table][key] == value, (table, key)
    text = (out / "vehicle.toml").read_text(encoding="utf-8")
    for line in start_text.splitlines():
        if "#" in line:
            assert line[line.index("#"):] in text
    assert "calibration.json" in text.splitlines()[1]
    assert load_tuning(out / "tuning.toml").calibrated_for == ("kf",)    # the observers whose Q was fitted
    assert "calibration.json" in (out / "tuning.toml").read_text(encoding="utf-8")
    record = json.loads((out / "calibration.json").read_text(encoding="utf-8"))
    logs = _logs(wrong_folder)
    assert [entry["path"] for entry in record["logs"]] == logs
    assert [entry["sha256"] for entry in record["logs"]] == [hashlib.sha256(Path(p).read_bytes()).hexdigest()
                                                            for p in logs]
    assert record["outputs"]["vehicle.toml"] == hashlib.sha256((out / "vehicle.toml").read_bytes()).hexdigest()
    assert record["folds"]["kind"] == "logs" and record["folds"]["count"] == 2
    held = record["held_out_rms_deg"]["kf"]
    assert held["fitted"] <= held["start"]
    assert [s["name"] for s in record["stiffness"]] == ["tractor front", "tractor rear", "trailer"]
    assert all("relative_sigma_curvature" in s for s in record["stiffness"])
    assert "held-out RMS" in result.output and "calibrate:" in result.output   # figures and progress

    # run takes the files as they are: `vehicle = ` in sideslip.toml and --tuning
    config = wrong_folder / "sideslip.toml"
    config.write_text(re.sub(r'^vehicle = .*$', f'vehicle = "{(out / "vehicle.toml").as_posix()}"',
                             config.read_text(encoding="utf-8"), flags=re.M), encoding="utf-8")
    run = CliRunner().invoke(main, ["run", logs[0], "--observers", "kf", "--engine", engine_for(), "--no-plots",
                                    "--tuning", str(out / "tuning.toml"), "--out", str(tmp_path / "run")])
    assert run.exit_code == 0, run.output
    rms = pd.read_csv(next((tmp_path / "run").glob("*/rms.csv")))
    assert rms["rms_deg"].notna().all()
    assert "calibrated for" not in run.output          # only the calibrated observer ran: nothing to say
    summary = json.loads(next((tmp_path / "run").glob("*/summary.json")).read_text(encoding="utf-8"))
    assert load_tuning(out / "tuning.toml").calibrated_vehicle_sha256 == record["outputs"]["vehicle.toml"]
    assert summary["tuning"]["calibrated_vehicle_matches"] is True
    assert "calibrated together with another vehicle file" not in run.output

    # the calibrated tuning with the start vehicle file (last week's tuning on another truck): said
    config.write_text(re.sub(r'^vehicle = .*$', 'vehicle = "vehicle.toml"', config.read_text(encoding="utf-8"),
                             flags=re.M), encoding="utf-8")
    other = CliRunner().invoke(main, ["run", logs[0], "--observers", "kf", "--engine", engine_for(), "--no-plots",
                                      "--tuning", str(out / "tuning.toml"), "--out", str(tmp_path / "run2")])
    assert other.exit_code == 0, other.output
    assert "calibrated together with another vehicle file than" in other.output
    summary = json.loads(next((tmp_path / "run2").glob("*/summary.json")).read_text(encoding="utf-8"))
    assert summary["tuning"]["calibrated_vehicle_matches"] is False


def test_refused_when_worse_on_held_out_data_and_nothing_is_written(tmp_path: Path, simulated_csv_folder: Path) -> None:
    # the true vehicle file; one log's INS lateral speed is scaled by 3 (a wrong unit in the
    # logger): the fold fitted on it moves the vehicle away, the clean log it holds out gets worse
    folder = tmp_path / "day"
    shutil.copytree(simulated_csv_folder, folder)
    logs = _logs(folder)
    frame = pd.read_csv(logs[1])
    frame["ins_vel_lateral_ms"] *= 3.0
    frame.to_csv(logs[1], index=False)
    out = tmp_path / "cal"
    result = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(out), *_fast()])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if "refused" in line]
    assert len(lines) == 1 and "held-out" in lines[0], result.output
    assert not out.exists()      # the folder made for it goes again: nothing in DIR


def test_one_log_is_cross_validated_by_time_blocks(wrong_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "cal"
    log = _logs(wrong_folder)[0]
    result = CliRunner().invoke(main, ["calibrate", log, "--out", str(out), *_fast()])
    assert result.exit_code == 0, result.output
    record = json.loads((out / "calibration.json").read_text(encoding="utf-8"))
    assert record["folds"]["kind"] == "time blocks" and record["folds"]["count"] == 2
    assert record["held_out_rms_deg"]["kf"]["fitted"] < record["held_out_rms_deg"]["kf"]["start"]


def test_bad_options_exit_2(wrong_folder: Path, tmp_path: Path) -> None:
    log = _logs(wrong_folder)[0]
    bad = CliRunner().invoke(main, ["calibrate", log, "--out", str(tmp_path / "x"), "--observers", "ekf"])
    assert bad.exit_code == 2 and "ekf" in bad.output
    bad = CliRunner().invoke(main, ["calibrate", log, "--out", str(tmp_path / "x"), "--folds", "1"])
    assert bad.exit_code == 2 and "--folds" in bad.output
    assert not (tmp_path / "x").exists()


def test_the_same_log_twice_is_refused_not_held_out_against_itself(wrong_folder: Path, tmp_path: Path) -> None:
    # before: two folds "by logs", each holding out a copy of its own training log (held-out RMS =
    # training RMS, folds agreeing to 0.0 %), and the files were written
    log = Path(_logs(wrong_folder)[0])
    copy = wrong_folder / f"copy_of_{log.name}"
    shutil.copyfile(log, copy)
    for second in (log, copy):
        result = CliRunner().invoke(main, ["calibrate", str(log), str(second), "--out", str(tmp_path / "x"), *_fast()])
        assert result.exit_code == 2, result.output
        assert "the same log as" in result.output and "give each log once" in result.output
        assert not (tmp_path / "x").exists()


def test_vehicle_rewrite_changes_only_the_located_values() -> None:
    from filters.calibration_groups import TomlLocation
    from filters.errors import ConfigError
    from sideslip_cli.calibrate import rewrite_vehicle_toml

    text = ("# mine\n[tractor]\nmass = 7500.0   # kg\nfront_cornering_stiffness = 4.5e5   # my tyres\n"
            "[trailer]\nfront_cornering_stiffness = 1.0\n")
    out = rewrite_vehicle_toml(text, {TomlLocation("tractor", "front_cornering_stiffness"): 321000.5}, ["fitted"])
    assert out.splitlines()[0] == "# fitted"
    assert "front_cornering_stiffness = 321000.5   # my tyres" in out
    assert tomllib.loads(out)["trailer"]["front_cornering_stiffness"] == 1.0    # the other table's key kept
    assert tomllib.loads(out)["tractor"]["mass"] == 7500.0 and "# mine" in out
    with pytest.raises(ConfigError, match="cannot find"):
        rewrite_vehicle_toml(text, {TomlLocation("tractor", "rear_cornering_stiffness"): 1.0})


def _hashes(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def test_out_holding_the_users_own_files_is_refused_before_the_fit(wrong_folder: Path, tmp_path: Path) -> None:
    # before: --out the day's folder replaced the start vehicle.toml itself (and a tuning.toml of the
    # user's) with the calibrated ones, exit 0: the file the fit was made from was gone
    logs = _logs(wrong_folder)
    before = _hashes(wrong_folder)
    result = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(wrong_folder), *_fast()])
    assert result.exit_code == 2, result.output
    assert "start vehicle file" in result.output and "choose another --out" in result.output
    assert _hashes(wrong_folder) == before
    # a tuning.toml of the user's own in --out (not written by a calibration) is not replaced either
    out = tmp_path / "mine"
    out.mkdir()
    (out / "tuning.toml").write_text("# my tuning, not a calibration's\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(out), *_fast()])
    assert result.exit_code == 2, result.output
    assert "no calibration wrote" in result.output
    assert sorted(p.name for p in out.iterdir()) == ["tuning.toml"]
    assert (out / "tuning.toml").read_text(encoding="utf-8") == "# my tuning, not a calibration's\n"


def test_an_earlier_calibration_is_replaced_whole_or_kept_whole(wrong_folder: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import tempfile

    logs = _logs(wrong_folder)
    out = tmp_path / "cal"
    first = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(out), *_fast()])
    assert first.exit_code == 0, first.output
    earlier = _hashes(out)
    # Ctrl-C while the second calibration writes its tuning.toml: before, the new vehicle.toml was
    # already in place beside the old tuning.toml and calibration.json was gone (a mixed pair that
    # run and batch take as a calibration); now the earlier calibration stays whole
    real_mkstemp = tempfile.mkstemp

    def interrupted(*args, **kwargs):
        if str(kwargs.get("prefix", "")).startswith(".tuning.toml"):
            raise KeyboardInterrupt
        return real_mkstemp(*args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", interrupted)
    second = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(out), *_fast()])
    assert second.exit_code == 130, second.output
    assert _hashes(out) == earlier
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and "tmp" in p.name]
    monkeypatch.undo()
    # and a calibration's own results are replaced by the next one into the same folder, whole
    third = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(out), *_fast()])
    assert third.exit_code == 0, third.output
    record = json.loads((out / "calibration.json").read_text(encoding="utf-8"))
    now = _hashes(out)
    assert record["outputs"] == {name: now[name] for name in ("vehicle.toml", "tuning.toml")}


def test_every_log_without_the_reference_is_named_at_once(wrong_folder: Path, tmp_path: Path) -> None:
    # before: the first such log stopped it ("noins_a.csv: no sample counts"), the next one only on the next try
    logs = _logs(wrong_folder)
    bad = []
    for i, log in enumerate(logs):
        frame = pd.read_csv(log)
        frame["ins_vel_lateral_ms"] = float("nan")
        target = wrong_folder / f"noins_{i}.csv"
        frame.to_csv(target, index=False)
        bad.append(str(target))
    out = tmp_path / "cal"
    result = CliRunner().invoke(main, ["calibrate", logs[0], *bad, "--out", str(out), *_fast()])
    assert result.exit_code == 1, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"in {len(bad)} of {len(bad) + 1} log(s)" in errors[0], result.output
    assert all(Path(b).name in errors[0] for b in bad) and Path(logs[0]).name not in errors[0]
    assert not out.exists()


def test_logs_of_two_vehicles_are_refused_and_copies_of_one_vehicle_file_are_one_vehicle(
        wrong_folder: Path, tmp_path: Path) -> None:
    # before: a byte-identical vehicle.toml beside each log (as simulate writes them) was "two vehicles"
    logs = _logs(wrong_folder)
    other = tmp_path / "other"
    other.mkdir()
    for name in ("sideslip.toml", "vehicle.toml"):
        shutil.copyfile(wrong_folder / name, other / name)
    moved = other / Path(logs[1]).name
    shutil.move(logs[1], moved)
    out = tmp_path / "cal"
    result = CliRunner().invoke(main, ["calibrate", logs[0], str(moved), "--out", str(out), *_fast()])
    assert result.exit_code == 0, result.output
    # another vehicle (the stiffnesses differ): refused before the fit, nothing written
    vehicle = other / "vehicle.toml"
    vehicle.write_text(_scale_stiffness(vehicle.read_text(encoding="utf-8"), 0.5), encoding="utf-8")
    out2 = tmp_path / "cal2"
    result = CliRunner().invoke(main, ["calibrate", logs[0], str(moved), "--out", str(out2), *_fast()])
    assert result.exit_code == 2, result.output
    assert "the two differ" in result.output and "one vehicle" in result.output
    assert not out2.exists()


def test_a_calibrated_file_that_would_not_read_back_is_never_put_in_place(wrong_folder: Path, tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    # before: the files were written first and read back after, so a vehicle.toml run cannot load
    # stood in --out (with its calibration.json) when the check failed
    import sideslip_cli.calibrate as calibrate_module

    real = calibrate_module.rewrite_vehicle_toml

    def broken(text, values, header=()):
        return re.sub(r"^(front_cornering_stiffness\s*=\s*)\S+", r"\g<1>-1.0", real(text, values, header), flags=re.M)

    monkeypatch.setattr(calibrate_module, "rewrite_vehicle_toml", broken)
    out = tmp_path / "cal"
    result = CliRunner().invoke(main, ["calibrate", *_logs(wrong_folder), "--out", str(out), *_fast()])
    assert result.exit_code == 2, result.output
    assert "front_cornering_stiffness" in result.output
    assert not out.exists()


def test_a_simulator_truth_table_among_the_logs_is_named_before_any_work(wrong_folder: Path, tmp_path: Path) -> None:
    # before: `calibrate day/*.csv` read the logs, then failed on the truth table with "required
    # channel 'speed' not found ... nearest: kingpin_load_N": as if a log's channel map were wrong
    every_csv = [str(p) for p in sorted(wrong_folder.glob("*.csv"))]
    truths = [p for p in every_csv if p.endswith(".truth.csv")]
    assert truths and len(truths) < len(every_csv)
    result = CliRunner().invoke(main, ["calibrate", *every_csv, "--out", str(tmp_path / "cal"), *_fast()])
    assert result.exit_code == 2, result.output
    assert "a truth table of sideslip-cli simulate, not a log" in result.output
    assert all(Path(t).name in result.output for t in truths) and "reading" not in result.output
    assert not (tmp_path / "cal").exists()


def test_a_stiffness_the_logs_do_not_determine_stays_as_the_user_wrote_it(wrong_folder: Path, tmp_path: Path) -> None:
    # short runs with the trailer's sensors unmapped: nothing determines the trailer's stiffness; its
    # line of the user's vehicle.toml stays as written and the header says why
    config = wrong_folder / "sideslip.toml"
    config.write_text(re.sub(r"^trailer_\w+\s*=.*$", "", config.read_text(encoding="utf-8"), flags=re.M),
                      encoding="utf-8")
    logs = _logs(wrong_folder)
    for log in logs:
        frame = pd.read_csv(log)
        t = frame[frame.columns[0]] - frame[frame.columns[0]].iloc[0]
        frame[(t >= 1.0) & (t < 2.5)].to_csv(log, index=False)
    out = tmp_path / "cal"
    result = CliRunner().invoke(main, ["calibrate", *logs, "--out", str(out), *_fast()])
    assert result.exit_code == 0, result.output
    record = json.loads((out / "calibration.json").read_text(encoding="utf-8"))
    kept = [v for v in record["stiffness"] if v["kept_start"]]
    assert [v["name"] for v in kept] == ["trailer"], record["stiffness"]
    start_line = next(line for line in (wrong_folder / "vehicle.toml").read_text(encoding="utf-8").splitlines()
                      if line.startswith("axle_cornering_stiffness"))
    text = (out / "vehicle.toml").read_text(encoding="utf-8")
    assert start_line in text.splitlines()
    assert "kept at the start: not determined by the logs" in text
    assert "not determined" in result.output
