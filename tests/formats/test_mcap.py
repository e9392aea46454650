"""MCAP: real rosbag2 and evo files, JSON and protobuf encodings, damaged files."""

from __future__ import annotations

import re

import numpy as np
import pytest

from filters.errors import LogError, MissingChannelError
from formats.config import load_config
from formats.importer import import_log
from formats.inspect import inspect_log
from formats.mcap_log import scan_mcap_log

EVO = "evo-mcap/nav2_turtlebot.mcap"
SERVICE_BAG = "rosbag2-mcap/bag_with_topics_and_service_events/bag_with_topics_and_service_events.mcap"
CDR_TEST = "rosbag2-mcap/cdr_test/cdr_test_0.mcap"

ODOM_TOML = """[channels]
speed = { topic = "/odom", field = "twist.twist.linear.x", unit = "m/s" }
lateral_speed = { topic = "/odom", field = "twist.twist.linear.y", unit = "m/s" }
tractor_yaw_rate = { topic = "/odom", field = "twist.twist.angular.z", unit = "rad/s" }
tractor_roll_rate = { topic = "/odom", field = "twist.twist.angular.x", unit = "rad/s" }
steer = { topic = "/cmd_steer", field = "angle", unit = "rad" }
tractor_lat_accel = { topic = "/odom", field = "twist.twist.linear.yy", unit = "m/s^2" }
"""


def test_evo_odometry_twist_fields_decode(realdata, tmp_path):
    (tmp_path / "sideslip.toml").write_text(ODOM_TOML)
    log = import_log(realdata / EVO, load_config(tmp_path / "sideslip.toml"), require_channels=False)
    # SOURCE.md: twist.linear.x -0.05..0.50 m/s, linear.y always 0, angular.z -0.96..0.98 rad/s, 97.36 s
    assert log.time_s[-1] == pytest.approx(97.36, abs=0.02)
    speed, yaw, lat = (log.channels[c] for c in ("speed", "tractor_yaw_rate", "lateral_speed"))
    assert -0.06 < np.nanmin(speed) < -0.04 and 0.49 < np.nanmax(speed) <= 0.5
    assert -0.97 < np.nanmin(yaw) < -0.95 and 0.97 < np.nanmax(yaw) < 0.99
    assert np.nanmax(np.abs(lat)) == 0.0
    assert log.resolution["speed"].startswith("MCAP /odom:twist.twist.linear.x (nav_msgs/msg/Odometry, cdr)")
    # an absent topic and a misspelt field: named, with the nearest names the log has
    assert "topic /cmd_steer is not in the log" in log.missing["steer"]
    assert "twist.twist.linear.y" in log.missing["tractor_lat_accel"]
    # the same config for run: the required steer is missing -> one clear error
    with pytest.raises(MissingChannelError, match=r"required channel 'steer' not found: topic /cmd_steer"):
        import_log(realdata / EVO, load_config(tmp_path / "sideslip.toml"))


def test_odom_values_equal_an_independent_mcap_reader(realdata, tmp_path):
    """Our linear StreamReader pass against mcap's indexed reader + mcap-ros2 decoding."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(realdata / EVO, "rb") as fh:
        reference = [(m.log_time / 1e9, d.twist.twist.angular.z) for _, _, m, d in
                     make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/odom"])]
    scan = scan_mcap_log(realdata / EVO, {"/odom": {"twist.twist.angular.z"}})
    t, v = scan.series("/odom", "twist.twist.angular.z")
    assert len(t) == 2639 == len(reference)
    order = np.argsort(t, kind="stable")
    ref = np.array(sorted(reference, key=lambda r: r[0]))
    np.testing.assert_array_equal(t[order], ref[:, 0])
    np.testing.assert_array_equal(np.sort(v), np.sort(ref[:, 1]))
    assert scan.messages == 8197


def test_undecodable_schema_is_a_clear_error_for_that_topic_not_a_crash(realdata, tmp_path):
    (tmp_path / "sideslip.toml").write_text("""[channels]
speed = { topic = "/test_service1/_service_event", field = "request.float64_value", unit = "m/s" }
steer = { topic = "/test_service1/_service_event", field = "request.float32_value", unit = "rad" }
tractor_yaw_rate = { topic = "/test_service2/_service_event", field = "request.int32_value", unit = "rad/s" }
tractor_lat_accel = { topic = "/test_topic1", field = "string_value", unit = "m/s^2" }
""")
    config = load_config(tmp_path / "sideslip.toml")
    with pytest.raises(MissingChannelError) as info:
        import_log(realdata / SERVICE_BAG, config)
    text = str(info.value)
    assert "/test_service1/_service_event (test_msgs/srv/BasicTypes_Event) cannot be decoded" in text
    assert "InvalidFieldDefinition" in text and "\n" not in text
    report = inspect_log(realdata / SERVICE_BAG, config)
    assert "cannot be decoded" in report.missing["tractor_yaw_rate"]
    assert "never a number" in report.missing["tractor_lat_accel"] or "not a number" in report.missing["tractor_lat_accel"]
    assert report.counts == {"messages": 10, "topics": 5}
    assert "UNDECODABLE" in report.to_text() and "/test_topic1" in report.to_text()


def test_cdr_basic_types_and_arrays(realdata):
    scan = scan_mcap_log(realdata / CDR_TEST, {"/test_topic": {"float64_value", "int32_value"},
                                               "/array_topic": {"float32_values[1]", "float64_values.2"}})
    for key in [("/test_topic", "float64_value"), ("/array_topic", "float32_values[1]"),
                ("/array_topic", "float64_values.2")]:
        t, v = scan.series(*key)
        assert t.size in (3, 4) and np.isfinite(v).all(), key
    assert scan.topics["/test_topic"].count == 3 and scan.topics["/array_topic"].count == 4


def test_truncated_mcap_is_read_up_to_the_damage(realdata, tmp_path):
    data = (realdata / EVO).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    scan = scan_mcap_log(cut, {"/odom": {"twist.twist.linear.x"}})
    assert 0 < scan.messages < 8197
    assert any("damaged or truncated" in w for w in scan.warnings)
    t, v = scan.series("/odom", "twist.twist.linear.x")
    assert t.size > 100 and np.isfinite(v).all()


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    with pytest.raises(LogError, match="not an MCAP file"):
        scan_mcap_log(path)


def test_protobuf_encoded_mcap(tmp_path):
    """mcap-protobuf-support: a well-known protobuf type (Duration) as a numeric channel."""
    from google.protobuf.duration_pb2 import Duration
    from mcap_protobuf.writer import Writer

    path = tmp_path / "pb.mcap"
    with open(path, "wb") as fh, Writer(fh) as writer:
        for i in range(50):
            ns = 1_000_000_000 + i * 20_000_000
            writer.write_message("/pb", Duration(seconds=i, nanos=1000 * i), log_time=ns, publish_time=ns)
    scan = scan_mcap_log(path, {"/pb": {"seconds", "nanos"}})
    t, seconds = scan.series("/pb", "seconds")
    _, nanos = scan.series("/pb", "nanos")
    np.testing.assert_array_equal(seconds, np.arange(50))
    np.testing.assert_array_equal(nanos, 1000 * np.arange(50))
    np.testing.assert_allclose(np.diff(t), 0.02, atol=1e-9)
    assert "seconds" in scan.topics["/pb"].fields


def test_unindexed_unchunked_mcap_is_read_linearly(tmp_path):
    import json

    from mcap.writer import IndexType, Writer

    path = tmp_path / "flat.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, index_types=IndexType.NONE, use_chunking=False, use_statistics=False,
                   use_summary_offsets=False, repeat_channels=False, repeat_schemas=False)
        w.start(profile="", library="test")
        schema = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
        ch = w.register_channel(topic="/v", message_encoding="json", schema_id=schema)
        for i in range(30):
            w.add_message(ch, log_time=i * 10_000_000, publish_time=i * 10_000_000 + 5,
                          data=json.dumps({"a": {"b": [i, 2 * i]}}).encode())
        w.finish()
    scan = scan_mcap_log(path, {"/v": {"a.b[1]"}})
    t, v = scan.series("/v", "a.b[1]")
    np.testing.assert_array_equal(v, 2 * np.arange(30))
    np.testing.assert_allclose(t, np.arange(30) * 0.01)
    publish = scan_mcap_log(path, {"/v": {"a.b[1]"}}, time_source="publish")
    np.testing.assert_allclose(publish.series("/v", "a.b[1]")[0], np.arange(30) * 0.01 + 5e-9)


def test_mcap_cut_before_any_message_is_a_truncated_log_error(realdata, tmp_path):
    from filters.errors import TruncatedLogError

    cut = tmp_path / "cut.mcap"
    cut.write_bytes((realdata / EVO).read_bytes()[:400])
    with pytest.raises(TruncatedLogError, match="damaged or truncated before any complete message") as info:
        scan_mcap_log(cut)
    assert info.value.path == cut


def _json_mcap(path, messages, rate_hz=20.0, *, publish_time_ns=None, schema_name="veh", **writer_options):
    """A JSON MCAP with one topic /veh (schema ``schema_name``) carrying ``messages`` at ``rate_hz``:
    dicts (JSON-encoded) or bytes (written as they are, e.g. a damaged body). ``publish_time_ns``:
    every message's publish time (default its log time); ``writer_options``: mcap.writer.Writer's
    (default chunks of 2000 bytes)."""
    import json

    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh, **{"chunk_size": 2000, **writer_options})
        w.start(profile="", library="test")
        schema = w.register_schema(name=schema_name, encoding="jsonschema", data=b"{}")
        ch = w.register_channel(topic="/veh", message_encoding="json", schema_id=schema)
        for i, msg in enumerate(messages):
            ns = int(1e9 + i * 1e9 / rate_hz)
            body = msg if isinstance(msg, bytes) else json.dumps(msg).encode()
            w.add_message(ch, log_time=ns, publish_time=ns if publish_time_ns is None else publish_time_ns, data=body)
        w.finish()
    return path


FIELDS_TOML = """[channels]
speed = {{ topic = "/veh", field = "speed", unit = "m/s" }}
steer = {{ topic = "/veh", field = "{steer}", unit = "rad" }}
tractor_yaw_rate = {{ topic = "/veh", field = "yaw", unit = "rad/s" }}
tractor_lat_accel = {{ topic = "/veh", field = "ay", unit = "m/s^2" }}
"""


@pytest.mark.parametrize("field, why", [
    ("brake", "field 'brake' is a boolean (true), not a measurement"),
    ("mode", "field 'mode' is a string ('1.5'), not a number"),
    ("rates", "field 'rates' is a list of 3 values: give one element, e.g. rates[0]"),
    ("nothing", "field 'nothing' is null (no value)"),
    ("wheel", "field 'wheel' is a nested message (fields angle, unit): give one, e.g. wheel.angle"),
])
def test_a_field_that_holds_no_measurement_is_refused_with_what_it_holds(tmp_path, field, why):
    """A boolean is never interpolated into fractions of one at the grid (0.37 ...), and a string
    that spells a number is not read as one: each is refused as a channel, saying what it holds."""
    path = _json_mcap(tmp_path / "fields.mcap", [
        {"speed": 10.0, "yaw": 0.0, "ay": 0.0, "brake": i % 7 == 0, "mode": "1.5", "rates": [0.1, 0.2, 0.3], "nothing": None,
         "wheel": {"angle": 0.01 * i, "unit": "rad"}} for i in range(60)])
    (tmp_path / "sideslip.toml").write_text(FIELDS_TOML.format(steer=field))
    log = import_log(path, load_config(tmp_path / "sideslip.toml"), require_channels=False)
    assert "steer" not in log.channels and why in log.missing["steer"]
    with pytest.raises(MissingChannelError, match=re.escape(why)):
        import_log(path, load_config(tmp_path / "sideslip.toml"))


def test_a_field_missing_from_part_of_the_file_is_named_in_a_warning(tmp_path):
    """The message layout changes half-way (speed becomes velocity.x): the samples that remain are
    used, and a warning says how many messages gave no number and why."""
    path = _json_mcap(tmp_path / "change.mcap", [{"speed": 10.0, "wheel": 0.1, "yaw": 0, "ay": 0} if i < 40 else
                                                 {"velocity": {"x": 10.0}, "wheel": 0.1, "yaw": 0, "ay": 0}
                                                 for i in range(100)])
    (tmp_path / "sideslip.toml").write_text(FIELDS_TOML.format(steer="wheel"))
    log = import_log(path, load_config(tmp_path / "sideslip.toml"), require_channels=False)
    warning = [w for w in log.warnings if w.startswith("speed: ")]
    assert len(warning) == 1 and "60 of the 100 messages on /veh give no number for 'speed'" in warning[0]
    assert "is not in the message" in warning[0]
    assert log.stats["channels"]["speed"]["samples"] == 40


def test_cdr_booleans_and_byte_arrays_are_refused_named(realdata):
    scan = scan_mcap_log(realdata / CDR_TEST, {"/test_topic": {"bool_value", "uint8_value"},
                                               "/array_topic": {"byte_values", "byte_values[1]"}})
    assert scan.field_errors[("/test_topic", "bool_value")].startswith("is a boolean")
    assert np.isnan(scan.series("/test_topic", "bool_value")[1]).all()
    assert np.isfinite(scan.series("/test_topic", "uint8_value")[1]).all()
    assert scan.field_errors[("/array_topic", "byte_values")] == "is a list of 3 bytes: give one element, e.g. byte_values[0]"
    assert np.isfinite(scan.series("/array_topic", "byte_values[1]")[1]).all()


def _first_chunk_records_at(data: bytes) -> tuple[int, int]:
    """(start, end) byte offsets of the (compressed) records of the file's first chunk."""
    pos = 8
    while True:
        opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if opcode == 0x06:   # chunk: start, end, uncompressed size (u64 each), crc (u32), compression, records
            clen = int.from_bytes(data[pos + 9 + 28:pos + 9 + 32], "little")
            start = pos + 9 + 32 + clen + 8
            return start, pos + 9 + length
        pos += 9 + length


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_chunk_with_a_bad_crc_is_skipped_not_decoded_into_other_numbers(tmp_path, compression):
    """One byte of the first chunk changed: without the CRC check a stored chunk's JSON digit would
    read as another speed. The chunk is skipped with a warning; every value read is one written."""
    from mcap.writer import CompressionType

    path = tmp_path / "crc.mcap"
    speeds = [round(10.0 + 0.01 * i, 2) for i in range(400)]
    _json_mcap(path, [{"speed": speed} for speed in speeds], 100.0,
               compression=CompressionType.NONE if compression == "none" else CompressionType.ZSTD)
    data = bytearray(path.read_bytes())
    start, end = _first_chunk_records_at(bytes(data))
    if compression == "none":
        at = data.index(b'"speed": 10.1', start)      # a digit inside a message: 10.1x -> 19.1x m/s
        data[at + 10] = ord("9")
    else:
        data[(start + end) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    scan = scan_mcap_log(path, {"/veh": {"speed"}})
    _, v = scan.series("/veh", "speed")
    assert 0 < v.size < len(speeds) and set(v.tolist()) <= set(speeds)
    assert any("CRC" in w or "does not decode" in w for w in scan.warnings), scan.warnings


def test_a_bad_data_section_crc_of_an_unchunked_file_is_a_warning(tmp_path):
    """Messages outside chunks have only the data section's CRC: which one is damaged cannot be told,
    so the file is read and a warning says that a message may be wrong."""
    from mcap.writer import IndexType

    path = tmp_path / "flat.mcap"
    _json_mcap(path, [{"speed": 10 + i / 100} for i in range(50)], 100.0, publish_time_ns=0, schema_name="v",
               use_chunking=False, index_types=IndexType.NONE, enable_data_crcs=True)
    assert scan_mcap_log(path, {"/veh": {"speed"}}).warnings == []
    data = bytearray(path.read_bytes())
    data[data.index(b"10.1") + 1] = ord("9")
    path.write_bytes(bytes(data))
    scan = scan_mcap_log(path, {"/veh": {"speed"}})
    assert scan.messages == 50
    assert scan.warnings == ["flat.mcap: the data section fails its CRC check (damaged bytes): one of the 50 messages "
                             "stored outside chunks may be wrong; copy the recording again"]


def test_publish_times_the_writer_left_at_zero_are_refused_as_a_time_base(tmp_path):
    """[mcap] time = "publish" on a file whose writer left every publish time 0: not 50 samples
    stacked at one instant (the first kept, the rest counted as duplicates), but a reason."""
    path = tmp_path / "pub0.mcap"
    _json_mcap(path, [{"speed": 10 + i / 100} for i in range(50)], 100.0, publish_time_ns=0, schema_name="v")
    (tmp_path / "sideslip.toml").write_text('[mcap]\ntime = "publish"\n[channels]\n'
                                            'speed = { topic = "/veh", field = "speed", unit = "m/s" }\n')
    log = import_log(path, load_config(tmp_path / "sideslip.toml"), require_channels=False)
    assert "every one of its 50 messages has the publish time 0 ns" in log.missing["speed"]
    (tmp_path / "sideslip.toml").write_text((tmp_path / "sideslip.toml").read_text().replace('time = "publish"', ""))
    assert log_samples(import_log(path, load_config(tmp_path / "sideslip.toml"), require_channels=False)) == 50


def log_samples(log) -> int:
    return log.stats["channels"]["speed"]["samples"]


def test_messages_that_do_not_decode_are_counted_in_a_warning(tmp_path):
    """Two JSON bodies damaged in a file without CRCs (nothing else notices): skipped and counted."""
    from mcap.writer import CompressionType

    path = tmp_path / "bad.mcap"
    _json_mcap(path, [b"{bad json}" if i in (5, 17) else {"speed": 10 + i / 100} for i in range(30)], 100.0,
               publish_time_ns=0, schema_name="v", compression=CompressionType.NONE,
               enable_crcs=False)
    scan = scan_mcap_log(path, {"/veh": {"speed"}})
    assert scan.series("/veh", "speed")[1].size == 28
    assert len(scan.warnings) == 1 and scan.warnings[0].startswith(
        "bad.mcap: 2 of the 30 messages on /veh do not decode as v (json; the first: JSONDecodeError")


def test_json_64_bit_integers_written_as_strings_are_numbers(tmp_path):
    """The proto3 JSON mapping writes int64 as a decimal string and non-finite doubles as "NaN":
    those are read (NaN dropped like any missing sample); other strings stay refused."""
    path = _json_mcap(tmp_path / "proto3.mcap", [{"ticks": str(1_700_000_000_000 + i), "rate": "NaN" if i == 3 else 0.5,
                                                 "label": "12.5"} for i in range(20)])
    scan = scan_mcap_log(path, {"/veh": {"ticks", "rate", "label"}})
    np.testing.assert_array_equal(scan.series("/veh", "ticks")[1], 1_700_000_000_000 + np.arange(20.0))
    rate = scan.series("/veh", "rate")[1]
    assert np.isnan(rate[3]) and (np.delete(rate, 3) == 0.5).all()
    assert np.isnan(scan.series("/veh", "label")[1]).all()
    assert scan.field_errors[("/veh", "label")] == "is a string ('12.5'), not a number"
