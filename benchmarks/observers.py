"""Observer throughput: every observer over a 60 s, 100 Hz manoeuvre, against filterpy's UKF.

Run from the repository root:  python benchmarks/observers.py [--repeats 3] [--filterpy-steps 1500]
(``--q-meaning`` instead runs the experiment that chose the meaning of Q in filters/tuning.toml.)

Prints microseconds per step (median of the repeats; wall clock and process CPU time, the latter
less disturbed by other processes on a shared machine) and the factor over real time for each
observer with each engine (the numpy reference and the compiled kernels of filters/compiled,
side by side), a batch of 64 laukf variants (aggregate real-time factor, wall clock: the compiled
lanes use one thread per core), and filterpy's ``UnscentedKalmanFilter`` running the same
linear-adaptive model (same f, h, Q, R, sigma points) on the same data in the same process, with
the laukf/filterpy ratio. (filterpy's update passes the predicted sigma points through h instead of
drawing new ones from the predicted covariance, as ours does, so the two estimates differ by up to
~0.07 deg of sideslip in the start-up transient.)

Then the same figures for every vehicle layout shipped (examples/vehicles/*.toml and the paper
vehicle examples/vehicle.toml; ``--layouts off`` skips them): each observer's CPU us/step with each
engine over a shorter manoeuvre (``--layout-seconds``, default 20 s) and the batch of 64 laukf
variants (unit 1's yaw inertia varied; compiled only, the numpy batch is in the first table). The
kernels run every layout from the same compiled code; the lanes kernel (one SIMD lane per variant)
is compiled for the paper vehicle's sizes and serves the layouts that have them, the others run
their batches in the per-variant kernels (the "batch kernel" column says which).

Targets (docs/observers.md): laukf >= 20x faster per step than filterpy; every observer < 50 us
per 100 Hz step (>= 200x real time); 64 laukf variants >= 5000x real time in aggregate; for
today's tractor-semitrailer laukf <= 20 us per step on one log.
Not a test: numbers depend on the machine. Needs ``pip install filterpy`` (extra "bench").
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from filters.driver import run_observer, run_observer_batch  # noqa: E402
from filters.layout import MEASUREMENT_CHANNELS, OBSERVERS, State  # noqa: E402
from filters.observers import Observer  # noqa: E402
from filters.truth import lane_change_steer, simulate_truth  # noqa: E402
from filters.tuning import load_tuning  # noqa: E402
from filters.vehicle import load_vehicle  # noqa: E402

RATE_HZ = 100.0
DURATION_S = 60.0


def manoeuvre(vehicle, tuning, duration_s=DURATION_S):
    """60 s: repeated lane changes at 80 km/h, a braking phase to 30 km/h and back, on mu = 0.3
    (a shorter duration: the same profile, time scaled)."""
    t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    f = duration_s / DURATION_S
    u = np.interp(t, np.array([0, 20, 30, 40, 60]) * f, [22.0, 22.0, 8.0, 22.0, 22.0])
    d = sum(lane_change_steer(t, start_s=s0 * f, period_s=4.0, amplitude_rad=0.025) for s0 in range(2, 58, 6))
    slips = np.where(((t > 20 * f) & (t < 30 * f))[:, None], 0.05, 0.0) * np.ones(len(vehicle.axles))
    return simulate_truth(vehicle, t, u, d, extra_states=(0.3, 0.8, 5.0), slips=slips,
                          r_variances=tuning.resolve(vehicle).r, seed=0, oversample=2)


def timed(fn, repeats):
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), out


def filterpy_laukf(vehicle, tuning, truth, steps):
    """filterpy's UKF on the same linear-adaptive model (f, h of filters.discrete, one point at a time)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    obs = Observer("laukf", [vehicle], tuning)
    model, n = obs.model, obs.model.n
    dt = 1.0 / RATE_HZ
    ch = truth.channels
    z = np.stack([ch[c] for c in MEASUREMENT_CHANNELS], axis=1)
    slips = np.zeros((1, 5))

    def fx(x, dt, terms=None, delta=None):
        return model.f(terms, x[None, None, :], delta, slips, dt, 1)[0, 0]

    def hx(x, terms=None, delta=None):
        return model.h(terms, x[None, None, :], delta, slips)[0, 0]

    points = MerweScaledSigmaPoints(n, alpha=tuning.sigma_alpha, beta=tuning.sigma_beta, kappa=tuning.sigma_kappa)
    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=6, dt=dt, hx=hx, fx=fx, points=points)
    ukf.x = obs.x0[0].copy()
    ukf.P = obs.P0[0].copy()
    ukf.Q = tuning.discrete_q(obs.q[0], dt)
    ukf.R = obs.R.copy()
    beta = np.empty(steps)
    terms_prev = delta_prev = None
    for k in range(steps):
        terms = model.terms(np.array([ch["speed"][k]]))
        delta = np.array([ch["steer"][k]])
        if k > 0:
            ukf.predict(dt=dt, terms=terms_prev, delta=delta_prev)
        ukf.update(z[k], terms=terms, delta=delta)
        beta[k] = ukf.x[State.BETA1]
        terms_prev, delta_prev = terms, delta
    return beta


def q_meaning_experiment(vehicle) -> None:
    """Choose Q's meaning (docs/model.md, trap 2): RMS beta error under each reading of Appendix 2's Q.

    Truth: the observer model with Fancher tyres at mu (filters.truth), the paper's four constant
    speed cases (88 km/h J-turn and lane change, mu = 0.8 and 0.2, open-loop steering), noise of
    variance R; each preset at its paper rate (simulation 200 Hz, experiment 100 Hz).
    """
    from dataclasses import replace

    from filters.truth import j_turn_steer

    print("Q meaning: RMS tractor sideslip error, deg (spectral = Q dt per step; per-step = Q per step)")
    print(f"{'preset':10s} {'case':24s} {'spectral kf  laukf laukfe  fukf':>32s} {'per-step kf  laukf laukfe  fukf':>34s}")
    names = ("kf", "laukf", "laukfe", "fukf")
    for preset, rate in (("simulation", 200.0), ("experiment", 100.0)):
        base = load_tuning(preset)
        t = np.arange(0.0, 14.0, 1.0 / rate)
        u = np.full_like(t, 24.4)
        jt = j_turn_steer(t, start_s=2.0, ramp_s=1.0, amplitude_rad=0.018)
        lc = lane_change_steer(t, start_s=2.0, period_s=2.5, amplitude_rad=0.03)
        for label, d, mu in (("J-turn mu=0.8", jt, 0.8), ("J-turn mu=0.2", jt, 0.2),
                             ("lane change mu=0.8", lc, 0.8), ("lane change mu=0.2", lc, 0.2)):
            truth = simulate_truth(vehicle, t, u, d, extra_states=(mu, 0.8, 5.0), r_variances=base.r, seed=4, oversample=2)
            cells = []
            for meaning in ("spectral_density", "per_step"):
                tuning = replace(base, q_meaning=meaning)
                for name in names:
                    run = run_observer(name, vehicle, tuning, t, truth.channels)
                    cells.append(np.sqrt(np.mean(np.degrees(run.beta1_rad - truth.states[:, State.BETA1]) ** 2)))
            print(f"{preset:10s} {label:24s} " + " ".join(f"{c:6.3f}" for c in cells[:4]) + "   "
                  + " ".join(f"{c:6.3f}" for c in cells[4:]), flush=True)


def layout_table(tuning, engines, repeats, seconds, batch) -> None:
    """us/step (CPU, median) of every observer on every shipped layout, and 64 laukf variants."""
    from filters.compiled.engine import fits_lanes

    paths = sorted((ROOT / "examples" / "vehicles").glob("*.toml")) + [ROOT / "examples" / "vehicle.toml"]
    print(f"\nevery layout: {seconds:.0f} s manoeuvre at {RATE_HZ:.0f} Hz, CPU us/step, median of {repeats}; "
          f"{batch} laukf variants (compiled) x real time per wall second and per cpu-second")
    head = " ".join(f"{n + ' ' + e[:2]:>9s}" for n in OBSERVERS for e in engines)
    print(f"{'layout':20s} {'states':>6s} {head} {'batch kernel':>12s} {'batch x rt wall':>15s} {'x rt cpu':>9s}")
    for path in paths:
        vehicle = load_vehicle(path)
        try:
            truth = manoeuvre(vehicle, tuning, seconds)
        except Exception as exc:  # noqa: BLE001 - a layout the truth simulation does not take yet
            print(f"{path.stem:20s} no truth simulation for this layout ({type(exc).__name__}: {exc})")
            continue
        N = truth.time_s.size
        cells = []
        for name in OBSERVERS:
            for engine in engines:
                if name == "fukf" and vehicle.tyre is None:
                    cells.append(f"{'-':>9s}")
                    continue
                run = lambda: run_observer(name, vehicle, tuning, truth.time_s, truth.channels, engine=engine)
                if engine == "compiled":
                    run_observer(name, vehicle, tuning, truth.time_s[:50],
                                 {k: v[:50] for k, v in truth.channels.items()}, engine="compiled")
                _, cpu, _ = timed(run, repeats)
                cells.append(f"{cpu / N * 1e6:9.1f}")
        variants = [vehicle.with_changes(**{"unit1.yaw_inertia": vehicle.units[0].yaw_inertia * f})
                    for f in np.linspace(0.6, 1.4, batch)]
        lanes = fits_lanes(Observer("laukf", variants, tuning))
        wall, cpu, _ = timed(lambda: run_observer_batch("laukf", variants, tuning, truth.time_s, truth.channels,
                                                        engine="compiled"), max(1, repeats - 1))
        print(f"{path.stem:20s} {len(vehicle.layout.state_names):6d} {' '.join(cells)} "
              f"{'lanes' if lanes else 'per variant':>12s} {batch * seconds / wall:15.0f} {batch * seconds / cpu:9.0f}",
              flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--q-meaning", action="store_true", help="run the Q-meaning experiment instead of the timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--filterpy-steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--engine", choices=("both", "numpy", "compiled"), default="both",
                    help="numpy reference, compiled kernels (filters/compiled), or both side by side")
    ap.add_argument("--layouts", choices=("on", "off"), default="on", help="the table for every shipped layout")
    ap.add_argument("--layout-seconds", type=float, default=20.0, help="the manoeuvre's length in that table")
    args = ap.parse_args(argv)

    vehicle = load_vehicle(ROOT / "examples" / "vehicle.toml")
    if args.q_meaning:
        q_meaning_experiment(vehicle)
        return 0
    tuning = load_tuning("experiment")
    truth = manoeuvre(vehicle, tuning)
    N = truth.time_s.size
    engines = ("numpy", "compiled") if args.engine == "both" else (args.engine,)
    if "compiled" in engines:
        # compile (or load the cached kernels) outside the timing
        for name in OBSERVERS:
            run_observer(name, vehicle, tuning, truth.time_s[:50], {k: v[:50] for k, v in truth.channels.items()},
                         engine="compiled")
        run_observer_batch("laukf", [vehicle] * 8, tuning, truth.time_s[:50],
                           {k: v[:50] for k, v in truth.channels.items()}, engine="compiled")    # the lanes kernel
    print(f"manoeuvre: {DURATION_S:.0f} s at {RATE_HZ:.0f} Hz = {N} steps; median of {args.repeats} repeats")
    print(f"{'observer':10s} {'engine':9s} {'us/step wall':>13s} {'us/step cpu':>12s} {'x real time':>12s}"
          f" {'rms beta err deg':>17s}")
    per_step = {}
    for name in OBSERVERS:
        for engine in engines:
            wall, cpu, run = timed(lambda: run_observer(name, vehicle, tuning, truth.time_s, truth.channels,
                                                        engine=engine), args.repeats)
            err = np.degrees(run.beta1_rad - truth.states[:, State.BETA1])
            per_step[name, engine] = cpu / N
            print(f"{name:10s} {engine:9s} {wall / N * 1e6:13.1f} {cpu / N * 1e6:12.1f} {DURATION_S / cpu:12.0f}"
                  f" {np.sqrt(np.mean(err**2)):17.3f}", flush=True)
        if len(engines) == 2:
            print(f"{'':10s} compiled is {per_step[name, 'numpy'] / per_step[name, 'compiled']:.1f}x the numpy reference")

    variants = [vehicle.with_changes(**{"trailer.yaw_inertia": vehicle.trailer.yaw_inertia * f})
                for f in np.linspace(0.4, 1.6, args.batch)]
    reps = max(1, args.repeats - 1)
    for engine in engines:
        # wall time: the compiled lanes run one chunk of variants per core
        wall, cpu, _ = timed(lambda: run_observer_batch("laukf", variants, tuning, truth.time_s, truth.channels,
                                                        engine=engine), reps)
        print(f"batch of {args.batch} laukf variants ({engine}): {wall:.2f} s wall ({cpu:.2f} s cpu) for"
              f" {args.batch} x {DURATION_S:.0f} s = {args.batch * DURATION_S / wall:.0f}x real time in aggregate"
              f" (wall), {args.batch * DURATION_S / cpu:.0f}x per cpu-second", flush=True)

    try:
        import filterpy  # noqa: F401
    except ImportError:
        print("filterpy not installed: pip install filterpy (the 'bench' extra) for the comparison")
        filterpy = None
    if filterpy is not None:
        filterpy_table(vehicle, tuning, truth, args, engines, per_step, N)
    if args.layouts == "on" and "compiled" in engines:
        layout_table(tuning, engines, args.repeats, args.layout_seconds, args.batch)
    return 0


def filterpy_table(vehicle, tuning, truth, args, engines, per_step, N) -> None:
    """filterpy's UKF on the same model and data, and laukf's factor over it."""
    steps = min(args.filterpy_steps, N)
    wall, cpu, beta = timed(lambda: filterpy_laukf(vehicle, tuning, truth, steps), args.repeats)
    ours = run_observer("laukf", vehicle, tuning, truth.time_s[:steps], {k: v[:steps] for k, v in truth.channels.items()})
    agree = np.max(np.abs(np.degrees(beta - ours.beta1_rad)))
    fp = cpu / steps
    print(f"{'filterpy':10s} {'python':9s} {wall / steps * 1e6:13.1f} {fp * 1e6:12.1f} {1.0 / RATE_HZ / fp:12.0f}"
          f"   (first {steps} steps; max |beta - laukf| = {agree:.2e} deg)")
    for engine in engines:
        print(f"laukf ({engine}) is {fp / per_step['laukf', engine]:.1f}x faster per step than filterpy's"
              f" UnscentedKalmanFilter")


if __name__ == "__main__":
    raise SystemExit(main())
