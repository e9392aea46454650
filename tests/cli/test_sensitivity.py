"""``sideslip-cli sensitivity``: a batched parameter sweep whose nominal member equals ``run``."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from sideslip_cli.cli import main


def test_sweep_writes_csv_and_pdf_and_its_nominal_member_equals_run(log_folder: Path, tmp_path: Path) -> None:
    log = next(p for p in sorted(log_folder.glob("*.blf")) if "mu012" in p.name)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["sensitivity", str(log), "--parameter", "trailer.yaw_inertia",
                                       "--parameter", "trailer.roll_axis_to_cog", "--factors", "0.4,1,1.6",
                                       "--out", str(out), "--engine", "numpy"])
    assert result.exit_code == 0, result.output
    folder = out / f"{log.stem}.sensitivity"
    table = pd.read_csv(folder / "sensitivity.csv")
    assert len(table) == 6
    assert set(table["parameter"]) == {"trailer.yaw_inertia", "trailer.roll_axis_to_cog"}
    nominal = table[(table["parameter"] == "trailer.yaw_inertia") & (table["factor"] == 1.0)]
    assert float(nominal["value"].iloc[0]) == pytest.approx(4.0e5)
    # The batched sweep's nominal member is the plain laukf run on the same log.
    run = CliRunner().invoke(main, ["run", str(log), "--observers", "laukf", "--no-plots", "--engine", "numpy", "--out", str(tmp_path / "run")])
    assert run.exit_code == 0, run.output
    single = pd.read_csv(tmp_path / "run" / log.stem / "rms.csv")["rms_deg"].iloc[0]
    for parameter in ("trailer.yaw_inertia", "trailer.roll_axis_to_cog"):
        member = table[(table["parameter"] == parameter) & (table["factor"] == 1.0)]["rms_deg"].iloc[0]
        assert member == pytest.approx(single, rel=1e-9, abs=1e-12)
    # Changing the parameter changes the estimate (the sweep is not a copy of the nominal run).
    assert table["rms_deg"].nunique() > 2
    pdf = (folder / "sensitivity.pdf").read_bytes()
    assert len(re.findall(rb"/Type\s*/Page\b", pdf)) == 3   # one page per parameter + RMS against factor
    assert "trailer.yaw_inertia" in result.output


def test_unknown_parameter_and_bad_factors_exit_2(log_folder: Path, tmp_path: Path) -> None:
    log = str(next(iter(sorted(log_folder.glob("*.blf")))))
    bad = CliRunner().invoke(main, ["sensitivity", log, "--parameter", "trailer.colour", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "trailer.colour" in bad.output
    bad = CliRunner().invoke(main, ["sensitivity", log, "--factors", "1,-2", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "--factors" in bad.output


def test_a_short_sweep_on_kernels_not_built_runs_on_numpy_and_says_so(log_folder: Path, tmp_path: Path,
                                                                      monkeypatch) -> None:
    """run's rule for the default engine holds for a sweep: no minutes of compiling for seconds of work."""
    import filters.compiled.engine as engine
    import filters.driver as driver

    monkeypatch.setattr(engine, "kernels_cached", lambda names, variants=1: False)
    engines = []
    real = driver.run_observer_batch
    monkeypatch.setattr(driver, "run_observer_batch", lambda *a, **k: engines.append(k["engine"]) or real(*a, **k))
    log = next(p for p in sorted(log_folder.glob("*.blf")) if "mu012" in p.name)
    result = CliRunner().invoke(main, ["sensitivity", str(log), "--parameter", "trailer.yaw_inertia",
                                       "--factors", "0.7,1.3", "--no-plots", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert engines == ["numpy"]
    assert "note: the compiled observer kernels are not built yet" in result.output


@pytest.mark.parametrize("grid", [["--factors", "1,1"], ["--factors", "0.7,1.0,0.7"],
                                  ["--factors", "1,2", "--parameter", "trailer.yaw_inertia"],
                                  ["--factors", "inf"], ["--factors", "nan"], ["--factors", ","]])
def test_a_grid_that_cannot_be_swept_exits_2_before_the_sweep(log_folder: Path, tmp_path: Path, grid) -> None:
    # before: a factor or parameter given twice ran the whole sweep, wrote it, then died on the table
    # ("internal error: ValueError: Index contains duplicate entries", exit 1); nan/inf were "not a
    # physical vehicle" after reading the log
    log = str(next(iter(sorted(log_folder.glob("*.blf")))))
    args = ["sensitivity", log, "--parameter", "trailer.yaw_inertia", *grid, "--no-plots", "--engine", "numpy",
            "--out", str(tmp_path / "out")]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2, result.output
    assert "internal error" not in result.output and ("--factors" in result.output or "--parameter" in result.output)
    assert not (tmp_path / "out").exists()


def test_one_value_of_a_parameter_is_a_one_column_sweep(log_folder: Path, tmp_path: Path) -> None:
    log = next(p for p in sorted(log_folder.glob("*.blf")) if "mu012" in p.name)
    result = CliRunner().invoke(main, ["sensitivity", str(log), "--parameter", "trailer.yaw_inertia", "--factors", "1",
                                       "--no-plots", "--out", str(tmp_path / "out"), "--engine", "numpy"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(tmp_path / "out" / f"{log.stem}.sensitivity" / "sensitivity.csv")
    assert list(table["factor"]) == [1.0] and table["rms_deg"].notna().all()


def test_a_diverging_variant_gets_no_rms_not_the_rms_of_its_finite_part(log_folder: Path, tmp_path: Path,
                                                                        monkeypatch) -> None:
    # before: a variant whose state went non-finite half way had the RMS of its first half, which
    # looked better than the others; run fails such an observer, the sweep now fails that variant
    import filters.driver as driver

    real = driver.run_observer_batch

    def diverging(observer, vehicles, *args, **kwargs):
        runs = real(observer, vehicles, *args, **kwargs)
        if len(vehicles) > 1:
            half = runs[0].states.shape[0] // 2
            runs[0].states[half:] = np.nan       # the first factor's variant diverges half way
        return runs

    monkeypatch.setattr(driver, "run_observer_batch", diverging)
    log = next(p for p in sorted(log_folder.glob("*.blf")) if "mu012" in p.name)
    result = CliRunner().invoke(main, ["sensitivity", str(log), "--parameter", "trailer.yaw_inertia",
                                       "--factors", "0.4,1", "--no-plots", "--engine", "numpy",
                                       "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(tmp_path / "out" / f"{log.stem}.sensitivity" / "sensitivity.csv", keep_default_na=False)
    diverged, nominal = table.iloc[0], table.iloc[1]
    assert diverged["rms_deg"] == "" and int(diverged["samples"]) == 0 and "diverged" in diverged["failure"]
    assert float(nominal["rms_deg"]) > 0 and nominal["failure"] == ""
    assert "trailer.yaw_inertia x 0.4: diverged" in result.output


def test_a_log_without_the_reference_is_an_error_not_a_table_of_nan(log_folder: Path, tmp_path: Path) -> None:
    # before: exit 0 and every RMS NaN, without a word why
    config = log_folder / "sideslip.toml"
    text = config.read_text(encoding="utf-8")
    assert re.search(r"^lateral_speed\s*=", text, flags=re.M)
    config.write_text(re.sub(r"^lateral_speed\s*=.*$", "", text, flags=re.M), encoding="utf-8")
    log = next(p for p in sorted(log_folder.glob("*.blf")) if "mu012" in p.name)
    result = CliRunner().invoke(main, ["sensitivity", str(log), "--parameter", "trailer.yaw_inertia", "--factors",
                                       "0.5,1", "--no-plots", "--engine", "numpy", "--out", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert "no sample counts for the RMS" in result.output and log.name in result.output
    assert not (tmp_path / "out").exists()
