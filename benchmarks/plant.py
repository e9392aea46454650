"""Wall time of the built-in plant: 20 s of manoeuvre on one core, and every suite manoeuvre.

Run: ``python benchmarks/plant.py`` (from the repository root). Prints seconds of wall time per
simulated second; the target is < 1 (20 s of manoeuvre in under 20 s). Not a test.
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


def main() -> None:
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
