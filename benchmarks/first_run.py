"""The first run after a fresh install: the README's first command, cold (no compiled kernels) and warm.

    python benchmarks/first_run.py [--repeats 3] [--plots both|on|off] [--baseline-ref REF] [--keep DIR]

Builds a wheel of this source tree, installs it (``pip install --no-deps``) into a fresh venv
whose dependencies come from the interpreter running this script (a ``.pth`` file in the venv
names that interpreter's site-packages: nothing is downloaded, and the venv holds only the wheel),
copies ``examples/`` into an empty folder and times, from there, the README's first command

    sideslip-cli run examples/blf-lane-change/*.blf examples/mcap-j-turn/*.mcap examples/asc-braking-corner/*.asc

- cold: every numba cache the run could use emptied first (NUMBA_CACHE_DIR unset, the compiled
  files under the installed packages' __pycache__ deleted), i.e. the very first run;
- warm: the same command again (kernels loaded from numba's cache);
- baseline, same run: ``--engine numpy`` (no kernels at all), and with ``--baseline-ref REF`` the
  same cold/warm runs of a wheel built from git revision REF of this repository (e.g. the kernels
  as they were).

With and without ``--no-plots`` (``--plots both``, the default). Prints wall clock and the CPU time
of the command's processes (user + system, children included: a background compile counts), the
median of ``--repeats`` runs each. Not a test: the figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import glob
import os
import resource
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README_LOGS = ("examples/blf-lane-change/*.blf", "examples/mcap-j-turn/*.mcap", "examples/asc-braking-corner/*.asc")
PACKAGES = ("filters", "formats", "plant", "reports", "sideslip_cli")
NUMBA_CACHE_SUFFIXES = (".nbi", ".nbc")


def build_wheel(source: Path, out: Path) -> Path:
    """A wheel of ``source`` (pip wheel, no dependencies, no build isolation: setuptools is here)."""
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(out), str(source)], check=True)
    return next(out.glob("sideslip_cli-*.whl"))


def make_venv(folder: Path, wheel: Path) -> Path:
    """A fresh venv with the wheel installed; its dependencies are this interpreter's site-packages."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    python = folder / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_first_run_deps.pth").write_text("\n".join(sorted(ours)) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
                    str(wheel)], check=True)
    return folder / "bin" / "sideslip-cli"


def installed_root(venv: Path) -> Path:
    python = venv / "bin" / "python"
    out = subprocess.run([str(python), "-c", "import filters, pathlib; print(pathlib.Path(filters.__file__).parent.parent)"],
                         check=True, capture_output=True, text=True, cwd=tempfile.gettempdir()).stdout.strip()
    return Path(out)


def empty_numba_caches(site: Path) -> int:
    """Delete numba's cache files under the installed packages; returns how many."""
    removed = 0
    for package in PACKAGES:
        for path in (site / package).rglob("*"):
            if path.suffix in NUMBA_CACHE_SUFFIXES and path.parent.name == "__pycache__":
                path.unlink()
                removed += 1
    return removed


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_command(cli: Path, workdir: Path, extra: list[str]) -> tuple[float, float, str]:
    """(wall s, CPU s, stderr) of the README's command run in ``workdir``."""
    shutil.rmtree(workdir / "sideslip-out", ignore_errors=True)
    logs = [p for pattern in README_LOGS for p in sorted(glob.glob(str(workdir / pattern)))]
    logs = [os.path.relpath(p, workdir) for p in logs]
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    cpu0, wall0 = children_cpu(), time.perf_counter()
    done = subprocess.run([str(cli), "run", *logs, *extra], cwd=workdir, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - wall0, children_cpu() - cpu0
    if done.returncode != 0:
        raise SystemExit(f"the command failed ({done.returncode}):\n{done.stderr}")
    return wall, cpu, done.stderr


def measure(label: str, cli: Path, site: Path, workdir: Path, plots: list[bool], repeats: int,
            engines: list[str]) -> list[tuple[str, float, float]]:
    rows = []
    notes: set[str] = set()
    for with_plots in plots:
        flags = [] if with_plots else ["--no-plots"]
        tag = "plots" if with_plots else "no plots"
        for engine in engines:
            eflags = [] if engine == "auto" else ["--engine", engine]
            cold, warm = [], []
            for _ in range(repeats):
                empty_numba_caches(site)
                w, c, err = timed_command(cli, workdir, flags + eflags)
                cold.append((w, c))
                notes.update(line for line in err.splitlines() if line.startswith("note:"))
                warm.append(timed_command(cli, workdir, flags + eflags)[:2])
            name = f"{label}, {tag}" + ("" if engine == "auto" else f", --engine {engine}")
            for kind, runs in (("cold", cold), ("warm", warm)):
                wall = statistics.median(r[0] for r in runs)
                cpu = statistics.median(r[1] for r in runs)
                rows.append((f"{name}: {kind}", wall, cpu))
                print(f"  {name + ': ' + kind:<52} wall {wall:7.1f} s   CPU {cpu:7.1f} s   "
                      f"(wall of each: {', '.join(f'{r[0]:.1f}' for r in runs)})", flush=True)
    for note in sorted(notes):
        print(f"  stderr of a cold run: {note}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--plots", choices=("both", "on", "off"), default="both")
    parser.add_argument("--baseline-ref", help="also time a wheel of this git revision (cold and warm)")
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    args = parser.parse_args()
    plots = {"both": [False, True], "on": [True], "off": [False]}[args.plots]
    root = args.keep or Path(tempfile.mkdtemp(prefix="first-run-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        print(f"cores: {os.cpu_count()}, load average: {', '.join(f'{v:.1f}' for v in os.getloadavg())} "
              f"(a shared machine inflates wall time; CPU time is the steadier figure)")
        sources = [("this tree", REPO)]
        if args.baseline_ref:
            base = root / "baseline-src"
            shutil.rmtree(base, ignore_errors=True)
            base.mkdir()
            archive = subprocess.run(["git", "-C", str(REPO), "archive", args.baseline_ref], check=True,
                                     capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
            sources.append((f"baseline {args.baseline_ref}", base))
        for label, source in sources:
            slug = "base" if label.startswith("baseline") else "this"
            wheel = build_wheel(source, root / f"wheel-{slug}")
            venv = root / f"venv-{slug}"
            shutil.rmtree(venv, ignore_errors=True)
            cli = make_venv(venv, wheel)
            site = installed_root(venv)
            workdir = root / f"run-{slug}"
            shutil.rmtree(workdir, ignore_errors=True)
            workdir.mkdir()
            shutil.copytree(REPO / "examples", workdir / "examples")
            print(f"{label}: {wheel.name} in a fresh venv, run from an empty folder")
            engines = ["auto", "numpy"] if slug == "this" else ["auto"]
            measure(label, cli, site, workdir, plots, args.repeats, engines)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
