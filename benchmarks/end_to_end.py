"""End to end: the stages of one warm `sideslip-cli run` on a 60 s log, and whole batches.

    python benchmarks/end_to_end.py [--repeats 5] [--duration 60] [--batch-logs 40]
                                    [--batch-duration 20] [--batch-repeats 1] [--workdir DIR]
                                    [--skip-run] [--skip-batch] [--batch-jobs 1,2] [--batch-plots-only]

What users wait for: the command from the shell prompt to its last line, with warm caches (the
observer kernels compiled, the DBC cache made: one untimed run first). Each timed run is a fresh
interpreter, so start-up and imports count every time, as they do for a user.

One `run` (a simulated 60 s J-turn at 88 km/h, all five observers, plots) is split into stages by
timers wrapped around the pipeline's functions in the child process:

  start-up/imports  interpreter start, click and the pipeline's imports (pandas, numpy), options
  setup             config, vehicle and tuning, SHA-256 of every input
  decode            the log reader: CAN database (cached parse or cantools), frames, signals
  align             units, signs and the 100 Hz grid
  observer set-up   slips, reference, noise, result columns, the choice of engine
  observer imports  scipy, numba and filters.driver (wherever the run first imports them)
  observers         the five observers, incl. loading the cached kernels
  plots             plots.pdf: matplotlib's import, figures, PDF
  writing           timeseries.csv, rms.csv, summary.json, the atomic rename

Each stage's time excludes the stages nested in it. Wall and CPU (user + system of the child) are
medians over the repeats. Baselines measured in the same run: `--no-plots`, and the plots drawn
at full resolution (every sample, no display decimation: the plotting path before it).

Batches: 40 simulated 20 s logs (benchmarks/batch.py makes them) through `sideslip-cli batch
--force` with --jobs 1 and 2, with plots, and --no-plots as the baseline; plus `sideslip-cli
report` alone (report.pdf and the tables, which every batch ends with).

Targets (issue "The front door"): 60 s log <= 3 s end to end (>= 20x real time), batch of
40 x 20 s with plots on --jobs 2 <= 30 s. The machine may be shared: read wall against CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

STAGES = ("start-up/imports", "setup", "decode", "align", "observer set-up", "observer imports", "observers",
          "plots", "writing")


# --------------------------------------------------------------------------------------------
# the child: one `run` with stage timers
class _Timers:
    """Self time per stage: a stage nested in another is not counted in the outer one."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self._stack: list[list[float]] = []   # [wall start, cpu start, nested wall, nested cpu]

    def wrap(self, stage: str, func):
        timers = self

        def timed(*args, **kwargs):
            timers._stack.append([time.perf_counter(), time.process_time(), 0.0, 0.0])
            try:
                return func(*args, **kwargs)
            finally:
                w0, c0, nested_w, nested_c = timers._stack.pop()
                w, c = time.perf_counter() - w0, time.process_time() - c0
                timers.wall[stage] = timers.wall.get(stage, 0.0) + w - nested_w
                timers.cpu[stage] = timers.cpu.get(stage, 0.0) + c - nested_c
                if timers._stack:
                    timers._stack[-1][2] += w
                    timers._stack[-1][3] += c
        return timed


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """When module ``name`` is imported (wherever that happens), time its import as ``stage`` and,
    when ``attr`` is not None, wrap its function ``attr`` as ``call_stage``: the import stays
    where the code does it."""

    def __init__(self, timers: _Timers, targets: dict[str, tuple[str, str | None, str | None]]) -> None:
        self.timers, self.targets = timers, targets

    def find_spec(self, name, path, target=None):
        if name not in self.targets:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        stage, call_stage, attr = self.targets[name]
        loader, timers = spec.loader, self.timers

        class Loader(importlib.abc.Loader):
            def create_module(self, spec):
                return loader.create_module(spec)

            def exec_module(self, module):
                timers.wrap(stage, loader.exec_module)(module)
                if attr is not None:
                    setattr(module, attr, timers.wrap(call_stage, getattr(module, attr)))

        spec.loader = Loader()
        return spec


def child(argv: list[str]) -> int:
    """Run `sideslip-cli run ARGV...` in this process with stage timers; print the stages as JSON."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    sys.path.insert(0, str(REPO))
    timers = _Timers()
    full_plots = "--full-resolution-plots" in argv
    argv = [a for a in argv if a != "--full-resolution-plots"]
    sys.meta_path.insert(0, _PatchOnImport(timers, {
        "reports.plots": ("plots", "plots", "write_log_plots"),
        "filters.driver": ("observer imports", "observers", "run_observer"),
        "scipy": ("observer imports", None, None), "scipy.linalg": ("observer imports", None, None),
        "numba": ("observer imports", None, None)}))

    import click

    import formats.importer as importer
    import reports.log_results as log_results
    import sideslip_cli.pipeline as pipeline
    from sideslip_cli.cli import main

    importer._READERS = {kind: (timers.wrap("decode", reader), what)
                         for kind, (reader, what) in importer._READERS.items()}
    importer.import_log = timers.wrap("align", importer.import_log)
    pipeline.prepare_setup = timers.wrap("setup", pipeline.prepare_setup)
    pipeline.estimate = timers.wrap("observer set-up", pipeline.estimate)
    pipeline.engine_for_log = timers.wrap("observer set-up", pipeline.engine_for_log)
    log_results.write_log_results = timers.wrap("writing", log_results.write_log_results)
    if full_plots:
        _full_resolution_plots()
    try:
        main.main(["-q", "run", *argv], standalone_mode=False)
    except click.exceptions.Exit:
        pass
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise
    total_w, total_c = time.perf_counter() - wall0, time.process_time() - cpu0
    print(json.dumps({"wall": timers.wall, "cpu": timers.cpu, "total_wall": total_w, "total_cpu": total_c}))
    return 0


def _full_resolution_plots() -> None:
    """The previous plotting path: every sample drawn (no decimation for display)."""
    import reports.plots as plots

    if hasattr(plots, "DISPLAY_BUCKETS"):
        plots.DISPLAY_BUCKETS = None


# --------------------------------------------------------------------------------------------
# the parent
def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_command(cmd: list[str]) -> tuple[float, float, str]:
    """(wall s, CPU s of the child and its children, stdout) of one command."""
    cpu0, wall0 = _children_cpu(), time.perf_counter()
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # an installed package has its byte code compiled (pip does it); a source tree run with
    # PYTHONDONTWRITEBYTECODE would compile every project module at every start instead
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env)
    wall, cpu = time.perf_counter() - wall0, _children_cpu() - cpu0
    if done.returncode != 0:
        print(done.stdout[-3000:], done.stderr[-3000:])
        raise SystemExit(f"{' '.join(cmd[:6])} ... failed with exit status {done.returncode}")
    return wall, cpu, done.stdout


def staged_run(log: Path, out: Path, extra: list[str]) -> dict[str, tuple[float, float]]:
    """One `run` in a fresh interpreter: stage -> (wall s, CPU s), with "total" end to end."""
    wall, cpu, stdout = timed_command([sys.executable, str(Path(__file__).resolve()), "--child", str(log),
                                       "--out", str(out), *extra])
    report = json.loads(stdout.strip().splitlines()[-1])
    stages = {s: (report["wall"].get(s, 0.0), report["cpu"].get(s, 0.0)) for s in STAGES[1:]}
    measured_w = sum(w for w, _ in stages.values())
    measured_c = sum(c for _, c in stages.values())
    stages = {"start-up/imports": (wall - measured_w, cpu - measured_c), **stages}
    stages["total"] = (wall, cpu)
    return stages


def make_run_log(work: Path, duration_s: float) -> Path:
    """A simulated J-turn at 88 km/h of ``duration_s`` as a BLF log with its DBC and configs."""
    folder = work / f"jturn-{duration_s:g}s"
    logs = sorted(folder.glob("*.blf")) if folder.is_dir() else []
    if logs:
        return logs[0]
    sys.path.insert(0, str(REPO))
    from filters.vehicle import load_vehicle
    from plant.export import write_run
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate

    vehicle = load_vehicle(REPO / "examples" / "vehicle.toml")
    scenario = scenario_from_options("j_turn", duration_s=duration_s)
    started = time.perf_counter()
    run = simulate(scenario, vehicle, seed=1)
    print(f"simulated a {duration_s:g} s J-turn in {time.perf_counter() - started:.1f} s")
    return write_run(run, folder, "blf")["log"]


def make_batch_logs(work: Path, n_logs: int, duration_s: float) -> Path:
    folder = work / f"batch-{n_logs}x{duration_s:g}s"
    if folder.is_dir() and len(list(folder.glob("*.blf"))) >= n_logs:
        return folder
    spec = importlib.util.spec_from_file_location("_batch_bench", REPO / "benchmarks" / "batch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    folder.mkdir(parents=True, exist_ok=True)
    module.make_logs(folder, n_logs, duration_s)
    return folder


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def print_stage_table(results: dict[str, list[dict[str, tuple[float, float]]]], duration_s: float) -> None:
    names = list(results)
    print(f"\nstages of one `run`, {duration_s:g} s log, medians (wall s / CPU s):")
    print(f"  {'stage':<18}" + "".join(f"{n:>26}" for n in names))
    for stage in (*STAGES, "total"):
        cells = []
        for n in names:
            w = _median([r[stage][0] for r in results[n]])
            c = _median([r[stage][1] for r in results[n]])
            cells.append(f"{w:>12.2f} / {c:<11.2f}")
        print(f"  {stage:<18}" + "".join(f"{c:>26}" for c in cells))
    print(f"  {'x real time (wall)':<18}" + "".join(
        f"{duration_s / _median([r['total'][0] for r in results[n]]):>12.1f}{'':14}" for n in names))
    print(f"  {'x real time (CPU)':<18}" + "".join(
        f"{duration_s / _median([r['total'][1] for r in results[n]]):>12.1f}{'':14}" for n in names))


def warm_up(log: Path, out: Path) -> None:
    """One untimed run on ``--engine compiled``: builds the observer kernels into numba's cache and
    the DBC cache. (On the default "auto" a short log whose kernels are not cached yet runs on numpy
    and builds nothing.) The timed runs are on the default engine, which then loads the kernels."""
    timed_command([sys.executable, "-m", "sideslip_cli", "-q", "run", str(log), "--out", str(out),
                   "--engine", "compiled"])


def bench_run(work: Path, duration_s: float, repeats: int) -> None:
    log = make_run_log(work, duration_s)
    configs = {"run": [], "run --no-plots": ["--no-plots"],
               "run, full-res plots": ["--full-resolution-plots"]}
    out = work / "run-out"
    warm_up(log, out)
    results: dict[str, list] = {name: [] for name in configs}
    for _ in range(repeats):                       # interleaved, so that load drifts hit every configuration
        for name, extra in configs.items():
            results[name].append(staged_run(log, out, extra))
    print_stage_table(results, duration_s)
    total = _median([r["total"][0] for r in results["run"]])
    print(f"target: {duration_s:g} s log with plots <= 3 s end to end: {total:.2f} s wall "
          f"({'met' if total <= 3.0 else 'not met'} on this run; CPU "
          f"{_median([r['total'][1] for r in results['run']]):.2f} s)")


def bench_batch(work: Path, n_logs: int, duration_s: float, repeats: int, jobs_list=(1, 2),
                plots_list=(True, False)) -> None:
    folder = make_batch_logs(work, n_logs, duration_s)
    warm_up(sorted(folder.glob("*.blf"))[0], work / "batch-warm-up")
    print(f"\nbatch of {n_logs} x {duration_s:g} s logs, `sideslip-cli batch --force`, medians of {repeats}:")
    print(f"  {'configuration':<28}{'wall s':>9}{'CPU s':>9}{'logs/min':>10}")
    walls: dict[str, float] = {}
    for jobs in jobs_list:
        for plots in plots_list:
            name = f"--jobs {jobs}" + ("" if plots else " --no-plots")
            runs = []
            for r in range(repeats):
                out = work / f"batch-out-j{jobs}-{'plots' if plots else 'noplots'}"
                cmd = [sys.executable, "-m", "sideslip_cli", "-q", "batch", str(folder), "--out", str(out),
                       "--jobs", str(jobs), "--force"] + ([] if plots else ["--no-plots"])
                runs.append(timed_command(cmd)[:2])
            wall, cpu = _median([w for w, _ in runs]), _median([c for _, c in runs])
            walls[name] = wall
            print(f"  {name:<28}{wall:>9.1f}{cpu:>9.1f}{n_logs / wall * 60:>10.1f}")
    done = [work / f"batch-out-j{j}-plots" for j in jobs_list] if True in plots_list else []
    report_runs = [timed_command([sys.executable, "-m", "sideslip_cli", "-q", "report",
                                  str(done[-1])])[:2] for _ in range(repeats)] if done else []
    print(f"  {'report alone (report.pdf)':<28}{_median([w for w, _ in report_runs]):>9.1f}"
          f"{_median([c for _, c in report_runs]):>9.1f}")
    if "--jobs 1" in walls and "--jobs 2" in walls:
        print(f"  speed-up 1 -> 2 jobs with plots: {walls['--jobs 1'] / walls['--jobs 2']:.2f}x")
    if "--jobs 2" in walls:
        print(f"  target --jobs 2 with plots <= 30 s: {walls['--jobs 2']:.1f} s")


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        return child(sys.argv[2:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs of each `run` configuration")
    parser.add_argument("--duration", type=float, default=60.0, help="length of the `run` log, s")
    parser.add_argument("--batch-logs", type=int, default=40)
    parser.add_argument("--batch-duration", type=float, default=20.0)
    parser.add_argument("--batch-repeats", type=int, default=1)
    parser.add_argument("--workdir", type=Path, default=None, help="keeps the simulated logs between runs")
    parser.add_argument("--skip-run", action="store_true")
    parser.add_argument("--skip-batch", action="store_true")
    parser.add_argument("--batch-jobs", default="1,2", help="comma-separated --jobs values to time, e.g. 2")
    parser.add_argument("--batch-plots-only", action="store_true", help="leave out the --no-plots batches")
    args = parser.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="sideslip-e2e-"))
    work.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    print(f"{os.cpu_count()} cores, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; work folder {work}")
    if not args.skip_run:
        bench_run(work, args.duration, args.repeats)
    if not args.skip_batch:
        bench_batch(work, args.batch_logs, args.batch_duration, args.batch_repeats,
                    tuple(int(j) for j in args.batch_jobs.split(",")),
                    (True,) if args.batch_plots_only else (True, False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
