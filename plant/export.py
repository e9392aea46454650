"""Write a simulated run as a test engineer's log folder: log, CAN database, sideslip.toml, vehicle.toml, truth.

``write_run`` writes one run, ``write_suite`` several into one folder with one ``sideslip.toml``
(a ``[[manoeuvre]]`` table per log). The logs look like a real test vehicle's (other units,
other sign conventions, J1939-style frames; see ``plant.dbc``, ``plant.export_mcap``,
``plant.export_csv``) and the written ``sideslip.toml`` maps them back to SI / ISO 8855, so that
``sideslip-cli run`` works on them as is. Every file appears whole or not at all.

Regenerate the shipped examples with ``python -m plant.export --examples examples/``.
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from filters.errors import UsageError

from plant.dbc import DATABASE_NAME, can_layout, database_text, messages_for
from plant.export_can import can_frames, write_asc, write_blf
from plant.export_csv import TIME_COLUMN, csv_layout, write_csv_log, write_truth_csv
from plant.export_files import write_text_atomic
from plant.export_layout import LogLayout
from plant.export_mcap import mcap_layout, mcap_messages, topics_for, write_mcap
from plant.export_toml import ManoeuvreEntry, sideslip_toml_text, vehicle_toml_text

FORMATS: tuple[str, ...] = ("blf", "asc", "mcap", "csv")
CAN_FORMATS = ("blf", "asc")

# 2026-06-16 09:30:00 UTC: a plausible test-day morning, fixed so that logs are reproducible.
DEFAULT_START_UNIX_S = 1781602200.0
# The logs of a suite start this far apart, as runs on a proving ground do, s.
SUITE_SPACING_S = 600.0


def layout_for(fmt: str, channels: set[str] | None = None) -> LogLayout:
    """The channel layout of a log format for a vehicle with sensors ``channels`` (default: the paper's)."""
    if fmt in CAN_FORMATS:
        return can_layout() if channels is None else can_layout(messages_for(channels))
    if fmt == "mcap":
        return mcap_layout(channels)
    if fmt == "csv":
        return csv_layout(channels)
    raise UsageError(f"unknown log format {fmt!r}", hint=f"use one of {', '.join(FORMATS)}")


def run_stem(scenario: Any) -> str:
    """A file stem that says what the run is, e.g. ``lane_change_40kmh_mu012_sc`` (``_right`` if mirrored)."""
    kind = str(getattr(scenario, "kind", "run")).replace("-", "_")
    speed = getattr(scenario, "speed_kmh", None)
    mu = getattr(scenario, "mu", None)
    braking = getattr(scenario, "braking", None)
    parts = [kind]
    if speed is not None:
        parts.append(f"{float(speed):.0f}kmh")
    if mu is not None:
        parts.append(f"mu{round(float(mu) * 100):03d}")
    if braking and braking != "none":
        parts.append(str(braking))
    if getattr(scenario, "direction", "left") == "right":
        parts.append("right")
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", "_".join(parts))


def _rate_hz(time_s: np.ndarray) -> float:
    dt = float(np.median(np.diff(np.asarray(time_s, dtype=float))))
    if not math.isfinite(dt) or dt <= 0:
        raise UsageError(f"the run's time axis is not increasing (median step {dt} s)")
    rate = 1.0 / dt
    return float(round(rate)) if abs(rate - round(rate)) < 1e-6 * rate else rate


def _window(run: Any) -> tuple[float, float]:
    """The RMS window: the whole record, s from the log's start (min_speed drops the slow end)."""
    t = np.asarray(run.time_s, dtype=float)
    return 0.0, round(float(t[-1] - t[0]), 6)


def _write_log(run: Any, path: Path, fmt: str, start_unix_s: float) -> tuple[set[str], list[str]]:
    """Write one log; return the canonical channels it holds and notes for the sideslip.toml."""
    notes: list[str] = []
    if fmt in CAN_FORMATS:
        export = can_frames(run.time_s, run.sensors, start_unix_s)
        (write_blf if fmt == "blf" else write_asc)(path, export.frames)
        dropped = {k: v for k, v in export.dropped_frames.items() if v}
        clipped = {k: v for k, v in export.clipped_values.items() if v}
        if dropped:
            notes.append(f"{path.name}: frames not sent (dropped samples): "
                         + ", ".join(f"{k} {v}" for k, v in dropped.items()))
        if clipped:
            notes.append(f"{path.name}: values clipped to the signal range: "
                         + ", ".join(f"{k} {v}" for k, v in clipped.items()))
        return export.channels, notes
    if fmt == "mcap":
        messages, channels, dropped = mcap_messages(run.time_s, run.sensors, start_unix_s)
        write_mcap(path, messages, topics_for(run.sensors))
        lost = {k: v for k, v in dropped.items() if v}
        if lost:
            notes.append(f"{path.name}: messages not written (dropped samples): "
                         + ", ".join(f"{k} {v}" for k, v in lost.items()))
        return channels, notes
    if fmt == "csv":
        _, channels = write_csv_log(path, run.time_s, run.sensors, start_unix_s)
        return channels, notes
    raise UsageError(f"unknown log format {fmt!r}", hint=f"use one of {', '.join(FORMATS)}")


def _nominal_stiffness(vehicle: Any, given: Sequence[float] | None) -> tuple[float, ...]:
    if given is not None:
        return tuple(float(v) for v in given)
    from plant.simulate import nominal_cornering_stiffness  # the plant's tyre model at static load

    return tuple(float(v) for v in nominal_cornering_stiffness(vehicle))


def _ins_offset(vehicle: Any, given: tuple[float, float, float] | None) -> tuple[float, float, float]:
    """Where the plant's INS sits from the point its sideslip truth refers to (m, ISO 8855).

    The plant measures lateral speed at the tractor's whole-mass CoG, ``sensor_height_1`` above
    the roll-axis point whose velocity defines ``beta1`` (as in the 5-DoF model), so ``[ins] z``
    is that height and the reference sideslip's roll-rate correction brings it back.
    """
    if given is not None:
        return tuple(float(v) for v in given)  # type: ignore[return-value]
    from plant.dynamics import build_model
    from plant.parameters import DEFAULT_PLANT

    return (0.0, 0.0, float(build_model(vehicle, DEFAULT_PLANT).sensor_height_1))


def write_suite(runs: Sequence[Any], out_dir: Path, fmt: str, *, stems: Sequence[str] | None = None,
                start_unix_s: float = DEFAULT_START_UNIX_S,
                nominal_stiffness_N_per_rad: Sequence[float] | None = None,
                ins_offset_m: tuple[float, float, float] | None = None,
                truth_names: Sequence[str] | None = None) -> dict[str, Any]:
    """Write several runs of one vehicle into ``out_dir`` with one ``sideslip.toml``.

    ``runs`` are ``plant.simulate.SimulatedRun``-shaped (``scenario``, ``vehicle``, ``time_s``
    (N,), ``sensors``, ``truth``). Log ``i`` starts ``SUITE_SPACING_S * i`` after ``start_unix_s``.
    Returns ``{"logs": [Path], "truths": [Path], "config": Path, "vehicle": Path}`` plus
    ``"database"`` for CAN formats.
    """
    if fmt not in FORMATS:
        raise UsageError(f"unknown log format {fmt!r}", hint=f"use one of {', '.join(FORMATS)}")
    runs = list(runs)
    if not runs:
        raise UsageError("no runs to write")
    vehicle = runs[0].vehicle
    if any(r.vehicle != vehicle for r in runs[1:]):
        raise UsageError("the runs of a suite must share one vehicle (one vehicle.toml)",
                         hint="write runs of different vehicles into different folders")
    stems = list(stems) if stems is not None else [run_stem(r.scenario) for r in runs]
    if len(stems) != len(runs):
        raise UsageError(f"{len(stems)} stems for {len(runs)} runs")
    seen: dict[str, int] = {}
    for i, s in enumerate(stems):  # make repeated stems unique: corner_..., corner_..._2
        seen[s] = seen.get(s, 0) + 1
        if seen[s] > 1:
            stems[i] = f"{s}_{seen[s]}"
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError("the output path exists and is not a folder", path=out_dir, hint="give --out a folder")
    suffix = f".{fmt}"
    names = list(truth_names) if truth_names is not None else [f"{s}.truth.csv" for s in stems]

    result: dict[str, Any] = {"logs": [], "truths": []}
    entries: list[ManoeuvreEntry] = []
    channels: set[str] = set()
    notes: list[str] = []
    rate = _rate_hz(runs[0].time_s)
    for i, (run, stem, truth_name) in enumerate(zip(runs, stems, names)):
        start = start_unix_s + SUITE_SPACING_S * i
        log_path = out_dir / f"{stem}{suffix}"
        got, log_notes = _write_log(run, log_path, fmt, start)
        channels |= got
        notes += log_notes
        result["logs"].append(log_path)
        result["truths"].append(write_truth_csv(out_dir / truth_name, run.time_s, run.truth, start))
        sc = run.scenario
        entries.append(ManoeuvreEntry(file=log_path.name, name=str(getattr(sc, "name", stem) or stem),
                                      group=str(getattr(sc, "group", "") or "simulation"),
                                      mu=float(getattr(sc, "mu", float("nan"))), window=_window(run)))
    databases: list[str] = []
    if fmt in CAN_FORMATS:
        sensors = set().union(*(r.sensors for r in runs))
        result["database"] = write_text_atomic(out_dir / DATABASE_NAME, database_text(messages_for(sensors)))
        databases = [DATABASE_NAME]
    stiffness = _nominal_stiffness(vehicle, nominal_stiffness_N_per_rad)
    from plant.dynamics import plant_tyre
    from plant.parameters import DEFAULT_PLANT

    result["vehicle"] = write_text_atomic(out_dir / "vehicle.toml", vehicle_toml_text(
        vehicle, stiffness, tyre=plant_tyre(vehicle, DEFAULT_PLANT)))
    config = sideslip_toml_text(layout_for(fmt, set().union(*(r.sensors for r in runs))), channels, entries, databases=databases, rate_hz=rate,
                                ins_offset_m=_ins_offset(vehicle, ins_offset_m),
                                table_time_column=TIME_COLUMN if fmt == "csv" else None,
                                asc_time_zone="UTC" if fmt == "asc" else None, notes=notes)
    result["config"] = write_text_atomic(out_dir / "sideslip.toml", config)
    return result


def write_run(run: Any, out_dir: Path, fmt: str, *, stem: str | None = None,
              start_unix_s: float = DEFAULT_START_UNIX_S,
              nominal_stiffness_N_per_rad: Sequence[float] | None = None,
              ins_offset_m: tuple[float, float, float] | None = None) -> dict[str, Path]:
    """Write one run: ``{"log", "database" (CAN formats), "config", "vehicle", "truth"}`` -> Path.

    The log is ``<stem>.<fmt>`` (default stem from the scenario, ``run_stem``), the truth
    ``truth.csv``, the database ``sideslip-sim.dbc``; ``sideslip.toml`` and ``vehicle.toml``
    sit beside them. ``nominal_stiffness_N_per_rad`` (one value per axle) defaults to
    ``plant.simulate.nominal_cornering_stiffness(run.vehicle)``.
    """
    written = write_suite([run], out_dir, fmt, stems=[stem or run_stem(run.scenario)], start_unix_s=start_unix_s,
                          nominal_stiffness_N_per_rad=nominal_stiffness_N_per_rad, ins_offset_m=ins_offset_m,
                          truth_names=["truth.csv"])
    paths = {"log": written["logs"][0], "config": written["config"], "vehicle": written["vehicle"],
             "truth": written["truths"][0]}
    if "database" in written:
        paths["database"] = written["database"]
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m plant.export", description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=Path, required=True, metavar="DIR",
                        help="regenerate the shipped example logs into DIR (e.g. examples/)")
    args = parser.parse_args(argv)
    from plant.export_examples import write_examples

    for folder, files in write_examples(args.examples).items():
        print(f"{folder}: {', '.join(sorted(p.name for p in files))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
