"""One contract, every importer: the same synthetic truth written in each format must come back
identically (time base at 0, uniform grid, SI / ISO values, NaN in the gap, warnings, resolution)."""

from __future__ import annotations

import numpy as np
import pytest

from filters.layout import REQUIRED_CHANNELS
from formats.config import load_config
from formats.importer import import_log

import synth_logs as synth


@pytest.mark.parametrize("fmt", synth.ALL_FORMATS)
def test_every_importer_meets_the_same_contract(tmp_path, fmt):
    path = synth.write(tmp_path, fmt)
    config = load_config(tmp_path / "sideslip.toml")
    log = import_log(path, config, rate_hz=100.0)

    # time base: seconds from the log's first timestamp, uniform at the rate asked for
    assert log.time_s[0] == 0.0
    steps = np.diff(log.time_s)
    np.testing.assert_allclose(steps, 0.01, rtol=0, atol=1e-12)
    assert log.time_s[-1] == pytest.approx(synth.DURATION_S, abs=0.011)
    assert log.start_time_unix_s == pytest.approx(synth.START_UNIX_S, abs=1e-3)

    # every required channel resolved, from the right place, into SI / ISO 8855
    assert set(REQUIRED_CHANNELS) <= set(log.resolution)
    assert isinstance(log.warnings, list) and isinstance(log.missing, dict)
    t_abs = log.time_s + (log.start_time_unix_s - synth.START_UNIX_S)
    expected = synth.truth(t_abs)
    in_gap = (t_abs > synth.GAP[0] + 0.02) & (t_abs < synth.GAP[1] - 0.02)
    for name in REQUIRED_CHANNELS:
        values = log.channels[name]
        assert values.shape == log.time_s.shape
        gap_channel = name in ("tractor_yaw_rate", "tractor_lat_accel")
        ok = np.isfinite(values)
        if gap_channel:
            assert not ok[in_gap].any(), f"{fmt}: {name} interpolated across the 1 s gap"
            outside = (t_abs < synth.GAP[0] - 0.01) | (t_abs > synth.GAP[1] + 0.01)
            assert ok[outside & (t_abs > 0.02) & (t_abs < synth.DURATION_S - 0.02)].all()
        else:
            assert ok[(t_abs > 0.0) & (t_abs < synth.DURATION_S - 0.01)].all()
        # linear interpolation of smooth signals sampled at >= 50 Hz: error << quantisation + curvature
        amplitude = np.nanmax(np.abs(expected[name]))
        tol = 3 * synth.TOLERANCE[name] + 2e-3 * amplitude
        err = np.abs(values[ok] - expected[name][ok])
        assert err.max() < tol, f"{fmt}: {name} max error {err.max():.3g} > {tol:.3g}"
    # the gap is reported
    assert any("gap" in w and "tractor_yaw_rate" in w for w in log.warnings), log.warnings
    if fmt in synth.CAN_FORMATS:
        assert log.stats["unknown_frames"] == 1
        assert log.stats["error_frames"] == (0 if fmt in ("mf4", "trc") else 1)  # these writers drop error frames
        assert "J1939" in log.resolution["tractor_yaw_rate"]
