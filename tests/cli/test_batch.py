"""``sideslip-cli batch``: failures isolated, resumable after a kill, skip when current, Dask = local."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from sideslip_cli.cli import main
from suite_engine import engine_for

REPO = Path(__file__).resolve().parents[2]


def _fast() -> list[str]:
    """Two observers, no plots, the compiled kernels once cached (suite_engine): batch's own
    behaviour is the subject here, not the observers'."""
    return ["--observers", "kf,laukf", "--no-plots", "--engine", engine_for()]


def _batch(folder: Path, out: Path, *extra: str):
    return CliRunner().invoke(main, ["batch", str(folder), "--out", str(out), "--jobs", "1", *_fast(), *extra])


def _add_bad_logs(folder: Path) -> None:
    (folder / "corrupt.blf").write_bytes(b"\x00garbage" * 50)
    sub = folder / "renamed"
    sub.mkdir()
    source = next(folder.glob("*.blf"))
    shutil.copyfile(source, sub / "missing_steer.blf")
    for name in ("vehicle.toml",) + tuple(p.name for p in folder.glob("*.dbc")):
        shutil.copyfile(folder / name, sub / name)
    text = (folder / "sideslip.toml").read_text()
    lines = [line for line in text.splitlines() if not line.startswith("steer")]
    (sub / "sideslip.toml").write_text("\n".join(lines) + "\n")


def _finished(out: Path) -> list[Path]:
    """Finished per-log results; hidden folders are results still being written (atomic_directory)."""
    return [p for p in out.glob("*/summary.json") if not p.parent.name.startswith(".")]


def _result_files(out: Path) -> dict[str, bytes]:
    keep = ("rms.csv", "timeseries.csv")
    files = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*")
             if p.name in keep and not any(part.startswith(".") for part in p.relative_to(out).parts)}
    files["summary.csv"] = (out / "summary.csv").read_bytes()
    files["table.csv"] = (out / "table.csv").read_bytes()
    return files


def test_bad_logs_go_to_failures_and_the_rest_finish(log_folder: Path, tmp_path: Path) -> None:
    _add_bad_logs(log_folder)
    out = tmp_path / "out"
    result = _batch(log_folder, out)
    assert result.exit_code == 1, result.output
    failures = pd.read_csv(out / "failures.csv")
    assert sorted(failures["log"]) == ["corrupt.blf", "renamed/missing_steer.blf"]
    assert set(failures["stage"]) <= {"import", "config"}
    assert failures["reason"].str.len().min() > 10
    summary = pd.read_csv(out / "summary.csv")
    assert summary["log"].nunique() == 2 and len(summary) == 4
    for name in ("table.csv", "table.md", "report.pdf"):
        assert (out / name).is_file()
    assert "Traceback" not in result.output


def test_second_run_skips_everything_and_changes_nothing(log_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _batch(log_folder, out).exit_code == 0
    before = _result_files(out)
    second = _batch(log_folder, out)
    assert second.exit_code == 0
    assert "2 skipped" in second.output and "0 processed" in second.output, second.output
    assert _result_files(out) == before
    forced = _batch(log_folder, out, "--force")
    assert "2 processed" in forced.output


def test_killed_batch_resumes_to_the_uninterrupted_results(log_folder: Path, tmp_path: Path) -> None:
    # Four logs so that the kill lands part way.
    for i, log in enumerate(sorted(log_folder.glob("*.blf"))):
        shutil.copyfile(log, log.with_name(f"z_copy{i}_{log.name}"))
    reference = tmp_path / "reference"
    assert _batch(log_folder, reference).exit_code == 0

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "sideslip_cli", "-q", "batch", str(log_folder), "--out", str(out),
           "--jobs", "1", *_fast()]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not _finished(out):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = _finished(out)
    assert 1 <= len(finished) < 4, "the kill should land part way through the batch"
    assert not (out / "summary.csv").exists()

    resumed = _batch(log_folder, out)
    assert resumed.exit_code == 0, resumed.output
    assert f"{len(finished)} skipped" in resumed.output
    assert _result_files(out) == _result_files(reference)
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "the killed run's temporaries remain"


def test_dask_executor_gives_the_local_summary(log_folder: Path, tmp_path: Path) -> None:
    import distributed  # the [dask] extra is part of the [test] extra: a missing one fails, never skips

    local = tmp_path / "local"
    assert _batch(log_folder, local).exit_code == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        result = CliRunner().invoke(main, ["batch", str(log_folder), "--out", str(tmp_path / "dask"),
                                           "--executor", "dask", "--scheduler", cluster.scheduler_address, *_fast()])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "dask" / "summary.csv").read_bytes() == (local / "summary.csv").read_bytes()


def test_jobs_below_one_is_bad_usage_not_silently_the_default(log_folder: Path, tmp_path: Path) -> None:
    # before: --jobs 0 and --jobs -3 ran with one process per core, exit 0
    for jobs in ("0", "-3"):
        result = CliRunner().invoke(main, ["batch", str(log_folder), "--out", str(tmp_path / "out"), "--jobs", jobs,
                                           *_fast()])
        assert result.exit_code == 2, result.output
        assert "--jobs" in result.output
        assert not (tmp_path / "out").exists()
    from filters.errors import UsageError
    from sideslip_cli.batch import run_batch
    from sideslip_cli.pipeline import RunOptions

    with pytest.raises(UsageError, match="--jobs must be at least 1"):
        run_batch(log_folder, RunOptions(out_dir=tmp_path / "out"), jobs=0)


def test_a_folder_without_logs_is_bad_usage_and_leaves_no_results_folder(tmp_path: Path) -> None:
    # before: exit 2 "no logs found", and an empty --out folder stayed behind
    empty = tmp_path / "day"
    empty.mkdir()
    (empty / "notes.txt").write_text("nothing here yet\n")
    result = CliRunner().invoke(main, ["batch", str(empty), "--out", str(tmp_path / "out"), *_fast()])
    assert result.exit_code == 2, result.output
    assert "no logs found" in result.output
    assert not (tmp_path / "out").exists()


def test_a_day_without_the_ins_says_so_and_names_the_logs_whose_observers_disagree(tmp_path: Path) -> None:
    """The shipped slip-control braking corner without its INS (lateral_speed unmapped): the table has
    no RMS, so the batch says how many logs had no reference and names the one whose observers
    disagree far beyond their own uncertainties (the KF 1.9 deg off there, the LAUKF 0.7): on the
    first run and on the second, which skips the current result and reads its summary.json."""
    day = tmp_path / "day"
    shutil.copytree(REPO / "examples" / "asc-braking-corner", day)
    config = day / "sideslip.toml"
    config.write_text("".join(line for line in config.read_text().splitlines(keepends=True)
                              if not line.startswith("lateral_speed")))
    for attempt in ("first", "second"):
        result = _batch(day, tmp_path / "out")
        assert result.exit_code == 0, result.output
        assert "1 log(s) without a reference sideslip" in result.output, (attempt, result.output)
        assert "the observers disagree" in result.output and "corner_35kmh_mu015_sc.asc" in result.output, attempt
    assert "skipped" in result.output
