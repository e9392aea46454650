"""Vectorised CAN signal extraction: many frames of one message decoded at once.

A :class:`CompiledMessage` turns a cantools message into bit arithmetic on a ``(n, width)``
``uint8`` payload matrix: one shift-and-mask per payload byte a signal spans, vectorised over
the ``n`` frames, instead of one Python call per frame. The result equals cantools'
``decode_message(data, decode_choices=False)`` for every frame (checked frame by frame in
``tests/formats/test_can_decode.py``), with three deliberate differences:

* a signal whose multiplexer selects another branch is NaN in that frame (cantools omits it);
* a frame shorter than the bytes a signal needs leaves that signal NaN (cantools raises);
* in J1939 messages (``message.protocol == "j1939"``) the raw "error" and "not available"
  values of SAE J1939-71 (section 5.1.4, parameter ranges) are NaN, never a number;
* in any message, a raw value the database's value table names as no value (``VAL_ ... 65535
  "SNA"``: see :func:`sentinel_codes`) is NaN, never a number.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np


def j1939_invalid_from(length_bits: int) -> int | None:
    """The first raw value that is not a valid J1939 parameter value, or None.

    SAE J1939-71, parameter ranges: 8-bit parameters are valid up to 0xFA, 16-bit up to 0xFAFF,
    32-bit up to 0xFAFFFFFF (above: reserved, error indicator 0xFE.., not available 0xFF..);
    2-bit and 4-bit status fields use the top two values for error / not available; any
    other length: only the all-ones value ("not available") is masked.
    """
    if length_bits in (8, 16, 24, 32, 64):
        return 0xFB << (length_bits - 8)
    if length_bits in (2, 4):
        return (1 << length_bits) - 2
    if length_bits >= 3:
        return (1 << length_bits) - 1
    return None


def j1939_pgn_key(can_id: int) -> int:
    """The PGN part of a 29-bit J1939 id, shifted as in the id (SAE J1939-21).

    Priority (bits 26-28) and source address (bits 0-7) are dropped. PDU2 (PF >= 240): the PS
    byte is the group extension and part of the PGN (``id & 0x03FFFF00``). PDU1 (PF < 240): PS is
    the destination address, not part of the PGN, so it is dropped too (``id & 0x03FF0000``).
    """
    pf = (can_id >> 16) & 0xFF
    return can_id & (0x03FFFF00 if pf >= 240 else 0x03FF0000)


# A value-table label that says the raw value is no measurement ("signal not available", "invalid")
_NO_VALUE_LABEL = re.compile(
    r"\b(?:sna|n/?a|not[\s_-]*avail\w*|unavail\w*|invalid|error|err|fault\w*|init\w*|undefined|unknown|reserved"
    r"|no[\s_-]*(?:signal|data|value))\b", re.IGNORECASE)
SENTINEL_CODES = 16   # how near the all-ones (or, signed, the sign boundary) a code must be to be a sentinel


def sentinel_codes(choices, length_bits: int, signed: bool) -> frozenset[int]:
    """The raw bit patterns (unsigned, ``length_bits`` wide) that a value table marks as no value.

    Databases mark a measured signal's "signal not available" / "error" codes with a value table
    (``VAL_ 100 VehSpeed 65535 "SNA" ;``); cantools decodes them as numbers (655.35 km/h, or
    255 km/h for an 8-bit speed, inside every plausibility range). A code is a sentinel when its
    label says no value (:data:`_NO_VALUE_LABEL`), the signal has at least 8 bits, and the code is
    one of the ``SENTINEL_CODES`` highest (all ones), or for a signed signal next to the sign
    boundary (its largest or most negative values): where such codes sit. Codes of small state
    fields (``PositionValid 0 "Invalid" 1 "Valid"``, ``STATE 2 "error"``) are states, not sentinels.
    """
    if not choices or length_bits < 8:
        return frozenset()
    mask = (1 << length_bits) - 1
    top = mask - SENTINEL_CODES + 1
    boundary = 1 << (length_bits - 1)
    out = set()
    for value, label in choices.items():
        try:
            code = int(value) & mask
        except (TypeError, ValueError):
            continue
        near_boundary = signed and boundary - SENTINEL_CODES <= code < boundary + SENTINEL_CODES
        if _NO_VALUE_LABEL.search(str(label)) and (code >= top or near_boundary):
            out.add(code)
    return frozenset(out)


@dataclass(frozen=True)
class _ByteSlice:
    byte: int    # payload byte index
    shift: int   # right shift inside the byte
    mask: int    # mask after the shift
    out: int     # left shift into the raw value


@dataclass(frozen=True)
class CompiledSignal:
    """One signal as byte slices. ``end_byte`` is the number of bytes a frame must have."""

    name: str
    length: int
    signed: bool
    is_float: bool
    scale: float
    offset: float
    slices: tuple[_ByteSlice, ...]
    end_byte: int
    mux_signal: str | None
    mux_ids: frozenset[int]
    is_multiplexer: bool
    invalid_from: int | None   # J1939: raw values >= this are NaN
    discrete: bool             # choices (other than sentinels), a multiplexer or a 1-bit flag: not interpolated
    unit: str | None
    sentinels: frozenset[int] = frozenset()   # raw codes the value table names as no value: NaN


def _slices(start: int, length: int, byte_order: str) -> tuple[tuple[_ByteSlice, ...], int]:
    out: list[_ByteSlice] = []
    if byte_order == "little_endian":
        # Intel: bit i of the payload is bit i % 8 of byte i // 8; the LSB sits at ``start``.
        first, last = start, start + length - 1
        for b in range(first // 8, last // 8 + 1):
            lo, hi = max(first, 8 * b), min(last, 8 * b + 7)
            out.append(_ByteSlice(b, lo - 8 * b, (1 << (hi - lo + 1)) - 1, lo - first))
        return tuple(out), last // 8 + 1
    # Motorola: ``start`` is the MSB in DBC (sawtooth) numbering. On the linear big-endian
    # index j (byte j // 8, bit 7 - j % 8) the signal runs from the MSB at m to m + length - 1.
    m = (start // 8) * 8 + (7 - start % 8)
    last = m + length - 1
    for b in range(m // 8, last // 8 + 1):
        lo, hi = max(m, 8 * b), min(last, 8 * b + 7)
        out.append(_ByteSlice(b, 7 - (hi - 8 * b), (1 << (hi - lo + 1)) - 1, last - hi))
    return tuple(out), last // 8 + 1


def compile_signal(signal, *, j1939: bool) -> CompiledSignal:
    slices, end_byte = _slices(signal.start, signal.length, signal.byte_order)
    conversion = getattr(signal, "conversion", None)
    scale = float(getattr(conversion, "scale", signal.scale))
    offset = float(getattr(conversion, "offset", signal.offset))
    invalid = j1939_invalid_from(signal.length) if (j1939 and not signal.is_signed and not signal.is_float) else None
    choices = signal.choices or {}
    sentinels = frozenset() if signal.is_float else sentinel_codes(choices, signal.length, bool(signal.is_signed))
    return CompiledSignal(
        name=signal.name,
        length=signal.length,
        signed=bool(signal.is_signed),
        is_float=bool(signal.is_float),
        scale=scale,
        offset=offset,
        slices=slices,
        end_byte=end_byte,
        mux_signal=signal.multiplexer_signal,
        mux_ids=frozenset(signal.multiplexer_ids or ()),
        is_multiplexer=bool(signal.is_multiplexer),
        invalid_from=invalid,
        discrete=(len(choices) > len(sentinels)) or bool(signal.is_multiplexer) or signal.length == 1,
        unit=signal.unit,
        sentinels=sentinels,
    )


def extract_raw(data: np.ndarray, sig: CompiledSignal) -> np.ndarray:
    """Raw (unscaled) unsigned value of ``sig`` in every row of ``data`` (n, width) uint8 -> (n,) uint64.

    Bytes beyond the matrix width read as 0 (callers mask short frames).
    """
    n, width = data.shape
    raw = np.zeros(n, dtype=np.uint64)
    for s in sig.slices:
        if s.byte >= width:
            continue
        part = data[:, s.byte].astype(np.uint64)
        if s.shift:
            part >>= np.uint64(s.shift)
        part &= np.uint64(s.mask)
        if s.out:
            part <<= np.uint64(s.out)
        raw |= part
    return raw


def _to_number(raw: np.ndarray, sig: CompiledSignal) -> np.ndarray:
    """Raw bits -> the integer or float value cantools scales (sign extension, IEEE floats)."""
    if sig.is_float:
        if sig.length == 32:
            return raw.astype(np.uint32).view(np.float32).astype(np.float64)
        return raw.view(np.float64).copy()
    if sig.signed:
        if sig.length == 64:
            return raw.view(np.int64).astype(np.float64)
        value = raw.astype(np.int64)
        sign = np.int64(1) << np.int64(sig.length - 1)
        value = np.where(value & sign, value - (sign << np.int64(1)), value)
        return value.astype(np.float64)
    return raw.astype(np.float64)


class CompiledMessage:
    """A cantools message compiled for :meth:`decode` on many frames at once."""

    def __init__(self, message, *, database_name: str = ""):
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.is_extended: bool = bool(message.is_extended_frame)
        self.length: int = int(message.length)
        self.j1939: bool = getattr(message, "protocol", None) == "j1939"
        self.database_name = database_name
        self.signals: dict[str, CompiledSignal] = {
            s.name: compile_signal(s, j1939=self.j1939) for s in message.signals
        }

    @property
    def pgn_key(self) -> int:
        """J1939 match key of this message's id (see :func:`j1939_pgn_key`)."""
        return j1939_pgn_key(self.frame_id)

    def decode(self, data: np.ndarray, lengths: np.ndarray, names=None) -> dict[str, np.ndarray]:
        """Physical values of ``names`` (default: all signals) for frames ``data`` (n, width) uint8.

        ``lengths`` (n,) are the payload lengths in bytes. Returns name -> float64 (n,), NaN where
        the frame is too short, the multiplexer selects another branch or (J1939) the value is
        "not available"/"error".
        """
        wanted = list(self.signals) if names is None else list(names)
        lengths = np.asarray(lengths)
        raws: dict[str, np.ndarray] = {}
        valid: dict[str, np.ndarray] = {}

        def raw_of(name: str) -> np.ndarray:
            if name not in raws:
                raws[name] = extract_raw(data, self.signals[name])
            return raws[name]

        def valid_of(name: str) -> np.ndarray:
            if name in valid:
                return valid[name]
            sig = self.signals[name]
            ok = lengths >= sig.end_byte
            if sig.mux_signal is not None:
                mux_raw = raw_of(sig.mux_signal)
                ok = ok & valid_of(sig.mux_signal) & np.isin(mux_raw, np.fromiter(sig.mux_ids, np.uint64))
            valid[name] = ok
            return ok

        out: dict[str, np.ndarray] = {}
        for name in wanted:
            sig = self.signals[name]
            raw = raw_of(name)
            ok = valid_of(name)
            if sig.invalid_from is not None:
                ok = ok & (raw < np.uint64(sig.invalid_from))
            if sig.sentinels:
                ok = ok & ~np.isin(raw, np.fromiter(sig.sentinels, np.uint64))
            # physical = raw * factor + offset (DBC linear conversion)
            value = _to_number(raw, sig) * sig.scale + sig.offset
            value[~ok] = np.nan
            out[name] = value
        return out
