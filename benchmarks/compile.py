"""First compiled run: the CPU numba spends compiling each kernel entry point, and loading it again.

    python benchmarks/compile.py [--only run_kf,lanes] [--repeats 1] [--baseline-ref REF] [--profile DIR]

Each entry point of ``filters.compiled`` (kernels.run_kf, run_ekf, run_ukf and lanes.lane_ukf_block;
a revision before the eigenvalue cap became a run-time switch also has run_ukf_capped) is compiled
in a fresh process with a fresh, empty ``NUMBA_CACHE_DIR`` of its own, by the observers that use
it, on the paper vehicle (examples/vehicle.toml) and a 3 s log:

- run_kf: kf; run_ekf: laekf; run_ukf: laukf then fukf (the same entry point, another law);
  laukfe: run_ukf with the cap switched on at run time (run_ukf_capped in older revisions);
  lanes: ``run_observer_batch("laukf", 8 variants)``, the lanes kernel (B >= 8).

Per entry point it prints the process CPU of numba's compiles (a ``numba:compile`` event listener,
outermost compiles only), the CPU and wall time of the whole first call (compile + run), how many
functions numba compiled, then the same first call in a second fresh process with the cache now
filled (loading the kernels from numba's cache: what every later run pays; it must compile nothing).

``--baseline-ref REF`` also runs the same measurement, in the same run and alternately, on the
source of git revision REF of this repository (``git archive``; e.g. ``main``) and prints the ratio.
``--profile DIR`` writes a cProfile of each cold compile to DIR. Not a test: CPU times depend on the
machine and its load (several processes compiling at once slow each other's memory-bound LLVM work).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# entry point -> (observer, batch size) calls, in order, of its first run
TARGETS = {
    "run_kf": (("kf", 1),),
    "run_ekf": (("laekf", 1),),
    "run_ukf": (("laukf", 1), ("fukf", 1)),
    "laukfe": (("laukfe", 1),),
    "lanes": (("laukf", 8),),
}
LOG_SECONDS = 3.0


def child(target: str, profile: str | None) -> dict:
    """Runs in the measured process (its source tree first on sys.path): the target's calls, timed."""
    import numpy as np
    from numba.core import event

    from filters.driver import run_observer_batch
    from filters.truth import lane_change_steer, simulate_truth
    from filters.tuning import load_tuning
    from filters.vehicle import load_vehicle

    class Listener(event.Listener):
        """CPU of the outermost numba compiles and the count of every compile."""

        def __init__(self):
            self.depth, self.cpu, self.count, self.names = 0, 0.0, 0, set()

        def on_start(self, ev):
            if self.depth == 0:
                self.t0 = time.process_time()
            self.depth += 1
            self.count += 1
            self.names.add(ev.data["dispatcher"].py_func.__qualname__)

        def on_end(self, ev):
            self.depth -= 1
            if self.depth == 0:
                self.cpu += time.process_time() - self.t0

    vehicle = load_vehicle(Path.cwd() / "examples" / "vehicle.toml")
    tuning = load_tuning("experiment")
    t = np.arange(0.0, LOG_SECONDS, 0.01)
    truth = simulate_truth(vehicle, t, np.full(t.size, 20.0), lane_change_steer(t, start_s=0.5, period_s=2.0,
                                                                               amplitude_rad=0.02),
                           extra_states=(0.5, 0.8, 5.0), r_variances=tuning.resolve(vehicle).r, seed=1)
    import filters.compiled.kernels  # noqa: F401 - the import (numba, the laws) is not the compile
    listener = Listener()
    event.register("numba:compile", listener)
    rows = []
    prof = None
    if profile:
        import cProfile
        prof = cProfile.Profile()
        prof.enable()
    for name, B in TARGETS[target]:
        variants = [vehicle.with_changes(**{"trailer.yaw_inertia": vehicle.trailer.yaw_inertia * f})
                    for f in np.linspace(0.8, 1.2, B)]
        listener.cpu, listener.count = 0.0, 0
        w0, c0 = time.perf_counter(), time.process_time()
        runs = run_observer_batch(name, variants, tuning, t, truth.channels, engine="compiled")
        engine = str(runs[0].diagnostics.get("engine"))
        if not engine.startswith("numba") or "numpy" in engine:  # the kernels failed: the numpy code ran
            raise RuntimeError(f"{name}: engine {runs[0].diagnostics.get('engine')!r}")
        rows.append({"observer": name, "B": B, "compile_cpu": listener.cpu, "compiles": listener.count,
                     "cpu": time.process_time() - c0, "wall": time.perf_counter() - w0,
                     "engine": runs[0].diagnostics.get("engine")})
    if prof is not None:
        prof.disable()
        prof.dump_stats(profile)
    return {"rows": rows, "functions": sorted(listener.names)}


def measure(source: Path, target: str, cache: Path, profile: str | None = None) -> dict:
    """One child process on ``source`` with NUMBA_CACHE_DIR=cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(source))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", target]
    if profile:
        cmd += ["--child-profile", profile]
    out = subprocess.run(cmd, cwd=source, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def cold_and_warm(source: Path, target: str, profile: str | None) -> tuple[dict, dict]:
    cache = Path(tempfile.mkdtemp(prefix="nb-compile-bench-"))
    try:
        cold = measure(source, target, cache, profile)
        warm = measure(source, target, cache)
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    return cold, warm


def summary(cold: dict, warm: dict) -> dict:
    total = lambda d, key: sum(r[key] for r in d["rows"])
    return {"compile_cpu": total(cold, "compile_cpu"), "cpu": total(cold, "cpu"), "wall": total(cold, "wall"),
            "compiles": total(cold, "compiles"), "warm_cpu": total(warm, "cpu"), "warm_wall": total(warm, "wall"),
            "warm_compiles": total(warm, "compiles"), "per_call": [(r["observer"], r["B"], r["compile_cpu"]) for r in cold["rows"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(TARGETS), help="comma-separated entry points: " + ", ".join(TARGETS))
    ap.add_argument("--repeats", type=int, default=1, help="cold/warm pairs per entry point (medians)")
    ap.add_argument("--baseline-ref", default=None, help="git revision to compare with, measured alternately")
    ap.add_argument("--profile", default=None, help="folder for a cProfile of each cold compile")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-profile", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.child_profile)))
        return 0

    targets = [t for t in args.only.split(",") if t]
    sources = {"this tree": ROOT}
    tmp = None
    if args.baseline_ref:
        tmp = Path(tempfile.mkdtemp(prefix="compile-baseline-"))
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline_ref], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        sources = {f"baseline {args.baseline_ref}": tmp, "this tree": ROOT}
    print(f"first compiled run on examples/vehicle.toml, {LOG_SECONDS:.0f} s log; fresh NUMBA_CACHE_DIR per entry "
          f"point; CPU = process time; median of {args.repeats}")
    print(f"{'entry point':14s} {'source':18s} {'compile cpu s':>13s} {'1st call cpu s':>14s} {'wall s':>7s} "
          f"{'compiles':>8s} {'cached call cpu s':>17s} {'recompiles':>10s}  per call")
    results = {}
    try:
        for target in targets:
            runs = {label: [] for label in sources}
            for rep in range(args.repeats):
                for label, source in sources.items():
                    prof = None
                    if args.profile:
                        Path(args.profile).mkdir(parents=True, exist_ok=True)
                        prof = str(Path(args.profile, f"{target}-{label.replace(' ', '_')}-{rep}.prof").resolve())
                    runs[label].append(summary(*cold_and_warm(source, target, prof)))
            for label, rs in runs.items():
                med = {k: statistics.median(r[k] for r in rs) for k in ("compile_cpu", "cpu", "wall", "compiles",
                                                                           "warm_cpu", "warm_compiles")}
                results[target, label] = med
                calls = ", ".join(f"{o}{'' if B == 1 else f' x{B}'} {c:.1f}" for o, B, c in rs[-1]["per_call"])
                print(f"{target:14s} {label:18s} {med['compile_cpu']:13.1f} {med['cpu']:14.1f} {med['wall']:7.1f} "
                      f"{med['compiles']:8.0f} {med['warm_cpu']:17.2f} {med['warm_compiles']:10.0f}  {calls}",
                      flush=True)
            if args.baseline_ref:
                base = results[target, f"baseline {args.baseline_ref}"]["compile_cpu"]
                print(f"{'':14s} compile cpu, this tree / baseline: {results[target, 'this tree']['compile_cpu'] / base:.2f}")
        for label in sources:
            total = sum(results[t, label]["compile_cpu"] for t in targets)
            print(f"{'total':14s} {label:18s} {total:13.1f}")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
