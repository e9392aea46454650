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
