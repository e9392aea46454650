"""The shipped examples: small, complete, loadable, and exactly what the generator writes again."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from filters.vehicle import load_vehicle
from formats.config import load_config
from plant.export_examples import EXAMPLES, Example, write_example
from test_export_fixtures import decode_can, decode_mcap

REPO = Path(__file__).resolve().parents[2]
MACHINE_PATH = re.compile(r"(?<![\w.])/(?:home|root|tmp|work|Users|mnt|var)/")
EXAMPLES_DIR = REPO / "examples"
MAX_BYTES = 1_500_000


def _log(folder: Path, example: Example) -> Path:
    (log,) = folder.glob(f"*.{example.fmt}")
    return log


def _decoded(folder: Path, example: Example) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """canonical -> (timestamps, SI values, tolerance: one LSB for CAN, none for JSON)."""
    log = _log(folder, example)
    if example.fmt in ("blf", "asc"):
        return {k: (v[0], v[1], 1.01 * v[2])
                for k, v in decode_can(log, folder / "sideslip-sim.dbc", folder / "sideslip.toml").items()}
    return {k: (t, v, 1e-12) for k, (t, v) in decode_mcap(log, folder / "sideslip.toml").items()}


def test_there_is_a_blf_with_its_dbc_and_an_mcap() -> None:
    formats = {e.fmt for e in EXAMPLES}
    assert {"blf", "mcap"} <= formats
    assert (EXAMPLES_DIR / "README.md").is_file()
    readme = (EXAMPLES_DIR / "README.md").read_text()
    assert "python -m plant.export --examples examples/" in readme
    for e in EXAMPLES:
        assert e.command() in readme, f"README does not document {e.folder}"


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: e.folder)
def test_example_is_small_complete_and_loads(example: Example) -> None:
    folder = EXAMPLES_DIR / example.folder
    names = sorted(p.name for p in folder.iterdir())
    log = _log(folder, example)
    expected = {log.name, "sideslip.toml", "vehicle.toml", "truth.csv"}
    if example.fmt in ("blf", "asc"):
        expected.add("sideslip-sim.dbc")
    assert set(names) == expected
    for p in folder.iterdir():
        assert p.stat().st_size < MAX_BYTES, f"{p.name} is {p.stat().st_size} bytes"
        # No absolute path of the machine that generated them.
        text = p.read_bytes().decode("latin-1")
        assert str(REPO) not in text and not MACHINE_PATH.search(text), f"{p.name} names a machine path"
    config = load_config(folder / "sideslip.toml")
    assert config.manoeuvre_for(log) is not None
    load_vehicle(config.vehicle_path)
    assert 5.0 <= pd.read_csv(folder / "truth.csv")["time_s"].iloc[-1] <= 20.0   # ~10-20 s at 100 Hz


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: e.folder)
def test_regenerating_an_example_gives_the_same_signals(tmp_path: Path, example: Example) -> None:
    """Fails when the plant or the writers changed and the examples were not regenerated."""
    write_example(example, tmp_path, load_vehicle(EXAMPLES_DIR / "vehicle.toml"))
    fresh, shipped = tmp_path / example.folder, EXAMPLES_DIR / example.folder
    assert sorted(p.name for p in fresh.iterdir()) == sorted(p.name for p in shipped.iterdir())
    for name in ("sideslip.toml", "vehicle.toml"):
        assert tomllib.loads((fresh / name).read_text()) == tomllib.loads((shipped / name).read_text()), name
    if (shipped / "sideslip-sim.dbc").exists():
        assert (fresh / "sideslip-sim.dbc").read_text() == (shipped / "sideslip-sim.dbc").read_text()
    a, b = _decoded(fresh, example), _decoded(shipped, example)
    assert set(a) == set(b)
    for name in a:
        np.testing.assert_array_equal(a[name][0], b[name][0], err_msg=f"{name}: timestamps")
        # the same values; one quantisation step of slack for floating-point differences between machines
        np.testing.assert_allclose(a[name][1], b[name][1], rtol=1e-9, atol=a[name][2], err_msg=name)
    ta, tb = pd.read_csv(fresh / "truth.csv"), pd.read_csv(shipped / "truth.csv")
    assert list(ta.columns) == list(tb.columns)
    np.testing.assert_allclose(ta.to_numpy(), tb.to_numpy(), rtol=1e-6, atol=1e-9)
