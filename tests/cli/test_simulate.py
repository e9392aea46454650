"""``sideslip-cli simulate`` end to end: every file appears and the log decodes to what the plant produced."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import replace
from pathlib import Path

import can
import cantools
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

import plant.scenarios
from filters.reference import reference_sideslip
from filters.vehicle import load_vehicle
from sideslip_cli.pipeline import missing_for_vehicle
from formats.config import load_config
from formats.importer import import_log
from plant.scenarios import scenario_from_options
from plant.sensors import SensorOptions
from plant.simulate import nominal_cornering_stiffness, simulate
from sideslip_cli.cli import main

REPO = Path(__file__).resolve().parents[2]
START = 1781602200.0        # plant.export.DEFAULT_START_UNIX_S, written out: the logs' promised start
TO_SI = {"m/s": 1.0, "km/h": 1 / 3.6, "deg": math.pi / 180, "deg/s": math.pi / 180, "rad/s": 1.0, "rpm": math.pi / 30,
         "m/s^2": 1.0, "g": 9.80665, "rad": 1.0}


def _si(entry: dict, values) -> np.ndarray:
    v = np.asarray(values, dtype=float) * TO_SI[entry["unit"]] * entry.get("scale", 1.0)
    return -v if entry.get("invert") else v


def _sample(stamps_s: np.ndarray) -> np.ndarray:
    """Index of the 100 Hz plant sample a logged value belongs to (frames carry < 10 ms latency)."""
    return np.floor((np.asarray(stamps_s) - START) * 100.0 + 1e-3).astype(int)


def _decode_can(folder: Path, log: Path) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    config = tomllib.loads((folder / "sideslip.toml").read_text())
    db = cantools.database.load_file(str(folder / config["databases"][0]))
    reader = can.BLFReader(str(log)) if log.suffix == ".blf" else can.ASCReader(str(log), relative_timestamp=True)
    frames = list(reader)
    out = {}
    for name, entry in config["channels"].items():
        if "message" in entry:
            message = db.get_message_by_name(entry["message"])
        else:
            (message,) = [m for m in db.messages if entry["signal"] in [s.name for s in m.signals]]
        stamps = [f.timestamp for f in frames if f.arbitration_id == message.frame_id]
        values = [message.decode(f.data)[entry["signal"]] for f in frames if f.arbitration_id == message.frame_id]
        lsb = abs(_si(entry, [message.get_signal_by_name(entry["signal"]).scale])[0])
        out[name] = (np.array(stamps), _si(entry, values), lsb)
    return out


def _check_imports(log: Path, run, lsb: dict[str, float] | None = None) -> None:
    """formats.import_log resolves every channel and lands within one sample of the plant's values.

    Frames carry 0-6 ms of bus latency, so an aligned 100 Hz value lies between the plant's
    samples k-1 and k (any interpolation or nearest-sample rule gives that), give or take half an
    LSB (``lsb``: SI size per channel, CAN only).
    """
    aligned = import_log(log, load_config(log.parent / "sideslip.toml"))
    # nothing this vehicle could use is missing (the paper vehicle has no trailer2_* sensors)
    missing = missing_for_vehicle(aligned.missing, load_vehicle(log.parent / "vehicle.toml"), aligned.channels)
    assert not missing, missing
    assert set(run.sensors) <= set(aligned.channels)
    n = len(run.time_s)
    assert len(aligned.time_s) == n
    for name, x in run.sensors.items():
        got = aligned.channels[name]
        if name.startswith("wheel_speed"):           # 50 Hz frames: two samples apart
            ok = np.isfinite(got) & np.isfinite(x)
            assert np.max(np.abs(got[ok] - x[ok]) / x[ok]) < 0.01, name
            continue
        lo = np.minimum(x[:-1], x[1:])
        hi = np.maximum(x[:-1], x[1:])
        g = got[1:]
        ok = np.isfinite(lo) & np.isfinite(hi) & np.isfinite(g)
        assert ok.mean() > 0.95, name
        # half an LSB, plus 1 us of timestamp rounding (absolute epoch seconds in float64)
        slack = 0.5 * (lsb or {}).get(name, 0.0) * 1.001 + 1e-4 * np.nanmax(np.abs(np.diff(x)))
        assert np.all((g[ok] >= lo[ok] - slack) & (g[ok] <= hi[ok] + slack)), name


def _invoke(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(REPO / "sideslip_cli" / "templates" / "vehicle.toml")


def test_simulate_blf_writes_every_file_and_decodes_to_the_plant_values(tmp_path: Path, vehicle) -> None:
    result = _invoke("simulate", "lane-change", "--mu", "0.2", "--duration", "2.5", "--turn-in", "0.5",
                     "--seed", "3", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    stem = "lane_change_88kmh_mu020"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [f"{stem}.blf", "sideslip-sim.dbc", "sideslip.toml", "vehicle.toml", "truth.csv"])
    assert f"sideslip-cli run {tmp_path / stem}.blf" in result.output

    scenario = scenario_from_options("lane_change", mu=0.2, duration_s=2.5, turn_in_s=0.5)
    run = simulate(scenario, vehicle, seed=3)
    decoded = _decode_can(tmp_path, tmp_path / f"{stem}.blf")
    assert set(decoded) == set(run.sensors)
    for name, (stamps, values, lsb) in decoded.items():
        expected = run.sensors[name][_sample(stamps)]
        assert np.max(np.abs(values - expected)) <= 0.5 * lsb * (1 + 1e-6) + 1e-12, name
    # noise is on by default: the log is not the clean signal
    clean = run.stats["clean_sensors"]["tractor_yaw_rate"]
    assert np.std(run.sensors["tractor_yaw_rate"] - clean) > 1e-4

    truth = pd.read_csv(tmp_path / "truth.csv")
    np.testing.assert_allclose(truth["beta1_rad"], run.truth["beta1_rad"], rtol=1e-8, atol=1e-12)
    written = load_vehicle(tmp_path / "vehicle.toml")
    assert written.nominal_cornering_stiffness == pytest.approx(nominal_cornering_stiffness(vehicle), rel=1e-15)
    assert written.static_loads == vehicle.static_loads
    m = load_config(tmp_path / "sideslip.toml").manoeuvre_for(tmp_path / f"{stem}.blf")
    assert (m.name, m.group, m.mu) == ("Lane change (low mu)", "Constant speed", 0.2)
    _check_imports(tmp_path / f"{stem}.blf", run, {k: v[2] for k, v in decoded.items()})


def test_simulate_mcap_without_noise_gives_the_clean_readings_and_the_true_sideslip(tmp_path: Path, vehicle) -> None:
    result = _invoke("simulate", "lane-change", "--format", "mcap", "--duration", "3", "--turn-in", "0.2",
                     "--no-noise", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    log = tmp_path / "lane_change_88kmh_mu080.mcap"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([log.name, "sideslip.toml", "vehicle.toml", "truth.csv"])
    run = simulate(scenario_from_options("lane_change", duration_s=3.0, turn_in_s=0.2), vehicle,
                   sensors=SensorOptions(noise=False))
    config = tomllib.loads((tmp_path / "sideslip.toml").read_text())
    with log.open("rb") as fh:
        messages = [(ch.topic, m.log_time * 1e-9, json.loads(m.data)) for _, ch, m in make_reader(fh).iter_messages()]
    decoded = {}
    for name, entry in config["channels"].items():
        rows = [(t, d) for topic, t, d in messages if topic == entry["topic"]]
        values = []
        for _, d in rows:
            for part in entry["field"].split("."):
                d = d[part]
            values.append(d)
        stamps = np.array([t for t, _ in rows])
        decoded[name] = _si(entry, values)
        np.testing.assert_allclose(decoded[name], run.sensors[name][_sample(stamps)], rtol=1e-9, atol=1e-12,
                                   err_msg=name)
    # physics, end to end: the reference sideslip from the logged INS, moved by the written [ins]
    # offset, is the plant's true tractor sideslip (0.8 deg peak; leaving out the INS height above
    # the roll axis would cost 0.034 deg here); the logged yaw rate is the true one, sign included
    cfg = load_config(tmp_path / "sideslip.toml")
    beta = reference_sideslip(decoded["speed"], decoded["lateral_speed"], decoded["tractor_yaw_rate"],
                              decoded["tractor_roll_rate"], cfg.ins_offset_m)
    err_deg = np.degrees(np.abs(beta - run.truth["beta1_rad"]))
    assert np.degrees(np.abs(run.truth["beta1_rad"])).max() > 0.5
    assert err_deg.max() < 0.003, err_deg.max()
    np.testing.assert_allclose(decoded["tractor_yaw_rate"], run.truth["r1_rad_s"], atol=2e-4)
    _check_imports(log, run)


def test_sideslip_cli_run_works_on_the_written_folder_as_is(tmp_path: Path) -> None:
    sim, out = tmp_path / "sim", tmp_path / "out"
    result = _invoke("simulate", "lane-change", "--duration", "3", "--turn-in", "0.3", "--no-noise", "--out", str(sim))
    assert result.exit_code == 0, result.output
    log = sim / "lane_change_88kmh_mu080.blf"
    result = _invoke("run", str(log), "--observers", "kf,laukf", "--no-plots", "--engine", "numpy", "--out", str(out))
    assert result.exit_code == 0, result.output
    rms = pd.read_csv(out / log.stem / "rms.csv")
    assert list(rms["observer"]) == ["kf", "laukf"]
    assert (rms["manoeuvre"] == "Lane change (high mu)").all() and np.isfinite(rms["rms_deg"]).all()
    # the pipeline's reference sideslip, from the log through sideslip.toml, is the plant's truth
    series = pd.read_csv(out / log.stem / "timeseries.csv")
    truth = pd.read_csv(sim / "truth.csv")
    assert len(series) == len(truth)
    np.testing.assert_allclose(series["time"], truth["time_s"], atol=1e-6)
    err = np.abs(series["beta_ref_deg"] - np.degrees(truth["beta1_rad"]))
    assert err.max() < 0.01, err.max()
    np.testing.assert_allclose(series["speed_m_s"], truth["speed_m_s"], atol=0.01)


def test_suite_field_writes_the_seven_table_1_manoeuvres_into_one_config(tmp_path: Path, monkeypatch) -> None:
    # 1 s records; corners entered from a straight (no settling phase before t = 0) to keep it fast
    short = tuple(replace(sc, duration_s=1.0, turn_in_s=0.5, entry="early") for sc in plant.scenarios.SUITES["field"])
    monkeypatch.setitem(plant.scenarios.SUITES, "field", short)
    result = _invoke("simulate", "--suite", "field", "--format", "asc", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    data = tomllib.loads((tmp_path / "sideslip.toml").read_text())
    files = [m["file"] for m in data["manoeuvre"]]
    assert len(files) == 7 and len(set(files)) == 7
    assert all((tmp_path / f).is_file() and (tmp_path / f.replace(".asc", ".truth.csv")).is_file() for f in files)
    assert [(m["name"], m["group"], m["mu"]) for m in data["manoeuvre"]] == [(s.name, s.group, s.mu) for s in short]
    groups = {m["group"] for m in data["manoeuvre"]}
    assert groups == {"Constant speed", "ASD braking", "SC braking"}
    # the ASC logs decode as well, each starting SUITE_SPACING_S after the previous
    decoded = _decode_can(tmp_path, tmp_path / files[0])
    assert decoded["speed"][1][0] == pytest.approx(35 / 3.6, abs=0.3)
    cfg = load_config(tmp_path / "sideslip.toml")
    assert len(cfg.manoeuvres) == 7


def test_suite_paper_writes_the_four_simulations(tmp_path: Path, monkeypatch) -> None:
    short = tuple(replace(sc, duration_s=1.0, turn_in_s=0.5) for sc in plant.scenarios.SUITES["paper"])
    monkeypatch.setitem(plant.scenarios.SUITES, "paper", short)
    result = _invoke("simulate", "--suite", "paper", "--format", "mcap", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    config = load_config(tmp_path / "sideslip.toml")
    assert sorted(m.file for m in config.manoeuvres) == sorted(
        ["j_turn_88kmh_mu080.mcap", "lane_change_88kmh_mu080.mcap", "j_turn_88kmh_mu020.mcap",
         "lane_change_88kmh_mu020.mcap"])
    assert {m.mu for m in config.manoeuvres} == {0.8, 0.2}
    assert all((tmp_path / m.file).is_file() for m in config.manoeuvres)
    assert f"sideslip-cli batch {tmp_path}" in result.output


@pytest.mark.parametrize("args, expected", [
    ((), "give either a SCENARIO"),
    (("corner", "--suite", "paper"), "give either a SCENARIO"),
    (("--suite", "paper", "--mu", "0.3"), "--mu do not apply to --suite paper"),
    (("j-turn", "--mu", "7"), "--mu': 7.0 is not in the range 0.05<=x<=1.5"),
])
def test_bad_usage_is_one_line_and_exit_2(tmp_path: Path, args, expected) -> None:
    result = _invoke("simulate", *args, "--out", str(tmp_path / "out"))
    assert result.exit_code == 2, result.output
    assert expected in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "out").exists()


def test_a_users_sideslip_toml_is_never_overwritten(tmp_path: Path) -> None:
    (tmp_path / "sideslip.toml").write_text("# my test day\n")
    result = _invoke("simulate", "corner", "--duration", "1", "--out", str(tmp_path))
    assert result.exit_code == 2
    assert (tmp_path / "sideslip.toml").read_text() == "# my test day\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sideslip.toml"]


def test_dropout_removes_frames_and_the_config_says_how_many(tmp_path: Path, vehicle) -> None:
    result = _invoke("simulate", "j-turn", "--duration", "1", "--turn-in", "0.2", "--dropout", "0.05",
                     "--seed", "4", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    run = simulate(scenario_from_options("j_turn", duration_s=1.0, turn_in_s=0.2), vehicle, seed=4,
                   sensors=SensorOptions(dropout=0.05))
    lost = np.isnan(run.sensors["tractor_yaw_rate"]) | np.isnan(run.sensors["tractor_roll_rate"])
    assert 0 < lost.sum() < 20
    decoded = _decode_can(tmp_path, tmp_path / "j_turn_88kmh_mu080.blf")
    assert len(decoded["tractor_yaw_rate"][0]) == len(run.time_s) - lost.sum()      # one RateVehicle frame each
    assert f"RateVehicle {lost.sum()}" in (tmp_path / "sideslip.toml").read_text()
    bad = _invoke("simulate", "j-turn", "--dropout", "1.5", "--out", str(tmp_path / "x"))
    assert bad.exit_code == 2 and "dropout must lie in" in bad.output
    assert not (tmp_path / "x").exists()


def test_vehicle_option_simulates_that_vehicle(tmp_path: Path, vehicle) -> None:
    mine = tmp_path / "mine.toml"
    text = (REPO / "sideslip_cli" / "templates" / "vehicle.toml").read_text()
    mine.write_text(text.replace("yaw_inertia = 4.0e5", "yaw_inertia = 2.5e5"))
    result = _invoke("simulate", "j-turn", "--duration", "1", "--turn-in", "0.2", "--vehicle", str(mine), "--out", str(tmp_path / "o"))
    assert result.exit_code == 0, result.output
    assert load_vehicle(tmp_path / "o" / "vehicle.toml").trailer.yaw_inertia == 2.5e5


def test_axle_stiffnesses_the_plant_does_not_simulate_are_named_in_a_note(tmp_path: Path) -> None:
    # the plant's tyres are tyres x [tyre] lateral_stiffness: a rear axle given 30 % stiffer is not
    # simulated so, and the vehicle.toml written has the plant's value; the note says both
    from sideslip_cli.commands.simulate import stiffness_note

    car = REPO / "examples" / "vehicles" / "car.toml"
    vehicle = load_vehicle(car)
    plant = nominal_cornering_stiffness(vehicle)
    text = car.read_text()
    lines = text.splitlines()
    axle_lines = [i for i, line in enumerate(lines) if line.strip().startswith("cornering_stiffness")]
    for i, c in zip(axle_lines, plant):         # the plant's own values: nothing to say
        lines[i] = f"  cornering_stiffness = {c!r}"
    exact = tmp_path / "exact.toml"
    exact.write_text("\n".join(lines) + "\n")
    assert stiffness_note(load_vehicle(exact), exact) is None
    lines[axle_lines[1]] = f"  cornering_stiffness = {1.3 * plant[1]!r}"
    stiff = tmp_path / "stiff.toml"
    stiff.write_text("\n".join(lines) + "\n")
    result = _invoke("simulate", "lane-change", "--duration", "0.5", "--vehicle", str(stiff), "--out", str(tmp_path / "o"))
    assert result.exit_code == 0, result.output
    notes = [line for line in result.output.splitlines() if line.startswith("note: ")]
    assert len(notes) == 1 and "stiff.toml" in notes[0] and f"1r {1.3 * plant[1]:.4g} -> {plant[1]:.4g}" in notes[0]
    assert "1f" not in notes[0]
    written = load_vehicle(tmp_path / "o" / "vehicle.toml").nominal_cornering_stiffness
    assert written[1] == pytest.approx(plant[1])


def test_a_braking_run_that_stops_before_its_duration_says_so(tmp_path: Path) -> None:
    """--duration 5 on a braking run from 10 km/h gave a 1 s log without a word."""
    result = _invoke("simulate", "corner", "--speed", "10", "--mu", "0.8", "--braking", "sc", "--turn-in", "0",
                     "--duration", "5", "--format", "csv", "--no-noise", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    truth = pd.read_csv(tmp_path / "truth.csv")
    last_s = truth["time_s"].iloc[-1]
    assert last_s < 4.0                          # the plant stopped the record early
    notes = [line for line in result.stderr.splitlines() if line.startswith("note:") and "braked to a stop" in line]
    assert len(notes) == 1, result.stderr
    assert f"at {last_s:.2f} s of the 5 s asked" in notes[0]
