"""The plausibility checks on clean simulated logs and the real car: no finding; each test-day mistake found.

    python benchmarks/checks.py [--seed 0] [--realdata DIR] [--only N]

Simulates twenty short manoeuvres of the built-in tractor-semitrailer (lane changes, J-turns and
corners from mu 0.1 to 0.9 and 30 to 100 km/h, limit manoeuvres, ASD and slip-control braking with
wheel lock at low mu; 6-10 s each, about 10 minutes of CPU on a busy 2-core machine), writes each as
a CSV log with the simulator's sideslip.toml and processes it as ``sideslip-cli run --engine numpy``
does (``sideslip_cli.pipeline.process_log``: the checks before estimation, the five observers, the
reference and NIS checks). The baseline in the same run is the clean log, which must give no
finding; then each mistake of a test day is made:

- on the aligned channels, for the checks before estimation (signs, units, a channel frozen for
  2 s from 1 s before the turn-in, a yaw rate reading 0 throughout, the INS 0.3 s behind the CAN);
- on the CSV log, processed again with the observers, for the reference checks (the lateral speed
  in km/h read as m/s; the reference's logger 0.3 s behind).

A fault counts as found when a finding names its channel. With ``--realdata DIR`` (the folder of
the real third-party logs, see tests/conftest.py) the real UAHL car is processed with the repo's
tests/integration/data/uahl-revsted/sideslip.toml and must give no finding either. Prints the
clean logs' margins (reference slope and lag, clock lag, frozen partner ranges) and a found/missed
table per fault.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

WHEELS = ("wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_1rl", "wheel_speed_1rr",
          "wheel_speed_2fl", "wheel_speed_2fr", "wheel_speed_2ml", "wheel_speed_2mr",
          "wheel_speed_2rl", "wheel_speed_2rr")
# the channels of the simulator's INS (its sideslip.toml: ins_* columns); the rest is vehicle CAN
INS_CHANNELS = ("speed", "lateral_speed", "tractor_yaw_rate", "tractor_lat_accel", "tractor_roll_rate")
FROZEN_S = 2.0
OFFSET_S = 0.3


def scenarios():
    """Twenty short clean manoeuvres: (kind, options)."""
    from plant.scenarios import scenario_from_options as s

    lc, jt, co = "lane_change", "j_turn", "corner"
    return [
        s(lc, speed_kmh=88, mu=0.8, duration_s=8, name="LC 88 mu0.8"),
        s(lc, speed_kmh=88, mu=0.2, duration_s=8, name="LC 88 mu0.2 (limit)"),
        s(lc, speed_kmh=40, mu=0.12, width_m=3.0, duration_s=10, name="LC 40 mu0.12"),
        s(lc, speed_kmh=60, mu=0.5, duration_s=8, name="LC 60 mu0.5"),
        s(lc, speed_kmh=100, mu=0.9, width_m=4.4, duration_s=8, name="LC 100 mu0.9"),
        s(lc, speed_kmh=88, mu=0.8, duration_s=8, direction="right", name="LC 88 mu0.8 right"),
        s(lc, speed_kmh=40, mu=0.12, width_m=3.0, braking="asd", duration_s=10, name="LC 40 mu0.12 ASD"),
        s(lc, speed_kmh=40, mu=0.12, width_m=3.0, braking="sc", duration_s=10, name="LC 40 mu0.12 SC"),
        s(lc, speed_kmh=70, mu=0.9, braking="sc", duration_s=8, name="LC 70 mu0.9 SC"),
        s(jt, speed_kmh=88, mu=0.8, radius_m=300, duration_s=8, name="J 88 R300 mu0.8"),
        s(jt, speed_kmh=88, mu=0.2, radius_m=300, duration_s=8, name="J 88 R300 mu0.2 (limit)"),
        s(jt, speed_kmh=60, mu=0.4, radius_m=100, duration_s=8, name="J 60 R100 mu0.4"),
        s(jt, speed_kmh=50, mu=0.9, radius_m=50, duration_s=8, name="J 50 R50 mu0.9"),
        s(jt, speed_kmh=30, mu=0.8, radius_m=30, duration_s=8, name="J 30 R30 mu0.8"),
        s(jt, speed_kmh=70, mu=0.3, radius_m=150, braking="asd", duration_s=10, name="J 70 R150 mu0.3 ASD"),
        s(co, speed_kmh=35, mu=0.15, radius_m=100, duration_s=8, name="C 35 R100 mu0.15"),
        s(co, speed_kmh=35, mu=0.15, radius_m=100, braking="asd", duration_s=10, name="C 35 R100 mu0.15 ASD"),
        s(co, speed_kmh=35, mu=0.15, radius_m=100, braking="sc", duration_s=10, name="C 35 R100 mu0.15 SC"),
        s(co, speed_kmh=50, mu=0.1, radius_m=150, braking="asd", duration_s=10, name="C 50 R150 mu0.1 ASD (lock)"),
        s(co, speed_kmh=25, mu=0.6, radius_m=40, entry="early", duration_s=8, name="C 25 R40 mu0.6 early"),
    ]


def shifted(values: np.ndarray, seconds: float, rate_hz: float) -> np.ndarray:
    """``values`` recorded ``seconds`` late (a logger whose clock is behind): v(t - seconds)."""
    k = int(round(seconds * rate_hz))
    return np.concatenate([np.full(k, values[0]), values[:-k]])


def channel_faults(ch: dict[str, np.ndarray], t: np.ndarray, turn_in_s: float,
                   rate_hz: float) -> dict[str, tuple[str, dict[str, np.ndarray]]]:
    """name -> (channel expected in the finding, the faulty aligned channels)."""
    def changed(**new):
        out = dict(ch)
        out.update(new)
        return out

    def frozen(v):
        # from 1 s before the turn-in on: the simulated driver steers ahead of it (a J-turn has most
        # of its steer by turn_in_s), so a channel frozen from turn_in_s would miss little
        v = np.array(v, dtype=float)
        start = max(turn_in_s - 1.0, 0.0)
        span = (t >= start) & (t < start + FROZEN_S)
        v[span] = v[np.flatnonzero(span)[0]]
        return v
    stop = np.where(t > 1.0, np.nan, ch["speed"])
    faults = {
        "yaw rate inverted": ("tractor_yaw_rate", changed(tractor_yaw_rate=-ch["tractor_yaw_rate"])),
        "lat accel inverted": ("tractor_lat_accel", changed(tractor_lat_accel=-ch["tractor_lat_accel"])),
        "steer inverted": ("steer", changed(steer=-ch["steer"])),
        "trailer yaw inverted": ("trailer_yaw_rate", changed(trailer_yaw_rate=-ch["trailer_yaw_rate"])),
        "trailer a_y inverted": ("trailer_lat_accel", changed(trailer_lat_accel=-ch["trailer_lat_accel"])),
        "tractor IMU in SAE axes": ("tractor_lat_accel", changed(tractor_yaw_rate=-ch["tractor_yaw_rate"],
                                                                 tractor_lat_accel=-ch["tractor_lat_accel"])),
        "trailer IMU in SAE axes": ("trailer_lat_accel", changed(trailer_yaw_rate=-ch["trailer_yaw_rate"],
                                                                 trailer_lat_accel=-ch["trailer_lat_accel"])),
        "speed km/h as m/s": ("speed", changed(speed=ch["speed"] * 3.6)),
        "wheels km/h as m/s": ("wheel_speed", changed(**{w: ch[w] * 3.6 for w in WHEELS if w in ch})),
        "lat accel g as m/s^2": ("tractor_lat_accel", changed(tractor_lat_accel=ch["tractor_lat_accel"] / 9.80665)),
        "speed stops at 1 s": ("speed", changed(speed=stop)),
        "yaw rate frozen at turn-in": ("tractor_yaw_rate", changed(tractor_yaw_rate=frozen(ch["tractor_yaw_rate"]))),
        "a_y frozen at turn-in": ("tractor_lat_accel", changed(tractor_lat_accel=frozen(ch["tractor_lat_accel"]))),
        "steer frozen at turn-in": ("steer", changed(steer=frozen(ch["steer"]))),
        "wheel 1fl frozen at turn-in": ("wheel_speed_1fl", changed(wheel_speed_1fl=frozen(ch["wheel_speed_1fl"]))),
        "yaw rate 0 throughout": ("tractor_yaw_rate", changed(tractor_yaw_rate=np.zeros_like(ch["tractor_yaw_rate"]))),
        f"INS {OFFSET_S:g} s behind CAN": ("tractor_yaw_rate", changed(**{c: shifted(ch[c], OFFSET_S, rate_hz)
                                                                        for c in INS_CHANNELS if c in ch})),
    }
    return faults


def log_faults(csv: Path) -> dict[str, tuple[str, Path]]:
    """name -> (channel expected, a faulty copy of the CSV log) for the reference checks."""
    import pandas as pd

    df = pd.read_csv(csv)
    rate_hz = 1.0 / float(np.median(np.diff(df["time_s"].to_numpy())))
    out = {}
    kmh = df.copy()
    kmh["ins_vel_lateral_ms"] = kmh["ins_vel_lateral_ms"] * 3.6
    late = df.copy()
    late["ins_vel_lateral_ms"] = shifted(late["ins_vel_lateral_ms"].to_numpy(), OFFSET_S, rate_hz)
    for name, frame, stem in (("lateral speed km/h as m/s", kmh, "kmh"),
                              (f"reference {OFFSET_S:g} s behind", late, "late")):
        path = csv.with_name(f"{csv.stem}_{stem}.csv")
        frame.to_csv(path, index=False, float_format="%.15g")
        out[name] = ("lateral_speed", path)
    return out


def main(argv: list[str] | None = None) -> int:
    from filters import plausibility as P
    from filters.vehicle import load_vehicle
    from formats.importer import import_log
    from plant.export import write_run
    from plant.simulate import simulate
    from sideslip_cli.pipeline import RunOptions, check_data, prepare_setup, process_log

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--realdata", type=Path, default=None,
                        help="folder of the real third-party logs (uahl-revsted/OBD_Sample.csv)")
    parser.add_argument("--only", type=int, default=None, help="the first N manoeuvres only (a quick look)")
    args = parser.parse_args(argv)

    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    work = Path(tempfile.mkdtemp(prefix="sideslip-checks-"))
    options = RunOptions(out_dir=work / "results", plots=False, engine="numpy")
    found: dict[str, list[bool]] = {}
    missed: dict[str, list[str]] = {}
    margins: dict[str, list[float]] = {}
    clean_findings = 0
    started_all = time.perf_counter(), time.process_time()
    chosen = scenarios()[:args.only] if args.only else scenarios()
    for i, sc in enumerate(chosen):
        started = time.perf_counter(), time.process_time()
        run = simulate(sc, vehicle, seed=args.seed + i)
        folder = work / f"log{i:02d}"
        log = write_run(run, folder, "csv", stem=f"log{i:02d}")["log"]
        outcome = process_log(log, options, name=log.stem)
        took = time.perf_counter() - started[0], time.process_time() - started[1]
        clean_findings += len(outcome.findings) + (outcome.status != "done")
        print(f"{sc.name}: {outcome.status}, {len(outcome.findings)} finding(s) on the clean log "
              f"({took[0]:.1f} s wall, {took[1]:.1f} s CPU){'' if outcome.status == 'done' else ': ' + outcome.reason}")
        for m in outcome.findings:
            print(f"    {m}")
        summary = __import__("json").loads((outcome.result_dir / "summary.json").read_text())
        for c in summary["checks"]["checks"]:
            n = c["numbers"]
            if c["name"] == "reference_vs_estimates" and c["status"] != P.STATUS_NOT_APPLICABLE:
                margins.setdefault("reference median slope", []).append(n.get("median_slope", math.nan))
                margins.setdefault("reference median correlation", []).append(n.get("median_correlation", math.nan))
                lags = [v for v in n["lag_s"].values() if v is not None]     # None: no lag inside the search
                if lags:
                    margins.setdefault("reference: smallest |lag| of an observer, s", []).append(min(abs(v) for v in lags))
                    margins.setdefault("reference: spread of the observers' lags, s", []).append(max(lags) - min(lags))
            if c["name"] == "clock_offset" and c["status"] != P.STATUS_NOT_APPLICABLE:
                margins.setdefault("clock |lag| s", []).append(abs(n["lag_s"]))
                margins.setdefault("clock correlation", []).append(n["correlation"])
            if c["name"] == "frozen":
                ranges = [r["partner_range"] for runs in n["runs"].values() for r in runs if r["partner_range"] is not None
                          and not r["partner"] == "tractor_yaw_rate"]
                if ranges:
                    margins.setdefault("frozen: largest partner range of a clean run", []).append(max(ranges))

        setup = prepare_setup(log, options)
        aligned = import_log(log, setup.config, rate_hz=setup.config.rate_hz, wheel_radius_m=setup.vehicle.rolling_radius)
        data = check_data(aligned, setup)
        for name, (channel, channels) in channel_faults(dict(data.channels), data.time_s, sc.turn_in_s,
                                                        data.rate_hz).items():
            bad = P.findings_of(P.pre_estimation_checks(dataclasses.replace(data, channels=channels)))
            hit = any(f.channel == channel for f in bad)
            found.setdefault(name, []).append(hit)
            if not hit:
                missed.setdefault(name, []).append(sc.name)
        for name, (channel, path) in log_faults(log).items():
            bad = process_log(path, options, name=path.stem)
            hit = any(m.startswith(f"{channel} ") for m in bad.findings)
            found.setdefault(name, []).append(hit)
            if not hit:
                missed.setdefault(name, []).append(sc.name)

    if args.realdata is not None:
        real = args.realdata / "uahl-revsted" / "OBD_Sample.csv"
        config = REPO / "tests" / "integration" / "data" / "uahl-revsted" / "sideslip.toml"
        started = time.perf_counter(), time.process_time()
        outcome = process_log(real, dataclasses.replace(options, config_path=config), name="uahl-revsted")
        took = time.perf_counter() - started[0], time.process_time() - started[1]
        clean_findings += len(outcome.findings) + (outcome.status != "done")
        print(f"real car (UAHL OBD_Sample.csv): {outcome.status}, {len(outcome.findings)} finding(s) "
              f"({took[0]:.1f} s wall, {took[1]:.1f} s CPU)")
        for m in outcome.findings:
            print(f"    {m}")
    else:
        print("real car: not run (give --realdata DIR)")

    took = time.perf_counter() - started_all[0], time.process_time() - started_all[1]
    print(f"\nclean logs (baseline), {len(chosen)} simulated{' + the real car' if args.realdata else ''}: "
          f"{clean_findings} finding(s) or failure(s) (must be 0); {took[0]:.0f} s wall, {took[1]:.0f} s CPU")
    for name, values in margins.items():
        v = [x for x in values if math.isfinite(x)]
        print(f"  {name:48s} {len(v)} logs, {min(v):+.3f} ... {max(v):+.3f} (median {float(np.median(v)):+.3f})")
    print("\nfaults made on the same logs: found (naming the right channel) / logs")
    for name, hits in found.items():
        print(f"  {name:28s} {sum(hits)}/{len(hits)}" + (f"   missed: {', '.join(missed[name])}" if name in missed else ""))
    return 0 if clean_findings == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
