"""Every observer on every shipped layout (numpy engine), on data simulated with the observer model.

Truth: ``filters.truth.simulate_truth`` with the Fancher law at high friction (mu0 0.8) and a
lane change at 10 m/s in the tyres' linear range: its road-wheel amplitude is set per layout for a
steady-state lateral acceleration of TARGET_AY_M_S2 (0.2 g; axle slip angles stay below ~1.5 deg),
so every layout's beta1 is well above the noise floor of its estimate; sampled at 25 Hz (short and
cheap: 100 steps) with
white noise of the experiment preset's R resolved on the layout. Each vehicle's nominal cornering
stiffness is set to its Fancher linear stiffness (tyres x C1) so the kf's model is the truth's; the
shipped example files do not all agree there (their tandem axles' nominal stiffness is 0.43 x
tyres x C1), which is a property of the files, not of the observers. One simulation per layout;
its mirror image (steer -> -steer) is the negated channels, run in the same batch.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from filters.driver import run_observer, run_observer_batch
from filters.errors import ObserverUnavailable
from filters.layout import OBSERVERS
from filters.model import linear_output_matrices, linear_state_space
from filters.observers import Observer
from filters.truth import lane_change_steer, simulate_truth
from filters.tuning import load_tuning
from filters.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE_FILES = {"paper": ROOT / "examples" / "vehicle.toml",
                 **{p.stem: p for p in sorted((ROOT / "examples" / "vehicles").glob("*.toml"))}}
RATE_HZ, DURATION_S, SPEED_M_S, TARGET_AY_M_S2 = 25.0, 4.0, 10.0, 2.0
SETTLE_S = 1.0          # the estimate starts at zero with P0: judged after the first second
# Tracking: RMS beta1 error after SETTLE_S below TRACK_RMS_DEG, and the estimate's correlation with
# the truth above TRACK_CORR. Measured over two noise seeds (3, 4) x five layouts x five observers:
# RMS 0.012 to 0.167 deg (worst: the rigid truck's fukf; the kf sits at 0.06-0.08 deg on every
# layout: the noise floor of the paper's R and Q at 25 Hz), correlation 0.943 to 0.999 (the rigid
# truck, whose beta1 is the smallest, lowest). Estimating zero gives an RMS of 0.39 to 1.69 deg on
# these runs (beta1 peaks at 0.57 to 2.4 deg), and a filter with a wrong sign or a lost geometry
# term is far off, so the bound can fail.
TRACK_RMS_DEG, TRACK_CORR = 0.25, 0.9
# Mirror symmetry (steer -> -steer gives beta -> -beta): exact operations on negated inputs, so
# to rounding (measured < 1e-14 of the peak); the laukfe's eigenvalue cap decomposes P (eigh),
# whose rounding the cap carries into the state (measured up to 1e-8 of the peak).
MIRROR_REL = {"kf": 1e-12, "laekf": 1e-12, "laukf": 1e-12, "laukfe": 1e-6, "fukf": 1e-12}


def consistent(vehicle):
    """The vehicle with every axle's nominal cornering stiffness equal to its Fancher linear stiffness."""
    c1 = vehicle.tyre.lateral_stiffness
    units = tuple(replace(u, axles=tuple(replace(a, cornering_stiffness=a.tyres * c1) for a in u.axles))
                  for u in vehicle.units)
    return replace(vehicle, units=units)


def steer_amplitude(vehicle) -> float:
    """Road-wheel angle, rad, of a steady-state unit-1 lateral acceleration of TARGET_AY_M_S2."""
    A, B = linear_state_space(vehicle, SPEED_M_S)
    C, D = linear_output_matrices(vehicle, SPEED_M_S)
    gain = C[0] @ np.linalg.solve(A, -B) + D[0]          # (m/s^2)/rad, row 0: unit 1's accelerometer
    return TARGET_AY_M_S2 / abs(float(gain))


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


@pytest.fixture(scope="module", params=sorted(VEHICLE_FILES))
def case(request, tuning):
    vehicle = consistent(load_vehicle(VEHICLE_FILES[request.param]))
    t = np.arange(0.0, DURATION_S, 1.0 / RATE_HZ)
    steer = lane_change_steer(t, start_s=0.8, period_s=3.0, amplitude_rad=steer_amplitude(vehicle))
    truth = simulate_truth(vehicle, t, np.full_like(t, SPEED_M_S), steer, extra_states=(0.8, 0.8, 5.0),
                           r_variances=tuning.resolve(vehicle).r, seed=3, oversample=1)
    # the mirror image: every lateral quantity negated (speed and slips are even)
    mirror = {k: (v if k == "speed" or k.startswith("slip_") else -v) for k, v in truth.channels.items()}
    batch = {k: np.stack([truth.channels[k], mirror[k]]) for k in truth.channels}
    return request.param, vehicle, truth, batch


@pytest.mark.parametrize("name", OBSERVERS)
def test_every_observer_runs_and_tracks_on_every_layout(case, tuning, name):
    label, vehicle, truth, batch = case
    lay = vehicle.layout
    run, mirrored = run_observer_batch(name, [vehicle, vehicle], tuning, truth.time_s, batch, engine="numpy")
    assert run.state_names[:lay.nx] == lay.state_names
    assert np.isfinite(run.states).all() and np.isfinite(run.covariance_diag).all()
    assert run.diagnostics["resets"] == 0 and run.diagnostics["covariance_repairs"] == 0
    assert run.diagnostics["channels_used"] == list(lay.measurement_channels)
    beta = truth.state("beta1")
    late = truth.time_s > SETTLE_S
    rms = float(np.sqrt(np.mean((run.beta1_rad[late] - beta[late]) ** 2)))
    peak = float(np.abs(beta).max())
    corr = float(np.corrcoef(run.beta1_rad[late], beta[late])[0, 1])
    assert np.degrees(rms) < TRACK_RMS_DEG and corr > TRACK_CORR, \
        f"{label} {name}: rms {np.degrees(rms):.4f} deg, correlation {corr:.3f}, peak {np.degrees(peak):.3f} deg"
    assert np.degrees(np.sqrt(np.mean(beta[late] ** 2))) > 1.5 * TRACK_RMS_DEG     # the bound means something
    # NIS: its mean is the number of rows (chi-square mean) for a consistent filter; measured 0.25 to
    # 0.77 x nz on these runs (the paper's Q is generous for this truth, so the NIS sits below nz)
    nis = float(np.nanmean(run.nis))
    assert 0.15 * lay.nz < nis < 2.0 * lay.nz, f"{label} {name}: mean NIS {nis:.2f} for {lay.nz} rows"
    # mirror symmetry, every state of the layout: the lateral states flip sign exactly
    scale = np.abs(run.states[:, :lay.nx]).max()
    np.testing.assert_allclose(mirrored.states[:, :lay.nx], -run.states[:, :lay.nx], rtol=0,
                               atol=MIRROR_REL[name] * scale)


def test_state_counts_follow_the_layout(tuning):
    car = load_vehicle(VEHICLE_FILES["car"])
    bdouble = load_vehicle(VEHICLE_FILES["b-double"])
    assert Observer("kf", [car], tuning).state_names == ("beta1", "r1")
    obs = Observer("laukf", [bdouble], tuning)
    assert len(obs.state_names) == 12 + 4 and obs.state_names[12:] == ("dC_1f", "dC_1r", "dC_2", "dC_3")
    assert obs.R.shape == (9, 9) and obs.caps is None
    cap = Observer("laukfe", [bdouble], tuning)
    # the caps by kind: the B-trailer's group takes dC_2's
    np.testing.assert_array_equal(cap.caps, [5e8, 1e9, 1.5e9, 1.5e9])
    tandem = load_vehicle(VEHICLE_FILES["tractor-6x4-tandem"])
    ekf = Observer("laekf", [tandem], tuning)
    assert ekf.state_names[8:] == ("dC_tractor_front", "dC_tractor_rear", "dC_2")
    c0 = np.asarray(tandem.nominal_cornering_stiffness)
    group_c0 = np.array([c0[0], c0[1] + c0[2], c0[3] + c0[4]])
    np.testing.assert_allclose(ekf.dC_range[1][0], 2.0 * group_c0)        # (max_fraction - 1) C0 per group
    np.testing.assert_allclose(np.diag(ekf.q[0])[8:], group_c0 ** 2 * np.array([1 / 14, 1 / 6, 1 / 4]))


def test_planar_car_has_no_roll_rate_row_and_slips_per_axle(tuning):
    car = load_vehicle(VEHICLE_FILES["car"])
    assert car.layout.measurement_channels == ("tractor_lat_accel", "tractor_yaw_rate")
    t = np.arange(0.0, 2.0, 0.02)
    truth = simulate_truth(car, t, np.full_like(t, 15.0), lane_change_steer(t, start_s=0.5, period_s=1.5),
                           slips=np.full((t.size, 2), 0.01))
    assert set(truth.channels) >= {"slip_1f", "slip_1r"} and truth.states.shape == (t.size, 2)
    ch = dict(truth.channels, tractor_roll_rate=np.full(t.size, 5.0))     # a row the car does not have
    run = run_observer("fukf", car, tuning, t, ch, engine="numpy")
    assert run.diagnostics["channels_used"] == ["tractor_lat_accel", "tractor_yaw_rate"]
    assert set(run.diagnostics["skipped_by_channel"]) == {"tractor_lat_accel", "tractor_yaw_rate"}
    assert np.isfinite(run.states).all()


def test_fukf_without_tyre_table_is_unavailable_alone(tuning):
    car = replace(load_vehicle(VEHICLE_FILES["car"]), tyre=None)
    with pytest.raises(ObserverUnavailable) as info:
        Observer("fukf", [car], tuning)
    assert "[tyre]" in str(info.value) and "\n" not in str(info.value)
    assert info.value.exit_status == 1
    t = np.arange(0.0, 1.0, 0.02)
    ch = {"speed": np.full(t.size, 15.0), "steer": np.zeros(t.size), "tractor_yaw_rate": np.zeros(t.size)}
    assert np.isfinite(run_observer("laukf", car, tuning, t, ch, engine="numpy").states).all()
