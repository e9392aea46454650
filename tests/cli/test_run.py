"""``sideslip-cli run`` end to end on logs written by the simulator."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from filters.layout import OBSERVERS
from sideslip_cli.cli import main
from suite_engine import engine_for

# the interface spec's columns, then ours: failure (empty unless the observer failed numerically)
RMS_COLUMNS = ["log", "manoeuvre", "group", "observer", "rms_deg", "max_abs_deg", "samples",
               "window_start_s", "window_end_s", "failure"]


def _run(*args: str) -> "CliRunner.Result":
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def _low_mu_log(folder: Path) -> Path:
    return next(p for p in sorted(folder.glob("*.blf")) if "mu012" in p.name)


def test_run_writes_every_result_and_the_adaptive_ukf_beats_the_kf_on_low_mu(log_folder: Path, tmp_path: Path) -> None:
    log = _low_mu_log(log_folder)
    out = tmp_path / "out"
    result = _run("run", str(log), "--out", str(out))
    assert result.exit_code == 0, result.output
    folder = out / log.stem
    for name in ("timeseries.csv", "rms.csv", "summary.json", "plots.pdf"):
        assert (folder / name).is_file(), name

    rms = pd.read_csv(folder / "rms.csv")
    assert list(rms.columns) == RMS_COLUMNS
    assert list(rms["observer"]) == list(OBSERVERS)
    by_obs = rms.set_index("observer")["rms_deg"]
    assert by_obs.notna().all(), by_obs
    # Stated bound for the low-mu lane change (paper Table 1: LAUKF 0.14 deg on the real vehicle).
    assert by_obs["laukf"] < 0.5, by_obs
    assert by_obs["laukf"] < by_obs["kf"], by_obs
    assert (rms["manoeuvre"] == "Lane change (low mu)").all()
    assert (rms["samples"] > 100).all()

    ts = pd.read_csv(folder / "timeseries.csv")
    for column in ("time", "speed_m_s", "steer_rad", "tractor_yaw_rate_rad_s", "slip_1f", "beta_ref_deg",
                   "beta_laukf_deg", "error_laukf_deg", "dC_1f_laukf", "mu0_fukf", "mu_ratio_fukf", "vf_fukf", "valid"):
        assert column in ts.columns, column
    assert ts["time"].iloc[0] == 0.0
    np.testing.assert_allclose(np.diff(ts["time"]), 0.01, atol=1e-9)

    # The reference sideslip follows the simulator's truth (INS at the CoG, small noise).
    truth = pd.read_csv(next(log_folder.glob(f"{log.stem}.truth.csv")))
    t_col = next(c for c in truth.columns if c.startswith("time"))
    beta_true = np.interp(ts["time"], truth[t_col] - truth[t_col].iloc[0], np.degrees(truth["beta1_rad"]))
    moving = ts["valid"] == 1
    assert np.sqrt(np.mean((ts["beta_ref_deg"][moving] - beta_true[moving]) ** 2)) < 0.3

    summary = json.loads((folder / "summary.json").read_text())
    log_input = next(i for i in summary["inputs"] if i["role"] == "log")
    assert log_input["sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert set(summary["diagnostics"]) == set(OBSERVERS)
    assert "laukf" in result.output and "rms_deg" in result.output
    # Sideslip, error, cornering stiffness, friction, inputs: one page each.
    pdf = (folder / "plots.pdf").read_bytes()
    assert len(re.findall(rb"/Type\s*/Page\b", pdf)) == 5


def test_run_names_a_missing_required_channel_and_the_nearest_signals(log_folder: Path, tmp_path: Path) -> None:
    config = log_folder / "sideslip.toml"
    text = config.read_text()
    steer_line = next(line for line in text.splitlines() if line.startswith("steer"))
    signal = re.search(r'signal\s*=\s*"([^"]+)"', steer_line).group(1)
    config.write_text(text.replace(f'"{signal}"', f'"{signal}Typo"', 1))
    result = CliRunner().invoke(main, ["run", str(_low_mu_log(log_folder)), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1
    message = result.output.strip().splitlines()[-1]
    assert "steer" in message and "sideslip.toml" in message and signal in message, message
    assert "Traceback" not in result.output
    assert not (tmp_path / "o" / _low_mu_log(log_folder).stem).exists(), "no half result for a failed log"


def test_one_bad_log_fails_alone(log_folder: Path, tmp_path: Path) -> None:
    bad = log_folder / "broken.blf"
    bad.write_bytes(b"this is not a BLF file at all" * 10)
    good = _low_mu_log(log_folder)
    result = CliRunner().invoke(main, ["run", str(bad), str(good), "--out", str(tmp_path / "o"),
                                       "--observers", "kf,laukf", "--no-plots", "--engine", "numpy"])
    assert result.exit_code == 1
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "broken.blf" in errors[0], result.output
    assert "Traceback" not in result.output
    assert (tmp_path / "o" / good.stem / "rms.csv").is_file()
    assert not (tmp_path / "o" / good.stem / "plots.pdf").exists()


def test_the_same_log_given_twice_is_processed_once_into_its_own_folder(log_folder: Path, tmp_path: Path) -> None:
    # before: both runs went into "<stem>_2" and "<stem>" was never written
    log = _low_mu_log(log_folder)
    other = log_folder / ".." / log_folder.name / log.name   # the same file by another path
    out = tmp_path / "o"
    result = CliRunner().invoke(main, ["run", str(log), str(other), "--out", str(out), "--observers", "kf",
                                       "--no-plots", "--engine", "numpy"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == [log.stem], list(out.iterdir())
    assert (out / log.stem / "summary.json").is_file()
    assert result.output.count(f"->  {out / log.stem}") == 1, result.output
    assert "given more than once" in result.output


def test_bad_usage_and_config_exit_2(log_folder: Path, tmp_path: Path) -> None:
    log = str(_low_mu_log(log_folder))
    assert CliRunner().invoke(main, ["run", log, "--observers", "kf,nope"]).exit_code == 2
    for rate in ("inf", "1e6"):        # before: exit 1 blaming the log's timestamps ("damaged")
        result = CliRunner().invoke(main, ["run", log, "--rate", rate, "--out", str(tmp_path / "o")])
        assert result.exit_code == 2 and "--rate must be a number of Hz above 0 and at most 2000" in result.output
    assert CliRunner().invoke(main, ["run", log, "--config", str(tmp_path / "missing.toml")]).exit_code == 2
    broken = tmp_path / "broken.toml"
    broken.write_text("vehicle = [unclosed\n")
    result = CliRunner().invoke(main, ["run", log, "--config", str(broken), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert "broken.toml" in result.output


@pytest.mark.xdist_group("numba-steps")     # tests/filters/test_compiled.py: one worker compiles run_kf, run_ukf
def test_engine_option_numpy_and_compiled_agree_and_are_recorded(log_folder: Path, tmp_path: Path) -> None:
    log = _low_mu_log(log_folder)
    rms, engines = {}, {}
    for engine in ("numpy", "compiled"):
        out = tmp_path / engine
        result = _run("run", str(log), "--out", str(out), "--no-plots", "--engine", engine,
                      "--observers", "kf,laukf")
        assert result.exit_code == 0, result.output
        rms[engine] = pd.read_csv(out / log.stem / "rms.csv").set_index("observer")["rms_deg"]
        summary = json.loads((out / log.stem / "summary.json").read_text())
        engines[engine] = {obs: d["engine"] for obs, d in summary["diagnostics"].items()}
    assert engines["numpy"] == {"kf": "numpy", "laukf": "numpy"}
    assert all(e.startswith("numba ") for e in engines["compiled"].values()), engines
    np.testing.assert_allclose(rms["compiled"], rms["numpy"], rtol=1e-9)
    bad = _run("run", str(log), "--out", str(tmp_path / "x"), "--engine", "gpu")
    assert bad.exit_code == 2 and "gpu" in bad.output


def test_an_observer_named_twice_runs_once() -> None:
    # before: "kf,kf" wrote two kf rows in rms.csv (and two columns in a batch's tables)
    from sideslip_cli.commands.options import parse_observers

    assert parse_observers("kf, KF,laukf,kf") == ("kf", "laukf")


def test_a_log_with_a_very_long_non_ascii_name_is_written(log_folder: Path, tmp_path: Path) -> None:
    # 120 x "ä" (240 bytes, a legal name): the estimation ran, then "write: ... File name too long"
    log = log_folder / ("ä" * 120 + ".blf")
    _low_mu_log(log_folder).rename(log)
    out = tmp_path / "out"
    result = _run("run", str(log), "--out", str(out), "--engine", "numpy", "--no-plots")
    assert result.exit_code == 0, result.output
    (folder,) = [p for p in out.iterdir() if not p.name.startswith(".")]
    assert folder.name.startswith("ää") and (folder / "rms.csv").is_file()
    assert pd.read_csv(folder / "rms.csv")["rms_deg"].notna().all()


def test_hand_typed_window_beyond_the_log_and_a_deg2_R_reach_summary_json(log_folder: Path, tmp_path: Path) -> None:
    """QA round 8: a [[manoeuvre]] window typed past the log's end and a yaw-rate R typed in (deg/s)^2
    both ran without a word about either (only 'no sample counts' for the window)."""
    import json
    import re

    from filters.tuning import load_tuning, tuning_toml_text

    log = next(p for p in sorted(log_folder.glob("*.blf")) if "mu012" not in p.name)
    config = log_folder / "sideslip.toml"
    text = config.read_text(encoding="utf-8")
    block = text[text.index(f'file = "{log.name}"'):]
    config.write_text(text.replace(block, re.sub(r"window = \[[^\]]*\]", "window = [3.0, 60.0]", block, count=1)),
                      encoding="utf-8")
    tuning = tmp_path / "mine.toml"
    tuning.write_text(tuning_toml_text(load_tuning("experiment")).replace("tractor_yaw_rate = 1.5e-05",
                                                                           "tractor_yaw_rate = 0.049"), encoding="utf-8")
    out = tmp_path / "o"
    result = _run("run", str(log), "--out", str(out), "--observers", "kf", "--engine", "numpy", "--no-plots",
                  "--tuning", str(tuning))
    assert result.exit_code == 0, result.output
    warnings = json.loads((out / log.name.split(".")[0] / "summary.json").read_text())["warnings"]
    assert any("window = [3, 60]" in w and "beyond the log" in w for w in warnings), warnings
    assert any("mine.toml: R.tractor_yaw_rate = 0.049" in w and "(deg/s)^2" in w for w in warnings), warnings


def test_a_tuning_file_without_a_requested_observers_table_is_refused_before_any_log(log_folder: Path,
                                                                                      tmp_path: Path) -> None:
    """Before: every log of a batch was imported, then failed one by one at 'estimate'."""
    from filters.tuning import load_tuning, tuning_toml_text

    text = tuning_toml_text(load_tuning("experiment"))
    tuning = tmp_path / "no_fukf.toml"
    tuning.write_text(text[:text.index("[fukf]")], encoding="utf-8")
    out = tmp_path / "o"
    logs = [str(p) for p in sorted(log_folder.glob("*.blf"))]
    result = CliRunner().invoke(main, ["run", *logs, "--out", str(out), "--tuning", str(tuning), "--engine", "numpy"])
    assert result.exit_code == 2, result.output
    assert "no_fukf.toml" in result.output and "--observers kf," in result.output
    assert len(logs) == 2 and result.output.count("has no [fukf] table") == 1, result.output   # once, not per log
    assert not out.exists() or not any(out.iterdir())


def test_simulate_truth_tables_among_the_files_are_left_out_with_a_note(log_folder: Path, tmp_path: Path) -> None:
    """`run day/*` takes simulate's truth tables too (told by their header, as batch does): they
    are left out with a note, not failed as logs without a speed channel (exit 1); given alone,
    there is no log to run (exit 2)."""
    truths = sorted(log_folder.glob("*.truth.csv"))
    blf = sorted(log_folder.glob("*.blf"))[0]
    assert truths
    fast = ["--observers", "kf", "--no-plots", "--engine", engine_for()]
    result = CliRunner().invoke(main, ["run", str(blf), *map(str, truths), "--out", str(tmp_path / "out"), *fast])
    assert result.exit_code == 0, result.output
    for truth in truths:
        assert f"{truth}: a truth table of sideslip-cli simulate, not a log: left out" in result.output
    assert [p.parent.name for p in (tmp_path / "out").glob("*/summary.json")] == [blf.stem]
    alone = CliRunner().invoke(main, ["run", str(truths[0]), "--out", str(tmp_path / "out2"), *fast])
    assert alone.exit_code == 2 and "no log among the files given" in alone.output
