"""``batch``: every log under a folder through the same pipeline as ``run``, in parallel, resumable.

Each log is processed by :func:`sideslip_cli.pipeline.process_log`, which writes its result folder
whole or not at all and never raises for a bad log. Resume is therefore safe by construction: a
log whose finished result (``summary.json``, written last) carries the same result key is skipped,
and anything interrupted simply has no result yet.
"""

from __future__ import annotations

import fnmatch
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable

import pandas as pd

from filters.errors import UsageError
from sideslip_cli.pipeline import LogOutcome, RunOptions, process_log, result_folder_names

# Suffixes of the logs a batch picks up (each also gzip-compressed).
LOG_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".csv", ".mf4", ".mcap", ".parquet")
# CSV files that sideslip-cli itself or its simulator writes, never logs.
NOT_LOGS = {"timeseries.csv", "rms.csv", "summary.csv", "table.csv", "failures.csv", "sensitivity.csv"}


def _is_log_name(name: str) -> bool:
    lower = name.lower()
    if lower.endswith(".gz"):
        lower = lower[:-3]
    if not lower.endswith(LOG_SUFFIXES):
        return False
    if lower in NOT_LOGS or "truth" in lower:
        return False
    return True


def find_logs(folder: Path, pattern: str | None = None, exclude: Iterable[Path] = ()) -> list[Path]:
    """Logs under ``folder``, sorted: by suffix, or by ``pattern`` (a glob on the relative path or name).

    Hidden folders and ``exclude`` (the results folder, when it lies inside) are not searched.
    """
    folder = Path(folder)
    excluded = [Path(p).resolve() for p in exclude]
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        root_path = Path(root)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".")
                         and not any((root_path / d).resolve() == e for e in excluded))
        for name in sorted(files):
            path = root_path / name
            rel = path.relative_to(folder).as_posix()
            if pattern is not None:
                if fnmatch.fnmatch(rel, pattern) or fnmatch.fnmatch(name, pattern):
                    found.append(path)
            elif _is_log_name(name):
                found.append(path)
    return found


@dataclass
class BatchResult:
    outcomes: list[LogOutcome] = field(default_factory=list)

    @property
    def failed(self) -> list[LogOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    @property
    def exit_status(self) -> int:
        return 1 if self.failed else 0


class Progress:
    """A one-line progress bar on a terminal, plain lines otherwise (logs, CI)."""

    def __init__(self, total: int, *, stream=None, quiet: bool = False):
        self.total = total
        self.done = 0
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.started = time.perf_counter()

    def update(self, outcome: LogOutcome) -> None:
        self.done += 1
        if self.quiet:
            return
        state = {"done": "ok", "skipped": "skipped (result current)", "failed": f"FAILED ({outcome.stage})"}[outcome.status]
        if self.tty:
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            bar = "#" * filled + "-" * (width - filled)
            elapsed = time.perf_counter() - self.started
            self.stream.write(f"\r[{bar}] {self.done}/{self.total} {elapsed:6.1f} s  {outcome.log.name[:40]:<40}")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"[{self.done}/{self.total}] {outcome.log.name}: {state} ({outcome.elapsed_s:.1f} s)\n")
        self.stream.flush()


def _run_local(jobs: list[tuple[Path, str, str]], options: RunOptions, n_jobs: int,
               on_done: Callable[[LogOutcome], None]) -> list[LogOutcome]:
    outcomes: list[LogOutcome] = []
    if n_jobs <= 1 or len(jobs) <= 1:
        for log, name, label in jobs:
            outcome = process_log(log, options, name=name, label=label)
            outcomes.append(outcome)
            on_done(outcome)
        return outcomes
    with ProcessPoolExecutor(max_workers=n_jobs) as pool:
        pending: set[Future] = {pool.submit(process_log, log, options, name=name, label=label)
                                for log, name, label in jobs}
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    outcome = future.result()
                    outcomes.append(outcome)
                    on_done(outcome)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
    return outcomes


def _run_dask(jobs: list[tuple[Path, str, str]], options: RunOptions, scheduler: str | None,
              on_done: Callable[[LogOutcome], None]) -> list[LogOutcome]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UsageError("--executor dask needs Dask distributed",
                         hint="pip install 'sideslip-cli[dask]'") from None
    if not scheduler:
        raise UsageError("--executor dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    outcomes: list[LogOutcome] = []
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        futures = [client.submit(process_log, log, options, name=name, label=label, pure=False)
                   for log, name, label in jobs]
        for future in as_completed(futures):
            outcome = future.result()
            outcomes.append(outcome)
            on_done(outcome)
    finally:
        client.close()
    return outcomes


def run_batch(folder: Path, options: RunOptions, *, jobs: int | None = None, pattern: str | None = None,
              executor: str = "local", scheduler: str | None = None, quiet: bool = False,
              progress_stream=None) -> BatchResult:
    """Process every log under ``folder`` and write the top-level comparison results."""
    from reports.batch_report import write_batch_outputs

    folder = Path(folder).resolve()
    if not folder.is_dir():
        raise UsageError(f"{folder} is not a folder", hint="give the folder that holds the logs")
    out_dir = Path(options.out_dir).resolve()
    options = replace(options, out_dir=out_dir)
    logs = find_logs(folder, pattern, exclude=[out_dir])
    if not logs:
        raise UsageError(f"no logs found under {folder}",
                         hint=f"logs end in {', '.join(LOG_SUFFIXES)} (or .gz); use --pattern to choose others")
    names = result_folder_names(logs, folder)
    work = [(log, names[log], log.relative_to(folder).as_posix()) for log in logs]
    progress = Progress(len(work), stream=progress_stream, quiet=quiet)
    n_jobs = jobs if jobs and jobs > 0 else (os.cpu_count() or 1)
    if executor == "local":
        outcomes = _run_local(work, options, n_jobs, progress.update)
    elif executor == "dask":
        outcomes = _run_dask(work, options, scheduler, progress.update)
    else:
        raise UsageError(f"unknown executor {executor!r}", hint="use local or dask")
    order = {log: i for i, log in enumerate(logs)}
    outcomes.sort(key=lambda o: order[o.log])

    frames = []
    for outcome in outcomes:
        if outcome.status in ("done", "skipped") and outcome.result_dir is not None:
            frames.append(pd.read_csv(outcome.result_dir / "rms.csv", keep_default_na=False,
                                      na_values={"rms_deg": [""], "max_abs_deg": [""],
                                                 "window_start_s": [""], "window_end_s": [""]}))
    columns = ["log", "manoeuvre", "group", "observer", "rms_deg", "max_abs_deg", "samples",
               "window_start_s", "window_end_s"]
    summary = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)
    failures = pd.DataFrame(
        [{"log": o.log.relative_to(folder).as_posix(), "stage": o.stage, "reason": o.reason}
         for o in outcomes if o.status == "failed"],
        columns=["log", "stage", "reason"],
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    write_batch_outputs(out_dir, summary, failures)
    return BatchResult(outcomes)
