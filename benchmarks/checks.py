"""The plausibility checks on the simulated field suite: margins on clean logs, and the faults found.

    python benchmarks/checks.py [--suite field] [--seed 0]

Simulates each manoeuvre of the suite (the paper's seven field-test manoeuvres by default; about
10 minutes of CPU on a busy 2-core machine), then runs the checks that need no observer
(``filters.plausibility.pre_estimation_checks``) on its canonical channels, clean and with each
mistake of a test day made on them: the baseline in the same run is the clean log, which must give
no finding; every fault must give one. Prints, per check, the smallest correlation and the slope
range over the clean logs (the margin to the thresholds), and a found/missed table per fault.
The NIS check needs the observers: see docs/checks.md (``batch --engine numpy`` on the suite).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

WHEELS = ("wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_1rl", "wheel_speed_1rr",
          "wheel_speed_2fl", "wheel_speed_2fr", "wheel_speed_2ml", "wheel_speed_2mr",
          "wheel_speed_2rl", "wheel_speed_2rr")


def faults(channels: dict[str, np.ndarray], time_s: np.ndarray) -> dict[str, tuple[str, dict[str, np.ndarray]]]:
    """name -> (channel expected in the finding, the faulty channels)."""
    def changed(**new):
        out = dict(channels)
        out.update(new)
        return out
    stop = np.where(time_s > 1.0, np.nan, channels["speed"])
    return {
        "yaw rate inverted": ("tractor_yaw_rate", changed(tractor_yaw_rate=-channels["tractor_yaw_rate"])),
        "lat accel inverted": ("tractor_lat_accel", changed(tractor_lat_accel=-channels["tractor_lat_accel"])),
        "steer inverted": ("steer", changed(steer=-channels["steer"])),
        "trailer yaw inverted": ("trailer_yaw_rate", changed(trailer_yaw_rate=-channels["trailer_yaw_rate"])),
        "speed km/h as m/s": ("speed", changed(speed=channels["speed"] * 3.6)),
        "wheels km/h as m/s": ("wheel_speed", changed(**{w: channels[w] * 3.6 for w in WHEELS if w in channels})),
        "lat accel g as m/s^2": ("tractor_lat_accel", changed(tractor_lat_accel=channels["tractor_lat_accel"] / 9.80665)),
        "speed stops at 1 s": ("speed", changed(speed=stop)),
    }


def main(argv: list[str] | None = None) -> int:
    from filters import plausibility as P
    from filters.vehicle import load_vehicle
    from plant.scenarios import SUITES
    from plant.simulate import simulate

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="field", choices=sorted(SUITES))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    wheelbase = vehicle.tractor.front_axle + vehicle.tractor.rear_axle
    clean_numbers: dict[str, list[tuple[float, float]]] = {}
    found: dict[str, list[bool]] = {}
    clean_findings = 0
    for i, scenario in enumerate(SUITES[args.suite]):
        started = time.perf_counter(), time.process_time()
        run = simulate(scenario, vehicle, seed=args.seed + i)
        took = time.perf_counter() - started[0], time.process_time() - started[1]
        data = P.LogData(run.time_s, run.sensors, wheelbase, vehicle.tyre.rolling_radius)
        results = P.pre_estimation_checks(data)
        messages = [f.text() for f in P.findings_of(results)]
        clean_findings += len(messages)
        print(f"{scenario.name} [{scenario.group}]: {len(messages)} finding(s) on the clean log "
              f"(simulated in {took[0]:.1f} s wall, {took[1]:.1f} s CPU)")
        for m in messages:
            print(f"    {m}")
        for r in results:
            if r.status != P.STATUS_NOT_APPLICABLE and "correlation" in r.numbers:
                clean_numbers.setdefault(r.name, []).append((r.numbers["correlation"], r.numbers["slope"]))
            if r.name == "wheel_slip" and r.numbers:
                slips = list(r.numbers["median_slip"].values())
                clean_numbers.setdefault("wheel_slip |slip|", []).append((max(abs(s) for s in slips), math.nan))
        for name, (channel, channels) in faults(run.sensors, run.time_s).items():
            bad = P.findings_of(P.pre_estimation_checks(
                P.LogData(run.time_s, channels, wheelbase, vehicle.tyre.rolling_radius)))
            found.setdefault(name, []).append(any(f.channel == channel for f in bad))

    print("\nclean logs (baseline), margins to the thresholds "
          f"(sign: correlation < {P.SIGN_CORRELATION}; tractor a_y slope outside {P.ACCEL_SCALE_RANGE}; "
          f"|slip| > {P.SLIP_LIMIT}):")
    for name, values in clean_numbers.items():
        first = [v[0] for v in values]
        slopes = [v[1] for v in values if math.isfinite(v[1])]
        slope_text = f", slope {min(slopes):.2f}-{max(slopes):.2f}" if slopes else ""
        label = "largest" if name.startswith("wheel_slip") else "smallest correlation"
        value = max(first) if name.startswith("wheel_slip") else min(first)
        print(f"  {name:30s} {len(values)} logs, {label} {value:+.3f}{slope_text}")
    print(f"  findings on clean logs: {clean_findings} (must be 0)")
    print("\nfaults made on the same logs: found (naming the right channel) / logs")
    for name, hits in found.items():
        print(f"  {name:24s} {sum(hits)}/{len(hits)}")
    return 0 if clean_findings == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
