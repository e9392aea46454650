"""Synthetic result frames with the documented columns, and a tiny PDF reader, for the report tests.

A plain module (not conftest.py: the name would clash with tests/conftest.py under rootdir imports).
"""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
from filters.layout import ALL_WHEEL_SPEED_CHANNELS, AXLE_TAGS

ADAPTIVE = ("laekf", "laukf", "laukfe")


def make_timeseries(observers=("kf", "laukf", "fukf"), *, n: int = 400, rate_hz: float = 100.0,
                    seed: int = 0, with_states: bool = True, with_slips: bool = True) -> pd.DataFrame:
    """A lane-change-like sine manoeuvre with the result columns of docs/architecture.md."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    speed = 20.0 - 0.5 * t
    steer = np.radians(2.0) * np.sin(2 * np.pi * 0.4 * t)
    frame = {
        "time": t,
        "speed_m_s": speed,
        "lateral_speed_m_s": 0.3 * np.sin(2 * np.pi * 0.4 * t),
        "steer_rad": steer,
        "tractor_lat_accel_m_s2": 2.0 * np.sin(2 * np.pi * 0.4 * t),
        "tractor_yaw_rate_rad_s": 0.1 * np.sin(2 * np.pi * 0.4 * t),
    }
    for channel in ALL_WHEEL_SPEED_CHANNELS:
        frame[f"{channel}_rad_s"] = speed / 0.51
    if with_slips:
        for tag in AXLE_TAGS:
            frame[f"slip_{tag}"] = 0.02 * (1 - np.cos(2 * np.pi * 0.2 * t))
    beta_ref = 1.5 * np.sin(2 * np.pi * 0.4 * t)
    frame["beta_ref_deg"] = beta_ref
    for k, name in enumerate(observers):
        err = (0.1 + 0.1 * k) * np.sin(2 * np.pi * 1.3 * t + k) + 0.01 * rng.standard_normal(n)
        frame[f"beta_{name}_deg"] = beta_ref + err
        frame[f"error_{name}_deg"] = err
        if with_states and name in ADAPTIVE:
            for tag, scale in (("1f", -5e4), ("1r", -8e4), ("2", -1e5)):
                frame[f"dC_{tag}_{name}"] = scale * (1 - np.exp(-t))
        if with_states and name == "fukf":
            frame["mu0_fukf"] = 0.01 + 0.8 * (1 - np.exp(-t))
            frame["mu_ratio_fukf"] = np.full(n, 0.7)
            frame["vf_fukf"] = np.full(n, 6.0)
    valid = (t >= 0.5) & (t <= t[-1] - 0.5)
    frame["valid"] = valid.astype(int)
    return pd.DataFrame(frame)


def make_rms(timeseries: pd.DataFrame, observers, *, log: str = "lc_high_mu", manoeuvre: str = "Lane change (high mu)",
             group: str = "Constant speed") -> pd.DataFrame:
    """The rms.csv rows computed from ``timeseries`` by the documented definition."""
    valid = timeseries["valid"].to_numpy().astype(bool)
    t = timeseries["time"].to_numpy()
    rows = []
    for name in observers:
        err = timeseries[f"error_{name}_deg"].to_numpy()[valid]
        rows.append({"log": log, "manoeuvre": manoeuvre, "group": group, "observer": name,
                     "rms_deg": float(np.sqrt(np.mean(err ** 2))), "max_abs_deg": float(np.max(np.abs(err))),
                     "samples": int(valid.sum()), "window_start_s": float(t[valid][0]),
                     "window_end_s": float(t[valid][-1]), "failure": ""})
    return pd.DataFrame(rows)


# --- a tiny PDF reader: enough for matplotlib's own output (page count and drawn text) ---------

_STREAM = re.compile(rb"stream\r?\n(.*?)\r?\nendstream", re.S)
_TEXT_OBJECT = re.compile(rb"BT(.*?)ET", re.S)
_STRING = re.compile(rb"\((?:\\.|[^\\)])*\)")


def pdf_page_count(data: bytes) -> int:
    return len(re.findall(rb"/Type\s*/Page(?![s\w])", data))


def _unescape(literal: bytes) -> str:
    body = literal[1:-1]
    out = bytearray()
    i = 0
    while i < len(body):
        c = body[i]
        if c == 0x5C and i + 1 < len(body):  # backslash
            nxt = body[i + 1]
            if chr(nxt) in "01234567":
                digits = re.match(rb"[0-7]{1,3}", body[i + 1:i + 4]).group(0)
                out.append(int(digits, 8))
                i += 1 + len(digits)
                continue
            out.append({ord("n"): 10, ord("r"): 13, ord("t"): 9, ord("b"): 8, ord("f"): 12}.get(nxt, nxt))
            i += 2
            continue
        out.append(c)
        i += 1
    return out.decode("cp1252", errors="replace")


def pdf_text_runs(data: bytes) -> list[str]:
    """The text drawn in each BT..ET object of every (Flate) content stream, kerning removed."""
    runs = []
    for match in _STREAM.finditer(data):
        raw = match.group(1)
        try:
            content = zlib.decompress(raw)
        except zlib.error:
            content = raw
        for text in _TEXT_OBJECT.finditer(content):
            runs.append("".join(_unescape(s) for s in _STRING.findall(text.group(1))))
    return runs


def pdf_text(path: Path) -> str:
    return "\n".join(pdf_text_runs(Path(path).read_bytes()))


_LIGATURES = ("ffi", "ffl", "ff", "fi", "fl")


def _text_pattern(text: str) -> re.Pattern:
    """``text`` as a regex; ligatures and non-ASCII characters (matplotlib draws them as extra
    glyphs under a control code in its Type 3 fonts) match that code."""
    parts = []
    i = 0
    while i < len(text):
        for lig in _LIGATURES:
            if text.startswith(lig, i):
                parts.append(f"(?:{re.escape(lig)}|[\\x00-\\x1f])")
                i += len(lig)
                break
        else:
            if ord(text[i]) < 128:
                parts.append(re.escape(text[i]))
            else:  # drawn from an extra glyph table under a low code
                parts.append("[\\x00-\\x1f]")
            i += 1
    return re.compile("".join(parts))


def pdf_has_text(data: bytes, text: str) -> bool:
    """True when one text object of the PDF draws exactly ``text`` (ligatures allowed)."""
    pattern = _text_pattern(text)
    return any(pattern.fullmatch(run) for run in pdf_text_runs(data))


def kill_when_ready(args: list[str], ready: str) -> None:
    """Start ``python -c`` with ``args``, wait for the line ``ready`` on its stdout, then SIGKILL it."""
    import os
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", *args], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == ready
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL


def page_content(fig) -> dict:
    """What a page shows: its title, and per axes the traces (data and style), the legend, the
    labels, the limits, the shaded spans and the secondary axes: to compare a page drawn on a reused
    figure with the same page drawn on a new one."""
    axes = []
    for ax in fig.axes:
        legend = ax.get_legend()
        axes.append({
            "lines": [(line.get_label(), line.get_color(), line.get_linewidth(), line.get_linestyle(),
                       np.asarray(line.get_xdata(), float).round(9).tolist(),
                       np.asarray(line.get_ydata(), float).round(9).tolist()) for line in ax.lines],
            "shades": [[path.vertices.round(9).tolist() for path in c.get_paths()] for c in ax.collections],
            "legend": [t.get_text() for t in legend.get_texts()] if legend is not None else None,
            "labels": (ax.get_xlabel(), ax.get_ylabel()),
            "limits": (np.round(ax.get_xlim(), 9).tolist(), np.round(ax.get_ylim(), 9).tolist()),
        })
        axes[-1]["secondary"] = [(child.get_ylabel(), np.round(child.get_ylim(), 9).tolist()) for child in ax.child_axes]
    return {"title": fig.get_suptitle(), "axes": axes}

