"""Batch throughput: 40 simulated manoeuvres of 20 s, `sideslip-cli batch` with --jobs 1 and --jobs 2.

    python benchmarks/batch.py [--logs 40] [--duration 20] [--workdir DIR] [--no-plots]

The seven field-test manoeuvres of the paper's Table 1 (plus the paper-suite lane change) are
simulated once at 20 s each and written as BLF logs; copies under new names make up the 40 logs
(each is processed in full: a result is keyed by the log's name and content). Each configuration
runs the whole batch from scratch (--force) with all five observers, through the real command line
in a subprocess. Prints the wall time, manoeuvres per minute and the speed-up from one to two jobs.
Target (issue 6): >= 1.7x, and all 40 in under 5 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def make_logs(folder: Path, n_logs: int, duration_s: float) -> list[Path]:
    from filters.vehicle import load_vehicle
    from plant.export import write_suite
    from plant.scenarios import SUITES
    from plant.simulate import simulate

    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    scenarios = [dataclasses.replace(s, duration_s=duration_s) for s in SUITES["field"] + SUITES["paper"][1:2]]
    started = time.perf_counter()
    runs = [simulate(s, vehicle, seed=i) for i, s in enumerate(scenarios)]
    print(f"simulated {len(runs)} manoeuvres of {duration_s:g} s in {time.perf_counter() - started:.1f} s")
    written = write_suite(runs, folder, "blf")
    logs = list(written["logs"])
    originals = list(logs)
    copy = 0
    while len(logs) < n_logs:
        source = originals[copy % len(originals)]
        target = source.with_name(f"{source.stem}_copy{copy:02d}{source.suffix}")
        shutil.copyfile(source, target)
        logs.append(target)
        copy += 1
    return logs


def run_batch(folder: Path, out: Path, jobs: int, plots: bool) -> float:
    cmd = [sys.executable, "-m", "sideslip_cli", "-q", "batch", str(folder), "--out", str(out),
           "--jobs", str(jobs), "--force"] + ([] if plots else ["--no-plots"])
    started = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        print(proc.stdout[-2000:], proc.stderr[-2000:])
        raise SystemExit(f"batch --jobs {jobs} failed with exit status {proc.returncode}")
    return wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=40)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=1, help="runs per configuration (median quoted)")
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args()

    work = args.workdir or Path(tempfile.mkdtemp(prefix="sideslip-batch-bench-"))
    folder = work / "logs"
    folder.mkdir(parents=True, exist_ok=True)
    logs = make_logs(folder, args.logs, args.duration)
    print(f"{len(logs)} logs in {folder}; {os.cpu_count()} cores")
    walls: dict[int, float] = {}
    for jobs in (1, 2):
        times = sorted(run_batch(folder, work / f"out-j{jobs}-{r}", jobs, not args.no_plots) for r in range(args.repeats))
        walls[jobs] = times[len(times) // 2]
        per_min = len(logs) / walls[jobs] * 60.0
        print(f"--jobs {jobs}: {walls[jobs]:7.1f} s wall (median of {args.repeats}), {per_min:6.1f} manoeuvres/min")
    speedup = walls[1] / walls[2]
    print(f"speed-up 1 -> 2 jobs: {speedup:.2f}x (target >= 1.7x); 40 logs with 2 jobs: "
          f"{walls[2]:.1f} s (target < 300 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
