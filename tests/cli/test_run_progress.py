"""Progress of ``run`` on stderr: plain lines off a terminal, one redrawn line on it, none with -q
or for a log done within the delay; never on stdout, where the RMS table goes."""

from __future__ import annotations

import io
import time
from pathlib import Path

from click.testing import CliRunner

import sideslip_cli.commands.run as run_command
from sideslip_cli.cli import main


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_per_stage_after_the_delay() -> None:
    stream = io.StringIO()
    with run_command.LogProgress("a.blf", stream=stream, delay_s=0.0, tick_s=0.01) as progress:
        progress.stage("reading the log")
        progress.stage("observer kf (1/2)")
        time.sleep(0.05)                 # the ticks do not repeat a stage that already has its line
        progress.stage("observer fukf (2/2)")
    lines = [line for line in stream.getvalue().splitlines() if not line.startswith("a.blf: starting")]
    assert [line.split(" (")[0] for line in lines] == ["a.blf: reading the log", "a.blf: observer kf",
                                                       "a.blf: observer fukf"]
    assert all(line.endswith(" s)") for line in lines)


def test_nothing_within_the_delay_or_when_quiet() -> None:
    for kwargs in ({"delay_s": 60.0}, {"delay_s": 0.0, "quiet": True}):
        stream = _Terminal()
        with run_command.LogProgress("a.blf", stream=stream, tick_s=0.01, **kwargs) as progress:
            progress.stage("reading the log")
            time.sleep(0.03)
        assert stream.getvalue() == "", kwargs


def test_a_terminal_gets_one_line_redrawn_and_cleared() -> None:
    stream = _Terminal()
    with run_command.LogProgress("a.blf", stream=stream, delay_s=0.0, tick_s=0.01) as progress:
        progress.stage("observer laukf (3/5)")
        time.sleep(0.05)
    text = stream.getvalue()
    assert "\n" not in text and text.count("\r") >= 3
    assert "a.blf: observer laukf (3/5) ... " in text
    assert text.endswith("\r") and text.rsplit("\r", 2)[-2].strip() == ""   # cleared at the end


def test_run_shows_its_stages_on_stderr_only(log_folder: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(run_command, "PROGRESS_DELAY_S", 0.0)
    log = sorted(log_folder.glob("*.blf"))[0]
    args = ["run", str(log), "--out", str(tmp_path / "o"), "--observers", "kf", "--engine", "numpy"]
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    stages = [line.split(": ", 1)[1].rsplit(" (", 1)[0] for line in result.stderr.splitlines()
              if line.startswith(log.name + ": ")]
    assert stages[-4:] == ["reading the log", "observer kf (1/1)", "timeseries.csv", "plots.pdf"], result.stderr
    assert log.name + ": reading" not in result.stdout and "rms_deg" in result.stdout
    quiet = CliRunner().invoke(main, ["-q", *args], catch_exceptions=False)
    assert quiet.exit_code == 0 and quiet.stderr == ""
