"""The real passenger car's sideslip.toml and vehicle.toml (tests/integration/data/uahl-revsted/)
against the log they describe: UAHL-RevStED's OBD_Sample.csv, a real 50 Hz cornering manoeuvre.

Checks what the observers do not need to run: the signs and scales of the channel map hold by
physics (no plausibility finding; a_y against u r and the yaw rate against the kinematic u delta / L
with the assumed 15:1 steering ratio and 2.70 m wheelbase both have slopes near 1), the slips of
the corrected speedometer are small, and the Correvit reference is there at 100 Hz. The estimates
themselves are tested in test_layouts_end_to_end_other.py (test_real_passenger_car).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from filters.plausibility import findings_of, pre_estimation_checks
from formats.importer import import_log
from sideslip_cli.pipeline import RunOptions, check_data, prepare, prepare_setup

DATA = Path(__file__).resolve().parent / "data" / "uahl-revsted"


@pytest.fixture(scope="module")
def car_log(realdata: Path):
    log = realdata / "uahl-revsted" / "OBD_Sample.csv"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    setup = prepare_setup(log, RunOptions(config_path=DATA / "sideslip.toml"))
    aligned = import_log(log, setup.config, rate_hz=setup.config.rate_hz, wheel_radius_m=setup.vehicle.rolling_radius)
    return setup, aligned


def test_the_real_car_config_fits_its_log_by_physics(car_log) -> None:
    setup, aligned = car_log
    assert setup.vehicle.layout.state_names == ("beta1", "r1") and setup.vehicle.axle_tags == ("1f", "1r")
    assert aligned.time_s.size == 1997 and aligned.time_s[1] == pytest.approx(0.01)     # 50 Hz log on a 100 Hz grid
    results = pre_estimation_checks(check_data(aligned, setup))
    assert findings_of(results) == []
    by_name = {r.name: r for r in results}
    assert 0.9 < by_name["lat_accel_vs_yaw.tractor"].numbers["slope"] < 1.25          # 1.11: u r (1 + roll gain)
    assert by_name["lat_accel_vs_yaw.tractor"].numbers["correlation"] > 0.95
    assert 0.85 < by_name["yaw_vs_steer"].numbers["slope"] < 1.15                      # 1.03: kinematic yaw at low a_y
    assert by_name["yaw_vs_steer"].numbers["correlation"] > 0.95
    assert by_name["wheel_slip"].status == "ok"


def test_the_real_car_reference_and_slips(car_log) -> None:
    setup, aligned = car_log
    ready = prepare(aligned, setup)
    beta = np.degrees(ready.beta_ref_rad[ready.valid])
    assert ready.valid.sum() == 1997                                   # above 2 m/s throughout
    assert np.sqrt(np.mean(beta ** 2)) == pytest.approx(3.77, abs=0.05)   # estimating zero
    assert beta.min() == pytest.approx(-9.46, abs=0.05)
    for tag in ("1f", "1r"):
        assert abs(np.nanmedian(ready.slips[tag])) < 0.01               # the speedometer's 5 % taken out
