"""Long logs through `run`: wall time, CPU time and peak memory for 10, 30 and 60 min of log.

    python benchmarks/long_log.py [--minutes 10 30 60] [--repeats 1] [--workdir DIR] [--engine auto]

A 60 s lane change at 88 km/h on mu = 0.8 is simulated once by the built-in plant and written as a
CSV table; copies of it, one after another with the time running on (a driver doing the same
lane change every minute), make up each long log. Each log goes through the real command line in a
subprocess (`sideslip-cli run`, all five observers), with plots and, as the baseline in the same
run, with `--no-plots`. Prints per length: wall and CPU seconds, peak resident memory of the
process (ru_maxrss of the child), seconds per log-minute (linear in length when it stays flat) and
real-time factor. Targets (issue 15): a 1 h log with plots under 2 GB peak, time linear in length.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def make_base(folder: Path) -> Path:
    """One simulated minute as a CSV table, with its sideslip.toml and vehicle.toml."""
    from filters.vehicle import load_vehicle
    from plant.export import write_suite
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate

    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    scenario = scenario_from_options("lane_change", speed_kmh=88.0, mu=0.8, duration_s=60.0, turn_in_s=20.0,
                                     name="Lane change every minute", group="Long log")
    started = time.perf_counter()
    run = simulate(scenario, vehicle, seed=1)
    print(f"simulated 60 s in {time.perf_counter() - started:.1f} s")
    written = write_suite([run], folder, "csv", stems=["minute"])
    return Path(written["logs"][0])


def tile(base: Path, minutes: int, out: Path) -> Path:
    """``base`` repeated ``minutes`` times end to end, its time column running on."""
    frame = pd.read_csv(base, comment="#")
    time_col = frame.columns[0]
    t = frame[time_col].to_numpy(dtype=float)
    period = (t[-1] - t[0]) + float(np.median(np.diff(t)))
    with out.open("w", encoding="utf-8", newline="") as fh:
        for k in range(minutes):
            chunk = frame.copy()
            chunk[time_col] = t + k * period
            chunk.to_csv(fh, index=False, header=(k == 0), float_format="%.9g")
    return out


def run_once(log: Path, out: Path, plots: bool, engine: str) -> tuple[float, float, float]:
    """(wall s, CPU s of the child, peak RSS MiB of the child) of one `run`."""
    cmd = [sys.executable, "-m", "sideslip_cli", "-q", "run", str(log), "--out", str(out), "--engine", engine]
    if not plots:
        cmd.append("--no-plots")
    code = ("import resource, subprocess, sys, time; t0 = time.perf_counter(); "
            "p = subprocess.run(sys.argv[1:]); wall = time.perf_counter() - t0; "
            "u = resource.getrusage(resource.RUSAGE_CHILDREN); "
            "print(wall, u.ru_utime + u.ru_stime, u.ru_maxrss / 1024.0); sys.exit(p.returncode)")
    proc = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    if proc.returncode != 0:
        raise SystemExit(f"`run` failed on {log}:\n{proc.stderr[-2000:]}")
    wall, cpu, rss = (float(v) for v in proc.stdout.split()[-3:])
    return wall, cpu, rss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=int, nargs="+", default=[10, 30, 60])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--engine", default="auto")
    args = parser.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="sideslip-long-"))
    work.mkdir(parents=True, exist_ok=True)
    base = make_base(work)
    # a short warm-up: kernels compiled and cached before anything is timed
    run_once(base, work / "warm-out", plots=False, engine=args.engine)
    print(f"{'log':>8} {'plots':>5} {'wall_s':>8} {'cpu_s':>8} {'peak_MiB':>9} {'s/min':>7} {'x_real':>7}")
    for minutes in args.minutes:
        log = tile(base, minutes, work / f"long_{minutes:03d}min.csv")
        for plots in (True, False):
            runs = [run_once(log, work / "out", plots, args.engine) for _ in range(args.repeats)]
            wall = statistics.median(r[0] for r in runs)
            cpu = statistics.median(r[1] for r in runs)
            rss = max(r[2] for r in runs)
            print(f"{minutes:>5}min {'yes' if plots else 'no':>5} {wall:8.1f} {cpu:8.1f} {rss:9.0f} "
                  f"{wall / minutes:7.2f} {60 * minutes / wall:7.0f}", flush=True)
        log.unlink()
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
