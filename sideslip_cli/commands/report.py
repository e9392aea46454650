"""``sideslip-cli report RESULTS_DIR``: rebuild the comparison report from finished results."""

from __future__ import annotations

from pathlib import Path

import click

from sideslip_cli import console


@click.command("report")
@click.argument("results_dir", type=click.Path(path_type=Path, file_okay=False))
@console.handle_errors
def command(results_dir: Path) -> int:
    """Rebuild summary.csv, table.csv/.md, failures.csv and report.pdf in RESULTS_DIR.

    Reads the finished per-log folders (those with a summary.json) of the logs of the last batch
    (batch.json; every finished folder when no batch wrote RESULTS_DIR) and an existing
    failures.csv; nothing is re-run. Finished folders left out are named on stderr, and so is each
    whose rms.csv or summary.json cannot be read, and each log of the last batch whose result
    folder is gone (deleted by hand) and that did not fail (exit status 1). Exit status 1 when
    RESULTS_DIR holds no finished result.
    """
    from reports.batch_report import (REPORT_PDF, TABLE_MD, current_result_folders, missing_results,
                                      rebuild_report, unreadable_results)
    from sideslip_cli.commands.batch import left_out_note
    from sideslip_cli.out_lock import locked_results_folder

    if Path(results_dir).is_dir():
        with locked_results_folder(results_dir, "report"):
            pages = rebuild_report(results_dir)
    else:
        pages = rebuild_report(results_dir)      # says what is wrong with it
    folders = current_result_folders(results_dir)
    left_out_note(folders.left_out)
    damaged = unreadable_results(folders.included)
    for folder, why in damaged:
        console.warn(f"{folder}: its rms.csv or summary.json cannot be read ({why}): left out of the tables and "
                     "report.pdf; rerun its log (batch --force, or run) to write it again")
    missing = missing_results(results_dir)
    for label, name in missing:
        console.warn(f"{label}: a log of the last batch without its result folder {Path(results_dir) / name} "
                     "(deleted?) and not among the failures: left out of the tables and report.pdf; rerun the "
                     "batch (it processes only the logs without a current result)")
    console.info(f"report rebuilt from {len(folders.included) - len(damaged)} finished result(s): "
                 f"{Path(results_dir) / REPORT_PDF} ({len(pages)} pages)")
    table = Path(results_dir) / TABLE_MD
    if table.is_file():
        console.info(table.read_text(encoding="utf-8"))
    return 1 if damaged or missing else 0
