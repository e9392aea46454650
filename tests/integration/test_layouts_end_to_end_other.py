"""``run`` end to end on every other layout, and on the real passenger car: to be enabled (renamed
``test_layouts_end_to_end_other.py``) once the observers run on every layout (issue 14, the
observers part). On the pipeline branch alone the observers still assume the paper's 8 states,
so every observer of these runs fails inside filters/ and the checks below fail. With the
observers branch (c6bd859) merged all six pass (83 s wall, 34 s CPU on a shared 2-core machine;
the real car is 20 s CPU of it).

Every layout (examples/vehicles/*.toml): a linear-model CSV log through ``sideslip-cli run`` with
every observer (layout_logs.check_layout_result). The real car: UAHL-RevStED's OBD_Sample.csv
(a real 50 Hz cornering manoeuvre of a passenger car with a Correvit sideslip reference at the
CoG) as a single-unit planar car, with tests/integration/data/uahl-revsted/{sideslip,vehicle}.toml
(docs/real-car.md): every observer finite, the best better than estimating zero (measured with the
observers branch merged: best laekf 2.82 deg, kf 2.85 deg, against 3.77 deg for zero).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from filters.layout import OBSERVERS
from sideslip_cli.cli import main

from .conftest import engine_for
from .layout_logs import check_layout_result, layout_log, run_cli

DATA = Path(__file__).resolve().parent / "data" / "uahl-revsted"


@pytest.mark.parametrize("layout", ["car", "rigid", "tractor-6x4-tandem", "b-double"])
def test_layout_end_to_end(tmp_path: Path, layout: str) -> None:
    plots = () if layout == "b-double" else ("--no-plots",)
    log = layout_log(tmp_path / "log", layout, aliases=layout == "car")
    got = check_layout_result(log, tmp_path / "out", run_cli(log, tmp_path / "out", *plots))
    if layout == "b-double":
        pages = [p.split(": ", 1)[1] for p in got["summary"]["plot_pages"]]
        assert pages[0] == "tractor sideslip" and "cornering stiffness" in pages


def test_planar_car_notes_its_unused_roll_rate(tmp_path: Path) -> None:
    """A roll-rate channel of a planar unit is unused, and the summary says so."""
    probe = layout_log(tmp_path / "probe", "car")
    log = layout_log(tmp_path / "log", "car", extra_channels={"tractor_roll_rate": np.zeros(probe.beta1_rad.size)})
    got = check_layout_result(log, tmp_path / "out", run_cli(log, tmp_path / "out", "--no-plots"))
    assert got["summary"]["layout"]["unused_channels"] == ["tractor_roll_rate"]
    assert any("tractor_roll_rate is mapped but unused" in w for w in got["summary"]["warnings"])


def test_real_passenger_car(tmp_path: Path, realdata: Path) -> None:
    log = realdata / "uahl-revsted" / "OBD_Sample.csv"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    result = CliRunner().invoke(main, ["run", str(log), "--config", str(DATA / "sideslip.toml"), "--out",
                                       str(tmp_path / "out"), "--engine", engine_for(), "--no-plots"])
    assert result.exit_code == 0, result.output
    folder = tmp_path / "out" / "OBD_Sample"
    rms = pd.read_csv(folder / "rms.csv").set_index("observer")
    ts = pd.read_csv(folder / "timeseries.csv")
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    valid = ts["valid"] == 1
    zero_rms = float(np.sqrt(np.mean(ts.loc[valid, "beta_ref_deg"] ** 2)))
    assert valid.sum() > 1500 and 1.5 < zero_rms < 6.0          # 100 Hz over ~19 s; the Correvit's beta
    assert list(rms.index) == list(OBSERVERS)
    assert np.isfinite(rms["rms_deg"]).all(), rms
    best = rms["rms_deg"].idxmin()
    assert rms.loc[best, "rms_deg"] < zero_rms, (best, rms["rms_deg"].to_dict(), zero_rms)
    # the signs of sideslip.toml hold: no plausibility finding on the channels
    assert summary["checks"]["findings"] == 0, summary["checks"]["messages"]
    assert summary["layout"]["axle_tags"] == ["1f", "1r"]
