"""Time and quality of ``calibrate`` on a dozen simulated linear-range logs with a wrong vehicle file.

    python benchmarks/calibrate.py [--logs 12] [--observer laukf] [--engine auto] [--repeat 1]
                                   [--keep DIR] [--iterations 6] [--folds 3]

The built-in plant simulates ``--logs`` linear-range manoeuvres (high-friction lane changes and
J-turns at 50-90 km/h, lateral acceleration below ~0.25 g, 10 s each, CSV with the INS) of the
example vehicle. Their vehicle file is then made deliberately wrong: every cornering stiffness
+40 % and the trailer's yaw inertia +30 % (the example of docs/test-day-calibration.md).
``calibrate`` (the same code as the command, ``sideslip_cli.calibrate.run_calibrate``) fits them.

Printed: wall and CPU time of the calibration (median of ``--repeat`` runs; the simulation is not
counted), passes and variant runs, the fitted stiffness of each group against the plant's true
value, and the held-out RMS sideslip error of the observer, start against fitted. Baseline in the
same run: the true vehicle file with the start tuning, scored on the same samples (every counted
sample of every log, each held out once), through the same observer. ``--keep DIR`` leaves the
logs (true and wrong vehicle files) and the calibration in DIR for docs/test-day-calibration.md.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from filters.calibration import run_variants  # noqa: E402
from filters.calibration_groups import group_stiffness, stiffness_groups  # noqa: E402
from filters.vehicle import load_vehicle  # noqa: E402

STIFFNESS_ERROR = 1.4
INERTIA_ERROR = 1.3


def scenarios(count: int):
    from plant.scenarios import scenario_from_options

    out = []
    speeds = (50.0, 60.0, 70.0, 80.0, 90.0, 65.0)
    for i in range(count):
        speed = speeds[i % len(speeds)]
        if i % 2 == 0:
            out.append(scenario_from_options("lane_change", speed_kmh=speed, mu=0.9, width_m=3.0,
                                             length_m=40.0 + speed * 0.5, turn_in_s=1.5, duration_s=10.0,
                                             name=f"Lane change {speed:g} km/h", group="Linear range",
                                             direction="left" if i % 4 == 0 else "right"))
        else:
            out.append(scenario_from_options("j_turn", speed_kmh=speed, mu=0.9, radius_m=4.0 * speed,
                                             turn_in_s=1.5, duration_s=10.0, name=f"J-turn {speed:g} km/h",
                                             group="Linear range", direction="left" if i % 4 == 1 else "right"))
    return out


def simulate_day(folder: Path, count: int) -> dict:
    from plant.export import write_suite
    from plant.simulate import simulate

    vehicle = load_vehicle(ROOT / "examples" / "vehicle.toml")
    runs = [simulate(s, vehicle, seed=100 + i) for i, s in enumerate(scenarios(count))]
    # unique stems (two manoeuvres may share a name pattern)
    stems = [f"{i:02d}_{r.scenario.kind}_{r.scenario.speed_kmh:g}kmh" for i, r in enumerate(runs)]
    written = write_suite(runs, folder, "csv", stems=stems)
    true_file = folder / "vehicle-true.toml"
    shutil.copy(written["vehicle"], true_file)
    text = true_file.read_text(encoding="utf-8")
    out = []
    section = ""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            section = stripped
        key = stripped.split("=")[0].strip() if "=" in stripped else ""
        if key.endswith("cornering_stiffness") or (section == "[trailer]" and key == "yaw_inertia"):
            value = float(stripped.split("=")[1].split("#")[0])
            factor = STIFFNESS_ERROR if key.endswith("cornering_stiffness") else INERTIA_ERROR
            comment = line[line.index("#"):] if "#" in line else ""
            line = f"{key} = {value * factor!r}  {comment}".rstrip()
        out.append(line)
    Path(written["vehicle"]).write_text(
        "# DELIBERATELY WRONG: cornering stiffnesses +40 %, trailer yaw inertia +30 % (benchmarks/calibrate.py)\n"
        + "\n".join(out) + "\n", encoding="utf-8")
    return written


def true_vehicle_rms(result, ready, true_vehicle, tuning, observer: str, engine: str) -> float:
    errs = run_variants(observer, [true_vehicle], tuning, ready, engine=engine)
    se, n = 0.0, 0
    for i, err in enumerate(errs):
        for held in result.folds.held_out:
            m = held[i]
            se += float(np.sum(err[0][m] ** 2))
            n += int(m.sum())
    return math.degrees(math.sqrt(se / n))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=12)
    parser.add_argument("--observer", default="laukf")
    parser.add_argument("--engine", default="auto")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--folds", type=int, default=3)
    parser.add_argument("--keep", type=Path, default=None)
    args = parser.parse_args()

    from filters.tuning import load_tuning
    from sideslip_cli.calibrate import CalibrateOptions, calibration_engine, load_logs, run_calibrate

    work = Path(tempfile.mkdtemp(prefix="calibrate-bench-")) if args.keep is None else args.keep
    day = work / "day"
    t0 = time.perf_counter()
    if not (day / "sideslip.toml").is_file():
        day.mkdir(parents=True, exist_ok=True)
        simulate_day(day, args.logs)
    print(f"{args.logs} simulated logs in {day} ({time.perf_counter() - t0:.0f} s to simulate, not counted)")
    logs = sorted(p for p in day.glob("*.csv") if not p.name.endswith(".truth.csv"))[:args.logs]

    walls, cpus = [], []
    outcome = None
    for k in range(args.repeat):
        out = work / f"calibrated-{k}"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        options = CalibrateOptions(out_dir=out, observers=(args.observer,), engine=args.engine,
                                   iterations=args.iterations, folds=args.folds)
        w0, c0 = time.perf_counter(), time.process_time()
        outcome = run_calibrate(logs, options, progress=lambda s: print("  " + s, flush=True))
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    result = outcome.result
    print(f"calibration of {len(logs)} logs ({args.observer}, engine {args.engine}): "
          f"median {statistics.median(walls):.1f} s wall, {statistics.median(cpus):.1f} s CPU "
          f"over {args.repeat} run(s); {result.passes} passes, {result.variant_runs} variant runs; machine shared")

    true_vehicle = load_vehicle(day / "vehicle-true.toml")
    print("stiffness group     true N/rad    start N/rad   fitted N/rad   error   rel. sigma (curvature, folds)")
    for group, fitted in zip(stiffness_groups(true_vehicle), result.stiffness):
        true = group_stiffness(true_vehicle, group)
        print(f"  {group.name:16s} {true:12.6g}  {fitted.start:12.6g}  {fitted.value:12.6g}  "
              f"{fitted.value / true - 1:+6.1%}   {fitted.rel_sigma_curvature:6.1%} {fitted.rel_sigma_folds:6.1%}")
    options = CalibrateOptions(out_dir=work, observers=(args.observer,), engine=args.engine)
    ready, setup, _ = load_logs(logs, options)
    engine, _ = calibration_engine(options, ready)
    tuning = load_tuning("experiment")
    baseline = true_vehicle_rms(result, ready, true_vehicle, tuning, args.observer, engine)
    held = result.held_out_rms_deg[args.observer]
    print(f"held-out RMS sideslip error, {args.observer}: start (wrong file) {held['start']:.4f} deg, "
          f"fitted {held['fitted']:.4f} deg; true vehicle file, start tuning (baseline) {baseline:.4f} deg "
          f"-> fitted / true = {held['fitted'] / baseline:.2f}")
    kf_true = true_vehicle_rms(result, ready, true_vehicle, tuning, "kf", engine)
    print(f"(kf, true vehicle, start tuning: {kf_true:.4f} deg)")
    summary = {"logs": len(logs), "observer": args.observer, "engine": args.engine,
               "wall_s": walls, "cpu_s": cpus, "held_out_rms_deg": held, "true_vehicle_rms_deg": baseline,
               "stiffness": [{"name": v.name, "fitted": v.value, "start": v.start} for v in result.stiffness]}
    (work / "benchmark.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(f"results in {work}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
