"""Decode benchmark: a generated BLF read and decoded end to end, python-can + cantools vs ours.

    python benchmarks/decode.py [--frames 1000000] [--repeats 3] [--keep FILE]

Writes a BLF of ``--frames`` classic CAN frames (8 messages, 4 signals each, standard and
extended J1939 ids, little- and big-endian, signed and unsigned; 10 kHz bus load) with a
vectorised writer (checked against python-can's BLFReader before timing), then times, each in
a fresh subprocess so the peak RSS belongs to that method alone:

  (a) baseline: ``can.BLFReader`` and ``db.decode_message`` per frame, every signal kept in lists;
  (b) ours, all signals: ``formats.can_log.scan_can_log`` decoding every signal of every message;
  (c) ours, pipeline: ``formats.importer.import_log`` with a sideslip.toml of 6 channels, aligned
      onto the 100 Hz grid (what ``sideslip-cli run`` does).

Prints frames per second (median of the repeats), the ratios to (a) and the peak RSS of each
(``resource.getrusage(RUSAGE_SELF).ru_maxrss`` inside the child). Use ``--frames 10000000`` for
the memory bound: the streaming readers hold one slab / chunk of frames at a time.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

START_UNIX_S = 1_700_000_000.0
BUS_PERIOD_S = 1e-4
MESSAGES = [  # (name, id, extended, [(signal, start, length, byte order, signed, scale, offset)])
    ("VEH", 0x100, False, [("VelForward", 0, 16, "@1+", 0.01, 0), ("RoadWheelAngle", 16, 16, "@1-", 0.001, 0),
                           ("Accel", 32, 16, "@1-", 0.001, 0), ("Flags", 48, 8, "@1+", 1, 0)]),
    ("IMU1", 0x120, False, [("AngRateZ", 7, 16, "@0-", 0.01, 0), ("AngRateX", 23, 16, "@0-", 0.01, 0),
                            ("AccelLateral", 39, 16, "@0-", 0.0001, 0), ("Count", 55, 8, "@0+", 1, 0)]),
    ("IMU2", 0x121, False, [("TrlRateZ", 7, 16, "@0-", 0.01, 0), ("TrlRateX", 23, 16, "@0-", 0.01, 0),
                            ("TrlAccelY", 39, 16, "@0-", 0.0001, 0), ("Count2", 55, 8, "@0+", 1, 0)]),
    ("INS", 0x200, False, [("VelLateral", 0, 16, "@1-", 0.001, 0), ("VelDown", 16, 16, "@1-", 0.001, 0),
                           ("Heading", 32, 16, "@1+", 0.01, 0), ("Status", 48, 8, "@1+", 1, 0)]),
    ("EBC2", 0x98FEBF0B, True, [("FrontAxleSpeed", 0, 16, "@1+", 1 / 256, 0), ("RelFL", 16, 8, "@1+", 1 / 16, -7.8125),
                                ("RelFR", 24, 8, "@1+", 1 / 16, -7.8125), ("RelRL", 32, 8, "@1+", 1 / 16, -7.8125)]),
    ("EEC1", 0x8CF00400, True, [("EngineSpeed", 24, 16, "@1+", 0.125, 0), ("Torque", 16, 8, "@1+", 1, -125),
                                ("Mode", 0, 4, "@1+", 1, 0), ("Starter", 48, 8, "@1+", 1, 0)]),
    ("VDC2", 0x98F0093E, True, [("SteerWheel", 0, 16, "@1+", 1 / 1024, -31.374), ("YawRate", 24, 16, "@1+", 1 / 8192, -3.92),
                                ("LatAcc", 40, 16, "@1+", 1 / 2048, -15.687), ("Counter", 56, 4, "@1+", 1, 0)]),
    ("MISC", 0x300, False, [("A", 0, 12, "@1+", 1, 0), ("B", 12, 20, "@1-", 0.5, 0), ("C", 39, 16, "@0+", 1, 0),
                            ("D", 55, 8, "@0-", 1, 0)]),
]
CONFIG = """databases = ["bench.dbc"]
[channels]
speed = { signal = "VelForward", unit = "km/h" }
steer = { signal = "RoadWheelAngle", unit = "deg" }
tractor_yaw_rate = { signal = "AngRateZ", unit = "deg/s" }
tractor_lat_accel = { signal = "AccelLateral", unit = "g" }
tractor_roll_rate = { signal = "AngRateX", unit = "deg/s" }
trailer_yaw_rate = { signal = "YawRate", unit = "rad/s" }
"""


def dbc_text() -> str:
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: BENCH", ""]
    for name, frame_id, _ext, signals in MESSAGES:
        lines.append(f"BO_ {frame_id} {name}: 8 BENCH")
        for sig, start, length, order, scale, offset in signals:
            lines.append(f' SG_ {sig} : {start}|{length}{order} ({scale!r},{offset!r}) [0|0] "" Vector__XXX')
        lines.append("")
    lines.append('BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";')
    for name, frame_id, ext, _ in MESSAGES:
        if ext:
            lines.append(f'BA_ "VFrameFormat" BO_ {frame_id} 3;')
    return "\n".join(lines) + "\n"


def write_blf(path: Path, n_frames: int, seed: int = 0) -> None:
    """Vectorised BLF writer (CAN_MESSAGE objects, v1 headers, zlib containers of 128 KiB)."""
    rng = np.random.default_rng(seed)
    ids = np.array([(m[1] & 0x1FFFFFFF) | (0x80000000 if m[2] else 0) for m in MESSAGES], np.uint32)
    record = np.dtype([("sig", "S4"), ("hsize", "<u2"), ("hver", "<u2"), ("size", "<u4"), ("type", "<u4"),
                       ("flags", "<u4"), ("client", "<u2"), ("over", "<u2"), ("ts", "<u8"),
                       ("channel", "<u2"), ("mflags", "u1"), ("dlc", "u1"), ("id", "<u4"), ("data", "u1", (8,))])
    if record.itemsize != 48:
        raise RuntimeError(f"CAN_MESSAGE object layout is {record.itemsize} bytes, expected 48")
    container_objects = (128 * 1024) // 48
    written = 0
    with open(path, "wb") as fh:
        fh.write(b"\0" * 144)
        n_containers = 0
        while written < n_frames:
            k = min(container_objects * 64, n_frames - written)
            idx = np.arange(written, written + k)
            rec = np.zeros(k, record)
            rec["sig"], rec["hsize"], rec["hver"], rec["size"], rec["type"] = b"LOBJ", 32, 1, 48, 1
            rec["flags"] = 2  # timestamps in ns
            rec["ts"] = np.round(idx * BUS_PERIOD_S * 1e9).astype(np.uint64)
            rec["channel"], rec["dlc"] = 1, 8
            rec["id"] = ids[idx % len(ids)]
            rec["data"] = rng.integers(0, 256, (k, 8), dtype=np.uint8)
            raw = rec.tobytes()
            for off in range(0, len(raw), 128 * 1024):
                piece = raw[off:off + 128 * 1024]
                comp = zlib.compress(piece, 1)
                size = 32 + len(comp)
                fh.write(struct.pack("<4sHHLL", b"LOBJ", 16, 1, size, 10))
                fh.write(struct.pack("<H6xL4x", 2, len(piece)))
                fh.write(comp)
                fh.write(b"\0" * (size % 4))
                n_containers += 1
            written += k
        file_size = fh.tell()
        fh.seek(0)
        start = time.gmtime(START_UNIX_S)
        systemtime = (start.tm_year, start.tm_mon, (start.tm_wday + 1) % 7, start.tm_mday, start.tm_hour,
                      start.tm_min, start.tm_sec, 0)
        header = struct.pack("<4sLBBBBBBBBQQLL8H8H", b"LOGG", 144, 5, 0, 0, 0, 2, 6, 8, 1, file_size,
                             144 + n_frames * 48 + n_containers * 32, n_frames, 0, *systemtime, *systemtime)
        fh.write(header)


def check_file(path: Path, n_check: int = 3000) -> None:
    """The generated file reads back with python-can exactly as generated (ids, times)."""
    import can

    ids = [m[1] & 0x1FFFFFFF for m in MESSAGES]
    for i, msg in enumerate(can.BLFReader(str(path))):
        if i >= n_check:
            break
        if msg.arbitration_id != ids[i % len(ids)] or abs(msg.timestamp - (START_UNIX_S + i * BUS_PERIOD_S)) > 1e-6:
            raise SystemExit(f"generated BLF does not read back: frame {i}: {msg}")


# -- the measured methods (run in a child process) ------------------------------------------
def run_baseline(log: Path, dbc: Path) -> int:
    import can
    import cantools

    db = cantools.database.load_file(str(dbc))
    by_id = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
    values: dict[str, list] = {}
    times: dict[str, list] = {}
    n = 0
    for msg in can.BLFReader(str(log)):
        n += 1
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        message = by_id.get((msg.arbitration_id, msg.is_extended_id))
        if message is None:
            continue
        decoded = message.decode(msg.data, decode_choices=False)
        times.setdefault(message.name, []).append(msg.timestamp)
        for name, value in decoded.items():
            values.setdefault(name, []).append(value)
    return n


def run_ours_all(log: Path, dbc: Path) -> int:
    from formats.can_db import load_databases
    from formats.can_log import scan_can_log

    database = load_databases([dbc])
    wanted = {m.name: set(m.signals) for m in database.messages}
    scan = scan_can_log(log, database, wanted)
    return scan.frames


def run_ours_pipeline(log: Path, dbc: Path) -> int:
    from formats.config import load_config
    from formats.importer import import_log

    aligned = import_log(log, load_config(log.parent / "sideslip.toml"))
    return aligned.stats["frames"]


METHODS = {"baseline": run_baseline, "ours_all": run_ours_all, "ours_pipeline": run_ours_pipeline}


def child(method: str, log: Path, dbc: Path) -> None:
    t0 = time.perf_counter()
    frames = METHODS[method](log, dbc)
    elapsed = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print(json.dumps({"frames": frames, "seconds": elapsed, "peak_rss_mib": peak_kib / 1024}))


def measure(method: str, log: Path, dbc: Path, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, __file__, "--child", method, str(log), str(dbc)],
                             check=True, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    fps = [r["frames"] / r["seconds"] for r in runs]
    return {"frames": runs[0]["frames"], "fps": statistics.median(fps), "fps_all": fps,
            "seconds": statistics.median(r["seconds"] for r in runs),
            "peak_rss_mib": max(r["peak_rss_mib"] for r in runs)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--keep", type=Path, default=None, help="write the BLF here instead of a temp dir")
    parser.add_argument("--skip-baseline", action="store_true", help="only our importer (e.g. for 10 M frames)")
    parser.add_argument("--child", nargs=3, metavar=("METHOD", "LOG", "DBC"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child[0], Path(args.child[1]), Path(args.child[2]))
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep.parent if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        log = args.keep or folder / "bench.blf"
        dbc = folder / "bench.dbc"
        dbc.write_text(dbc_text())
        (folder / "sideslip.toml").write_text(CONFIG)
        t0 = time.perf_counter()
        write_blf(log, args.frames)
        check_file(log)
        print(f"generated {args.frames:,} frames ({log.stat().st_size / 2**20:.1f} MiB BLF) "
              f"in {time.perf_counter() - t0:.1f} s; python -{sys.version.split()[0]}, {os.cpu_count()} CPUs")
        results = {}
        methods = ["ours_all", "ours_pipeline"] if args.skip_baseline else ["baseline", "ours_all", "ours_pipeline"]
        for method in methods:
            results[method] = measure(method, log, dbc, args.repeats)
            r = results[method]
            print(f"  {method:14s} {r['fps']:>12,.0f} frames/s  (median of {args.repeats}: "
                  f"{', '.join(f'{x:,.0f}' for x in r['fps_all'])})  {r['seconds']:.2f} s  "
                  f"peak RSS {r['peak_rss_mib']:.0f} MiB")
            if r["frames"] != args.frames:
                raise SystemExit(f"{method} read {r['frames']} frames, expected {args.frames}")
        if "baseline" in results:
            base = results["baseline"]["fps"]
            print(f"  speed-up end to end: all signals {results['ours_all']['fps'] / base:.1f}x, "
                  f"pipeline (6 channels + alignment) {results['ours_pipeline']['fps'] / base:.1f}x "
                  f"(target >= 3x)")


if __name__ == "__main__":
    main()
