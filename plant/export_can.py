"""CAN logs (Vector BLF and ASC) of a simulated run, encoded with the database of ``plant.dbc``.

Each frame of ``plant.dbc.messages_for(the run's channels)`` (the paper vehicle's:
``plant.dbc.MESSAGES``) is sent every ``every``-th sensor sample at the sample
instant plus the frame's bus latency ``offset_s``, with absolute timestamps from
``start_unix_s``. A frame whose mapped channels include a dropped sample (NaN) is not sent (its
rolling counter still advances, as a lost frame's would); values outside a signal's range are
clipped to it, as a real sensor saturates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Mapping

import can
import numpy as np

from plant.dbc import (ENGINE_PER_WHEEL_SPEED, UNDESCRIBED_FRAMES, MessageSpec, can_layout, database_text,
                       load_database_text, messages_for)
from plant.export_files import atomic_path
from plant.export_layout import UNIT_TO_SI, LogLayout


@dataclass
class CanExport:
    """Frames of one run plus what happened on the way: the channels written, drops, clips."""

    frames: list[can.Message]
    channels: set[str]
    dropped_frames: dict[str, int] = field(default_factory=dict)
    clipped_values: dict[str, int] = field(default_factory=dict)


def _signal_values(spec: MessageSpec, sensors: Mapping[str, np.ndarray], layout: LogLayout,
                   idx: np.ndarray) -> dict[str, np.ndarray] | None:
    """Physical values (log units) of every signal of ``spec`` at samples ``idx``; None if a channel is absent."""
    values: dict[str, np.ndarray] = {}
    for sig in spec.signals:
        if sig.channel is not None:
            if sig.channel not in sensors:
                return None
            values[sig.name] = layout.channels[sig.channel].to_log(np.asarray(sensors[sig.channel])[idx])
        elif sig.derived == "counter":
            values[sig.name] = (idx // spec.every) % (1 << sig.length)
        elif sig.derived == "wheel_based_speed_kmh":
            if "speed" not in sensors:
                return None
            values[sig.name] = np.asarray(sensors["speed"], dtype=float)[idx] / UNIT_TO_SI["km/h"]
        else:  # pragma: no cover - a MessageSpec typo, caught by the database tests
            raise ValueError(f"signal {sig.name} has neither a channel nor a known derived value")
    return values


def can_frames(time_s: np.ndarray, sensors: Mapping[str, np.ndarray], start_unix_s: float) -> CanExport:
    """Encode a run's sensor channels (SI / ISO, (N,) each) into timestamped CAN frames.

    ``time_s`` (N,) is the sensor time, s; frame timestamps are ``start_unix_s + time_s -
    time_s[0] + offset_s`` (absolute, s since the Unix epoch), sorted.
    """
    messages = messages_for(sensors)
    db = load_database_text(database_text(messages))
    layout = can_layout(messages)
    time_s = np.asarray(time_s, dtype=float)
    t_rel = time_s - time_s[0]
    frames: list[can.Message] = []
    export = CanExport(frames=frames, channels=set())
    for spec in messages:
        idx = np.arange(0, len(time_s), spec.every)
        values = _signal_values(spec, sensors, layout, idx)
        if values is None:
            continue
        message = db.get_message_by_frame_id(spec.frame_id)
        export.channels.update(s.channel for s in spec.signals if s.channel is not None)
        lost = np.zeros(len(idx), dtype=bool)
        for sig in spec.signals:
            if sig.channel is not None:
                lost |= ~np.isfinite(values[sig.name])
        export.dropped_frames[spec.name] = int(lost.sum())
        clipped = 0
        for sig in message.signals:
            v = values[sig.name]
            good = np.isfinite(v)
            over = good & ((v < sig.minimum) | (v > sig.maximum))
            clipped += int(over.sum())
            values[sig.name] = np.clip(v, sig.minimum, sig.maximum)
        export.clipped_values[spec.name] = clipped
        stamps = start_unix_s + t_rel[idx] + spec.offset_s
        names = [s.name for s in spec.signals]
        columns = [values[n] for n in names]
        for k in np.flatnonzero(~lost):
            data = message.encode({n: float(col[k]) for n, col in zip(names, columns)}, padding=True)
            frames.append(can.Message(timestamp=float(stamps[k]), arbitration_id=spec.frame_id,
                                      is_extended_id=spec.extended, dlc=len(data), data=data,
                                      channel=0, is_rx=True))
    frames.extend(_engine_frames(t_rel, sensors, start_unix_s))
    frames.sort(key=lambda m: m.timestamp)
    return export


def _engine_frames(t_rel: np.ndarray, sensors: Mapping[str, np.ndarray], start_unix_s: float) -> list[can.Message]:
    """Raw J1939 EEC1 frames (not in the database): engine speed from the driven (tractor rear) wheels."""
    if "wheel_speed_1rl" not in sensors or "wheel_speed_1rr" not in sensors:
        return []
    out = []
    wheels = 0.5 * (np.asarray(sensors["wheel_speed_1rl"]) + np.asarray(sensors["wheel_speed_1rr"]))
    for spec in UNDESCRIBED_FRAMES:
        idx = np.arange(0, len(t_rel), spec.every)
        rpm = wheels[idx] * ENGINE_PER_WHEEL_SPEED * 60.0 / (2.0 * np.pi)
        for k in np.flatnonzero(np.isfinite(rpm)):
            raw = int(np.clip(round(rpm[k] / 0.125), 0, 0xFAFF))
            # torque mode, driver demand 0 %, actual torque 30 % (offset -125 %), engine speed, SA, ...
            data = bytes([0xF0, 125, 155, raw & 0xFF, raw >> 8, 0xFF, 0xFF, 0xFF])
            out.append(can.Message(timestamp=float(start_unix_s + t_rel[idx[k]] + spec.offset_s),
                                   arbitration_id=spec.frame_id, is_extended_id=True, dlc=8, data=data,
                                   channel=0, is_rx=True))
    return out


def _write_frames(writer, frames: list[can.Message]):
    """Feed ``frames`` to a python-can writer and close it (also on error); returns the writer."""
    try:
        for frame in frames:
            writer.on_message_received(frame)
    finally:
        writer.stop()
    return writer


def write_blf(path: Path, frames: list[can.Message]) -> Path:
    """Write ``frames`` to a Vector BLF file atomically (python-can's ``BLFWriter``)."""
    with atomic_path(path) as tmp:
        _write_frames(can.BLFWriter(tmp, channel=1), frames)
    return Path(path)


def write_asc(path: Path, frames: list[can.Message]) -> Path:
    """Write ``frames`` to a Vector ASC file atomically (python-can's ``ASCWriter``).

    ASC header dates carry no time zone; python-can writes the wall clock (``date``) and local
    time (``Begin Triggerblock``). Both are replaced by the log's start in UTC, so that the file is
    the same wherever and whenever it is written (timestamps inside are relative to that start);
    the sideslip.toml written beside it says so (``[asc] time_zone = "UTC"``).
    """
    with atomic_path(path) as tmp:
        writer = _write_frames(can.ASCWriter(tmp, channel=1), frames)
        start = datetime.fromtimestamp(frames[0].timestamp if frames else 0.0, tz=timezone.utc)
        stamp = writer._format_header_datetime(start)  # noqa: SLF001 - the writer's own format
        lines = tmp.read_text(encoding="utf-8").split("\n")
        if not lines[0].startswith("date "):  # pragma: no cover - python-can changed its header
            raise RuntimeError(f"unexpected ASC header line {lines[0]!r}")
        lines[0] = f"date {stamp}"
        for i, line in enumerate(lines[:10]):
            if line.startswith("Begin Triggerblock"):
                lines[i] = f"Begin Triggerblock {stamp}"
        tmp.write_text("\n".join(lines), encoding="utf-8", newline="\n")
    return Path(path)
