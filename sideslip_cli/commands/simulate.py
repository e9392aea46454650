"""``sideslip-cli simulate SCENARIO``: a synthetic test log with ground truth from the built-in plant.

Writes into ``--out`` the log (``--format blf|asc|mcap|csv``), the CAN database it needs, a
``sideslip.toml`` and ``vehicle.toml`` that make ``sideslip-cli run`` work on it as is, and the
true states (``truth.csv``; ``<log stem>.truth.csv`` for a suite). ``--suite paper`` writes the
paper's four simulated manoeuvres, ``--suite field`` the seven field-test manoeuvres of its
Table 1, into one folder with one ``sideslip.toml``.
"""

from __future__ import annotations

import sys
import time
from importlib import resources
from pathlib import Path
from typing import Any

import click

from filters.errors import UsageError
from plant.scenarios import LIMITS
from sideslip_cli import console

SCENARIOS = ("j-turn", "lane-change", "corner")
GENERATED_MARK = "# Written by sideslip-cli simulate"
# scenario option -> its flag, for messages
FLAGS = {"speed_kmh": "--speed", "mu": "--mu", "braking": "--braking", "radius_m": "--radius",
         "width_m": "--width", "length_m": "--length", "turn_in_s": "--turn-in", "duration_s": "--duration"}


def _vehicle(path: Path | None) -> Any:
    from filters.vehicle import load_vehicle, vehicle_from_mapping

    if path is not None:
        return load_vehicle(path)
    import tomllib

    template = resources.files("sideslip_cli") / "templates" / "vehicle.toml"
    data = tomllib.loads(template.read_text(encoding="utf-8"))
    return vehicle_from_mapping(data, "sideslip_cli/templates/vehicle.toml (built-in example vehicle)")


# a given axle cornering stiffness this far (relative) from the plant's is named in a note
STIFFNESS_NOTE_REL = 0.01


def stiffness_note(vehicle: Any, path: Path) -> str | None:
    """The note for axles whose ``cornering_stiffness`` in ``path`` is not what the plant simulates.

    The plant's tyres are its Fancher model with vehicle.toml's ``[tyre] lateral_stiffness`` per
    tyre (plant.simulate.nominal_cornering_stiffness); the axles' ``cornering_stiffness`` keys are
    the observers' nominal values and the plant does not read them. The written vehicle.toml has
    the plant's values, so without a note a user's own stiffnesses would change silently.
    """
    from plant.simulate import nominal_cornering_stiffness

    plant = nominal_cornering_stiffness(vehicle)
    given = vehicle.nominal_cornering_stiffness
    differ = [f"{tag} {g:.4g} -> {c:.4g}" for tag, g, c in zip(vehicle.axle_tags, given, plant)
              if abs(g - c) > STIFFNESS_NOTE_REL * abs(c)]
    if not differ:
        return None
    return (f"{path}: simulated with the plant's tyres (tyres x [tyre] lateral_stiffness), not the axles' "
            f"cornering_stiffness ({', '.join(differ)} N/rad); the vehicle.toml written beside the log has the "
            f"plant's values")


def _sensor_options(noise: bool, dropout: float) -> Any:
    """The plant's sensor options: its defaults, without noise, and/or with lost samples."""
    if noise and dropout == 0.0:
        return None
    from plant.sensors import SensorOptions

    return SensorOptions(noise=noise, dropout=dropout)


def _check_out(out_dir: Path) -> None:
    """Refuse to overwrite a sideslip.toml that this command did not write."""
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError("--out exists and is not a folder", path=out_dir, hint="give a folder for --out")
    config = out_dir / "sideslip.toml"
    if config.is_file():
        head = config.read_text(encoding="utf-8", errors="replace")[:200]
        if not head.startswith(GENERATED_MARK):
            raise UsageError("--out already holds a sideslip.toml that sideslip-cli simulate did not write",
                             path=config, hint="nothing was written; choose another --out folder")


def _limited(key: str) -> click.FloatRange:
    """The click type of a scenario option: a number within the plant's limits (plant.scenarios.LIMITS)."""
    lo, hi, _unit = LIMITS[key]
    return click.FloatRange(lo, hi)


class SimulationProgress:
    """How far a simulation is, on stderr: one updated line on a terminal; elsewhere (logs, CI) a
    plain line at most every ``PLAIN_EVERY_S`` of wall time, so short simulations print nothing."""

    PLAIN_EVERY_S = 15.0

    def __init__(self, name: str, stream=None):
        self.name = name
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.started = time.perf_counter()
        self.last_plain = self.started
        self.open_line = False

    def __call__(self, simulated_s: float, duration_s: float) -> None:
        now = time.perf_counter()
        share = min(1.0, simulated_s / duration_s) if duration_s > 0 else 1.0
        text = (f"  {self.name}: {simulated_s:.0f} of {duration_s:g} s simulated ({100 * share:3.0f} %), "
                f"{now - self.started:.0f} s elapsed")
        try:
            if self.tty:
                self.stream.write("\r" + text)
                self.open_line = True
                if share >= 1.0:
                    self.stream.write("\n")
                    self.open_line = False
            elif now - self.last_plain >= self.PLAIN_EVERY_S and share < 1.0:
                self.stream.write(text + "\n")
                self.last_plain = now
            self.stream.flush()
        except (OSError, ValueError):       # a closed stderr must not stop the simulation
            pass

    def close(self) -> None:
        if self.open_line:
            self.stream.write("\n")
            self.open_line = False


def _defaults_epilog() -> str:
    """The plant's scenario defaults, for --help (read from plant.scenarios, not repeated here)."""
    from plant.scenarios import scenario_from_options

    lines = []
    for name in SCENARIOS:
        sc = scenario_from_options(name.replace("-", "_"))
        shape = (f"{sc.width_m:g} x {sc.length_m:g} m" if sc.kind == "lane_change" else f"radius {sc.radius_m:g} m")
        lines.append(f"{name}: {sc.speed_kmh:g} km/h, mu {sc.mu:g}, {shape}, turn-in {sc.turn_in_s:g} s, "
                     f"{sc.duration_s:g} s")
    return "\b\nDefaults:\n" + "\n".join(lines)


@click.command("simulate", epilog=_defaults_epilog())
@click.argument("scenario", required=False, type=click.Choice(SCENARIOS, case_sensitive=False))
@click.option("--suite", type=click.Choice(["paper", "field"], case_sensitive=False),
              help="Write a whole suite instead: the paper's 4 simulations or its 7 field-test manoeuvres.")
@click.option("--speed", "speed_kmh", type=_limited("speed_kmh"), metavar="KMH", help="Initial forward speed, km/h.")
@click.option("--mu", type=_limited("mu"), metavar="MU", help="Road friction coefficient (peak).")
@click.option("--braking", type=click.Choice(["none", "asd", "sc"], case_sensitive=False),
              help="Braking from turn-in: none, asd (anti-lock cycling), sc (slip control).")
@click.option("--radius", "radius_m", type=_limited("radius_m"), metavar="M", help="Circle radius (j-turn, corner), m.")
@click.option("--width", "width_m", type=_limited("width_m"), metavar="M", help="Lane-change lateral shift, m.")
@click.option("--length", "length_m", type=_limited("length_m"), metavar="M", help="Lane-change length, m.")
@click.option("--turn-in", "turn_in_s", type=_limited("turn_in_s"), metavar="S", help="Turn-in (and braking start) time, s.")
@click.option("--duration", "duration_s", type=_limited("duration_s"), metavar="S", help="Length of the record, s.")
@click.option("--format", "fmt", type=click.Choice(["blf", "asc", "mcap", "csv"], case_sensitive=False),
              default="blf", show_default=True, help="Log format.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("sideslip-sim"),
              show_default=True, help="Folder to write into.")
@click.option("--seed", type=int, metavar="N", default=0, show_default=True,
              help="Seed of the sensor noise (in a suite, log i uses SEED + i).")
@click.option("--vehicle", "vehicle_path", type=click.Path(path_type=Path, dir_okay=False),
              help="vehicle.toml to simulate, any layout: the [tractor]/[trailer] form or the general "
                   "[[unit]] form (car, rigid, tractor-semitrailer, B-double; default: the built-in example "
                   "vehicle, the paper's tractor-semitrailer).")
@click.option("--noise/--no-noise", default=True, show_default=True,
              help="Add the plant's sensor noise (--no-noise: exact readings).")
@click.option("--dropout", type=float, default=0.0, show_default=True, metavar="P",
              help="Probability that a sample is lost, per channel (its frame or message is not sent).")
@console.handle_errors
def command(scenario: str | None, suite: str | None, fmt: str, out_dir: Path, seed: int,
            vehicle_path: Path | None, noise: bool, dropout: float, **options: float | str | None) -> int:
    """Write a synthetic log of SCENARIO (j-turn, lane-change, corner) with ground truth.

    Writes the log, its CAN database (blf, asc), a sideslip.toml and vehicle.toml that make
    `sideslip-cli run` work on it as is, and truth.csv (every true state). Options not given
    take the scenario's defaults (below).
    """
    given = {k: v for k, v in options.items() if v is not None}
    if (scenario is None) == (suite is None):
        raise UsageError("give either a SCENARIO (j-turn, lane-change, corner) or --suite paper|field",
                         hint="for example: sideslip-cli simulate lane-change --mu 0.2")
    if suite is not None and given:
        flags = ", ".join(FLAGS[k] for k in given)
        raise UsageError(f"{flags} do not apply to --suite {suite}: its manoeuvres are fixed",
                         hint="simulate a single SCENARIO to change them")
    _check_out(out_dir)

    from plant.export import write_run, write_suite
    from plant.scenarios import SUITES, scenario_from_options
    from plant.simulate import simulate

    vehicle = _vehicle(vehicle_path)
    if vehicle_path is not None and (message := stiffness_note(vehicle, vehicle_path)):
        console.note(message)
    sensors = _sensor_options(noise, dropout)
    fmt = fmt.lower()
    if suite is not None:
        scenarios = SUITES[suite.lower()]
    else:
        scenarios = (scenario_from_options(scenario.lower().replace("-", "_"), **given),)
    runs = []
    quiet = console.settings().quiet
    for i, sc in enumerate(scenarios):
        console.info(f"simulating {sc.name} ({sc.group}, {sc.speed_kmh:g} km/h, mu {sc.mu:g})")
        progress = None if quiet else SimulationProgress(sc.name)
        try:
            runs.append(simulate(sc, vehicle, seed=seed + i, sensors=sensors, progress=progress))
        finally:
            if progress is not None:
                progress.close()
        _say_how_the_run_ended(runs[-1])
    if suite is not None:
        written = write_suite(runs, out_dir, fmt)
        logs = written["logs"]
        console.info(f"wrote {len(logs)} logs, {written['config'].name}, {written['vehicle'].name}"
                     + (f", {written['database'].name}" if "database" in written else "")
                     + f" and their truth files into {out_dir}")
        console.info(f"next: sideslip-cli batch {out_dir}")
    else:
        paths = write_run(runs[0], out_dir, fmt)
        console.info(f"wrote {', '.join(str(p) for p in paths.values())}")
        console.info(f"next: sideslip-cli run {paths['log']}")
    return 0


def _say_how_the_run_ended(run) -> None:
    """One line when the record is shorter than the --duration asked: a braking run that stopped
    (speed below the plant's stop speed) or a run whose integration diverged. Without it the log
    was silently shorter than the user asked for (a 25 s request could give an 8 s log)."""
    end = run.stats.get("end", "duration")
    if end == "duration" or len(run.time_s) == 0:
        return
    sc = run.scenario
    last_s = float(run.time_s[-1])
    if end == "stopped":
        console.note(f"{sc.name}: braked to a stop (the plant ends a braking run at standstill) at {last_s:.2f} s of the "
                     f"{sc.duration_s:g} s asked; the record ends there")
    else:
        console.warn(f"{sc.name}: the simulation {end} at {last_s:.2f} s of the {sc.duration_s:g} s asked; "
                     f"the record ends there: try a lower --speed, a higher --mu or a larger --radius")
