"""Fuzzing the importers: mutated logs and config files end in a result or one clean SideslipError.

Every input must end within ``SIDESLIP_FUZZ_TIMEOUT`` s of CPU time (default 20) with a result or a
:class:`SideslipError`: no other exception type, no hang, no Python or numpy warning. Inputs are
mutations (``fuzz_inputs.mutate``) of seeds (``fuzz_inputs.build_seeds``): real logs of
the real third-party logs when present (the ``realdata`` fixture; without it only simulated seeds are
used), small simulated logs and the shipped configs.

    SIDESLIP_FUZZ_N=1000 python -m pytest -q tests/formats/test_fuzz.py   # the full run (docs/reliability.md)
    SIDESLIP_FUZZ_SEED=7 ...       # another base seed (default 20261218)
    SIDESLIP_FUZZ_ONLY=asc:17 ...  # one input again (kind:index), with its traceback
    SIDESLIP_FUZZ_KEEP=DIR ...     # copy every failing input into DIR
    SIDESLIP_FUZZ_VERBOSE=1 ...    # print every input's outcome (use with -s)

The default is 40 inputs per kind (13 kinds, about 10 s of CPU); at N >= 1000 the large seeds (the
first 3000 frames of the CSS MF4, the whole nav2 MCAP and OBD table, 120 rows of the ADMA table,
a fresh plant run) join. Each failure prints the base seed, kind, index,
seed file and mutation, so it can be rerun.
"""

from __future__ import annotations

import io
import logging
import os
import random
import shutil
import signal
import sys
import time
import traceback
import warnings
from contextlib import contextmanager
from pathlib import Path

import pytest

from filters.errors import SideslipError

import fuzz_inputs as fi

N = int(os.environ.get("SIDESLIP_FUZZ_N", "40"))
BASE_SEED = int(os.environ.get("SIDESLIP_FUZZ_SEED", "20261218"))
TIMEOUT_S = float(os.environ.get("SIDESLIP_FUZZ_TIMEOUT", "20"))
ONLY = os.environ.get("SIDESLIP_FUZZ_ONLY")
KEEP = os.environ.get("SIDESLIP_FUZZ_KEEP")
VERBOSE = bool(os.environ.get("SIDESLIP_FUZZ_VERBOSE"))  # print every input's outcome
FULL = N >= 1000
WHEEL_RADIUS_M = 0.5


class Hang(Exception):
    """An input ran longer than the time limit."""


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


@contextmanager
def watch_stderr():
    """What would reach a user's stderr besides our errors: text on sys.stderr, library log records
    of level WARNING or more (the root logger sees them all), unraisable exceptions (failed __del__)."""
    seen: dict[str, list] = {"stderr": [], "log": [], "unraisable": []}
    handler = _Records()
    root = logging.getLogger()
    root.addHandler(handler)
    old_stderr, old_hook = sys.stderr, sys.unraisablehook
    sys.stderr = io.StringIO()
    sys.unraisablehook = lambda u: seen["unraisable"].append(f"{type(u.exc_value).__name__} in {u.object!r}")
    try:
        yield seen
    finally:
        text = sys.stderr.getvalue()
        sys.stderr, sys.unraisablehook = old_stderr, old_hook
        root.removeHandler(handler)
        if text.strip():
            seen["stderr"].append(text.strip()[:300])
        seen["log"] = [f"{r.name} {r.levelname}: {r.getMessage()}"[:300] for r in handler.records]


@contextmanager
def time_limit(cpu_s: float):
    """Hang if the input takes more than ``cpu_s`` of CPU time, or 6x that (at least 120 s) of wall
    time: CPU time, because on a shared machine wall time measures the neighbours."""
    def on_alarm(signum, frame):
        raise Hang(f"no result after {cpu_s:g} s of CPU time" if signum == signal.SIGPROF
                   else f"no result after {max(6 * cpu_s, 120):g} s of wall time")

    previous = {sig: signal.signal(sig, on_alarm) for sig in (signal.SIGPROF, signal.SIGALRM)}
    signal.setitimer(signal.ITIMER_PROF, cpu_s)
    signal.setitimer(signal.ITIMER_REAL, max(6 * cpu_s, 120))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@pytest.fixture(scope="module")
def cached_databases():
    """Parse each unchanged DBC once (the log kinds mutate the log, not its DBC; the dbc kind parses every time)."""
    import formats.can_db as can_db

    original = can_db.load_databases
    cache: dict = {}

    def load(paths):
        key = tuple(str(p) for p in paths)
        stamp = tuple(Path(p).stat().st_mtime_ns for p in paths if Path(p).is_file())
        if (key, stamp) not in cache:
            cache[(key, stamp)] = original(paths)
        return cache[(key, stamp)]

    can_db.load_databases = load
    yield
    can_db.load_databases = original


def _run_log(seed: fi.Seed, path: Path, index: int):
    from formats.config import load_config
    from formats.importer import import_log
    from formats.inspect import inspect_log

    config = seed.extra.get("config")
    if config is None:
        config = seed.extra["config"] = load_config(seed.folder / "sideslip.toml")
    if index % 4 == 3:  # one in four through inspect, the rest through the run's import
        report = inspect_log(path, config, wheel_radius_m=WHEEL_RADIUS_M)
        report.to_text()
        report.to_dict()
    else:
        import_log(path, config, wheel_radius_m=WHEEL_RADIUS_M)


def _run_sideslip_toml(seed: fi.Seed, path: Path, index: int):
    from formats.config import load_config
    from formats.importer import import_log

    config = load_config(path)
    config.manoeuvre_for(seed.extra["log"])
    import_log(seed.extra["log"], config, wheel_radius_m=WHEEL_RADIUS_M)


def _run_vehicle_toml(seed: fi.Seed, path: Path, index: int):
    from filters.vehicle import load_vehicle

    load_vehicle(path)


def _run_tuning_toml(seed: fi.Seed, path: Path, index: int):
    from filters.tuning import load_tuning

    tuning = load_tuning(path)
    tuning.to_dict()


def _run_dbc(seed: fi.Seed, path: Path, index: int):
    from formats.can_db import load_databases
    from formats.config import load_config
    from formats.importer import import_log

    load_databases([path])
    import_log(seed.extra["log"], load_config(path.parent / "sideslip.toml"), wheel_radius_m=WHEEL_RADIUS_M)


RUNNERS = {kind: _run_log for kind in fi.LOG_KINDS}
RUNNERS.update(sideslip_toml=_run_sideslip_toml, vehicle_toml=_run_vehicle_toml, tuning_toml=_run_tuning_toml,
               dbc=_run_dbc)


def fuzz_one(kind: str, seeds: list[fi.Seed], index: int) -> dict:
    """Mutate, write and run input ``index`` of ``kind``; returns what happened (``failure`` if it broke a rule)."""
    rng = random.Random(f"{BASE_SEED}:{kind}:{index}")
    seed = rng.choice(seeds)
    data, what = fi.mutate(rng, seed.data, fi.is_text(seed.path))
    if kind in fi.LOG_KINDS:
        path = seed.folder / f"fuzz-{seed.path.name}"
    else:
        path = seed.path  # a config file is mutated in place (its seed bytes are kept in memory)
    path.write_bytes(data)
    outcome = {"kind": kind, "index": index, "seed": seed.name, "mutation": what, "failure": None}
    start = time.perf_counter()
    try:
        with watch_stderr() as noise, warnings.catch_warnings(record=True) as caught, time_limit(TIMEOUT_S):
            warnings.simplefilter("always")
            try:
                RUNNERS[kind](seed, path, index)
                outcome["result"] = "ok"
            except SideslipError as exc:
                text = str(exc)
                outcome["result"] = type(exc).__name__
                outcome["message"] = text
                if "\n" in text or not text.strip():
                    outcome["failure"] = f"{type(exc).__name__} message is not one line: {text!r}"
        if caught:
            w = caught[0]
            outcome["failure"] = f"{w.category.__name__} ({Path(w.filename).name}:{w.lineno}): {w.message}"
        for where, items in noise.items():
            if items and not outcome["failure"]:
                outcome["failure"] = f"output on stderr ({where}): {items[0]}"
    except Hang as exc:
        outcome["failure"] = f"hang: {exc}"
    except Exception as exc:  # noqa: BLE001 - exactly what the fuzzer looks for
        outcome["failure"] = f"{type(exc).__name__}: {exc}"
        outcome["traceback"] = traceback.format_exc()
    outcome["elapsed_s"] = time.perf_counter() - start
    if VERBOSE:
        print(f"{kind}:{index} [{seed.name}] {what} -> {outcome.get('result', 'FAILURE')} "
              f"{outcome['failure'] or outcome.get('message', '')}"[:400])
    if outcome["failure"] and KEEP:
        keep = Path(KEEP)
        keep.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, keep / f"{kind}-{index}-{path.name}")
    if kind not in fi.LOG_KINDS:
        path.write_bytes(seed.data)  # the seed back for the next input
    return outcome


def _indices(kind: str) -> range | list[int]:
    if ONLY:
        only_kind, _, only_index = ONLY.partition(":")
        if only_kind != kind:
            return []
        return [int(only_index)] if only_index else range(N)
    return range(N)


@pytest.fixture(scope="module")
def realdata_or_none(request):
    """The real third-party logs when they are there; None (simulated seeds only) when it is not."""
    try:
        return request.getfixturevalue("realdata")
    except pytest.skip.Exception:
        return None


@pytest.mark.parametrize("kind", fi.LOG_KINDS + fi.CONFIG_KINDS)
def test_mutated_inputs_end_in_a_result_or_one_clean_error(kind, tmp_path_factory, realdata_or_none,
                                                           cached_databases):
    if kind == "mf4":
        pytest.importorskip("asammdf")
    if kind == "parquet":
        pytest.importorskip("pyarrow")
    indices = _indices(kind)
    if not indices:
        pytest.skip(f"SIDESLIP_FUZZ_ONLY={ONLY}")
    seeds = fi.build_seeds(kind, tmp_path_factory.mktemp(f"fuzz-{kind}"), realdata_or_none, full=FULL)
    for seed in seeds:
        seed.data  # read every seed before any mutation is written
    start, cpu = time.perf_counter(), time.process_time()
    outcomes = [fuzz_one(kind, seeds, i) for i in indices]
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    results: dict[str, int] = {}
    for o in outcomes:
        results[o.get("result", "failure")] = results.get(o.get("result", "failure"), 0) + 1
    slowest = max(outcomes, key=lambda o: o["elapsed_s"])
    print(f"\nfuzz {kind}: {len(outcomes)} inputs from {len(seeds)} seeds (base seed {BASE_SEED}) in {wall:.1f} s "
          f"wall, {cpu:.1f} s CPU; results {dict(sorted(results.items()))}; slowest {slowest['elapsed_s']:.2f} s "
          f"({kind}:{slowest['index']})")
    failures = [o for o in outcomes if o["failure"]]
    lines = [f"SIDESLIP_FUZZ_SEED={BASE_SEED} SIDESLIP_FUZZ_ONLY={o['kind']}:{o['index']}  seed {o['seed']!r}, "
             f"{o['mutation']}: {o['failure']}" for o in failures]
    if ONLY and failures and failures[0].get("traceback"):
        lines.append(failures[0]["traceback"])
    assert not failures, f"{len(failures)} of {len(outcomes)} {kind} inputs broke the rules:\n" + "\n".join(lines)
