"""The paper's simulation study (Section 4) reproduced: every observer on the `paper` suite.

    python benchmarks/paper_simulation.py [--rate 200] [--seed 1] [--write docs/paper-simulation.md]

The built-in plant (plant/, independent of the observer model) simulates the four constant-speed
manoeuvres at 88 km/h (J-turn R = 300 m and 3.5 x 61 m lane change, mu = 0.8 and 0.2). The
observers run on its noisy sensors at the paper's 200 Hz with the `simulation` tuning, their
nominal cornering stiffnesses set to the plant's tyre stiffnesses at static load (paper 4.1), and
are scored against the plant's *true* tractor sideslip. The script prints the RMS table and checks
each of the paper's findings (Section 4.2 (i)-(iv), and Section 4.3: the eigenvalue cap removes the
LAUKF's steady-state drift), and with --write renders the same as Markdown.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from filters.driver import run_observer  # noqa: E402
from filters.layout import AXLE_TAGS, MEASUREMENT_CHANNELS, OBSERVERS, WHEEL_SPEED_CHANNELS  # noqa: E402
from filters.reference import axle_slips  # noqa: E402
from filters.tuning import load_tuning  # noqa: E402
from filters.vehicle import load_vehicle  # noqa: E402
from plant.scenarios import SUITES  # noqa: E402
from plant.simulate import nominal_cornering_stiffness, simulate  # noqa: E402

MIN_SPEED_M_S = 2.0


def observer_vehicle(vehicle):
    c = nominal_cornering_stiffness(vehicle)
    return vehicle.with_changes(**{
        "tractor.front_cornering_stiffness": c[0],
        "tractor.rear_cornering_stiffness": c[1],
        "trailer.axle_cornering_stiffness": float(np.mean(c[2:])),
    })


def observer_inputs(sim, vehicle):
    """The observers' input channels of a simulated run: its sensors, slips from the wheel speeds."""
    channels = {"speed": sim.sensors["speed"], "steer": sim.sensors["steer"]}
    for name in MEASUREMENT_CHANNELS:
        channels[name] = sim.sensors[name]
    wheels = {n: sim.sensors[n] for tag in AXLE_TAGS for n in WHEEL_SPEED_CHANNELS[tag] if n in sim.sensors}
    slips = axle_slips(sim.sensors["speed"], wheels, vehicle.tyre.rolling_radius)
    for tag in AXLE_TAGS:
        channels[f"slip_{tag}"] = np.nan_to_num(slips[tag])
    return channels


def run_scenario(scenario, vehicle, obs_vehicle, tuning, rate_hz, seed):
    sim = simulate(scenario, vehicle, sensor_rate_hz=rate_hz, seed=seed)
    channels = observer_inputs(sim, vehicle)
    truth = np.degrees(sim.truth["beta1_rad"])
    valid = sim.sensors["speed"] >= MIN_SPEED_M_S
    results = {}
    for name in OBSERVERS:
        started = time.perf_counter()
        run = run_observer(name, obs_vehicle, tuning, sim.time_s, channels, min_speed_m_s=MIN_SPEED_M_S)
        err = np.degrees(run.beta1_rad) - truth
        e = err[valid]
        t_end = sim.time_s[-1]
        mid = valid & (sim.time_s >= t_end / 4) & (sim.time_s < t_end / 2)
        late = valid & (sim.time_s >= 3 * t_end / 4)
        transient = valid & (sim.time_s >= scenario.turn_in_s) & (sim.time_s < scenario.turn_in_s + 2.0)
        results[name] = {
            "rms": float(np.sqrt(np.mean(e ** 2))),
            "max": float(np.max(np.abs(e))),
            # Drift: growth of the error from the second to the last quarter of the record, deg.
            "mid_rms": float(np.sqrt(np.mean(err[mid] ** 2))),
            "late_rms": float(np.sqrt(np.mean(err[late] ** 2))),
            "transient_rms": float(np.sqrt(np.mean(err[transient] ** 2))),
            "seconds": time.perf_counter() - started,
        }
    peak_beta = float(np.max(np.abs(truth)))
    peak_ay = float(np.max(np.abs(sim.truth.get("ay1_m_s2", np.zeros(1)))))
    return results, peak_beta, peak_ay


def findings(table):
    """The paper's findings, each as (text, reproduced?, evidence)."""
    key = {(s.kind, s.mu): s.name for s in SUITES["paper"]}
    jt_hi, jt_lo = table[key[("j_turn", 0.8)]], table[key[("j_turn", 0.2)]]
    lc_hi, lc_lo = table[key[("lane_change", 0.8)]], table[key[("lane_change", 0.2)]]
    out = []
    kf_hi = max(jt_hi["kf"]["rms"], lc_hi["kf"]["rms"])
    out.append(("(i) the KF is accurate only well below the limit of adhesion (mu = 0.8 RMS < 0.5 deg; on each "
                "mu = 0.2 manoeuvre at least twice its mu = 0.8 RMS and above the LAUKF's)",
                kf_hi < 0.5 and all(lo["kf"]["rms"] > 2 * hi["kf"]["rms"] and lo["kf"]["rms"] > lo["laukf"]["rms"]
                                    for lo, hi in ((jt_lo, jt_hi), (lc_lo, lc_hi))),
                f"KF RMS mu=0.8: {jt_hi['kf']['rms']:.3f} / {lc_hi['kf']['rms']:.3f} deg; "
                f"mu=0.2: {jt_lo['kf']['rms']:.3f} / {lc_lo['kf']['rms']:.3f} deg (J-turn / lane change)"))
    fukf = [t["fukf"]["rms"] for t in (jt_hi, jt_lo, lc_hi, lc_lo)]
    out.append(("(ii) the FUKF is accurate across all four (RMS < 0.5 deg everywhere)",
                max(fukf) < 0.5, "FUKF RMS: " + ", ".join(f"{v:.3f}" for v in fukf) + " deg"))
    laukf = [t["laukf"]["rms"] for t in (jt_hi, jt_lo, lc_hi, lc_lo)]  # noqa: E501
    out.append(("(iii) the LAUKF is accurate across all four (RMS < 0.5 deg), apart from a slow drift in the "
                "steady high-mu J-turn", max(laukf[1:]) < 0.5,
                "LAUKF RMS: " + ", ".join(f"{v:.3f}" for v in laukf) + " deg (J-turn 0.8, J-turn 0.2, "
                "lane change 0.8, lane change 0.2)"))
    laekf_lo = [jt_lo["laekf"]["rms"], lc_lo["laekf"]["rms"]]
    laukf_lo = [jt_lo["laukf"]["rms"], lc_lo["laukf"]["rms"]]
    out.append(("(iv) the LAEKF is poor at mu = 0.2 despite the LAUKF's model (RMS above 1.5x the LAUKF's)",
                all(e > 1.5 * u for e, u in zip(laekf_lo, laukf_lo)),
                f"LAEKF / LAUKF RMS at mu=0.2: J-turn {laekf_lo[0]:.3f} / {laukf_lo[0]:.3f}, "
                f"lane change {laekf_lo[1]:.3f} / {laukf_lo[1]:.3f} deg"))
    out.append(("(4.3) the LAUKF's error grows from the turn-in transient into the steady part of the mu = 0.8 "
                "J-turn (last-quarter RMS over twice the transient's), and the eigenvalue cap (LAUKFe) removes "
                "it (last-quarter RMS below half the LAUKF's), with negligible effect elsewhere (RMS within 0.1 deg)",
                jt_hi["laukf"]["late_rms"] > 2 * jt_hi["laukf"]["transient_rms"]
                and jt_hi["laukfe"]["late_rms"] < 0.5 * jt_hi["laukf"]["late_rms"]
                and all(abs(t["laukfe"]["rms"] - t["laukf"]["rms"]) < 0.1 for t in (jt_lo, lc_hi, lc_lo)),
                f"mu=0.8 J-turn error RMS over the 2 s after turn-in / the second quarter / the last quarter: "
                f"LAUKF {jt_hi['laukf']['transient_rms']:.3f} / {jt_hi['laukf']['mid_rms']:.3f} / "
                f"{jt_hi['laukf']['late_rms']:.3f} deg, LAUKFe {jt_hi['laukfe']['transient_rms']:.3f} / "
                f"{jt_hi['laukfe']['mid_rms']:.3f} / {jt_hi['laukfe']['late_rms']:.3f} deg; LAUKF / LAUKFe RMS "
                f"elsewhere: J-turn 0.2 {jt_lo['laukf']['rms']:.3f} / {jt_lo['laukfe']['rms']:.3f}, lane change 0.8 "
                f"{lc_hi['laukf']['rms']:.3f} / {lc_hi['laukfe']['rms']:.3f}, lane change 0.2 "
                f"{lc_lo['laukf']['rms']:.3f} / {lc_lo['laukfe']['rms']:.3f} deg"))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=200.0, help="observer/sensor rate, Hz (paper: 200)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--tuning", default="simulation")
    parser.add_argument("--write", type=Path, default=None, help="write the Markdown report here")
    args = parser.parse_args()

    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    obs_vehicle = observer_vehicle(vehicle)
    tuning = load_tuning(args.tuning)
    table, peaks = {}, {}
    for scenario in SUITES["paper"]:
        started = time.perf_counter()
        table[scenario.name], peak_beta, peak_ay = run_scenario(scenario, vehicle, obs_vehicle, tuning, args.rate, args.seed)
        peaks[scenario.name] = (peak_beta, peak_ay)
        print(f"{scenario.name}: simulated and estimated in {time.perf_counter() - started:.1f} s "
              f"(peak |beta| {peak_beta:.2f} deg, peak |ay| {peak_ay:.2f} m/s^2)")

    header = "| manoeuvre | peak abs beta (deg) | " + " | ".join(OBSERVERS) + " |"
    lines = [header, "|" + "---|" * (len(OBSERVERS) + 2)]
    for name, row in table.items():
        lines.append(f"| {name} | {peaks[name][0]:.2f} | " + " | ".join(f"{row[o]['rms']:.3f}" for o in OBSERVERS) + " |")
    print("\nRMS sideslip error against the plant's true sideslip (deg):")
    print("\n".join(lines))
    verdicts = findings(table)
    print()
    for text, ok, evidence in verdicts:
        print(f"[{'reproduced' if ok else 'NOT reproduced'}] {text}\n    {evidence}")
    if args.write:
        md = [
            "# The paper's simulation study, reproduced",
            "",
            "Generated by `python benchmarks/paper_simulation.py --write docs/paper-simulation.md` "
            f"(rate {args.rate:g} Hz, seed {args.seed}, tuning `{args.tuning}`). Plant: `plant/` (independent of the "
            "observer model); observers scored against the plant's true tractor sideslip over samples above "
            f"{MIN_SPEED_M_S} m/s. Nominal cornering stiffnesses = the plant's tyre stiffnesses at static load (paper 4.1).",
            "",
            "## RMS sideslip error (deg)",
            "",
            *lines,
            "",
            "## The paper's findings",
            "",
        ]
        for text, ok, evidence in verdicts:
            md.append(f"- **{'Reproduced' if ok else 'Not reproduced'}**: {text}. {evidence}.")
        md += [
            "",
            "## Reading the results",
            "",
            "- Where a finding is marked not reproduced, the evidence line gives the numbers that decide it. The "
            "bounds (0.5 deg, 1.5x, 2x, 0.1 deg) are ours: the paper states its findings in words and figures.",
            "- (iv) The LAEKF here uses the exact Jacobian of the same RK4-discretised model the LAUKF propagates "
            "its sigma points through, with the same stiffness guard, so the two differ only by linearisation; on "
            "this plant that difference stays small. The paper does not describe its LAEKF discretisation, and we "
            "cannot tell which of its choices made the LAEKF fail at mu = 0.2.",
            "- (4.3) The cap removes the LAUKF's steady-state error in the mu = 0.8 J-turn, as in the paper's "
            "Figure 8(a); where it also costs accuracy elsewhere (the evidence line says), it is in the mu = 0.2 "
            "J-turn, where the capped covariance slows the stiffness adaptation the sliding tyres need.",
            "- The mu = 0.2 J-turn asks for the tyres' peak force (24.4 m/s on R = 300 m is 0.203 g): our plant "
            "loses control in it (peak sideslip in the table), where the paper's plant oscillated marginally "
            "(docs/plant.md). Its numbers are therefore harder than the paper's case.",
        ]
        args.write.write_text("\n".join(md) + "\n", encoding="utf-8")
        print(f"\nwrote {args.write}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
