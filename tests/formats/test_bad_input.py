"""Bad input: one clear line naming the file and what is wrong; partly readable logs yield what they can."""

from __future__ import annotations

import numpy as np
import pytest

from filters.errors import ConfigError, LogError, MissingChannelError, SideslipError
from formats.config import load_config
from formats.importer import import_log

import synth_logs as synth


def _one_line(exc, path):
    assert "\n" not in str(exc) and str(path) in str(exc)


def test_truncated_blf_imports_what_it_can_with_a_warning(tmp_path):
    path = synth.write(tmp_path, "blf")
    cut = tmp_path / "cut.blf"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.7)])
    log = import_log(cut, load_config(tmp_path / "sideslip.toml"))
    assert any("truncated" in w for w in log.warnings)
    assert 0 < log.time_s[-1] < synth.DURATION_S
    expected = synth.truth(log.time_s)["speed"]
    ok = np.isfinite(log.channels["speed"])
    assert ok.sum() > 50
    np.testing.assert_allclose(log.channels["speed"][ok], expected[ok], atol=0.02)


def test_wrong_dbc_says_no_frame_matches_and_lists_the_log_ids(tmp_path):
    path = synth.write(tmp_path, "blf")
    (tmp_path / "synth.dbc").write_text(synth.DBC.replace("BO_ 256 VEH", "BO_ 1000 VEH").replace(
        "BO_ 2566852862 RATES", "BO_ 2566852000 RATES").replace("BO_ 2566852862 3", "BO_ 2566852000 3"))
    with pytest.raises(LogError, match=r"no frame of the log matches the CAN databases \(synth.dbc\).*0x100") as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _one_line(info.value, path)


def test_unparseable_dbc_is_a_config_error(tmp_path):
    path = synth.write(tmp_path, "blf")
    (tmp_path / "synth.dbc").write_text("BO_ this is not a DBC\n SG_ ???")
    with pytest.raises(ConfigError, match="cannot parse the CAN database") as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert info.value.path == tmp_path / "synth.dbc"


@pytest.mark.parametrize("name, content, match", [
    ("noise.blf", bytes(range(256)) * 10, "not a BLF log"),
    ("empty.asc", b"", "the file is empty"),
    ("header-only.asc", b"date Sam Sep 30 15:06:13.191 2017\nbase hex  timestamps absolute\n", "holds no frames"),
    ("text.mcap", b"hello", "not an MCAP file"),
    ("photo.jpg", b"\xff\xd8\xff", "unknown log format '.jpg'"),
    ("garbage.trc", b"\x00\x01\x02 not a trace\n" * 3, "not a readable .trc CAN log"),
    # candump's screen output saved as .log: say what a candump log file looks like
    ("screen.log", b"  can0  100   [8]  6A 22 ED FF FF FF FF FF\n" * 3, r"not a readable .log CAN log .*candump -l"),
])
def test_not_a_log(tmp_path, name, content, match):
    (tmp_path / "sideslip.toml").write_text(synth.CONFIG_CAN)
    (tmp_path / "synth.dbc").write_text(synth.DBC)
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(LogError, match=match) as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _one_line(info.value, path)


@pytest.mark.parametrize("fmt, as_name, found", [
    ("blf", "day1.csv", "a .blf log"),            # before: a ConfigError (exit 2) about its time column
    ("blf", "day1.asc", "a .blf log"),            # before: UnicodeDecodeError in the .asc reader
    ("mcap", "day1.csv", "a .mcap log"),          # before: "its source (can: ...) cannot come from a table log"
    ("mcap", "day1.blf", "a .mcap log"),
    ("table.parquet", "day1.csv", "a .parquet log"),
])
def test_a_log_with_another_format_s_suffix_is_named_by_its_first_bytes(tmp_path, fmt, as_name, found):
    path = synth.write(tmp_path / "src", fmt)
    (tmp_path / "sideslip.toml").write_text((tmp_path / "src" / "sideslip.toml").read_text())
    for dbc in (tmp_path / "src").glob("*.dbc"):
        (tmp_path / dbc.name).write_text(dbc.read_text())
    wrong = tmp_path / as_name
    wrong.write_bytes(path.read_bytes())
    with pytest.raises(LogError, match=f"the file is {found} by its first bytes") as info:
        import_log(wrong, load_config(tmp_path / "sideslip.toml"))
    _one_line(info.value, wrong)
    assert "rename it to end in" in str(info.value)


def test_a_gzip_without_gz_and_a_csv_starting_like_a_signature(tmp_path):
    import gzip

    path = synth.write(tmp_path, "table.csv")
    packed = tmp_path / "packed.csv"
    packed.write_bytes(gzip.compress(path.read_bytes()))
    with pytest.raises(LogError, match="gzip-compressed by its first bytes.*add .gz"):
        import_log(packed, load_config(tmp_path / "sideslip.toml"))
    # a text table whose first column happens to begin with a signature's letters is still a table
    text = path.read_text()
    renamed = tmp_path / "logger.csv"
    renamed.write_text("LOGG" + text)                 # header "LOGGtime,...": a column name, not a BLF
    try:
        import_log(renamed, load_config(tmp_path / "sideslip.toml"))
    except SideslipError as exc:                      # its time column is gone: any complaint but that one
        assert "by its first bytes" not in str(exc)


def test_two_channels_reading_one_source_are_one_warning(tmp_path):
    # a copied line left unchanged: the trailer gets the tractor's gyro, which every check then passes
    path = synth.write(tmp_path, "table.csv")
    config = tmp_path / "sideslip.toml"
    assert not any("read the same source" in w for w in import_log(path, load_config(config)).warnings)
    line = next(l for l in config.read_text().splitlines() if l.startswith("tractor_yaw_rate"))
    config.write_text(config.read_text() + line.replace("tractor_yaw_rate", "trailer_yaw_rate", 1) + "\n")
    shared = [w for w in import_log(path, load_config(config)).warnings if "read the same source" in w]
    assert len(shared) == 1 and shared[0].startswith("tractor_yaw_rate, trailer_yaw_rate read the same source")


def test_missing_file(tmp_path):
    (tmp_path / "sideslip.toml").write_text("")
    with pytest.raises(LogError, match="log file not found"):
        import_log(tmp_path / "nope.blf", load_config(tmp_path / "sideslip.toml"))


def test_missing_required_channel_lists_nearest_signals(tmp_path):
    path = synth.write(tmp_path, "asc")
    toml = tmp_path / "sideslip.toml"
    toml.write_text(synth.CONFIG_CAN.replace('"AngRateZ"', '"AngRate_Z"'))
    with pytest.raises(MissingChannelError) as info:
        import_log(path, load_config(toml))
    text = str(info.value)
    assert "required channel 'tractor_yaw_rate' not found" in text and "RATES.AngRateZ" in text and str(toml) in text
    _one_line(info.value, path)


def test_optional_channel_missing_goes_into_missing_with_the_reason(tmp_path):
    path = synth.write(tmp_path, "table.csv")
    toml = tmp_path / "sideslip.toml"
    toml.write_text(synth.CONFIG_TABLE + 'lateral_speed = { column = "VelLat", unit = "m/s" }\n'
                    'trailer_yaw_rate = { signal = "X", unit = "rad/s" }\n')
    log = import_log(path, load_config(toml))
    assert "column 'VelLat' is not in the table; nearest:" in log.missing["lateral_speed"]
    assert "VelForward" in log.missing["lateral_speed"]
    assert "cannot come from a table log" in log.missing["trailer_yaw_rate"]
    assert "lateral_speed" not in log.channels


@pytest.mark.parametrize("fmt, extra, source", [
    ("table.csv", 'lateral_speed = { column = "VelLat", unit = "m/s" }', "column 'VelLat'"),
    ("asc", 'lateral_speed = { signal = "VelLat", unit = "m/s" }', "signal VelLat"),
    ("mcap", 'lateral_speed = { topic = "/ins", field = "vel.y", unit = "m/s" }', "topic /ins"),
    ("mcap", 'lateral_speed = { topic = "/vehicle", field = "vel_lat", unit = "m/s" }', "field 'vel_lat'"),
])
def test_an_optional_channel_not_in_the_log_is_one_warning_naming_channel_and_source(tmp_path, fmt, extra, source):
    """Today: exit 0 and no warning, the channel silently absent."""
    path = synth.write(tmp_path, fmt)
    toml = tmp_path / "sideslip.toml"
    toml.write_text(toml.read_text() + extra + "\n")
    log = import_log(path, load_config(toml))
    about = [w for w in log.warnings if "lateral_speed" in w]
    assert len(about) == 1 and source in about[0] and "optional channel lateral_speed not used" in about[0], about
    assert "lateral_speed" not in log.channels


@pytest.mark.parametrize("fmt, old, new, source", [
    ("table.csv", '"AngRateZ"', '"AngRate_Z"', "column 'AngRate_Z'"),
    ("asc", '"AngRateZ"', '"AngRate_Z"', "signal AngRate_Z"),
    ("mcap", 'field = "rates[2]"', 'field = "rate[2]"', "field 'rate[2]'"),
])
def test_a_required_channel_not_in_the_log_names_file_channel_source_and_fix(tmp_path, fmt, old, new, source):
    path = synth.write(tmp_path, fmt)
    toml = tmp_path / "sideslip.toml"
    toml.write_text(toml.read_text().replace(old, new))
    with pytest.raises(MissingChannelError) as info:
        import_log(path, load_config(toml))
    text = str(info.value)
    assert str(path) in text and "'tractor_yaw_rate'" in text and source in text and str(toml) in text
    assert "map it in [channels]" in text and "nearest" in text
    _one_line(info.value, path)


def test_a_dbc_with_two_messages_of_one_id_is_a_config_error_not_a_crash(tmp_path):
    """Found by tests/formats/test_fuzz.py (dbc:30, a BO_ line duplicated): KeyError 'AngRateZ' before."""
    path = synth.write(tmp_path, "asc")
    dbc = tmp_path / "synth.dbc"
    lines = dbc.read_text().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if line.startswith("BO_ 2566852862 RATES"))
    dbc.write_text("".join(lines[:at + 1] + lines[at:]))
    with pytest.raises(ConfigError, match=r"messages RATES and RATES have the same id 0x18FF10FE") as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert info.value.path == dbc


@pytest.mark.parametrize("garbage", [b"\x00" * 8, bytes(range(256)) * 4])
def test_a_damaged_mf4_is_one_clean_error_with_nothing_else_on_stderr(tmp_path, caplog, garbage):
    """Found by tests/formats/test_fuzz.py (mf4: 87 of 100 inputs): asammdf logged its errors with
    tracebacks through its own stderr handler, its half-built MDF4's __del__ raised (printed as
    'Exception ignored in'), and both python-can's and asammdf's file handles leaked (ResourceWarning)."""
    import gc
    import sys
    import warnings

    pytest.importorskip("asammdf")
    path = synth.write(tmp_path, "mf4")
    path.write_bytes(path.read_bytes()[:8] + garbage)  # a valid "MDF     " magic, nothing valid after it
    unraisable = []
    previous = sys.unraisablehook
    sys.unraisablehook = unraisable.append
    try:
        with warnings.catch_warnings(record=True) as caught, caplog.at_level("WARNING"):
            warnings.simplefilter("always")
            with pytest.raises(LogError, match="cannot open as a .mf4 CAN log") as info:
                import_log(path, load_config(tmp_path / "sideslip.toml"))
            gc.collect()
    finally:
        sys.unraisablehook = previous
    _one_line(info.value, path)
    assert not caught, [str(w.message) for w in caught]
    assert not [r for r in caplog.records if r.name.startswith(("asammdf", "can"))]
    assert not unraisable


@pytest.mark.parametrize("keep_bytes", [2000, 6000])
def test_a_damaged_unfinalised_mf4_leaves_no_copy_in_the_temporary_folder(tmp_path, monkeypatch, keep_bytes):
    """asammdf copies an unfinalised MF4 (CANedge loggers write them so) into the temporary folder
    and deletes the copy on close; when the copy fails to read, it stayed behind: one file per
    broken log in the user's temporary folder (found in /tmp after the fuzz tests)."""
    import tempfile

    pytest.importorskip("asammdf")
    path = synth.write(tmp_path, "mf4")
    data = bytearray(path.read_bytes())
    data[60] = 1                      # the identification block's id_unfin_flags: not finalised
    path.write_bytes(bytes(data[:keep_bytes]))
    temporary = tmp_path / "temporary"
    temporary.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temporary))
    with pytest.raises(LogError, match="cannot open as a .mf4 CAN log"):
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert list(temporary.iterdir()) == []
    # the same log whole is read, and its copy is gone after the read too
    data_whole = bytearray(synth.write(tmp_path / "whole", "mf4").read_bytes())
    data_whole[60] = 1
    whole = tmp_path / "whole" / "synth.mf4"
    whole.write_bytes(bytes(data_whole))
    assert import_log(whole, load_config(tmp_path / "whole" / "sideslip.toml")).time_s.size > 0
    assert list(temporary.iterdir()) == []


def test_a_dbc_error_is_our_one_line_without_cantools_notes_on_stderr(tmp_path, caplog):
    """Found by tests/formats/test_fuzz.py (dbc:30): cantools logged 'Overwriting message' (stderr)."""
    path = synth.write(tmp_path, "asc")
    dbc = tmp_path / "synth.dbc"
    lines = dbc.read_text().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if line.startswith("BO_ 256 VEH"))
    dbc.write_text("".join(lines[:at + 1] + lines[at:]))
    with caplog.at_level("WARNING"), pytest.raises(ConfigError, match="have the same id 0x100"):
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert not [r for r in caplog.records if r.name.startswith("cantools")]


@pytest.mark.parametrize("fmt, damage", [
    ("asc", lambda line: line.replace(" 1  100 ", " 1  1000000000 ", 1)),     # an id of 37 bits
    ("asc", lambda line: line.replace(" 1  100 ", " 1102170  100 ", 1)),      # a channel no int16 holds
    ("csv", lambda line: line.replace(",0x100,", ",0x1000000000,", 1)),
])
def test_a_damaged_text_line_with_an_impossible_id_or_channel_is_skipped_not_a_crash(tmp_path, fmt, damage):
    """Found by the full fuzz run (asc:651, asc:979, trc:825, can_csv:379/861): OverflowError while packing."""
    path = synth.write(tmp_path, fmt)
    lines = path.read_text().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if (" 1  100 " in line or ",0x100," in line))
    lines[at] = damage(lines[at])
    path.write_text("".join(lines))
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert np.isfinite(log.channels["speed"]).sum() > 500
    if "1102170" not in lines[at]:
        assert any("1 frames with an identifier beyond 29 bits" in w for w in log.warnings), log.warnings


def test_one_frame_with_a_timestamp_days_away_is_an_error_not_a_huge_grid(tmp_path):
    """Found by the full fuzz run (blf:366, a copied chunk gave one frame a time 3 days on): a
    26-million-sample grid for 112 frames (20 s and hundreds of MB per channel) before."""
    import can

    synth.write(tmp_path, "blf")
    path = tmp_path / "outlier.blf"
    messages = synth.can_messages(duration_s=1.0)
    messages[-1].timestamp += 3 * 86400.0
    writer = can.BLFWriter(str(path))
    for m in messages:
        writer.on_message_received(m)
    writer.stop()
    with pytest.raises(LogError, match=r"span 259201 s \(3 days.*so a timestamp is damaged") as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _one_line(info.value, path)


def test_an_extended_message_from_another_source_address_is_named_in_the_missing_channel(tmp_path):
    """The DBC has RATES at SA 0xFE without its J1939 marking; the log's ECU sends it from SA 0x21.
    Before: 'the log does not contain' it, with no word of the id that differs only in its last byte."""
    path = synth.write(tmp_path, "asc")
    dbc = tmp_path / "synth.dbc"
    dbc.write_text("\n".join(line for line in dbc.read_text().splitlines() if "VFrameFormat" not in line) + "\n")
    assert "18FF1021x" in path.read_text()
    with pytest.raises(MissingChannelError) as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert "0x18FF1021" in str(info.value) and "J1939" in str(info.value)
