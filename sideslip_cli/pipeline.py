"""One log through the whole chain: import and align -> slips and reference -> observers -> results.

This is the single path ``run``, ``batch`` and ``sensitivity`` share. It never raises for a problem
with one log: :func:`process_log` returns a :class:`LogOutcome` naming the stage that failed and why,
so a batch carries on. Problems with the command line itself (unknown observer, missing tuning
file, --config that does not exist) are checked once, up front, by :func:`check_options`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import time
import traceback
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from filters.errors import ConfigError, SideslipError, UsageError, os_error_text
from filters.layout import (CANONICAL_CHANNELS, LATERAL_SPEED_CHANNEL, OBSERVERS, SIDESLIP_CHANNEL, SPEED_CHANNEL,
                            SENSOR_KINDS, STEER_CHANNEL, UNIT_CHANNEL_PREFIXES, canonical_unit,
                            is_wheel_speed_channel)
from filters.plausibility import checks_summary, findings_of, nis_check, pre_estimation_checks, reference_sign_check
from filters.estimate_stats import beta_sd_deg
from filters.reference import SHORT_RMS_SPAN_S, axle_slips, reference_sideslip, rms_mask, rms_stats, wrap_angle_rad
from filters.vehicle import Vehicle, load_vehicle
from reports.log_results import (FAILURE_COLUMN, RMS_COLUMNS, RMS_FILE, read_rms_csv, sd_column, smoothed_columns,
                                 smoothed_observer)
from sideslip_cli import __version__

UNIT_TAGS = {"m/s": "m_s", "rad": "rad", "rad/s": "rad_s", "m/s^2": "m_s2"}


@dataclass(frozen=True)
class RunOptions:
    """What ``run`` and ``batch`` were asked to do (the shared options of docs/interfaces.md, "Commands")."""

    out_dir: Path = Path("sideslip-out")
    config_path: Path | None = None        # None: the nearest sideslip.toml of each log
    observers: tuple[str, ...] = OBSERVERS
    tuning: str = "experiment"             # preset name or a TOML path
    rate_hz: float | None = None           # None: the config's rate
    plots: bool = True
    force: bool = True                     # False: skip logs whose finished result is current
    verbose: bool = False
    engine: str = "auto"                   # filters.compiled: auto | numpy | compiled (same results)
    strict: bool = False                   # a plausibility finding fails the log (its result is still written)
    smooth: bool = False                   # also the smoothed estimates (filters.smoothing), numpy forward pass


# The default engine ("auto") compiles the observer kernels (numba) the first time they are used,
# which takes minutes on 2 cores, while the numpy reference runs a short log in seconds with the
# same results to rounding. So a log on "auto" whose kernels are not in numba's cache yet runs on
# the numpy engine unless its estimated numpy time exceeds COMPILE_PAYS_OFF_S; `--engine compiled`
# builds them on request. Per-step costs of the numpy reference on one 100 Hz log, s (the
# observers benchmark, benchmarks/observers.py, rounded up).
COMPILE_PAYS_OFF_S = 60.0
NUMPY_STEP_COST_S = {"kf": 80e-6, "laekf": 280e-6, "laukf": 200e-6, "laukfe": 270e-6, "fukf": 360e-6}
KERNELS_NOT_BUILT_NOTE = ("the compiled observer kernels are not built yet, and this log is short: it runs on the "
                          "numpy engine (same results to rounding). Build them once with `--engine compiled` "
                          "(a few minutes) for runs several times faster; long logs build them by themselves")


SMOOTH_ENGINE_NOTE = ("--smooth: the observers run on the numpy engine (the smoother needs every step's full "
                      "covariance and prediction, which the compiled kernels do not return)")
SMOOTH_COMPILED_NOTE = ("--smooth: the causal estimates come from the compiled kernels; the smoother's forward "
                        "pass runs again on the numpy engine (it needs every step's full covariance)")


def engine_for_log(engine: str, observers: Sequence[str], steps: int, variants: int = 1) -> tuple[str, str | None]:
    """(engine to run this log on, a note for the user or None); see COMPILE_PAYS_OFF_S.
    ``steps``: samples of the log times the passes over it; ``variants``: the batch's size (a
    batch of UKF variants may need the lanes kernel too)."""
    if engine != "auto":
        return engine, None
    from filters.compiled import numba_version

    if numba_version() is None:
        return engine, None
    from filters.compiled.engine import kernels_cached

    if kernels_cached(observers, variants):
        return engine, None
    numpy_s = steps * variants * sum(NUMPY_STEP_COST_S.get(name, max(NUMPY_STEP_COST_S.values())) for name in observers)
    if numpy_s < COMPILE_PAYS_OFF_S:
        return "numpy", KERNELS_NOT_BUILT_NOTE
    return engine, None


@dataclass
class LogOutcome:
    """What happened to one log. ``status`` is "done", "skipped" (result current) or "failed"."""

    log: Path
    status: str
    result_dir: Path | None = None
    rms: list[dict[str, Any]] = field(default_factory=list)
    stage: str | None = None
    reason: str | None = None
    exit_status: int = 0
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)     # remarks for the user (stderr, not with -q)
    elapsed_s: float = 0.0
    traceback: str | None = None
    findings: list[str] = field(default_factory=list)   # plausibility findings (docs/checks.md), one line each
    estimates: dict[str, Any] = field(default_factory=dict)   # summary.json "estimates" (estimates_summary)

    @property
    def without_reference(self) -> bool:
        """A result whose RMS counted no sample (no reference sideslip in the window): its table row
        is empty, and what the estimates say on their own is in ``estimates``."""
        return bool(self.rms) and not any(int(row.get("samples") or 0) for row in self.rms)


def check_rate_option(rate_hz: float | None) -> None:
    """UsageError (exit 2) unless ``--rate`` is absent or a finite number of Hz in (0, MAX_RATE_HZ]."""
    from formats.config import MAX_RATE_HZ

    if rate_hz is not None and not (0 < rate_hz <= MAX_RATE_HZ):
        raise UsageError(f"--rate must be a number of Hz above 0 and at most {MAX_RATE_HZ:g}, found {rate_hz:g}",
                         hint="the rate of the aligned channels (100 for most logs)")


def uncalibrated_note(tuning, observers: Sequence[str]) -> str | None:
    """The note for observers run on a calibrated tuning file (``Tuning.calibrated_for``) whose Q it
    did not fit: they get the calibration's R (and its vehicle file, if sideslip.toml points at it)
    with their start Q, which can be worse than the start files (docs/test-day-calibration.md)."""
    if not tuning.calibrated_for:
        return None
    others = [o for o in observers if o not in tuning.calibrated_for]
    if not others:
        return None
    return (f"{tuning.source}: calibrated for {', '.join(tuning.calibrated_for)} only; {', '.join(others)} run "
            f"with its R and their start Q, which may be worse than before calibrating (calibrate them too "
            f"with --observers, or run --observers {','.join(tuning.calibrated_for)})")


def calibrated_vehicle_matches(tuning, inputs: Sequence[dict[str, Any]]) -> bool | None:
    """Whether this run's vehicle file is the one a calibrated tuning file was fitted with
    (``Tuning.calibrated_vehicle_sha256`` against the SHA-256 of the vehicle input); None when the
    tuning file records none (a preset, a hand-made file, a calibration from before it was recorded)."""
    if not tuning.calibrated_vehicle_sha256:
        return None
    vehicle = next((i for i in inputs if i["role"] == "vehicle"), None)
    return vehicle is not None and vehicle["sha256"] == tuning.calibrated_vehicle_sha256


def other_vehicle_note(tuning, setup_inputs: Sequence[dict[str, Any]]) -> str | None:
    """The note for a calibrated tuning file run with another vehicle file than the one calibrate wrote
    beside it: its R and Q were fitted with that vehicle's stiffnesses (docs/test-day-calibration.md)."""
    if calibrated_vehicle_matches(tuning, setup_inputs) is not False:
        return None
    vehicle = next(i for i in setup_inputs if i["role"] == "vehicle")
    return (f"{tuning.source}: calibrated together with another vehicle file than {vehicle['path']} (the "
            f"vehicle.toml calibrate wrote beside it, SHA-256 {tuning.calibrated_vehicle_sha256[:12]}...); its R and Q "
            "were fitted with that vehicle: point sideslip.toml's vehicle at that file, or calibrate this vehicle")


def check_options(options: RunOptions) -> None:
    """Raise :class:`UsageError`/:class:`ConfigError` (exit 2) for options that cannot work."""
    from filters.tuning import load_tuning

    unknown = [name for name in options.observers if name not in OBSERVERS]
    if unknown or not options.observers:
        raise UsageError(
            f"unknown observer(s) {', '.join(unknown) or '(none given)'}",
            hint=f"choose from {','.join(OBSERVERS)}",
        )
    check_rate_option(options.rate_hz)
    if options.config_path is not None and not options.config_path.is_file():
        raise ConfigError("config file not found", path=options.config_path,
                          hint="give the path of a sideslip.toml, or leave --config out to use the nearest one")
    tuning = load_tuning(options.tuning)
    for name in options.observers:      # a table the file lacks: refused once, not once per log after its import
        tuning.for_observer(name)


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def software_versions() -> dict[str, str]:
    """The versions summary.json records (a new dict each call)."""
    return dict(_installed_versions())


@functools.lru_cache(maxsize=1)
def _installed_versions() -> dict[str, str]:
    """Looked up once per process (importlib.metadata reads the installed distributions: ~40 ms,
    per log in a batch worker otherwise); what is installed does not change during a run."""
    versions = {"sideslip-cli": __version__, "python": platform.python_version()}
    for dist in ("numpy", "scipy", "pandas", "python-can", "cantools", "mcap", "matplotlib", "click"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = "not installed"
    return versions


def result_name(log: Path) -> str:
    """The result folder of a log: its stem (``lc_low_mu.blf.gz`` -> ``lc_low_mu``)."""
    name = log.name
    for suffix in (".gz",):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return Path(name).stem


# A result folder's name in UTF-8 bytes at most: file systems allow 255 bytes per name, and the
# results are written through a hidden ".<name>.tmp-<host>-<pid>-<random>" folder first
# (reports.atomic; up to ~90 bytes more with a 64-byte host name) and sensitivity adds
# ".sensitivity". A 240-byte log name (120 "ä") failed at the write with "File name too long",
# after the whole estimation.
MAX_RESULT_FOLDER_BYTES = 140


def fit_folder_name(name: str) -> str:
    """``name`` itself when it fits MAX_RESULT_FOLDER_BYTES, else its start (cut at a character)
    followed by ``~`` and 10 hex digits of its SHA-256, so that two long names stay apart."""
    raw = name.encode("utf-8")
    if len(raw) <= MAX_RESULT_FOLDER_BYTES:
        return name
    tag = "~" + hashlib.sha256(raw).hexdigest()[:10]
    head = raw[: MAX_RESULT_FOLDER_BYTES - len(tag)].decode("utf-8", errors="ignore").rstrip()
    return head + tag


def result_folder_names(logs: Sequence[Path], root: Path | None = None) -> dict[Path, str]:
    """One result folder name per log, never shared: the log's stem, except that a later log whose
    stem an earlier one already has gets its folder path (relative to ``root``, default the logs'
    common folder) joined by ``__`` in front: ``lc``, ``tuesday__lc``. The same file given twice
    (or by two paths) has one name."""
    logs = [Path(log) for log in logs]
    if root is None:
        parents = [str(log.resolve().parent) for log in logs]
        root = Path(os.path.commonpath(parents)) if parents else Path(".")
    names: dict[Path, str] = {}
    taken: set[str] = set()
    by_file: dict[Path, str] = {}
    for log in logs:
        if log.resolve() in by_file:      # the same file given twice (or by two paths): one folder
            names[log] = by_file[log.resolve()]
            continue
        name = result_name(log)
        if name in taken:
            try:
                parent = log.resolve().parent.relative_to(Path(root).resolve()).as_posix()
            except ValueError:
                parent = log.resolve().parent.as_posix().strip("/")
            base = f"{parent.replace('/', '__')}__{name}" if parent not in ("", ".") else name
            name, k = base, 2
            while name in taken:
                name, k = f"{base}_{k}", k + 1
        name = fit_folder_name(name)
        taken.add(name)
        names[log] = by_file[log.resolve()] = name
    return names


def distinct_logs(logs: Sequence[Path]) -> tuple[list[Path], list[Path]]:
    """(the logs with each file once, in the order given; the repeats left out): a file given twice,
    or by two paths, is one log with one result, not two runs into one folder."""
    seen: set[Path] = set()
    kept: list[Path] = []
    repeats: list[Path] = []
    for log in logs:
        key = Path(log).resolve()
        (repeats if key in seen else kept).append(Path(log))
        seen.add(key)
    return kept, repeats


@dataclass(frozen=True)
class LogSetup:
    """A log's config, vehicle and tuning, with the hashes of every input and the result key."""

    config_path: Path
    config: Any
    vehicle: Vehicle
    tuning: Any
    inputs: list[dict[str, str]]
    key: str


def prepare_setup(log: Path, options: RunOptions, label: str | None = None) -> LogSetup:
    from formats.config import find_config, load_config
    from filters.tuning import load_tuning

    config_path = options.config_path or find_config(log)
    if config_path is None:
        raise ConfigError(
            "no sideslip.toml in the log's folder or any parent",
            path=log, hint="pass --config PATH or run `sideslip-cli init` beside the logs",
        )
    config = load_config(config_path)
    if config.vehicle_path is None:
        raise ConfigError("sideslip.toml names no vehicle file", path=config_path,
                          hint='add `vehicle = "vehicle.toml"` (see `sideslip-cli init`)')
    vehicle = load_vehicle(config.vehicle_path)
    tuning = load_tuning(options.tuning)
    inputs = [
        {"role": "log", "path": str(log), "sha256": sha256_file(log)},
        {"role": "config", "path": str(config_path), "sha256": sha256_file(config_path)},
        {"role": "vehicle", "path": str(config.vehicle_path), "sha256": sha256_file(config.vehicle_path)},
    ]
    for db in config.databases:
        inputs.append({"role": "database", "path": str(db), "sha256": sha256_file(db) if Path(db).is_file() else "missing"})
    tuning_path = Path(options.tuning)
    if tuning_path.suffix == ".toml" and tuning_path.is_file():
        inputs.append({"role": "tuning", "path": str(tuning_path), "sha256": sha256_file(tuning_path)})
    key_material = {
        "version": __version__,
        "inputs": [(i["role"], i["sha256"]) for i in inputs],
        "tuning": options.tuning if not tuning_path.is_file() else "file",
        "observers": list(options.observers),
        "rate_hz": options.rate_hz,
        "label": label or log.name,
        **({"smooth": True} if options.smooth else {}),
    }
    key = hashlib.sha256(json.dumps(key_material, sort_keys=True).encode()).hexdigest()
    return LogSetup(config_path, config, vehicle, tuning, inputs, key)


def parent_config_note(log: Path, config_path: Path, config: Any) -> str | None:
    """A note when the nearest sideslip.toml of ``log`` is in a folder above the log's and names
    no ``[[manoeuvre]]`` of it: perhaps another test day's config, found by walking up (its
    vehicle, channels and signs then apply to this log unseen). None otherwise."""
    log_dir = Path(log).resolve().parent
    config_dir = Path(config_path).resolve().parent
    if config_dir == log_dir or config.manoeuvre_for(log) is not None:
        return None
    try:
        up = len(log_dir.relative_to(config_dir).parts)
    except ValueError:
        return None
    return (f"the logs in {log_dir.name}/ use {config_path}, found {up} folder{'s' if up > 1 else ''} up, which "
            "names none of them in a [[manoeuvre]]: if it is another test day's, put a sideslip.toml beside them "
            "or pass --config")


def is_current(result_dir: Path, key: str, plots: bool) -> bool:
    """A finished result (summary.json is written last) made from the same inputs and options."""
    summary_path = result_dir / "summary.json"
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if summary.get("result_key") != key:
        return False
    needed = ["timeseries.csv", "rms.csv"] + (["plots.pdf"] if plots else [])
    return all((result_dir / name).is_file() for name in needed)


def _channel_column(name: str) -> str:
    return f"{name}_{UNIT_TAGS[canonical_unit(name)]}"


def channel_order(channels: Any) -> list[str]:
    """The aligned channels in timeseries order: the fixed canonical names first (filters.layout
    order), then every wheel speed by unit, axle front to back and side (1fl 1fr 1ml 1mr 1rl ... 2fl)."""
    from filters.layout import WHEEL_SPEED_PATTERN

    def wheel_key(name: str) -> tuple:  # unit, then axle front to back (f, m, r or a, b, c ...), then side
        tag, side = WHEEL_SPEED_PATTERN.fullmatch(name).groups()
        return (tag[0], "fmr".index(tag[1]) if tag[1] in "fmr" else ord(tag[1]), side)

    fixed = [name for name in CANONICAL_CHANNELS if name in channels and not is_wheel_speed_channel(name)]
    wheels = sorted((name for name in channels if canonical_unit(name) and is_wheel_speed_channel(name)), key=wheel_key)
    return fixed + wheels


def observer_extra_states(observer: str, vehicle: Vehicle) -> tuple[str, ...]:
    """The extra states an observer estimates on this vehicle, for the columns of one that failed:
    the vehicle's adaptive groups (``dC_<group>``) for laekf/laukf/laukfe, mu0/mu_ratio/vf for fukf."""
    from filters.tuning import FRICTION_STATES

    if observer in ("laekf", "laukf", "laukfe"):
        return tuple(vehicle.adaptive_state_names)
    if observer == "fukf":
        return tuple(FRICTION_STATES)
    return ()


def extra_state_names(run: Any, vehicle: Vehicle) -> list[tuple[int, str]]:
    """(index, name) of the states of an ObserverRun beyond the vehicle's own (its layout)."""
    own = set(vehicle.layout.state_names)
    return [(i, name) for i, name in enumerate(run.state_names) if name not in own]


def nominal_group_stiffness(vehicle: Vehicle) -> dict[str, float]:
    """Nominal cornering stiffness of each adaptive group, N/rad: the sum of C_alpha(0) of its axles,
    keyed by group name ("1f", "1r", "2" for the paper's vehicle: C1f, C1r, 3 C2)."""
    totals = {name: 0.0 for name in vehicle.adaptive_groups}
    for axle, group in zip(vehicle.axles, vehicle.axle_group):
        totals[vehicle.adaptive_groups[group]] += axle.cornering_stiffness
    return totals


def group_labels(vehicle: Vehicle) -> dict[str, str]:
    """Plot label of each adaptive group by its state suffix ("1f" -> "tractor axle 1f"):
    the unit names and axle tags it holds, so the plots name them as vehicle.toml does."""
    labels: dict[str, str] = {}
    for g, (name, state) in enumerate(zip(vehicle.adaptive_groups, vehicle.adaptive_state_names)):
        members = [i for i, grp in enumerate(vehicle.axle_group) if grp == g]
        units = []
        for i in members:
            unit = vehicle.units[vehicle.axle_unit[i]].name
            if unit not in units:
                units.append(unit)
        tags = ", ".join(vehicle.axle_tags[i] for i in members)
        word = "axle" if len(members) == 1 else "axles"
        labels[state.removeprefix("dC_")] = f"{' + '.join(units)} {word} {tags}" + (
            "" if name == state.removeprefix("dC_") else f' (group "{name}")')
    return labels


def axle_labels(vehicle: Vehicle) -> dict[str, str]:
    """Plot label of each axle tag: "1f: tractor axle 1"."""
    labels = {}
    for i, tag in enumerate(vehicle.axle_tags):
        unit = vehicle.units[vehicle.axle_unit[i]]
        k = sum(1 for j in range(i) if vehicle.axle_unit[j] == vehicle.axle_unit[i]) + 1
        labels[tag] = f"{tag}: {unit.name} axle {k}"
    return labels


def layout_summary(vehicle: Vehicle, channels: Any) -> dict[str, Any]:
    """The vehicle's layout for summary.json: units, axles, adaptive groups, and the channels the
    layout cannot use (a planar unit's roll rate) that the log maps anyway."""
    layout = vehicle.layout
    used = set(layout.measurement_channels)
    sensors = {f"{prefix}_{kind}" for prefix in UNIT_CHANNEL_PREFIXES for kind in SENSOR_KINDS}
    unused = [name for name in channel_order(channels)
              if (name in sensors and name not in used)     # a planar unit's roll rate; a unit it lacks
              or (is_wheel_speed_channel(name) and name.removeprefix("wheel_speed_")[:-1] not in vehicle.axle_tags)]
    return {
        "description": vehicle.layout_name,
        "units": [{"name": u.name, "channel_prefix": lu.prefix, "roll": u.roll is not None,
                   "axles": [tag for tag, k in zip(vehicle.axle_tags, vehicle.axle_unit) if k == i]}
                  for i, (u, lu) in enumerate(zip(vehicle.units, layout.units))],
        "axle_tags": list(vehicle.axle_tags),
        "adaptive_groups": {name: {"state": state, "axles": [t for t, g in zip(vehicle.axle_tags, vehicle.axle_group)
                                                              if vehicle.adaptive_groups[g] == name]}
                            for name, state in zip(vehicle.adaptive_groups, vehicle.adaptive_state_names)},
        "state_names": list(layout.state_names),
        "measurement_channels": list(layout.measurement_channels),
        "unused_channels": unused,
    }


def missing_for_vehicle(missing: dict[str, str], vehicle: Vehicle, channels: Any) -> dict[str, str]:
    """The import's missing channels that matter for this vehicle: everything mapped but not found,
    and of the unmapped ones those its layout can use (its units' sensors, its axles' wheel speeds,
    speed, steer, lateral_speed; the measured sideslip only when lateral_speed is not there either)."""
    usable = {SPEED_CHANNEL, STEER_CHANNEL, LATERAL_SPEED_CHANNEL, *vehicle.layout.measurement_channels,
              *(name for pair in vehicle.layout.wheel_speed_channels.values() for name in pair)}
    if LATERAL_SPEED_CHANNEL not in channels:
        usable.add(SIDESLIP_CHANNEL)
    return {name: why for name, why in missing.items() if why != "not mapped in [channels]" or name in usable}


def unused_channel_warning(unused: Sequence[str], vehicle: Vehicle) -> str | None:
    if not unused:
        return None
    return (f"{', '.join(unused)} {'is' if len(unused) == 1 else 'are'} mapped but unused: the vehicle "
            f"({vehicle.layout_name}) has no state {'it' if len(unused) == 1 else 'they'} could measure "
            "(a planar unit has no roll; a unit or axle the vehicle does not have)")


@dataclass
class Prepared:
    """An aligned log made ready for the observers (shared by run, batch and sensitivity)."""

    time_s: np.ndarray
    observer_channels: dict[str, np.ndarray]
    slips: dict[str, np.ndarray]
    beta_ref_rad: np.ndarray
    valid: np.ndarray
    window_s: tuple[float, float] | None
    manoeuvre: Any
    warnings: list[str]


def prepare(aligned: Any, setup: LogSetup) -> Prepared:
    """Slips, reference sideslip, RMS mask and the observers' input channels of one aligned log."""
    config, vehicle = setup.config, setup.vehicle
    warnings: list[str] = []
    t = np.asarray(aligned.time_s, dtype=float)
    ch = aligned.channels
    speed = ch[SPEED_CHANNEL]

    tags = vehicle.axle_tags
    wheels = {name: ch[name] for name in ch if is_wheel_speed_channel(name)}
    if vehicle.rolling_radius is None:
        slips = {tag: np.full(t.shape, np.nan) for tag in tags}
        warnings.append("vehicle.toml has no [tyre]: no rolling radius, so no wheel slips (taken as zero) and "
                        "no fukf" + (f"; the wheel speeds {', '.join(sorted(wheels))} are unused" if wheels else ""))
    else:
        slips = axle_slips(speed, wheels, vehicle.rolling_radius, tags)
        if not wheels:
            warnings.append("no wheel-speed channels: slips assumed zero (constant-speed assumption of the paper, "
                            "Section 3.3)")

    beta_ref = reference_from_channels(ch, t, tuple(config.ins_offset_m), warnings)

    manoeuvre = config.manoeuvre_for(aligned.path)
    near = config.manoeuvre_near_miss(aligned.path) if manoeuvre is None else None
    if near is not None:
        warnings.append(f"no [[manoeuvre]] of {config.path} is this log, so no name, group or window is applied; "
                        f"its [[manoeuvre]] file = {near.file!r} names no file: a typo for {Path(aligned.path).name!r}?")
    window = tuple(manoeuvre.window) if manoeuvre is not None and manoeuvre.window is not None else None
    valid = rms_mask(t, speed, beta_ref, config.min_speed_m_s, window)
    outside = window_outside_log(window, t, config.path) if window is not None else None
    if outside is not None:
        warnings.append(outside)
    if not valid.any():
        warnings.append(
            f"no sample counts for the RMS (speed >= {config.min_speed_m_s} m/s, reference present"
            + (f", inside window {list(window)}" if window else "") + ")"
        )
    elif t.size > 1 and (counted := valid.sum() * float(np.median(np.diff(t)))) < SHORT_RMS_SPAN_S:
        warnings.append(f"the RMS counts only {int(valid.sum())} samples ({counted:.2f} s), under "
                        f"{SHORT_RMS_SPAN_S:g} s: mostly the observers settling from their start values, not their "
                        "accuracy; use a longer log or window")

    observer_channels: dict[str, np.ndarray] = {SPEED_CHANNEL: speed, STEER_CHANNEL: ch[STEER_CHANNEL]}
    for name in vehicle.layout.measurement_channels:
        if name in ch:
            observer_channels[name] = ch[name]
    for tag in tags:
        # A slip sample that cannot be formed (no wheel speed, standstill) is taken as zero.
        observer_channels[f"slip_{tag}"] = np.nan_to_num(slips[tag], nan=0.0)
    return Prepared(t, observer_channels, slips, beta_ref, valid, window, manoeuvre, warnings)


def window_outside_log(window: tuple[float, float] | None, t: np.ndarray, config_path: Path | None) -> str | None:
    """A warning when a [[manoeuvre]] window (s from the log's start) reaches beyond the log's
    samples ``t`` (s): wholly outside (nothing counts) or partly (the RMS covers less than written)."""
    if window is None or t.size < 2:
        return None
    step = float(np.median(np.diff(t)))
    first, last = float(t[0]), float(t[-1])
    where = f"the [[manoeuvre]] window = [{window[0]:g}, {window[1]:g}] of {config_path}"
    span = f"this log runs {first:g} ... {last:.2f} s from its start"
    if window[0] > last or window[1] < first:
        return (f"{where} lies outside the log ({span}): no sample counts for the RMS; "
                "fix window = [start, end] in s from the log's start")
    if window[1] > last + step or window[0] < first - step:
        return (f"{where} reaches beyond the log ({span}): the RMS covers only "
                f"[{max(window[0], first):g}, {min(window[1], last):.2f}] s")
    return None


def reference_from_channels(ch: Any, t: np.ndarray, ins_offset_m: tuple[float, float, float],
                            warnings: list[str]) -> np.ndarray:
    """Reference sideslip of unit 1 at its CoG, rad (NaN: none).

    Precedence: ``lateral_speed`` (the INS's, moved to the CoG with [ins] and the yaw and roll
    rates: the paper's reference) when mapped; else a measured ``sideslip`` channel (an optical
    Correvit or an INS sideslip output, taken as unit 1's sideslip at its CoG); else none. When
    both are there the lateral speed is used and the note says so (the sideslip channel stays in
    timeseries.csv as sideslip_rad)."""
    if LATERAL_SPEED_CHANNEL in ch:
        if SIDESLIP_CHANNEL in ch:
            warnings.append("both lateral_speed and sideslip are mapped: the reference sideslip is the one from "
                            "lateral_speed (moved to the CoG); the sideslip channel is kept in timeseries.csv only")
        return reference_sideslip(ch[SPEED_CHANNEL], ch[LATERAL_SPEED_CHANNEL], ch.get("tractor_yaw_rate"),
                                  ch.get("tractor_roll_rate"), ins_offset_m)
    if SIDESLIP_CHANNEL in ch:
        return wrap_angle_rad(np.asarray(ch[SIDESLIP_CHANNEL], dtype=float))
    warnings.append("no lateral_speed or sideslip channel: no reference sideslip, so no RMS error")
    return np.full(t.shape, np.nan)


def manoeuvre_label(log: Path, manoeuvre: Any) -> tuple[str, str]:
    """(name, group) of a log: from its [[manoeuvre]] table, else its stem and no group."""
    name = manoeuvre.name if manoeuvre is not None and manoeuvre.name else result_name(log)
    group = manoeuvre.group if manoeuvre is not None and manoeuvre.group else ""
    return name, group


def rms_row(log_name: str, manoeuvre: str, group: str, observer: str, time_s: np.ndarray,
            error_deg: np.ndarray, valid: np.ndarray) -> dict[str, Any]:
    """One rms.csv row; the window is the span of the samples that counted."""
    stats = rms_stats(error_deg, valid)
    counted = time_s[valid & np.isfinite(error_deg)]
    return {
        "log": log_name,
        "manoeuvre": manoeuvre,
        "group": group,
        "observer": observer,
        "rms_deg": stats.rms_deg,
        "max_abs_deg": stats.max_abs_deg,
        "samples": stats.samples,
        "window_start_s": float(counted[0]) if counted.size else float("nan"),
        "window_end_s": float(counted[-1]) if counted.size else float("nan"),
    }


OBSERVER_WARNINGS_KEPT = 5     # distinct numeric warnings kept per observer in summary.json


@dataclass
class ObserverOutcome:
    """One observer over one log: its run, or why it failed (``failure``), and the numeric
    warnings (numpy RuntimeWarning etc.) it raised, which never reach stderr."""

    run: Any | None
    failure: str | None
    warnings: list[str]
    smoothed: Any | None = None            # the smoothed run (``smooth``), or None
    smoothing_failure: str | None = None   # why there is none although it was asked for


def _warning_text(caught: Sequence[Any]) -> list[str]:
    """Distinct warnings as ``"Category: message (file:line) xN"``, first OBSERVER_WARNINGS_KEPT."""
    counts: dict[str, int] = {}
    for w in caught:
        text = f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})"
        counts[text] = counts.get(text, 0) + 1
    return [f"{text} x{n}" if n > 1 else text for text, n in list(counts.items())[:OBSERVER_WARNINGS_KEPT]]


def run_observer_guarded(obs: str, vehicle: Vehicle, tuning: Any, time_s: np.ndarray, channels: dict[str, np.ndarray],
                         *, min_speed_m_s: float, engine: str, smooth: bool = False) -> ObserverOutcome:
    """``filters.driver.run_observer`` such that one observer's numerical failure costs that
    observer only: LinAlgError, FloatingPointError and any other unexpected exception of the run,
    or a state that is not finite at the end (the driver resets a diverged filter, so this means it
    could not repair it), become ``failure`` (a one-line reason). A :class:`SideslipError` (the input
    or the options are wrong: the same for every observer) is raised as before. Warnings raised
    during the run are caught and returned, never printed.

    ``smooth``: also the smoothed run (filters.smoothing), whose forward pass is the numpy code: on
    engine "compiled" the causal run stays the kernels' and the smoother's forward pass runs on
    numpy besides; otherwise one numpy pass gives both. A smoother's own failure costs the
    smoothed run only (``smoothing_failure``)."""
    import warnings

    from filters.driver import run_observer
    from filters.errors import ObserverUnavailable

    smoothed, smoothing_failure = None, None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            run = None
            if smooth:
                from filters.smoothing import smooth_observer

                try:
                    causal, smoothed = smooth_observer(obs, vehicle, tuning, time_s, channels,
                                                       min_speed_m_s=min_speed_m_s)
                    if engine != "compiled":
                        run = causal
                except SideslipError:
                    raise
                except Exception as exc:  # noqa: BLE001 - the causal run below still counts
                    smoothing_failure = f"smoothing failed ({type(exc).__name__}: {exc})"
                if smoothed is not None and not np.isfinite(smoothed.states).all():
                    smoothed, smoothing_failure = None, "the smoothed state is not finite"
            if run is None:
                run = run_observer(obs, vehicle, tuning, time_s, channels, min_speed_m_s=min_speed_m_s, engine=engine)
        except ObserverUnavailable as exc:    # this observer cannot run on this vehicle (fukf without [tyre])
            return ObserverOutcome(None, str(exc), _warning_text(caught))
        except SideslipError:
            raise
        except (np.linalg.LinAlgError, ArithmeticError) as exc:
            return ObserverOutcome(None, f"numerical failure ({type(exc).__name__}: {exc})", _warning_text(caught))
        except Exception as exc:  # noqa: BLE001 - a fault in one observer must not cost the others
            return ObserverOutcome(None, f"internal error ({type(exc).__name__}: {exc})", _warning_text(caught))
    noted = _warning_text(caught)
    bad = ~np.isfinite(run.states).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad))
        reason = (f"non-finite state from t = {float(run.time_s[first]):.2f} s that the driver could not repair"
                  + (f" (first numeric warning: {noted[0]})" if noted else ""))
        return ObserverOutcome(None, reason, noted)
    return ObserverOutcome(run, None, noted, smoothed, smoothing_failure)


def estimate(aligned: Any, setup: LogSetup, observers: Sequence[str], label: str | None = None,
             engine: str = "auto", progress: Callable[[str], None] | None = None, smooth: bool = False,
             ) -> tuple[dict[str, np.ndarray], list[dict[str, Any]], dict[str, Any], list[str], dict[str, Any],
                        dict[str, Any]]:
    """Slips, reference and observers over one aligned log.

    Returns the timeseries columns (name -> (N,) array, in timeseries.csv order: what
    ``reports.log_results.write_log_results`` takes, no pandas frame), rms rows, per-observer diagnostics, warnings, the sensor noise
    estimated for ``R = "auto"`` entries (filters.noise; empty without them) and what the
    estimates say without a reference (:func:`estimates_summary`: summary.json "estimates"). ``progress``, when
    given, is called with what starts next ("observer laukf (3/5)"). An observer that fails
    (:func:`run_observer_guarded`) gets NaN columns, an rms row with NaN figures and its reason in
    ``failure``, ``failure`` in its diagnostics and a warning; the others are unaffected. If every
    observer fails the log fails (EstimationError naming each reason).

    ``smooth``: per observer also ``beta_<obs>_smoothed_deg``, ``error_<obs>_smoothed_deg`` and an
    rms row ``<obs>+rts`` (filters.smoothing), right after the causal ones, and the smoother's
    diagnostics under ``smoothing`` in the observer's diagnostics.
    """
    from filters.errors import EstimationError
    from filters.noise import resolve_auto_noise
    config, vehicle = setup.config, setup.vehicle
    ready = prepare(aligned, setup)
    rate_hz = float(1.0 / np.median(np.diff(ready.time_s))) if len(ready.time_s) > 1 else 100.0
    tuning, noise, noise_warnings = resolve_auto_noise(setup.tuning, ready.observer_channels, rate_hz,
                                                       vehicle.layout.measurement_channels)
    ready.warnings.extend(noise_warnings)
    t, beta_ref, valid, manoeuvre = ready.time_s, ready.beta_ref_rad, ready.valid, ready.manoeuvre
    ch = aligned.channels
    warnings = list(ready.warnings)

    columns: dict[str, np.ndarray] = {"time": t}
    for name in channel_order(ch):
        columns[_channel_column(name)] = ch[name]
    for tag in vehicle.axle_tags:
        columns[f"slip_{tag}"] = ready.slips[tag]
    columns["beta_ref_deg"] = np.degrees(beta_ref)

    rows: list[dict[str, Any]] = []
    diagnostics: dict[str, Any] = {}
    failures: dict[str, str] = {}
    log_name = label or Path(aligned.path).name
    manoeuvre_name, group = manoeuvre_label(Path(aligned.path), manoeuvre)
    for number, obs in enumerate(observers, start=1):
        if progress is not None:
            progress(f"observer {obs} ({number}/{len(observers)})")
        outcome = run_observer_guarded(obs, vehicle, tuning, t, ready.observer_channels,
                                       min_speed_m_s=config.min_speed_m_s, engine=engine, smooth=smooth)
        run = outcome.run
        if run is None:
            failures[obs] = outcome.failure
            nothing = np.full(t.shape, np.nan)
            columns[f"beta_{obs}_deg"] = columns[f"error_{obs}_deg"] = columns[sd_column(obs)] = nothing
            for state in observer_extra_states(obs, vehicle):
                columns[f"{state}_{obs}"] = nothing
            row = rms_row(log_name, manoeuvre_name, group, obs, t, nothing, valid)
            diagnostics[obs] = {"failure": outcome.failure, "numeric_warnings": outcome.warnings}
            warnings.append(f"observer {obs} failed: {outcome.failure}; its rms_deg is empty in rms.csv, "
                            "the other observers are unaffected")
        else:
            beta = np.degrees(run.beta1_rad)
            error = np.degrees(wrap_angle_rad(run.beta1_rad - beta_ref))
            columns[f"beta_{obs}_deg"] = beta
            columns[f"error_{obs}_deg"] = error
            columns[sd_column(obs)] = beta_sd_deg(run.beta1_variance_rad2)
            for index, state in extra_state_names(run, vehicle):
                columns[f"{state}_{obs}"] = run.states[:, index]
            row = rms_row(log_name, manoeuvre_name, group, obs, t, error, valid)
            diagnostics[obs] = {**{k: _jsonable(v) for k, v in run.diagnostics.items()},
                                "failure": None, "numeric_warnings": outcome.warnings}
        row[FAILURE_COLUMN] = outcome.failure or ""
        rows.append(row)
        if smooth:
            rows.append(_smoothed_results(outcome, obs, columns, diagnostics, warnings, beta_ref, valid,
                                          (log_name, manoeuvre_name, group, t)))
    if observers and len(failures) == len(observers):
        raise EstimationError("every observer failed: " + "; ".join(f"{k}: {v}" for k, v in failures.items()),
                              path=aligned.path, hint="rerun with --verbose, or report it with the log")
    columns["valid"] = valid.astype(int)
    moving = rms_mask(t, ready.observer_channels[SPEED_CHANNEL], np.zeros_like(t), config.min_speed_m_s,
                      ready.window_s)
    return columns, rows, diagnostics, warnings, noise, estimates_summary(columns, observers, moving, smooth)


def estimates_summary(columns: dict[str, np.ndarray], observers: Sequence[str], counted: np.ndarray,
                      smooth: bool = False) -> dict[str, Any]:
    """summary.json "estimates": what the estimates say on their own (filters.estimate_stats), over
    the samples a reference would count (moving, inside the window) whether or not there is one:
    per observer (and ``<obs>+rts`` with smoothing) the peak and RMS of its sideslip and the median
    of its own standard deviation, and the causal observers' spread."""
    from filters.estimate_stats import estimate_stats, observer_spread, observers_disagree

    t = columns["time"]
    per: dict[str, Any] = {}
    causal = []
    for obs in observers:
        stats = estimate_stats(columns[f"beta_{obs}_deg"], columns[sd_column(obs)], counted)
        per[obs] = stats.as_dict()
        if stats.samples:
            causal.append(stats)
        if smooth:
            beta_col, _error_col = smoothed_columns(obs)
            sd_col = sd_column(smoothed_observer(obs))
            if beta_col in columns and sd_col in columns:
                per[smoothed_observer(obs)] = estimate_stats(columns[beta_col], columns[sd_col], counted).as_dict()
    ran = [columns[f"beta_{obs}_deg"] for obs in observers if np.isfinite(columns[f"beta_{obs}_deg"]).any()]
    spread = observer_spread(t, ran, counted)
    return {"counted_samples": int(np.count_nonzero(counted)), "observers": per, "spread": spread.as_dict(),
            "disagree": observers_disagree(spread, causal)}


def _smoothed_results(outcome: ObserverOutcome, obs: str, columns: dict[str, np.ndarray], diagnostics: dict[str, Any],
                      warnings: list[str], beta_ref: np.ndarray, valid: np.ndarray, where: tuple) -> dict[str, Any]:
    """The smoothed estimate of one observer into ``columns`` and its diagnostics; its rms row."""
    log_name, manoeuvre_name, group, t = where
    beta_col, error_col = smoothed_columns(obs)
    run = outcome.smoothed
    failure = outcome.failure or outcome.smoothing_failure
    sd_col = sd_column(smoothed_observer(obs))
    if run is None:
        nothing = np.full(t.shape, np.nan)
        columns[beta_col] = columns[error_col] = columns[sd_col] = nothing
        error = nothing
        if outcome.run is not None:
            warnings.append(f"observer {obs}: {failure}; its smoothed columns and {smoothed_observer(obs)} row are empty")
            diagnostics[obs]["smoothing"] = {"failure": failure}
    else:
        error = np.degrees(wrap_angle_rad(run.beta1_rad - beta_ref))
        columns[beta_col] = np.degrees(run.beta1_rad)
        columns[error_col] = error
        columns[sd_col] = beta_sd_deg(run.beta1_variance_rad2)
        diagnostics[obs]["smoothing"] = {**{k: _jsonable(v) for k, v in run.diagnostics.items()}, "failure": None}
    row = rms_row(log_name, manoeuvre_name, group, smoothed_observer(obs), t, error, valid)
    row[FAILURE_COLUMN] = failure or ""
    return row


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def _smoothing_summary(options: RunOptions, diagnostics: dict[str, Any]) -> dict[str, Any]:
    """summary.json "smoothing": whether it was asked for, and per observer the smoother and its counts."""
    if not options.smooth:
        return {"enabled": False}
    return {"enabled": True, "observers": {obs: diag.get("smoothing") for obs, diag in diagnostics.items()}}


def _config_summary(setup: LogSetup, aligned: Any) -> dict[str, Any]:
    config = setup.config
    manoeuvre = config.manoeuvre_for(aligned.path)
    return {
        "path": str(setup.config_path),
        "rate_hz": float(1.0 / np.median(np.diff(aligned.time_s))) if len(aligned.time_s) > 1 else None,
        "min_speed_m_s": config.min_speed_m_s,
        "ins_offset_m": list(config.ins_offset_m),
        "databases": [str(p) for p in config.databases],
        "channels": {name: _jsonable(asdict(src)) if hasattr(src, "__dataclass_fields__") else str(src)
                     for name, src in config.channels.items()},
        "manoeuvre": _jsonable(asdict(manoeuvre)) if manoeuvre is not None else None,
    }


def process_log(log: Path, options: RunOptions, *, name: str | None = None, label: str | None = None,
                progress: Callable[[str], None] | None = None) -> LogOutcome:
    """Run one log end to end and write its result folder whole (or not at all).

    ``name`` is the result folder under ``options.out_dir`` (default: the log's stem); ``label`` is
    what the ``log`` column of rms.csv says (default: the file name; batch gives the path relative
    to its folder so that equal names in different sub-folders stay apart). ``progress``, when
    given, is called with what starts next ("reading the log", "observer kf (1/5)", "plots.pdf").
    """
    from formats.importer import import_log
    from reports.log_results import write_log_results

    log = Path(log)
    started = time.perf_counter()
    outcome = LogOutcome(log=log, status="failed")
    stage = "config"
    try:
        if log.is_dir():
            raise SideslipError("is a folder, not a log", path=log,
                                hint="use `sideslip-cli batch FOLDER` for every log in a folder")
        if not log.is_file():
            raise SideslipError("log file not found", path=log, hint="check the path")
        setup = prepare_setup(log, options, label)
        if options.config_path is None and (note := parent_config_note(log, setup.config_path, setup.config)):
            outcome.notes.append(note)
        result_dir = Path(options.out_dir) / (name or fit_folder_name(result_name(log)))
        outcome.result_dir = result_dir
        if not options.force and is_current(result_dir, setup.key, options.plots):
            outcome.status = "skipped"
            outcome.rms = read_rms_csv(result_dir / RMS_FILE).to_dict("records")
            recorded = recorded_summary(result_dir)
            outcome.findings = recorded_findings(recorded)
            outcome.estimates = recorded_estimates(recorded)
            _apply_strict(outcome, options)
            return outcome

        stage = "import"
        if progress is not None:
            progress("reading the log")
        t0 = time.perf_counter()
        aligned = import_log(log, setup.config, rate_hz=options.rate_hz or setup.config.rate_hz,
                             wheel_radius_m=setup.vehicle.rolling_radius)
        t_import = time.perf_counter() - t0

        stage = "checks"
        checks = pre_estimation_checks(check_data(aligned, setup))

        stage = "estimate"
        t0 = time.perf_counter()
        engine, engine_note = engine_for_log(options.engine, options.observers, len(aligned.time_s))
        if options.smooth and options.engine != "compiled":
            engine, engine_note = "numpy", None     # one numpy pass gives the causal and the smoothed runs
        if engine_note is not None:
            outcome.notes.append(engine_note)
        if (calibration_note := uncalibrated_note(setup.tuning, options.observers)) is not None:
            outcome.notes.append(calibration_note)
        if (vehicle_note := other_vehicle_note(setup.tuning, setup.inputs)) is not None:
            outcome.notes.append(vehicle_note)
        if options.smooth:
            outcome.notes.append(SMOOTH_ENGINE_NOTE if engine != "compiled" else SMOOTH_COMPILED_NOTE)
        timeseries, rows, diagnostics, warnings, noise, estimates = estimate(aligned, setup, options.observers, label,
                                                                             engine, progress, smooth=options.smooth)
        t_estimate = time.perf_counter() - t0
        from filters.tuning import r_unit_warnings

        warnings = list(aligned.warnings) + warnings + r_unit_warnings(setup.tuning)
        layout = layout_summary(setup.vehicle, aligned.channels)
        unused_note = unused_channel_warning(layout["unused_channels"], setup.vehicle)
        if unused_note:
            warnings.append(unused_note)
        checks.append(reference_check(timeseries, options.observers, aligned, setup, len(findings_of(checks))))
        checks.append(nis_check(diagnostics))

        stage = "write"
        manoeuvre = setup.config.manoeuvre_for(log)
        title = f"{manoeuvre.name} - {log.name}" if manoeuvre is not None and manoeuvre.name else log.name
        nominal = nominal_group_stiffness(setup.vehicle)
        by_state = {state.removeprefix("dC_"): nominal[name]
                    for name, state in zip(setup.vehicle.adaptive_groups, setup.vehicle.adaptive_state_names)}
        summary = {
            "sideslip_cli_version": __version__,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "result_key": setup.key,
            "log": str(log),
            "inputs": setup.inputs,
            "config": _config_summary(setup, aligned),
            "vehicle": _jsonable(asdict(setup.vehicle)),
            "layout": layout,
            # per adaptive group (its name in vehicle.toml): the sum of its axles' C_alpha(0)
            "nominal_cornering_stiffness_N_per_rad": nominal,
            "tuning": {"name": options.tuning, **_jsonable(_tuning_dict(setup.tuning)),
                       "calibrated_vehicle_matches": calibrated_vehicle_matches(setup.tuning, setup.inputs)},
            # R = "auto": the variance used per channel, estimated from this log (filters/noise.py)
            "measurement_noise": _jsonable(noise),
            "observers": list(options.observers),
            "smoothing": _smoothing_summary(options, diagnostics),
            "versions": software_versions(),
            "channels": {"resolved": _jsonable(aligned.resolution),
                         "missing": _jsonable(missing_for_vehicle(aligned.missing, setup.vehicle, aligned.channels))},
            "import": _jsonable(getattr(aligned, "stats", {})),
            "start_time_unix_s": getattr(aligned, "start_time_unix_s", None),
            "samples": int(len(aligned.time_s)),
            "duration_s": float(aligned.time_s[-1] - aligned.time_s[0]) if len(aligned.time_s) else 0.0,
            "warnings": warnings,
            "checks": checks_summary(checks),
            "diagnostics": diagnostics,
            "rms": rows,
            "estimates": estimates,
            "timing_s": {"import": t_import, "estimate": t_estimate},
        }
        rms = [{column: row.get(column) for column in RMS_COLUMNS} for row in rows]
        write_log_results(result_dir, timeseries, rms, summary, plots=options.plots,
                          observers=list(options.observers), title=title,
                          nominal_stiffness_N_per_rad=by_state, progress=progress,
                          labels=plot_labels(setup.vehicle, aligned.channels))
        outcome.status = "done"
        outcome.rms = rows
        outcome.estimates = estimates
        outcome.warnings = warnings
        outcome.findings = [f.text() for f in findings_of(checks)]
        _apply_strict(outcome, options)
        return outcome
    except SideslipError as exc:
        outcome.stage, outcome.reason, outcome.exit_status = stage, str(exc), exc.exit_status
        if options.verbose:
            outcome.traceback = traceback.format_exc()
        return outcome
    except OSError as exc:  # the environment (disk full, permissions): the path and the reason, no "internal"
        outcome.stage, outcome.reason, outcome.exit_status = stage, os_error_text(exc), 1
        if options.verbose:
            outcome.traceback = traceback.format_exc()
        return outcome
    except Exception as exc:  # noqa: BLE001 - one bad log must not stop the others
        outcome.stage = stage
        outcome.reason = f"internal error: {type(exc).__name__}: {exc}"
        outcome.exit_status = 1
        outcome.traceback = traceback.format_exc()
        return outcome
    finally:
        outcome.elapsed_s = time.perf_counter() - started


def reference_check(columns: dict[str, np.ndarray], observers: Sequence[str], aligned: Any, setup: LogSetup,
                    earlier_findings: int = 0) -> Any:
    """The reference sideslip's sign against the observers' causal estimates (``filters.plausibility``)."""
    ch = aligned.channels
    channel = (LATERAL_SPEED_CHANNEL if LATERAL_SPEED_CHANNEL in ch
               else SIDESLIP_CHANNEL if SIDESLIP_CHANNEL in ch else "")
    t = np.asarray(columns["time"], dtype=float)
    rate_hz = float(1.0 / np.median(np.diff(t))) if t.size > 1 else 100.0
    estimates = {obs: np.radians(columns[f"beta_{obs}_deg"]) for obs in observers if f"beta_{obs}_deg" in columns}
    return reference_sign_check(np.radians(columns["beta_ref_deg"]), estimates, np.asarray(columns["valid"]) == 1,
                                rate_hz, channel,
                                {name: bool(getattr(src, "invert", False)) for name, src in setup.config.channels.items()},
                                earlier_findings)


def check_data(aligned: Any, setup: LogSetup) -> Any:
    """The plausibility checks' view of an aligned log (``filters.plausibility.LogData``)."""
    from filters.plausibility import LogData, unit1_wheelbase_m

    config, vehicle = setup.config, setup.vehicle
    manoeuvre = config.manoeuvre_for(aligned.path)
    window = tuple(manoeuvre.window) if manoeuvre is not None and manoeuvre.window is not None else None
    return LogData(
        time_s=np.asarray(aligned.time_s, dtype=float), channels=aligned.channels,
        wheelbase_m=unit1_wheelbase_m(vehicle), unit_prefixes=tuple(u.prefix for u in vehicle.layout.units),
        rolling_radius_m=vehicle.rolling_radius, min_speed_m_s=config.min_speed_m_s, window_s=window,
        out_of_range=dict(getattr(aligned, "stats", {}).get("out_of_range", {})),
        inverted={name: bool(getattr(src, "invert", False)) for name, src in config.channels.items()})


def plot_labels(vehicle: Vehicle, channels: Any = ()) -> dict[str, Any]:
    """What plots.pdf calls things on this vehicle (reports.plots.PlotLabels as a mapping)."""
    from reports.plots import reference_label

    reference = reference_label(SIDESLIP_CHANNEL in channels, LATERAL_SPEED_CHANNEL in channels)
    return {"unit1": vehicle.units[0].name, "groups": group_labels(vehicle), "axles": axle_labels(vehicle),
            "reference": reference}


def recorded_summary(result_dir: Path) -> dict[str, Any]:
    """A finished result's summary.json ({} if unreadable)."""
    try:
        summary = json.loads((Path(result_dir) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return summary if isinstance(summary, dict) else {}


def recorded_estimates(summary: dict[str, Any]) -> dict[str, Any]:
    """The "estimates" a finished result's summary.json (:func:`recorded_summary`) recorded ({} if none or older)."""
    estimates = summary.get("estimates")
    return estimates if isinstance(estimates, dict) else {}


def recorded_findings(summary: dict[str, Any]) -> list[str]:
    """The plausibility findings a finished result's summary.json (:func:`recorded_summary`) recorded
    ([] if none or older)."""
    checks = summary.get("checks")
    messages = checks.get("messages") if isinstance(checks, dict) else None
    return [str(m) for m in messages] if isinstance(messages, list) else []


def _apply_strict(outcome: LogOutcome, options: RunOptions) -> None:
    """--strict: a log with findings fails (stage "checks", exit 1); its result folder stays written."""
    if options.strict and outcome.findings:
        outcome.status = "failed"
        outcome.stage = "checks"
        outcome.exit_status = 1
        outcome.reason = (f"{len(outcome.findings)} plausibility finding(s) with --strict: "
                          + " | ".join(outcome.findings))


def _tuning_dict(tuning: Any) -> dict[str, Any]:
    for attr in ("to_dict", "as_dict"):
        method = getattr(tuning, attr, None)
        if callable(method):
            return dict(method())
    if hasattr(tuning, "__dataclass_fields__"):
        return asdict(tuning)
    return {"repr": repr(tuning)}
