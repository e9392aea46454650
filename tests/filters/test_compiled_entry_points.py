"""Which compiled kernels a run binds (filters/compiled/kernels.py ENTRY_POINTS, engine.py).

A run compiles, or loads from numba's cache, only the entry points of its observers: one per
filter kind, each holding only its own filter's code (the UKF's has the eigenvalue cap, switched
at run time). The numerical
equality of every entry point to the numpy reference is tests/filters/test_compiled.py's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from filters.layout import OBSERVERS
from filters.observers import Definition, Observer
from filters.tuning import load_tuning
from filters.tyres import FancherTyres, LinearTyres

pytest.importorskip("numba")

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


def test_each_observer_has_an_entry_point_of_its_own(example_vehicle, tuning):
    from filters.compiled import kernels
    from filters.compiled.engine import entry_point_name, supports

    names = {obs: entry_point_name(Observer(obs, [example_vehicle], tuning)) for obs in OBSERVERS}
    assert len(set(names.values())) == 3, names      # laukf, laukfe and fukf share the UKF
    assert names["laukfe"] == names["laukf"] == names["fukf"] == "run_ukf" and names["kf"] == "run_kf"
    assert set(kernels.ENTRY_POINTS.values()) <= set(dir(kernels))
    # a combination without an entry point runs in numpy: the EKF has no Fancher-law Jacobian
    assert not supports(Observer("fukf", [example_vehicle], tuning, definition=Definition(FancherTyres, "ekf")))
    assert supports(Observer("kf", [example_vehicle], tuning, definition=Definition(LinearTyres, "ukf")))


PROBE = """
import json, sys
import numpy as np
from filters.driver import run_observer
from filters.truth import simulate_truth
from filters.tuning import load_tuning
from filters.vehicle import load_vehicle
from filters.compiled import kernels

vehicle = load_vehicle(sys.argv[1])
tuning = load_tuning("experiment")
t = np.arange(0.0, 0.5, 0.01)
truth = simulate_truth(vehicle, t, np.full(t.size, 15.0), 0.02 * np.sin(t), extra_states=(0.5, 0.8, 5.0),
                       r_variances=tuning.r, seed=1)
for name in sys.argv[2:]:
    run = run_observer(name, vehicle, tuning, t, truth.channels, engine="compiled")
    assert run.diagnostics["engine"].startswith("numba"), run.diagnostics["engine"]
bound = sorted({e for e in kernels.ENTRY_POINTS.values() if getattr(kernels, e).signatures})
print(json.dumps({"bound": bound, "lanes_imported": "filters.compiled.lanes" in sys.modules}))
"""


@pytest.mark.xdist_group("numba-steps")     # tests/filters/test_compiled.py: one worker compiles these
def test_a_single_log_run_binds_only_the_entry_points_of_its_observers():
    """In a fresh process (numba's cache as the suite leaves it: loaded, or compiled if absent):
    kf and laukf on one log bind run_kf and run_ukf and nothing else; the lanes
    kernel (batches of UKF variants) is not even imported."""
    # the filters package this test process imported (the installed wheel under CI): its kernels'
    # cache is the one the suite's compiled tests filled (the source tree's would be compiled anew)
    import filters

    here = str(Path(filters.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=here + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", PROBE, str(REPO / "examples" / "vehicle.toml"), "kf", "laukf"],
                          capture_output=True, text=True, env=env, cwd=REPO, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result == {"bound": ["run_kf", "run_ukf"], "lanes_imported": False}
