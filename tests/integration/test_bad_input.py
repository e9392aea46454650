"""Bad input: one line on stderr naming the file, exit 1 (log) or 2 (config), no traceback, nothing in --out."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from .conftest import cli, files_under

LOG = "lc60.blf"


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, path)
    path.write_text(text.replace(old, new, 1))


def _break_zero_byte(folder: Path) -> str:
    (folder / LOG).write_bytes(b"")
    return LOG


def _break_garbage(folder: Path) -> str:
    (folder / LOG).write_bytes(bytes(range(256)) * 20)
    return LOG


def _break_empty_csv(folder: Path) -> str:
    (folder / "empty.csv").write_text("")
    return "empty.csv"


def _break_dbc(folder: Path) -> str:
    # every message id moved: the DBC no longer matches the log
    dbc = folder / "sideslip-sim.dbc"
    dbc.write_text(re.sub(r"(?m)^BO_ (\d+)", lambda m: f"BO_ {int(m.group(1)) + 7}", dbc.read_text()))
    return LOG


def _break_signal_typo(folder: Path) -> str:
    _edit(folder / "sideslip.toml", 'signal = "AngRateZ"', 'signal = "AngRatZ"')
    return LOG


def _break_channel_typo(folder: Path) -> str:
    _edit(folder / "sideslip.toml", "tractor_yaw_rate =", "tractor_yaw_rte =")
    return LOG


def _break_kph(folder: Path) -> str:
    _edit(folder / "sideslip.toml", 'unit = "km/h"', 'unit = "kph"')
    return LOG


def _break_negative_mass(folder: Path) -> str:
    _edit(folder / "vehicle.toml", "mass = 7500.0", "mass = -7500.0")
    return LOG


def _break_missing_dbc(folder: Path) -> str:
    (folder / "sideslip-sim.dbc").unlink()
    return LOG


def _break_toml_syntax(folder: Path) -> str:
    (folder / "sideslip.toml").write_text((folder / "sideslip.toml").read_text() + "\n[channels\n")
    return LOG


CASES = [
    # (case, breaker, exit status, a word the message must contain, the file it must name)
    ("zero-byte BLF", _break_zero_byte, 1, "empty", LOG),
    ("garbage BLF", _break_garbage, 1, "LOGG", LOG),
    ("empty CSV", _break_empty_csv, 1, "empty", "empty.csv"),
    ("DBC that does not match", _break_dbc, 1, "databases", LOG),
    ("typo'd signal name", _break_signal_typo, 1, "AngRateZ", "sideslip.toml"),
    ("typo'd channel name", _break_channel_typo, 2, "tractor_yaw_rate", "sideslip.toml"),
    ("unit kph", _break_kph, 2, "km/h", "sideslip.toml"),
    ("negative mass", _break_negative_mass, 2, "mass", "vehicle.toml"),
    ("DBC file missing", _break_missing_dbc, 2, "sideslip-sim.dbc", "sideslip.toml"),
    ("sideslip.toml not TOML", _break_toml_syntax, 2, "TOML", "sideslip.toml"),
]


@pytest.mark.parametrize("case, breaker, status, word, names", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_the_file(blf_copy, tmp_path, case, breaker, status, word, names):
    log = blf_copy / breaker(blf_copy)
    out = tmp_path / "out"
    result = cli("run", log, "--out", out, "--no-plots", "--engine", "numpy", "--observers", "kf")
    assert result.exit_code == status, (case, result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert "Traceback" not in result.stderr + result.stdout
    assert names in lines[0] and word in lines[0], lines[0]
    assert files_under(out) == [], files_under(out)


def test_min_speed_zero_is_refused_with_exit_2_and_nothing_written(blf_copy, tmp_path):
    """min_speed = 0 would put 1/u terms at a standstill: refused (and at the config stage: next test)."""
    _edit(blf_copy / "sideslip.toml", "min_speed = 2.0", "min_speed = 0.0")
    result = cli("run", blf_copy / LOG, "--out", tmp_path / "out", "--no-plots", "--engine", "numpy", "--observers", "kf")
    assert result.exit_code == 2
    assert "Traceback" not in result.stderr and "min_speed" in result.stderr
    assert files_under(tmp_path / "out") == []


def test_min_speed_zero_fails_at_the_config_stage(blf_copy, tmp_path):
    _edit(blf_copy / "sideslip.toml", "min_speed = 2.0", "min_speed = 0.0")
    result = cli("run", blf_copy / LOG, "--out", tmp_path / "out", "--no-plots", "--engine", "numpy", "--observers", "kf")
    assert result.exit_code == 2
    assert ": config:" in result.stderr and "sideslip.toml" in result.stderr, result.stderr


def test_static_loads_that_do_not_carry_the_vehicle_are_rejected(blf_copy, tmp_path):
    vehicle = blf_copy / "vehicle.toml"
    text = vehicle.read_text()
    line = next(l for l in text.splitlines() if l.startswith("tractor_front"))
    vehicle.write_text(text.replace(line, "tractor_front = 6200.0"))  # was ~55.8 kN
    result = cli("run", blf_copy / LOG, "--out", tmp_path / "out", "--no-plots", "--engine", "numpy", "--observers", "kf")
    assert result.exit_code == 2, result.stdout
    assert "vehicle.toml" in result.stderr and "static_loads" in result.stderr
