"""``run`` end to end, every observer, on layouts no example has (round-7 QA,
data/unusual-vehicles: an 8x4 rigid with two steer ratios, a coach with a counter-steered tag axle, a
rear-steered car on the default groups, a 6x2 tractor with a steered trailer axle, truck + single-axle
dolly + semitrailer, a four-axle semitrailer): three of them here (END_TO_END).

The logs come from the observers' linear model of each file (layout_logs.write_linear_log: an
oracle for the pipeline's wiring of the layout: axle tags, steer ratios, groups, sensors); the
plant's agreement with that model on the same files is tests/plant/test_plant_layouts_unusual.py.
Measured with the plant instead (noise-free 6 s j-turns at 40-50 km/h, numpy engine, this round):
every observer within 0.01-0.52 deg RMS of the plant's true sideslip (0.4-2.1 deg peak) and the
right-hand mirror image exactly mirrored.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from .layout_logs import check_layout_result, run_cli, write_linear_log

UNUSUAL = Path(__file__).resolve().parent / "data" / "unusual-vehicles"
# 12 m/s and 0.03 rad of steer: every layout's beta1 excited (0.14-0.20 deg RMS over the 3 s)
SPEED_M_S, STEER_RAD = 12.0, 0.03


# three of the six (each layout costs 2-4 s of run): three units with a planar single-axle middle
# unit (and its plots), two steer ratios on one unit, the rear-steered car on the default groups; the
# plant's gains on all six are tests/plant/test_plant_layouts_unusual.py
END_TO_END = ("car-rear-steer", "rigid-8x4", "truck-dolly-semitrailer")


@pytest.mark.parametrize("name", END_TO_END)
def test_unusual_layout_end_to_end(tmp_path: Path, name: str) -> None:
    plots = () if name == "truck-dolly-semitrailer" else ("--no-plots",)
    log = write_linear_log(tmp_path / "log", UNUSUAL / f"{name}.toml", speed_m_s=SPEED_M_S,
                           steer_amplitude_rad=STEER_RAD, duration_s=3.0)
    got = check_layout_result(log, tmp_path / "out", run_cli(log, tmp_path / "out", *plots))
    assert got["zero_rms_deg"] > 0.1, got["zero_rms_deg"]
    units = got["summary"]["layout"]["units"]
    assert [u["channel_prefix"] for u in units] == ["tractor", "trailer", "trailer2"][:len(units)]
    if plots == ():
        pages = [p.split(": ", 1)[1] for p in got["summary"]["plot_pages"]]
        assert pages[0] == "truck sideslip" and "cornering stiffness" in pages
        assert (tmp_path / "out" / log.log.stem / "plots.pdf").stat().st_size > 10_000
