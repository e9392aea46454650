"""The cache of compiled CAN databases: same messages as a fresh parse, keyed by the file's bytes,
kept in the user's cache folder (never beside the DBC), skipped when it cannot be used."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import formats.can_db as can_db
from formats.can_db import load_databases
from synth_logs import DBC


@pytest.fixture()
def cache_dir(tmp_path: Path, monkeypatch) -> Path:
    folder = tmp_path / "user-cache"
    monkeypatch.setenv(can_db.CACHE_ENV, str(folder))
    monkeypatch.setattr(can_db, "_memory", {})
    monkeypatch.setattr(can_db, "_stamps", {})
    return folder


@pytest.fixture()
def dbc(tmp_path: Path) -> Path:
    folder = tmp_path / "logs"
    folder.mkdir()
    path = folder / "synth.dbc"
    path.write_text(DBC)
    return path


def _decoded(database) -> dict[str, dict[str, np.ndarray]]:
    """Every signal of every message decoded from the same pseudo-random payloads."""
    rng = np.random.default_rng(3)
    data = rng.integers(0, 256, size=(64, 8), dtype=np.uint8)
    return {m.name: m.decode(data, np.full(64, 8)) for m in database.messages}


def _forget_memory(monkeypatch) -> None:
    monkeypatch.setattr(can_db, "_memory", {})


def test_cached_messages_decode_as_the_parsed_ones(cache_dir: Path, dbc: Path, monkeypatch) -> None:
    parsed = load_databases([dbc], cache=False)
    first = load_databases([dbc])                       # parses and writes the cache
    assert len(list((cache_dir / "can-databases").glob("*.pickle"))) == 1
    _forget_memory(monkeypatch)
    monkeypatch.setattr(can_db, "_parse", lambda path: pytest.fail("parsed again despite the cache"))
    cached = load_databases([dbc])
    assert [m.name for m in cached.messages] == [m.name for m in parsed.messages] == ["VEH", "RATES"]
    for ours, theirs in ((first, parsed), (cached, parsed)):
        for m, p in zip(ours.messages, theirs.messages):
            assert (m.frame_id, m.is_extended, m.j1939, m.length, m.database_name) == \
                   (p.frame_id, p.is_extended, p.j1939, p.length, p.database_name)
            assert m.signals == p.signals
        a, b = _decoded(ours), _decoded(theirs)
        for name in b:
            for signal in b[name]:
                np.testing.assert_array_equal(a[name][signal], b[name][signal])
    # the J1939 PGN lookup works on the cached messages too (the log sends RATES from 0x21)
    assert cached.match(0x18FF1021, True).name == "RATES"
    assert cached.messages[0].message is None            # no cantools object in a cached message


def test_nothing_is_written_beside_the_dbc(cache_dir: Path, dbc: Path) -> None:
    load_databases([dbc])
    assert sorted(p.name for p in dbc.parent.iterdir()) == ["synth.dbc"]


def test_an_edited_dbc_is_parsed_again(cache_dir: Path, dbc: Path, monkeypatch) -> None:
    before = load_databases([dbc]).messages[0].signals["VelForward"].scale
    edited = DBC.replace("SG_ VelForward : 0|16@1+ (0.01,0)", "SG_ VelForward : 0|16@1+ (0.02,0)")
    assert edited != DBC
    dbc.write_text(edited)
    _forget_memory(monkeypatch)
    after = load_databases([dbc]).messages[0].signals["VelForward"].scale
    assert (before, after) == (0.01, 0.02)
    assert len(list((cache_dir / "can-databases").glob("*.pickle"))) == 2


def test_a_broken_or_unwritable_cache_only_costs_a_parse(tmp_path: Path, dbc: Path, monkeypatch) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the cache folder would be")
    monkeypatch.setenv(can_db.CACHE_ENV, str(blocker))
    monkeypatch.setattr(can_db, "_memory", {})
    assert [m.name for m in load_databases([dbc]).messages] == ["VEH", "RATES"]

    folder = tmp_path / "cache"
    monkeypatch.setenv(can_db.CACHE_ENV, str(folder))
    load_databases([dbc])
    for stored in (folder / "can-databases").glob("*.pickle"):
        stored.write_bytes(b"not a pickle")
    _forget_memory(monkeypatch)
    assert [m.name for m in load_databases([dbc]).messages] == ["VEH", "RATES"]


def test_a_bad_dbc_is_still_a_config_error(cache_dir: Path, tmp_path: Path) -> None:
    from filters.errors import ConfigError

    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a DBC\n SG_ ???")
    with pytest.raises(ConfigError, match="cannot parse the CAN database"):
        load_databases([bad])
    assert not list(cache_dir.glob("**/*.pickle"))
