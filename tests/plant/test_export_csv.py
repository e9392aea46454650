"""CSV export: a table of decoded channels in the logger's units, and the truth table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from plant.export import DEFAULT_START_UNIX_S, write_run
from test_export_fixtures import FAKE_STIFFNESS, channel_map, fake_run, to_si


def test_csv_log_decodes_to_the_plant_values(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle)
    paths = write_run(run, tmp_path, "csv", stem="lc", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    table = pd.read_csv(paths["log"])
    np.testing.assert_allclose(table["time_s"] - DEFAULT_START_UNIX_S, run.time_s, atol=1e-6)
    mapping = channel_map(paths["config"])
    assert set(mapping) == set(run.sensors)
    for name, entry in mapping.items():
        values = to_si(entry, table[entry["column"]].to_numpy())
        expected = run.sensors[name]
        assert np.array_equal(np.isnan(values), np.isnan(expected)), f"{name}: dropped samples moved"
        ok = np.isfinite(expected)
        np.testing.assert_allclose(values[ok], expected[ok], rtol=1e-8, atol=1e-9, err_msg=name)
    text = paths["config"].read_text()
    assert '[table]\ntime_column = "time_s"' in text


def test_truth_has_every_state_on_the_log_time(tmp_path: Path, example_vehicle) -> None:
    run = fake_run(example_vehicle)
    paths = write_run(run, tmp_path, "blf", nominal_stiffness_N_per_rad=FAKE_STIFFNESS)
    truth = pd.read_csv(paths["truth"])
    assert paths["truth"].name == "truth.csv"
    assert list(truth.columns) == ["time_s", "time_unix_s", "beta1", "r1", "mu"]
    np.testing.assert_allclose(truth["time_s"], run.time_s, atol=1e-9)
    np.testing.assert_allclose(truth["time_unix_s"], DEFAULT_START_UNIX_S + run.time_s, atol=1e-6)
    np.testing.assert_allclose(truth["beta1"], run.truth["beta1"], rtol=1e-8, atol=1e-15)
    assert (truth["mu"] == 0.2).all()
    assert truth["r1"].isna().sum() == 3
