"""``sideslip-cli batch FOLDER``: every log under FOLDER, in parallel, resumable, plus the report."""

from __future__ import annotations

from pathlib import Path

import click

from sideslip_cli import console
from sideslip_cli.commands.options import failure_line, parse_observers, shared_options, smooth_option, strict_option
from sideslip_cli.pipeline import RunOptions, check_options


def left_out_note(left_out: list[Path]) -> None:
    """Say which finished result folders the report does not count (not in the last batch's list)."""
    if left_out:
        shown = ", ".join(p.name for p in left_out[:3]) + (f" and {len(left_out) - 3} more" if len(left_out) > 3 else "")
        console.note(f"{len(left_out)} finished result folder(s) in the results folder are not from logs of the "
                     f"last batch and are left out of the report: {shown} (delete them, or batch their logs)")


@click.command("batch")
@click.argument("folder", type=click.Path(path_type=Path, file_okay=False))
@shared_options
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Parallel processes (default: the number of cores).")
@click.option("--pattern", default=None, help="Glob choosing the logs (default: every file with a log suffix).")
@click.option("--force", is_flag=True, help="Rerun logs whose finished results are current.")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True)
@click.option("--scheduler", default=None, help="Dask scheduler address, with --executor dask.")
@strict_option
@smooth_option
@console.handle_errors
def command(folder: Path, config_path: Path | None, observers: str, tuning: str, rate_hz: float | None,
            out_dir: Path, no_plots: bool, engine: str, jobs: int | None, pattern: str | None, force: bool,
            executor: str, scheduler: str | None, strict: bool, smooth: bool) -> int:
    """Process every log under FOLDER and write summary.csv, table.csv/.md, failures.csv, report.pdf."""
    from reports.batch_report import current_result_folders
    from sideslip_cli.batch import duplicate_log_notes, run_batch, without_reference_line
    from sideslip_cli.out_lock import locked_results_folder

    verbose = console.settings().verbose
    options = RunOptions(out_dir=out_dir, config_path=config_path, observers=parse_observers(observers),
                         tuning=tuning, rate_hz=rate_hz, plots=not no_plots, force=force, verbose=verbose,
                         engine=engine, strict=strict, smooth=smooth)
    check_options(options)

    def said(scan) -> None:
        for line in scan.skipped_lines(Path(folder).resolve()):
            console.note(line)

    existed = Path(out_dir).exists()
    try:
        with locked_results_folder(out_dir, "batch"), console.kernel_compilation_notice(engine):
            # (the compile notice is said where the logs run in this process)
            result = run_batch(folder, options, jobs=jobs, pattern=pattern, executor=executor,
                               scheduler=scheduler, quiet=console.settings().quiet, on_scan=said)
    except BaseException:
        # no logs, bad usage, Ctrl-C before any result: a results folder made for this batch goes again if empty
        if not existed and Path(out_dir).is_dir() and not any(Path(out_dir).iterdir()):
            Path(out_dir).rmdir()
        raise
    left_out_note(current_result_folders(out_dir).left_out)
    for message in dict.fromkeys(m for outcome in result.outcomes for m in outcome.notes):
        console.note(message)                  # once per batch, not once per log
    for message in duplicate_log_notes(result.outcomes, Path(folder).resolve()):
        console.note(message)
    for outcome in result.outcomes:
        for message in outcome.warnings:
            console.warn(f"{outcome.log}: {message}")
    for outcome in result.outcomes:
        for message in outcome.findings:
            console.finding(f"{outcome.log}: {message}")
    for outcome in result.failed:
        if outcome.traceback and verbose:
            click.echo(outcome.traceback, err=True)
        console.error(failure_line(outcome))
    done = sum(o.status == "done" for o in result.outcomes)
    skipped = sum(o.status == "skipped" for o in result.outcomes)
    flagged = sum(bool(o.findings) for o in result.outcomes)
    table = Path(out_dir) / "table.md"
    if table.is_file():
        console.info(table.read_text(encoding="utf-8"))
    if (line := without_reference_line(result.outcomes)) is not None:
        console.note(line)
    # the last line: what a test engineer must look at before publishing the table
    console.info(f"{done} processed, {skipped} skipped (results current), {len(result.failed)} failed, "
                 f"{flagged} with plausibility findings; results in {Path(out_dir)}")
    return result.exit_status
