"""sideslip.toml: every key checked, errors name the file and the key; units per dimension."""

from __future__ import annotations

import math
import re

import pytest

from filters.errors import ConfigError, UnitError
from filters.layout import CANONICAL_CHANNELS
from formats.config import find_config, load_config
from formats.importer import to_si
from formats.units import UNITS, parse_unit


def _write(tmp_path, text, name="sideslip.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_full_example_loads_with_paths_relative_to_the_file(tmp_path):
    (tmp_path / "db").mkdir()
    (tmp_path / "db" / "a.dbc").write_text('VERSION ""\n')
    path = _write(tmp_path, """
vehicle = "vehicle.toml"
databases = ["db/a.dbc"]
rate = 50
min_speed = 3.0
[ins]
x = 1.5
z = 0.8
[channels]
speed = { signal = "VelForward", unit = "m/s" }
lateral_speed = { signal = "VelLateral", unit = "m/s", invert = true }
steer = { message = "Steer", signal = "RoadWheelAngle", unit = "deg", scale = 0.0625 }
trailer_yaw_rate = { topic = "/trailer/imu", field = "angular_velocity.z", unit = "rad/s" }
wheel_speed_2rl = { column = "w", unit = "km/h" }
[table]
time_column = "t_ms"
time_unit = "ms"
[[manoeuvre]]
file = "lc.blf"
name = "Lane change"
group = "SC braking"
mu = 0.12
window = [2.0, 14.0]
""")
    c = load_config(path)
    assert c.vehicle_path == tmp_path / "vehicle.toml" and c.databases == (tmp_path / "db" / "a.dbc",)
    assert (c.rate_hz, c.min_speed_m_s, c.ins_offset_m) == (50.0, 3.0, (1.5, 0.0, 0.8))
    assert c.channels["lateral_speed"].invert and c.channels["steer"].scale == 0.0625
    assert c.channels["steer"].describe() == "Steer.RoadWheelAngle"
    assert c.channels["trailer_yaw_rate"].kind == "mcap" and c.channels["wheel_speed_2rl"].kind == "table"
    assert (c.table_time_column, c.table_time_unit) == ("t_ms", "ms")
    m = c.manoeuvre_for(tmp_path / "lc.blf")
    assert m is not None and m.window == (2.0, 14.0) and m.mu == 0.12 and m.group == "SC braking"
    assert c.manoeuvre_for(tmp_path / "other.blf") is None


def test_defaults_and_find_config_in_parents(tmp_path):
    path = _write(tmp_path, "")
    (tmp_path / "a" / "b").mkdir(parents=True)
    log = tmp_path / "a" / "b" / "x.blf"
    log.write_bytes(b"")
    assert find_config(log) == path
    c = load_config(path)
    assert (c.rate_hz, c.min_speed_m_s, c.ins_offset_m, c.channels, c.databases) == (100.0, 2.0, (0.0, 0.0, 0.0), {}, ())
    assert find_config(tmp_path.parent / "nowhere" / "x.blf") is None or find_config(tmp_path.parent / "nowhere" / "x.blf") != path



def test_a_manoeuvre_whose_file_names_no_log_is_offered_for_the_log_it_was_meant_for(tmp_path):
    (tmp_path / "sub").mkdir()
    for name in ("lc_mu080.csv", "lc_01.csv", "sub/lc_02.csv", "jturn.csv"):
        (tmp_path / name).write_text("t\n")
    c = load_config(_write(tmp_path, """
[[manoeuvre]]
file = "lc_mu80.csv"
name = "Lane change (high mu)"
[[manoeuvre]]
file = "lc_02.csv"
"""))
    assert c.manoeuvre_for(tmp_path / "lc_mu080.csv") is None          # the typo: nothing applied...
    assert c.manoeuvre_near_miss(tmp_path / "lc_mu080.csv").name == "Lane change (high mu)"   # ...but said
    assert c.manoeuvre_near_miss(tmp_path / "lc_01.csv") is None       # lc_02.csv is a log below: no typo
    assert c.manoeuvre_near_miss(tmp_path / "jturn.csv") is None       # nothing close
    assert c.manoeuvre_near_miss(tmp_path / "sub" / "lc_02.csv") is None   # matched, not missed


@pytest.mark.parametrize("text, match", [
    ('rate = -1', "rate: expected a number > 0"),
    ('rate = 1e5', "rate: expected at most 2000 Hz, found 100000"),     # before: ran for minutes on a 6 s log
    ('rat = 100', "rat: unknown key; did you mean 'rate'"),
    ('[channels]\nsped = { signal = "a", unit = "m/s" }', r"\[channels\] sped: not a canonical channel name; did you mean 'speed'"),
    ('[channels]\nspeed = { signal = "a" }', r"speed: no unit"),
    ('[channels]\nspeed = { signal = "a", topic = "/t", field = "x", unit = "m/s" }', "exactly one of signal, topic or column"),
    ('[channels]\nspeed = { topic = "/t", unit = "m/s" }', "needs both topic and field"),
    ('[channels]\nspeed = { signal = "a", unit = "m/s", invert = "yes" }', "invert: expected true or false"),
    ('[channels]\nspeed = { signal = "a", unit = "m/s", sign = 1 }', r"speed.sign: unknown key"),
    ('databases = ["missing.dbc"]', "database 'missing.dbc' not found"),
    ('[[manoeuvre]]\nfile = "a.blf"\nwindow = [3, 1]', "start < end"),
    ('[table]\ntime_unit = "min"', r"time_unit: expected one of s, ms, us, ns"),
    ('rate = ', "not valid TOML"),
    ('[channels]\nspeed = { signal = "a", unit = "m/s", bus = "can0" }', r"speed.bus: expected a bus channel number"),
    ('[channels]\nspeed = { column = "a", unit = "m/s", bus = 1 }', r"speed.bus: bus is only for CAN sources"),
])
def test_bad_configs_name_the_file_and_the_key(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(path)
    assert info.value.path == path and info.value.exit_status == 2 and "\n" not in str(info.value)


def test_unknown_canonical_name_lists_the_known_ones(tmp_path):
    path = _write(tmp_path, '[channels]\nbogus_thing = { signal = "a", unit = "m/s" }')
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert all(name in str(info.value) for name in CANONICAL_CHANNELS)


def test_units_unknown_and_wrong_dimension_are_unit_errors(tmp_path):
    with pytest.raises(UnitError, match="unknown unit 'furlong/fortnight'"):
        load_config(_write(tmp_path, '[channels]\nspeed = { signal = "a", unit = "furlong/fortnight" }'))
    with pytest.raises(UnitError, match="unit 'deg/s' measures angular rate, but steer needs angle"):
        load_config(_write(tmp_path, '[channels]\nsteer = { signal = "a", unit = "deg/s" }'))
    # wheel speeds are angular inside but accept a linear unit (divided by the rolling radius)
    assert parse_unit("km/h", canonical="wheel_speed_1fl").dimension == "speed"
    with pytest.raises(UnitError):
        parse_unit("g", canonical="wheel_speed_1fl")


@pytest.mark.parametrize("unit, value, si", [
    ("m/s", 1.0, 1.0), ("km/h", 36.0, 10.0), ("mph", 1.0, 0.44704), ("rad", 1.0, 1.0), ("deg", 180.0, math.pi),
    ("rad/s", 2.0, 2.0), ("deg/s", 90.0, math.pi / 2), ("rpm", 60.0, 2 * math.pi), ("m/s^2", 3.0, 3.0),
    ("g", 1.0, 9.80665),
])
def test_unit_factors(unit, value, si):
    assert value * UNITS[unit].factor == pytest.approx(si, rel=1e-15)


def test_conversion_applies_scale_invert_and_rolling_radius_once():
    from formats.config import ChannelSource

    src = ChannelSource(unit="deg", scale=0.05, invert=True, signal="s")
    assert to_si([100.0], src, "steer", None)[0] == pytest.approx(-math.radians(5.0))
    wheel = ChannelSource(unit="km/h", column="w")
    assert to_si([36.0], wheel, "wheel_speed_1fl", 0.5)[0] == pytest.approx(20.0)  # 10 m/s / 0.5 m


def test_linear_wheel_unit_without_radius_is_a_config_error(tmp_path):
    import numpy as np
    import pandas as pd

    from formats.importer import import_log

    pd.DataFrame({"time": np.arange(10) * 0.1, "v": 1.0, "w": 2.0}).to_csv(tmp_path / "t.csv", index=False)
    path = _write(tmp_path, """[channels]
speed = { column = "v", unit = "m/s" }
steer = { column = "v", unit = "rad" }
tractor_yaw_rate = { column = "v", unit = "rad/s" }
tractor_lat_accel = { column = "v", unit = "m/s^2" }
wheel_speed_1fl = { column = "w", unit = "km/h" }
""")
    with pytest.raises(ConfigError, match="wheel_speed_1fl is in km/h .* no rolling radius"):
        import_log(tmp_path / "t.csv", load_config(path))
    log = import_log(tmp_path / "t.csv", load_config(path), wheel_radius_m=0.5)
    assert log.channels["wheel_speed_1fl"][0] == pytest.approx(2.0 / 3.6 / 0.5)


def test_any_layout_channels_aliases_and_the_sideslip_reference(tmp_path):
    """Unit 1's aliases are stored under tractor_*; trailer2_*, any layout's wheel speeds and a measured
    sideslip are canonical; units are checked per dimension for all of them."""
    c = load_config(_write(tmp_path, """
[channels]
yaw_rate = { column = "r", unit = "deg/s" }
lat_accel = { column = "ay", unit = "g", invert = true }
roll_rate = { column = "p", unit = "deg/s" }
trailer2_yaw_rate = { column = "r3", unit = "rad/s" }
trailer2_lat_accel = { column = "ay3", unit = "m/s^2" }
wheel_speed_1ml = { column = "w1ml", unit = "km/h" }
wheel_speed_3rr = { column = "w3rr", unit = "rpm" }
wheel_speed_1dl = { column = "w1dl", unit = "rad/s" }
sideslip = { column = "beta", unit = "deg" }
"""))
    assert set(c.channels) == {"tractor_yaw_rate", "tractor_lat_accel", "tractor_roll_rate", "trailer2_yaw_rate",
                               "trailer2_lat_accel", "wheel_speed_1ml", "wheel_speed_3rr", "wheel_speed_1dl", "sideslip"}
    assert c.channels["tractor_lat_accel"].invert and c.channels["tractor_lat_accel"].unit == "g"
    assert to_si([1.0], c.channels["sideslip"], "sideslip", None)[0] == pytest.approx(math.pi / 180)
    with pytest.raises(UnitError, match="sideslip"):
        load_config(_write(tmp_path, '[channels]\nsideslip = { column = "b", unit = "deg/s" }\n'))
    with pytest.raises(UnitError, match="trailer2_lat_accel"):
        load_config(_write(tmp_path, '[channels]\ntrailer2_lat_accel = { column = "a", unit = "deg" }\n'))


def test_an_alias_and_its_tractor_name_together_are_an_error(tmp_path):
    path = _write(tmp_path, """
[channels]
tractor_yaw_rate = { column = "r", unit = "deg/s" }
yaw_rate = { column = "r2", unit = "deg/s" }
""")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    text = str(info.value)
    assert "yaw_rate" in text and "tractor_yaw_rate" in text and "sideslip.toml" in text


@pytest.mark.parametrize("name", ["wheel_speed_4fl", "wheel_speed_1xl", "wheel_speed_1f", "trailer3_yaw_rate", "sideslip_deg"])
def test_names_outside_every_layout_are_rejected(tmp_path, name):
    with pytest.raises(ConfigError, match="not a canonical channel name"):
        load_config(_write(tmp_path, f'[channels]\n{name} = {{ column = "x", unit = "rad/s" }}\n'))


def test_a_home_folder_path_is_expanded(tmp_path, monkeypatch):
    """databases = ["~/dbc/x.dbc"]: before, looked for <config folder>/~/dbc/x.dbc."""
    home = tmp_path / "home"
    (home / "dbc").mkdir(parents=True)
    (home / "dbc" / "x.dbc").write_text('VERSION ""\n')
    (home / "vehicle.toml").write_text("")
    monkeypatch.setenv("HOME", str(home))
    day = tmp_path / "day"
    day.mkdir()
    (day / "sideslip.toml").write_text('vehicle = "~/vehicle.toml"\ndatabases = ["~/dbc/x.dbc"]\n')
    config = load_config(day / "sideslip.toml")
    assert config.databases == (home / "dbc" / "x.dbc",) and config.vehicle_path == home / "vehicle.toml"


# --- hand-typed sideslip.toml mistakes (QA round 8) ---

_YAW = '[channels]\nyaw_rate = { column = "r", unit = "rad/s" }\n'


def test_a_utf8_bom_and_crlf_line_endings_load_as_meant(tmp_path):
    path = tmp_path / "sideslip.toml"
    path.write_bytes(("\ufeff" + _YAW).replace("\n", "\r\n").encode("utf-8"))
    assert load_config(path).channels["tractor_yaw_rate"].unit == "rad/s"


def test_a_key_given_twice_says_so(tmp_path):
    path = _write(tmp_path, _YAW + 'yaw_rate = { column = "r2", unit = "rad/s" }\n')
    with pytest.raises(ConfigError, match="given twice"):
        load_config(path)


@pytest.mark.parametrize("text, key, meant", [
    ("rate = \"100\"\n", "rate", "rate = 100 without quotes"),
    ('[channels]\nyaw_rate = { column = "r", unit = "rad/s", invert = "true" }\n', "invert", "invert = true without quotes"),
    ('[channels]\nyaw_rate = { column = "r", unit = "rad/s", scale = "0.01" }\n', "scale", "scale = 0.01 without quotes"),
])
def test_a_quoted_number_or_boolean_is_refused_with_what_to_write(tmp_path, text, key, meant):
    with pytest.raises(ConfigError, match=meant) as info:
        load_config(_write(tmp_path, text))
    assert key in str(info.value) and "sideslip.toml" in str(info.value)


@pytest.mark.parametrize("written, meant", [("deg/sec", "deg/s"), ("kph", "km/h"), ("km/hr", "km/h"),
                                            ("rad/sec", "rad/s"), ("\u00b0/s", "deg/s"), ("DEG/S", "deg/s")])
def test_a_unit_spelt_another_way_is_refused_naming_the_unit_meant(tmp_path, written, meant):
    channel = "speed" if "k" in written else "yaw_rate"
    path = _write(tmp_path, f'[channels]\n{channel} = {{ column = "r", unit = "{written}" }}\n')
    with pytest.raises(UnitError, match=f'did you mean unit = "{re.escape(meant)}"'):
        load_config(path)


def test_mu_as_a_percentage_is_refused_with_the_coefficient(tmp_path):
    path = _write(tmp_path, '[[manoeuvre]]\nfile = "a.csv"\nmu = 80\n')
    with pytest.raises(ConfigError, match=r"mu.*mu = 0\.8"):
        load_config(path)
    assert load_config(_write(tmp_path, '[[manoeuvre]]\nfile = "a.csv"\nmu = 0.8\n')).manoeuvres[0].mu == 0.8


def test_an_ins_offset_in_mm_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"\[ins\] x.*x = 1\.5 if 1500 is in mm \(15 if in cm\)"):
        load_config(_write(tmp_path, "[ins]\nx = 1500\nz = 0.8\n"))
    assert load_config(_write(tmp_path, "[ins]\nx = -1.5\nz = 0.8\n")).ins_offset_m == (-1.5, 0.0, 0.8)


@pytest.mark.parametrize("text, key, where", [
    ('[channels]\nyaw_rate = { column = "r", unit = "rad/s" }\nmin_speed = 3\n', "[channels] min_speed", "top-level key"),
    ("[ins]\nx = 1.0\nrate = 50\n", "[ins] rate", "top-level key"),
    ('[[manoeuvre]]\nfile = "a.csv"\ntime_column = "t"\n', "time_column", "belongs in [table]"),
    ("x = 1.5\n", "x", "belongs in [ins]"),
])
def test_a_key_typed_below_the_wrong_table_says_where_it_belongs(tmp_path, text, key, where):
    """Before: min_speed below [channels] was 'did you mean speed?' (a channel)."""
    with pytest.raises(ConfigError, match=re.escape(where)) as info:
        load_config(_write(tmp_path, text))
    assert key in str(info.value)


def test_a_source_key_is_not_sent_to_another_table(tmp_path):
    path = _write(tmp_path, '[channels]\nyaw_rate = { column = "r", unit = "rad/s", sigal = "x" }\n')
    with pytest.raises(ConfigError, match="did you mean 'signal'"):
        load_config(path)


def test_a_negative_scale_with_invert_is_refused_as_a_double_flip(tmp_path):
    path = _write(tmp_path, '[channels]\nyaw_rate = { column = "r", unit = "deg/s", scale = -1, invert = true }\n')
    with pytest.raises(ConfigError, match="flip the sign twice"):
        load_config(path)
    one_flip = _write(tmp_path, '[channels]\nyaw_rate = { column = "r", unit = "deg/s", scale = -1 }\n')
    assert load_config(one_flip).channels["tractor_yaw_rate"].scale == -1.0
