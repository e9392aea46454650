"""Another vehicle: a 44 t combination with other geometry and explicit [static_loads], and an unladen one.

The same vehicle.toml drives the plant (``simulate --vehicle``) and the estimation.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from filters.layout import OBSERVERS

from .conftest import cli, engine_for

G = 9.80665  # m/s^2, standard gravity

HEAVY = {  # 44 t: 9 t tractor (longer wheelbase), 35 t trailer with the axle group further back
    ("tractor", "mass"): 9000.0, ("tractor", "sprung_mass"): 7200.0, ("tractor", "yaw_inertia"): 42000.0,
    ("tractor", "front_axle"): 1.5, ("tractor", "rear_axle"): 2.3, ("tractor", "hitch"): 1.9,
    ("trailer", "mass"): 35000.0, ("trailer", "sprung_mass"): 32500.0, ("trailer", "yaw_inertia"): 5.2e5,
    ("trailer", "hitch"): 6.6, ("trailer", "middle_axle"): 1.6, ("trailer", "roll_inertia"): 4.2e4,
    ("trailer", "roll_axis_to_cog"): 1.35,
}
LIGHT = {  # an unladen trailer: 7 t, low CoG
    ("trailer", "mass"): 7000.0, ("trailer", "sprung_mass"): 5200.0, ("trailer", "yaw_inertia"): 1.1e5,
    ("trailer", "roll_inertia"): 9000.0, ("trailer", "roll_axis_to_cog"): 0.6,
}


def _vehicle_toml(base: str, changes: dict, static_loads: dict | None = None) -> str:
    sections = re.split(r"(?m)^(\[[a-z_]+\])\s*$", base)
    out, current = [], None
    for part in sections:
        if re.fullmatch(r"\[[a-z_]+\]", part):
            current = part[1:-1]
            out.append(part)
            continue
        for (section, key), value in changes.items():
            if section == current:
                part, n = re.subn(rf"(?m)^{key}\s*=\s*[-0-9.eE+]+", f"{key} = {value!r}", part)
                assert n == 1, (section, key)
        out.append(part)
    text = "".join(out)
    if static_loads:
        text += "\n[static_loads]\n" + "".join(f"{k} = {v!r}\n" for k, v in static_loads.items())
    return text


@pytest.fixture(scope="module")
def example_toml() -> str:
    return (Path(__file__).resolve().parents[2] / "examples" / "vehicle.toml").read_text()


def _simulate_and_run(tmp_path: Path, vehicle_text: str):
    vehicle = tmp_path / "truck.toml"
    vehicle.write_text(vehicle_text)
    sim = tmp_path / "sim"
    result = cli("simulate", "lane-change", "--speed", "60", "--duration", "4", "--turn-in", "1", "--length", "40", "--format", "csv",
                 "--vehicle", vehicle, "--out", sim, "--seed", "2")
    assert result.exit_code == 0, result.stderr
    log = next(sim.glob("lane_change_*.csv"))
    out = tmp_path / "out"
    run = cli("run", log, "--out", out, "--no-plots", "--engine", engine_for())
    assert run.exit_code == 0, run.stderr
    return sim, pd.read_csv(out / log.stem / "rms.csv").set_index("observer"), pd.read_csv(sim / "truth.csv")


def test_44_t_with_explicit_static_loads(tmp_path, example_toml):
    total = (9000.0 + 35000.0) * G
    loads = {"tractor_front": 62000.0, "tractor_rear": 115000.0}
    rest = total - sum(loads.values())
    loads.update(trailer_front=0.36 * rest, trailer_middle=0.33 * rest, trailer_rear=0.31 * rest)
    sim, rms, truth = _simulate_and_run(tmp_path, _vehicle_toml(example_toml, HEAVY, loads))
    # the plant carried the given loads (2 tyres per trailer axle, 2 front tyres) ...
    assert truth["fz_1fl_N"].iloc[0] == pytest.approx(loads["tractor_front"] / 2, rel=1e-6)
    assert truth["fz_2rl_N"].iloc[0] == pytest.approx(loads["trailer_rear"] / 2, rel=1e-6)
    # ... and the estimation read the same vehicle
    written = (sim / "vehicle.toml").read_text()
    assert "mass = 35000.0" in written and "trailer_rear = " in written
    assert list(rms.index) == list(OBSERVERS)
    assert (rms["rms_deg"] < 0.3).all(), rms["rms_deg"]
    assert np.degrees(np.abs(truth["beta1_rad"])).max() > 0.3


def test_unladen_trailer(tmp_path, example_toml):
    _, rms, truth = _simulate_and_run(tmp_path, _vehicle_toml(example_toml, LIGHT))
    assert (rms["rms_deg"] < 0.3).all(), rms["rms_deg"]
    # derived loads: the axles carry the whole weight at rest
    axle_columns = [c for c in truth.columns if c.startswith("fz_")]
    assert truth[axle_columns].iloc[0].sum() == pytest.approx((7500.0 + 7000.0) * G, rel=1e-3)
