"""Truncated logs: the cut is reported where it is (line number, byte offset), and nothing cut is used."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest

from formats.config import load_config
from formats.importer import import_log

import synth_logs as synth


def _cut_inside_line(path, lines_from_end: int = 3) -> tuple[int, bytes]:
    """Cut ``path`` in the middle of a line near its end; return (that line's 1-based number, the part kept)."""
    data = path.read_bytes()
    starts = [0] + [m.end() for m in re.finditer(rb"\n", data)][:-1]
    k = len(starts) - lines_from_end
    line = data[starts[k]:data.index(b"\n", starts[k])]
    cut = starts[k] + len(line) // 2 + 1
    path.write_bytes(data[:cut])
    return k + 1, data[:starts[k]]


@pytest.mark.parametrize("fmt", ["asc", "trc", "log", "csv", "table.csv"])
def test_a_text_log_cut_mid_record_says_which_line_and_does_not_use_it(tmp_path, fmt):
    """Today: exit 0 and no warning (ASC, TRC, CSV); the cut line's frame was decoded as far as it went."""
    path = synth.write(tmp_path / "cut", fmt)
    number, whole_lines = _cut_inside_line(path)
    config = load_config(path.parent / "sideslip.toml")
    log = import_log(path, config)
    cut = [w for w in log.warnings if "cut mid-record" in w]
    assert len(cut) == 1 and f"inside line {number} " in cut[0] and path.name in cut[0], log.warnings

    reference = synth.write(tmp_path / "whole", fmt)      # the same file ending before the cut line
    reference.write_bytes(whole_lines)
    expected = import_log(reference, load_config(reference.parent / "sideslip.toml"))
    assert not [w for w in expected.warnings if "cut mid-record" in w]
    assert log.stats.get("frames", log.stats.get("rows")) == expected.stats.get("frames", expected.stats.get("rows"))
    for name, values in expected.channels.items():
        np.testing.assert_array_equal(log.channels[name], values)


@pytest.mark.parametrize("fmt", ["trc", "table.csv"])
def test_a_whole_last_line_without_its_line_end_is_read(tmp_path, fmt):
    path = synth.write(tmp_path, fmt)
    rows = import_log(path, load_config(tmp_path / "sideslip.toml")).stats
    path.write_bytes(path.read_bytes().rstrip(b"\r\n"))
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert not [w for w in log.warnings if "cut" in w]
    assert log.stats.get("frames", log.stats.get("rows")) == rows.get("frames", rows.get("rows"))


def test_an_asc_log_cut_at_a_line_end_misses_its_end_triggerblock(tmp_path):
    path = synth.write(tmp_path, "asc")
    data = path.read_bytes()
    path.write_bytes(data[:data.rindex(b"\n", 0, len(data) - 200) + 1])
    log = import_log(path, load_config(tmp_path / "sideslip.toml"))
    assert any("no 'End TriggerBlock'" in w for w in log.warnings), log.warnings


# -- binary logs: the byte offsets of the damage -----------------------------------------------------
def _blf_objects(data: bytes) -> list[tuple[int, int]]:
    """(start, size) of every top-level BLF object, read with struct (independent of formats.blf)."""
    pos, out = struct.unpack_from("<4sL", data, 0)[1], []
    while pos + 16 <= len(data):
        _, _, _, size, _ = struct.unpack_from("<4sHHLL", data, pos)
        out.append((pos, size))
        pos += size + size % 4
    return out


def _many_container_blf(tmp_path):
    import can

    synth.write(tmp_path, "blf")
    path = tmp_path / "containers.blf"
    writer = can.BLFWriter(str(path), max_container_size=2048)
    for m in synth.can_messages():
        writer.on_message_received(m)
    writer.stop()
    return path


def test_blf_truncation_warnings_give_the_true_byte_offsets(tmp_path):
    """Today: the offset given is where the cut object would have ended, beyond the end of the file."""
    path = _many_container_blf(tmp_path)
    data = path.read_bytes()
    objects = _blf_objects(data)
    assert len(objects) > 5
    for start, size in (objects[2], objects[-2]):
        for into in (5, 16, size // 2):
            cut = start + into
            damaged = tmp_path / f"cut_{cut}.blf"
            damaged.write_bytes(data[:cut])
            log = import_log(damaged, load_config(tmp_path / "sideslip.toml"))
            (warning,) = [w for w in log.warnings if "truncated" in w]
            assert f"ends at byte {cut}," in warning and f"object that starts at byte {start} " in warning, warning


def _mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(start, opcode, total bytes) of the top-level MCAP records (after the 8-byte magic)."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        length = int.from_bytes(data[pos + 1:pos + 9], "little")
        out.append((pos, data[pos], 9 + length))
        pos += 9 + length
    return out


def test_mcap_truncation_warnings_give_the_true_byte_offsets(tmp_path):
    """Today: a chunk cut half way is reported 'near byte' the chunk's start, not where the file ends."""
    from mcap.writer import Writer

    path = synth.write(tmp_path, "mcap")
    small = tmp_path / "chunks.mcap"  # the same messages in small chunks
    from mcap.reader import make_reader
    with open(path, "rb") as src, open(small, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        w.start(profile="", library="sideslip tests")
        schema = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        ids = {}
        for _, channel, message in make_reader(src).iter_messages():
            if channel.topic not in ids:
                ids[channel.topic] = w.register_channel(topic=channel.topic, message_encoding="json", schema_id=schema)
            w.add_message(ids[channel.topic], log_time=message.log_time, publish_time=message.publish_time,
                          data=message.data)
        w.finish()
    data = small.read_bytes()
    chunks = [r for r in _mcap_records(data) if r[1] == 0x06]
    assert len(chunks) > 5
    for start, _, total in (chunks[3], chunks[-1]):
        for into in (4, total // 2):
            cut = start + into
            damaged = tmp_path / f"cut_{cut}.mcap"
            damaged.write_bytes(data[:cut])
            log = import_log(damaged, load_config(tmp_path / "sideslip.toml"))
            (warning,) = [w for w in log.warnings if "truncated" in w]
            assert f"ends at byte {cut}," in warning and f"starts at byte {start}" in warning, warning
