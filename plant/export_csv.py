"""CSV logs of a simulated run: a table of already-decoded channels, and the truth table.

The log table has a ``time_s`` column (absolute, s since the Unix epoch) and one column per
sensor in the logger's own units and signs (the names say the unit: ``ins_vel_forward_kmh``,
``ins_rate_z_degs`` with z down, ...). Dropped samples are empty cells. Every channel is
written at the sensor rate.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Mapping

import numpy as np

from filters.layout import WHEEL_SPEED_CHANNELS, WHEEL_SPEED_PATTERN

from plant.export_files import write_text_atomic
from plant.export_layout import STEERING_RATIO, LoggedChannel, LogLayout

TIME_COLUMN = "time_s"

# canonical -> (column, unit, scale, invert)
_COLUMNS: dict[str, tuple[str, str, float, bool]] = {
    "speed": ("ins_vel_forward_kmh", "km/h", 1.0, False),
    "lateral_speed": ("ins_vel_lateral_ms", "m/s", 1.0, True),        # INS y to the right
    "steer": ("steering_wheel_angle_deg", "deg", 1.0 / STEERING_RATIO, False),
    "tractor_lat_accel": ("ins_accel_lateral_g", "g", 1.0, True),       # INS y to the right
    "tractor_yaw_rate": ("ins_rate_z_degs", "deg/s", 1.0, True),        # INS z down
    "tractor_roll_rate": ("ins_rate_x_degs", "deg/s", 1.0, False),
    "trailer_lat_accel": ("trailer_accel_y_ms2", "m/s^2", 1.0, False),
    "trailer_yaw_rate": ("trailer_gyro_z_rads", "rad/s", 1.0, False),
    "trailer_roll_rate": ("trailer_gyro_x_rads", "rad/s", 1.0, False),
    **{c: (f"{c}_rpm", "rpm", 1.0, False) for pair in WHEEL_SPEED_CHANNELS.values() for c in pair},
    "trailer2_lat_accel": ("trailer2_accel_y_ms2", "m/s^2", 1.0, False),
    "trailer2_yaw_rate": ("trailer2_gyro_z_rads", "rad/s", 1.0, False),
    "trailer2_roll_rate": ("trailer2_gyro_x_rads", "rad/s", 1.0, False),
}


def csv_layout(sensors=None) -> LogLayout:
    """Where each canonical channel is in the CSV log, and how to bring it back to SI / ISO.

    ``sensors``: the run's channels; their wheel speeds of other axles than the paper vehicle's
    get a ``<channel>_rpm`` column too (in sorted order after the fixed columns)."""
    columns = dict(_COLUMNS)
    for c in sorted(sensors or ()):
        if c not in columns and WHEEL_SPEED_PATTERN.fullmatch(c):
            columns[c] = (f"{c}_rpm", "rpm", 1.0, False)
    return LogLayout("csv", {
        name: LoggedChannel(name, unit, (("column", column),), scale=scale, invert=invert)
        for name, (column, unit, scale, invert) in columns.items()
    })


def _table_text(columns: dict[str, np.ndarray], formats: dict[str, str]) -> str:
    names = list(columns)
    out = io.StringIO()
    out.write(",".join(names) + "\n")
    data = [np.asarray(columns[n], dtype=float) for n in names]
    fmts = [formats.get(n, "%.9g") for n in names]
    for row in range(len(data[0])):
        cells = []
        for col, fmt in zip(data, fmts):
            v = col[row]
            cells.append(fmt % v if np.isfinite(v) else "")
        out.write(",".join(cells) + "\n")
    return out.getvalue()


def write_csv_log(path: Path, time_s: np.ndarray, sensors: Mapping[str, np.ndarray],
                  start_unix_s: float) -> tuple[Path, set[str]]:
    """Write the sensor channels present in ``sensors`` as a CSV log; return it and the channels."""
    layout = csv_layout(sensors)
    time_s = np.asarray(time_s, dtype=float)
    columns: dict[str, np.ndarray] = {TIME_COLUMN: start_unix_s + (time_s - time_s[0])}
    written = set()
    for name, channel in layout.channels.items():
        if name in sensors:
            columns[channel.source[0][1]] = channel.to_log(sensors[name])
            written.add(name)
    write_text_atomic(path, _table_text(columns, {TIME_COLUMN: "%.6f"}))
    return Path(path), written


# The first columns of every truth file, then at least TRUTH_MARK_COLUMN: how a truth file is told
# from a log (``batch`` leaves truth files out, whatever they are called).
TRUTH_TIME_COLUMNS: tuple[str, str] = ("time_s", "time_unix_s")
TRUTH_MARK_COLUMN = "beta1_rad"


def is_truth_csv(path: Path) -> bool:
    """True when ``path`` is a truth table written by :func:`write_truth_csv` (a .csv file, told by
    its header, not its name: a logger's truth_lap.csv is a log)."""
    if Path(path).suffix.lower() != ".csv":
        return False
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            header = handle.readline(65536).strip().split(",")
    except OSError:
        return False
    return tuple(header[:2]) == TRUTH_TIME_COLUMNS and TRUTH_MARK_COLUMN in header


def write_truth_csv(path: Path, time_s: np.ndarray, truth: Mapping[str, np.ndarray], start_unix_s: float) -> Path:
    """Every true state of the plant: ``time_s`` (s from the log's start), ``time_unix_s``, then ``truth``'s keys.

    A scalar truth value becomes a constant column, an (N, k) array k columns ``<key>_<j>``.
    """
    time_s = np.asarray(time_s, dtype=float)
    t_rel = time_s - time_s[0]
    columns: dict[str, np.ndarray] = {TRUTH_TIME_COLUMNS[0]: t_rel, TRUTH_TIME_COLUMNS[1]: start_unix_s + t_rel}
    for key, values in truth.items():
        arr = np.asarray(values, dtype=float)
        if arr.ndim == 0:
            columns[key] = np.full(time_s.shape, float(arr))     # a constant, e.g. the road's mu
        elif arr.ndim == 1 and arr.shape == time_s.shape:
            columns[key] = arr
        elif arr.ndim == 2 and arr.shape[0] == time_s.size:
            for j in range(arr.shape[1]):                         # (N, k): one column per component
                columns[f"{key}_{j}"] = arr[:, j]
        else:
            raise ValueError(f"truth[{key!r}] has shape {arr.shape}, expected ({time_s.size},) or a scalar")
    return write_text_atomic(path, _table_text(columns, {"time_s": "%.6f", "time_unix_s": "%.6f"}))
