"""Simulated CSV logs of any layout, from the observers' own linear model (an oracle for the pipeline).

:func:`write_linear_log` drives ``filters.model.linear_state_space`` of a vehicle.toml (any layout)
with a steer sine at constant speed, integrates it exactly for the zero-order-held steer
(``scipy.signal.cont2discrete``), and writes a CSV table with every sensor the layout has
(``ModelLayout.measurement_channels``, from ``linear_output_matrices``), the wheel speeds of every
axle (rolling at the forward speed: no slip), and the reference (``lateral_speed`` = u tan beta1 or
a measured ``sideslip``), with a sideslip.toml that maps them. The truth is the model's beta1.
The model is exactly the observers' with nominal tyres, so a working observer follows it closely.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import cont2discrete

from filters.model import linear_output_matrices, linear_state_space
from filters.vehicle import load_vehicle

REPO = Path(__file__).resolve().parents[2]
# every shipped layout: --layout name -> its example vehicle.toml
LAYOUT_VEHICLES = {
    "tractor-semitrailer": REPO / "examples" / "vehicle.toml",
    "car": REPO / "examples" / "vehicles" / "car.toml",
    "rigid": REPO / "examples" / "vehicles" / "rigid-truck.toml",
    "tractor-6x4-tandem": REPO / "examples" / "vehicles" / "tractor-6x4-tandem.toml",
    "b-double": REPO / "examples" / "vehicles" / "b-double.toml",
}
RATE_HZ = 100.0
# (speed m/s, steer amplitude rad) per layout, so that beta1 is well excited: a car at 20 m/s is near
# the speed where its sideslip changes sign (RMS 0.06 deg), at 10 m/s with 0.05 rad it is 0.59 deg;
# the 6x4 tractor's and the B-double's steady beta1 gain is near zero at 20 m/s (0.09, 0.03), 0.33
# and 0.30 at 12 m/s
MANOEUVRE = {"car": (10.0, 0.05), "tractor-6x4-tandem": (12.0, 0.03), "b-double": (12.0, 0.03)}
DEFAULT_MANOEUVRE = (20.0, 0.02)


def layout_log(folder: Path, layout: str, **options) -> "LinearLog":
    """:func:`write_linear_log` of a shipped layout with its manoeuvre (:data:`MANOEUVRE`)."""
    speed, steer = MANOEUVRE.get(layout, DEFAULT_MANOEUVRE)
    return write_linear_log(folder, LAYOUT_VEHICLES[layout], speed_m_s=speed, steer_amplitude_rad=steer, **options)


@dataclass(frozen=True)
class LinearLog:
    log: Path
    config: Path
    vehicle: object
    beta1_rad: np.ndarray     # (N,) the model's unit-1 sideslip


def write_linear_log(folder: Path, vehicle_path: Path, *, speed_m_s: float = 20.0, duration_s: float = 3.5,
                     steer_amplitude_rad: float = 0.02, steer_period_s: float = 2.0, reference: str = "lateral_speed",
                     aliases: bool = False, extra_channels: dict[str, np.ndarray] | None = None,
                     seed: int = 0) -> LinearLog:
    """Write ``<folder>/log.csv`` and ``<folder>/sideslip.toml`` (its vehicle is ``vehicle_path``).

    ``reference``: "lateral_speed" (INS at the CoG), "sideslip" (a measured sideslip in deg) or
    "both". ``aliases``: map unit 1's sensors as yaw_rate/lat_accel/roll_rate. Sensor noise is
    small and seeded (0.05 m/s^2, 0.2 deg/s).
    """
    folder.mkdir(parents=True, exist_ok=True)
    vehicle = load_vehicle(vehicle_path)
    layout = vehicle.layout
    A, B = linear_state_space(vehicle, speed_m_s)
    C, D = linear_output_matrices(vehicle, speed_m_s)
    dt = 1.0 / RATE_HZ
    Ad, Bd, *_ = cont2discrete((A, B[:, None], C, D[:, None]), dt, method="zoh")
    t = np.arange(0.0, duration_s, dt)
    # a lane-change-like steer: one sine period after 0.5 s straight, then straight again
    phase = (t - 0.5) / steer_period_s
    steer = np.where((phase >= 0) & (phase <= 1), steer_amplitude_rad * np.sin(2 * np.pi * phase), 0.0)
    x = np.zeros(layout.nx)
    states = np.empty((t.size, layout.nx))
    for k, d in enumerate(steer):
        states[k] = x
        x = Ad @ x + Bd[:, 0] * d
    z = states @ C.T + np.outer(steer, D)
    rng = np.random.default_rng(seed)
    columns: dict[str, np.ndarray] = {"time_s": t, "speed": np.full(t.shape, speed_m_s), "steer": steer}
    for row, (name, kind) in enumerate(zip(layout.measurement_channels, layout.measurement_kinds)):
        sigma = 0.05 if kind == "lat_accel" else np.radians(0.2)
        columns[name] = z[:, row] + sigma * rng.standard_normal(t.size)
    beta1 = states[:, layout.beta1]
    if reference in ("lateral_speed", "both"):
        columns["lateral_speed"] = speed_m_s * np.tan(beta1)
    if reference in ("sideslip", "both"):
        columns["sideslip_deg"] = np.degrees(beta1)
    radius = vehicle.rolling_radius
    if radius is not None:
        for tag in vehicle.axle_tags:
            for name in layout.wheel_speed_channels[tag]:
                columns[name] = np.full(t.shape, speed_m_s / radius)
    for name, values in (extra_channels or {}).items():
        columns[name] = values
    log = folder / "log.csv"
    header = ",".join(columns)
    data = np.column_stack(list(columns.values()))
    np.savetxt(log, data, delimiter=",", header=header, comments="", fmt="%.9g")

    alias = {"tractor_yaw_rate": "yaw_rate", "tractor_lat_accel": "lat_accel", "tractor_roll_rate": "roll_rate"}
    units = {"speed": "m/s", "steer": "rad", "lateral_speed": "m/s", "sideslip_deg": "deg"}
    (folder / "vehicle.toml").write_bytes(Path(vehicle_path).read_bytes())
    lines = ['vehicle = "vehicle.toml"', f"rate = {RATE_HZ:g}", "min_speed = 2.0",
             "[table]", 'time_column = "time_s"', 'time_unit = "s"', "[channels]"]
    for name in columns:
        if name == "time_s":
            continue
        canonical = "sideslip" if name == "sideslip_deg" else name
        key = alias.get(canonical, canonical) if aliases else canonical
        unit = units.get(name) or ("m/s^2" if name.endswith("lat_accel") else "rad/s")
        lines.append(f'{key} = {{ column = "{name}", unit = "{unit}" }}')
    config = folder / "sideslip.toml"
    config.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return LinearLog(log=log, config=config, vehicle=vehicle, beta1_rad=beta1)


def run_cli(log: LinearLog, out: Path, *extra: str):
    """``sideslip-cli run`` on the log (engine: conftest.engine_for) -> click Result."""
    from click.testing import CliRunner

    from sideslip_cli.cli import main

    from .conftest import engine_for

    return CliRunner().invoke(main, ["run", str(log.log), "--config", str(log.config), "--out", str(out),
                                     "--engine", engine_for(), *extra])


def check_layout_result(log: LinearLog, out: Path, result, observers: tuple[str, ...] | None = None) -> dict:
    """What every layout's result must hold; returns the parsed result for further checks.

    Every observer's RMS against the model's beta1 is finite and at most half the RMS of beta1
    itself (estimating zero); the columns follow the layout: slips per axle tag, the adaptive states
    per group, the layout's sensors; summary.json names the units, axles and groups.
    """
    import json

    import pandas as pd

    from filters.layout import OBSERVERS

    assert result.exit_code == 0, result.output
    folder = out / log.log.stem
    rms = pd.read_csv(folder / "rms.csv", keep_default_na=False, na_values={"rms_deg": [""]}).set_index("observer")
    ts = pd.read_csv(folder / "timeseries.csv")
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    vehicle = log.vehicle
    zero_rms_deg = float(np.sqrt(np.mean(np.degrees(log.beta1_rad[ts["valid"].to_numpy() == 1]) ** 2)))
    observers = tuple(observers or OBSERVERS)
    assert list(rms.index) == list(observers)
    for obs in observers:
        assert rms.loc[obs, "failure"] == "", (obs, rms.loc[obs, "failure"])
        assert np.isfinite(rms.loc[obs, "rms_deg"]) and rms.loc[obs, "rms_deg"] < 0.5 * zero_rms_deg, \
            (obs, rms.loc[obs, "rms_deg"], zero_rms_deg)
    # columns of this layout, and none of another's
    assert sorted(c for c in ts.columns if c.startswith("slip_")) == sorted(f"slip_{t}" for t in vehicle.axle_tags)
    for obs in [o for o in ("laekf", "laukf", "laukfe") if o in observers]:
        assert sorted(c for c in ts.columns if c.startswith("dC_") and c.endswith(f"_{obs}")) == \
            sorted(f"{s}_{obs}" for s in vehicle.adaptive_state_names)
    if "fukf" in observers:
        assert {"mu0_fukf", "mu_ratio_fukf", "vf_fukf"} <= set(ts.columns)
    for name in vehicle.layout.measurement_channels:
        assert f"{name}_{'m_s2' if name.endswith('lat_accel') else 'rad_s'}" in ts.columns
    layout = summary["layout"]
    assert layout["axle_tags"] == list(vehicle.axle_tags)
    assert [u["name"] for u in layout["units"]] == [u.name for u in vehicle.units]
    nominal = summary["nominal_cornering_stiffness_N_per_rad"]
    assert list(nominal) == list(vehicle.adaptive_groups)
    assert sum(nominal.values()) == sum(vehicle.nominal_cornering_stiffness)
    return {"rms": rms, "timeseries": ts, "summary": summary, "zero_rms_deg": zero_rms_deg}
