"""``run`` on simulated CSV logs of the paper's vehicle built from the linear model, every observer.

The same checks for every other layout (car, rigid truck, 6x4 tractor + tandem, B-double) are in
``test_layouts_end_to_end_other.py`` until the observers run on every layout (issue 14, observers part).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .layout_logs import LAYOUT_VEHICLES, check_layout_result, run_cli, write_linear_log


def test_paper_vehicle_end_to_end(tmp_path: Path) -> None:
    log = write_linear_log(tmp_path / "log", LAYOUT_VEHICLES["tractor-semitrailer"])
    got = check_layout_result(log, tmp_path / "out", run_cli(log, tmp_path / "out", "--no-plots"))
    summary = got["summary"]
    # the spec's columns of the paper's vehicle, unchanged
    ts = got["timeseries"]
    for column in ("slip_1f", "slip_1r", "slip_2f", "slip_2m", "slip_2r", "dC_1f_laekf", "dC_1r_laukf", "dC_2_laukfe",
                   "wheel_speed_2ml_rad_s", "trailer_roll_rate_rad_s", "beta_ref_deg", "valid"):
        assert column in ts.columns
    assert summary["nominal_cornering_stiffness_N_per_rad"] == {"1f": 4.5e5, "1r": 8.0e5, "2": 3 * 4.67e5}
    assert summary["layout"]["unused_channels"] == []
    assert summary["layout"]["units"][1] == {"name": "semitrailer", "channel_prefix": "trailer", "roll": True,
                                             "axles": ["2f", "2m", "2r"]}


def test_measured_sideslip_reference_and_unit1_aliases(tmp_path: Path) -> None:
    """A Correvit-style `sideslip` channel (deg) is the reference when lateral_speed is absent; unit 1's
    sensors mapped as yaw_rate/lat_accel/roll_rate land under their tractor_* names."""
    log = write_linear_log(tmp_path / "log", LAYOUT_VEHICLES["tractor-semitrailer"], reference="sideslip",
                           aliases=True)
    got = check_layout_result(log, tmp_path / "out", run_cli(log, tmp_path / "out", "--no-plots", "--observers",
                                                             "kf,laukf"), ("kf", "laukf"))
    ts = got["timeseries"]
    assert "tractor_yaw_rate_rad_s" in ts.columns and "sideslip_rad" in ts.columns
    np.testing.assert_allclose(ts["beta_ref_deg"], np.degrees(log.beta1_rad), atol=1e-6)
    assert "lateral_speed_m_s" not in ts.columns


def test_both_references_lateral_speed_wins(tmp_path: Path) -> None:
    """With lateral_speed and sideslip both mapped, the reference is the lateral speed's, and a
    warning says so; a sideslip channel that disagrees (here: twice the truth) changes nothing."""
    log = write_linear_log(tmp_path / "log", LAYOUT_VEHICLES["tractor-semitrailer"], reference="lateral_speed",
                           extra_channels={"sideslip_deg": 2 * np.degrees(
                               write_linear_log(tmp_path / "truth", LAYOUT_VEHICLES["tractor-semitrailer"]).beta1_rad)})
    got = check_layout_result(log, tmp_path / "out", run_cli(log, tmp_path / "out", "--no-plots", "--observers", "kf"),
                              ("kf",))
    np.testing.assert_allclose(got["timeseries"]["beta_ref_deg"], np.degrees(log.beta1_rad), atol=1e-4)
    assert any("both lateral_speed and sideslip" in w for w in got["summary"]["warnings"])
