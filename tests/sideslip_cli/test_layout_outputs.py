"""The pipeline's per-layout pieces, on every shipped layout: nominal stiffness per adaptive group,
plot labels naming units, axles and groups, the layout section of summary.json, unused channels,
and slips/reference of prepare() (no [tyre]: no slips, one warning)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from filters.vehicle import load_vehicle, vehicle_from_mapping
from sideslip_cli import pipeline as PL

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
VEHICLES = {"paper": EXAMPLES / "vehicle.toml", **{p.stem: p for p in (EXAMPLES / "vehicles").glob("*.toml")}}


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_nominal_stiffness_per_group_adds_up_its_axles(name):
    vehicle = load_vehicle(VEHICLES[name])
    nominal = PL.nominal_group_stiffness(vehicle)
    assert list(nominal) == list(vehicle.adaptive_groups)
    for group, total in nominal.items():
        assert total == pytest.approx(sum(a.cornering_stiffness for a in vehicle.axles if a.adaptive_group == group))
    labels = PL.plot_labels(vehicle)
    assert list(labels["groups"]) == [s.removeprefix("dC_") for s in vehicle.adaptive_state_names]
    assert list(labels["axles"]) == list(vehicle.axle_tags)
    assert labels["unit1"] == vehicle.units[0].name


def test_paper_vehicle_keeps_its_names():
    vehicle = load_vehicle(VEHICLES["paper"])
    assert PL.nominal_group_stiffness(vehicle) == {"1f": 4.5e5, "1r": 8.0e5, "2": 3 * 4.67e5}
    labels = PL.plot_labels(vehicle)
    assert labels["groups"] == {"1f": "tractor axle 1f", "1r": "tractor axle 1r", "2": "semitrailer axles 2f, 2m, 2r"}
    assert labels["axles"]["2m"] == "2m: semitrailer axle 2"


def test_named_groups_are_labelled_with_their_names():
    vehicle = load_vehicle(VEHICLES["tractor-6x4-tandem"])
    labels = PL.group_labels(vehicle)
    assert labels["tractor_rear"] == 'tractor axles 1m, 1r (group "tractor rear")'


def test_layout_summary_notes_channels_the_layout_cannot_use():
    car = load_vehicle(VEHICLES["car"])
    channels = {"speed": 0, "tractor_yaw_rate": 0, "tractor_roll_rate": 0, "trailer_yaw_rate": 0,
                "wheel_speed_1fl": 0, "wheel_speed_2rl": 0}
    summary = PL.layout_summary(car, channels)
    assert summary["unused_channels"] == ["tractor_roll_rate", "trailer_yaw_rate", "wheel_speed_2rl"]
    assert summary["units"] == [{"name": "car", "channel_prefix": "tractor", "roll": False, "axles": ["1f", "1r"]}]
    assert summary["state_names"] == ["beta1", "r1"]
    note = PL.unused_channel_warning(summary["unused_channels"], car)
    assert "tractor_roll_rate, trailer_yaw_rate, wheel_speed_2rl are mapped but unused" in note
    paper = load_vehicle(VEHICLES["paper"])
    assert PL.layout_summary(paper, {"tractor_roll_rate": 0, "wheel_speed_2ml": 0})["unused_channels"] == []


def _aligned(channels, n=50):
    t = np.arange(n) / 100.0
    return SimpleNamespace(time_s=t, channels={k: np.full(n, v, dtype=float) for k, v in channels.items()},
                           path=Path("log.csv"))


def _setup(vehicle):
    config = SimpleNamespace(ins_offset_m=(0.0, 0.0, 0.0), min_speed_m_s=2.0, manoeuvre_for=lambda _p: None,
                             manoeuvre_near_miss=lambda _p: None)
    return SimpleNamespace(config=config, vehicle=vehicle)


def test_prepare_slips_follow_the_axle_tags_and_no_tyre_means_no_slips():
    six = load_vehicle(VEHICLES["tractor-6x4-tandem"])
    radius = six.rolling_radius
    base = {"speed": 20.0, "steer": 0.0, "tractor_yaw_rate": 0.0, "tractor_lat_accel": 0.0, "sideslip": 0.01}
    ready = PL.prepare(_aligned({**base, "wheel_speed_1ml": 18.0 / radius, "wheel_speed_1mr": 18.0 / radius}),
                       _setup(six))
    assert sorted(k for k in ready.observer_channels if k.startswith("slip_")) == sorted(f"slip_{t}" for t in six.axle_tags)
    np.testing.assert_allclose(ready.observer_channels["slip_1m"], 0.1)
    np.testing.assert_allclose(ready.observer_channels["slip_2r"], 0.0)       # no wheels: taken as zero
    np.testing.assert_allclose(ready.beta_ref_rad, 0.01)                       # the measured sideslip
    assert set(ready.observer_channels) >= {"tractor_yaw_rate", "tractor_lat_accel"}

    data = tomllib.loads(VEHICLES["car"].read_text())
    data.pop("tyre")
    bare = vehicle_from_mapping(data, "car-without-tyre.toml")
    ready = PL.prepare(_aligned({**base, "wheel_speed_1fl": 60.0}), _setup(bare))
    assert np.isnan(ready.slips["1f"]).all() and (ready.observer_channels["slip_1f"] == 0).all()
    notes = [w for w in ready.warnings if "[tyre]" in w]
    assert len(notes) == 1 and "wheel_speed_1fl" in notes[0]


def test_sensitivity_parameters_of_the_general_form():
    from filters.errors import UsageError
    from sideslip_cli.sensitivity import DEFAULT_PARAMETERS, _base_value, default_parameters

    paper, car, bdouble = (load_vehicle(VEHICLES[n]) for n in ("paper", "car", "b-double"))
    assert default_parameters(paper) == DEFAULT_PARAMETERS and _base_value(paper, "trailer.yaw_inertia") == 4.0e5
    assert default_parameters(car) == ("unit1.yaw_inertia", "group.1f.cornering_stiffness_scale",
                                       "group.1r.cornering_stiffness_scale")
    assert default_parameters(bdouble) == ("unit3.yaw_inertia", "unit3.roll_inertia", "unit3.roll_axis_to_cog")
    for name in default_parameters(bdouble) + ("unit1.axle2.cornering_stiffness", "coupling1.roll_stiffness"):
        base = _base_value(bdouble, name)
        changed = bdouble.with_changes(**{name: 1.3 * base})   # every default is a name with_changes takes
        assert changed != bdouble
    assert _base_value(car, "group.1r.cornering_stiffness_scale") == 1.0
    for bad in ("unit4.mass", "unit1.axle9.x", "trailer.yaw_inertia", "unit1.roll_inertia"):
        with pytest.raises(UsageError):
            _base_value(car, bad)


def test_missing_channels_are_those_the_vehicle_could_use():
    car = load_vehicle(VEHICLES["car"])
    missing = {"trailer_yaw_rate": "not mapped in [channels]", "tractor_roll_rate": "not mapped in [channels]",
               "wheel_speed_1fl": "not mapped in [channels]", "wheel_speed_2rl": "not mapped in [channels]",
               "sideslip": "not mapped in [channels]", "lateral_speed": "not mapped in [channels]",
               "trailer2_lat_accel": "column 'x' is not in the table"}
    assert PL.missing_for_vehicle(missing, car, {"speed": 0}) == {
        "wheel_speed_1fl": "not mapped in [channels]", "sideslip": "not mapped in [channels]",
        "lateral_speed": "not mapped in [channels]", "trailer2_lat_accel": "column 'x' is not in the table"}
    assert "sideslip" not in PL.missing_for_vehicle(missing, car, {"lateral_speed": 0})


def test_wheel_speed_columns_go_by_unit_then_axle_front_to_back():
    """A 6x4 tractor's middle axle (1m, no fixed canonical name) came after the trailer's 2rr."""
    from sideslip_cli.pipeline import channel_order

    names = ["wheel_speed_2rr", "wheel_speed_1mr", "wheel_speed_1rl", "speed", "wheel_speed_1fl", "wheel_speed_1ml",
             "wheel_speed_2fl", "steer", "wheel_speed_1rr", "wheel_speed_1fr"]
    assert channel_order(names) == ["speed", "steer", "wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_1ml",
                                    "wheel_speed_1mr", "wheel_speed_1rl", "wheel_speed_1rr", "wheel_speed_2fl",
                                    "wheel_speed_2rr"]
