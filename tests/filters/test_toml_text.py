"""filters.toml_text: what editors do to hand-written TOML files, for sideslip.toml, vehicle.toml and tuning files."""

from __future__ import annotations

from pathlib import Path

import pytest

from filters.errors import ConfigError
from filters.toml_text import toml_from_bytes
from filters.tuning import load_tuning
from filters.vehicle import load_vehicle

REPO = Path(__file__).resolve().parents[2]


def test_a_bom_and_crlf_are_read_as_if_absent():
    assert toml_from_bytes("\ufeffrate = 50\r\n[ins]\r\nx = 1.5\r\n".encode(), "f.toml") == {"rate": 50, "ins": {"x": 1.5}}


def test_latin1_text_names_the_byte_and_the_line():
    with pytest.raises(ConfigError, match=r"not a UTF-8 text file \(byte 0xb0 at line 2.*save the file as UTF-8"):
        toml_from_bytes('# ok\nunit = "\u00b0/s"\n'.encode("latin-1"), "f.toml")


def test_an_inline_table_over_two_lines_says_to_join_them():
    with pytest.raises(ConfigError, match=r"inline table .* on one line"):
        toml_from_bytes(b'[channels]\nspeed = { column = "u", unit = "m/s",\n  invert = true }\n', "f.toml")


def test_a_key_given_twice_says_so():
    with pytest.raises(ConfigError, match="given twice"):
        toml_from_bytes(b"rate = 50\nrate = 100\n", "f.toml")


def test_vehicle_and_tuning_files_saved_with_a_bom_load(tmp_path):
    """Before: 'not valid TOML (Invalid statement (at line 1, column 1))' for a file that looks right."""
    vehicle = tmp_path / "vehicle.toml"
    vehicle.write_bytes(b"\xef\xbb\xbf" + (REPO / "examples" / "vehicle.toml").read_bytes())
    assert load_vehicle(vehicle).tractor.mass > 0
    from filters.tuning import tuning_toml_text

    tuning = tmp_path / "tuning.toml"
    tuning.write_bytes(b"\xef\xbb\xbf" + tuning_toml_text(load_tuning("experiment")).encode("utf-8"))
    assert load_tuning(tuning).r == load_tuning("experiment").r
