"""The default engine compiles the observer kernels only when a log is long enough to pay for it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sideslip_cli.pipeline import COMPILE_PAYS_OFF_S, NUMPY_STEP_COST_S, engine_for_log

ALL = ("kf", "laekf", "laukf", "laukfe", "fukf")
pytest.importorskip("numba", reason="the engine choice only matters where numba is installed")


@pytest.fixture
def cache_state(monkeypatch):
    """Pretend numba's cache holds the kernels (True) or not (False)."""
    import filters.compiled.engine as engine

    def set_state(cached: bool) -> None:
        monkeypatch.setattr(engine, "kernels_cached", lambda names, variants=1: cached)
    return set_state


def test_a_short_log_without_built_kernels_runs_on_numpy_and_says_so(cache_state):
    cache_state(False)
    engine, note = engine_for_log("auto", ALL, 1200)                   # 12 s at 100 Hz
    assert engine == "numpy"
    assert "--engine compiled" in note


def test_a_long_log_builds_the_kernels(cache_state):
    cache_state(False)
    steps = int(COMPILE_PAYS_OFF_S / sum(NUMPY_STEP_COST_S.values())) + 1
    assert engine_for_log("auto", ALL, steps) == ("auto", None)
    assert engine_for_log("auto", ALL, steps - 2)[0] == "numpy"


def test_built_kernels_and_explicit_engines_are_used_as_they_are(cache_state):
    cache_state(True)
    assert engine_for_log("auto", ALL, 1200) == ("auto", None)
    cache_state(False)
    assert engine_for_log("compiled", ALL, 10) == ("compiled", None)
    assert engine_for_log("numpy", ALL, 10**7) == ("numpy", None)


def test_a_sweep_counts_its_variants(cache_state):
    """A sweep of 5 variants of a 12 s log is 5 x the numpy work of one run."""
    cache_state(False)
    steps = int(COMPILE_PAYS_OFF_S / NUMPY_STEP_COST_S["laukf"]) // 5 + 1
    assert engine_for_log("auto", ("laukf",), steps, variants=5) == ("auto", None)
    assert engine_for_log("auto", ("laukf",), steps, variants=4)[0] == "numpy"


def test_a_large_ukf_batch_needs_the_lanes_kernel_cached_too(monkeypatch):
    """From LANES_MIN_BATCH variants a UKF batch may run on the lanes kernel: with the per-variant
    kernels cached and the lanes kernel not, such a batch would compile it, so it is not cached."""
    from filters.compiled import kernels, lanes
    from filters.compiled.engine import LANES_MIN_BATCH, kernels_cached

    for dispatcher in (kernels.run_kf, kernels.run_ekf, kernels.run_ukf):
        monkeypatch.setattr(dispatcher._cache._cache_file, "_load_index", lambda: {"signature": "entry"})
    monkeypatch.setattr(lanes.lane_ukf_block._cache._cache_file, "_load_index", lambda: {})
    assert kernels_cached(["laukf", "kf"], variants=LANES_MIN_BATCH - 1)
    assert kernels_cached(["kf", "laekf"], variants=64)
    assert not kernels_cached(["laukf"], variants=LANES_MIN_BATCH)


def test_an_empty_cache_says_nothing_is_cached(tmp_path):
    """numba told to cache in an empty folder (NUMBA_CACHE_DIR comes first among its cache
    locations): a fresh install's state, so the check must say False."""
    code = "from filters.compiled.engine import kernels_cached; print(kernels_cached(['kf', 'laukf']))"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


@pytest.mark.xdist_group("numba-steps")     # tests/filters/test_compiled.py: one worker compiles run_kf
def test_after_a_compiled_run_the_check_says_cached():
    from filters.compiled.engine import entry_points_for, kernels_cached
    from filters.driver import run_observer
    from filters.tuning import load_tuning
    from filters.vehicle import load_vehicle

    assert entry_points_for(["kf"]) == {"run_kf"}
    assert entry_points_for(["laukf", "fukf"]) == {"run_ukf"}
    assert entry_points_for(["laukfe"]) == {"run_ukf"}
    vehicle = load_vehicle(Path(__file__).resolve().parents[2] / "examples" / "vehicle.toml")
    t = np.arange(300) / 100.0
    ch = {"speed": np.full(300, 20.0), "steer": 0.01 * np.sin(t), "tractor_yaw_rate": 0.05 * np.sin(t),
          "tractor_lat_accel": np.sin(t)}
    run_observer("kf", vehicle, load_tuning("experiment"), t, ch, engine="compiled")
    assert kernels_cached(["kf"])
