"""``--smooth`` on run and batch: smoothed columns, ``<observer>+rts`` rows, the causal run unchanged."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from sideslip_cli.cli import main


def _run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def _low_mu_log(folder: Path) -> Path:
    return next(p for p in sorted(folder.glob("*.blf")) if "mu012" in p.name)


def test_run_smooth_writes_the_smoothed_estimates_beside_the_causal_ones(log_folder: Path, tmp_path: Path) -> None:
    log = _low_mu_log(log_folder)
    result = _run("run", str(log), "--out", str(tmp_path / "smooth"), "--observers", "kf,laukf", "--smooth")
    assert result.exit_code == 0, result.output
    folder = tmp_path / "smooth" / log.stem
    rms = pd.read_csv(folder / "rms.csv", keep_default_na=False)
    assert list(rms["observer"]) == ["kf", "kf+rts", "laukf", "laukf+rts"]
    assert (rms["failure"] == "").all()
    by = rms.set_index("observer")
    # the same samples count, and smoothing (offline, both directions) does not raise the RMS here
    assert (by.loc["kf+rts", "samples"], by.loc["laukf+rts", "samples"]) == (by.loc["kf", "samples"],
                                                                            by.loc["laukf", "samples"])
    for obs in ("kf", "laukf"):
        assert float(by.loc[obs + "+rts", "rms_deg"]) <= float(by.loc[obs, "rms_deg"]), by
    ts = pd.read_csv(folder / "timeseries.csv")
    for obs in ("kf", "laukf"):
        beta, error = ts[f"beta_{obs}_smoothed_deg"], ts[f"error_{obs}_smoothed_deg"]
        assert beta.notna().all() and not np.allclose(beta, ts[f"beta_{obs}_deg"])
        np.testing.assert_allclose(error, beta - ts["beta_ref_deg"], atol=1e-6)
        valid = ts["valid"] == 1
        assert abs(np.sqrt(np.mean(error[valid] ** 2)) - float(by.loc[obs + "+rts", "rms_deg"])) < 1e-6
        # the last sample has nothing after it: smoothed = causal
        assert ts[f"beta_{obs}_smoothed_deg"].iloc[-1] == ts[f"beta_{obs}_deg"].iloc[-1]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["smoothing"]["enabled"] is True
    assert summary["smoothing"]["observers"]["kf"]["smoother"] == "RTS"
    assert summary["smoothing"]["observers"]["laukf"]["smoother"] == "URTSS"
    assert summary["diagnostics"]["laukf"]["smoothing"]["smoothing_covariance_repairs"] == 0
    assert summary["diagnostics"]["laukf"]["engine"] == "numpy"
    assert "laukf+rts" in result.output and "numpy engine" in result.output
    # smoothed curves on the same pages: sideslip, error, cornering stiffness, inputs (no fukf: no friction)
    pdf = (folder / "plots.pdf").read_bytes()
    assert len(re.findall(rb"/Type\s*/Page\b", pdf)) == 4
    assert summary["plot_pages"] == [p for p in summary["plot_pages"] if "smooth" not in p.lower()]

    # the causal estimate is the run without --smooth (numpy engine: to the digit)
    plain = _run("run", str(log), "--out", str(tmp_path / "plain"), "--observers", "kf", "--engine", "numpy",
                 "--no-plots")
    assert plain.exit_code == 0, plain.output
    ts_plain = pd.read_csv(tmp_path / "plain" / log.stem / "timeseries.csv")
    np.testing.assert_array_equal(ts_plain["beta_kf_deg"], ts["beta_kf_deg"])
    assert not any("smoothed" in c for c in ts_plain.columns)
    assert json.loads((tmp_path / "plain" / log.stem / "summary.json").read_text())["smoothing"] == {"enabled": False}


def test_batch_smooth_tables_show_the_smoothed_columns(log_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["batch", str(log_folder), "--out", str(out), "--jobs", "1", "--observers", "kf", "--no-plots"]
    result = CliRunner().invoke(main, args + ["--smooth"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out / "table.csv")
    assert [c for c in table.columns if c.startswith("kf")] == ["kf", "kf+rts"]
    assert table["kf+rts"].notna().all()
    assert "KF+RTS RMS error" in (out / "table.md").read_text(encoding="utf-8")
    # a result made without --smooth is not current for --smooth (and the other way round)
    again = CliRunner().invoke(main, args, catch_exceptions=False)
    assert again.exit_code == 0, again.output
    assert "kf+rts" not in pd.read_csv(out / "table.csv").columns
