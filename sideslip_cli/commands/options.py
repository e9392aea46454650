"""Options shared by ``run`` and ``batch`` (docs/interfaces.md, "Commands")."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import click

from filters.compiled import ENGINES
from filters.layout import OBSERVERS
from sideslip_cli.pipeline import LogOutcome


def parse_observers(value: str | None) -> tuple[str, ...]:
    """The observers of ``--observers``, lower case, each once in the order first given (``kf,kf``
    would write two rms.csv rows and two table columns for one run)."""
    if not value:
        return OBSERVERS
    return tuple(dict.fromkeys(part.strip().lower() for part in value.split(",") if part.strip()))


engine_option = click.option(
    "--engine", type=click.Choice(ENGINES), default="auto", show_default=True,
    help="Observer arithmetic: compiled kernels where numba is installed (auto), the numpy reference, or "
         "compiled only (an error without numba). The results are the same to rounding.")


def shared_options(func: Callable[..., Any]) -> Callable[..., Any]:
    decorators = [
        click.option("--config", "config_path", type=click.Path(path_type=Path, dir_okay=False),
                     help="sideslip.toml to use (default: the nearest one in the log's folder or its parents)."),
        click.option("--observers", default=",".join(OBSERVERS), show_default=True,
                     help="Comma-separated observers to run."),
        click.option("--tuning", default="experiment", show_default=True,
                     help="Tuning preset (experiment, simulation) or a tuning TOML file."),
        click.option("--rate", "rate_hz", type=float, default=None,
                     help="Rate of the aligned channels, Hz (default: the config's rate, 100)."),
        click.option("--out", "out_dir", type=click.Path(path_type=Path, file_okay=False),
                     default=Path("sideslip-out"), show_default=True, help="Results folder."),
        click.option("--no-plots", is_flag=True, help="Skip the per-log plots.pdf."),
        engine_option,
    ]
    for decorator in reversed(decorators):
        func = decorator(func)
    return func


strict_option = click.option(
    "--strict", is_flag=True,
    help="Fail a log (exit 1) when a plausibility check has a finding; its result folder is still written "
         "(summary.json says why) but it is left out of the batch table (docs/checks.md).")


smooth_option = click.option(
    "--smooth", is_flag=True,
    help="Also write each observer's fixed-interval smoothed estimate (RTS for the KF, extended RTS for the "
         "LAEKF, unscented RTS for the UKFs) beside the causal one: offline analysis only, the causal estimate "
         "is what an observer on the truck sees. Runs the observers on the numpy engine (docs/observers.md).")


def failure_line(outcome: LogOutcome) -> str:
    """``<log>: <stage>: <reason>``, naming the log once even when the reason starts with its path."""
    text = outcome.reason or "failed"
    prefix = f"{outcome.log}: "
    if text.startswith(prefix):
        text = text[len(prefix):]
    return f"{outcome.log}: {outcome.stage}: {text}"
