"""Scenario defaults, validation and the paper's suites (Section 4.1 and Table 1)."""

from __future__ import annotations

import pytest

from filters.errors import ConfigError
from plant.scenarios import SUITES, scenario_from_options


def test_defaults_are_filled_and_strings_are_accepted() -> None:
    s = scenario_from_options("j_turn", speed_kmh="60", mu="0.5")
    assert (s.kind, s.speed_kmh, s.mu, s.braking, s.radius_m) == ("j_turn", 60.0, 0.5, "none", 300.0)
    assert s.group == "Constant speed" and s.name == "J-turn (high mu)"
    assert scenario_from_options("lane-change").kind == "lane_change"
    assert scenario_from_options("corner", braking="SC").group == "SC braking"


def test_mirror_swaps_the_direction_only() -> None:
    s = scenario_from_options("lane_change")
    m = s.mirrored()
    assert (s.side, m.side) == (1.0, -1.0)
    assert m.mirrored() == s


@pytest.mark.parametrize("kind, options, word", [
    ("spiral", {}, "kind"),
    ("j_turn", {"speed": 80}, "unknown scenario option"),
    ("j_turn", {"mu": 0.0}, "mu"),
    ("j_turn", {"mu": "wet"}, "mu"),
    ("j_turn", {"speed_kmh": -10}, "speed_kmh"),
    ("j_turn", {"braking": "abs"}, "braking"),
    ("j_turn", {"radius_m": 5}, "radius_m"),
    ("lane_change", {"width_m": 40.0}, "width_m"),
    ("lane_change", {"turn_in_s": 12.0, "duration_s": 10.0}, "turn_in_s"),
    ("corner", {"entry": "late"}, "entry"),
    ("corner", {"duration_s": float("nan")}, "duration_s"),
])
def test_nonsense_raises_a_config_error_naming_the_option(kind, options, word) -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_options(kind, **options)
    assert word in str(info.value)
    assert "\n" not in str(info.value)


def test_paper_suite_is_section_4_1() -> None:
    paper = SUITES["paper"]
    assert len(paper) == 4
    assert {(s.kind, s.mu) for s in paper} == {("j_turn", 0.8), ("j_turn", 0.2), ("lane_change", 0.8), ("lane_change", 0.2)}
    for s in paper:
        assert s.speed_kmh == 88.0 and s.braking == "none"
        if s.kind == "j_turn":
            assert s.radius_m == 300.0
        else:
            assert (s.width_m, s.length_m) == (3.5, 61.0)


def test_field_suite_is_table_1() -> None:
    field = SUITES["field"]
    rows = [(s.group, s.name) for s in field]
    assert rows == [
        ("Constant speed", "Constant radius corner (low mu)"),
        ("Constant speed", "Lane change (low mu)"),
        ("Constant speed", "Lane change (high mu)"),
        ("ASD braking", "Constant radius corner (low mu)"),
        ("ASD braking", "Lane change (low mu)"),
        ("SC braking", "Constant radius corner (low mu)"),
        ("SC braking", "Lane change (low mu)"),
    ]
    by = {(s.group, s.name): s for s in field}
    corner = by[("Constant speed", "Constant radius corner (low mu)")]
    assert (corner.kind, corner.radius_m, corner.speed_kmh, corner.mu) == ("corner", 100.0, 35.0, 0.15)
    low = by[("SC braking", "Lane change (low mu)")]
    assert (low.width_m, low.length_m, low.speed_kmh, low.mu, low.braking) == (3.0, 61.0, 40.0, 0.12, "sc")
    high = by[("Constant speed", "Lane change (high mu)")]
    assert (high.width_m, high.speed_kmh, high.mu) == (4.4, 88.0, 0.9)
    assert {s.braking for s in field if s.group == "ASD braking"} == {"asd"}
