"""Where the innovation gate starts to hurt: its threshold swept over the clean simulated suites.

    python benchmarks/gate.py [--gates off,3,4,5,6,8,10,15,20,30] [--seed 0] [--engine auto]

The gate (filters.kalman.gate_rows) raises the variance of a measurement row whose innovation lies
beyond G predicted standard deviations to (y / G)^2. Near the limit of adhesion large innovations
are the signal the adaptive observers adapt on, so a gate too tight slows them. This script
measures it on two suites of clean logs (sensor noise, no glitch), every observer:

- field: the seven manoeuvres of the paper's Table 1 as ``sideslip-cli simulate --suite field
  --format csv`` writes them, run through the pipeline (``sideslip_cli.pipeline.estimate``) with
  the ``experiment`` tuning at 100 Hz and scored as rms.csv scores them (against the INS
  reference, inside each manoeuvre's window);
- paper: the four manoeuvres of the paper's Section 4 at 200 Hz with the ``simulation`` tuning,
  scored against the plant's true sideslip (as benchmarks/paper_simulation.py).

Baseline, in the same run: the same logs with the gate off. Printed per threshold and observer:
the largest RMS increase over the eleven logs (per log, relative to that log with the gate off;
the log it happens on is named), and, to show what the gate buys, the largest RMS of the same
logs with one corrupted 10 ms sample (3 rad/s of tractor yaw rate in the middle of the scored
span) relative to the clean log with the gate off. Last, the presets' own threshold
(filters/tuning.toml) is checked against the 3 % bound on every log and observer.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from filters.driver import run_observer  # noqa: E402
from filters.layout import OBSERVERS  # noqa: E402
from filters.tuning import load_tuning  # noqa: E402
from filters.vehicle import load_vehicle  # noqa: E402
from paper_simulation import MIN_SPEED_M_S, observer_inputs, observer_vehicle  # noqa: E402

BOUND = 0.03              # the largest clean-RMS increase allowed at the presets' threshold
HURT = 0.01               # an increase this large counts as the gate starting to hurt
GLITCH_RAD_S = 3.0        # one corrupted tractor yaw-rate sample
DEFAULT_GATES = "off,3,4,5,6,8,10,15,20,30"


def _rms(error_deg: np.ndarray, valid: np.ndarray) -> float:
    e = error_deg[valid & np.isfinite(error_deg)]
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


class FieldLog:
    """One log of the field suite, imported once; scored through the pipeline for any tuning."""

    def __init__(self, log: Path, engine: str):
        from formats.importer import import_log
        from sideslip_cli.pipeline import RunOptions, prepare, prepare_setup

        self.name = log.stem
        self.setup = prepare_setup(log, RunOptions(tuning="experiment"))
        self.aligned = import_log(log, self.setup.config, rate_hz=self.setup.config.rate_hz,
                                  wheel_radius_m=self.setup.vehicle.tyre.rolling_radius)
        counted = np.flatnonzero(prepare(self.aligned, self.setup).valid)
        self.glitch_index = int(counted[counted.size // 2])
        self.engine = engine

    def rms(self, gate: float, glitch: bool) -> dict[str, float]:
        from sideslip_cli.pipeline import estimate

        setup = dataclasses.replace(self.setup, tuning=dataclasses.replace(self.setup.tuning, innovation_gate=gate))
        aligned = self.aligned
        if glitch:
            spoiled = aligned.channels["tractor_yaw_rate"].copy()
            spoiled[self.glitch_index] = GLITCH_RAD_S
            aligned = dataclasses.replace(aligned, channels={**aligned.channels, "tractor_yaw_rate": spoiled})
        _, rows, _, _, _, _ = estimate(aligned, setup, OBSERVERS, engine=self.engine)
        return {row["observer"]: row["rms_deg"] for row in rows}


class PaperLog:
    """One manoeuvre of the paper suite, simulated once; scored against the plant's true sideslip."""

    def __init__(self, scenario, vehicle, seed: int, rate_hz: float, engine: str):
        from plant.simulate import simulate

        self.name = scenario.name
        sim = simulate(scenario, vehicle, sensor_rate_hz=rate_hz, seed=seed)
        self.time_s = sim.time_s
        self.channels = observer_inputs(sim, vehicle)
        self.truth_deg = np.degrees(sim.truth["beta1_rad"])
        self.valid = sim.sensors["speed"] >= MIN_SPEED_M_S
        counted = np.flatnonzero(self.valid)
        self.glitch_index = int(counted[counted.size // 2])
        self.vehicle = observer_vehicle(vehicle)
        self.tuning = load_tuning("simulation")
        self.engine = engine

    def rms(self, gate: float, glitch: bool) -> dict[str, float]:
        tuning = dataclasses.replace(self.tuning, innovation_gate=gate)
        channels = self.channels
        if glitch:
            spoiled = channels["tractor_yaw_rate"].copy()
            spoiled[self.glitch_index] = GLITCH_RAD_S
            channels = {**channels, "tractor_yaw_rate": spoiled}
        out = {}
        for name in OBSERVERS:
            run = run_observer(name, self.vehicle, tuning, self.time_s, channels, min_speed_m_s=MIN_SPEED_M_S,
                               engine=self.engine)
            out[name] = _rms(np.degrees(run.beta1_rad) - self.truth_deg, self.valid)
        return out


def field_suite(folder: Path, seed: int, engine: str) -> list[FieldLog]:
    """The field suite written by the CLI itself, as a user gets it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    subprocess.run([sys.executable, "-m", "sideslip_cli", "-q", "simulate", "--suite", "field", "--format", "csv",
                    "--seed", str(seed), "--out", str(folder)], check=True, env=env, cwd=ROOT)
    logs = sorted(p for p in folder.glob("*.csv") if not p.name.endswith(".truth.csv"))
    return [FieldLog(log, engine) for log in logs]


def _gate_value(text: str) -> float:
    return 0.0 if text.strip().lower() in ("off", "0") else float(text)


def _label(gate: float) -> str:
    return "off" if gate == 0 else f"{gate:g}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gates", default=DEFAULT_GATES, help="thresholds, standard deviations (off = no gate)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (field log i uses SEED + i, as the CLI)")
    parser.add_argument("--engine", default="auto", help="auto | numpy | compiled")
    args = parser.parse_args()
    gates = sorted({_gate_value(g) for g in args.gates.split(",")} | {0.0})
    presets = {name: load_tuning(name).innovation_gate for name in ("experiment", "simulation")}
    gates = sorted(set(gates) | {g for g in presets.values()})

    from plant.scenarios import SUITES

    wall0, cpu0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        logs = [("field", log) for log in field_suite(Path(tmp) / "field", args.seed, args.engine)]
        vehicle = load_vehicle(ROOT / "examples" / "vehicle.toml")
        logs += [("paper", PaperLog(sc, vehicle, args.seed, 200.0, args.engine)) for sc in SUITES["paper"]]
        print(f"simulated {len(logs)} logs in {time.perf_counter() - wall0:.0f} s wall, "
              f"{time.process_time() - cpu0:.0f} s CPU (this process)")
        wall1, cpu1 = time.perf_counter(), time.process_time()
        clean = {g: [log.rms(g, False) for _, log in logs] for g in gates}
        glitched = {g: [log.rms(g, True) for _, log in logs] for g in gates}
    print(f"{len(gates)} thresholds x {len(logs)} logs x {len(OBSERVERS)} observers, clean and glitched: "
          f"{time.perf_counter() - wall1:.0f} s wall, {time.process_time() - cpu1:.0f} s CPU; engine {args.engine}")

    base = clean[0.0]
    names = [f"{suite}:{log.name}" for suite, log in logs]

    def worst_increase(g, obs):
        rel = [(c[obs] / b[obs] - 1.0, n) for c, b, n in zip(clean[g], base, names)]
        return max(rel)

    def worst_glitch(g, obs):
        return max((c[obs] / b[obs], n) for c, b, n in zip(glitched[g], base, names))

    print("\nClean logs: largest RMS increase over the gate-off baseline, % (per log and observer; the log):")
    print(f"{'gate':>5} | " + " | ".join(f"{o:>24}" for o in OBSERVERS))
    for g in gates:
        cells = []
        for o in OBSERVERS:
            inc, name = worst_increase(g, o)
            cells.append(f"{100 * inc:+6.2f} {name[:17]:>17}")
        print(f"{_label(g):>5} | " + " | ".join(cells))

    print(f"\nOne {GLITCH_RAD_S:g} rad/s yaw-rate sample: largest RMS / clean gate-off RMS over the logs:")
    print(f"{'gate':>5} | " + " | ".join(f"{o:>8}" for o in OBSERVERS))
    for g in gates:
        print(f"{_label(g):>5} | " + " | ".join(f"{worst_glitch(g, o)[0]:8.2f}" for o in OBSERVERS))

    print(f"\nWhere the gate starts to hurt (the largest threshold swept whose clean RMS rises by > {100 * HURT:g} % "
          "on some log):")
    for o in OBSERVERS:
        hurting = [g for g in gates if g > 0 and worst_increase(g, o)[0] > HURT]
        print(f"  {o:<7} " + (f"{max(hurting):g} sigma" if hurting else "none of the thresholds swept"))

    ok = True
    for preset, g in presets.items():
        suite = "field" if preset == "experiment" else "paper"
        if g == 0:
            print(f"\npreset {preset}: gate off")
            continue
        rel = [(c[o] / b[o] - 1.0, o, n) for c, b, n in zip(clean[g], base, names) if n.startswith(suite)
               for o in OBSERVERS]
        inc, o, n = max(rel)
        passed = inc <= BOUND
        ok = ok and passed
        print(f"\npreset {preset} (the {suite} suite): innovation_gate = {g:g}; largest clean-RMS increase "
              f"{100 * inc:+.2f} % ({o}, {n}) against the bound {100 * BOUND:g} %: {'met' if passed else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
