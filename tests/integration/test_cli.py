"""The commands as a test engineer types them: several logs with one bad, a mixed folder, inspect."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd

from .conftest import cli, files_under

LOG = "lc60.blf"


def _bad_copy(good: Path, target: Path, text: bytes = b"") -> Path:
    shutil.copytree(good, target)
    (target / LOG).write_bytes(text)
    return target / LOG


def test_run_on_several_logs_with_one_bad(blf_copy, tmp_path):
    bad = _bad_copy(blf_copy, tmp_path / "bad")
    out = tmp_path / "out"
    result = cli("run", blf_copy / LOG, bad, "--out", out, "--no-plots", "--engine", "numpy", "--observers", "kf,laukf")
    assert result.exit_code == 1, result.stderr
    errors = [l for l in result.stderr.splitlines() if l.startswith("error")]
    assert len(errors) == 1 and str(bad) in errors[0] and "empty" in errors[0], result.stderr
    assert "Traceback" not in result.stderr
    rms = pd.read_csv(out / "lc60" / "rms.csv")
    assert list(rms["observer"]) == ["kf", "laukf"] and rms["rms_deg"].notna().all()
    assert sorted(p.name for p in (out / "lc60").iterdir()) == ["rms.csv", "summary.json", "timeseries.csv"]


def test_batch_on_a_mixed_folder(blf_folder, tmp_path):
    folder = tmp_path / "campaign"
    shutil.copytree(blf_folder, folder / "good")
    _bad_copy(blf_folder, folder / "broken")
    shutil.copytree(blf_folder, folder / "no_reference")
    cfg = folder / "no_reference" / "sideslip.toml"
    cfg.write_text("\n".join(l for l in cfg.read_text().splitlines() if not l.startswith("lateral_speed")) + "\n")
    (folder / "good" / "notes.txt").write_text("driver: A. Test\n")
    out = tmp_path / "out"
    result = cli("batch", folder, "--out", out, "--no-plots", "--engine", "numpy", "--observers", "kf,laukf", "--jobs", "1")
    assert result.exit_code == 1, result.stderr
    assert "Traceback" not in result.stderr
    failures = pd.read_csv(out / "failures.csv")
    assert list(failures["log"]) == ["broken/lc60.blf"] and list(failures["stage"]) == ["import"]
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(set(summary["log"])) == ["good/lc60.blf", "no_reference/lc60.blf"]
    by_log = summary.set_index(["log", "observer"])["rms_deg"]
    assert by_log["good/lc60.blf"].notna().all() and by_log["no_reference/lc60.blf"].isna().all()
    for name in ("table.csv", "table.md", "report.pdf"):
        assert (out / name).is_file(), name
    # report rebuilds the same table from the finished results alone
    before = (out / "table.csv").read_text()
    (out / "table.csv").unlink()
    assert cli("report", out).exit_code == 0
    assert (out / "table.csv").read_text() == before


def test_batch_error_line_names_the_log_once(blf_folder, tmp_path):
    folder = tmp_path / "campaign"
    _bad_copy(blf_folder, folder / "broken")
    result = cli("batch", folder, "--out", tmp_path / "out", "--no-plots", "--engine", "numpy", "--observers", "kf", "--jobs", "1")
    errors = [l for l in result.stderr.splitlines() if l.startswith("error")]
    assert len(errors) == 1
    assert errors[0].count("lc60.blf") == 1, errors[0]



def test_batch_reports_a_missing_reference_on_stderr(blf_folder, tmp_path):
    folder = tmp_path / "campaign"
    shutil.copytree(blf_folder, folder / "no_reference")
    cfg = folder / "no_reference" / "sideslip.toml"
    cfg.write_text("\n".join(l for l in cfg.read_text().splitlines() if not l.startswith("lateral_speed")) + "\n")
    run = cli("run", folder / "no_reference" / LOG, "--out", tmp_path / "run", "--no-plots", "--engine", "numpy", "--observers", "kf")
    assert run.exit_code == 0 and "lateral_speed" in run.stderr  # run says so
    batch = cli("batch", folder, "--out", tmp_path / "batch", "--no-plots", "--engine", "numpy", "--observers", "kf", "--jobs", "1")
    assert batch.exit_code == 0
    assert "lateral_speed" in batch.stderr, batch.stderr



def test_inspect_with_and_without_config(blf_folder, tmp_path):
    with_config = cli("inspect", blf_folder / LOG)
    assert with_config.exit_code == 0, with_config.stderr
    text = with_config.stdout
    for name in ("speed", "tractor_yaw_rate", "VelocityVehicle", "RateVehicle", "100.00 Hz"):
        assert name in text, name
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(blf_folder / LOG, alone / LOG)
    bare = cli("inspect", alone / LOG)
    assert bare.exit_code == 0, bare.stderr
    assert "0x601" in bare.stdout and "VelocityVehicle" not in bare.stdout
    assert files_under(alone) == [alone / LOG]  # inspect writes nothing


def test_run_keeps_logs_with_the_same_name_apart(blf_folder, tmp_path):
    folder = tmp_path / "days"
    shutil.copytree(blf_folder, folder / "monday")
    shutil.copytree(blf_folder, folder / "tuesday")
    out = tmp_path / "out"
    result = cli("run", folder / "monday" / LOG, folder / "tuesday" / LOG, "--out", out, "--no-plots", "--engine", "numpy",
                 "--observers", "kf")
    if result.exit_code == 2:  # refusing the ambiguity is also a correct answer
        assert "lc60" in result.stderr and files_under(out) == []
        return
    assert result.exit_code == 0
    summaries = sorted(out.rglob("summary.json"))
    assert len(summaries) == 2, summaries


def test_sensitivity_names_the_sweep_not_the_file_for_an_impossible_variant(blf_folder, tmp_path):
    result = cli("sensitivity", blf_folder / LOG, "--parameter", "tractor.mass", "--factors", "0.4,1",
                 "--out", tmp_path / "out", "--no-plots", "--engine", "numpy")
    assert "Traceback" not in result.stderr
    assert "0.4" in result.stderr and "tractor.mass" in result.stderr, result.stderr
