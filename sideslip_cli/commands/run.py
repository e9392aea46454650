"""``sideslip-cli run LOG [LOG ...]``: decode, align, estimate and write results for each log."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import click

from filters.errors import UsageError
from sideslip_cli import console
from sideslip_cli.out_lock import locked_results_folder
from sideslip_cli.commands.options import failure_line, parse_observers, shared_options, smooth_option, strict_option
from sideslip_cli.pipeline import (LogOutcome, RunOptions, check_options, distinct_logs, process_log,
                                   result_folder_names)


def format_rms(outcome: LogOutcome) -> str:
    lines = [f"{outcome.log.name}  ->  {outcome.result_dir}"]
    if outcome.rms:
        first = outcome.rms[0]
        label = first.get("manoeuvre") or ""
        group = first.get("group") or ""
        if label or group:
            lines.append(f"  {label}" + (f"  [{group}]" if group else ""))
        width = max([8] + [len(str(row["observer"])) for row in outcome.rms])   # "laukfe+rts" with --smooth
        lines.append(f"  {'observer':<{width}} {'rms_deg':>8} {'max_abs_deg':>12} {'samples':>8}  window_s")
        for row in outcome.rms:
            rms = row["rms_deg"]
            mx = row["max_abs_deg"]
            rms_text = f"{rms:8.3f}" if rms == rms else f"{'-':>8}"
            max_text = f"{mx:12.3f}" if mx == mx else f"{'-':>12}"
            ws, we = row["window_start_s"], row["window_end_s"]
            window = f"{ws:.2f}-{we:.2f}" if ws == ws else "-"
            lines.append(f"  {row['observer']:<{width}} {rms_text} {max_text} {int(row['samples']):>8}  {window}")
        if outcome.without_reference:
            lines.extend(format_estimates(outcome.estimates))
    return "\n".join(lines)


def _deg(value, width: int) -> str:
    return f"{value:{width}.3f}" if isinstance(value, (int, float)) and value == value else f"{'-':>{width}}"


def format_estimates(estimates: dict) -> list[str]:
    """Lines for a log without a reference sideslip (no RMS): what the estimates say on their own
    (summary.json "estimates", pipeline.estimates_summary); [] when nothing was counted."""
    per = estimates.get("observers") if isinstance(estimates, dict) else None
    if not per or not estimates.get("counted_samples"):
        return []
    width = max([8] + [len(name) for name in per])
    lines = ["  no reference: the estimates on their own (moving, inside the window)",
             f"  {'observer':<{width}} {'peak_abs_beta_deg':>17} {'rms_beta_deg':>12} {'median_sd_deg':>13}"]
    for name, stats in per.items():
        lines.append(f"  {name:<{width}} {_deg(stats.get('peak_abs_beta_deg'), 17)} "
                     f"{_deg(stats.get('rms_beta_deg'), 12)} {_deg(stats.get('median_sd_deg'), 13)}")
    spread = estimates.get("spread") or {}
    p95, worst, at = spread.get("p95_deg"), spread.get("max_deg"), spread.get("max_at_s")
    if isinstance(p95, float) and p95 == p95:
        lines.append(f"  the {spread.get('observers')} observers differ by up to {p95:.2f} deg on 95 % of the samples "
                     f"(at most {worst:.2f} deg, at t = {at:.2f} s); median_sd_deg is each one's own uncertainty")
        if estimates.get("disagree"):
            lines.append("  they disagree well beyond their own uncertainties: at least one is wrong on this log; "
                         "read the estimates as a range, not as one answer (docs/observers.md, \"Without a reference\")")
    return lines


def truth_tables_apart(logs: list[Path]) -> tuple[list[Path], list[Path]]:
    """(the logs, simulate's truth tables among the files given) in the order given: told by the
    header, as batch does (sideslip_cli.batch.skip_reason), so a logger's truth_lap.csv stays a log.
    (Not through sideslip_cli.batch: it imports pandas, which a run of a CAN log never needs; and the
    plant's module is imported only when a CSV is among the files, ~30 ms of a run's start-up.)"""
    if not any(Path(log).suffix.lower() == ".csv" for log in logs):
        return list(logs), []
    from plant.export_csv import is_truth_csv

    kept: list[Path] = []
    truths: list[Path] = []
    for log in logs:
        (truths if is_truth_csv(Path(log)) else kept).append(log)
    return kept, truths


PROGRESS_DELAY_S = 2.0   # a log done sooner shows no progress


class LogProgress:
    """What ``run`` is doing to one log, on stderr, once the log has taken longer than ``delay_s``.

    On a terminal one line, redrawn every ``tick_s`` with the elapsed time and cleared when the log
    is done (so that the RMS table follows on a clean line); elsewhere (a file, CI) one plain line
    per stage that starts, or is still running, after the delay. Nothing with ``quiet``, and
    nothing for a log done within the delay. Use as a context manager around the log's work and
    pass :meth:`stage` to :func:`sideslip_cli.pipeline.process_log` as its ``progress``.
    """

    def __init__(self, log_name: str, *, stream=None, quiet: bool = False, delay_s: float | None = None,
                 tick_s: float = 0.25):
        self.log_name = log_name
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.delay_s = PROGRESS_DELAY_S if delay_s is None else delay_s
        self.tick_s = tick_s
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.current = "starting"
        self._announced = False     # plain lines: the current stage has had its line
        self._drawn = 0             # terminal: width of the line on screen
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started = time.perf_counter()

    def __enter__(self) -> "LogProgress":
        self.started = time.perf_counter()
        if not self.quiet:
            self._thread = threading.Thread(target=self._tick, name="sideslip-progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            if self._drawn:
                self.stream.write("\r" + " " * self._drawn + "\r")
                self.stream.flush()
                self._drawn = 0

    def stage(self, what: str) -> None:
        """The pipeline's hook: ``what`` starts now."""
        with self._lock:
            self.current, self._announced = what, False
            self._show()

    def _tick(self) -> None:
        while not self._stop.wait(self.tick_s):
            with self._lock:
                self._show()

    def _show(self) -> None:
        """Draw (terminal) or print (plain) the current stage, once past the delay (lock held)."""
        if self.quiet or self._stop.is_set():
            return
        elapsed = time.perf_counter() - self.started
        if elapsed < self.delay_s:
            return
        if self.tty:
            text = f"{self.log_name[:40]}: {self.current} ... {elapsed:5.1f} s"
            self.stream.write("\r" + text.ljust(self._drawn))
            self._drawn = max(self._drawn, len(text))
        elif not self._announced:
            self.stream.write(f"{self.log_name}: {self.current} ({elapsed:.1f} s)\n")
            self._announced = True
        else:
            return
        self.stream.flush()


@click.command("run")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@shared_options
@strict_option
@smooth_option
@console.handle_errors
def command(logs: tuple[Path, ...], config_path: Path | None, observers: str, tuning: str,
            rate_hz: float | None, out_dir: Path, no_plots: bool, engine: str, strict: bool, smooth: bool) -> int:
    """Decode, align, estimate and write results for each LOG."""
    options = RunOptions(out_dir=out_dir, config_path=config_path, observers=parse_observers(observers),
                         tuning=tuning, rate_hz=rate_hz, plots=not no_plots, force=True,
                         verbose=console.settings().verbose, engine=engine, strict=strict, smooth=smooth)
    check_options(options)
    kept, repeats = distinct_logs(logs)
    for log in repeats:
        console.note(f"{log}: given more than once (the same file); it is processed once")
    kept, truths = truth_tables_apart(kept)
    for log in truths:
        console.note(f"{log}: a truth table of sideslip-cli simulate, not a log: left out "
                     "(a glob such as sim/*.csv takes it; batch leaves it out too)")
    if not kept:
        raise UsageError("no log among the files given: " + ", ".join(map(str, truths)) + " are simulate's truth "
                         "tables", hint="give the logs simulate wrote beside them (sim/*.blf, or batch sim/)")
    logs = tuple(kept)
    names = result_folder_names(list(logs))
    with locked_results_folder(out_dir, "run"):
        return _run_logs(logs, names, options, engine)


def _run_logs(logs: tuple[Path, ...], names: dict[Path, str], options: RunOptions, engine: str) -> int:
    status = 0
    noted: set[str] = set()
    for log in logs:
        with console.kernel_compilation_notice(engine), \
                LogProgress(log.name, quiet=console.settings().quiet) as progress:
            outcome = process_log(log, options, name=names[log], progress=progress.stage)
        for message in outcome.notes:          # once per run, not once per log
            if message not in noted:
                noted.add(message)
                console.note(message)
        for message in outcome.findings:
            console.finding(f"{log}: {message}")
        if outcome.status == "failed":
            if outcome.traceback and console.settings().verbose:
                click.echo(outcome.traceback, err=True)
            console.error(failure_line(outcome))
            status = max(status, outcome.exit_status or 1)
            continue
        for message in outcome.warnings:
            console.warn(f"{log.name}: {message}")
        console.info(format_rms(outcome))
    return status
