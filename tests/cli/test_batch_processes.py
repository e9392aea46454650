"""``batch`` and its processes: workers die with the batch, one writer per --out, stale locks ignored.

The first two faults measured on the code before this: a killed (SIGKILL) or terminated (SIGTERM)
batch left its workers running; they wrote into --out and then waited for work for ever.
"""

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
from sideslip_cli.out_lock import LOCK_FILE

REPO = Path(__file__).resolve().parents[2]
FAST = ["--observers", "kf", "--no-plots", "--engine", "numpy"]
linux_only = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table in /proc")


def _children(pid: int) -> set[int]:
    """Pids whose parent is ``pid`` (from /proc/<pid>/stat)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[1]) == pid:
            found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


def _four_logs(log_folder: Path) -> Path:
    for i, log in enumerate(sorted(log_folder.glob("*.blf"))):
        shutil.copyfile(log, log.with_name(f"z_copy{i}_{log.name}"))
    return log_folder


def _start_batch(folder: Path, out: Path, jobs: int = 2) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sideslip_cli", "-q", "batch", str(folder), "--out", str(out),
           "--jobs", str(jobs), *FAST]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def _wait_for_workers(proc: subprocess.Popen, n: int, timeout_s: float = 60.0) -> set[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        if len(workers) >= n:
            return workers
        time.sleep(0.05)
    raise AssertionError(f"the batch did not start {n} workers (exit {proc.poll()})")


def _partial(out: Path) -> list[str]:
    """Anything in --out that is not a finished result or the batch's own lock file."""
    if not out.is_dir():
        return []
    return sorted(p.name for p in out.iterdir()
                  if p.name != LOCK_FILE and not (p.is_dir() and (p / "summary.json").is_file()))


@linux_only
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_workers_die_with_the_batch_and_leave_only_whole_results(log_folder: Path, tmp_path: Path,
                                                                  signum: int) -> None:
    folder = _four_logs(log_folder)
    out = tmp_path / "out"
    proc = _start_batch(folder, out)
    workers: set[int] = set()
    try:
        workers = _wait_for_workers(proc, 2)
        time.sleep(1.0)                                   # the workers are inside their first logs
        os.kill(proc.pid, signum)                         # the batch alone, not its process group
        proc.wait(timeout=30)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.05)
        survivors = [w for w in workers if _alive(w)]
        assert not survivors, f"workers {survivors} outlived the batch killed by {signal.Signals(signum).name}"
        assert _partial(out) == [], "a partial result or temporary is left in --out"
        if signum == signal.SIGTERM:
            assert proc.returncode == 128 + signal.SIGTERM
            assert "interrupted" in proc.stderr.read()
    finally:
        for pid in workers | {proc.pid}:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait()
    if signum == signal.SIGKILL:
        # the lock of the killed batch (its file remains) does not block the next one
        assert (out / LOCK_FILE).is_file()
        one = sorted(folder.glob("z_copy0_*.blf"))[0].name
        resumed = CliRunner().invoke(main, ["batch", str(folder), "--out", str(out), "--jobs", "1",
                                            "--pattern", one, *FAST])
        assert resumed.exit_code == 0, resumed.output
        assert pd.read_csv(out / "summary.csv")["log"].tolist() == [one]


_HOLDER = """
import sys, time
sys.path.insert(0, sys.argv[2])
from sideslip_cli.out_lock import locked_results_folder
with locked_results_folder(sys.argv[1], "batch"):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_a_second_command_on_a_held_out_folder_fails_at_once_naming_the_holder(log_folder: Path,
                                                                                tmp_path: Path) -> None:
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out), str(REPO)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        log = next(log_folder.glob("*.blf"))
        for args in (["batch", str(log_folder)], ["run", str(log)]):
            started = time.monotonic()
            result = CliRunner().invoke(main, [*args, "--out", str(out), *FAST])
            assert result.exit_code == 2, result.output
            assert time.monotonic() - started < 5.0, "the second command did work before refusing"
            line = result.stderr.strip()
            assert len(line.splitlines()) == 1
            assert f"in use by sideslip-cli batch (pid {holder.pid} on " in line and str(out) in line
        assert [p.name for p in out.iterdir()] == [LOCK_FILE]   # nothing written by the refused commands
    finally:
        holder.kill()
        holder.wait()
    # the holder died without removing its lock file: a stale lock, which does not block
    assert (out / LOCK_FILE).is_file()
    result = CliRunner().invoke(main, ["batch", str(log_folder), "--out", str(out), "--jobs", "1",
                                       "--pattern", log.name, *FAST])
    assert result.exit_code == 0, result.output
    assert not (out / LOCK_FILE).exists(), "the lock file is removed by the batch that held it"
