"""The streaming BLF parser against python-can's BLFReader, frame for frame."""

from __future__ import annotations

import gzip
import shutil

import can
import numpy as np
import pytest

import formats.blf as blf
from filters.errors import LogError, TruncatedLogError
from formats.can_frames import open_frames


def _frames(path, **kwargs):
    source = open_frames(path, **kwargs)
    chunks = list(source.chunks())
    return chunks, source


def _assert_same_as_python_can(path, chunks):
    reference = list(can.BLFReader(str(path)))
    ours = [(c, i) for c in chunks for i in range(len(c))]
    assert len(ours) == len(reference)
    for (c, i), m in zip(ours, reference):
        assert c.time_s[i] == m.timestamp
        assert int(c.can_id[i]) == m.arbitration_id and bool(c.extended[i]) == m.is_extended_id
        assert bytes(c.data[i, :c.length[i]]) == bytes(m.data)
        assert bool(c.error[i]) == m.is_error_frame and bool(c.remote[i]) == m.is_remote_frame
        assert bool(c.fd[i]) == m.is_fd and int(c.channel[i]) == m.channel
    return len(reference)


@pytest.mark.parametrize("name", ["test_CanMessage.blf", "test_CanFdMessage64.blf", "issue_1905.blf"])
def test_real_python_can_blf_files_frame_for_frame(realdata, name):
    path = realdata / "python-can" / name
    chunks, source = _frames(path)
    n = _assert_same_as_python_can(path, chunks)
    assert n == {"test_CanMessage.blf": 2, "test_CanFdMessage64.blf": 2, "issue_1905.blf": 22}[name]
    assert source.warnings == []


def _mixed_blf(path, n=6000):
    """Classic, extended, CAN FD (8..64 bytes), remote and error frames, interleaved irregularly."""
    rng = np.random.default_rng(3)
    writer = can.BLFWriter(str(path))
    for i in range(n):
        kind = rng.integers(0, 10)
        t = 1.6e9 + i * 1e-3
        if kind < 5:
            m = can.Message(timestamp=t, arbitration_id=int(rng.integers(0, 0x7FF)),
                            data=rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes(), channel=1)
        elif kind < 7:
            m = can.Message(timestamp=t, arbitration_id=int(rng.integers(0, 0x1FFFFFFF)), is_extended_id=True,
                            data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes(), channel=0)
        elif kind < 9:
            size = int(rng.choice([12, 16, 32, 48, 64]))
            m = can.Message(timestamp=t, arbitration_id=0x123, is_fd=True, bitrate_switch=True,
                            data=rng.integers(0, 256, size, dtype=np.uint8).tobytes(), channel=2)
        elif i % 2:
            m = can.Message(timestamp=t, arbitration_id=0x321, is_remote_frame=True, dlc=4, channel=0)
        else:
            m = can.Message(timestamp=t, is_error_frame=True, arbitration_id=0, channel=0)
        writer.on_message_received(m)
    writer.stop()


def test_generated_mixed_blf_frame_for_frame_across_slab_boundaries(tmp_path, monkeypatch):
    path = tmp_path / "mixed.blf"
    _mixed_blf(path)
    monkeypatch.setattr(blf, "SLAB_BYTES", 5000)  # objects continue across many slabs
    chunks, source = _frames(path, chunk_frames=700)
    assert len(chunks) >= 2  # python-can splits objects across its 128 kB containers
    assert _assert_same_as_python_can(path, chunks) == 6000
    assert source.warnings == []


def test_homogeneous_runs_and_gzip(tmp_path):
    path = tmp_path / "run.blf"
    writer = can.BLFWriter(str(path))
    for i in range(20000):
        writer.on_message_received(can.Message(timestamp=1e9 + i * 1e-4, arbitration_id=0x100 + i % 3,
                                               data=i.to_bytes(4, "little") + b"\x00\x11\x22\x33"))
    writer.stop()
    chunks, _ = _frames(path)
    assert _assert_same_as_python_can(path, chunks) == 20000
    gz = tmp_path / "run.blf.gz"
    with open(path, "rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    gz_chunks, _ = _frames(gz)
    np.testing.assert_array_equal(np.concatenate([c.time_s for c in gz_chunks]),
                                  np.concatenate([c.time_s for c in chunks]))


def test_truncated_blf_yields_the_frames_before_the_damage(tmp_path):
    path = tmp_path / "mixed.blf"
    _mixed_blf(path)
    full = list(can.BLFReader(str(path)))
    cut = tmp_path / "cut.blf"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    chunks, source = _frames(cut)
    n = sum(len(c) for c in chunks)
    assert 0.3 * len(full) < n < len(full)
    assert any("truncated" in w for w in source.warnings)
    times = np.concatenate([c.time_s for c in chunks])
    np.testing.assert_array_equal(times, [m.timestamp for m in full[:n]])  # a prefix, in order


def test_blf_cut_before_its_first_frame_is_a_truncated_log_error(tmp_path):
    path = tmp_path / "mixed.blf"
    _mixed_blf(path, n=50)
    cut = tmp_path / "cut.blf"
    cut.write_bytes(path.read_bytes()[:150])
    with pytest.raises(TruncatedLogError, match="truncated") as info:
        _frames(cut)
    assert info.value.path == cut and "\n" not in str(info.value)


def test_not_a_blf_file(tmp_path):
    path = tmp_path / "noise.blf"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(LogError, match="not a BLF log: expected the signature 'LOGG'"):
        _frames(path)


def test_a_blf_gz_whose_header_size_runs_into_a_bad_gzip_crc_is_a_log_error(tmp_path):
    """Found by tests/formats/test_fuzz.py (full run, blf:614): gzip.BadGzipFile escaped."""
    import struct

    from formats.blf import BLFFrameReader

    import synth_logs as synth

    plain = synth.write(tmp_path, "blf", duration_s=1.0).read_bytes()
    header = bytearray(plain)
    struct.pack_into("<L", header, 4, len(plain) + 1000)   # a header size beyond the data
    gz = bytearray(gzip.compress(bytes(header)))
    gz[-8] ^= 0xFF                                          # and a wrong CRC at the end
    path = tmp_path / "damaged.blf.gz"
    path.write_bytes(bytes(gz))
    with pytest.raises(LogError, match="cannot read the BLF file header"):
        list(BLFFrameReader(path).chunks())
