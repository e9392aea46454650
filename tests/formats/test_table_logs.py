"""CSV/Parquet tables: the real ReV-StED samples, time columns, repeated names, quoting quirks."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from filters.errors import ConfigError, LogError
from formats.config import load_config
from formats.importer import import_log, log_kind
from formats.table_log import read_table, unique_names

OBD = "uahl-revsted/OBD_Sample.csv"
ADMA = "uahl-revsted/ADMA_data_sample.csv"

OBD_TOML = """[channels]
speed = { column = "speedo_obd", unit = "km/h" }
steer = { column = "SW_pos_obd", unit = "deg", scale = 0.0625 }
tractor_yaw_rate = { column = "yaw_rate", unit = "deg/s" }
tractor_lat_accel = { column = "LatAcc_obd", unit = "m/s^2" }
wheel_speed_1fl = { column = "VelFL_obd", unit = "km/h" }
"""


def test_obd_sample_imports_with_units_converted_once(realdata, tmp_path):
    (tmp_path / "sideslip.toml").write_text(OBD_TOML)
    log = import_log(realdata / OBD, load_config(tmp_path / "sideslip.toml"), wheel_radius_m=0.3)
    raw = pd.read_csv(realdata / OBD)
    # SOURCE.md: 999 rows at 50 Hz, 19.96 s, starting 1716990839.85 (Unix s)
    assert log.start_time_unix_s == pytest.approx(1716990839.85, abs=1e-6)
    assert log.time_s[-1] == pytest.approx(19.96, abs=1e-6) and log.time_s.size == 1997
    # every second grid point is a row: the values are the rows' values in SI (to the float
    # resolution of Unix times, 2.4e-7 s, times the signals' slopes)
    rows = np.rint((raw["INS_time_sec"] - raw["INS_time_sec"].iloc[0]).to_numpy() * 100).astype(int)
    np.testing.assert_allclose(log.channels["speed"][rows], raw["speedo_obd"] / 3.6, rtol=0, atol=1e-5)
    np.testing.assert_allclose(log.channels["tractor_yaw_rate"][rows], np.radians(raw["yaw_rate"]), atol=1e-5)
    np.testing.assert_allclose(log.channels["steer"][rows], np.radians(raw["SW_pos_obd"]) * 0.0625, atol=1e-5)
    np.testing.assert_allclose(log.channels["wheel_speed_1fl"][rows], raw["VelFL_obd"] / 3.6 / 0.3, atol=1e-5)
    # the cornering manoeuvre of SOURCE.md: yaw rate down to -37.1 deg/s
    assert math.degrees(np.nanmin(log.channels["tractor_yaw_rate"])) == pytest.approx(-37.12, abs=0.01)
    assert log.stats["time_column"] == "INS_time_sec" and log.stats["time_unit"] == "s"


def test_adma_sample_with_quoted_rows_and_repeated_names_is_imported(realdata, tmp_path):
    (tmp_path / "sideslip.toml").write_text("""[channels]
speed = { column = "ext_vel_an_x", unit = "m/s" }
lateral_speed = { column = "ext_vel_an_y", unit = "m/s" }
steer = { column = "side_slip_angle", unit = "deg" }
tractor_yaw_rate = { column = "rate_body_hr.z", unit = "deg/s" }
tractor_lat_accel = { column = "acc_body_hr.y", unit = "g" }
tractor_roll_rate = { column = "poi_1.acc_body.x", unit = "g" }
""")
    with pytest.raises(ConfigError, match="tractor_roll_rate: unit 'g' measures acceleration, but "
                                          "tractor_roll_rate needs angular rate"):
        load_config(tmp_path / "sideslip.toml")
    (tmp_path / "sideslip.toml").write_text((tmp_path / "sideslip.toml").read_text().replace(
        'tractor_roll_rate = { column = "poi_1.acc_body.x", unit = "g" }',
        'tractor_roll_rate = { column = "rate_body_hr.x", unit = "deg/s" }'))
    log = import_log(realdata / ADMA, load_config(tmp_path / "sideslip.toml"))
    assert any("wrapped in an extra layer of quotes" in w for w in log.warnings)
    # time: ins_time_msec (GPS ms of week) chosen over the bursty rosbagTimestamp; ~10 s at 100 Hz
    assert log.stats["time_column"] == "ins_time_msec" and log.stats["time_unit"] == "ms"
    assert log.time_s[-1] == pytest.approx(9.98, abs=0.011)
    assert 11.3 <= np.nanmin(log.channels["speed"]) and np.nanmax(log.channels["speed"]) <= 12.8
    assert 0.10 <= np.nanmin(log.channels["lateral_speed"]) and np.nanmax(log.channels["lateral_speed"]) <= 0.23
    assert math.radians(-0.91) < np.nanmin(log.channels["steer"]) < np.nanmax(log.channels["steer"]) < math.radians(-0.24)
    assert np.isfinite(log.channels["tractor_yaw_rate"]).mean() > 0.99


def test_adma_repeated_columns_are_named_after_their_vector_and_section(realdata):
    table = read_table(realdata / ADMA)
    assert len(table.columns) == 344 == len(table.original_names)
    assert {"acc_body_hr.x", "rate_body_hr.z", "ins_vel_frame.y", "poi_1.acc_body.x", "poi_8.side_slip_angle",
            "side_slip_angle", "poi_3.inv_path_radius"} <= set(table.columns)
    # the main-block value and the POI copies are different columns
    np.testing.assert_array_equal(table.columns["side_slip_angle"].shape, (999,))


def test_unique_names_rules():
    assert unique_names(["a", "x", "y", "b", "x", "a", "sec_1", "a", "x"]) == [
        "a", "a.x", "a.y", "b", "b.x", "b.a", "sec_1", "sec_1.a", "sec_1.a.x"]


def test_time_column_choice_and_unit(tmp_path, realdata):
    path = tmp_path / "t.csv"
    pd.DataFrame({"stamp_ms": np.arange(0, 5000, 10), "v": np.arange(500.0)}).to_csv(path, index=False)
    table = read_table(path)
    assert table.time_column == "stamp_ms" and table.time_unit == "ms"
    np.testing.assert_allclose(np.diff(table.time_s), 0.01)
    table = read_table(path, time_column="v", time_unit="s")
    assert table.time_column == "v"
    with pytest.raises(ConfigError, match=r"time_column 'stamp' is not a column of t.csv; nearest: stamp_ms"):
        read_table(path, time_column="stamp")
    # a column of dates and times (the OBD sample's INSTimestamp_ADMA), as UTC
    obd = read_table(realdata / OBD, time_column="INSTimestamp_ADMA")
    assert obd.time_s[0] == pytest.approx(1716990839.85, abs=1e-3)


def test_parquet_and_python_can_csv_are_told_apart(tmp_path):
    frame = pd.DataFrame({"time": np.arange(100) * 0.01, "a": np.arange(100.0)})
    frame.to_parquet(tmp_path / "t.parquet")
    assert log_kind(tmp_path / "t.parquet") == "table"
    frame.to_csv(tmp_path / "t.csv", index=False)
    assert log_kind(tmp_path / "t.csv") == "table"
    (tmp_path / "c.csv").write_text("timestamp,arbitration_id,extended,remote,error,dlc,data\n"
                                    "1.0,0x100,0,0,0,2,AQI=\n")
    assert log_kind(tmp_path / "c.csv") == "can"
    table = read_table(tmp_path / "t.parquet")
    np.testing.assert_array_equal(table.columns["a"], frame["a"])


def test_rows_with_the_wrong_number_of_fields_are_skipped_and_counted(tmp_path):
    path = tmp_path / "ragged.csv"
    path.write_text("time,a,b\n0.0,1,2\n0.1,1\n0.2,3,4\n")
    table = read_table(path)
    assert table.rows == 2 and any("1 rows do not have the header's 3 fields" in w for w in table.warnings)
    bad = tmp_path / "no_time.csv"
    bad.write_text("a;b;c\n0,0;1;2\n")
    with pytest.raises(LogError, match="no time column"):
        read_table(bad)


def test_semicolon_and_tab_tables_with_decimal_commas(tmp_path):
    """A spreadsheet export from a decimal-comma locale: ';'-separated, '1.234,5' numbers."""
    de = tmp_path / "export_de.csv"
    de.write_text("Zeit_s;Geschwindigkeit_kmh;Gierrate;Kommentar\n0,00;80,5;-0,01;a\n0,01;80,6;-1.234,5;b, c\n"
                  "0,02;80,7;0.5;\n", encoding="utf-8")
    table = read_table(de)
    np.testing.assert_allclose(table.time_s, [0.0, 0.01, 0.02])
    np.testing.assert_allclose(table.columns["Geschwindigkeit_kmh"], [80.5, 80.6, 80.7])
    np.testing.assert_allclose(table.columns["Gierrate"], [-0.01, -1234.5, 0.5])
    assert any("';'-separated, with decimal commas in" in w for w in table.warnings)
    # decimal points in a ';' file stay decimal points; a tab-separated file reads the same way
    dots = tmp_path / "dots.csv"
    dots.write_text("time;a\n0.0;1.5\n0.1;2.25\n")
    np.testing.assert_allclose(read_table(dots).columns["a"], [1.5, 2.25])
    tabs = tmp_path / "tabs.tsv.csv"
    tabs.write_text("time\ta\tb\n0.0\t1,5\t2\n0.1\t2,5\t3\n")
    table = read_table(tabs)
    np.testing.assert_allclose(table.columns["a"], [1.5, 2.5])
    assert any("tab-separated" in w for w in table.warnings)
    # a comma file is read as before, without a note
    plain = tmp_path / "plain.csv"
    plain.write_text("time,a\n0.0,1\n0.1,2\n")
    assert not any("separated" in w for w in read_table(plain).warnings)


def test_a_time_column_of_text_no_date_format_fits_is_an_error_without_a_pandas_warning(tmp_path):
    """Found by the full fuzz run (table_csv:228, 5000 random bytes after the header's first 8):
    pandas' 'Could not infer format' UserWarning reached stderr besides the error."""
    import warnings

    from filters.errors import LogError

    path = tmp_path / "log.csv"
    path.write_text("time,speed\n" + "".join(f"{w}x{i},1.0\n" for i, w in enumerate(["ab", "3/4", "mon", "b7"] * 5)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(LogError, match="holds neither numbers nor dates"):
            read_table(path)
    assert not caught, [str(w.message) for w in caught]


@pytest.mark.parametrize("header, units_row, step", [
    ("Time [ms]", None, 1.0),      # a 1 kHz DAQ export: the unit in brackets
    ("t (us)", None, 2000.0),
    ("Zeit in s", None, 0.002),
    ("Time", "ms", 2.0),           # a units row under the header (500 Hz)
    ("Time", "[ms]", 1.0),
    ("Time", None, 1.0),           # no hint at all: a step of 1 is a 1 kHz logger's ms, not a 1 Hz log
])
def test_time_unit_from_brackets_a_units_row_or_a_millisecond_step(tmp_path, header, units_row, step):
    path = tmp_path / "daq.csv"
    n = 200
    lines = [f"{header},speed"] + ([f"{units_row},km/h"] if units_row else [])
    lines += [f"{k * step:g},{k}" for k in range(n)]
    path.write_text("\n".join(lines) + "\n")
    table = read_table(path)
    span_s = table.time_s[-1] - table.time_s[np.isfinite(table.time_s)][0]
    # 200 rows of 1 or 2 ms: 0.2 or 0.4 s, never 200 s
    expected = {"Time [ms]": 0.199, "t (us)": 0.398, "Zeit in s": 0.398}.get(header, (n - 1) * step * 1e-3)
    assert span_s == pytest.approx(expected)
    guessed = [w for w in table.warnings if "median step" in w]
    assert bool(guessed) == (header == "Time" and units_row is None)   # a guess from the step is said


def _dated_table(path, stamps: list[str], delimiter: str = ";", name: str = "Zeitstempel") -> None:
    rows = [f"{name}{delimiter}speed"] + [f"{s}{delimiter}{k},5" if delimiter == ";" else f"{s}{delimiter}{k}.5"
                                          for k, s in enumerate(stamps)]
    path.write_text("\n".join(rows) + "\n")


def test_a_german_date_column_with_decimal_comma_seconds_is_the_time_day_first(tmp_path):
    """'01.06.2026 09:30:00,010' in a ';' export: before, the decimal-comma reading turned it into
    '01062026 09:30:00.010' and no time column was found; pandas alone reads 01.06. as 6 January."""
    from datetime import datetime, timezone

    path = tmp_path / "daq.csv"
    _dated_table(path, [f"01.06.2026 09:30:{k // 100:02d},{k % 100:02d}0" for k in range(300)])
    table = read_table(path)
    assert table.time_column == "Zeitstempel"
    assert table.time_s[0] == pytest.approx(datetime(2026, 6, 1, 9, 30, tzinfo=timezone.utc).timestamp())
    np.testing.assert_allclose(np.diff(table.time_s), 0.01, atol=1e-6)
    np.testing.assert_allclose(table.columns["speed"][:3], [0.5, 1.5, 2.5])


def test_a_time_of_day_without_a_date_makes_up_no_start_date(tmp_path):
    """'09:30:00.010' alone: before, pandas gave it today's date and summary.json a start date."""
    path = tmp_path / "daq.csv"
    _dated_table(path, [f"09:30:{k // 100:02d}.{k % 100:02d}0" for k in range(300)], delimiter=",", name="time")
    table = read_table(path)
    assert table.time_s[0] == pytest.approx(9.5 * 3600)
    np.testing.assert_allclose(np.diff(table.time_s), 0.01, atol=1e-6)
    assert any("without a date" in w for w in table.warnings)


def test_a_windows_1252_export_keeps_its_degree_sign(tmp_path):
    """'Lenkwinkel [°]' written by a Windows DAQ tool as the byte 0xB0: before, the header was read
    as UTF-8 with replacement and the column a user names in sideslip.toml was 'not in the table'."""
    path = tmp_path / "daq.csv"
    path.write_bytes("time;Lenkwinkel [°];Geschw. [km/h]\n".encode("cp1252")
                     + b"".join(f"{k / 100:.2f};{k},5;80\n".replace(".", ",").encode("cp1252") for k in range(50)))
    table = read_table(path)
    assert "Lenkwinkel [°]" in table.columns
    np.testing.assert_allclose(table.columns["Lenkwinkel [°]"][:3], [0.5, 1.5, 2.5])


def test_a_header_or_units_row_unit_that_contradicts_sideslip_toml_is_a_warning(tmp_path):
    """'Speed [km/h]' mapped with unit = "m/s", or a units row saying deg/s for a rad/s mapping:
    before, converted by the wrong factor without a word."""
    path = tmp_path / "daq.csv"
    rows = ["time;Speed [km/h];yaw;steer;ay", "s;km/h;deg/s;deg;m/s²"]
    rows += [f"{k / 100:.2f};{80 + k / 100:.2f};{1 + k / 300:.3f};{k / 30:.2f};0.5".replace(".", ",") for k in range(300)]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    (tmp_path / "sideslip.toml").write_text("""[channels]
speed = { column = "Speed [km/h]", unit = "m/s" }
tractor_yaw_rate = { column = "yaw", unit = "rad/s" }
steer = { column = "steer", unit = "deg" }
tractor_lat_accel = { column = "ay", unit = "m/s^2" }
""")
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    said = [w for w in log.warnings if "sideslip.toml says unit" in w]
    assert len(said) == 2, log.warnings
    assert said[0].startswith("speed:") and "'km/h'" in said[0] and "'m/s'" in said[0]
    assert said[1].startswith("tractor_yaw_rate:") and "'deg/s'" in said[1]
    # sideslip.toml decides: the values are converted as it says
    assert log.channels["speed"][10] == pytest.approx(80.1, abs=1e-6)


def test_thousands_separators_in_a_decimal_comma_file_are_not_decimal_points(tmp_path):
    """'1.500' rpm in a ';' file whose other columns write '0,25': before, read as 1.5 rpm."""
    path = tmp_path / "daq.csv"
    rows = ["time;wheel_rpm;speed"] + [f"{k / 100:.2f}".replace(".", ",") + f";1.{500 + k:03d};{k},25"
                                         for k in range(100)]
    rows.append("1,00;980;100,25")                     # a value under a thousand has no separator
    path.write_text("\n".join(rows) + "\n")
    table = read_table(path)
    np.testing.assert_allclose(table.columns["wheel_rpm"][:3], [1500, 1501, 1502])
    assert table.columns["wheel_rpm"][-1] == 980
    assert any("thousands separator" in w and "wheel_rpm" in w for w in table.warnings)
