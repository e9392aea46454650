"""``sensitivity``: sideslip RMS against swept vehicle parameters (the paper's Section 6, Figure 15).

The log is imported once; for each parameter the chosen observer runs over all its variants in one
batched pass (``filters.driver.run_observer_batch``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from filters.errors import ConfigError, UsageError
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


def run_sensitivity(log: Path, options: RunOptions, parameters: Sequence[str] | None = None,
                    factors: Sequence[float] = DEFAULT_FACTORS, observer: str = "laukf") -> SensitivityResult:
    from formats.importer import import_log
    from filters.driver import run_observer_batch
    from reports.atomic import atomic_directory
    from reports.sensitivity_plot import write_sensitivity_plots

    log = Path(log)
    setup = prepare_setup(log, options)
    parameters = tuple(parameters) if parameters else default_parameters(setup.vehicle)
    for name in parameters:
        _base_value(setup.vehicle, name)
    aligned = import_log(log, setup.config, rate_hz=options.rate_hz or setup.config.rate_hz,
                         wheel_radius_m=setup.vehicle.rolling_radius)
    ready = prepare(aligned, setup)
    # run's rule for the engine, on the whole sweep: on kernels not built yet, a short one runs on numpy
    engine, engine_note = engine_for_log(options.engine, (observer,), len(ready.time_s) * len(parameters),
                                         variants=len(factors))
    manoeuvre_name, group = manoeuvre_label(log, ready.manoeuvre)
    rows = []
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
        runs = run_observer_batch(observer, variants, setup.tuning, ready.time_s, ready.observer_channels,
                                  min_speed_m_s=setup.config.min_speed_m_s, engine=engine)
        traces[name] = {}
        for factor, run in zip(factors, runs):
            error = np.degrees(wrap_angle_rad(run.beta1_rad - ready.beta_ref_rad))
            row = rms_row(log.name, manoeuvre_name, group, observer, ready.time_s, error, ready.valid)
            rows.append({"parameter": name, "factor": factor, "value": base * factor, **row})
            traces[name][factor] = np.degrees(run.beta1_rad)
    table = pd.DataFrame(rows)
    out_dir = Path(options.out_dir) / f"{fit_folder_name(result_name(log))}.sensitivity"
    with atomic_directory(out_dir) as tmp:
        table.to_csv(tmp / "sensitivity.csv", index=False, float_format="%.9g")
        if options.plots:
            write_sensitivity_plots(tmp / "sensitivity.pdf", ready.time_s, np.degrees(ready.beta_ref_rad),
                                    traces, table, title=f"{manoeuvre_name} - {log.name} ({observer})",
                                    unit1=setup.vehicle.units[0].name)
    return SensitivityResult(table, ready.time_s, np.degrees(ready.beta_ref_rad), traces, out_dir, engine_note)
