"""Read a CAN log end to end: frames (chunked) -> matched messages -> decoded signal samples.

:func:`scan_can_log` streams the log once. Per chunk, frames are grouped by identifier with one
sort, each wanted message's frames are decoded together (:mod:`formats.can_decode`), and only
the decoded samples of the wanted signals are kept: memory grows with the signals asked for,
not with the log. Error frames, remote frames and frames whose id no database knows are
skipped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formats.can_db import CanDatabase
from formats.can_frames import open_frames


@dataclass
class IdStats:
    """One identifier of the log: frame count and time span (log time, s)."""

    can_id: int
    extended: bool
    count: int = 0
    first_s: float = float("inf")
    last_s: float = float("-inf")
    message: str | None = None
    lengths: set = field(default_factory=set)
    fd: bool = False
    max_gap_s: float = 0.0
    max_gap_at_s: float = float("nan")
    last_seen: float = float("nan")
    channels: set = field(default_factory=set)

    @property
    def rate_hz(self) -> float:
        span = self.last_s - self.first_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else float("nan")

    @property
    def label(self) -> str:
        return f"0x{self.can_id:08X}" if self.extended else f"0x{self.can_id:03X}"


@dataclass
class SignalStats:
    """Decoded-signal summary kept while streaming (inspect)."""

    count: int = 0
    valid: int = 0
    minimum: float = float("inf")
    maximum: float = float("-inf")
    unit: str | None = None
    short: int = 0       # frames too short for the signal's bytes (NaN, counted in count, not in valid)


@dataclass
class ShortFrames:
    """Frames of one message too short (DLC) for the bytes one of its signals needs (``need_bytes``)."""

    need_bytes: int
    count: int = 0
    lengths: set = field(default_factory=set)   # the short frames' payload lengths (bytes)

    def add(self, lengths: np.ndarray) -> None:
        short = lengths[lengths < self.need_bytes]
        if short.size:
            self.count += int(short.size)
            if len(self.lengths) < 8:
                self.lengths.update(np.unique(short).tolist())


@dataclass
class CanScan:
    """The result of one pass over a CAN log."""

    path: Path
    format: str
    reader: str
    frames: int = 0
    error_frames: int = 0
    remote_frames: int = 0
    unknown_frames: int = 0
    short_frames: int = 0
    first_s: float = float("inf")
    last_s: float = float("-inf")
    ids: dict[int, IdStats] = field(default_factory=dict)
    # (message, signal) -> bus channel -> value chunks; message -> bus channel -> time chunks
    # (the times are shared by the message's signals)
    samples: dict[tuple[str, str], dict[int, list]] = field(default_factory=dict)
    times: dict[str, dict[int, list]] = field(default_factory=dict)
    signal_stats: dict[tuple[str, str], SignalStats] = field(default_factory=dict)
    # (message, signal) -> bus channel -> ShortFrames: frames too short for the signal (its sample is NaN)
    short_for_signal: dict[tuple[str, str], dict[int, "ShortFrames"]] = field(default_factory=dict)
    source_addresses: dict[str, set] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    def short_frames_for(self, message: str, signal: str, bus: int | None = None) -> ShortFrames | None:
        """The frames of ``message`` (on ``bus``, or all buses) too short for ``signal``, or None if none were."""
        per_bus = self.short_for_signal.get((message, signal), {})
        chosen = [per_bus[b] for b in sorted(per_bus) if bus is None or b == bus]
        if not chosen:
            return None
        total = ShortFrames(chosen[0].need_bytes)
        for part in chosen:
            total.count += part.count
            total.lengths |= part.lengths
        return total if total.count else None

    def buses(self, message: str, signal: str) -> list[int]:
        """The bus channels (as the log numbers them) on which the signal's message arrived."""
        return sorted(self.samples.get((message, signal), {}))

    def series(self, message: str, signal: str, bus: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(time s, value) of one decoded signal, from one bus or (None) all buses merged in time order."""
        per_bus = self.samples.get((message, signal), {})
        chosen = [b for b in sorted(per_bus) if bus is None or b == bus]
        if not chosen:
            return np.zeros(0), np.zeros(0)
        parts_t, parts_v = [], []
        for b in chosen:
            times, values = self.times[message][b], per_bus[b]
            if len(times) > 1:
                times[:] = [np.concatenate(times)]
            if len(values) > 1:
                values[:] = [np.concatenate(values)]
            parts_t.append(times[0])
            parts_v.append(values[0])
        if len(chosen) == 1:
            return parts_t[0], parts_v[0]
        t, v = np.concatenate(parts_t), np.concatenate(parts_v)
        order = np.argsort(t, kind="stable")
        return t[order], v[order]


def scan_can_log(path: Path, database: CanDatabase, wanted: dict[str, set[str]] | None = None, *,
                 summarise_all: bool = False, chunk_frames: int | None = None) -> CanScan:
    """Stream ``path`` once.

    ``wanted``: message name -> signal names whose samples are kept. ``summarise_all``: keep
    :class:`SignalStats` for every signal of every matched message (inspect) instead of samples.
    """
    kwargs = {} if chunk_frames is None else {"chunk_frames": chunk_frames}
    source = open_frames(path, **kwargs)
    scan = CanScan(path=Path(path), format=source.format, reader=source.reader)
    wanted = wanted or {}
    for chunk in source.chunks():
        n = len(chunk)
        if n == 0:
            continue
        scan.frames += n
        scan.first_s = min(scan.first_s, float(chunk.time_s.min()))
        scan.last_s = max(scan.last_s, float(chunk.time_s.max()))
        scan.error_frames += int(np.count_nonzero(chunk.error))
        scan.remote_frames += int(np.count_nonzero(chunk.remote & ~chunk.error))
        usable = ~(chunk.error | chunk.remote)
        if not usable.all():
            chunk = chunk.take(np.flatnonzero(usable))
        if len(chunk) == 0:
            continue
        key = chunk.can_id.astype(np.int64) | (chunk.extended.astype(np.int64) << 29)
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        bounds = np.flatnonzero(np.diff(sorted_key)) + 1
        starts = np.concatenate(([0], bounds))
        ends = np.concatenate((bounds, [len(sorted_key)]))
        t_sorted = chunk.time_s[order]
        tmin = np.minimum.reduceat(t_sorted, starts)
        tmax = np.maximum.reduceat(t_sorted, starts)
        for i, (s, e) in enumerate(zip(starts, ends)):
            k = int(sorted_key[s])
            can_id, ext = k & 0x1FFFFFFF, bool(k >> 29)
            st = scan.ids.get(k)
            if st is None:
                st = scan.ids[k] = IdStats(can_id, ext)
                msg = database.match(can_id, ext)
                st.message = msg.name if msg is not None else None
            st.count += int(e - s)
            st.first_s = min(st.first_s, float(tmin[i]))
            st.last_s = max(st.last_s, float(tmax[i]))
            rows = order[s:e]
            if summarise_all:  # longest interval between frames of this id (file order)
                times_id = t_sorted[s:e]
                if np.isfinite(st.last_seen):
                    times_id = np.concatenate(([st.last_seen], times_id))
                if times_id.size > 1:
                    steps = np.diff(times_id)
                    j = int(np.argmax(steps))
                    if steps[j] > st.max_gap_s:
                        st.max_gap_s, st.max_gap_at_s = float(steps[j]), float(times_id[j])
                st.last_seen = float(t_sorted[e - 1])
            if len(st.lengths) < 8:
                st.lengths.update(np.unique(chunk.length[rows]).tolist())
            st.fd = st.fd or bool(chunk.fd[rows].any())
            if len(st.channels) < 4:
                st.channels.update(np.unique(chunk.channel[rows]).tolist())
            if st.message is None:
                scan.unknown_frames += int(e - s)
                continue
            msg = database.match(can_id, ext)
            if msg.j1939 and ext:
                scan.source_addresses.setdefault(msg.name, set()).add(can_id & 0xFF)
            names = wanted.get(msg.name)
            if not names and not summarise_all:
                continue
            lengths = chunk.length[rows]
            short = lengths < msg.length
            if short.any():
                scan.short_frames += int(np.count_nonzero(short))
            data = chunk.data[rows]
            decoded = msg.decode(data, lengths, None if summarise_all else names)
            times = t_sorted[s:e]
            if names:
                chans = chunk.channel[rows]
                if bool((chans == chans[0]).all()):
                    groups = [(int(chans[0]), slice(None))]
                else:
                    groups = [(int(c), np.flatnonzero(chans == c)) for c in np.unique(chans)]
                for bus, sel in groups:  # copies: a view would keep the whole chunk's times alive
                    scan.times.setdefault(msg.name, {}).setdefault(bus, []).append(times[sel].copy())
                    for name in names:
                        scan.samples.setdefault((msg.name, name), {}).setdefault(bus, []).append(
                            decoded[name][sel])
                        if short.any():
                            need = msg.signals[name].end_byte
                            per_bus = scan.short_for_signal.setdefault((msg.name, name), {})
                            per_bus.setdefault(bus, ShortFrames(need)).add(lengths[sel])
            for name, values in decoded.items():
                if summarise_all:
                    ss = scan.signal_stats.setdefault((msg.name, name), SignalStats(unit=msg.signals[name].unit))
                    finite = values[np.isfinite(values)]
                    ss.count += len(values)
                    ss.valid += len(finite)
                    if short.any():
                        ss.short += int(np.count_nonzero(lengths < msg.signals[name].end_byte))
                    if finite.size:
                        ss.minimum = min(ss.minimum, float(finite.min()))
                        ss.maximum = max(ss.maximum, float(finite.max()))
    scan.warnings.extend(source.warnings)
    scan.stats.update(source.stats)
    for name, addresses in scan.source_addresses.items():
        if len(addresses) > 1 and name in wanted:
            scan.warnings.append(
                f"{path.name}: J1939 message {name} comes from {len(addresses)} source addresses "
                f"({', '.join(f'0x{a:02X}' for a in sorted(addresses))}); their samples are merged")
    return scan
