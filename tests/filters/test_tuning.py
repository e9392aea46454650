"""Tuning presets against paper Appendix 2, user files, and errors naming file and key."""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest

from filters.errors import ConfigError
from filters.observers import Observer
from filters.tuning import load_tuning

R_PAPER = (0.096, 1.5e-5, 4.5e-4, 0.049, 1.1e-5, 4.7e-5)   # Appendix 2, all observers


def test_presets_reproduce_appendix_2():
    for preset in ("simulation", "experiment"):
        t = load_tuning(preset)
        assert t.r == R_PAPER
        assert t.observers["kf"].q == (1e-4,) * 8
    sim, exp = load_tuning("simulation"), load_tuning("experiment")
    assert sim.observers["laukf"].q == (1e-6, 1e-6, 1e-6, 1e-3, 1e-6, 1e-6, 1e-6, 1e-3)
    assert sim.observers["laukf"].q_dC == (1.0, 1.0, 1.0)                 # C0^2
    assert sim.observers["laekf"].q == sim.observers["laukf"].q              # Q_LAEKF = Q_LAUKF
    assert sim.observers["fukf"].q[8:] == (1e-1, 1e2, 10.0)
    assert exp.observers["laukf"].q == (1e-6, 1e-6, 1e-6, 2e-2, 1e-6, 1e-6, 1e-6, 2e-2)
    assert exp.observers["laukf"].q_dC == pytest.approx((1 / 14, 1 / 6, 1 / 4))
    assert exp.observers["fukf"].q == (1e-6, 1e-6, 1e-6, 2e-2, 1e-6, 1e-6, 1e-6, 2e-2, 1e-1, 1e2, 10.0)
    # no experiment Q for the LAEKF in the paper: the LAUKF's is used, and the file says so
    assert exp.observers["laekf"].q == exp.observers["laukf"].q
    assert exp.observers["laekf"].q_dC == exp.observers["laukf"].q_dC
    text = resources.files("filters").joinpath("tuning.toml").read_text(encoding="utf-8")
    assert "no experiment Q for the LAEKF" in text
    for t in (sim, exp):
        assert t.observers["laukfe"].eigenvalue_cap == (5e8, 1e9, 1.5e9)
        assert t.observers["fukf"].x0_extra == (0.01, 0.5, 6.0)
        assert t.observers["fukf"].clamp == {"mu0_min": 0.01, "mu_ratio_min": 0.2, "mu_ratio_max": 1.0}
        assert t.q_meaning in ("spectral_density", "per_step")


def test_dC_noise_scales_with_the_vehicle_nominal_stiffness(example_vehicle):
    obs = Observer("laukf", [example_vehicle], load_tuning("experiment"))
    c = example_vehicle.nominal_cornering_stiffness
    expected = np.array([c[0] ** 2 / 14, c[1] ** 2 / 6, (c[2] + c[3] + c[4]) ** 2 / 4])
    np.testing.assert_allclose(np.diag(obs.q[0])[8:], expected, rtol=1e-12)


def test_q_meaning_is_applied():
    t = load_tuning("experiment")
    q = np.diag([1.0, 2.0])
    if t.q_meaning == "spectral_density":
        np.testing.assert_allclose(t.discrete_q(q, 0.01), q * 0.01)
    else:
        np.testing.assert_allclose(t.discrete_q(q, 0.01), q)


def _user_file(tmp_path, mutate=None):
    data = tomllib.loads(resources.files("filters").joinpath("tuning.toml").read_text(encoding="utf-8"))["experiment"]
    if mutate:
        mutate(data)
    lines = []

    def emit(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) or all(not isinstance(x, dict) for x in v.values()) and prefix}
        tables = {k: v for k, v in table.items() if isinstance(v, dict) and k not in scalars}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml(v)}")
        for k, v in tables.items():
            emit(f"{prefix}.{k}" if prefix else k, v)

    emit("", data)
    path = tmp_path / "my_tuning.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _toml(v):
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(float(v)) if isinstance(v, float) else str(v)


def test_user_file_loads_and_changes_take_effect(tmp_path):
    def change(d):
        d["name"] = "mine"
        d["kf"]["q"]["beta1"] = 3e-5
        d["speed_rate_terms"] = True
    t = load_tuning(_user_file(tmp_path, change))
    assert t.name == "mine" and t.observers["kf"].q[2] == 3e-5 and t.speed_rate_terms is True
    assert load_tuning("experiment").speed_rate_terms is False   # the paper's constant-speed model
    assert t.source.endswith("my_tuning.toml")


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d.pop("q_meaning"), "q_meaning"),
    (lambda d: d.__setitem__("q_meaning", "per_second"), "q_meaning"),
    (lambda d: d["kf"]["q"].pop("beta1"), "kf.q"),
    (lambda d: d["laukf"]["q"].__setitem__("r1", -1.0), "laukf.q.r1"),
    (lambda d: d["R"].__setitem__("trailer_yaw_rate", 0.0), "R"),
    (lambda d: d["laukfe"].pop("eigenvalue_cap"), "eigenvalue_cap"),
    (lambda d: d["fukf"].__setitem__("typo", 1.0), "typo"),
    (lambda d: d["laukf"].__setitem__("stiffness_range", {"min_fraction": 1.5, "max_fraction": 3.0}), "stiffness_range"),
    (lambda d: d.__setitem__("speed_rate_terms", "yes"), "speed_rate_terms"),
    (lambda d: d.__setitem__("innovation_gate", 0.5), "innovation_gate"),
])
def test_bad_user_file_names_file_and_key(tmp_path, mutate, key):
    path = _user_file(tmp_path, mutate)
    with pytest.raises(ConfigError) as info:
        load_tuning(path)
    message = str(info.value)
    assert "my_tuning.toml" in message and key in message
    assert info.value.exit_status == 2


def test_unknown_preset_and_broken_toml(tmp_path):
    with pytest.raises(ConfigError, match="neither a preset nor a file"):
        load_tuning("fast")
    bad = tmp_path / "broken.toml"
    bad.write_text("q_meaning = \n", encoding="utf-8")
    with pytest.raises(ConfigError, match="broken.toml.*TOML"):
        load_tuning(bad)


def test_tuning_to_dict_is_plain():
    d = load_tuning("experiment").to_dict()
    assert d["q_meaning"] and d["observers"]["laukfe"]["eigenvalue_cap"] == [5e8, 1e9, 1.5e9]


# ---- tuning on any layout: resolution by state kind (filters.tuning.Tuning.resolve) ----------------

def _example(name):
    from pathlib import Path

    from filters.vehicle import load_vehicle
    root = Path(__file__).resolve().parents[2] / "examples"
    return load_vehicle(root / "vehicle.toml" if name == "paper" else root / "vehicles" / f"{name}.toml")


def test_resolution_by_kind_on_every_layout():
    t = load_tuning("experiment")
    paper = t.resolve(_example("paper"))
    assert paper.r == t.r and paper.observers["laukf"].q == t.observers["laukf"].q      # the paper's, unchanged
    assert paper.observers["laukfe"].eigenvalue_cap == t.observers["laukfe"].eigenvalue_cap
    b = t.resolve(_example("b-double"))
    kf = dict(zip(b.state_names, b.observers["laukf"].q))
    assert b.state_names[8:] == ("phi3", "phi3_dot", "beta3", "r3")
    assert [kf[n] for n in ("phi3", "phi3_dot", "beta3", "r3")] == [kf[n] for n in ("phi2", "phi2_dot", "beta2", "r2")]
    assert kf["r3"] == 2e-2 and kf["beta3"] == 1e-6
    r = dict(zip(b.measurement_channels, b.r))
    assert r["trailer2_yaw_rate"] == r["trailer_yaw_rate"] == 1.1e-5 and r["tractor_lat_accel"] == 0.096
    assert b.sources["beta3"] == "beta2" and b.sources["trailer2_roll_rate"] == "trailer_roll_rate"
    assert b.group_names == ("dC_1f", "dC_1r", "dC_2", "dC_3") and b.sources["dC_3"] == "dC_2"
    assert b.observers["laukf"].q_dC == pytest.approx((1 / 14, 1 / 6, 1 / 4, 1 / 4))
    car = t.resolve(_example("car"))
    assert car.state_names == ("beta1", "r1") and car.observers["kf"].q == (1e-4, 1e-4)
    assert car.r == (0.096, 1.5e-5) and car.observers["laukfe"].eigenvalue_cap == (5e8, 1e9)
    tandem = t.resolve(_example("tractor-6x4-tandem"))
    # named groups by kind: the steered front from dC_1f, the drive tandem from dC_1r
    assert tandem.group_names == ("dC_tractor_front", "dC_tractor_rear", "dC_2")
    assert [tandem.sources[g] for g in tandem.group_names] == ["dC_1f", "dC_1r", "dC_2"]
    assert tandem.observers["laukf"].p0_dC == (0.01, 0.01, 0.01)


def test_user_names_of_the_layout_win(tmp_path):
    def change(d):
        d["laukfe"]["q"]["beta3"] = 7e-7
        d["laukfe"]["eigenvalue_cap"]["dC_3"] = 2e9
        d["R"]["trailer2_yaw_rate"] = 3e-5
    t = load_tuning(_user_file(tmp_path, change))
    b = t.resolve(_example("b-double"))
    q = dict(zip(b.state_names, b.observers["laukfe"].q))
    assert q["beta3"] == 7e-7 and q["beta2"] == 1e-6
    assert b.observers["laukfe"].eigenvalue_cap == (5e8, 1e9, 1.5e9, 2e9)
    assert dict(zip(b.measurement_channels, b.r))["trailer2_yaw_rate"] == 3e-5 and b.sources["trailer2_yaw_rate"] == "trailer2_yaw_rate"
    # the observer uses the resolved vectors: beta3 is state 10 of the B-double
    obs = Observer("laukfe", [_example("b-double")], t)
    assert obs.q[0, 10, 10] == 7e-7 and obs.R[7, 7] == 3e-5


def test_tandem_group_name_overrides_its_kind(tmp_path):
    t = load_tuning(_user_file(tmp_path, lambda d: d["laukf"]["q_dC_per_nominal_squared"].__setitem__("dC_tractor_rear", 0.5)))
    tandem = _example("tractor-6x4-tandem")
    assert t.resolve(tandem).observers["laukf"].q_dC == pytest.approx((1 / 14, 0.5, 1 / 4))
    c0 = tandem.nominal_cornering_stiffness
    obs = Observer("laukf", [tandem], t)
    assert obs.q[0, 9, 9] == pytest.approx(0.5 * (c0[1] + c0[2]) ** 2)


def test_r_auto_applies_per_layout_channel(tmp_path):
    t = load_tuning(_user_file(tmp_path, lambda d: d["R"].__setitem__("trailer_yaw_rate", "auto")))
    b = t.resolve(_example("b-double"))
    assert b.r_auto == ("trailer_yaw_rate", "trailer2_yaw_rate")
    assert t.resolve(_example("car")).r_auto == ()


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["kf"]["q"].__setitem__("beta4", 1e-4), "kf.q"),          # no layout has a unit 4
    (lambda d: d["laukf"]["q_dC_per_nominal_squared"].__setitem__("dc_rear", 0.1), "dc_rear"),
    (lambda d: d["R"].__setitem__("trailer3_yaw_rate", 1e-5), "trailer3_yaw_rate"),
])
def test_unknown_names_are_config_errors_at_load(tmp_path, mutate, key):
    with pytest.raises(ConfigError) as info:
        load_tuning(_user_file(tmp_path, mutate))
    assert "my_tuning.toml" in str(info.value) and key in str(info.value)


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["kf"]["q"].__setitem__("beta3", 1e-4), "kf.q.beta3"),
    (lambda d: d["laukf"]["p0_dC_per_nominal_squared"].__setitem__("dC_tractor_rear", 0.1), "laukf.p0_dC.dC_tractor_rear"),
    (lambda d: d["R"].__setitem__("trailer2_lat_accel", 0.05), "R.trailer2_lat_accel"),
])
def test_names_the_vehicle_lacks_are_config_errors_at_resolve(tmp_path, mutate, key):
    t = load_tuning(_user_file(tmp_path, mutate))
    car = _example("car")
    with pytest.raises(ConfigError) as info:
        t.resolve(car)
    message = str(info.value)
    assert "my_tuning.toml" in message and key in message and info.value.exit_status == 2
    with pytest.raises(ConfigError):
        Observer("laukf" if "laukf" in key else "kf", [car], t)


def test_a_resolved_tuning_belongs_to_its_layout():
    from filters.errors import UsageError
    resolved = load_tuning("experiment").resolve(_example("car"))
    assert Observer("kf", [_example("car")], resolved).R.shape == (2, 2)
    with pytest.raises(UsageError, match="another vehicle layout"):
        Observer("kf", [_example("b-double")], resolved)


def test_calibrated_for_round_trips_and_names_known_observers_only(tmp_path):
    # calibrate's tuning.toml says which observers' Q it fitted; run and batch note the others
    from dataclasses import replace

    from filters.tuning import tuning_toml_text
    from sideslip_cli.pipeline import uncalibrated_note

    preset = load_tuning("experiment")
    assert preset.calibrated_for == () and uncalibrated_note(preset, ("kf", "laukf")) is None
    path = tmp_path / "tuning.toml"
    path.write_text(tuning_toml_text(replace(preset, calibrated_for=("laukf",))))
    calibrated = load_tuning(path)
    assert calibrated.calibrated_for == ("laukf",)
    assert calibrated.observers == preset.observers and calibrated.r == preset.r
    note = uncalibrated_note(calibrated, ("kf", "laukf", "fukf"))
    assert note is not None and "calibrated for laukf only; kf, fukf run" in note and str(path) in note
    assert uncalibrated_note(calibrated, ("laukf",)) is None
    for bad in ('calibrated_for = ["laukff"]', 'calibrated_for = "laukf"'):
        path.write_text(tuning_toml_text(preset).replace('innovation_gate = 10', f'{bad}\ninnovation_gate = 10'))
        with pytest.raises(ConfigError, match="calibrated_for must be a list of observers"):
            load_tuning(path)


# --- hand-typed tuning-file mistakes (QA round 8) ---

def _rename(old, new):
    def mutate(d):
        d[new] = d.pop(old)
    return mutate


@pytest.mark.parametrize("mutate, meant", [
    (_rename("laukfe", "laukef"), "did you mean 'laukfe' for 'laukef'"),      # not laukf, which the file has
    (_rename("R", "r"), "did you mean 'R' for 'r'"),
    (lambda d: d["R"].__setitem__("trailer_yaw_rate", 0.0), 'R.trailer_yaw_rate must be > 0'),
    (lambda d: d["R"].__setitem__("tractor_yaw_rate", "Auto"), 'tractor_yaw_rate = "auto" (lower case)'),
    (lambda d: d["R"].__setitem__("tractor_yaw_rate", "automatic"), 'tractor_yaw_rate = "auto" (lower case)'),
    (lambda d: d["R"].__setitem__("tractor_yaw_rate", "1.5e-5"), "tractor_yaw_rate = 1.5e-5 without quotes"),
    (lambda d: d.update(experiment={"q_meaning": d.pop("q_meaning")}), 'drop the [experiment] table'),
    (lambda d: d.pop("R"), "R = \"auto\""),
])
def test_a_hand_typed_mistake_says_what_to_write(tmp_path, mutate, meant):
    with pytest.raises(ConfigError) as info:
        load_tuning(_user_file(tmp_path, mutate))
    assert meant in str(info.value) and "my_tuning.toml" in str(info.value)


def test_a_rate_R_in_deg_squared_is_warned_about_with_the_value_in_rad_squared(tmp_path):
    from filters.tuning import r_unit_warnings

    deg2 = 1.5e-5 * (180 / np.pi) ** 2          # the paper's yaw-rate variance, typed in (deg/s)^2
    t = load_tuning(_user_file(tmp_path, lambda d: d["R"].__setitem__("tractor_yaw_rate", deg2)))
    (warning,) = r_unit_warnings(t)
    assert "R.tractor_yaw_rate" in warning and "my_tuning.toml" in warning and "tractor_yaw_rate = 1.5e-05" in warning
    assert r_unit_warnings(load_tuning("experiment")) == [] and r_unit_warnings(load_tuning("simulation")) == []


def test_calibrated_vehicle_sha256_round_trips_and_must_be_a_sha256(tmp_path):
    # calibrate records the vehicle.toml it wrote beside the tuning; run compares it with its own
    from dataclasses import replace

    from filters.tuning import tuning_toml_text
    from sideslip_cli.pipeline import calibrated_vehicle_matches, other_vehicle_note

    preset = load_tuning("experiment")
    digest = "0123456789abcdef" * 4
    path = tmp_path / "tuning.toml"
    path.write_text(tuning_toml_text(replace(preset, calibrated_vehicle_sha256=digest)))
    tuning = load_tuning(path)
    assert tuning.calibrated_vehicle_sha256 == digest
    inputs = [{"role": "vehicle", "path": "cal/vehicle.toml", "sha256": digest}]
    assert calibrated_vehicle_matches(tuning, inputs) is True and other_vehicle_note(tuning, inputs) is None
    other = [{"role": "vehicle", "path": "day/vehicle.toml", "sha256": "f" * 64}]
    assert calibrated_vehicle_matches(tuning, other) is False
    assert "another vehicle file than day/vehicle.toml" in other_vehicle_note(tuning, other)
    assert calibrated_vehicle_matches(preset, other) is None and other_vehicle_note(preset, other) is None
    for bad in ('"abc"', '"' + "G" * 64 + '"', "12"):
        path.write_text(tuning_toml_text(preset).replace('innovation_gate = 10',
                                                         f'calibrated_vehicle_sha256 = {bad}\ninnovation_gate = 10'))
        with pytest.raises(ConfigError, match="calibrated_vehicle_sha256 must be the 64 hex digits"):
            load_tuning(path)
