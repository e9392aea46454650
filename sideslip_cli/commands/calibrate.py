"""``sideslip-cli calibrate LOGS... --out DIR``: fit the vehicle's cornering stiffnesses and the
observers' Q to logs with a reference sideslip (INS or measured), any layout
(docs/test-day-calibration.md)."""

from __future__ import annotations

import time
from pathlib import Path

import click

from filters.errors import UsageError
from filters.layout import OBSERVERS
from sideslip_cli import console
from sideslip_cli.commands.options import engine_option, parse_observers
from sideslip_cli.pipeline import check_rate_option


class _Progress:
    """One line per stage on stderr (not with -q), with the time since the start."""

    def __init__(self) -> None:
        self.started = time.perf_counter()

    def __call__(self, what: str) -> None:
        if not console.settings().quiet:
            click.echo(f"calibrate: {what} ({time.perf_counter() - self.started:.1f} s)", err=True)


@click.command("calibrate")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(path_type=Path, file_okay=False), required=True,
              help="Folder for vehicle.toml, tuning.toml and calibration.json.")
@click.option("--config", "config_path", type=click.Path(path_type=Path, dir_okay=False),
              help="sideslip.toml to use (default: the nearest one of each log).")
@click.option("--observers", default="laukf", show_default=True,
              help="Comma-separated observers whose Q is fitted and whose held-out RMS must not get worse.")
@click.option("--tuning", default="experiment", show_default=True,
              help="Start tuning: preset (experiment, simulation) or a tuning TOML file.")
@click.option("--rate", "rate_hz", type=float, default=None, help="Rate of the aligned channels, Hz.")
@click.option("--folds", type=int, default=3, show_default=True,
              help="Cross-validation folds (by log, or by time blocks within one log).")
@click.option("--cv", type=click.Choice(["auto", "logs", "time", "last"]), default="auto", show_default=True,
              help="Fold by log (auto with two logs or more), by time blocks (auto with one log), or 'last': "
                   "the first part of each log fits, the last part (--holdout) scores.")
@click.option("--holdout", type=float, default=0.5, show_default=True,
              help="With --cv last: the fraction of each log's counted samples, at its end, that scores.")
@click.option("--iterations", type=int, default=6, show_default=True,
              help="Levenberg-Marquardt iterations per stage: the evaluation budget.")
@engine_option
@console.handle_errors
def command(logs: tuple[Path, ...], out_dir: Path, config_path: Path | None, observers: str, tuning: str,
            rate_hz: float | None, folds: int, cv: str, holdout: float, iterations: int, engine: str) -> int:
    """Fit cornering stiffnesses and Q to LOGS with a reference sideslip (INS lateral_speed or a measured
    sideslip channel); write calibrated vehicle.toml
    and tuning.toml into --out (only when no worse than the start on held-out data)."""
    from filters.tuning import load_tuning
    from sideslip_cli.calibrate import CalibrateOptions, run_calibrate
    from sideslip_cli.out_lock import locked_results_folder

    names = parse_observers(observers)
    unknown = [n for n in names if n not in OBSERVERS]
    if unknown or not names:
        raise UsageError(f"unknown observer(s) {', '.join(unknown) or '(none given)'}",
                         hint=f"choose from {','.join(OBSERVERS)}")
    if cv == "last" and not 0.0 < holdout < 1.0:
        raise UsageError(f"--holdout must be a fraction between 0 and 1, found {holdout}",
                         hint="0.5: the first half fits, the second half scores")
    if folds < 2:
        raise UsageError(f"--folds must be at least 2, found {folds}", hint="cross-validation needs a held-out part")
    if iterations < 1:
        raise UsageError(f"--iterations must be at least 1, found {iterations}")
    check_rate_option(rate_hz)
    if config_path is not None and not config_path.is_file():
        raise UsageError("config file not found", path=config_path)
    load_tuning(tuning)
    options = CalibrateOptions(out_dir=out_dir, config_path=config_path, observers=names, tuning=tuning,
                               rate_hz=rate_hz, folds=folds, cv=cv, holdout=holdout, iterations=iterations,
                               engine=engine)
    existed = out_dir.exists()
    progress = _Progress()
    try:
        with locked_results_folder(out_dir, "calibrate"), console.kernel_compilation_notice(engine):
            outcome = run_calibrate(logs, options, progress)
    except BaseException:
        # refused or failed: nothing of ours stays (a folder made for this run goes again if empty)
        if not existed and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise
    result = outcome.result
    for note in result.notes:
        console.note(note)
    console.info(f"calibrated on {len(logs)} log(s), {result.folds.count} folds by {result.folds.kind}; "
                 f"{result.passes} passes, {result.variant_runs} variant runs, "
                 f"{outcome.elapsed_s:.1f} s wall, {outcome.cpu_s:.1f} s CPU")
    console.info("  cornering stiffness (group)   start N/rad   fitted N/rad   rel. sigma (curvature, folds)")
    for v in result.stiffness:
        kept = "   kept at the start (not determined)" if v.kept_start else ""
        console.info(f"  {v.name:28s} {v.start:12.6g}  {v.value:13.6g}   {v.rel_sigma_curvature:7.1%} {v.rel_sigma_folds:7.1%}"
                     + kept)
    for name, fitted in result.q_scales.items():
        console.info(f"  {name} Q scale: " + ", ".join(f"{v.name} x{v.factor:.3g}" for v in fitted))
    console.info("  held-out RMS sideslip error (deg): observer  start  fitted")
    for name, rms in result.held_out_rms_deg.items():
        console.info(f"    {name:8s} {rms['start']:.4f}  {rms['fitted']:.4f}  ({rms['samples']} samples)")
    console.info(f"wrote {out_dir / 'vehicle.toml'}, {out_dir / 'tuning.toml'}, {out_dir / 'calibration.json'}")
    return 0
