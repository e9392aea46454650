"""One observer's numerical failure costs that observer only (sideslip_cli.pipeline.estimate).

The failures are provoked where they would come from: ``filters.driver.run_observer`` raising
numpy's LinAlgError for one observer, returning a state that is not finite for another, and
raising numpy warnings for a third, which must never reach stderr.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from filters.layout import OBSERVERS
from reports.log_results import RMS_COLUMNS, SPEC_RMS_COLUMNS

from .conftest import cli, write_table_log


@pytest.fixture()
def failing_observers(monkeypatch):
    """laekf raises LinAlgError, fukf ends with a NaN state, kf warns (overflow) and is fine."""
    import filters.driver

    real = filters.driver.run_observer

    def run_observer(name, *args, **kwargs):
        if name == "laekf":
            raise np.linalg.LinAlgError("Matrix is not positive definite")
        run = real(name, *args, **kwargs)
        if name == "fukf":
            run.states[150:, 2] = np.nan
        if name == "kf":
            np.exp(np.array([1e3]))                       # RuntimeWarning: overflow encountered in exp
            warnings.warn("something odd", RuntimeWarning)
        return run

    monkeypatch.setattr(filters.driver, "run_observer", run_observer)


def test_a_failing_observer_costs_itself_only(tmp_path, base_run, failing_observers):
    log = write_table_log(tmp_path / "logs", base_run, stem="one_fails")
    out = tmp_path / "out"
    result = cli("run", log, "--engine", "numpy", "--out", out)
    # exit status 0: the log's results were written; each failed observer is a warning line
    assert result.exit_code == 0, result.stderr
    lines = result.stderr.strip().splitlines()
    failed = [line for line in lines if "failed" in line]
    assert len(failed) == 2, lines
    assert any("laekf" in line and "LinAlgError" in line and "one_fails.csv" in line for line in failed), failed
    assert any("fukf" in line and "non-finite state from t = 1.50 s" in line for line in failed), failed
    assert "RuntimeWarning" not in result.stderr and "Traceback" not in result.stderr, result.stderr

    folder = out / "one_fails"
    rms = pd.read_csv(folder / "rms.csv", keep_default_na=False, na_values={"rms_deg": [""]})
    assert tuple(rms.columns) == RMS_COLUMNS and RMS_COLUMNS[: len(SPEC_RMS_COLUMNS)] == SPEC_RMS_COLUMNS
    rms = rms.set_index("observer")
    assert list(rms.index) == list(OBSERVERS)
    for obs in ("laekf", "fukf"):
        assert np.isnan(rms.loc[obs, "rms_deg"]) and rms.loc[obs, "samples"] == 0
        assert rms.loc[obs, "failure"]
    assert "LinAlgError" in rms.loc["laekf", "failure"]
    for obs in ("kf", "laukf", "laukfe"):
        assert rms.loc[obs, "failure"] == "" and 0 < rms.loc[obs, "rms_deg"] < 1.0

    summary = json.loads((folder / "summary.json").read_text())
    diagnostics = summary["diagnostics"]
    assert "LinAlgError" in diagnostics["laekf"]["failure"] and "non-finite" in diagnostics["fukf"]["failure"]
    assert diagnostics["kf"]["failure"] is None and diagnostics["kf"]["steps"] > 0
    assert any("overflow encountered in exp" in w for w in diagnostics["kf"]["numeric_warnings"])
    assert any("something odd" in w for w in diagnostics["kf"]["numeric_warnings"])
    ts = pd.read_csv(folder / "timeseries.csv")
    assert ts["beta_laekf_deg"].isna().all() and ts["dC_1f_laekf"].isna().all() and ts["mu0_fukf"].isna().all()
    assert ts["beta_kf_deg"].notna().all()
    assert (folder / "plots.pdf").stat().st_size > 0


def test_a_log_whose_every_observer_fails_fails(tmp_path, base_run, failing_observers):
    log = write_table_log(tmp_path / "logs", base_run, stem="all_fail")
    result = cli("run", log, "--engine", "numpy", "--no-plots", "--observers", "laekf,fukf", "--out", tmp_path / "out")
    assert result.exit_code == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "every observer failed" in errors[0] and "laekf" in errors[0], result.stderr
    assert not (tmp_path / "out" / "all_fail").exists()
