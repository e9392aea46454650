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

    Reads the finished per-log folders (those with a summary.json) and an existing failures.csv;
    nothing is re-run. Exit status 1 when RESULTS_DIR holds no finished result.
    """
    from reports.batch_report import REPORT_PDF, TABLE_MD, finished_folders, rebuild_report

    pages = rebuild_report(results_dir)
    n_logs = len(finished_folders(results_dir))
    console.info(f"report rebuilt from {n_logs} finished result(s): {Path(results_dir) / REPORT_PDF} "
                 f"({len(pages)} pages)")
    table = Path(results_dir) / TABLE_MD
    if table.is_file():
        console.info(table.read_text(encoding="utf-8"))
    return 0
