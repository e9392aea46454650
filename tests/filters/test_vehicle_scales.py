"""vehicle.toml values in the wrong unit (t for kg, t m^2 for kg m^2, mm for m) are refused, naming
the unit and the key, before any result is computed from them (round-7 QA: each loaded, simulated
and ran before, with results for a vehicle that does not exist)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from filters.errors import ConfigError
from filters.vehicle import load_vehicle, vehicle_from_mapping

REPO = Path(__file__).resolve().parents[2]
TANDEM = REPO / "examples" / "vehicles" / "tractor-6x4-tandem.toml"
CAR = REPO / "examples" / "vehicles" / "car.toml"
LEGACY = REPO / "examples" / "vehicle.toml"


def _general(path: Path = TANDEM) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def _refused(data: dict) -> str:
    with pytest.raises(ConfigError) as info:
        vehicle_from_mapping(data, "my/vehicle.toml")
    text = str(info.value)
    assert "my/vehicle.toml" in text and "\n" not in text, text
    return text


@pytest.mark.parametrize(("unit", "key", "factor", "words"), [
    (1, "yaw_inertia", 1e-3, ('unit 1 "tractor"', "yaw_inertia", "kg m^2")),     # t m^2 for kg m^2
    (2, "yaw_inertia", 1e3, ('unit 2 "semitrailer"', "yaw_inertia")),            # g m^2 or a slip of 1000
    (2, "roll_inertia", 1e-3, ('unit 2 "semitrailer"', "roll_inertia", "sprung_mass")),
    (1, "roll_inertia", 1e3, ('unit 1 "tractor"', "roll_inertia")),
])
def test_an_inertia_off_by_1000_is_refused(unit, key, factor, words) -> None:
    data = _general()
    data["unit"][unit - 1][key] *= factor
    text = _refused(data)
    assert all(w in text for w in words), text


def test_a_planar_units_mass_in_tonnes_names_mass_and_inertia() -> None:
    """The car's mass in t (1.5): before, refused as a cornering stiffness 'in N/deg'."""
    data = _general(CAR)
    data["unit"][0]["mass"] = 1.5
    text = _refused(data)
    assert 'unit 1 "car"' in text and "mass" in text and "kg, not t" in text, text


@pytest.mark.parametrize(("where", "key", "value"), [
    (("unit", 1), "front_coupling", 5500.0),               # kingpin in mm
    (("unit", 0), "rear_coupling", -2200.0),               # fifth wheel in mm
    (("unit", 1), "roll_axis_to_cog", 1200.0),             # a height in mm
    (("unit", 1), "roll_axis_to_front_coupling", 350.0),
    (("axle", 1, 1), "x", -2710.0),                        # the last axle in mm
])
def test_a_distance_in_mm_is_refused(where, key, value) -> None:
    data = _general()
    table = data["unit"][where[1]] if where[0] == "unit" else data["unit"][where[1]]["axle"][where[2]]
    table[key] = value
    text = _refused(data)
    assert key in text and "mm" in text, text


def test_the_legacy_form_gets_the_same_checks() -> None:
    data = tomllib.loads(LEGACY.read_text(encoding="utf-8"))
    data["trailer"]["yaw_inertia"] /= 1000.0
    text = _refused(data)
    assert 'unit 2 "semitrailer": yaw_inertia' in text and "unit 2 [trailer]" in text, text
    data = tomllib.loads(LEGACY.read_text(encoding="utf-8"))
    data["trailer"]["hitch"] = 5900.0                     # mm
    text = _refused(data)
    assert "front_coupling 5900 m" in text and "front_coupling = [trailer] hitch" in text, text


def test_every_shipped_vehicle_is_well_inside_the_ranges() -> None:
    """Margins of 2x on every shipped file, so the checks never refuse a real vehicle near them."""
    import math

    from filters.vehicle import ROLL_GYRATION_RANGE_M, YAW_GYRATION_TO_LENGTH_RANGE, unit_length_m

    paths = [LEGACY, *sorted((REPO / "examples" / "vehicles").glob("*.toml")),
             *sorted((REPO / "sideslip_cli" / "templates").glob("vehicle*.toml"))]
    for path in paths:
        for u in load_vehicle(path).units:
            ratio = math.sqrt(u.yaw_inertia / u.mass) / unit_length_m(u)
            assert 2 * YAW_GYRATION_TO_LENGTH_RANGE[0] < ratio < YAW_GYRATION_TO_LENGTH_RANGE[1] / 2, (path, u.name)
            if u.roll is not None:
                k = math.sqrt(u.roll.roll_inertia / u.roll.sprung_mass)
                assert 2 * ROLL_GYRATION_RANGE_M[0] < k < ROLL_GYRATION_RANGE_M[1] / 2, (path, u.name)


def _with_loads(data: dict, loads: list[float]) -> dict:
    axles = [a for u in data["unit"] for a in u["axle"]]
    for a, v in zip(axles, loads, strict=True):
        a["static_load"] = v
    return data


@pytest.mark.parametrize("path", [CAR, TANDEM, REPO / "examples" / "vehicles" / "b-double.toml"])
def test_given_static_loads_that_balance_each_unit_are_taken(path) -> None:
    """The derived loads balance every unit's moments (the check's oracle: zero CoG shift), so given
    as static_load they load; the same loads rounded to 100 N do too."""
    derived = load_vehicle(path).static_loads
    for loads in (derived, [round(v, -2) for v in derived]):
        vehicle = vehicle_from_mapping(_with_loads(_general(path), list(loads)), "my/vehicle.toml")
        assert vehicle.static_loads == tuple(loads) and vehicle.static_loads_given


def test_static_loads_given_in_the_wrong_order_are_refused() -> None:
    """The car's front and rear loads swapped (they still carry its weight): before, taken as they
    were, so the Fancher observer's friction limits were each other's."""
    derived = load_vehicle(CAR).static_loads
    text = _refused(_with_loads(_general(CAR), list(reversed(derived))))
    assert 'unit 1 "car"' in text and "static_load" in text and "behind x = 0" in text, text


@pytest.mark.parametrize(("order", "unit"), [((2, 1, 0, 3, 4), 'unit 1 "tractor"'),
                                             ((0, 1, 2, 4, 3), None)])
def test_loads_listed_rear_first_on_one_unit(order, unit) -> None:
    """The tractor's three loads rear first (front 64 kN on the last drive axle) are refused; the
    trailer tandem's two equal loads swapped change nothing and load."""
    derived = load_vehicle(TANDEM).static_loads
    data = _with_loads(_general(TANDEM), [derived[k] for k in order])
    if unit is None:
        assert vehicle_from_mapping(data, "my/vehicle.toml").static_loads == pytest.approx(derived)
    else:
        assert unit in _refused(data)


@pytest.mark.parametrize(("unit", "xs", "words"), [
    (0, (0.0, 0.0, 0.0), 'unit 1 "tractor": its axles span 0 m'),            # every x left at 0
    (1, (0.0, 0.0), 'unit 2 "semitrailer": its axles and its front coupling span 0.3 m'),  # kingpin over the axles
])
def test_a_unit_without_a_wheelbase_is_refused(unit, xs, words) -> None:
    """With static loads given (so no load derivation stops it first): before, the car with both
    axles at x = 0 loaded and `simulate` ended in an internal error (a division by zero)."""
    data = _with_loads(_general(), list(load_vehicle(TANDEM).static_loads))
    for axle, x in zip(data["unit"][unit]["axle"], xs, strict=True):
        axle["x"] = x
    if unit == 1:
        data["unit"][1]["front_coupling"] = 0.3
    assert words in _refused(data)


def test_a_steering_ratio_written_for_its_inverse_is_refused() -> None:
    data = _general()
    data["unit"][0]["axle"][0]["steer_ratio"] = 16.0      # the steering gear's ratio, not road wheel / steer
    text = _refused(data)
    assert 'unit 1 "tractor", axle 1: steer_ratio 16' in text and "1/16" in text, text


def test_steer_only_on_a_trailer_axle_is_refused() -> None:
    """The tractor's steer_ratio left at 0, the trailer's rear axle steered: before, loaded, and the
    observers took the driver's steer as the trailer axle's (simulate refused it, run did not)."""
    data = _general()
    data["unit"][0]["axle"][0]["steer_ratio"] = 0.0
    data["unit"][1]["axle"][1]["steer_ratio"] = -0.3
    assert 'unit 1 "tractor": has no steered axle' in _refused(data)


def test_a_negative_steer_ratio_on_a_front_axle_is_refused() -> None:
    """The car's steer_ratio = -1 (a sign mistake; the steer channel is positive left): before, it
    loaded, and on a simulated j-turn every observer was 2.6-7.5 deg RMS off, with the finding
    blaming the INS's lateral_speed as inverted."""
    data = _general(CAR)
    data["unit"][0]["axle"][0]["steer_ratio"] = -1.0
    text = _refused(data)
    assert 'unit 1 "car", axle 1: steer_ratio -1 is negative on an axle ahead of the CoG' in text, text
    assert "invert = true on steer" in text, text


def test_a_counter_steered_rear_axle_is_taken() -> None:
    data = _general(CAR)
    data["unit"][0]["axle"][1]["steer_ratio"] = -0.15
    assert vehicle_from_mapping(data).axles[1].steer_ratio == -0.15


def test_x_measured_rearward_is_refused() -> None:
    """The car with x measured rearward and its axles listed rear first (so x still decreases): the
    steered axle is then behind the CoG. Before, it ran with no finding, 0.5-3.8 deg RMS off."""
    data = _general(CAR)
    front, rear = data["unit"][0]["axle"]
    front["x"], rear["x"] = -front["x"], -rear["x"]
    data["unit"][0]["axle"] = [rear, front]
    text = _refused(data)
    assert 'unit 1 "car": has no axle ahead of its CoG with a positive steer_ratio' in text, text
    assert "forward positive" in text, text


@pytest.mark.parametrize("mirrored", [True, False])
def test_a_towed_unit_measured_rearward_is_refused(mirrored) -> None:
    """The semitrailer with x measured rearward (kingpin -5.5, axles +2.71, +1.4, listed so that x
    decreases): before, it loaded (its derived loads are positive) and simulate pushed it from
    behind. A kingpin behind the axles, x forward, is refused the same way."""
    data = _general()
    trailer = data["unit"][1]
    if mirrored:
        trailer["front_coupling"] = -5.5
        trailer["axle"][0]["x"], trailer["axle"][1]["x"] = 2.71, 1.4
    else:
        trailer["front_coupling"] = 0.3
        trailer["axle"][0]["x"], trailer["axle"][1]["x"] = 1.0, -1.0
    text = _refused(data)
    assert 'unit 2 "semitrailer": front_coupling' in text and "not ahead of its CoG and every axle" in text, text


@pytest.mark.parametrize(("path", "unit"), [(REPO / "examples" / "vehicles" / "rigid-truck.toml", 0), (TANDEM, 1)])
def test_a_roll_stiffness_in_n_m_per_deg_is_refused(path, unit) -> None:
    """Before, the rigid truck's 2.5e6 N m/rad written as 4.4e4 (per deg) loaded; on a j-turn the
    observers went 2.9-40 deg RMS off and the finding blamed lateral_speed's unit."""
    data = _general(path)
    data["unit"][unit]["roll_stiffness"] /= 57.3
    text = _refused(data)
    assert f"unit {unit + 1}" in text and "roll_stiffness" in text and "N m/deg" in text, text


def test_a_middle_units_rear_coupling_ahead_of_its_front_coupling_is_refused() -> None:
    data = tomllib.loads((REPO / "examples" / "vehicles" / "b-double.toml").read_text(encoding="utf-8"))
    data["unit"][1]["rear_coupling"] = 4.2   # the A-trailer's fifth wheel with the sign lost: loaded before
    assert 'unit 2 "A-trailer": rear_coupling 4.2 m is not behind front_coupling 3.6 m' in _refused(data)


def test_a_legacy_static_loads_table_in_the_general_form_says_where_loads_go() -> None:
    data = _general()
    data["static_loads"] = {"tractor_front": 6.4e4}
    text = _refused(data)
    assert "unknown table(s) static_loads next to [[unit]]" in text and "static_load (N) on every [[unit.axle]]" in text
