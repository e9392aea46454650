"""Missing sensors: the observers use the sensors there are; no reference -> results written, RMS NaN, a warning."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from filters.layout import OBSERVERS

from .conftest import run_pipeline, si_sources, write_table_log

ALL = ("speed", "lateral_speed", "steer", "tractor_lat_accel", "tractor_yaw_rate", "tractor_roll_rate",
       "trailer_lat_accel", "trailer_yaw_rate", "trailer_roll_rate")
WHEELS = tuple(f"wheel_speed_{w}" for w in ("1fl", "1fr", "1rl", "1rr", "2fl", "2fr", "2ml", "2mr", "2rl", "2rr"))
REQUIRED = ("speed", "steer", "tractor_yaw_rate", "tractor_lat_accel")

CASES = {
    "no trailer IMU": [c for c in ALL + WHEELS if not c.startswith("trailer")],
    "no roll rates": [c for c in ALL + WHEELS if "roll" not in c],
    "no wheel speeds": list(ALL),
    "no lateral_speed": [c for c in ALL + WHEELS if c != "lateral_speed"],
    "only the required four": list(REQUIRED),
}


def _estimate_error_deg(ts, run, obs):
    """RMS of an observer's sideslip against the plant's truth (deg), independent of the log's reference."""
    truth = np.degrees(run.truth["beta1_rad"])
    return float(np.sqrt(np.mean((ts[f"beta_{obs}_deg"].to_numpy() - truth) ** 2)))


@pytest.mark.parametrize("case", list(CASES))
def test_missing_sensors(tmp_path, base_run, base_result, case):
    channels = CASES[case]
    log = write_table_log(tmp_path / "logs", base_run, stem="log", sources=si_sources(channels))
    outcome, rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    # the paper vehicle's channels that are absent; with no lateral_speed the measured sideslip too
    absent = sorted(set(ALL + WHEELS) - set(channels) | ({"sideslip"} if "lateral_speed" not in channels else set()))
    assert sorted(summary["channels"]["missing"]) == absent
    for obs in OBSERVERS:
        beta = ts[f"beta_{obs}_deg"]
        assert np.isfinite(beta).all(), obs
        # the estimate still follows the truth (the log's own reference may be absent)
        assert _estimate_error_deg(ts, base_run, obs) < 0.3, obs
    if "lateral_speed" in channels:
        assert rms["rms_deg"].notna().all()
        assert (rms["rms_deg"] < 0.3).all(), rms["rms_deg"]
    else:
        assert rms["rms_deg"].isna().all() and (rms["samples"] == 0).all()
        assert ts["beta_ref_deg"].isna().all() and (ts["valid"] == 0).all()
        assert any("lateral_speed" in w for w in summary["warnings"]), summary["warnings"]
    if not any(c.startswith("wheel") for c in channels):
        assert any("wheel" in w for w in summary["warnings"])
        assert all(np.isnan(ts[f"slip_{a}"]).all() for a in ("1f", "1r", "2f", "2m", "2r"))


def test_missing_trailer_imu_skips_those_rows_only(tmp_path, base_run):
    """Diagnostics count the three absent measurements at every filtered sample."""
    channels = CASES["no trailer IMU"]
    log = write_table_log(tmp_path / "logs", base_run, stem="log", sources=si_sources(channels))
    _, _, ts, summary = run_pipeline(log, tmp_path / "out", observers=("laukf",))
    diag = summary["diagnostics"]["laukf"]
    assert diag["held_samples"] == 0
    assert diag["skipped_measurements"] == 3 * len(ts)


def _without_reference(src_folder: Path, dst: Path) -> Path:
    """A copy of a shipped example folder whose sideslip.toml maps no lateral_speed (a run without INS)."""
    shutil.copytree(src_folder, dst)
    config = dst / "sideslip.toml"
    lines = config.read_text(encoding="utf-8").splitlines(keepends=True)
    config.write_text("".join(line for line in lines if not line.startswith("lateral_speed")), encoding="utf-8")
    return dst


def test_without_a_reference_the_estimates_report_their_own_figures_and_agreement(tmp_path, base_run):
    """No INS: summary.json "estimates" and the terminal give each observer's peak and RMS sideslip,
    its own standard deviation (beta_<obs>_sd_deg, the root of its covariance's beta entry) and the
    observers' spread, all recomputed here from timeseries.csv; on this easy lane change at mu 0.8
    they agree."""
    from sideslip_cli.commands.run import format_rms

    log = write_table_log(tmp_path / "logs", base_run, stem="log", sources=si_sources(CASES["no lateral_speed"]))
    outcome, _rms, ts, summary = run_pipeline(log, tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    est = summary["estimates"]
    moving = ts["speed_m_s"].to_numpy() >= summary["config"]["min_speed_m_s"]
    assert est["counted_samples"] == int(moving.sum()) > 0
    betas = []
    for obs in OBSERVERS:
        beta = ts[f"beta_{obs}_deg"].to_numpy()[moving]
        sd = ts[f"beta_{obs}_sd_deg"].to_numpy()[moving]
        assert np.isfinite(sd).all() and (sd > 0).all(), obs
        got = est["observers"][obs]
        assert got["peak_abs_beta_deg"] == pytest.approx(np.abs(beta).max(), rel=1e-6)
        assert got["rms_beta_deg"] == pytest.approx(np.sqrt(np.mean(beta ** 2)), rel=1e-6)
        assert got["median_sd_deg"] == pytest.approx(np.median(sd), rel=1e-6)
        betas.append(beta)
    spread = np.ptp(np.vstack(betas), axis=0)
    assert est["spread"]["p95_deg"] == pytest.approx(np.percentile(spread, 95), rel=1e-6)
    assert est["spread"]["max_deg"] == pytest.approx(spread.max(), rel=1e-6)
    assert est["disagree"] is False
    # every observer is within 0.3 deg RMS of the truth here, and the spread says as much
    assert est["spread"]["p95_deg"] < 0.6
    text = format_rms(outcome)
    assert "no reference: the estimates on their own" in text and "disagree" not in text
    for obs in OBSERVERS:
        assert f"{est['observers'][obs]['peak_abs_beta_deg']:.3f}" in text


def test_without_a_reference_the_observers_disagreement_at_the_limit_is_said(tmp_path):
    """The shipped slip-control braking corner at mu 0.15 without its INS: the KF and the LAUKFe are
    1.5-1.9 deg RMS off there (with the reference), each sure of itself within 0.1 deg; the spread
    between the observers is what shows it, and run says so."""
    from sideslip_cli.commands.run import format_rms

    example = Path(__file__).resolve().parents[2] / "examples" / "asc-braking-corner"
    folder = _without_reference(example, tmp_path / "day")
    outcome, rms, _ts, summary = run_pipeline(folder / "corner_35kmh_mu015_sc.asc", tmp_path / "out")
    assert outcome.status == "done", outcome.reason
    assert rms["rms_deg"].isna().all()
    est = summary["estimates"]
    assert est["disagree"] is True
    largest_sd = max(est["observers"][o]["median_sd_deg"] for o in OBSERVERS)
    assert est["spread"]["p95_deg"] > 3 * largest_sd
    assert "they disagree well beyond their own uncertainties" in format_rms(outcome)
