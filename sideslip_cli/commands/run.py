"""``sideslip-cli run LOG [LOG ...]``: decode, align, estimate and write results for each log."""

from __future__ import annotations

from pathlib import Path

import click

from sideslip_cli import console
from sideslip_cli.out_lock import locked_results_folder
from sideslip_cli.commands.options import failure_line, parse_observers, shared_options, strict_option
from sideslip_cli.pipeline import LogOutcome, RunOptions, check_options, process_log, result_folder_names


def format_rms(outcome: LogOutcome) -> str:
    lines = [f"{outcome.log.name}  ->  {outcome.result_dir}"]
    if outcome.rms:
        first = outcome.rms[0]
        label = first.get("manoeuvre") or ""
        group = first.get("group") or ""
        if label or group:
            lines.append(f"  {label}" + (f"  [{group}]" if group else ""))
        lines.append(f"  {'observer':<8} {'rms_deg':>8} {'max_abs_deg':>12} {'samples':>8}  window_s")
        for row in outcome.rms:
            rms = row["rms_deg"]
            mx = row["max_abs_deg"]
            rms_text = f"{rms:8.3f}" if rms == rms else f"{'-':>8}"
            max_text = f"{mx:12.3f}" if mx == mx else f"{'-':>12}"
            ws, we = row["window_start_s"], row["window_end_s"]
            window = f"{ws:.2f}-{we:.2f}" if ws == ws else "-"
            lines.append(f"  {row['observer']:<8} {rms_text} {max_text} {int(row['samples']):>8}  {window}")
    return "\n".join(lines)


@click.command("run")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@shared_options
@strict_option
@console.handle_errors
def command(logs: tuple[Path, ...], config_path: Path | None, observers: str, tuning: str,
            rate_hz: float | None, out_dir: Path, no_plots: bool, engine: str, strict: bool) -> int:
    """Decode, align, estimate and write results for each LOG."""
    options = RunOptions(out_dir=out_dir, config_path=config_path, observers=parse_observers(observers),
                         tuning=tuning, rate_hz=rate_hz, plots=not no_plots, force=True,
                         verbose=console.settings().verbose, engine=engine, strict=strict)
    check_options(options)
    names = result_folder_names(list(logs))
    with locked_results_folder(out_dir, "run"):
        return _run_logs(logs, names, options, engine)


def _run_logs(logs: tuple[Path, ...], names: dict[Path, str], options: RunOptions, engine: str) -> int:
    status = 0
    for log in logs:
        with console.kernel_compilation_notice(engine):
            outcome = process_log(log, options, name=names[log])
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
