"""Fuzzing helpers: seed files of every kind the importers read, and reproducible mutations of them.

A *seed* is a real third-party log (tests/conftest.py) (used in place, or cut down to its first records when
it is large, so that a default run stays short), a small simulated log (``synth_logs``, the
shipped ``examples/`` written by the plant, cut to their first second, and in the full run a fresh
``plant.simulate`` run), or a config file (sideslip.toml, vehicle.toml, a tuning TOML, a DBC).
Each lives in its own folder with what it needs beside it (its sideslip.toml, DBC, vehicle.toml).

A *mutation* is drawn from ``random.Random(f"{base_seed}:{kind}:{index}")``, so one (base seed,
kind, index) always gives the same bytes: truncation at a random point, flipped bytes, random
bytes, garbage behind the file's real start (a valid magic with nothing valid after it), a chunk
deleted, a chunk duplicated, lines deleted / duplicated / swapped (text files), or two of these.
"""

from __future__ import annotations

import random
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

import synth_logs as synth

REPO = Path(__file__).resolve().parents[2]
TEXT_SUFFIXES = (".asc", ".log", ".trc", ".csv", ".toml", ".dbc")


@dataclass
class Seed:
    """One seed file (``path``) in its own folder, and what it was made from."""

    name: str
    path: Path
    origin: str
    folder: Path | None = None      # where mutated copies are written (default: beside ``path``)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.folder is None:
            self.folder = self.path.parent

    @property
    def data(self) -> bytes:
        if "data" not in self.extra:
            self.extra["data"] = self.path.read_bytes()
        return self.extra["data"]


# -- mutations --------------------------------------------------------------------------------
def _truncate(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    cut = rng.randrange(0, max(len(data), 1))
    return data[:cut], f"truncate at byte {cut} of {len(data)}"


def _flip(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    if not data:
        return data, "flip (empty file)"
    out = bytearray(data)
    k = rng.choice((1, 1, 2, 4, 8, 32))
    spots = sorted(rng.randrange(len(out)) for _ in range(k))
    how = rng.choice(("bit", "byte"))
    for i in spots:
        out[i] = out[i] ^ (1 << rng.randrange(8)) if how == "bit" else rng.randrange(256)
    return bytes(out), f"flip a {how} at bytes {spots[:8]}{' ...' if k > 8 else ''} ({k})"


def _garbage(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    n = rng.choice((0, 1, 7, 64, 1000, 20000))
    return rng.randbytes(n), f"{n} random bytes"


def _garbage_after_start(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    keep = rng.choice((4, 8, 16, 144, 300))
    n = rng.choice((1, 100, 5000))
    return data[:keep] + rng.randbytes(n), f"the first {keep} bytes, then {n} random bytes"


def _span(rng: random.Random, data: bytes) -> tuple[int, int]:
    start = rng.randrange(0, max(len(data), 1))
    length = rng.choice((1, 4, 16, 100, 1000, max(len(data) // 4, 1)))
    return start, min(len(data), start + length)


def _delete_chunk(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    a, b = _span(rng, data)
    return data[:a] + data[b:], f"delete bytes {a}:{b}"


def _duplicate_chunk(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    a, b = _span(rng, data)
    at = rng.choice((b, rng.randrange(0, len(data) + 1)))
    return data[:at] + data[a:b] + data[at:], f"copy bytes {a}:{b} to {at}"


def _lines(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    lines = data.splitlines(keepends=True)
    if len(lines) < 2:
        return _flip(rng, data)
    i = rng.randrange(len(lines))
    n = rng.choice((1, 1, 3, 20))
    what = rng.choice(("delete", "duplicate", "swap", "move"))
    if what == "delete":
        del lines[i:i + n]
    elif what == "duplicate":
        lines[i:i] = lines[i:i + n]
    elif what == "swap":
        j = rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
        return b"".join(lines), f"swap lines {i + 1} and {j + 1}"
    else:
        block = lines[i:i + n]
        del lines[i:i + n]
        j = rng.randrange(len(lines) + 1)
        lines[j:j] = block
        return b"".join(lines), f"move lines {i + 1}-{i + n} to before line {j + 1}"
    return b"".join(lines), f"{what} lines {i + 1}-{i + n}"


BYTE_MUTATIONS: tuple[Callable, ...] = (_truncate, _truncate, _flip, _flip, _flip, _garbage, _garbage_after_start,
                                        _delete_chunk, _duplicate_chunk)
TEXT_MUTATIONS: tuple[Callable, ...] = BYTE_MUTATIONS + (_lines, _lines, _lines)


def mutate(rng: random.Random, data: bytes, text: bool) -> tuple[bytes, str]:
    """One or two mutations of ``data``; returns (bytes, what was done)."""
    pool = TEXT_MUTATIONS if text else BYTE_MUTATIONS
    out, what = rng.choice(pool)(rng, data)
    if rng.random() < 0.2:
        out, more = rng.choice(pool)(rng, out)
        what = f"{what}; then {more}"
    return out, what


def is_text(path: Path) -> bool:
    return path.suffix.lower() in TEXT_SUFFIXES


# -- seeds --------------------------------------------------------------------------------------
LOG_KINDS = ("blf", "asc", "log", "trc", "can_csv", "mf4", "mcap", "table_csv", "parquet")
CONFIG_KINDS = ("sideslip_toml", "vehicle_toml", "tuning_toml", "dbc")
SMALL_BYTES = 300_000   # seeds above this are used in the full run only (a default run stays short)
TINY_S = 1.0            # simulated seeds: the first second


def _folder(root: Path, name: str) -> Path:
    folder = root / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _synth(root: Path, fmt: str) -> Seed:
    folder = _folder(root, f"synth-{fmt}")
    path = synth.write(folder, fmt, duration_s=TINY_S)
    return Seed(f"synth {fmt}", path, "tests/formats/synth_logs.py, 1 s")


def _auto_dbc(folder: Path, ids: list[tuple[int, bool, int]]) -> list[str]:
    """A DBC with one 16-bit (or 8-bit) signal per id of a real log; returns the signal names."""
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: LOGGER", ""]
    names = []
    for can_id, extended, length in ids:
        name = f"S_{can_id:X}"
        frame = can_id | (0x80000000 if extended else 0)
        size = max(1, min(int(length), 8))
        bits = 16 if size >= 2 else 8
        lines += [f"BO_ {frame} M_{can_id:X}: {size} LOGGER", f' SG_ {name} : 0|{bits}@1+ (0.01,0) [0|655.35] "" Vector__XXX', ""]
        names.append(name)
    (folder / "auto.dbc").write_text("\n".join(lines) + "\n")
    return names


REQUIRED = ("speed", "steer", "tractor_yaw_rate", "tractor_lat_accel")
OPTIONAL = ("lateral_speed", "wheel_speed_1fl")


def _config(folder: Path, sources: list[str], header: str = "") -> None:
    """sideslip.toml mapping the required (and two optional) channels onto ``sources`` in turn."""
    lines = [header, "[channels]"]
    for i, canonical in enumerate(REQUIRED + OPTIONAL):
        unit = {"speed": "m/s", "steer": "rad", "tractor_yaw_rate": "rad/s", "tractor_lat_accel": "m/s^2",
                "lateral_speed": "m/s", "wheel_speed_1fl": "rad/s"}[canonical]
        lines.append(f"{canonical} = {{ {sources[i % len(sources)]}, unit = \"{unit}\" }}")
    (folder / "sideslip.toml").write_text("\n".join(lines) + "\n")


def _real_can(root: Path, realdata: Path, rel: str, *, first: int | None = None) -> Seed:
    """A real CAN log in place (or its first ``first`` frames re-written by python-can), with an auto DBC."""
    import can

    from formats.can_frames import open_frames

    src = realdata / rel
    folder = _folder(root, "real-" + rel.replace("/", "_"))
    path = src
    if first is not None:
        reader = can.LogReader(str(src))
        messages = []
        for m in reader:
            messages.append(m)
            if len(messages) >= first:
                break
        reader.stop()
        path = folder / f"first{first}{src.suffix.lower()}"
        writer = can.Logger(str(path))
        for m in messages:
            writer.on_message_received(m)
        writer.stop()
    seen: dict[tuple[int, bool], int] = {}
    for chunk in open_frames(path).chunks():
        for cid, ext, length, err in zip(chunk.can_id, chunk.extended, chunk.length, chunk.error):
            if not err:
                key = (int(cid), bool(ext) or int(cid) > 0x7FF)
                seen[key] = max(seen.get(key, 0), int(length))
    names = _auto_dbc(folder, [(k[0], k[1], v) for k, v in sorted(seen.items())][:40])
    _config(folder, [f'signal = "{n}"' for n in names] or ['signal = "none"'], 'databases = ["auto.dbc"]')
    origin = f"realdata/{rel}" + (f", first {first} frames re-written by python-can" if first else "")
    return Seed(f"real {rel}" + (f" (first {first})" if first else ""), path, origin, folder)


def _real_mcap(root: Path, realdata: Path, rel: str, *, first: int | None = None) -> Seed:
    from formats.mcap_log import scan_mcap_log

    src = realdata / rel
    folder = _folder(root, "real-" + rel.replace("/", "_"))
    path = src
    if first is not None:
        path = folder / f"first{first}.mcap"
        _rewrite_mcap(src, path, lambda i, message: i < first)
    scan = scan_mcap_log(path)
    sources = [f'topic = "{t.topic}", field = "{f}"' for t in scan.topics.values() for f in t.fields[:3]]
    _config(folder, sources or ['topic = "/none", field = "x"'])
    origin = f"realdata/{rel}" + (f", first {first} messages re-written" if first else "")
    return Seed(f"real {rel}" + (f" (first {first})" if first else ""), path, origin, folder)


def _rewrite_mcap(src: Path, dst: Path, keep) -> None:
    """Copy the messages ``keep(i, message)`` of an MCAP file, with their schemas and channels."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fh, open(dst, "wb") as out:
        reader = make_reader(fh)
        writer = Writer(out)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        schemas, channels = {}, {}
        for i, (schema, channel, message) in enumerate(reader.iter_messages(log_time_order=False)):
            if not keep(i, message):
                continue
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas.get(channel.schema_id, 0), channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
        writer.finish()


def _real_table(root: Path, realdata: Path, rel: str, *, first_lines: int | None = None) -> Seed:
    from formats.table_log import read_table

    src = realdata / rel
    folder = _folder(root, "real-" + rel.replace("/", "_"))
    path = src
    if first_lines is not None:
        path = folder / f"first{first_lines}.csv"
        with open(src, "rb") as fh:
            path.write_bytes(b"".join(line for _, line in zip(range(first_lines), fh)))
    table = read_table(path)
    columns = [c for c in table.columns if c != table.time_column and np.isfinite(table.columns[c]).any()]
    _config(folder, [f'column = "{c}"' for c in columns[:8]] or ['column = "none"'])
    origin = f"realdata/{rel}" + (f", first {first_lines} lines" if first_lines else "")
    return Seed(f"real {rel}" + (f" (first {first_lines} lines)" if first_lines else ""), path, origin, folder)


def _example(root: Path, name: str) -> Seed:
    """A shipped example (written by the plant) cut to its first second, with its config, DBC and vehicle."""
    src_folder = REPO / "examples" / name
    folder = _folder(root, f"example-{name}")
    for f in src_folder.iterdir():
        if f.suffix in (".toml", ".dbc"):
            shutil.copy(f, folder / f.name)
    log = next(f for f in src_folder.iterdir() if f.suffix in (".blf", ".asc", ".mcap"))
    path = folder / log.name
    if log.suffix == ".asc":
        out = []
        for line in log.read_text().splitlines(keepends=True):
            m = re.match(r"^\s*(\d+\.\d+)\s", line)
            if m is None or float(m.group(1)) < TINY_S:
                out.append(line)
        path.write_text("".join(out))
    elif log.suffix == ".blf":
        import can

        reader = can.BLFReader(str(log))
        messages = list(reader)
        t0 = messages[0].timestamp
        writer = can.BLFWriter(str(path))
        for m in messages:
            if m.timestamp - t0 < TINY_S:
                writer.on_message_received(m)
        writer.stop()
    else:
        first = {}

        def keep(i, message):
            first.setdefault("t", message.log_time)
            return message.log_time - first["t"] < TINY_S * 1e9
        _rewrite_mcap(log, path, keep)
    return Seed(f"examples/{name} (first {TINY_S:g} s)", path, f"examples/{name}/{log.name}, first {TINY_S:g} s")


_PLANT_RUN: list = []


def _plant(root: Path, fmt: str) -> Seed:
    """A fresh 1.5 s plant run (full fuzz run only: the simulation takes seconds; made once)."""
    from filters.vehicle import load_vehicle
    from plant.export import write_run
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate

    if not _PLANT_RUN:
        _PLANT_RUN.append(simulate(scenario_from_options("lane_change", speed_kmh=60, mu=0.5, duration_s=1.5),
                                   load_vehicle(REPO / "examples" / "vehicle.toml")))
    written = write_run(_PLANT_RUN[0], _folder(root, f"plant-{fmt}"), fmt)
    return Seed(f"plant lane change ({fmt})", written["log"], "plant.simulate, 1.5 s lane change")


def _mf4_from_synth(root: Path) -> Seed:
    folder = _folder(root, "synth-mf4")
    return Seed("synth mf4", synth.write(folder, "mf4", duration_s=TINY_S), "tests/formats/synth_logs.py, 1 s")


def _tuning_seed(root: Path) -> Seed:
    """A user tuning file: the experiment preset of filters/tuning.toml at the top level."""
    folder = _folder(root, "tuning")
    text = (REPO / "filters" / "tuning.toml").read_text()
    block = text[text.index("\n[experiment]\n") + 1:text.index("\n[simulation]\n") + 1]
    block = block.replace("[experiment]\n", "", 1).replace("\n[experiment.", "\n[")
    path = folder / "my-tuning.toml"
    path.write_text(block)
    return Seed("tuning (experiment preset as a user file)", path, "filters/tuning.toml [experiment]")


def _config_seed(root: Path, name: str, source_folder: Path, file_name: str, log: Seed | None) -> Seed:
    """A config file to mutate, in a copy of ``source_folder`` (its log replaced by ``log``'s cut-down copy)."""
    folder = _folder(root, name)
    for f in source_folder.iterdir():
        if f.is_file() and f.suffix in (".toml", ".dbc"):
            shutil.copy(f, folder / f.name)
    if log is not None:
        shutil.copy(log.path, folder / log.path.name)
    path = folder / file_name
    return Seed(f"{name}: {file_name}", path, f"{source_folder.name}/{file_name}",
                extra={"log": folder / log.path.name if log is not None else None})


def build_seeds(kind: str, root: Path, realdata: Path | None, *, full: bool) -> list[Seed]:
    """The seeds of one kind (LOG_KINDS, CONFIG_KINDS); real ones only when ``realdata`` is there."""
    root = _folder(root, kind)
    seeds: list[Seed] = []
    real = realdata is not None and realdata.is_dir()
    if kind in ("blf", "asc", "log", "trc", "can_csv"):
        fmt = {"can_csv": "csv"}.get(kind, kind)
        seeds.append(_synth(root, fmt))
        if kind == "blf":
            seeds.append(_synth(root, "blf.gz"))
        if kind == "asc":
            seeds.append(_synth(root, "asc.gz"))
        if kind in ("blf", "asc"):
            seeds.append(_example(root, {"blf": "blf-lane-change", "asc": "asc-braking-corner"}[kind]))
            if full:
                seeds.append(_plant(root, kind))
        if real:
            for rel in {"blf": ("python-can/test_CanMessage.blf", "python-can/issue_1905.blf",
                                "python-can/test_CanFdMessage64.blf"),
                        "asc": ("python-can/logfile.asc", "python-can/test_CanFdMessage64.asc",
                                "python-can/issue_1256.asc"),
                        "trc": ("python-can/test_CanMessage_V1_1.trc", "python-can/test_CanMessage_V2_1.trc"),
                        }.get(kind, ()):
                seeds.append(_real_can(root, realdata, rel))
    elif kind == "mf4":
        seeds.append(_mf4_from_synth(root))
        if real:
            mf4 = "css-electronics/LOG/11111111/00000012/00000001.MF4"
            seeds.append(_real_can(root, realdata, mf4, first=300))
            if full:  # the whole 2 MB file costs ~5 s of CPU an input: its first 3000 frames instead
                seeds.append(_real_can(root, realdata, mf4, first=3000))
    elif kind == "mcap":
        seeds.append(_synth(root, "mcap"))
        seeds.append(_example(root, "mcap-j-turn"))
        if full:
            seeds.append(_plant(root, "mcap"))
        if real:
            for rel in ("rosbag2-mcap/talker/talker.mcap", "rosbag2-mcap/cdr_test/cdr_test_0.mcap",
                        "rosbag2-mcap/bag_with_topics_and_service_events/bag_with_topics_and_service_events.mcap"):
                seeds.append(_real_mcap(root, realdata, rel))
            seeds.append(_real_mcap(root, realdata, "evo-mcap/nav2_turtlebot.mcap", first=400))
            if full:
                seeds.append(_real_mcap(root, realdata, "evo-mcap/nav2_turtlebot.mcap"))
    elif kind == "table_csv":
        seeds.append(_synth(root, "table.csv"))
        if full:
            seeds.append(_plant(root, "csv"))
        if real:
            seeds.append(_real_table(root, realdata, "uahl-revsted/OBD_Sample.csv", first_lines=300))
            # the ADMA export has 344 columns: its first 40 rows (120 in the full run) keep an input fast
            seeds.append(_real_table(root, realdata, "uahl-revsted/ADMA_data_sample.csv",
                                     first_lines=120 if full else 40))
            if full:
                seeds.append(_real_table(root, realdata, "uahl-revsted/OBD_Sample.csv"))
    elif kind == "parquet":
        seeds.append(_synth(root, "table.parquet"))
        if real:  # the real OBD table's first 300 lines as Parquet
            import pandas as pd

            csv_seed = _real_table(root, realdata, "uahl-revsted/OBD_Sample.csv", first_lines=300)
            path = csv_seed.path.with_suffix(".parquet")
            pd.read_csv(csv_seed.path).to_parquet(path, index=False)
            seeds.append(Seed("real OBD_Sample.csv (first 300 lines) as Parquet", path, csv_seed.origin + ", as Parquet",
                              csv_seed.folder))
    elif kind == "sideslip_toml":
        for name in ("asc-braking-corner", "blf-lane-change", "mcap-j-turn"):
            log = _example(_folder(root, "logs"), name)
            seeds.append(_config_seed(root, f"cfg-{name}", log.path.parent, "sideslip.toml", log))
        for fmt in ("asc", "table.csv"):
            log = _synth(_folder(root, "logs"), fmt)
            seeds.append(_config_seed(root, f"cfg-synth-{fmt}", log.path.parent, "sideslip.toml", log))
    elif kind == "vehicle_toml":
        seeds.append(_config_seed(root, "vehicle", REPO / "examples", "vehicle.toml", None))
    elif kind == "tuning_toml":
        seeds.append(_tuning_seed(root))
    elif kind == "dbc":
        log = _synth(_folder(root, "logs"), "asc")
        seeds.append(_config_seed(root, "dbc-synth", log.path.parent, "synth.dbc", log))
        ex = _example(_folder(root, "logs"), "blf-lane-change")
        seeds.append(_config_seed(root, "dbc-example", ex.path.parent, "sideslip-sim.dbc", ex))
        if real:
            for rel in ("css-electronics/CSS-Electronics-SAE-J1939-DEMO.dbc", "css-electronics/canmod-gps.dbc",
                        "opendbc/toyota_rav4_2017_pt_generated.dbc"):
                folder = _folder(root, "real-" + Path(rel).stem)
                shutil.copy(realdata / rel, folder / Path(rel).name)
                shutil.copy(log.path, folder / log.path.name)
                (folder / "sideslip.toml").write_text(f'databases = ["{Path(rel).name}"]\n' + synth.CONFIG_CAN.split("\n", 1)[1])
                seeds.append(Seed(f"real {rel}", folder / Path(rel).name, f"realdata/{rel}",
                                  extra={"log": folder / log.path.name}))
    else:
        raise ValueError(kind)
    if not full:
        seeds = [s for s in seeds if s.path.stat().st_size <= SMALL_BYTES]
    return seeds
