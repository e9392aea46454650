"""scan_can_log over logs python-can writes, against cantools' own decoder; frames cut short."""

from __future__ import annotations

import math
import struct

import can
import cantools
import numpy as np
import pytest

from formats.can_db import load_databases
from formats.can_log import scan_can_log
from formats.config import load_config
from formats.importer import import_log
from formats.inspect import inspect_log

# One frame id per signal kind: standard and extended ids alike, a multiplexer with three
# branches (Intel and Motorola), Motorola signed/unsigned with offsets, IEEE single (both byte
# orders) and double, choices, a CAN FD message of 24 bytes and one whose tail signal needs byte 8.
KINDS_DBC = """VERSION ""
NS_ :
BS_:
BU_: X
BO_ 256 STD100: 8 X
 SG_ SpeedStd : 0|16@1+ (0.01,0) [0|655] "km/h" X
BO_ 2147483904 EXT100: 8 X
 SG_ SpeedExt : 0|16@1+ (0.02,0) [0|655] "km/h" X
BO_ 300 MUXED: 8 X
 SG_ Mode M : 0|8@1+ (1,0) [0|255] "" X
 SG_ YawA m0 : 8|16@1- (0.01,0) [-300|300] "deg/s" X
 SG_ AccB m1 : 8|16@0- (0.001,-1) [-30|30] "m/s^2" X
 SG_ SteerC m2 : 23|16@0+ (0.001,-20) [-20|20] "deg" X
 SG_ Gear : 56|4@1+ (1,0) [0|15] "" X
BO_ 301 MOTO: 8 X
 SG_ BigS : 7|16@0- (0.005,2.5) [0|0] "deg" X
 SG_ BigU : 23|12@0+ (0.25,-100) [0|0] "km/h" X
 SG_ Odd : 27|13@0- (1,0) [0|0] "" X
BO_ 302 FLT: 8 X
 SG_ F32 : 0|32@1- (1,0) [0|0] "" X
 SG_ F32B : 39|32@0- (1,0) [0|0] "" X
BO_ 303 DBL: 8 X
 SG_ F64 : 0|64@1- (0.5,1) [0|0] "" X
BO_ 304 ENUMS: 8 X
 SG_ State : 0|3@1+ (1,0) [0|7] "" X
 SG_ Level : 8|8@1- (2,-5) [0|0] "" X
BO_ 400 FD: 24 X
 SG_ FdLate : 160|16@1- (0.01,0) [0|0] "deg/s" X
 SG_ FdEarly : 0|16@1+ (0.01,0) [0|0] "km/h" X
BO_ 401 TAIL: 8 X
 SG_ Tail : 48|16@1+ (0.01,0) [0|0] "km/h" X
 SG_ Head : 0|8@1+ (1,0) [0|0] "" X
VAL_ 304 State 0 "Off" 1 "On" 2 "Err" ;
SIG_VALTYPE_ 302 F32 : 1;
SIG_VALTYPE_ 302 F32B : 1;
SIG_VALTYPE_ 303 F64 : 2;
"""
T0_S = 1_700_000_000.0


def _kinds_frames(db, frames: int = 360) -> list:
    """Random payloads on two buses; some MOTO frames 2 bytes long, half the FD frames 20 of 24 bytes."""
    rng = np.random.default_rng(1)
    out = []
    for k in range(frames):
        m = db.messages[k % len(db.messages)]
        data = bytearray(rng.integers(0, 256, m.length, dtype=np.uint8).tobytes())
        if m.name == "MUXED":
            data[0] = k % 3
        elif m.name == "FLT":  # finite IEEE values, so == is meaningful
            data[0:8] = struct.pack("<f", rng.normal() * 100) + struct.pack(">f", rng.normal())
        elif m.name == "DBL":
            data[0:8] = struct.pack("<d", rng.normal())
        elif m.name == "MOTO" and k % 4 == 3:
            data = data[:2]
        elif m.name == "FD" and k % 2:
            data = data[:20]
        out.append(can.Message(timestamp=T0_S + 0.001 * (k + 1), arbitration_id=m.frame_id,
                               is_extended_id=m.is_extended_frame, data=bytes(data), dlc=len(data),
                               is_fd=m.name == "FD", channel=k % 2))
    out.append(can.Message(timestamp=T0_S + 0.5, arbitration_id=300, is_remote_frame=True, dlc=8, channel=0))
    out.append(can.Message(timestamp=T0_S + 0.501, is_error_frame=True, channel=0))
    return out


@pytest.mark.parametrize("suffix", ["blf", "asc", "log", "trc", "csv"])
def test_every_signal_kind_equals_cantools_on_logs_python_can_writes(tmp_path, suffix):
    """Each decoded sample equals cantools' decode of python-can's own reading of the same file;
    a signal the frame is too short for is NaN (cantools, allow_truncated=True, omits it)."""
    db = cantools.database.load_string(KINDS_DBC, "dbc", strict=False)
    (tmp_path / "kinds.dbc").write_text(KINDS_DBC)
    path = tmp_path / f"kinds.{suffix}"
    with can.Logger(str(path)) as writer:   # python-can's TRC writer leaves out FD, remote and error frames
        for msg in _kinds_frames(db):
            writer.on_message_received(msg)
    kwargs = {"relative_timestamp": False} if suffix == "asc" else {}
    reference = [m for m in can.LogReader(str(path), **kwargs) if not (m.is_error_frame or m.is_remote_frame)]
    # python-can's ASC writer/reader pair puts this log's start 99 ms late (formats.can_frames.AscDateLines);
    # the times within the log are its own
    shift_s = (T0_S + 0.001) - reference[0].timestamp if suffix == "asc" else 0.0
    expected: dict[tuple[str, str], list] = {}
    for frame in reference:
        message = db.get_message_by_frame_id(frame.arbitration_id | (0x80000000 if frame.is_extended_id else 0))
        ref = message.decode(bytes(frame.data), decode_choices=False, allow_truncated=True)
        for sig in message.signals:
            expected.setdefault((message.name, sig.name), []).append((frame.timestamp + shift_s,
                                                                       ref.get(sig.name, math.nan)))
    database = load_databases([tmp_path / "kinds.dbc"], cache=False)
    scan = scan_can_log(path, database, {m.name: {s.name for s in m.signals} for m in db.messages})
    assert scan.unknown_frames == 0 and scan.frames == len(reference) + (2 if suffix != "trc" else 0)
    assert (scan.error_frames, scan.remote_frames) == ((1, 1) if suffix != "trc" else (0, 0))  # counted, not decoded
    for key, rows in expected.items():
        rows.sort(key=lambda r: r[0])
        t, v = scan.series(*key)
        np.testing.assert_allclose(t, [r[0] for r in rows], rtol=0, atol=1e-6 if shift_s else 0, err_msg=str(key))
        np.testing.assert_array_equal(v, [r[1] for r in rows], err_msg=str(key))  # NaN == NaN here
    assert np.isnan(scan.series("FD", "FdLate")[1]).sum() == (20 if suffix != "trc" else 0)
    assert np.isfinite(scan.series("FD", "FdEarly")[1]).all()


SHORT_DBC = """VERSION ""
NS_ :
BS_:
BU_: X
BO_ 401 TAIL: 8 X
 SG_ Tail : 48|16@1+ (0.01,0) [0|0] "km/h" X
 SG_ Head : 0|8@1+ (1,0) [0|0] "" X
"""


def _short_log(tmp_path, short_every: int):
    (tmp_path / "short.dbc").write_text(SHORT_DBC)
    (tmp_path / "sideslip.toml").write_text('databases = ["short.dbc"]\n[channels]\n'
                                            'speed = { signal = "Tail", unit = "km/h" }\n')
    path = tmp_path / "short.blf"
    with can.Logger(str(path)) as writer:
        for k in range(100):
            data = bytes([k, 0, 0, 0, 0, 0, 0xE8, 0x03])   # Tail = 10.00 km/h
            if k % short_every == 0:
                data = data[:4]
            writer.on_message_received(can.Message(timestamp=T0_S + 0.01 * k, arbitration_id=401, data=data,
                                                   is_extended_id=False, channel=0))
    return path, load_config(tmp_path / "sideslip.toml")


def test_frames_too_short_for_a_mapped_signal_are_named_in_a_warning(tmp_path):
    path, config = _short_log(tmp_path, short_every=2)
    log = import_log(path, config, require_channels=False)
    warning = [w for w in log.warnings if w.startswith("speed: ")]
    assert len(warning) == 1 and "50 of the 100 TAIL frames (id 0x191) carry 4 data bytes" in warning[0]
    assert "fewer than the 8 bytes signal Tail needs" in warning[0]
    speed = log.channels["speed"]
    assert np.nanmax(np.abs(speed - 10.0 / 3.6)) < 1e-9 and np.isfinite(speed).sum() > 90
    text = inspect_log(path, config).to_text()
    assert "TAIL.Tail  [km/h]  10 .. 10  (50 in frames too short)" in text


def test_a_signal_no_frame_is_long_enough_for_is_missing_with_that_reason(tmp_path):
    path, config = _short_log(tmp_path, short_every=1)
    log = import_log(path, config, require_channels=False)
    assert "speed" not in log.channels
    assert "every one of the 100 TAIL frames (id 0x191) carry 4 data bytes" in log.missing["speed"]
    assert "not available" not in log.missing["speed"]
