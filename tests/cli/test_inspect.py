"""``sideslip-cli inspect`` on real logs, with and without a config."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from sideslip_cli.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "formats"))
import synth_logs as synth  # noqa: E402  (the formats tests' synthetic log writer)


def _run(*args):
    result = CliRunner().invoke(main, list(map(str, args)))
    return result.exit_code, result.output


def test_inspect_without_config_lists_raw_ids_with_counts_rates_and_span(realdata):
    code, out = _run("inspect", "--no-config", realdata / "python-can" / "logfile.asc")
    assert code == 0, out
    assert "frames 20, error frames 4, remote frames 4" in out
    assert "0x18EBFF00" in out and "FD len 64" in out
    assert "no sideslip.toml: nothing resolved" in out


def test_inspect_with_database_decodes_j1939_by_pgn(realdata):
    code, out = _run("inspect", "--no-config", "--json", "--database",
                     realdata / "css-electronics" / "CSS-Electronics-SAE-J1939-DEMO.dbc",
                     realdata / "css-electronics" / "LOG" / "11111111" / "00000012" / "00000001.MF4")
    assert code == 0, out
    report = json.loads(out)
    names = {e["name"]: e for e in report["entries"]}
    assert "EEC1" in names["0x0CF00400"]["detail"] and names["0x0CF00400"]["rate_hz"] == pytest.approx(100.0, abs=0.5)
    rpm = next(s for s in report["signals"] if s["signal"] == "EngineSpeed")
    assert 646 < rpm["min"] < rpm["max"] < 654 and rpm["valid"] == 12_719
    assert report["counts"]["frames"] == 57_849
    assert report["duration_s"] == pytest.approx(127.195, abs=0.01)


def test_inspect_with_config_found_beside_the_log_resolves_channels_and_gaps(tmp_path):
    path = synth.write(tmp_path, "blf")
    code, out = _run("inspect", path)
    assert code == 0, out
    assert f"channels (config {tmp_path / 'sideslip.toml'})" in out
    assert "ok       tractor_yaw_rate: CAN RATES.AngRateZ" in out and "(1 gaps)" in out
    assert "not mapped: lateral_speed" in out
    assert "VEH" in out and "RATES" in out


def test_inspect_mcap_topics_and_an_undecodable_one(realdata):
    code, out = _run("inspect", "--no-config", realdata / "rosbag2-mcap" / "bag_with_topics_and_service_events"
                     / "bag_with_topics_and_service_events.mcap")
    assert code == 0, out
    assert "/test_service1/_service_event" in out and "UNDECODABLE" in out and "InvalidFieldDefinition" in out


def test_inspect_table_columns(realdata):
    code, out = _run("inspect", "--no-config", realdata / "uahl-revsted" / "OBD_Sample.csv")
    assert code == 0, out
    assert "rows 999, columns 12, time column INS_time_sec (s)" in out and "50.00 Hz" in out


def test_inspect_errors_are_one_line_with_exit_status(tmp_path):
    code, out = _run("inspect", tmp_path / "missing.blf")
    assert code == 1 and "log file not found" in out and out.count("\n") == 1
    bad = tmp_path / "sideslip.toml"
    bad.write_text("rate = -5\n")
    (tmp_path / "x.csv").write_text("time,a\n0,1\n")
    code, out = _run("inspect", tmp_path / "x.csv")
    assert code == 2 and "rate: expected a number > 0" in out


def test_inspect_without_config_or_database_says_what_to_do_next(tmp_path):
    """A log's first contact: no sideslip.toml and no DBC. Before: 'give --config, or --database',
    no word of init, which writes the sideslip.toml that --config would need."""
    path = synth.write(tmp_path, "blf")
    for beside in ("sideslip.toml", "synth.dbc"):
        (tmp_path / beside).unlink()
    code, out = _run("inspect", path)
    assert code == 0, out
    last = out.strip().splitlines()[-1]
    assert "no CAN database" in last and "--database" in last and f"sideslip-cli init {tmp_path}" in last
    table = tmp_path / "t.csv"
    table.write_text("time_s,yaw\n0,0\n0.01,0\n")
    code, out = _run("inspect", table)
    last = out.strip().splitlines()[-1]
    assert code == 0 and "sideslip-cli init" in last and "columns above" in last and "--database" not in last
