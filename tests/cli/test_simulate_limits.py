"""``simulate``: inputs within the plant's limits, and progress on long simulations.

The fault measured on the code before this: ``simulate --duration 100000`` was accepted and ran
for hours with no output.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from click.testing import CliRunner

from plant.scenarios import LIMITS
from sideslip_cli.cli import main
from sideslip_cli.commands import simulate as simulate_command


@pytest.mark.parametrize("flag, key, value", [
    ("--duration", "duration_s", "100000"),
    ("--speed", "speed_kmh", "400"),
    ("--mu", "mu", "3"),
    ("--radius", "radius_m", "1e6"),
    ("--radius", "radius_m", "2"),
    ("--width", "width_m", "50"),
])
def test_beyond_a_limit_is_a_usage_error_naming_it(tmp_path: Path, flag: str, key: str, value: str) -> None:
    result = CliRunner().invoke(main, ["simulate", "corner", flag, value, "--out", str(tmp_path / "sim")])
    assert result.exit_code == 2
    lo, hi, _unit = LIMITS[key]
    assert flag in result.stderr and f"{lo:g}" in result.stderr.replace(".0<", "<") and f"{hi:g}" in result.stderr
    assert not (tmp_path / "sim").exists()


def test_every_limit_is_inside_what_the_plant_accepts() -> None:
    from filters.errors import ConfigError
    from plant.scenarios import scenario_from_options

    for key, (lo, hi, _unit) in LIMITS.items():
        for value in (lo, hi):
            options = {key: value}
            if key == "turn_in_s":
                options["duration_s"] = hi + 1 if value == hi else 10.0
                if value == hi:
                    with pytest.raises(ConfigError, match="duration_s"):
                        scenario_from_options("corner", **options)
                    continue
            if key == "width_m":
                options["length_m"] = LIMITS["length_m"][1]
            if key == "duration_s":
                options["turn_in_s"] = 0.0
            scenario_from_options("corner", **options)             # the limits themselves are accepted
        with pytest.raises(ConfigError, match=rf"{key} must lie in \[{lo:g}, {hi:g}\]"):
            scenario_from_options("corner", **{key: hi * 1.01 + 1})


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_one_updated_line_on_a_terminal_and_rare_lines_elsewhere() -> None:
    terminal = _Terminal()
    shown = simulate_command.SimulationProgress("Lane change", stream=terminal)
    for second in range(1, 5):
        shown(float(second), 4.0)
    text = terminal.getvalue()
    assert text.count("\r") == 4 and text.endswith("\n") and text.count("\n") == 1
    assert "4 of 4 s simulated (100 %)" in text
    log = io.StringIO()
    plain = simulate_command.SimulationProgress("Lane change", stream=log)
    for second in range(1, 5):
        plain(float(second), 4.0)
    assert log.getvalue() == ""                         # a short simulation says nothing in a log


@pytest.mark.parametrize("quiet", [False, True], ids=["default", "quiet"])
def test_simulate_reports_progress_on_stderr_unless_quiet(tmp_path: Path, monkeypatch, quiet: bool) -> None:
    monkeypatch.setattr(simulate_command.SimulationProgress, "PLAIN_EVERY_S", 0.0)
    args = (["-q"] if quiet else []) + ["simulate", "lane-change", "--duration", "1.5", "--format", "csv",
                                        "--out", str(tmp_path / "sim")]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    if quiet:
        assert result.stderr == "" and result.stdout == ""
    else:
        assert "1 of 1.5 s simulated" in result.stderr
