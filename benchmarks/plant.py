"""Wall time of the built-in plant: 20 s of manoeuvre on one core, and every suite manoeuvre.

Run: ``python benchmarks/plant.py`` (from the repository root). Prints seconds of wall time per
simulated second; the target is < 1 (20 s of manoeuvre in under 20 s). Not a test.

``python benchmarks/plant.py --layouts``: every manoeuvre kind (lane change, J-turn, SC and ASD
braking corner, low-mu lane change) on every example layout (examples/vehicle.toml and
examples/vehicles/*.toml): how each run ended, its peak sideslip and path error, and CPU time per
simulated second against the paper vehicle's (the baseline, same run).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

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


def main() -> None:
    if "--layouts" in sys.argv[1:]:
        layouts()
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
