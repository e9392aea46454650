"""vehicle.toml loading: validation names the key and the file; static loads balance the weight."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from filters.errors import ConfigError
from filters.vehicle import GRAVITY_M_S2, load_vehicle, vehicle_from_mapping
from filters.vehicle_legacy import derive_static_loads

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "vehicle.toml"


def _data() -> dict:
    return tomllib.loads(EXAMPLE.read_text())


def test_example_vehicle_loads_with_the_spec_values(example_vehicle) -> None:
    assert example_vehicle.tractor.mass == 7500.0
    assert example_vehicle.trailer.axle_positions == pytest.approx((0.69, 2.0, 3.31))
    assert example_vehicle.nominal_cornering_stiffness == (4.5e5, 8.0e5, 4.67e5, 4.67e5, 4.67e5)
    assert example_vehicle.tyres_per_axle == (2, 4, 2, 2, 2)


def test_static_loads_carry_the_whole_weight_and_balance_moments(example_vehicle) -> None:
    tractor, trailer = example_vehicle.tractor, example_vehicle.trailer
    loads = derive_static_loads(tractor, trailer)
    # the general rule (filters.vehicle.static_axle_loads) gives the legacy layout's loads
    assert example_vehicle.static_loads == pytest.approx(loads.as_tuple(), rel=1e-12)
    g = GRAVITY_M_S2
    assert sum(loads.as_tuple()) == pytest.approx((tractor.mass + trailer.mass) * g)
    # Trailer: moments about the kingpin of its weight and its three axle loads.
    kingpin = trailer.mass * g - 3 * loads.trailer_front
    moment = sum(load * (trailer.hitch + l2k) for load, l2k in
                 zip((loads.trailer_front, loads.trailer_middle, loads.trailer_rear), trailer.axle_positions))
    assert moment == pytest.approx(trailer.mass * g * trailer.hitch)
    # Tractor: moments about its CoG of the axle loads and the kingpin load.
    assert loads.tractor_front * tractor.front_axle == pytest.approx(
        loads.tractor_rear * tractor.rear_axle - kingpin * tractor.hitch)


@pytest.mark.parametrize(
    ("section", "key", "value", "words"),
    [
        ("tractor", "mass", -7500.0, "tractor] mass must be a positive"),
        ("trailer", "sprung_mass", 31000.0, "sprung_mass (31000.0 kg) exceeds mass"),
        ("tyre", "rolling_radius", 0.0, "rolling_radius must be a positive"),
        ("tractor", "front_tyres", 2.5, "front_tyres must be a whole number"),
        ("trailer", "roll_damping", -1.0, "roll_damping must be zero or positive"),
        ("hitch", "roll_stiffness", "stiff", "must be a number"),
    ],
)
def test_non_physical_values_name_the_key_and_the_file(section, key, value, words) -> None:
    data = _data()
    data[section][key] = value
    with pytest.raises(ConfigError) as info:
        vehicle_from_mapping(data, "my/vehicle.toml")
    text = str(info.value)
    assert words in text and "my/vehicle.toml" in text, text


@pytest.mark.parametrize(("section", "key", "value", "words"), [
    # before: each loaded, and the KF and the adaptive filters ran 3-5 deg off without a word
    ("tractor", "front_cornering_stiffness", 4.5e5 * 3.14159 / 180, "axle 1: cornering_stiffness 7853.98 N/rad is 0.141/rad times its static load 55779 N, expected 1-1000/rad"),
    ("trailer", "axle_cornering_stiffness", 467.0, "semitrailer\", axle 1: cornering_stiffness 467 N/rad is 0.00637/rad"),
    ("tyre", "rolling_radius", 510.0, "rolling_radius 510 m, expected 0.1-2 m"),
])
def test_a_stiffness_or_radius_in_the_wrong_unit_is_refused(section, key, value, words) -> None:
    data = _data()
    data[section][key] = value
    with pytest.raises(ConfigError) as info:
        vehicle_from_mapping(data, "my/vehicle.toml")
    assert words in str(info.value) and "my/vehicle.toml" in str(info.value), str(info.value)


def test_every_shipped_vehicle_has_tyres_in_range() -> None:
    from filters.vehicle import CORNERING_COEFFICIENT_RANGE_PER_RAD as RANGE

    for path in [EXAMPLE, *sorted((REPO / "examples" / "vehicles").glob("*.toml"))]:
        vehicle = load_vehicle(path)
        ratios = [a.cornering_stiffness / a.static_load for a in vehicle.axles]
        assert RANGE[0] * 4 < min(ratios) and max(ratios) < RANGE[1] / 40, (path.name, ratios)   # wide margins


def test_missing_and_unknown_keys_are_errors() -> None:
    data = _data()
    del data["trailer"]["yaw_inertia"]
    with pytest.raises(ConfigError, match=r"\[trailer\] is missing yaw_inertia"):
        vehicle_from_mapping(data)
    data = _data()
    data["tractor"]["yaw_inertai"] = 1.0
    with pytest.raises(ConfigError, match="unknown key"):
        vehicle_from_mapping(data)
    data = _data()
    del data["hitch"]
    with pytest.raises(ConfigError, match=r"missing table \[hitch\]"):
        vehicle_from_mapping(data)


def test_given_static_loads_are_used_as_they_are() -> None:
    data = _data()
    data["static_loads"] = {"tractor_front": 6e4, "tractor_rear": 9e4, "trailer_front": 7e4,
                            "trailer_middle": 7.5e4, "trailer_rear": 7e4}
    vehicle = vehicle_from_mapping(data)
    assert vehicle.static_loads == (6e4, 9e4, 7e4, 7.5e4, 7e4)


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_vehicle(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[tractor\nmass = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_vehicle(bad)
    assert "bad.toml" in str(info.value)


def test_with_changes_rederives_loads_and_validates(example_vehicle) -> None:
    heavier = example_vehicle.with_changes(**{"trailer.mass": 32000.0})
    assert heavier.trailer.mass == 32000.0
    assert sum(heavier.static_loads) == pytest.approx((7500.0 + 32000.0) * GRAVITY_M_S2)
    with pytest.raises(ConfigError, match="exceeds mass"):
        example_vehicle.with_changes(**{"trailer.mass": 1000.0})
    with pytest.raises(ConfigError, match="unknown vehicle parameter"):
        example_vehicle.with_changes(**{"trailer.colour": 1.0})


def test_given_static_loads_must_carry_the_weight() -> None:
    data = _data()
    data["static_loads"] = {"tractor_front": 6200.0, "tractor_rear": 9e4, "trailer_front": 7e4,
                            "trailer_middle": 7.5e4, "trailer_rear": 7e4}
    with pytest.raises(ConfigError, match=r"\[static_loads\] add up to"):
        vehicle_from_mapping(data, "v.toml")


def test_a_vehicle_file_that_is_not_utf8_is_a_config_error(tmp_path: Path) -> None:
    """Found by tests/formats/test_fuzz.py (vehicle_toml, 35 of 100 inputs): UnicodeDecodeError before."""
    example = (Path(__file__).resolve().parents[2] / "examples" / "vehicle.toml").read_bytes()
    path = tmp_path / "vehicle.toml"
    path.write_bytes(example.replace(b"#", b"\xe9#", 1))
    with pytest.raises(ConfigError, match=r"not a UTF-8 text file \(byte \d+") as info:
        load_vehicle(path)
    assert info.value.path == path


def test_a_lifted_axle_with_no_tyres_says_to_leave_it_out() -> None:
    """A 6x2 tractor with its lift axle raised, written as tyres = 0."""
    text = (REPO / "examples" / "vehicles" / "tractor-6x4-tandem.toml").read_text()
    data = tomllib.loads(text)
    data["unit"][0]["axle"][1]["tyres"] = 0
    with pytest.raises(ConfigError, match=r"axle 2: tyres must be a whole number > 0, found 0.*lifted axle"):
        vehicle_from_mapping(data)
