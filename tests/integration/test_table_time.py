"""Time columns of tables from other tools: pandas datetimes in Parquet, a wrong time unit.

Kept safe while the bugs are present: a wrong time base asks for a grid of 6e8-6e11 points. The
Parquet case is checked at ``read_table`` (no grid is made); the wrong-unit case runs the CLI in a
subprocess limited to 4 GiB of address space, so it fails with MemoryError at once instead of
filling the machine (a 6e8-point run was killed by the OOM killer at 24 GB while exploring).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest


CHANNELS = ('[channels]\nspeed = { column = "u", unit = "m/s" }\nsteer = { column = "d", unit = "rad" }\n'
            'tractor_yaw_rate = { column = "r", unit = "rad/s" }\n'
            'tractor_lat_accel = { column = "a", unit = "m/s^2" }\n')
ROWS = 601  # 6 s at 100 Hz


def _frame(time_values) -> pd.DataFrame:
    k = np.arange(ROWS)
    return pd.DataFrame({"time_s": time_values, "u": 20.0 + 0 * k, "d": 0.01 * np.sin(k / 50.0),
                         "r": 0.05 * np.sin(k / 50.0), "a": 1.0 * np.sin(k / 50.0)})


def _folder(tmp_path, table_toml: str):
    (tmp_path / "sideslip.toml").write_text(f"rate = 100\n{table_toml}\n{CHANNELS}")
    return tmp_path


def test_parquet_with_pandas_datetimes(tmp_path):
    from formats.table_log import read_table

    stamps = pd.Timestamp("2026-06-16T09:30:00Z") + pd.to_timedelta(np.arange(ROWS) * 10, unit="ms")
    log = tmp_path / "log.parquet"
    _frame(stamps).to_parquet(log)
    table = read_table(log, time_column="time_s")
    expected = np.array([stamp.timestamp() for stamp in stamps])  # Unix seconds
    np.testing.assert_allclose(table.time_s, expected, rtol=0, atol=1e-6)


def test_iso_text_dates_in_a_csv(tmp_path):
    from formats.config import load_config
    from formats.importer import import_log

    stamps = pd.Timestamp("2026-06-16T09:30:00Z") + pd.to_timedelta(np.arange(ROWS) * 10, unit="ms")
    log = tmp_path / "log.csv"
    _frame(stamps.strftime("%Y-%m-%dT%H:%M:%S.%fZ")).to_csv(log, index=False)
    folder = _folder(tmp_path, '[table]\ntime_column = "time_s"')
    aligned = import_log(log, load_config(folder / "sideslip.toml"))
    assert aligned.time_s.size == ROWS
    assert aligned.start_time_unix_s == pytest.approx(stamps[0].timestamp())


def test_a_wrong_time_unit_is_a_one_line_error(tmp_path):
    t_ns = 1_781_602_200_000_000_000 + np.arange(ROWS) * 10_000_000
    log = tmp_path / "log.csv"
    _frame(t_ns).to_csv(log, index=False)
    folder = _folder(tmp_path, '[table]\ntime_column = "time_s"\ntime_unit = "s"')
    (folder / "vehicle.toml").write_text((__import__("pathlib").Path(__file__).resolve().parents[2]
                                          / "examples" / "vehicle.toml").read_text())
    cfg = folder / "sideslip.toml"
    cfg.write_text('vehicle = "vehicle.toml"\n' + cfg.read_text())
    import resource
    import subprocess
    import sys

    def limit_memory():  # 4 GiB of address space: a runaway grid fails at once
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    result = subprocess.run([sys.executable, "-m", "sideslip_cli", "run", str(log), "--out", str(tmp_path / "out"),
                             "--no-plots", "--observers", "kf"], capture_output=True, text=True, timeout=120,
                            preexec_fn=limit_memory)
    assert result.returncode in (1, 2), result.stderr
    assert "internal error" not in result.stderr and "MemoryError" not in result.stderr, result.stderr
    assert "time_unit" in result.stderr or "time unit" in result.stderr, result.stderr
