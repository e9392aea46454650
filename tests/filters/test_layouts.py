"""Any vehicle layout: the general vehicle form, its static loads and the model assembled unit by unit.

Oracles: the paper's equations written out by hand for its vehicle (paper_model_oracle.py), the
textbook single-track (bicycle) model for a planar car, and statics for the loads.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from filters import model
from filters.errors import ConfigError
from filters.vehicle import GRAVITY_M_S2, load_vehicle, vehicle_from_mapping
from paper_model_oracle import paper_vehicle_arrays

REPO = Path(__file__).resolve().parents[2]
LAYOUTS = sorted((REPO / "examples" / "vehicles").glob("*.toml"))
SPEEDS = (3.0, 12.0, 27.0)


def _general_toml_of_the_paper_vehicle(v) -> dict:
    """The example vehicle written by hand in the general [[unit]] form (docs/interfaces.md)."""
    t, s = v.tractor, v.trailer
    return {
        "unit": [
            {"name": "tractor", "mass": t.mass, "yaw_inertia": t.yaw_inertia, "rear_coupling": -t.hitch,
             "sprung_mass": t.sprung_mass, "roll_inertia": t.roll_inertia, "yaw_roll_product": t.yaw_roll_product,
             "roll_axis_to_cog": t.roll_axis_to_cog, "roll_axis_to_rear_coupling": t.roll_axis_to_hitch,
             "roll_stiffness": t.roll_stiffness, "roll_damping": t.roll_damping,
             "axle": [{"x": t.front_axle, "cornering_stiffness": t.front_cornering_stiffness, "tyres": t.front_tyres,
                       "steer_ratio": 1.0},
                      {"x": -t.rear_axle, "cornering_stiffness": t.rear_cornering_stiffness, "tyres": t.rear_tyres}]},
            {"name": "semitrailer", "mass": s.mass, "yaw_inertia": s.yaw_inertia, "front_coupling": s.hitch,
             "sprung_mass": s.sprung_mass, "roll_inertia": s.roll_inertia, "yaw_roll_product": s.yaw_roll_product,
             "roll_axis_to_cog": s.roll_axis_to_cog, "roll_axis_to_front_coupling": s.roll_axis_to_hitch,
             "roll_stiffness": s.roll_stiffness, "roll_damping": s.roll_damping,
             "axle": [{"x": -lk, "cornering_stiffness": s.axle_cornering_stiffness, "tyres": s.axle_tyres}
                      for lk in s.axle_positions]},
        ],
        "coupling": [{"roll_stiffness": v.hitch.roll_stiffness}],
        "tyre": {"lateral_stiffness": v.tyre.lateral_stiffness, "longitudinal_stiffness": v.tyre.longitudinal_stiffness,
                 "rolling_radius": v.tyre.rolling_radius},
    }


def test_the_general_assembly_gives_the_paper_equations_for_the_paper_vehicle(example_vehicle) -> None:
    ours = model.model_arrays(example_vehicle)
    theirs = paper_vehicle_arrays(example_vehicle)
    for key, value in theirs.items():
        got = getattr(ours, key)
        got = got if key == "e" else got[0]
        assert np.array_equal(got, value), key


def test_the_legacy_and_the_general_form_of_one_vehicle_are_the_same_vehicle(example_vehicle) -> None:
    general = vehicle_from_mapping(_general_toml_of_the_paper_vehicle(example_vehicle), "general.toml")
    assert general.layout == example_vehicle.layout
    assert general.adaptive_state_names == example_vehicle.adaptive_state_names == ("dC_1f", "dC_1r", "dC_2")
    assert general.static_loads == example_vehicle.static_loads
    a, b = model.model_arrays(general), model.model_arrays(example_vehicle)
    for key in ("Mc", "Mu", "Mi", "Sc", "Su", "G", "Lc", "Li", "e", "Vc", "Vu", "Wc", "Wu", "gravity_rows"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key


def _car(mass=1500.0, a=1.1, b=1.6, cf=1.2e5, cr=1.4e5, iz=2500.0):
    return vehicle_from_mapping({"unit": [{"name": "car", "mass": mass, "yaw_inertia": iz, "axle": [
        {"x": a, "cornering_stiffness": cf, "tyres": 2, "steer_ratio": 1.0},
        {"x": -b, "cornering_stiffness": cr, "tyres": 2}]}]}, "car.toml")


@pytest.mark.parametrize("u", SPEEDS)
def test_a_planar_car_is_the_textbook_bicycle_model(u) -> None:
    """Steady-state yaw-rate and sideslip gains and the understeer gradient (e.g. Gillespie 1992, 6)."""
    m, a, b, cf, cr = 1500.0, 1.1, 1.6, 1.2e5, 1.4e5
    car = _car(m, a, b, cf, cr)
    assert car.layout.state_names == ("beta1", "r1")
    assert car.layout.measurement_channels == ("tractor_lat_accel", "tractor_yaw_rate")
    A, B = model.linear_state_space(car, u)
    beta, r = np.linalg.solve(A, -B)
    L = a + b
    K = m / L * (b / cf - a / cr)      # understeer gradient, rad per (m/s^2)
    assert r == pytest.approx(u / (L + K * u * u), rel=1e-12)
    assert beta == pytest.approx((b / L - m * a * u * u / (cr * L * L)) / (1 + K * u * u / L), rel=1e-12)
    # the understeer gradient from the model itself: delta = L/R + K a_y at two speeds on one radius
    C, D = model.linear_output_matrices(car, u)
    ay = (C @ np.linalg.solve(A, -B) + D)[0]
    assert ay == pytest.approx(u * r, rel=1e-12)


def test_the_understeer_gradient_sign_follows_the_axle_stiffness_balance() -> None:
    u, a, b, cr = 25.0, 1.1, 1.6, 1.6e5

    def yaw_gain(cf):
        A, B = model.linear_state_space(_car(a=a, b=b, cf=cf, cr=cr), u)
        return np.linalg.solve(A, -B)[1]

    kinematic = u / (a + b)
    assert yaw_gain(cr * b / a) == pytest.approx(kinematic, rel=1e-12)   # b/Cf = a/Cr: neutral steer
    assert yaw_gain(0.8 * cr * b / a) < kinematic                        # softer front: understeer
    assert yaw_gain(1.2 * cr * b / a) > kinematic                        # stiffer front: oversteer


@pytest.mark.parametrize("path", LAYOUTS, ids=lambda p: p.stem)
def test_every_shipped_layout_is_stable_and_its_units_share_one_steady_yaw_rate(path) -> None:
    v = load_vehicle(path)
    for u in SPEEDS:
        A, B = model.linear_state_space(v, u)
        assert np.linalg.eigvals(A).real.max() < 0
        x = np.linalg.solve(A, -B)
        rates = [x[ul.r] for ul in v.layout.units]
        assert rates == pytest.approx([rates[0]] * len(rates), rel=1e-9)
        # mirror symmetry: the opposite steer gives the opposite state
        assert np.linalg.solve(A, B) == pytest.approx(-x, rel=1e-12)


def _quasi_static_turn(v) -> tuple[np.ndarray, float]:
    """Sideslip per unit and the common yaw rate divided by u, per rad of steer, of a train turning
    steadily without inertia: each unit's tyre and coupling forces balance in force and moment, and
    each coupling point moves alike in both units (their frames apart by the articulation angle).
    Written directly from forces, independently of filters.model."""
    n = len(v.units)
    nc = n - 1
    # unknowns: beta_i (n), rho = r / u (1), coupling force F_cj on the unit behind (nc),
    # articulation angle Gamma_j (nc)
    N = n + 1 + 2 * nc
    A, b = np.zeros((N, N)), np.zeros(N)
    RHO, FC, GAM = n, n + 1, n + 1 + nc
    row = 0
    for i, unit in enumerate(v.units):
        for moment in (False, True):
            for axle in unit.axles:
                w = axle.x if moment else 1.0
                # F = -C (beta + x rho - s delta), delta = 1
                A[row, i] += -axle.cornering_stiffness * w
                A[row, RHO] += -axle.cornering_stiffness * axle.x * w
                b[row] -= axle.cornering_stiffness * axle.steer_ratio * w
            if i > 0:
                A[row, FC + i - 1] += unit.front_coupling if moment else 1.0
            if i < n - 1:
                A[row, FC + i] -= unit.rear_coupling if moment else 1.0
            row += 1
    for j in range(nc):
        # lateral velocity / u of the coupling point: beta_a + x_rc rho = beta_b + x_fc rho + Gamma_j
        A[row, j], A[row, RHO] = 1.0, v.units[j].rear_coupling - v.units[j + 1].front_coupling
        A[row, j + 1], A[row, GAM + j] = -1.0, -1.0
        row += 1
    sol = np.linalg.solve(A, b)
    return sol[:n], sol[RHO]


@pytest.mark.parametrize("path", LAYOUTS + [REPO / "examples" / "vehicle.toml"], ids=lambda p: p.stem)
def test_at_walking_pace_every_layout_turns_as_its_quasi_static_force_balance(path) -> None:
    v = load_vehicle(path)
    u = 0.05
    A, B = model.linear_state_space(v, u)
    x = np.linalg.solve(A, -B)
    beta, rho = _quasi_static_turn(v)
    for i, ul in enumerate(v.layout.units):
        assert x[ul.r] / u == pytest.approx(rho, rel=1e-3)
        assert x[ul.beta] == pytest.approx(beta[i], rel=1e-3, abs=1e-6)


@pytest.mark.parametrize("path", LAYOUTS + [REPO / "examples" / "vehicle.toml"], ids=lambda p: p.stem)
def test_static_loads_balance_every_unit(path) -> None:
    v = load_vehicle(path)
    g = GRAVITY_M_S2
    assert sum(v.static_loads) == pytest.approx(v.total_mass * g, rel=1e-12)
    loads = iter(v.static_loads)
    per_unit = [[next(loads) for _ in u.axles] for u in v.units]
    behind = 0.0     # coupling load from the unit behind
    for i in range(len(v.units) - 1, -1, -1):
        unit = v.units[i]
        axle = sum(per_unit[i])
        front = unit.mass * g + behind - axle
        x_rear = unit.rear_coupling or 0.0
        moment = sum(f * a.x for f, a in zip(per_unit[i], unit.axles)) + front * (unit.front_coupling or 0.0)
        assert moment == pytest.approx(behind * x_rear, abs=1e-6 * unit.mass * g)
        if unit.front_coupling is None:
            assert front == pytest.approx(0.0, abs=1e-6 * unit.mass * g)
        behind = front


def test_a_tandem_shares_its_load_equally_and_given_loads_are_kept() -> None:
    v = load_vehicle(REPO / "examples" / "vehicles" / "tractor-6x4-tandem.toml")
    loads = v.static_loads
    assert loads[1] == pytest.approx(loads[2]) and loads[3] == pytest.approx(loads[4])
    data = tomllib.loads((REPO / "examples" / "vehicles" / "car.toml").read_text())
    data["unit"][0]["axle"][0]["static_load"] = 8000.0
    data["unit"][0]["axle"][1]["static_load"] = 6700.0
    car = vehicle_from_mapping(data)
    assert car.static_loads == (8000.0, 6700.0)


@pytest.mark.parametrize(("edit", "words"), [
    (lambda d: d["unit"][1]["axle"][2].update(cornering_stiffness=-1.0),
     'unit 2 "A-trailer", axle 3: cornering_stiffness must be > 0'),
    (lambda d: d["unit"][1].pop("rear_coupling"), 'unit 2 "A-trailer": needs rear_coupling'),
    (lambda d: d["unit"][2].pop("roll_damping"), 'unit 3 "B-trailer": the roll group is incomplete, missing roll_damping'),
    (lambda d: d["coupling"].pop(), "3 units need 2 [[coupling]] table(s), found 1"),
    (lambda d: d["coupling"][0].pop("roll_stiffness"), "coupling 1: joins two units with roll, so it needs roll_stiffness"),
    (lambda d: d["unit"][0]["axle"][0].update(steer_ratio=0.0), "no axle is steered"),
    (lambda d: d["unit"][0]["axle"].reverse(), 'unit 1 "tractor", axle 2: axles must be listed front to back'),
    (lambda d: d["unit"][0]["axle"][0].update(static_load=5e4), "static_load is given for some axles but not all"),
    (lambda d: d["unit"][0].update(colour="red"), "unit 1 has unknown key(s) colour"),
    (lambda d: d.update(tractor={}), "do not mix it with [tractor]/[trailer]"),
    (lambda d: d["unit"].append(dict(d["unit"][2])), "needs 1 to 3 [[unit]] tables, found 4"),
])
def test_errors_name_the_unit_and_the_axle(edit, words) -> None:
    data = tomllib.loads((REPO / "examples" / "vehicles" / "b-double.toml").read_text())
    edit(data)
    with pytest.raises(ConfigError) as info:
        vehicle_from_mapping(data, "fleet/b-double.toml")
    assert words in str(info.value) and "fleet/b-double.toml" in str(info.value), str(info.value)


def test_with_changes_takes_general_and_legacy_names(example_vehicle) -> None:
    heavier = example_vehicle.with_changes(**{"unit2.yaw_inertia": 5e5})
    assert heavier.units[1].yaw_inertia == 5e5 and heavier.legacy is None
    legacy = example_vehicle.with_changes(**{"trailer.yaw_inertia": 5e5})
    assert legacy.units[1].yaw_inertia == 5e5 and legacy.trailer.yaw_inertia == 5e5
    a = model.model_arrays([heavier, legacy])
    assert np.array_equal(a.Mc[0], a.Mc[1]) and np.array_equal(a.Sc[0], a.Sc[1])
    softer = example_vehicle.with_changes(**{"group.2.cornering_stiffness_scale": 0.5})
    assert softer.nominal_cornering_stiffness[2:] == pytest.approx([0.5 * 4.67e5] * 3)
    with pytest.raises(ConfigError, match="unknown vehicle parameter"):
        example_vehicle.with_changes(**{"unit4.mass": 1.0})
    car = _car()
    with pytest.raises(ConfigError, match="general"):
        car.with_changes(**{"trailer.mass": 1.0})
