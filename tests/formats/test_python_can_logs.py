"""Every python-can test log (ASC, BLF, TRC; SOURCE.md) through our frame reader and inspect."""

from __future__ import annotations

import can
import numpy as np
import pytest

from formats.can_frames import open_frames
from formats.inspect import inspect_log

# file -> frames python-can 4.6 parses (SOURCE.md)
FILES = {"issue_1256.asc": 1457, "logfile.asc": 20, "test_CanFdMessage64.asc": 2, "test_CanMessage.blf": 2,
         "test_CanFdMessage64.blf": 2, "issue_1905.blf": 22, "test_CanMessage_V1_1.trc": 11,
         "test_CanMessage_V2_1.trc": 11}


@pytest.mark.parametrize("name", sorted(FILES))
def test_frames_equal_python_can_and_inspect_counts_them(realdata, name):
    path = realdata / "python-can" / name
    chunks = list(open_frames(path).chunks())
    kwargs = {"relative_timestamp": False} if name.endswith(".asc") else {}
    reference = list(can.LogReader(str(path), **kwargs))
    assert sum(len(c) for c in chunks) == len(reference) == FILES[name]
    rows = [(c, i) for c in chunks for i in range(len(c))]
    for (c, i), m in zip(rows, reference):
        assert (c.time_s[i], int(c.can_id[i]), bool(c.extended[i]), bool(c.error[i]), bool(c.fd[i])) == \
               (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_error_frame, m.is_fd)
        assert bytes(c.data[i, :c.length[i]]) == bytes(m.data)[:c.data.shape[1]]
    report = inspect_log(path)
    assert report.counts["frames"] == FILES[name]
    assert report.counts["error_frames"] == sum(m.is_error_frame for m in reference)
    usable = [m for m in reference if not (m.is_error_frame or m.is_remote_frame)]
    assert sum(e.count for e in report.entries) == len(usable)
    assert report.duration_s == pytest.approx(max(m.timestamp for m in reference) - min(m.timestamp for m in reference))


def test_logfile_asc_has_fd_extended_and_error_frames(realdata):
    """SOURCE.md: 20 frames, 4 error, 4 FD, 13 extended (error frames count as extended there)."""
    chunk = list(open_frames(realdata / "python-can" / "logfile.asc").chunks())[0]
    assert int(chunk.error.sum()) == 4 and int(chunk.fd.sum()) == 4 and int(chunk.extended.sum()) == 13
    assert int(chunk.length.max()) == 64 and chunk.data.shape[1] == 64
    assert np.all(np.diff(chunk.time_s) >= 0)
