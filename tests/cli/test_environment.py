"""The user's environment is said as such: no "internal error" for a pipe, a terminal or a folder.

Faults measured on the code before this: output piped into a reader that stopped (``| head``)
and a latin-1 terminal ended in "internal error" after the work was done; an --out that cannot
be written into failed each log at its write stage, after the work.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from sideslip_cli import console
from sideslip_cli.cli import main

REPO = Path(__file__).resolve().parents[2]
FAST = ["--observers", "kf", "--no-plots", "--engine", "numpy"]


def _cli(args: list[str], *, env: dict[str, str] | None = None, close_stdout: bool = False,
         cwd: Path = REPO) -> subprocess.CompletedProcess:
    full_env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    proc = subprocess.Popen([sys.executable, "-m", "sideslip_cli", *args], cwd=cwd, env=full_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if close_stdout:
        proc.stdout.close()                     # the reader is gone before anything is written
        err = proc.stderr.read()
        proc.wait(timeout=60)
        return subprocess.CompletedProcess(proc.args, proc.returncode, b"", err)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_output_into_a_closed_pipe_ends_quietly(tmp_path: Path) -> None:
    done = _cli(["init", str(tmp_path / "day")], close_stdout=True)
    assert done.returncode in (0, console.BROKEN_PIPE_STATUS)
    assert done.stderr == b"", done.stderr.decode(errors="replace")
    assert (tmp_path / "day" / "sideslip.toml").is_file()       # the work was done


@pytest.mark.parametrize("env", [{"PYTHONIOENCODING": "latin-1"}, {"PYTHONIOENCODING": "ascii", "LC_ALL": "C"}],
                         ids=["latin-1", "ascii"])
def test_a_terminal_that_cannot_show_a_name_gets_replacement_characters(tmp_path: Path, env) -> None:
    done = _cli(["init", "βeta-μ-day"], env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr.decode(errors="replace")
    assert b"internal error" not in done.stderr
    assert (tmp_path / "βeta-μ-day" / "sideslip.toml").is_file()
    if env["PYTHONIOENCODING"] == "latin-1":
        assert b"?eta-?-day" in done.stdout


@pytest.mark.parametrize("command", ["run", "batch"])
def test_an_out_folder_that_cannot_be_written_is_refused_before_any_work(log_folder: Path, tmp_path: Path,
                                                                         command: str) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "results"                                   # cannot be made, whoever you are
    target = str(next(log_folder.glob("*.blf"))) if command == "run" else str(log_folder)
    result = CliRunner().invoke(main, [command, target, "--out", str(out), *FAST])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert lines == [lines[-1]] and "cannot write into the results folder" in lines[-1], result.stderr
    assert str(out) in lines[-1] and "internal error" not in result.output
    assert "processed" not in result.stdout and "->" not in result.stdout   # no log was run


def test_an_os_error_is_one_line_naming_the_path(capsys) -> None:
    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "out/lc/timeseries.csv")
    assert console.report_exception(full) == 1
    assert capsys.readouterr().err == f"error: out/lc/timeseries.csv: {os.strerror(errno.ENOSPC)}\n"
