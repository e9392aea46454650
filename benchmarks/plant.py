"""Wall time of the built-in plant: 20 s of manoeuvre on one core, and every suite manoeuvre.

Run: ``python benchmarks/plant.py`` (from the repository root). Prints seconds of wall time per
simulated second; the target is < 1 (20 s of manoeuvre in under 20 s). Not a test.

``python benchmarks/plant.py --layouts``: every manoeuvre kind (lane change, J-turn, SC and ASD
braking corner, low-mu lane change) on every example layout (examples/vehicle.toml and
examples/vehicles/*.toml): how each run ended, its peak sideslip and path error, and CPU time per
simulated second against the paper vehicle's (the baseline, same run).

``python benchmarks/plant.py --cpu [--baseline DIR] [--repeat N]``: CPU seconds per integrated
second (settling phase included) of a 5 s lane change and a 5 s slip-controlled braking corner on
every example layout, median of N runs (default 3), each in a fresh process. With ``--baseline``
(another checkout of the repository, e.g. ``git worktree add ../base main``) the same cases run
on that tree too, alternately with this one, and the speed-up is printed (same machine, same run).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# the plant's modules are imported from the tree under test: this one, or the baseline's (--cpu-worker)
sys.path.insert(0, sys.argv[sys.argv.index("--cpu-worker") + 1] if "--cpu-worker" in sys.argv else str(REPO))

from filters.vehicle import load_vehicle  # noqa: E402
from plant.scenarios import SUITES, scenario_from_options  # noqa: E402
from plant.simulate import simulate  # noqa: E402


LAYOUT_CASES = (
    ("lane change 88 km/h mu 0.8", "lane_change", dict(duration_s=8.0)),
    ("J-turn R300 88 km/h mu 0.8", "j_turn", dict(duration_s=8.0)),
    ("corner R100 35 km/h mu 0.15, SC", "corner", dict(braking="sc", duration_s=10.0)),
    ("corner R100 35 km/h mu 0.15, ASD", "corner", dict(braking="asd", duration_s=10.0)),
    ("lane change 88 km/h mu 0.2", "lane_change", dict(mu=0.2, duration_s=8.0)),
)


def layouts() -> None:
    import numpy as np

    from plant.sensors import SensorOptions

    paths = [REPO / "examples" / "vehicle.toml", *sorted((REPO / "examples" / "vehicles").glob("*.toml"))]
    print(f"{'vehicle':24s} {'manoeuvre':34s} {'end':9s} {'sim s':>6s} {'|beta1| deg':>11s} "
          f"{'|path err| m':>12s} {'cpu/sim':>8s} {'vs paper':>8s}")
    base: dict[str, float] = {}
    for path in paths:
        vehicle = load_vehicle(path)
        for label, kind, options in LAYOUT_CASES:
            cpu = []
            for _ in range(3):
                t0 = time.process_time()
                run = simulate(scenario_from_options(kind, **options), vehicle, sensors=SensorOptions(noise=False))
                cpu.append(time.process_time() - t0)
            per = sorted(cpu)[1] / float(run.time_s[-1])
            base.setdefault(label, per)
            t = run.truth
            print(f"{path.name:24s} {label:34s} {run.stats['end']:9s} {run.time_s[-1]:6.2f} "
                  f"{np.degrees(np.abs(t['beta1_rad']).max()):11.2f} {np.abs(t['lateral_error_m']).max():12.2f} "
                  f"{per:8.3f} {per / base[label]:8.2f}", flush=True)


CPU_CASES = (
    ("lane change 88 km/h, 5 s", "lane_change", dict(duration_s=5.0)),
    ("corner R100 mu 0.15 SC, 5 s", "corner", dict(braking="sc", duration_s=5.0)),
)


def _vehicle_files(repo: Path) -> list[Path]:
    return [repo / "examples" / "vehicle.toml", *sorted((repo / "examples" / "vehicles").glob("*.toml"))]


def _cpu_worker(repo: str, vehicle_name: str, case: int) -> None:
    """Run one case with the plant of ``repo`` (imported from there, see above); print CPU and integrated time."""
    from plant.sensors import SensorOptions

    path = next(p for p in _vehicle_files(Path(repo)) if p.name == vehicle_name)
    vehicle = load_vehicle(path)
    _, kind, options = CPU_CASES[case]
    sc = scenario_from_options(kind, **options)
    t0 = time.process_time()
    run = simulate(sc, vehicle, sensors=SensorOptions(noise=False))
    cpu = time.process_time() - t0
    print(json.dumps(dict(cpu=cpu, integrated=run.stats["steps"] * run.stats["step_s"])))


def _cpu_once(repo: Path, vehicle_name: str, case: int) -> float:
    out = subprocess.run([sys.executable, __file__, "--cpu-worker", str(repo), vehicle_name, str(case)],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    return res["cpu"] / res["integrated"]


def cpu(args: list[str]) -> None:
    repeat = int(args[args.index("--repeat") + 1]) if "--repeat" in args else 3
    base = Path(args[args.index("--baseline") + 1]).resolve() if "--baseline" in args else None
    trees = [("this tree", REPO)] + ([("baseline", base)] if base else [])
    head = f"{'vehicle':24s} {'manoeuvre':30s} " + " ".join(f"{name + ' cpu/sim':>18s}" for name, _ in trees)
    print(head + (f" {'speed-up':>9s}" if base else ""), flush=True)
    for path in _vehicle_files(REPO):
        for case, (label, _, _) in enumerate(CPU_CASES):
            per: dict[str, list[float]] = {name: [] for name, _ in trees}
            for _ in range(repeat):                      # alternate the trees (the machine's load drifts)
                for name, tree in trees:
                    per[name].append(_cpu_once(tree, path.name, case))
            med = {name: sorted(v)[len(v) // 2] for name, v in per.items()}
            line = f"{path.name:24s} {label:30s} " + " ".join(f"{med[name]:18.3f}" for name, _ in trees)
            if base:
                line += f" {med['baseline'] / med['this tree']:9.2f}"
            print(line, flush=True)


def main() -> None:
    if "--layouts" in sys.argv[1:]:
        layouts()
        return
    if "--cpu-worker" in sys.argv[1:]:
        i = sys.argv.index("--cpu-worker")
        _cpu_worker(sys.argv[i + 1], sys.argv[i + 2], int(sys.argv[i + 3]))
        return
    if "--cpu" in sys.argv[1:]:
        cpu(sys.argv[1:])
        return
    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    cases = [("20 s J-turn R300 mu 0.8", scenario_from_options("j_turn", duration_s=20.0))]
    cases += [(f"{name}: {s.name} [{s.group}]", s) for name, suite in SUITES.items() for s in suite]
    print(f"{'scenario':60s} {'sim s':>6s} {'wall s':>7s} {'wall/sim':>8s} {'steps':>6s} end")
    for label, scenario in cases:
        t0 = time.perf_counter()
        run = simulate(scenario, vehicle)
        wall = time.perf_counter() - t0
        sim = float(run.time_s[-1])
        print(f"{label[:60]:60s} {sim:6.1f} {wall:7.2f} {wall / sim:8.3f} {run.stats['steps']:6d} {run.stats['end']}")


if __name__ == "__main__":
    main()
