"""formats.units: the log's own unit text against sideslip.toml's unit."""

from __future__ import annotations

import pytest

from formats.config import load_config
from formats.importer import import_log
from formats.units import declared_unit, unit_contradiction

import synth_logs as synth


@pytest.mark.parametrize("text, unit", [("km/h", "km/h"), ("[km/h]", "km/h"), ("°/s", "deg/s"), ("m/s²", "m/s^2"),
                                        ("1/min", "rpm"), ("G", "g"), ("", None), ("bar", None), (None, None)])
def test_declared_unit_reads_how_logs_write_units(text, unit):
    assert declared_unit(text) == unit


def test_only_another_unit_of_the_same_dimension_is_a_contradiction():
    assert unit_contradiction("km/h", "km/h", "speed") is None
    assert unit_contradiction("deg", "m/s", "speed") is None         # loose DBC text: not ours to judge
    assert unit_contradiction("furlong", "m/s", "speed") is None
    assert "factor 0.2778" in unit_contradiction("km/h", "m/s", "speed")


def test_a_dbc_unit_that_contradicts_sideslip_toml_is_a_warning(tmp_path):
    """The DBC says AngRateZ is in deg/s; sideslip.toml maps it as rad/s (57x too large a yaw rate)."""
    path = synth.write(tmp_path, "asc")
    config = tmp_path / "sideslip.toml"
    assert not [w for w in import_log(path, load_config(config)).warnings if "says unit" in w]
    config.write_text(config.read_text().replace('signal = "AngRateZ", unit = "deg/s"',
                                                 'signal = "AngRateZ", unit = "rad/s"'))
    said = [w for w in import_log(path, load_config(config)).warnings if "says unit" in w]
    assert len(said) == 1 and said[0].startswith("tractor_yaw_rate:") and "'deg/s'" in said[0]
