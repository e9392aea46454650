"""The compiled kernels against the numpy reference on every vehicle layout, every observer.

Oracle: the same run with ``engine="numpy"`` (the plain reference). One compiled kernel per filter
kind serves every layout: its sizes (states, axles, measurements, adaptive groups, sigma points)
come from the arrays, so a layout compiles nothing new. The log is short and synthetic (the
engines are compared on the same input, which need not be a physically consistent one): speed,
steer and every measurement channel of the layout, slips on the driven axles in the middle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from filters.driver import run_observer, run_observer_batch
from filters.layout import OBSERVERS
from filters.tuning import load_tuning
from filters.vehicle import load_vehicle

from test_compiled import EXTRA_RTOL, VEHICLE_ATOL

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
LAYOUT_FILES = [EXAMPLES / "vehicle.toml", *sorted((EXAMPLES / "vehicles").glob("*.toml"))]
STEPS = 150          # 1.5 s at 100 Hz


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


def synthetic_log(vehicle, seed=3):
    """(t, channels): 1.5 s at 100 Hz; a speed ramp, a steer sine, per unit a yaw rate, the lateral
    acceleration u r it gives and a small roll rate (lagging by unit), noise; one dropout."""
    rng = np.random.default_rng(seed)
    t = np.arange(STEPS) * 0.01
    u = np.interp(t, [0, 1.5], [16.0, 13.0])
    d = 0.03 * np.sin(2 * np.pi * t / 1.2)
    layout = vehicle.layout
    ch = {"speed": u, "steer": d}
    kinds = dict(zip(layout.measurement_channels, layout.measurement_kinds))
    for i, unit in enumerate(layout.units):
        r = 0.12 * np.sin(2 * np.pi * (t - 0.1 * i) / 1.2)
        values = {"yaw_rate": r, "lat_accel": u * r, "roll_rate": 0.02 * np.cos(2 * np.pi * (t - 0.1 * i) / 1.2)}
        for name, kind in kinds.items():
            if name.startswith(unit.prefix + "_"):
                ch[name] = values[kind] + rng.normal(0.0, 0.003, STEPS)
    first = layout.measurement_channels[0]
    ch[first] = ch[first].copy()
    ch[first][60:70] = np.nan
    for name in layout.slip_channels:
        ch[name] = np.where((t > 0.5) & (t < 1.0), 0.04, 0.0)
    return t, ch


def _close(a, b, name, nv):
    """b (compiled) equals a (numpy) to rounding; nv vehicle states, then the law's extra states."""
    assert a.states.shape == b.states.shape and a.state_names == b.state_names
    np.testing.assert_allclose(b.states[:, :nv], a.states[:, :nv], rtol=0, atol=VEHICLE_ATOL[name])
    extra = a.states[:, nv:]
    scale = np.abs(extra).max(axis=0) if extra.size else 0.0     # a dC near 0 N/rad: its run's scale
    assert np.all(np.abs(b.states[:, nv:] - extra) <= EXTRA_RTOL[name] * (np.abs(extra) + scale) + 1e-9)
    np.testing.assert_allclose(b.covariance_diag, a.covariance_diag, rtol=1e-5 if name != "laukfe" else 1e-4,
                               atol=1e-14)
    np.testing.assert_array_equal(np.isnan(b.nis), np.isnan(a.nis))
    np.testing.assert_allclose(b.nis, a.nis, rtol=1e-4, equal_nan=True)
    np.testing.assert_array_equal(b.held, a.held)


def _observers(vehicle):
    """Every observer the vehicle file allows (no Fancher observer without a [tyre] table)."""
    return [n for n in OBSERVERS if n != "fukf" or vehicle.tyre is not None]


CASES = [(path, name) for path in LAYOUT_FILES for name in _observers(load_vehicle(path))]
# each case on the xdist worker that compiles its kernels (tests/filters/test_compiled.py)
_GROUP = {"laekf": "numba-lanes-ekf"}


@pytest.mark.parametrize("path,name", [pytest.param(p, n, marks=pytest.mark.xdist_group(_GROUP.get(n, "numba-steps")))
                                       for p, n in CASES], ids=[f"{p.stem}-{n}" for p, n in CASES])
def test_compiled_equals_numpy_on_every_layout(tuning, path, name):
    vehicle = load_vehicle(path)
    t, ch = synthetic_log(vehicle)
    a = run_observer(name, vehicle, tuning, t, ch, engine="numpy")
    b = run_observer(name, vehicle, tuning, t, ch, engine="compiled")
    assert a.diagnostics["engine"] == "numpy" and b.diagnostics["engine"].startswith("numba ")
    assert a.states.shape[1] == len(vehicle.layout.state_names) + (
        len(vehicle.adaptive_state_names) if name in ("laekf", "laukf", "laukfe") else 3 if name == "fukf" else 0)
    _close(a, b, name, vehicle.layout.nx)
    for key in ("stiffness_clamps", "friction_clamps", "covariance_repairs", "resets"):
        assert b.diagnostics[key] == a.diagnostics[key], key


def _batch_group(path: Path):
    """The worker that compiles the kernel a laukf batch on this layout runs: the lanes kernel's
    (numba-lanes-ekf) for a layout with its counts (filters.compiled.engine.fits_lanes: 8 vehicle
    states, 3 adaptive groups, 5 axles, 6 measurements), else run_ukf's (numba-steps)."""
    from filters.layout import N_AXLES, N_MEASUREMENTS, N_VEHICLE_STATES

    vehicle = load_vehicle(path)
    lay = vehicle.layout
    fits = (lay.nx, len(vehicle.adaptive_state_names), lay.nf, lay.nz) == (N_VEHICLE_STATES, 3, N_AXLES, N_MEASUREMENTS)
    return pytest.mark.xdist_group("numba-lanes-ekf" if fits else "numba-steps")


@pytest.mark.parametrize("path", [pytest.param(p, marks=_batch_group(p), id=p.stem) for p in LAYOUT_FILES])
def test_a_batch_on_every_layout_equals_the_numpy_batch(tuning, path):
    """8 laukf variants: the lanes kernel where the layout has its sizes, else variant by variant."""
    from filters.compiled.engine import CompiledSteps, fits_lanes
    from filters.observers import Observer

    vehicle = load_vehicle(path)
    t, ch = synthetic_log(vehicle)
    vehicles = [vehicle.with_changes(**{"unit1.yaw_inertia": vehicle.units[0].yaw_inertia * f})
                for f in np.linspace(0.7, 1.3, 8)]
    obs = Observer("laukf", vehicles, tuning)
    assert CompiledSteps(obs).lanes == fits_lanes(obs)
    assert fits_lanes(obs) == (_batch_group(path).args[0] == "numba-lanes-ekf")   # the grouping's rule
    a = run_observer_batch("laukf", vehicles, tuning, t, ch, engine="numpy")
    b = run_observer_batch("laukf", vehicles, tuning, t, ch, engine="compiled")
    for ra, rb in zip(a, b):
        _close(ra, rb, "laukf", vehicle.layout.nx)
