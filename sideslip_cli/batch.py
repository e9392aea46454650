"""``batch``: every log under a folder through the same pipeline as ``run``, in parallel, resumable.

Each log is processed by :func:`sideslip_cli.pipeline.process_log`, which writes its result folder
whole or not at all and never raises for a bad log. Resume is therefore safe by construction: a
log whose finished result (``summary.json``, written last) carries the same result key is skipped,
and anything interrupted simply has no result yet.
"""

from __future__ import annotations

import fnmatch
import json
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Sequence

import pandas as pd

from filters.errors import UsageError
from formats.can_db import DATABASE_SUFFIXES
from formats.suffixes import LOG_SUFFIXES, has_log_suffix, log_suffix
from reports.atomic import pid_alive
from sideslip_cli.pipeline import LogOutcome, RunOptions, process_log, result_folder_names

# Files that sideslip-cli itself writes into a results folder, never logs.
RESULT_FILES = frozenset({"timeseries.csv", "rms.csv", "summary.csv", "table.csv", "failures.csv",
                          "sensitivity.csv"})
CONFIG_SUFFIXES = (".toml",) + DATABASE_SUFFIXES

# Why a file under the batch folder was not taken as a log (LogScan.skipped keys), in print order.
SKIP_TRUTH = "simulator truth files"
SKIP_RESULT = "sideslip-cli result files"
SKIP_CONFIG = "configuration and CAN database files"
SKIP_SUFFIX = "files with a suffix that is not a log's"
SKIP_HIDDEN = "hidden files and folders"


def skip_reason(path: Path) -> str | None:
    """Why ``path`` is not a log (one of the SKIP_* texts), or None when it is taken as one.

    A log has a suffix of :data:`formats.suffixes.LOG_SUFFIXES` (optionally ``.gz``). A CSV is
    left out when it is a result file of sideslip-cli or a truth table of ``simulate`` (told by
    its header, not its name: ``truth_lap.csv`` of a logger is a log).
    """
    name = path.name
    if name.startswith("."):
        return SKIP_HIDDEN
    if not has_log_suffix(path):
        return SKIP_CONFIG if log_suffix(path) in CONFIG_SUFFIXES else SKIP_SUFFIX
    if name.lower() in RESULT_FILES:
        return SKIP_RESULT
    from plant.export_csv import is_truth_csv

    if is_truth_csv(path):
        return SKIP_TRUTH
    return None


@dataclass
class LogScan:
    """The logs found under a folder, and every file left out, by reason (SKIP_* -> paths)."""

    logs: list[Path] = field(default_factory=list)
    skipped: dict[str, list[Path]] = field(default_factory=dict)

    def skipped_lines(self, root: Path, examples: int = 2) -> list[str]:
        """One line per reason: a count and the first names, relative to ``root``."""
        lines = []
        order = (SKIP_TRUTH, SKIP_RESULT, SKIP_CONFIG, SKIP_SUFFIX, SKIP_HIDDEN)
        for reason in sorted(self.skipped, key=lambda r: order.index(r) if r in order else len(order)):
            paths = self.skipped[reason]
            shown = ", ".join(_relative(p, root) for p in paths[:examples])
            more = f" and {len(paths) - examples} more" if len(paths) > examples else ""
            lines.append(f"not taken as logs: {len(paths)} {reason} ({shown}{more})")
        return lines


def _relative(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def scan_logs(folder: Path, pattern: str | None = None, exclude: Iterable[Path] = ()) -> LogScan:
    """Logs under ``folder``, sorted: by suffix (:func:`skip_reason`), or by ``pattern`` (a glob on
    the relative path or the name), with what was left out and why.

    Hidden folders and ``exclude`` (the results folder, when it lies inside) are not searched;
    a hidden entry is counted once, not walked. With ``pattern`` the files it does not match are
    the user's choice and not listed; of those it matches, files that are no log (config and
    database files, result and truth files: :func:`skip_reason`) are still left out and listed.
    """
    folder = Path(folder)
    excluded = [Path(p).resolve() for p in exclude]
    scan = LogScan()
    for root, dirs, files in os.walk(folder):
        root_path = Path(root)
        keep = []
        for d in sorted(dirs):
            if any((root_path / d).resolve() == e for e in excluded):
                continue
            if d.startswith("."):
                if pattern is None:
                    scan.skipped.setdefault(SKIP_HIDDEN, []).append(root_path / d)
                continue
            keep.append(d)
        dirs[:] = keep
        for name in sorted(files):
            path = root_path / name
            if pattern is not None:
                rel = path.relative_to(folder).as_posix()
                if not (fnmatch.fnmatch(rel, pattern) or fnmatch.fnmatch(name, pattern)):
                    continue
                # the pattern chooses among the logs: a file sideslip-cli knows is none (a sideslip.toml,
                # a database, a result or truth file that "day1/*" also matches) is still left out and
                # said, not failed as a log; a suffix it does not know is the user's choice
                reason = skip_reason(path)
                if reason is None or reason == SKIP_SUFFIX:
                    scan.logs.append(path)
                else:
                    scan.skipped.setdefault(reason, []).append(path)
                continue
            reason = skip_reason(path)
            if reason is None:
                scan.logs.append(path)
            else:
                scan.skipped.setdefault(reason, []).append(path)
    return scan


def find_logs(folder: Path, pattern: str | None = None, exclude: Iterable[Path] = ()) -> list[Path]:
    """The logs of :func:`scan_logs`."""
    return scan_logs(folder, pattern, exclude).logs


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


# --- worker processes -----------------------------------------------------------------------------
# A worker must never outlive the batch: it would write into --out for nobody and then wait for
# work for ever. Three guards, each enough on its own where it exists:
#   1. Linux: prctl(PR_SET_PDEATHSIG, SIGTERM), so the kernel signals the worker when its parent dies
#      (kill -9 included);
#   2. everywhere: a watchdog thread that sees the parent gone (the worker's parent pid changes, or
#      the batch's pid is no more) within WATCHDOG_PERIOD_S and signals the worker itself;
#   3. the parent, on SIGINT/SIGTERM or any error, terminates its workers before it exits.
# A worker takes SIGTERM as "stop now": during a log it unwinds that log (its atomic result folder
# is removed, nothing partial stays), between logs it exits at once. SIGINT (Ctrl-C, sent to the
# whole terminal process group) is left to the parent, which then stops the workers.

WATCHDOG_PERIOD_S = 0.5
PR_SET_PDEATHSIG = 1          # <linux/prctl.h>

_worker_busy = False          # set while a worker runs a log (module state of worker processes only)
_worker_parent_pid: int | None = None   # the worker's parent, recorded by worker_initializer


class _WorkerStop(BaseException):
    """Raised in a worker by SIGTERM during a log: unwinds it like KeyboardInterrupt."""


def _on_worker_sigterm(signum, _frame):
    if _worker_busy:
        raise _WorkerStop()
    os._exit(128 + signum)


def _set_parent_death_signal() -> bool:
    """Ask Linux to SIGTERM this process when its parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, batch_pid: int) -> None:
    while True:
        time.sleep(WATCHDOG_PERIOD_S)
        if os.getppid() != parent_pid or not pid_alive(batch_pid):
            if hasattr(signal, "SIGTERM") and os.name == "posix":
                os.kill(os.getpid(), signal.SIGTERM)   # handled in the main thread: unwinds the log
                time.sleep(10 * WATCHDOG_PERIOD_S)
            os._exit(1)


    return True


def worker_initializer(batch_pid: int) -> None:
    """Initializer of every local worker process: die with the batch, leave Ctrl-C to it.

    (Room for more set-up, such as importing the observer kernels once per worker: add it here.)
    """
    global _worker_parent_pid
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_worker_sigterm)
    parent_pid = _worker_parent_pid = os.getppid()
    _set_parent_death_signal()
    if not pid_alive(batch_pid):
        os._exit(1)                   # the batch died before the death signal was set
    threading.Thread(target=_watch_parent, args=(parent_pid, batch_pid), name="sideslip-watchdog",
                     daemon=True).start()


def worker_process_log(log: Path, options: RunOptions, name: str, label: str) -> LogOutcome:
    """:func:`process_log` in a worker; a SIGTERM during the log unwinds it and ends the worker."""
    global _worker_busy
    if _worker_parent_pid is not None and os.getppid() != _worker_parent_pid:
        os._exit(1)                   # orphaned between two logs: the batch is gone
    _worker_busy = True
    try:
        return process_log(log, options, name=name, label=label)
    except _WorkerStop:
        os._exit(128 + int(signal.SIGTERM))
    finally:
        _worker_busy = False


def _stop_workers(processes: list, timeout_s: float = 30.0) -> None:
    """SIGTERM every worker process and wait (up to ``timeout_s``) until they are gone."""
    for process in processes:
        if process.is_alive():
            try:
                process.terminate()
            except OSError:
                pass
    deadline = time.monotonic() + timeout_s
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join(1.0)


def _run_local(jobs: list[tuple[Path, str, str]], options: RunOptions, n_jobs: int,
               on_done: Callable[[LogOutcome], None]) -> list[LogOutcome]:
    outcomes: list[LogOutcome] = []
    if n_jobs <= 1 or len(jobs) <= 1:
        for log, name, label in jobs:
            outcome = process_log(log, options, name=name, label=label)
            outcomes.append(outcome)
            on_done(outcome)
        return outcomes
    pool = ProcessPoolExecutor(max_workers=min(n_jobs, len(jobs)), initializer=worker_initializer,
                               initargs=(os.getpid(),))
    try:
        pending: set[Future] = {pool.submit(worker_process_log, log, options, name, label)
                                for log, name, label in jobs}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                outcome = future.result()
                outcomes.append(outcome)
                on_done(outcome)
    except BaseException:
        # Ctrl-C, SIGTERM, a broken pool: no worker may go on writing or waiting for work
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        _stop_workers(processes)
        raise
    pool.shutdown(wait=True)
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


def without_reference_line(outcomes: Sequence[LogOutcome]) -> str | None:
    """The batch's line on its finished logs without a reference sideslip (no RMS in the table):
    how many, and which of them have observers that disagree far beyond their own uncertainties
    (summary.json "estimates", pipeline.estimates_summary); None when every log had a reference."""
    without = [o for o in outcomes if o.status in ("done", "skipped") and o.without_reference]
    if not without:
        return None
    disagree = [o.log.name for o in without if (o.estimates or {}).get("disagree")]
    line = (f"{len(without)} log(s) without a reference sideslip (no RMS in the table; their estimates on their own "
            f"are in each summary.json, \"estimates\")")
    if disagree:
        shown = ", ".join(disagree[:5]) + (f" and {len(disagree) - 5} more" if len(disagree) > 5 else "")
        line += (f"; on {len(disagree)} of them the observers disagree well beyond their own uncertainties, so at "
                 f"least one is wrong there: {shown}")
    return line


def duplicate_log_notes(outcomes: Sequence[LogOutcome], folder: Path) -> list[str]:
    """One note per set of logs with the same SHA-256 (a copy under another name): each is in the
    table, so the same run counts twice. Read from the finished results' summary.json."""
    by_hash: dict[str, list[str]] = {}
    for outcome in outcomes:
        if outcome.status == "failed" or outcome.result_dir is None:
            continue
        try:
            inputs = json.loads((Path(outcome.result_dir) / "summary.json").read_text(encoding="utf-8"))["inputs"]
            digest = next(i["sha256"] for i in inputs if i.get("role") == "log")
        except (OSError, ValueError, KeyError, StopIteration, TypeError):
            continue
        by_hash.setdefault(digest, []).append(Path(outcome.log).relative_to(folder).as_posix())
    return [f"{', '.join(names)} are the same log (identical SHA-256): each has its row in the table, so that run "
            "counts more than once; remove the copies if they are not meant" for names in by_hash.values()
            if len(names) > 1]


def run_batch(folder: Path, options: RunOptions, *, jobs: int | None = None, pattern: str | None = None,
              executor: str = "local", scheduler: str | None = None, quiet: bool = False,
              progress_stream=None, on_scan: Callable[[LogScan], None] | None = None) -> BatchResult:
    """Process every log under ``folder`` and write the top-level comparison results.

    ``on_scan`` is called with what was found (logs, and files left out by reason) before any
    log runs. The top-level files are then made by :func:`reports.batch_report.rebuild_report`
    from the results of this batch's logs (``batch.json`` lists them), exactly as ``report``
    makes them.
    """
    from reports.atomic import atomic_write_text
    from reports.batch_report import FAILURE_COLUMNS, FAILURES_CSV, rebuild_report, write_manifest

    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs must be at least 1, found {jobs}",
                         hint="leave it out for one process per core")
    folder = Path(folder).resolve()
    if not folder.is_dir():
        raise UsageError(f"{folder} is not a folder", hint="give the folder that holds the logs")
    out_dir = Path(options.out_dir).resolve()
    options = replace(options, out_dir=out_dir)
    scan = scan_logs(folder, pattern, exclude=[out_dir])
    if on_scan is not None:
        on_scan(scan)
    logs = scan.logs
    if not logs:
        raise UsageError(f"no logs found under {folder}",
                         hint=f"logs end in {', '.join(LOG_SUFFIXES)} (or .gz); use --pattern to choose others")
    names = result_folder_names(logs, folder)
    work = [(log, names[log], log.relative_to(folder).as_posix()) for log in logs]
    progress = Progress(len(work), stream=progress_stream, quiet=quiet)
    n_jobs = jobs if jobs is not None else (os.cpu_count() or 1)
    if executor == "local":
        outcomes = _run_local(work, options, n_jobs, progress.update)
    elif executor == "dask":
        outcomes = _run_dask(work, options, scheduler, progress.update)
    else:
        raise UsageError(f"unknown executor {executor!r}", hint="use local or dask")
    order = {log: i for i, log in enumerate(logs)}
    outcomes.sort(key=lambda o: order[o.log])

    failures = pd.DataFrame(
        [{"log": o.log.relative_to(folder).as_posix(), "stage": o.stage, "reason": o.reason}
         for o in outcomes if o.status == "failed"],
        columns=list(FAILURE_COLUMNS),
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    write_manifest(out_dir, folder, [(label, name) for _log, name, label in work])
    atomic_write_text(out_dir / FAILURES_CSV, failures.to_csv(index=False, na_rep="", lineterminator="\n"))
    rebuild_report(out_dir)
    return BatchResult(outcomes)
