"""One clock per log: a clock that jumps back is an error, duplicates keep one sample, never an average."""

from __future__ import annotations

import re

import numpy as np
import pytest

from filters.errors import ClockJumpError
from formats.align import align_series, find_clock_jump, make_grid
from formats.config import load_config
from formats.importer import import_log

import synth_logs as synth

JUMP_AT_S, JUMP_S = 4.0, 3.0  # from 4 s on, the logger's clock reads 3 s less (a resync)


def _jumped(t_rel: np.ndarray) -> np.ndarray:
    return np.where(t_rel >= JUMP_AT_S, t_rel - JUMP_S, t_rel)


def _assert_names_the_jump(exc: ClockJumpError, path) -> None:
    text = str(exc)
    assert "\n" not in text and str(path) in text
    back = float(re.search(r"jumps back ([0-9.]+) s", text).group(1))
    assert JUMP_S - 0.03 <= back <= JUMP_S          # the size (one sample period short at most)
    start = float(re.search(r"from t = ([0-9.]+) s", text).group(1))
    assert JUMP_AT_S - 0.03 <= start <= JUMP_AT_S   # and the time, in s from the log's start


def test_a_clock_jump_back_in_an_asc_log_is_one_clear_error(tmp_path):
    """Today: 38 warnings and the samples of two moments averaged into one record."""
    path = synth.write(tmp_path, "asc")
    out = []
    for line in path.read_text().splitlines(keepends=True):
        m = re.match(r"^(\s*)(\d+\.\d+)( \d .*)$", line, re.S)
        if m and float(m.group(2)) >= JUMP_AT_S:
            line = f"{m.group(1)}{float(m.group(2)) - JUMP_S:.6f}{m.group(3)}"
        out.append(line)
    path.write_text("".join(out))
    with pytest.raises(ClockJumpError) as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _assert_names_the_jump(info.value, path)


def test_a_clock_jump_back_in_a_blf_log_is_an_error(tmp_path):
    import can

    synth.write(tmp_path, "blf")  # the DBC and sideslip.toml
    path = tmp_path / "jump.blf"
    writer = can.BLFWriter(str(path))
    for m in synth.can_messages():
        m.timestamp = synth.START_UNIX_S + float(_jumped(np.array(m.timestamp - synth.START_UNIX_S)))
        writer.on_message_received(m)
    writer.stop()
    with pytest.raises(ClockJumpError) as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _assert_names_the_jump(info.value, path)


def test_a_clock_jump_back_in_a_table_names_the_line(tmp_path):
    path = synth.write(tmp_path, "table.csv")
    frame = synth.table_frame()
    rel = frame["time"].to_numpy() - synth.START_UNIX_S
    frame["time"] = synth.START_UNIX_S + _jumped(rel)
    frame.to_csv(path, index=False, float_format="%.9f")
    with pytest.raises(ClockJumpError, match=r"the time column 'time'.*\(line (\d+)\)") as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _assert_names_the_jump(info.value, path)
    line = int(re.search(r"\(line (\d+)\)", str(info.value)).group(1))
    assert line == 2 + int(np.argmax(rel >= JUMP_AT_S))  # header on line 1, rows from line 2


def test_a_clock_jump_back_in_an_mcap_log_is_an_error(tmp_path):
    from mcap.reader import make_reader
    from mcap.writer import Writer

    original = synth.write(tmp_path, "mcap")
    path = tmp_path / "jump.mcap"
    with open(original, "rb") as src, open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="sideslip tests")
        schema = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        ids = {}
        for _, channel, message in make_reader(src).iter_messages():
            if channel.topic not in ids:
                ids[channel.topic] = w.register_channel(topic=channel.topic, message_encoding="json", schema_id=schema)
            rel = message.log_time / 1e9 - synth.START_UNIX_S
            ns = int(round((synth.START_UNIX_S + float(_jumped(np.array(rel)))) * 1e9))
            w.add_message(ids[channel.topic], log_time=ns, publish_time=ns, data=message.data)
        w.finish()
    with pytest.raises(ClockJumpError) as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    _assert_names_the_jump(info.value, path)


def test_two_swapped_frames_are_reordering_not_a_clock_jump():
    t = np.arange(0.0, 1.0, 0.01)
    t[[40, 41]] = t[[41, 40]]
    assert find_clock_jump(t) is None
    t[60:] -= 0.5
    jump = find_clock_jump(t)
    assert jump is not None and jump.index == 60 and jump.back_s == pytest.approx(0.49)
    late = np.arange(0.0, 1.0, 0.01)
    late = np.concatenate([late[:20], late[40:70], late[20:40], late[70:]])  # a block written late
    assert find_clock_jump(late) is None


# -- duplicates ------------------------------------------------------------------------------------
def test_conflicting_duplicates_keep_the_first_sample_never_an_average():
    t = np.arange(0.0, 1.0, 0.01)
    v = 10.0 + 0.0 * t
    t_dup = np.concatenate([t, t[50:60]])            # ten samples repeated later in the file ...
    v_dup = np.concatenate([v, np.zeros(10)])        # ... with another value (0: the speed would halve)
    out, info = align_series(t_dup, v_dup, make_grid(0.0, 0.99, 100.0), 100.0)
    np.testing.assert_array_equal(out, 10.0)
    assert info.duplicates == 10 and info.conflicting == 10 and info.conflict_max == 10.0
    same, info = align_series(np.concatenate([t, t[50:60]]), np.concatenate([v, v[50:60]]),
                              make_grid(0.0, 0.99, 100.0), 100.0)
    assert info.duplicates == 10 and info.conflicting == 0


def test_duplicate_frames_with_other_values_keep_the_first_and_say_so_once_per_channel(tmp_path):
    """Today: averaged (the speed halves) and reported as 'averaged'."""
    path = synth.write(tmp_path, "asc")
    lines = path.read_text().splitlines(keepends=True)
    copies = []
    for line in lines:
        m = re.match(r"^\s*(\d+\.\d+) 1\s+100\s+Rx\s+d 8 (.*)$", line)
        if m and 2.0 <= float(m.group(1)) < 2.5:  # VEH frames: a copy with speed 0 km/h after each
            copies.append((line, line.replace(m.group(2), "00 00 " + m.group(2)[6:])))
    text = "".join(lines)
    for line, copy in copies:
        text = text.replace(line, line + copy, 1)
    path.write_text(text)
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    about = [w for w in log.warnings if w.startswith("speed:")]
    assert len(about) == 1 and "first in the file was kept" in about[0] and "average" in about[0]
    truth = synth.truth(log.time_s)["speed"]
    window = (log.time_s >= 2.0) & (log.time_s < 2.5)
    np.testing.assert_allclose(log.channels["speed"][window], truth[window], atol=0.01)
    assert log.stats["channels"]["speed"]["conflicting_duplicates"] == len(copies)


def test_identical_duplicate_frames_are_dropped_silently(tmp_path):
    path = synth.write(tmp_path, "asc")
    lines = path.read_text().splitlines(keepends=True)
    doubled = [x for line in lines for x in ((line, line) if re.match(r"^\s*[0-9.]+ 1\s+100\s+Rx", line) else (line,))]
    path.write_text("".join(doubled))
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert not [w for w in log.warnings if "timestamp" in w or "duplicate" in w]
    assert log.stats["channels"]["speed"]["duplicates"] == 301
    truth = synth.truth(log.time_s)["speed"]
    ok = np.isfinite(log.channels["speed"])
    np.testing.assert_allclose(log.channels["speed"][ok], truth[ok], atol=0.01)


def test_a_block_of_rows_written_late_is_sorted_not_a_clock_jump(tmp_path):
    """One clock, rows out of order (a block moved later in the file): sorting restores the truth."""
    path = synth.write(tmp_path, "table.csv")
    frame = synth.table_frame()
    rows = list(range(len(frame)))
    order = rows[:100] + rows[150:400] + rows[100:150] + rows[400:]
    frame.iloc[order].to_csv(path, index=False, float_format="%.9f")
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert any("out of order; samples were sorted" in w for w in log.warnings)
    truth = synth.truth(log.time_s)["speed"]
    ok = np.isfinite(log.channels["speed"])
    np.testing.assert_allclose(log.channels["speed"][ok], truth[ok], atol=1e-6)
    assert ok.sum() > 550


@pytest.mark.parametrize("fmt", ["table.csv", "asc"])
def test_a_block_written_twice_is_deduplicated_not_a_clock_jump(tmp_path, fmt):
    """The same lines again later in the file (a replayed buffer, two overlapping exports joined)."""
    path = synth.write(tmp_path, fmt)
    lines = path.read_text().splitlines(keepends=True)
    start = 1 if fmt == "table.csv" else next(i for i, line in enumerate(lines) if re.match(r"^\s*1\.0\d* ", line))
    block = lines[start:start + 60]
    lines[start + 300:start + 300] = block
    path.write_text("".join(lines))
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert not [w for w in log.warnings if "different values" in w]
    truth = synth.truth(log.time_s)["speed"]
    ok = np.isfinite(log.channels["speed"])
    np.testing.assert_allclose(log.channels["speed"][ok], truth[ok], atol=0.01)
    assert log.stats["channels"]["speed"]["duplicates"] > 0


def test_one_sample_with_a_damaged_timestamp_is_named_as_such_not_as_a_clock_jump(tmp_path):
    """Seen in the full fuzz run (log:960, a flipped digit put one frame 1.5e10 s on): it was reported
    as a clock jumping back 1.5e10 s."""
    from filters.errors import LogError

    path = synth.write(tmp_path, "table.csv")
    frame = synth.table_frame()
    frame.loc[200, "time"] += 1000.0                     # row 200 (line 202) alone is 1000 s late
    frame.to_csv(path, index=False, float_format="%.9f")
    with pytest.raises(LogError, match=r"a damaged timestamp in the time column 'time': one sample \(line 202\) "
                                       r"is at t = 1002 s") as info:
        import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert not isinstance(info.value, ClockJumpError)
    t = np.arange(0.0, 1.0, 0.01) + 1.0
    t[50] = 0.2                                          # one sample early, before all others
    jump = find_clock_jump(t)
    assert jump is not None and jump.lone and jump.index == 50
    swapped = np.arange(0.0, 1.0, 0.01)
    swapped[[20, 70]] = swapped[[70, 20]]                # two lines far apart swapped: a sort fixes it
    assert find_clock_jump(swapped) is None


ASC_STAMP = "Mon Jun 15 10:00:00.000 2026"     # an ASC header's wall clock, python-can's spelling


@pytest.mark.parametrize("zone, utc_offset_h", [(None, -4.0), ("local", -4.0), ("UTC", 0.0), ("Asia/Kolkata", 5.5)])
def test_the_asc_date_line_is_read_in_the_configured_time_zone(tmp_path, monkeypatch, zone, utc_offset_h):
    """An ASC date has no zone: by default it is the reading machine's local time (python-can's
    reading; here New York, UTC-4 in June), else sideslip.toml's [asc] time_zone. Times within
    the log do not move."""
    import time
    from datetime import datetime, timezone

    path = synth.write(tmp_path, "asc")
    lines = path.read_text().splitlines(keepends=True)
    for i, line in enumerate(lines[:10]):
        for head in ("date ", "Begin Triggerblock "):
            if line.startswith(head):
                lines[i] = f"{head}{ASC_STAMP}\n"
    path.write_text("".join(lines))
    config = tmp_path / "sideslip.toml"
    if zone is not None:
        config.write_text(config.read_text() + f'\n[asc]\ntime_zone = "{zone}"\n')
    monkeypatch.setenv("TZ", "America/New_York")
    time.tzset()
    try:
        aligned = import_log(path, load_config(config))
    finally:
        monkeypatch.undo()
        time.tzset()
    wall_clock_as_utc = datetime(2026, 6, 15, 10, 0, tzinfo=timezone.utc).timestamp()
    assert aligned.start_time_unix_s == pytest.approx(wall_clock_as_utc - utc_offset_h * 3600.0, abs=1e-3)
    assert aligned.time_s[0] == 0.0


def test_an_unknown_asc_time_zone_is_a_config_error_naming_the_key(tmp_path):
    from filters.errors import ConfigError

    synth.write(tmp_path, "asc")
    config = tmp_path / "sideslip.toml"
    config.write_text(config.read_text() + '\n[asc]\ntime_zone = "Mars/Olympus_Mons"\n')
    with pytest.raises(ConfigError, match=r"\[asc\] time_zone.*Mars/Olympus_Mons"):
        load_config(config)


def test_asc_timestamps_relative_are_intervals_since_the_line_before(tmp_path):
    """Vector's `base hex  timestamps relative`: each line's time is the interval since the line
    before. python-can reads them as absolute times; before, a 2 s log became a 0.01 s one."""
    path = synth.write(tmp_path, "asc")
    config = load_config(tmp_path / "sideslip.toml")
    absolute = import_log(path, config)
    out, previous = [], 0.0
    for line in path.read_text().splitlines(keepends=True):
        if line.lower().startswith("base "):
            line = "base hex  timestamps relative\n"
        m = re.match(r"^(\s*)(\d+\.\d+)(\s.*)$", line, re.S)
        if m:
            t = float(m.group(2))
            line, previous = f"{m.group(1)}{t - previous:.6f}{m.group(3)}", t
        out.append(line)
    relative = tmp_path / "relative.asc"
    relative.write_text("".join(out))
    aligned = import_log(relative, config)
    assert aligned.time_s.size == absolute.time_s.size
    assert aligned.start_time_unix_s == pytest.approx(absolute.start_time_unix_s, abs=1e-6)
    for name, values in absolute.channels.items():
        np.testing.assert_allclose(aligned.channels[name], values, atol=1e-6, err_msg=name)


def test_an_asc_date_python_can_cannot_parse_costs_the_start_date_not_the_log(tmp_path):
    """A German-locale logger's `date Di Jun 16 09:30:00.000 vorm. 2026`: python-can raises on it and
    reads no frame (before: 'not a readable .asc CAN log'). The times within the log are whole."""
    path = synth.write(tmp_path, "asc")
    config = load_config(tmp_path / "sideslip.toml")
    reference = import_log(path, config)
    lines = path.read_text().splitlines(keepends=True)
    for i, line in enumerate(lines[:10]):
        for head in ("date ", "Begin Triggerblock "):
            if line.startswith(head):
                lines[i] = f"{head}Di Jun 16 09:30:00.000 vorm. 2026\n"
    german = tmp_path / "german.asc"
    german.write_text("".join(lines))
    aligned = import_log(german, config)
    assert aligned.start_time_unix_s is None
    assert any("vorm. 2026" in w and "start date" in w for w in aligned.warnings)
    assert aligned.time_s.size == reference.time_s.size
    for name, values in reference.channels.items():  # the ends: Unix times round to 2.4e-7 s
        np.testing.assert_allclose(aligned.channels[name][2:-2], values[2:-2], atol=1e-5, err_msg=name)


PCAN_VIEW_TRC = "python-can/test_CanMessage_V2_1.trc"   # ;$STARTTIME=44548.6028595139: 18.12.2021 14:28:07.062


@pytest.mark.parametrize("zone, utc_offset_h", [(None, -5.0), ("local", -5.0), ("UTC", 0.0), ("Europe/Berlin", 1.0)])
def test_a_pcan_view_trc_starttime_is_read_in_the_configured_time_zone(realdata, tmp_path, monkeypatch, zone,
                                                                       utc_offset_h):
    """PCAN-View writes $STARTTIME as the logging PC's wall clock (its header: 'Start time:
    18.12.2021 14:28:07.062'); python-can reads it as UTC. By default it is the reading machine's
    local time (here New York, UTC-5 in December), as for an ASC date, else [trc] time_zone."""
    import time

    import can

    from formats.inspect import inspect_log

    path = realdata / PCAN_VIEW_TRC
    python_can_s = min(m.timestamp for m in can.TRCReader(str(path)))   # the wall clock read as UTC
    config = tmp_path / "sideslip.toml"
    config.write_text("" if zone is None else f'[trc]\ntime_zone = "{zone}"\n')
    monkeypatch.setenv("TZ", "America/New_York")
    time.tzset()
    try:
        report = inspect_log(path, load_config(config))
    finally:
        monkeypatch.undo()
        time.tzset()
    assert report.start_time_unix_s == pytest.approx(python_can_s - utc_offset_h * 3600.0, abs=1e-3)


def test_a_trc_python_can_wrote_keeps_its_utc_start_whatever_the_zone(tmp_path):
    """python-can's TRCWriter writes $STARTTIME in UTC and says so (+00:00 in its 'Start time' line)."""
    import can

    from formats.inspect import inspect_log

    path = tmp_path / "written.trc"
    with can.Logger(str(path)) as writer:
        for k in range(5):
            writer.on_message_received(can.Message(timestamp=1_700_000_000.25 + k * 0.01, arbitration_id=0x100,
                                                   data=bytes(8), is_extended_id=False))
    config = tmp_path / "sideslip.toml"
    config.write_text('[trc]\ntime_zone = "Asia/Kolkata"\n')
    assert inspect_log(path, load_config(config)).start_time_unix_s == pytest.approx(1_700_000_000.25, abs=1e-3)


def test_inspect_reads_the_asc_date_in_the_configured_zone_as_run_does(tmp_path):
    """inspect showed the start without [asc] time_zone while import_log (summary.json) applied it."""
    from formats.inspect import inspect_log

    path = synth.write(tmp_path, "asc")
    config = tmp_path / "sideslip.toml"
    config.write_text(config.read_text() + '\n[asc]\ntime_zone = "Asia/Kolkata"\n')
    utc = tmp_path / "utc.toml"
    utc.write_text(config.read_text().replace("Asia/Kolkata", "UTC"))
    shown = inspect_log(path, load_config(config)).start_time_unix_s
    assert shown == pytest.approx(import_log(path, load_config(config)).start_time_unix_s, abs=1e-6)
    assert shown == pytest.approx(inspect_log(path, load_config(utc)).start_time_unix_s - 5.5 * 3600.0, abs=1e-3)


@pytest.mark.parametrize("millis", [1, 42, 420])
def test_an_asc_python_can_wrote_starts_at_its_first_frame(tmp_path, millis):
    """python-can's ASCWriter writes 'Begin Triggerblock ... 22:13:20.42 2023' for 20.042 s (no
    leading zeros) and its reader takes .42 s: the start was up to 99 ms late (0.42 for 0.042)."""
    import can

    from formats.inspect import inspect_log

    t0 = 1_700_000_000.0 + millis / 1000.0
    path = tmp_path / "written.asc"
    with can.Logger(str(path)) as writer:
        for k in range(5):
            writer.on_message_received(can.Message(timestamp=t0 + k * 0.01, arbitration_id=0x100, data=bytes(8),
                                                   is_extended_id=False, channel=0))
    (tmp_path / "sideslip.toml").write_text("")
    assert inspect_log(path, load_config(tmp_path / "sideslip.toml")).start_time_unix_s == pytest.approx(t0, abs=1e-6)
