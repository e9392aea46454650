"""``sideslip-cli batch FOLDER``: every log under FOLDER, in parallel, resumable, plus the report."""

from __future__ import annotations

from pathlib import Path

import click

from sideslip_cli import console
from sideslip_cli.commands.options import failure_line, parse_observers, shared_options, strict_option
from sideslip_cli.pipeline import RunOptions, check_options


@click.command("batch")
@click.argument("folder", type=click.Path(path_type=Path, file_okay=False))
@shared_options
@click.option("--jobs", type=int, default=None, help="Parallel processes (default: the number of cores).")
@click.option("--pattern", default=None, help="Glob choosing the logs (default: every file with a log suffix).")
@click.option("--force", is_flag=True, help="Rerun logs whose finished results are current.")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True)
@click.option("--scheduler", default=None, help="Dask scheduler address, with --executor dask.")
@strict_option
@console.handle_errors
def command(folder: Path, config_path: Path | None, observers: str, tuning: str, rate_hz: float | None,
            out_dir: Path, no_plots: bool, engine: str, jobs: int | None, pattern: str | None, force: bool,
            executor: str, scheduler: str | None, strict: bool) -> int:
    """Process every log under FOLDER and write summary.csv, table.csv/.md, failures.csv, report.pdf."""
    from sideslip_cli.batch import run_batch

    verbose = console.settings().verbose
    options = RunOptions(out_dir=out_dir, config_path=config_path, observers=parse_observers(observers),
                         tuning=tuning, rate_hz=rate_hz, plots=not no_plots, force=force, verbose=verbose,
                         engine=engine, strict=strict)
    check_options(options)
    with console.kernel_compilation_notice(engine):      # (said where the logs run in this process)
        result = run_batch(folder, options, jobs=jobs, pattern=pattern, executor=executor,
                           scheduler=scheduler, quiet=console.settings().quiet)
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
    # the last line: what a test engineer must look at before publishing the table
    console.info(f"{done} processed, {skipped} skipped (results current), {len(result.failed)} failed, "
                 f"{flagged} with plausibility findings; results in {Path(out_dir)}")
    return result.exit_status
