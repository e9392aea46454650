"""``calibrate``: the logs through the pipeline's import, the fit of ``filters.calibration``, and the
calibrated ``vehicle.toml``, ``tuning.toml`` and ``calibration.json`` written into ``--out``.

The logs are read exactly as ``run`` reads them (``pipeline.prepare_setup``, ``import_log``,
``pipeline.prepare``: the same reference sideslip and RMS mask). Every log must use the same
vehicle file: one vehicle is calibrated. vehicle.toml is the user's own file with only the fitted
keys' values changed (comments, layout and every other value kept) and a header naming
calibration.json; tuning.toml is written whole (``filters.tuning.tuning_toml_text``) from the
start tuning with the pooled R and the fitted Q. Files are written only when every asked-for
observer's held-out RMS is no worse than the start's; calibration.json goes last (its presence
marks a finished calibration, and it holds the SHA-256 of the other two).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import time
import tomllib
from dataclasses import asdict, dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from filters.calibration import CalibrationLog, CalibrationResult, calibrate
from filters.calibration_groups import TomlLocation, field_values, stiffness_groups
from filters.errors import ConfigError, SideslipError, UsageError
from filters.layout import OBSERVERS
from filters.vehicle import Vehicle
from sideslip_cli import __version__
from sideslip_cli.pipeline import RunOptions, prepare, prepare_setup, sha256_file, software_versions

CALIBRATION_FILE = "calibration.json"
VEHICLE_FILE = "vehicle.toml"
TUNING_FILE = "tuning.toml"


@dataclass(frozen=True)
class CalibrateOptions:
    out_dir: Path
    config_path: Path | None = None
    observers: tuple[str, ...] = ("laukf",)
    tuning: str = "experiment"
    rate_hz: float | None = None
    folds: int = 3
    cv: str = "auto"                 # auto | logs | time | last
    holdout: float = 0.5             # with cv "last": the fraction of each log that scores
    iterations: int = 6              # Levenberg-Marquardt iterations per stage (the budget)
    engine: str = "auto"


@dataclass
class CalibrateOutcome:
    result: CalibrationResult
    logs: list[dict[str, str]]       # path and SHA-256 of every log
    vehicle_path: Path
    written: bool
    refused_reason: str | None
    elapsed_s: float
    cpu_s: float


class CalibrationRefused(SideslipError):
    """The fit is worse than the start on held-out data: nothing is written (exit 1)."""


def load_logs(logs: Sequence[Path], options: CalibrateOptions,
              progress: Callable[[str], None] | None = None) -> tuple[list[CalibrationLog], Any, list[dict[str, str]]]:
    """(logs made ready, their shared setup, [{"path", "sha256"}]). Raises for any log that cannot be
    read (a calibration needs all of its logs) and when the logs name different vehicle files."""
    from formats.importer import import_log

    run_options = RunOptions(config_path=options.config_path, tuning=options.tuning, rate_hz=options.rate_hz,
                             observers=options.observers)
    ready: list[CalibrationLog] = []
    unusable: list[Path] = []
    hashes: list[dict[str, str]] = []
    first = None
    from plant.export_csv import is_truth_csv

    truths = [str(p) for p in map(Path, logs) if is_truth_csv(p)]
    if truths:
        # a shell glob such as day1/*.csv also takes simulate's truth.csv: say what it is, before any work
        raise UsageError(f"{', '.join(truths)}: a truth table of sideslip-cli simulate, not a log",
                         hint="leave it out (batch skips such files; a glob such as day1/*_kmh*.csv takes the logs only)")
    for number, log in enumerate(logs, start=1):
        log = Path(log)
        if not log.is_file():
            raise SideslipError("log file not found", path=log, hint="check the path")
        digest = sha256_file(log)
        twin = next((h["path"] for h in hashes if h["sha256"] == digest), None)
        if twin is not None:
            # a log given twice (or a copy) would be held out against itself: the held-out RMS would be
            # a training RMS, and the folds would agree by construction
            raise UsageError(f"{log}: the same log as {twin} (identical SHA-256); cross-validation would hold it "
                             "out against itself", hint="give each log once")
        hashes.append({"path": str(log), "sha256": digest})
        if progress is not None:
            progress(f"reading {log.name} ({number}/{len(logs)})")
        setup = prepare_setup(log, run_options)
        if first is None:
            first = setup
        elif (Path(setup.config.vehicle_path).resolve() != Path(first.config.vehicle_path).resolve()
              and sha256_file(Path(setup.config.vehicle_path)) != sha256_file(Path(first.config.vehicle_path))):
            # another vehicle file: another vehicle (a byte-identical copy beside each log, as simulate
            # writes them, is the same one)
            raise UsageError(f"{log}: its sideslip.toml names {setup.config.vehicle_path}, the first log's "
                             f"{first.config.vehicle_path}, and the two differ",
                             hint="calibrate the logs of one vehicle together")
        aligned = import_log(log, setup.config, rate_hz=options.rate_hz or setup.config.rate_hz,
                             wheel_radius_m=setup.vehicle.rolling_radius)
        p = prepare(aligned, setup)
        if not p.valid.any():
            unusable.append(log)      # every such log is named at once, after reading them all
            continue
        ready.append(CalibrationLog(name=log.name, time_s=p.time_s, channels=p.observer_channels,
                                    beta_ref_rad=p.beta_ref_rad, valid=p.valid,
                                    min_speed_m_s=setup.config.min_speed_m_s))
    if unusable:
        shown = ", ".join(str(p) for p in unusable)
        raise SideslipError(f"no sample counts for the RMS in {len(unusable)} of {len(logs)} log(s) (no reference "
                            f"sideslip: lateral_speed or sideslip missing or empty, or all below min_speed): {shown}",
                            hint="calibrate needs the INS on every log: leave those out, or map lateral_speed "
                                 "in their sideslip.toml")
    names = [r.name for r in ready]
    if len(set(names)) != len(names):   # fold descriptions name logs: keep them apart
        ready = [CalibrationLog(**{**r.__dict__, "name": h["path"]}) for r, h in zip(ready, hashes)]
    return ready, first, hashes


# ---- vehicle.toml: the user's file with the fitted keys changed --------------------------------
_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\" ]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^(\s*)([A-Za-z0-9_\-]+)(\s*=\s*)([^#\s][^#]*?)(\s*(#.*)?)$")


def _number_text(value: float) -> str:
    return f"{value:.9g}" if "e" in f"{value:.9g}" or "." in f"{value:.9g}" else f"{value:.9g}.0"


def rewrite_vehicle_toml(text: str, values: dict[TomlLocation, float], header: Sequence[str] = ()) -> str:
    """``text`` (a vehicle.toml) with the value of each located key replaced, everything else kept;
    ``header`` lines are put on top as comments. Raises ConfigError when a key is not found or when
    the result does not read back with exactly those keys changed."""
    lines = text.splitlines(keepends=True)
    table, seen = "", {}
    done: set[TomlLocation] = set()
    for i, line in enumerate(lines):
        m = _HEADER.match(line.rstrip("\r\n"))
        if m:
            table = m.group(2).replace('"', "").strip()
            seen[table] = seen.get(table, -1) + 1
            continue
        m = _KEY.match(line.rstrip("\r\n"))
        if not m:
            continue
        for loc, value in values.items():
            if loc.table == table and loc.key == m.group(2) and loc.index == seen.get(table, 0):
                end = line[len(line.rstrip("\r\n")):]
                lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{_number_text(value)}{m.group(5)}{end}"
                done.add(loc)
    missing = [loc for loc in values if loc not in done]
    if missing:
        raise ConfigError("cannot find " + ", ".join(f"[{l.table}] {l.key}" for l in missing) + " to rewrite",
                          hint="write the key on its own line as `key = value` in the vehicle file")
    out = "".join(f"# {h}\n" if h else "#\n" for h in header) + "".join(lines)
    # read back: exactly the located keys differ, each now holding its value (any table layout)
    before, after = _leaves(tomllib.loads(text)), _leaves(tomllib.loads(out))
    changed = {path for path in set(before) | set(after) if before.get(path) != after.get(path)}
    wanted = sorted(float(_number_text(v)) for v in values.values())
    got = sorted(float(after[path]) for path in changed if path in after)
    if (len(changed) != len(values) or any(path[-1] not in {l.key for l in values} for path in changed)
            or not all(math.isclose(g, w, rel_tol=1e-12) for g, w in zip(got, wanted))):
        raise ConfigError("rewriting the vehicle file would change more or other than the fitted keys",
                          hint="report it with the vehicle file")
    return out


def _leaves(node: Any, path: tuple = ()) -> dict[tuple, Any]:
    """Every value of a parsed TOML document by its path (table names, array indices, key)."""
    if isinstance(node, dict):
        out: dict[tuple, Any] = {}
        for key, value in node.items():
            out.update(_leaves(value, path + (key,)))
        return out
    if isinstance(node, list) and node and all(isinstance(v, dict) for v in node):
        out = {}
        for i, value in enumerate(node):
            out.update(_leaves(value, path + (i,)))
        return out
    return {path: node}


# variant-steps of a calibration per counted log step and LM iteration (two stages, ~four fits of
# ~six variants over two passes), for the engine choice only
VARIANT_STEPS_PER_STEP_AND_ITERATION = 50


def calibration_engine(options: CalibrateOptions, logs: Sequence[CalibrationLog]) -> tuple[str, str | None]:
    """The engine to calibrate on: ``run``'s rule (``pipeline.engine_for_log``) applied to the
    calibration's whole work, so that a small calibration on unbuilt kernels runs on numpy."""
    from sideslip_cli.pipeline import engine_for_log

    steps = sum(len(log.time_s) for log in logs) * options.iterations * VARIANT_STEPS_PER_STEP_AND_ITERATION
    return engine_for_log(options.engine, ("kf",) + tuple(options.observers), steps)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _fitted_json(values) -> list[dict[str, Any]]:
    return [{"name": v.name, "start": v.start, "fitted": v.value, "factor": v.factor, "unit": v.unit,
             "relative_sigma_curvature": _finite(v.rel_sigma_curvature),
             "relative_sigma_folds": _finite(v.rel_sigma_folds), "fold_values": v.fold_values,
             "kept_start": v.kept_start, "fitted_factor_not_applied": v.fitted_factor} for v in values]


# a relative uncertainty above this (1000 %) is written as "not determined": the objective is flat
UNDETERMINED_REL_SIGMA = 10.0


def _uncertainty_text(v) -> str:
    if v.kept_start:
        return (f"kept at the start: not determined by the logs (+-{v.rel_sigma_curvature:.0%} curvature; "
                f"the fit's x{v.fitted_factor:.3g} not applied)" if math.isfinite(v.rel_sigma_curvature) else
                f"kept at the start: not determined by the logs (flat objective; the fit's x{v.fitted_factor:.3g} "
                "not applied)")
    parts = []
    if math.isfinite(v.rel_sigma_curvature) and v.rel_sigma_curvature <= UNDETERMINED_REL_SIGMA:
        parts.append(f"+-{v.rel_sigma_curvature:.1%} (curvature)")
    else:
        parts.append("not determined by the logs (flat objective)")
    if math.isfinite(v.rel_sigma_folds):
        parts.append(f"+-{v.rel_sigma_folds:.1%} (folds)")
    return ", ".join(parts)


def run_calibrate(logs: Sequence[Path], options: CalibrateOptions,
                  progress: Callable[[str], None] | None = None) -> CalibrateOutcome:
    """Read, fit, check on held-out data and (if no worse) write DIR/vehicle.toml, tuning.toml,
    calibration.json. Raises :class:`CalibrationRefused` (exit 1, nothing written) when an
    observer's held-out RMS after the fit is worse than the start's."""
    from filters.tuning import tuning_toml_text
    from reports.atomic import atomic_write_files

    started, cpu0 = time.perf_counter(), time.process_time()
    ready, setup, hashes = load_logs(logs, options, progress)
    vehicle_path = Path(setup.config.vehicle_path)
    check_out_folder(Path(options.out_dir), vehicle_path, options.tuning)
    start_vehicle: Vehicle = setup.vehicle
    engine, note = calibration_engine(options, ready)
    if note is not None and progress is not None:
        progress(note)
    result = calibrate(ready, start_vehicle, setup.tuning, options.observers, folds=options.folds, cv=options.cv,
                       holdout=options.holdout,
                       iterations=options.iterations, engine=engine, progress=progress)
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu0
    worse = result.worse_observers()
    if worse:
        figures = "; ".join(f"{o} {result.held_out_rms_deg[o]['fitted']:.4f} deg against {result.held_out_rms_deg[o]['start']:.4f} deg"
                            for o in worse)
        raise CalibrationRefused(
            f"calibration refused: the fit is worse than the start on held-out data ({figures}); nothing written",
            path=options.out_dir, hint="add logs (linear-range manoeuvres with the INS), or keep the start files")

    created = datetime.now(timezone.utc).isoformat(timespec="seconds")
    out = Path(options.out_dir)
    groups = stiffness_groups(start_vehicle)
    values: dict[TomlLocation, float] = {}
    kept = {v.name for v in result.stiffness if v.kept_start}
    for group in groups:
        if group.name in kept:
            continue            # not determined by the logs: the user's value stays as written
        for loc, value in zip(group.locations, field_values(result.vehicle, group)):
            values[loc] = value
    header = [f"Calibrated by sideslip-cli {__version__} calibrate, {created}, from {vehicle_path.name}:",
              f"only the adaptive groups' cornering stiffnesses changed; provenance in {CALIBRATION_FILE}."]
    for v in result.stiffness:
        header.append(f"  {v.name}: {v.start:.6g} -> {v.value:.6g} N/rad (group), {_uncertainty_text(v)}")
    vehicle_text = rewrite_vehicle_toml(vehicle_path.read_text(encoding="utf-8"), values, header)
    tuning_header = [f"Calibrated by sideslip-cli {__version__} calibrate, {created}, from tuning {options.tuning!r};",
                     f"provenance in {CALIBRATION_FILE}. R: the logs' own sensor noise (filters/noise.py), median",
                     "over the logs. Q: the start's, scaled per state kind:"]
    for name, fitted in result.q_scales.items():
        for v in fitted:
            header_line = f"  {name} {v.name}: x {v.factor:.4g}, {_uncertainty_text(v)}"
            tuning_header.append(header_line)
    # the observers whose Q was fitted: run and batch say which others run on this file uncalibrated
    # and the vehicle file it was fitted with: run warns when the file is used with another
    calibrated = replace(result.tuning, calibrated_for=tuple(o for o in OBSERVERS if o in result.q_scales),
                         calibrated_vehicle_sha256=hashlib.sha256(vehicle_text.encode("utf-8")).hexdigest())
    tuning_text = tuning_toml_text(calibrated, "\n".join(tuning_header))
    record = {
        "sideslip_cli_version": __version__,
        "created_utc": created,
        "method": {
            "objective": "least squares of the first unit's sideslip error against the reference sideslip "
                         "(run's: INS lateral_speed when mapped, else the measured sideslip channel) over the RMS "
                         "mask of the fitting folds",
            "stiffness": "Levenberg-Marquardt on log factors of each adaptive group's nominal stiffness, inner "
                         "observer kf with every following unit's sensors withheld (their yaw-rate gyros a "
                         "further residual)",
            "q": "Levenberg-Marquardt on log factors of Q per state kind, per observer, with the fold's vehicle",
            "r": "sensor noise from the logs (filters/noise.py), median over the logs; not searched",
            "uncertainty": "curvature: sigma^2 (J^T J)^-1 with an effective sample count from the residuals' "
                           "lag-one autocorrelation; folds: standard deviation of the folds' log factors",
            "iterations_per_stage": options.iterations,
            "engine": options.engine,
        },
        "logs": hashes,
        "config": str(setup.config_path),
        "start_vehicle": {"path": str(vehicle_path), "sha256": sha256_file(vehicle_path)},
        "start_tuning": options.tuning,
        "observers": list(options.observers),
        "folds": {"kind": result.folds.kind, "count": result.folds.count,
                  "held_out": list(result.folds.description)},
        "stiffness": _fitted_json(result.stiffness),
        "q_scales": {k: _fitted_json(v) for k, v in result.q_scales.items()},
        "measurement_noise": result.noise,
        "held_out_rms_deg": result.held_out_rms_deg,
        "training_rms_deg_all_data": result.training_rms_deg,
        "notes": result.notes,
        "passes": result.passes,
        "variant_runs": result.variant_runs,
        "timing_s": {"wall": elapsed, "cpu": cpu},
        "outputs": {VEHICLE_FILE: hashlib.sha256(vehicle_text.encode()).hexdigest(),
                    TUNING_FILE: hashlib.sha256(tuning_text.encode()).hexdigest()},
        "versions": software_versions(),
    }
    # what is written must read back as a vehicle and a tuning (the contract with run and batch):
    # checked on the texts, before anything is in place
    from filters.tuning import tuning_from_mapping
    from filters.vehicle import vehicle_from_mapping

    vehicle_from_mapping(tomllib.loads(vehicle_text), out / VEHICLE_FILE)
    tuning_from_mapping(tomllib.loads(tuning_text), str(out / TUNING_FILE))
    # the three files whole before any is renamed into place (an interruption while writing leaves an
    # earlier calibration whole), calibration.json last, an earlier one removed first: until the new
    # one is in place the folder is not a finished calibration
    atomic_write_files(out, {VEHICLE_FILE: vehicle_text.encode("utf-8"), TUNING_FILE: tuning_text.encode("utf-8"),
                             CALIBRATION_FILE: (json.dumps(record, indent=2, default=_json_default) + "\n").encode("utf-8")},
                       marker=CALIBRATION_FILE)
    return CalibrateOutcome(result, hashes, vehicle_path, True, None, elapsed, cpu)


def earlier_outputs(out_dir: Path) -> dict[str, str]:
    """{file name: SHA-256} of the files an earlier calibration wrote into ``out_dir`` (its
    calibration.json's ``outputs``); empty without a readable one."""
    try:
        record = json.loads((out_dir / CALIBRATION_FILE).read_text(encoding="utf-8"))
        outputs = record.get("outputs", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return {str(k): str(v) for k, v in outputs.items()} if isinstance(outputs, dict) else {}


def check_out_folder(out_dir: Path, vehicle_path: Path, tuning: str) -> None:
    """Raise UsageError (exit 2, before any fit) when writing into ``out_dir`` would replace a file
    the user gave: the start vehicle file or tuning file themselves, or a vehicle.toml / tuning.toml
    that no earlier calibration there wrote (its calibration.json records what it wrote). A
    calibration's own earlier results are replaced, whole."""
    import hashlib

    from filters.tuning import PRESETS

    given = {VEHICLE_FILE: ("the start vehicle file", vehicle_path)}
    if tuning not in PRESETS:
        given[TUNING_FILE] = ("the start tuning file (--tuning)", Path(tuning))
    earlier = earlier_outputs(out_dir)
    for name in (VEHICLE_FILE, TUNING_FILE):
        target = out_dir / name
        if not target.exists():
            continue
        what, source = given.get(name, (None, None))
        if source is not None and source.exists() and target.resolve() == source.resolve():
            raise UsageError(f"--out {out_dir} holds {what} {source}: the calibrated {name} would replace the file "
                             "it is calibrated from", hint="choose another --out (a new folder)")
        try:
            digest = hashlib.sha256(target.read_bytes()).hexdigest()
        except OSError:
            digest = None
        if digest is None or earlier.get(name) != digest:
            raise UsageError(f"calibrate --out would replace this {name}, which no calibration wrote (the folder's "
                             f"{CALIBRATION_FILE} does not record it)",
                             path=target, hint="choose another --out (a new folder), or move that file")


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON: {type(value).__name__}")
