"""The vectorised decoder equals cantools' decode_message on every frame of real logs."""

from __future__ import annotations

import math

import cantools
import numpy as np

from formats.can_db import load_databases
from formats.can_decode import CompiledMessage, j1939_invalid_from
from formats.can_frames import chunk_from_messages
from formats.can_log import scan_can_log

from realdata_frames import CSS_DBCS, CSS_MF4, TOYOTA_DBC, comma_can, padded


def _matrix(payloads, width):
    return np.frombuffer(b"".join(p.ljust(width, b"\0")[:width] for p in payloads), np.uint8).reshape(-1, width)


def _assert_equal_to_cantools(message, payloads, decoded, *, j1939=False):
    """Every signal of every frame: identical to cantools (NaN only for J1939 N/A / error raw values)."""
    compared = 0
    for i, payload in enumerate(payloads):
        ref = message.decode(payload, decode_choices=False)
        for name, value in ref.items():
            ours = decoded[name][i]
            if math.isnan(ours):
                assert j1939, f"{message.name}.{name} frame {i}: NaN but cantools gives {value}"
                sig = message.get_signal_by_name(name)
                raw = (value - sig.offset) / sig.scale
                assert round(raw) >= j1939_invalid_from(sig.length), (message.name, name, value)
            else:
                assert ours == value, f"{message.name}.{name} frame {i}: {ours!r} != cantools {value!r}"
            compared += 1
    return compared


def test_toyota_dbc_on_every_real_comma2k19_frame(realdata):
    """55 458 real RAV4 frames with an id of the DBC (SOURCE.md; all buses), big-endian signals."""
    db = cantools.database.load_file(str(realdata / TOYOTA_DBC), strict=False)
    t, address, payloads = comma_can(realdata, bus0_only=False)
    compared = frames = 0
    for message in db.messages:
        rows = np.flatnonzero(address == message.frame_id)
        if rows.size == 0:
            continue
        frames += rows.size
        data = [padded(payloads[i], message.length) for i in rows]
        decoded = CompiledMessage(message).decode(_matrix(data, message.length), np.full(rows.size, message.length))
        compared += _assert_equal_to_cantools(message, data, decoded)
    assert frames == 55_458  # the count SOURCE.md states for ids in this DBC
    assert compared > 200_000


def test_css_j1939_and_canmod_dbcs_on_every_real_mf4_frame(realdata, css_mf4_messages):
    """Real CANedge MF4: J1939 messages matched by PGN (the log's SA is 0x00, the DBC's 0xFE)."""
    database = load_databases([realdata / p for p in CSS_DBCS], cache=False)  # msg.message: cantools
    matched = {}
    for chunk in [chunk_from_messages(css_mf4_messages)]:
        for i in range(len(chunk)):
            msg = database.match(int(chunk.can_id[i]), bool(chunk.extended[i]))
            if msg is not None:
                matched.setdefault(msg.name, (msg, []))[1].append(bytes(chunk.data[i, :chunk.length[i]]))
    assert {"EEC1", "CCVS1", "gnss_imu"} <= set(matched)
    for name, (msg, payloads) in matched.items():
        data = _matrix(payloads, max(8, msg.length))
        decoded = msg.decode(data, np.array([len(p) for p in payloads]))
        _assert_equal_to_cantools(msg.message, payloads, decoded, j1939=msg.j1939)
    # the values SOURCE.md states
    scan = scan_can_log(realdata / CSS_MF4, database, {"EEC1": {"EngineSpeed"}, "CCVS1": {"WheelBasedVehicleSpeed"},
                                                         "gnss_imu": {"AngularRateZ"}})
    _, rpm = scan.series("EEC1", "EngineSpeed")
    assert rpm.size == 12_719 and 646.0 < rpm.min() and rpm.max() < 654.0
    _, speed = scan.series("CCVS1", "WheelBasedVehicleSpeed")
    assert speed.size == 1_272 and np.all(speed == 0.0)
    _, yaw = scan.series("gnss_imu", "AngularRateZ")
    assert yaw.size == 11_358 and np.abs(yaw).max() <= 250.0
    assert scan.frames == 57_849 and scan.error_frames == 0
    assert scan.source_addresses["EEC1"] == {0x00}


SYNTH_DBC = """VERSION ""
NS_ :
BS_:
BU_: X
BO_ 300 MUXED: 8 X
 SG_ Mode M : 0|4@1+ (1,0) [0|15] "" X
 SG_ TempA m0 : 8|12@1- (0.5,-10) [0|0] "degC" X
 SG_ TempB m1 : 8|16@0+ (0.01,0) [0|0] "" X
 SG_ Always : 63|8@0- (1,0) [0|0] "" X
BO_ 2147484672 FLOATS: 16 X
 SG_ F32 : 0|32@1- (1,0) [0|0] "" X
 SG_ F64 : 32|64@1- (2,1) [0|0] "" X
 SG_ Wide : 103|64@0+ (1,0) [0|0] "" X
BO_ 400 FD64: 64 X
 SG_ Late : 500|12@1+ (0.25,0) [0|0] "" X
 SG_ Cross : 55|33@0- (0.001,0) [0|0] "" X
SIG_VALTYPE_ 2147484672 F32 : 1;
SIG_VALTYPE_ 2147484672 F64 : 2;
"""


def test_random_payloads_cover_mux_floats_wide_and_fd_signals():
    """Multiplexed, IEEE float, 64-bit and CAN FD 64-byte signals on 500 random payloads each."""
    db = cantools.database.load_string(SYNTH_DBC, "dbc", strict=False)
    rng = np.random.default_rng(7)
    for message in db.messages:
        data = rng.integers(0, 256, (500, message.length), dtype=np.uint8)
        if message.name == "FLOATS":  # finite IEEE values so == comparisons are meaningful
            data[:, 0:4] = np.frombuffer(rng.normal(size=500).astype("<f4").tobytes(), np.uint8).reshape(500, 4)
            data[:, 4:12] = np.frombuffer(rng.normal(size=500).astype("<f8").tobytes(), np.uint8).reshape(500, 8)
        decoded = CompiledMessage(message).decode(data, np.full(500, message.length))
        payloads = [bytes(row) for row in data]
        for i, payload in enumerate(payloads):
            try:
                ref = message.decode(payload, decode_choices=False)
            except cantools.database.errors.DecodeError:  # a multiplexer value no branch has:
                for name, value in decoded.items():           # every branch signal must be NaN
                    if message.get_signal_by_name(name).multiplexer_signal is not None:
                        assert math.isnan(value[i])
                continue
            for name, value in decoded.items():
                if name in ref:
                    assert value[i] == ref[name], (message.name, name, i)
                else:  # another multiplexer branch: cantools omits it, we give NaN
                    assert math.isnan(value[i]), (message.name, name, i)


def test_j1939_not_available_and_error_values_are_nan():
    db = cantools.database.load_string(
        'VERSION ""\nNS_ :\nBS_:\nBU_: X\nBO_ 2364540158 EEC1: 8 X\n'
        ' SG_ Rpm : 24|16@1+ (0.125,0) [0|8031.875] "rpm" X\n SG_ Torque : 8|8@1+ (1,-125) [0|0] "%" X\n'
        ' SG_ Mode : 0|4@1+ (1,0) [0|0] "" X\n'
        'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";\n'
        'BA_ "VFrameFormat" BO_ 2364540158 3;\n', "dbc", strict=False)
    message = CompiledMessage(db.messages[0])
    assert message.j1939
    rpm = [0xFAFF, 0xFB00, 0xFE12, 0xFFFF, 0x1900]
    torque = [0xFA, 0xFB, 0xFE, 0xFF, 100]
    mode = [0xD, 0xE, 0xF, 0x0, 0x3]
    data = np.zeros((5, 8), np.uint8)
    for i in range(5):
        data[i, 3], data[i, 4] = rpm[i] & 0xFF, rpm[i] >> 8
        data[i, 1] = torque[i]
        data[i, 0] = mode[i]
    out = message.decode(data, np.full(5, 8))
    np.testing.assert_array_equal(np.isnan(out["Rpm"]), [False, True, True, True, False])
    assert out["Rpm"][0] == 0xFAFF * 0.125 and out["Rpm"][4] == 0x1900 * 0.125
    np.testing.assert_array_equal(np.isnan(out["Torque"]), [False, True, True, True, False])
    np.testing.assert_array_equal(np.isnan(out["Mode"]), [False, True, True, False, False])


def test_short_frames_leave_signals_nan_instead_of_garbage():
    db = cantools.database.load_string(SYNTH_DBC, "dbc", strict=False)
    message = CompiledMessage(db.get_message_by_name("MUXED"))
    data = np.zeros((2, 8), np.uint8)
    out = message.decode(data, np.array([8, 3]))
    assert out["TempA"][0] == -10.0 and math.isnan(out["Always"][1]) and out["TempA"][1] == -10.0


def test_j1939_pgn_matching_ignores_priority_source_and_pdu1_destination():
    from formats.can_db import CanDatabase

    db = cantools.database.load_string(
        'VERSION ""\nNS_ :\nBS_:\nBU_: X\n'
        'BO_ 2348810494 TSC1: 8 X\n SG_ Req : 8|16@1+ (0.125,0) [0|0] "rpm" X\n'      # 0x0C0000FE: PGN 0 (PDU1)
        'BO_ 2566844926 CCVS1: 8 X\n SG_ Speed : 8|16@1+ (0.00390625,0) [0|0] "km/h" X\n'  # 0x18FEF1FE (PDU2)
        'BO_ 2566845182 OTHER: 8 X\n SG_ V : 0|8@1+ (1,0) [0|0] "" X\n'                  # 0x18FEF2FE
        'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";\n'
        'BA_DEF_DEF_ "VFrameFormat" "J1939PG";\n', "dbc", strict=False)
    database = CanDatabase()
    for m in db.messages:
        database.add(CompiledMessage(m))
    assert database.match(0x18FEF100, True).name == "CCVS1"    # other source address
    assert database.match(0x0CFEF121, True).name == "CCVS1"    # other priority and source
    assert database.match(0x18FEF221, True).name == "OTHER"    # PDU2: the group extension counts
    assert database.match(0x0C000A21, True).name == "TSC1"     # PDU1: destination 0x0A, source 0x21
    assert database.match(0x18FEF100, False) is None           # an 11-bit id never matches by PGN
    assert database.match(0x18EA0021, True) is None            # another PGN


SENTINEL_DBC = """VERSION ""
NS_ :
BS_:
BU_: X
BO_ 500 SENT: 8 X
 SG_ VehSpeed : 0|16@1+ (0.01,0) [0|655.34] "km/h" X
 SG_ Speed8 : 16|8@1+ (1,0) [0|253] "km/h" X
 SG_ Steer : 24|16@1- (0.1,0) [-3276.7|3276.6] "deg" X
 SG_ PositionValid : 40|1@1+ (1,0) [0|1] "" X
 SG_ State : 48|8@1+ (1,0) [0|255] "" X
 SG_ Speed2 : 56|8@1+ (1,0) [0|254] "km/h" X
VAL_ 500 VehSpeed 65535 "SNA" ;
VAL_ 500 Speed8 255 "Signal not available" 254 "Error" ;
VAL_ 500 Steer -32768 "Invalid" 32767 "SNA" ;
VAL_ 500 PositionValid 0 "Invalid" 1 "Valid" ;
VAL_ 500 State 0 "off" 1 "on" 2 "error" ;
VAL_ 500 Speed2 0 "Standstill" 255 "SNA" ;
"""


def test_value_table_sentinels_are_nan_and_states_are_values():
    """VAL_ 65535 "SNA" on a speed: cantools decodes 655.35 km/h (and an 8-bit 255 "not available"
    as 255 km/h, inside every plausibility range). Such codes are NaN; a state field's "Invalid"
    or "error" is a state and stays its value. Everything else equals cantools."""
    db = cantools.database.load_string(SENTINEL_DBC, "dbc", strict=False)
    message = db.get_message_by_name("SENT")
    compiled = CompiledMessage(message)
    rng = np.random.default_rng(5)
    data = rng.integers(0, 256, (400, 8), dtype=np.uint8)
    data[::4, 0:2] = 0xFF                           # VehSpeed SNA
    data[1::4, 2] = 0xFF
    data[2::4, 2] = 0xFE                            # Speed8 n/a, error
    data[3::8, 3:5] = [0x00, 0x80]                  # Steer -32768
    data[7::8, 3:5] = [0xFF, 0x7F]                  # Steer 32767
    data[::5, 6] = 2                                # State "error"
    data[::3, 7] = 0xFF                             # Speed2 SNA
    data[1::3, 7] = 0
    decoded = compiled.decode(data, np.full(400, 8))
    nan_expected = {"VehSpeed": lambda r: round(r["VehSpeed"] * 100) == 65535, "Speed8": lambda r: r["Speed8"] >= 254,
                    "Steer": lambda r: round(r["Steer"] * 10) in (-32768, 32767), "Speed2": lambda r: r["Speed2"] == 255}
    for i, row in enumerate(data):
        ref = message.decode(bytes(row), decode_choices=False)
        for name, value in ref.items():
            if name in nan_expected and nan_expected[name](ref):
                assert math.isnan(decoded[name][i]), (name, i, value)
            else:
                assert decoded[name][i] == value, (name, i, decoded[name][i], value)
    assert np.isnan(decoded["VehSpeed"]).sum() >= 100 and np.isnan(decoded["Speed8"]).sum() >= 200   # + random hits
    sig = compiled.signals
    assert not sig["VehSpeed"].discrete and not sig["Speed8"].discrete and not sig["Steer"].discrete
    assert sig["PositionValid"].discrete and sig["State"].discrete and sig["Speed2"].discrete   # a real state
    assert not sig["PositionValid"].sentinels and not sig["State"].sentinels and sig["Speed2"].sentinels == {255}
