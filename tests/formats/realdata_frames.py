"""Helpers that read the real CAN frames of the real third-party logs (see tests/conftest.py), no copies."""

from __future__ import annotations

from pathlib import Path

import numpy as np

COMMA_SEGMENT = "comma2k19/b0c9d2329ad1606b_2018-08-02--08-34-47/40"
TOYOTA_DBC = "opendbc/toyota_rav4_2017_pt_generated.dbc"
CSS_MF4 = "css-electronics/LOG/11111111/00000012/00000001.MF4"
CSS_DBCS = ("css-electronics/CSS-Electronics-SAE-J1939-DEMO.dbc", "css-electronics/canmod-gps.dbc")


def comma_can(realdata: Path, bus0_only: bool = True):
    """Raw CAN of the comma2k19 segment (bus 0 by default): (t (s, boot time), address, payloads)."""
    base = realdata / COMMA_SEGMENT / "processed_log" / "CAN" / "raw_can"
    t = np.load(base / "t")
    address = np.load(base / "address")
    data = np.load(base / "data")
    src = np.load(base / "src")
    bus0 = src == 0 if bus0_only else np.ones(src.shape, bool)
    return t[bus0], address[bus0], [bytes(x) for x in data[bus0]]


def comma_reference(realdata: Path, name: str):
    base = realdata / COMMA_SEGMENT / "processed_log" / "CAN" / name
    return np.load(base / "t"), np.load(base / "value")


def padded(payload: bytes, length: int) -> bytes:
    """comma2k19 stores payloads in |S8, which drops trailing NULs: pad to the DBC length."""
    return payload.ljust(length, b"\0")[: max(length, len(payload))]
