"""``sideslip-cli sensitivity LOG``: RMS against swept vehicle parameters (paper Section 6)."""

from __future__ import annotations

from pathlib import Path

import click

from filters.errors import UsageError
from sideslip_cli import console
from sideslip_cli.commands.options import engine_option
from sideslip_cli.pipeline import RunOptions, check_options
from sideslip_cli.sensitivity import DEFAULT_FACTORS, DEFAULT_PARAMETERS


def _factors(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"--factors must be comma-separated numbers, found {text!r}") from None
    if not values or any(not v > 0 for v in values):
        raise UsageError(f"--factors must be positive multipliers of the nominal value, found {text!r}")
    return values


@click.command("sensitivity")
@click.argument("log", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--config", "config_path", type=click.Path(path_type=Path, dir_okay=False),
              help="sideslip.toml to use (default: the nearest one).")
@click.option("--parameter", "parameters", multiple=True,
              help=f"Dotted vehicle.toml parameter to sweep; repeatable (default: {', '.join(DEFAULT_PARAMETERS)}; "
                   "on the general [[unit]] form the same of the last unit, unitN.yaw_inertia ...).")
@click.option("--factors", default=",".join(f"{f:g}" for f in DEFAULT_FACTORS), show_default=True,
              help="Multipliers of the nominal value.")
@click.option("--observer", default="laukf", show_default=True)
@click.option("--tuning", default="experiment", show_default=True)
@click.option("--rate", "rate_hz", type=float, default=None)
@click.option("--out", "out_dir", type=click.Path(path_type=Path, file_okay=False), default=Path("sideslip-out"),
              show_default=True)
@click.option("--no-plots", is_flag=True)
@engine_option
@console.handle_errors
def command(log: Path, config_path: Path | None, parameters: tuple[str, ...], factors: str, observer: str,
            tuning: str, rate_hz: float | None, out_dir: Path, no_plots: bool, engine: str) -> int:
    """Sideslip RMS of one observer on LOG against swept vehicle parameters (writes sensitivity.csv/.pdf)."""
    from sideslip_cli.sensitivity import run_sensitivity

    options = RunOptions(out_dir=out_dir, config_path=config_path, observers=(observer,), tuning=tuning,
                         rate_hz=rate_hz, plots=not no_plots, verbose=console.settings().verbose, engine=engine)
    check_options(options)
    with console.kernel_compilation_notice(engine):
        result = run_sensitivity(log, options, parameters or None, _factors(factors), observer)
    if result.note:
        console.note(result.note)
    for failure in result.failures:
        console.warn(f"{log.name}: {observer}, {failure}: no RMS for that variant (failure column of sensitivity.csv)")
    console.info(f"{log.name}: {observer} RMS sideslip error (deg) by parameter factor")
    pivot = result.table.pivot(index="parameter", columns="factor", values="rms_deg")
    console.info(pivot.to_string(float_format=lambda v: f"{v:.3f}"))
    console.info(f"results in {result.out_dir}")
    return 0
