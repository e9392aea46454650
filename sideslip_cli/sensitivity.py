"""``sensitivity``: sideslip RMS against swept vehicle parameters (the paper's Section 6, Figure 15).

The log is imported once; for each parameter the chosen observer runs over all its variants in one
batched pass (``filters.driver.run_observer_batch``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from filters.errors import ConfigError, EstimationError, SideslipError, UsageError
from filters.reference import wrap_angle_rad
from sideslip_cli.pipeline import (RunOptions, engine_for_log, fit_folder_name, manoeuvre_label, prepare, prepare_setup,
                                   result_name, rms_row)

# The paper's three: trailer yaw inertia, trailer sprung-mass roll inertia, trailer CoG height.
DEFAULT_PARAMETERS = ("trailer.yaw_inertia", "trailer.roll_inertia", "trailer.roll_axis_to_cog")
DEFAULT_FACTORS = (0.4, 0.7, 1.0, 1.3, 1.6)   # +-60 % as in Figure 15


@dataclass
class SensitivityResult:
    table: pd.DataFrame                        # parameter, factor, value, observer, rms_deg, max_abs_deg, samples
    time_s: np.ndarray
    beta_ref_deg: np.ndarray
    traces: dict[str, dict[float, np.ndarray]]  # parameter -> factor -> beta estimate, deg
    out_dir: Path
    note: str | None = None                    # for the user: why the sweep ran on the numpy engine
    failures: list[str] = field(default_factory=list)   # one line per variant that diverged


def default_parameters(vehicle) -> tuple[str, ...]:
    """The paper's three on a vehicle of the [tractor]/[trailer] form; on the general form the same
    three of the last unit (yaw inertia, roll inertia, CoG height above its roll axis), or for a
    planar last unit its yaw inertia and the cornering stiffness of each adaptive group."""
    if vehicle.legacy is not None:
        return DEFAULT_PARAMETERS
    n = len(vehicle.units)
    if vehicle.units[-1].roll is not None:
        return (f"unit{n}.yaw_inertia", f"unit{n}.roll_inertia", f"unit{n}.roll_axis_to_cog")
    return (f"unit{n}.yaw_inertia", *(f"group.{g}.cornering_stiffness_scale" for g in vehicle.adaptive_groups))


def _base_value(vehicle, name: str) -> float:
    """The value of a dotted parameter name (either form's names; a group scale is 1.0)."""
    import re

    parts = name.split(".")
    unit = re.fullmatch(r"unit(\d+)", parts[0])
    coupling = re.fullmatch(r"coupling(\d+)", parts[0])
    value = None
    if parts[0] == "group" and len(parts) == 3 and parts[2] == "cornering_stiffness_scale" \
            and parts[1] in vehicle.adaptive_groups:
        value = 1.0
    elif unit and 1 <= int(unit.group(1)) <= len(vehicle.units) and len(parts) in (2, 3):
        spec = vehicle.units[int(unit.group(1)) - 1]
        axle = re.fullmatch(r"axle(\d+)", parts[1]) if len(parts) == 3 else None
        if axle and 1 <= int(axle.group(1)) <= len(spec.axles):
            value = getattr(spec.axles[int(axle.group(1)) - 1], parts[2], None)
        elif len(parts) == 2:
            value = getattr(spec, parts[1], None)
            if value is None and spec.roll is not None:
                value = getattr(spec.roll, parts[1], None)
    elif coupling and 1 <= int(coupling.group(1)) <= len(vehicle.couplings) and parts[1:] == ["roll_stiffness"]:
        value = vehicle.couplings[int(coupling.group(1)) - 1].roll_stiffness
    elif parts[0] == "tyre" and len(parts) == 2 and vehicle.tyre is not None:
        value = getattr(vehicle.tyre, parts[1], None)
    elif vehicle.legacy is not None and len(parts) == 2:
        value = getattr(getattr(vehicle.legacy, parts[0], None), parts[1], None)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UsageError(f"unknown vehicle parameter {name!r}",
                         hint="use a dotted vehicle.toml name such as unit2.yaw_inertia, unit1.axle1.cornering_stiffness, "
                              "coupling1.roll_stiffness, group.<name>.cornering_stiffness_scale (or trailer.yaw_inertia "
                              "on the [tractor]/[trailer] form)")
    return float(value)


def check_grid(parameters: Sequence[str], factors: Sequence[float]) -> None:
    """UsageError (exit 2, before the log is read) for a grid that cannot be swept: no factor, a
    factor that is not a positive finite number, or a parameter or factor given twice (the table
    has one row per parameter and factor)."""
    factors = list(factors)
    if not factors:
        raise UsageError("--factors is empty: nothing to sweep", hint="give multipliers such as 0.4,0.7,1,1.3,1.6")
    bad = [f for f in factors if not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0)]
    if bad:
        raise UsageError(f"--factors must be positive finite multipliers of the nominal value, found {bad[0]!r}")
    for what, values in (("--factors", [f"{f:g}" for f in factors]), ("--parameter", list(parameters))):
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise UsageError(f"{what} gives {', '.join(twice)} more than once",
                             hint="give each value once (the table has one row per parameter and factor)")


def _guarded_runs(observer, variants, tuning, time_s, channels, min_speed_m_s, engine):
    """(run or None, failure or None) per variant: a variant whose state is not finite somewhere,
    or whose run raises a numerical error, is a failure of that variant only (``run``'s rule for an
    observer, pipeline.run_observer_guarded); the batched run is retried one variant at a time
    when it raises."""
    import numpy.linalg

    from filters.driver import run_observer_batch

    def checked(run):
        bad = ~np.isfinite(run.states).all(axis=1)
        if bad.any():
            return None, f"diverged: non-finite state from t = {float(run.time_s[int(np.argmax(bad))]):.2f} s"
        return run, None

    try:
        runs = run_observer_batch(observer, variants, tuning, time_s, channels, min_speed_m_s=min_speed_m_s,
                                  engine=engine)
        return [checked(run) for run in runs]
    except SideslipError:
        raise
    except (numpy.linalg.LinAlgError, ArithmeticError):
        pass
    out = []
    for variant in variants:
        try:
            out.append(checked(run_observer_batch(observer, [variant], tuning, time_s, channels,
                                                  min_speed_m_s=min_speed_m_s, engine=engine)[0]))
        except SideslipError:
            raise
        except (numpy.linalg.LinAlgError, ArithmeticError) as exc:
            out.append((None, f"numerical failure ({type(exc).__name__}: {exc})"))
    return out


def run_sensitivity(log: Path, options: RunOptions, parameters: Sequence[str] | None = None,
                    factors: Sequence[float] = DEFAULT_FACTORS, observer: str = "laukf") -> SensitivityResult:
    from formats.importer import import_log
    from reports.atomic import atomic_directory
    from reports.sensitivity_plot import write_sensitivity_plots

    log = Path(log)
    if parameters:
        check_grid(parameters, factors)
    setup = prepare_setup(log, options)
    parameters = tuple(parameters) if parameters else default_parameters(setup.vehicle)
    check_grid(parameters, factors)
    for name in parameters:
        _base_value(setup.vehicle, name)
    aligned = import_log(log, setup.config, rate_hz=options.rate_hz or setup.config.rate_hz,
                         wheel_radius_m=setup.vehicle.rolling_radius)
    ready = prepare(aligned, setup)
    if not np.any(ready.valid):
        # every RMS of the sweep would be empty: say why instead of a table of NaN
        raise EstimationError("no sample counts for the RMS (no reference sideslip: lateral_speed or sideslip "
                              "missing or empty, or every sample below min_speed): nothing to compare the variants by",
                              path=log, hint="sensitivity needs a log with the INS (sideslip-cli inspect shows what resolves)")
    # run's rule for the engine, on the whole sweep: on kernels not built yet, a short one runs on numpy
    engine, engine_note = engine_for_log(options.engine, (observer,), len(ready.time_s) * len(parameters),
                                         variants=len(factors))
    manoeuvre_name, group = manoeuvre_label(log, ready.manoeuvre)
    rows = []
    failures: list[str] = []
    traces: dict[str, dict[float, np.ndarray]] = {}
    for name in parameters:
        base = _base_value(setup.vehicle, name)
        variants = []
        for f in factors:
            try:
                variants.append(setup.vehicle.with_changes(**{name: base * f}))
            except ConfigError as exc:
                raise UsageError(
                    f"{name} x {f:g} = {base * f:g} is not a physical vehicle ({exc.message})",
                    hint="choose --factors that keep the vehicle physical",
                ) from None
        runs = _guarded_runs(observer, variants, setup.tuning, ready.time_s, ready.observer_channels,
                             setup.config.min_speed_m_s, engine)
        traces[name] = {}
        for factor, (run, failure) in zip(factors, runs):
            if run is None:
                # no RMS over the part before it diverged: that would look better than the others
                beta = np.full(ready.time_s.shape, np.nan)
                failures.append(f"{name} x {factor:g}: {failure}")
            else:
                beta = run.beta1_rad
            error = np.degrees(wrap_angle_rad(beta - ready.beta_ref_rad))
            row = rms_row(log.name, manoeuvre_name, group, observer, ready.time_s, error, ready.valid)
            rows.append({"parameter": name, "factor": factor, "value": base * factor, **row,
                         "failure": failure or ""})
            traces[name][factor] = np.degrees(beta)
    if failures and len(failures) == len(rows):
        raise EstimationError(f"{observer} diverged on every variant of the sweep ({failures[0]})", path=log,
                              hint="check the log with sideslip-cli run first")
    table = pd.DataFrame(rows)
    out_dir = Path(options.out_dir) / f"{fit_folder_name(result_name(log))}.sensitivity"
    with atomic_directory(out_dir) as tmp:
        table.to_csv(tmp / "sensitivity.csv", index=False, float_format="%.9g")
        if options.plots:
            write_sensitivity_plots(tmp / "sensitivity.pdf", ready.time_s, np.degrees(ready.beta_ref_rad),
                                    traces, table, title=f"{manoeuvre_name} - {log.name} ({observer})",
                                    unit1=setup.vehicle.units[0].name)
    return SensitivityResult(table, ready.time_s, np.degrees(ready.beta_ref_rad), traces, out_dir, engine_note,
                             failures)
