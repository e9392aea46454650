"""What ``--smooth`` buys: every observer causal against smoothed on the plant's field suite.

    python benchmarks/smoothing.py [--tuning experiment] [--rate 100] [--seed 0] [--no-j-turn] [--check-pairs]

The built-in plant (plant/, independent of the observer model) simulates the seven field-test
manoeuvres of the paper's Table 1 (``plant.scenarios.SUITES["field"]``) and, unless --no-j-turn,
the paper suite's J-turn at mu 0.2 (the other manoeuvre "at the limit" the issue names). Each
observer runs on the noisy sensors (nominal cornering stiffnesses at the plant's static load, as
benchmarks/paper_simulation.py) and is scored against the plant's *true* tractor sideslip over the
samples at or above min speed. Baseline, in the same run: the causal estimate of the same forward
pass (filters.smoothing.smooth_observer returns both). Printed: RMS per manoeuvre and observer,
causal -> smoothed and the change; per observer the median change over the suite and over the
limit manoeuvres (the braking corners and the J-turn), and how many manoeuvres smoothing made
worse; the time of the forward pass and of the backward pass (wall and CPU).

--check-pairs (slower: every predict recomputed): per run, the largest distance, in standard
deviations of P^-, between the (m, P^-) the smoother's recorder stored and a from-scratch
recomputation of the filter's predict (sub-steps, sigma points, Q_d) from the filtered (x, P) it
started from, and the largest condition number of the correlation matrix of P^-: whether the
smoother's pairs are the filter's as run (the LAUKFe's cap lowers P^- by design).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from filters.driver import run_observer  # noqa: E402
from filters.layout import OBSERVERS  # noqa: E402
from filters.driver import run_filter  # noqa: E402
from filters.kalman import sigma_factor  # noqa: E402
from filters.observers import Observer  # noqa: E402
from filters.smoothing import PredictionRecorder, smooth_observer, transition_moments  # noqa: E402
from filters.tuning import load_tuning  # noqa: E402
from filters.vehicle import load_vehicle  # noqa: E402
from paper_simulation import MIN_SPEED_M_S, observer_inputs, observer_vehicle  # noqa: E402
from plant.scenarios import SUITES  # noqa: E402
from plant.simulate import simulate  # noqa: E402


def suite(with_j_turn: bool):
    """(label, scenario, at the limit) of the benchmark's manoeuvres."""
    out = []
    for scenario in SUITES["field"]:
        label = f"{scenario.name} [{scenario.braking}]"
        out.append((label, scenario, scenario.kind == "corner" and scenario.braking != "none"))
    if with_j_turn:
        j_turn = next(s for s in SUITES["paper"] if s.kind == "j_turn" and s.mu < 0.5)
        out.append((f"{j_turn.name} [paper]", j_turn, True))
    return out


class PairCheck(PredictionRecorder):
    """The recorder, and per predict the stored pair against the filter's predict recomputed."""

    def __init__(self, obs, N):
        super().__init__(obs, N)
        self.worst_P = self.worst_m = self.worst_cond = 0.0

    def __call__(self, k, x_prev, P_prev, x_pred, P_pred, terms, delta, slips, dt, substeps, mask):
        super().__call__(k, x_prev, P_prev, x_pred, P_pred, terms, delta, slips, dt, substeps, mask)
        obs = self.obs
        _, P_t = transition_moments(obs, x_prev, P_prev, terms, delta, slips, dt, substeps)
        if obs.definition.filter == "ukf":
            wm, _, gamma, offsets = obs.weights
            m = wm @ obs.model.f(terms, obs.points.points(x_prev, sigma_factor(P_prev)[0], gamma, offsets),
                                 delta, slips, dt, substeps)
        elif obs.definition.filter == "ekf":
            m = obs.model.f(terms, x_prev[:, None], delta, slips, dt, substeps)[:, 0]
        else:
            Phi, Gam = obs._kf_discrete(terms, dt, substeps)
            m = (Phi @ x_prev[..., None])[..., 0] + Gam * delta[:, None]
        sd = np.sqrt(np.diagonal(P_t, axis1=-2, axis2=-1))
        self.worst_P = max(self.worst_P, float(np.max(np.abs(self.P_pred[:, k] - P_t) / (sd[..., :, None] * sd[..., None, :]))))
        self.worst_m = max(self.worst_m, float(np.max(np.abs(self.x_pred[:, k] - m) / sd)))
        w = np.linalg.eigvalsh(P_t / (sd[..., :, None] * sd[..., None, :]))
        self.worst_cond = max(self.worst_cond, float(np.max(w[..., -1] / w[..., 0])))


def check_pairs(name, vehicle, tuning, time_s, channels) -> str:
    obs = Observer(name, [vehicle], tuning)
    rec = PairCheck(obs, np.asarray(time_s).size)
    run_filter(obs, time_s, channels, min_speed_m_s=MIN_SPEED_M_S, full_covariance=True, engine="numpy",
               on_predict=rec)
    return f"{name} |dP|/sd {rec.worst_P:.0e} |dm|/sd {rec.worst_m:.0e} cond {rec.worst_cond:.0e}"


def _rms(error_deg: np.ndarray) -> float:
    return float(np.sqrt(np.mean(error_deg ** 2)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tuning", default="experiment")
    parser.add_argument("--rate", type=float, default=100.0, help="sensor/observer rate, Hz")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (manoeuvre i uses SEED + i)")
    parser.add_argument("--no-j-turn", action="store_true", help="the field suite only")
    parser.add_argument("--observers", default=",".join(OBSERVERS))
    parser.add_argument("--check-pairs", action="store_true",
                        help="also check the recorder's pairs against the filter's predict, recomputed")
    args = parser.parse_args()
    observers = [o.strip() for o in args.observers.split(",") if o.strip()]
    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    obs_vehicle = observer_vehicle(vehicle)
    tuning = load_tuning(args.tuning)
    print(f"smoothing benchmark: tuning {args.tuning}, {args.rate:g} Hz, seed {args.seed}, scored against the "
          f"plant's true beta1 (speed >= {MIN_SPEED_M_S} m/s); RMS deg causal -> smoothed (change)", flush=True)
    table: dict[str, dict[str, tuple[float, float]]] = {}
    limit: dict[str, bool] = {}
    timing = {"forward_wall": [], "forward_cpu": [], "backward_wall": [], "steps": [], "plain_wall": [],
              "plain_cpu": [], "plain_steps": []}
    for i, (label, scenario, at_limit) in enumerate(suite(not args.no_j_turn)):
        sim = simulate(scenario, vehicle, sensor_rate_hz=args.rate, seed=args.seed + i)
        channels = observer_inputs(sim, vehicle)
        truth = np.degrees(sim.truth["beta1_rad"])
        valid = sim.sensors["speed"] >= MIN_SPEED_M_S
        row = {}
        for name in observers:
            wall, cpu = time.perf_counter(), time.process_time()
            causal, smoothed = smooth_observer(name, obs_vehicle, tuning, sim.time_s, channels,
                                               min_speed_m_s=MIN_SPEED_M_S)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            back = smoothed.diagnostics["smoothing_elapsed_s"]
            timing["forward_wall"].append(wall - back)
            timing["forward_cpu"].append(cpu)
            timing["backward_wall"].append(back)
            timing["steps"].append(causal.diagnostics["steps"])
            if i == 0:       # the same observer without smoothing (numpy engine), for the time it adds
                wall, cpu = time.perf_counter(), time.process_time()
                run_observer(name, obs_vehicle, tuning, sim.time_s, channels, min_speed_m_s=MIN_SPEED_M_S,
                             engine="numpy")
                timing["plain_wall"].append(time.perf_counter() - wall)
                timing["plain_cpu"].append(time.process_time() - cpu)
                timing["plain_steps"].append(causal.diagnostics["steps"])
            row[name] = (_rms((np.degrees(causal.beta1_rad) - truth)[valid]),
                         _rms((np.degrees(smoothed.beta1_rad) - truth)[valid]))
        table[label], limit[label] = row, at_limit
        cells = "  ".join(f"{n} {c:.3f}->{s:.3f} ({100 * (s / c - 1):+.0f}%)" for n, (c, s) in row.items())
        print(f"{'*' if at_limit else ' '} {label:<44} {cells}", flush=True)
        if args.check_pairs:
            print(f"  pairs: " + "; ".join(check_pairs(n, obs_vehicle, tuning, sim.time_s, channels) for n in observers),
                  flush=True)
    print("(* at the limit: the braking corners and the J-turn at mu 0.2)")
    print()
    print(f"{'observer':<8} {'median change, all':>19} {'median change, limit':>21} {'worse on':>9} {'worst change':>13}")
    for name in observers:
        change = {label: 100 * (row[name][1] / row[name][0] - 1) for label, row in table.items()}
        at = [v for label, v in change.items() if limit[label]]
        worst = max(change, key=change.get)
        print(f"{name:<8} {np.median(list(change.values())):>18.1f}% {np.median(at) if at else float('nan'):>20.1f}% "
              f"{sum(v > 0 for v in change.values()):>5d}/{len(change):<3d} {change[worst]:>+12.1f}%  ({worst})")
    steps = np.asarray(timing["steps"], float)
    print()
    print(f"time per 1,000 steps (median over {len(steps)} runs; machine shared): forward pass with the recorder "
          f"{1e3 * np.median(np.asarray(timing['forward_wall']) / steps):.2f} s wall, backward pass "
          f"{1e3 * np.median(np.asarray(timing['backward_wall']) / steps):.2f} s wall; whole run "
          f"{1e3 * np.median(np.asarray(timing['forward_cpu']) / steps):.2f} s CPU")
    plain = np.asarray(timing["plain_steps"], float)
    print(f"baseline, the causal run alone on the numpy engine (first manoeuvre, median over the observers): "
          f"{1e3 * np.median(np.asarray(timing['plain_wall']) / plain):.2f} s wall, "
          f"{1e3 * np.median(np.asarray(timing['plain_cpu']) / plain):.2f} s CPU per 1,000 steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
