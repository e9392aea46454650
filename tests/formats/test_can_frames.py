"""Frames from python-can's text readers: candump lines without an interface, interface names."""

from __future__ import annotations

import io

import can
import numpy as np

from formats.can_frames import open_frames
from formats.config import load_config
from formats.importer import import_log

LINES = ["(1700000000.001000) 100#FFE42279F3BD0683", "(1700000000.002000) 12C#0218EC08F6A4E724 R",
         "(1700000000.003000) 190##1112233445566778899AABBCCDDEEFF00112233445566778899AABBCCDD",
         "(1700000000.004000) 18FEF100#R", "(1700000000.005000) 100#0102"]


def test_candump_lines_without_an_interface_are_read_as_python_can_reads_them_with_one(tmp_path):
    """`(t) 100#...`: python-can's reader needs an interface name (it raised 'not enough values to
    unpack', and the log was refused); the frames equal its reading of the lines given one."""
    path = tmp_path / "bare.log"
    path.write_text("\n".join(LINES) + "\n")
    chunk = next(iter(open_frames(path).chunks()))
    named = "".join(line.replace(") ", ") can0 ", 1) + "\n" for line in LINES)
    reference = list(can.CanutilsLogReader(io.StringIO(named)))
    assert len(chunk) == len(reference) == 5
    for i, m in enumerate(reference):
        assert (chunk.time_s[i], int(chunk.can_id[i]), bool(chunk.extended[i]), bool(chunk.remote[i]),
                bool(chunk.fd[i])) == (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_fd)
        assert bytes(chunk.data[i, :chunk.length[i]]) == bytes(m.data or b"")
    assert (chunk.channel == -1).all()      # no bus number: none was written


def test_two_interfaces_ending_in_one_digit_are_two_buses(tmp_path):
    """can0 and vcan0 both gave bus 0: their frames of one id were merged as one bus, silently."""
    (tmp_path / "s.dbc").write_text('VERSION ""\nNS_ :\nBS_:\nBU_: X\nBO_ 256 VEH: 8 X\n'
                                    ' SG_ Speed : 0|16@1+ (0.01,0) [0|655] "km/h" X\n')
    (tmp_path / "sideslip.toml").write_text('databases = ["s.dbc"]\n[channels]\n'
                                            'speed = { signal = "Speed", unit = "km/h" }\n')
    lines = []
    for k in range(100):   # can0: 36.00 km/h; vcan0 (a replay, another vehicle): 72.00 km/h
        lines.append(f"({1700000000 + 0.01 * k:.6f}) can0 100#100E000000000000")
        lines.append(f"({1700000000.005 + 0.01 * k:.6f}) vcan0 100#201C000000000000")
    path = tmp_path / "two.log"
    path.write_text("\n".join(lines) + "\n")
    source = open_frames(path)
    channels = np.concatenate([c.channel for c in source.chunks()])
    assert set(channels.tolist()) == {0, 100}
    assert source.warnings == ["two.log: two interfaces end in the same number, so they are told apart: "
                               "vcan0 is bus 100 (its digits are those of can0) (use bus = N to take one)"]
    log = import_log(path, load_config(tmp_path / "sideslip.toml"), require_channels=False)
    assert any("VEH arrives on buses 0, 100; their samples are merged" in w for w in log.warnings)
    (tmp_path / "sideslip.toml").write_text((tmp_path / "sideslip.toml").read_text().replace('unit = "km/h"',
                                                                                           'unit = "km/h", bus = 0'))
    speed = import_log(path, load_config(tmp_path / "sideslip.toml"), require_channels=False).channels["speed"]
    assert np.nanmax(np.abs(speed - 10.0)) < 1e-9


def test_socketcan_error_frames_of_every_class_are_error_frames_not_j1939_messages(tmp_path):
    """candump writes an error frame's id as CAN_ERR_FLAG | its classes. python-can takes only the
    bus-error class (0x80) for one and read 20000004 (controller problems) as an extended frame of
    id 0x4, which a J1939 database matches as PGN 0 (TSC1): a requested speed from an error frame."""
    from formats.can_db import load_databases
    from formats.can_log import scan_can_log

    (tmp_path / "tsc1.dbc").write_text(
        'VERSION ""\nNS_ :\nBS_:\nBU_: X\nBO_ 2348810494 TSC1: 8 X\n SG_ ReqSpeed : 8|16@1+ (0.125,0) [0|8031] "rpm" X\n'
        'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";\n'
        'BA_DEF_DEF_ "VFrameFormat" "J1939PG";\n')
    path = tmp_path / "errors.log"
    path.write_text("(1700000000.001000) can0 0C0000FE#0010270000000000\n"
                    "(1700000000.002000) can0 20000004#0004000000000000\n"    # controller problems
                    "(1700000000.003000) can0 20000040#0000000000000000\n"    # bus off
                    "(1700000000.004000) can0 20000080#0000000000000000\n"    # bus error (python-can's own)
                    "(1700000000.005000) can1 20000020#0000000000000000\n")   # no ACK
    scan = scan_can_log(path, load_databases([tmp_path / "tsc1.dbc"], cache=False), {"TSC1": {"ReqSpeed"}})
    assert (scan.frames, scan.error_frames) == (5, 4)
    _, speed = scan.series("TSC1", "ReqSpeed")
    np.testing.assert_array_equal(speed, [1250.0])
    assert [st.label for st in scan.ids.values()] == ["0x0C0000FE"]
