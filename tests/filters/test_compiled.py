"""The compiled kernels (filters/compiled) against the numpy reference, observer by observer.

Oracle: the same run with ``engine="numpy"``. The kernels reorder sums (fast-math reassociation),
so results agree to rounding, amplified only where a clamp or the eigenvalue cap switches; the
tolerances are a few orders above the differences measured on these runs.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from filters.driver import run_filter, run_observer, run_observer_batch
from filters.errors import UsageError
from filters.layout import OBSERVERS, State
from filters.observers import Observer
from filters.truth import simulate_truth
from filters.tuning import load_tuning

NV = 8
# Under parallel workers (tests/conftest.py) each group of kernels is compiled by one worker only:
# numba's cache is shared, but two processes that miss it at once both compile (a minute or two).
STEPS = pytest.mark.xdist_group("numba-steps")        # run_kf, run_ukf (laukf, laukfe, fukf)
LANES = pytest.mark.xdist_group("numba-lanes-ekf")    # lanes.lane_ukf_block, run_ekf
GROUP = {"kf": STEPS, "laekf": LANES, "laukf": STEPS, "laukfe": STEPS, "fukf": STEPS}
# largest |compiled - numpy| allowed on the vehicle states (rad, rad/s), per observer
VEHICLE_ATOL = {"kf": 1e-11, "laekf": 1e-10, "laukf": 1e-10, "laukfe": 1e-8, "fukf": 1e-7}
# relative tolerance on the extra states (dC in N/rad, friction); the eigenvalue cap amplifies rounding
EXTRA_RTOL = {"kf": 1e-6, "laekf": 1e-6, "laukf": 1e-6, "laukfe": 1e-3, "fukf": 1e-5}


@pytest.fixture(scope="module")
def tuning():
    return load_tuning("experiment")


@pytest.fixture(scope="module")
def braking_stop(example_vehicle, tuning):
    """Braking from 18 m/s to below min_speed and away again, steering, missing samples, slips."""
    t = np.arange(0.0, 6.0, 0.01)
    u = np.interp(t, [0, 1.0, 3.0, 3.7, 6], [18, 18, 1.0, 1.0, 12])
    d = 0.035 * np.sin(2 * np.pi * t / 3.0)
    slips = np.where(((t > 1.0) & (t < 3.0))[:, None], 0.06, 0.0) * np.ones(5)
    truth = simulate_truth(example_vehicle, t, u, d, extra_states=(0.5, 0.8, 5.0), slips=slips,
                           r_variances=tuning.r, seed=5)
    ch = {k: np.array(v, dtype=float) for k, v in truth.channels.items()}
    ch["trailer_roll_rate"][100:160] = np.nan      # a dropout of one sensor
    ch["tractor_lat_accel"][300] = np.nan          # a single missing sample
    return t, ch


def _close(a, b, name):
    atol = VEHICLE_ATOL[name]
    np.testing.assert_allclose(b.states[:, :NV], a.states[:, :NV], rtol=0, atol=atol)
    extra = a.states[:, NV:]
    scale = np.abs(extra).max(axis=0) if extra.size else 0.0     # a dC near 0 N/rad: its run's scale
    assert np.all(np.abs(b.states[:, NV:] - extra) <= EXTRA_RTOL[name] * (np.abs(extra) + scale) + 1e-9)
    np.testing.assert_allclose(b.covariance_diag, a.covariance_diag, rtol=1e-5 if name != "laukfe" else 1e-4, atol=1e-14)
    np.testing.assert_array_equal(np.isnan(b.nis), np.isnan(a.nis))
    np.testing.assert_allclose(b.nis, a.nis, rtol=1e-4, equal_nan=True)
    np.testing.assert_array_equal(b.held, a.held)


@pytest.mark.parametrize("name", [pytest.param(name, marks=GROUP[name]) for name in OBSERVERS])
def test_compiled_run_equals_the_numpy_reference(example_vehicle, tuning, braking_stop, name):
    t, ch = braking_stop
    a = run_observer(name, example_vehicle, tuning, t, ch, engine="numpy")
    b = run_observer(name, example_vehicle, tuning, t, ch, engine="compiled")
    assert a.diagnostics["engine"] == "numpy" and b.diagnostics["engine"].startswith("numba ")
    _close(a, b, name)
    for key in ("held_samples", "skipped_measurements", "steps", "covariance_repairs", "resets"):
        assert b.diagnostics[key] == a.diagnostics[key], key
    # an estimate that sits on a clamp's bound (mu_f/mu0 = 1, say) moves by rounding (1 +- 1e-16
    # after a predict); that is not counted (filters.tyres.CLAMP_COUNT_REL), so the clamp counts
    # agree exactly. An eigenvalue on its cap is capped again or not by rounding: to a few.
    for key in ("stiffness_clamps", "friction_clamps"):
        assert b.diagnostics[key] == a.diagnostics[key], key
    assert abs(b.diagnostics["eigenvalue_caps"] - a.diagnostics["eigenvalue_caps"]) <= 2 + 0.05 * a.diagnostics["eigenvalue_caps"]
    assert a.diagnostics["held_samples"] > 0 and a.diagnostics["skipped_measurements"] > 0


def _variants(vehicle, B):
    return [vehicle.with_changes(**{"trailer.yaw_inertia": vehicle.trailer.yaw_inertia * f,
                                    "tractor.mass": vehicle.tractor.mass * (1.0 + 0.05 * np.sin(3 * f))})
            for f in np.linspace(0.6, 1.4, B)]


@pytest.mark.parametrize("name,B", [pytest.param("laekf", 3, marks=LANES), pytest.param("kf", 9, marks=STEPS),
                                    pytest.param("laukf", 3, marks=STEPS), pytest.param("laukf", 17, marks=LANES),
                                    pytest.param("fukf", 16, marks=LANES), pytest.param("laukfe", 9, marks=LANES)])
def test_a_batch_equals_the_numpy_batch_member_by_member(example_vehicle, tuning, braking_stop, name, B):
    """B >= 8 UKF batches run in lanes (chunks in threads), smaller ones variant by variant; one
    row of the batch has its own speed (a log of its own) and so its own held samples."""
    t, ch = braking_stop
    rows = {k: np.tile(v, (B, 1)) for k, v in ch.items()}
    rows["speed"][1] = np.interp(t, [0, 6], [25, 3])
    rows["steer"][-1] *= -0.5
    vehicles = _variants(example_vehicle, B)
    a = run_observer_batch(name, vehicles, tuning, t, rows, engine="numpy")
    b = run_observer_batch(name, vehicles, tuning, t, rows, engine="compiled")
    for ra, rb in zip(a, b):
        _close(ra, rb, name)
    assert not np.array_equal(a[0].held, a[1].held)


@STEPS
def test_a_ukf_of_another_state_size_runs_outside_the_lanes_kernel(example_vehicle, tuning, braking_stop):
    """The lanes kernel is compiled for the UKF laws' 11 states (lanes.NX); a UKF on the linear law
    (8 states) in a batch of 8 runs in the kernels one variant at a time, to the numpy result."""
    from filters.compiled import lanes
    from filters.compiled.engine import CompiledSteps
    from filters.observers import Definition
    from filters.tyres import LinearTyres

    t, ch = braking_stop
    vehicles = _variants(example_vehicle, 8)
    linear = lambda: Observer("kf", vehicles, tuning, definition=Definition(LinearTyres, "ukf"))
    assert not CompiledSteps(linear()).lanes and CompiledSteps(Observer("laukf", vehicles, tuning)).lanes
    assert Observer("laukf", vehicles, tuning).model.n == lanes.NX != linear().model.n
    a, _ = run_filter(linear(), t, ch, engine="numpy")
    b, _ = run_filter(linear(), t, ch, engine="compiled")
    for ra, rb in zip(a, b):
        _close(ra, rb, "kf")


def test_the_lanes_compiler_marks_array_arguments_unaliased():
    """lanes.UnaliasedArrays sets numba's noalias flag: the compiled function's array pointers carry
    LLVM's noalias (the default compiler gives them none), which lets the lane loops vectorise
    without run-time overlap checks."""
    import re

    from numba import njit

    from filters.compiled.lanes import UnaliasedArrays

    def add_into(out, a):
        for i in range(a.shape[0]):
            out[i] += a[i]

    def noalias_args(fn):
        fn(np.zeros(3), np.ones(3))
        ir = next(iter(fn.inspect_llvm().values()))
        line = next(ln for ln in ir.splitlines() if ln.startswith("define") and "add_into" in ln)
        return len(re.findall(r"noalias[^,]*%arg\.", line))

    assert noalias_args(njit(pipeline_class=UnaliasedArrays)(add_into)) >= 2      # out's and a's data
    assert noalias_args(njit(add_into)) == 0


def test_sparse_rows_names_the_two_columns_of_a_row_or_dense():
    from filters.compiled.engine import sparse_rows
    from filters.compiled.lanes import DENSE

    pattern = np.array([[0, 1, 0, 1],      # two nonzeros: those two
                        [0, 0, 1, 0],      # one: it, padded with a zero column of its row
                        [0, 0, 0, 0],      # none: two zero columns
                        [1, 1, 1, 0]], dtype=bool)
    rows = sparse_rows(pattern)
    assert rows.tolist()[:2] == [[1, 3], [2, 0]] and rows[3].tolist() == [DENSE, DENSE]
    for i in range(3):
        extra = [j for j in rows[i] if not pattern[i, j]]
        assert set(np.flatnonzero(pattern[i])) <= set(rows[i]) and len(set(rows[i])) == 2
        assert all(not pattern[i, j] for j in extra)


@LANES
@pytest.mark.parametrize("name", ["laukf", "fukf"])
def test_the_lanes_two_column_sums_equal_the_full_sums(example_vehicle, tuning, braking_stop, name, monkeypatch):
    """The lanes kernel sums rows with two nonzero columns (slip angles, kinematic rates, the
    measurements) over those two; the same batch with every row summed in full agrees to rounding."""
    from filters.compiled import engine
    from filters.compiled.engine import CompiledSteps
    from filters.compiled.lanes import DENSE

    t, ch = braking_stop
    vehicles = _variants(example_vehicle, 8)
    steps = CompiledSteps(Observer(name, vehicles, tuning))
    used = [int((rows[:, 0] != DENSE).sum()) for rows in steps.pat[2]]
    assert steps.lanes and all(u > 0 for u in used), used     # L, [A0 | BG], V, W, Ac each have some
    a = run_observer_batch(name, vehicles, tuning, t, ch, engine="compiled")
    monkeypatch.setattr(engine, "sparse_rows", lambda p: np.full((p.shape[0], 2), DENSE, dtype=np.int64))
    assert (CompiledSteps(Observer(name, vehicles, tuning)).pat[2][0][:, 0] == DENSE).all()
    b = run_observer_batch(name, vehicles, tuning, t, ch, engine="compiled")
    for ra, rb in zip(a, b):
        _close(ra, rb, name)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("B", [pytest.param(1, marks=STEPS), pytest.param(16, marks=LANES)])
def test_a_step_the_kernels_cannot_take_is_run_by_the_numpy_code(example_vehicle, tuning, braking_stop, B):
    """A lateral-acceleration sample of 1e300 m/s^2 with the gate off makes the state overflow
    (an absurd steer is held by the driver now, and the gate drops such a row): the kernel stops
    before that step, the numpy code resets the variant (as it would alone), and the kernels take
    over again."""
    t, ch = braking_stop
    tuning = replace(tuning, innovation_gate=0.0)
    rows = {k: np.tile(v, (B, 1)) for k, v in ch.items()}
    glitch = B - 1                                   # in a batch: a variant of the last chunk only
    rows["tractor_lat_accel"][glitch, 120] = 1e300
    vehicles = _variants(example_vehicle, B)
    a = run_observer_batch("laukf", vehicles, tuning, t, rows, engine="numpy")
    b = run_observer_batch("laukf", vehicles, tuning, t, rows, engine="compiled")
    assert a[glitch].diagnostics["resets"] >= 1
    # the overflowing sample itself (a state of ~1e296, equal to rounding) is compared relatively
    np.testing.assert_allclose(b[glitch].states[120], a[glitch].states[120], rtol=1e-9)
    for run in (a[glitch], b[glitch]):
        run.states[120] = 0.0
    for ra, rb in zip(a, b):
        assert rb.diagnostics["resets"] == ra.diagnostics["resets"]
        _close(ra, rb, "laukf")


def _glitched(ch):
    """A yaw-rate glitch (taken at a raised variance) and a lateral acceleration whose raised
    variance would overflow (dropped): both branches of the gate (filters.kalman.gate_rows)."""
    ch = dict(ch, tractor_yaw_rate=ch["tractor_yaw_rate"].copy(), tractor_lat_accel=ch["tractor_lat_accel"].copy())
    ch["tractor_yaw_rate"][50] += 3.0
    ch["tractor_lat_accel"][70] = 1e300
    return ch


@pytest.mark.parametrize("name", [pytest.param(name, marks=GROUP[name]) for name in ("kf", "laekf", "laukf")])
def test_innovation_gate_in_the_kernels(example_vehicle, tuning, braking_stop, name):
    t, ch = braking_stop
    ch = _glitched(ch)
    gated = replace(tuning, innovation_gate=4.0)
    a = run_observer(name, example_vehicle, gated, t, ch, engine="numpy")
    b = run_observer(name, example_vehicle, gated, t, ch, engine="compiled")
    assert a.diagnostics["gated_measurements"] >= 2
    assert b.diagnostics["gated_measurements"] == a.diagnostics["gated_measurements"]
    _close(a, b, name)


@LANES
def test_innovation_gate_in_the_lanes_kernel(example_vehicle, tuning, braking_stop):
    """The UKF batch of >= 8 variants runs in lanes (lanes.py): the same gate, variant by variant."""
    t, ch = braking_stop
    ch = _glitched(ch)
    vehicles = _variants(example_vehicle, 8)
    a = run_observer_batch("laukf", vehicles, tuning, t, ch, engine="numpy")
    b = run_observer_batch("laukf", vehicles, tuning, t, ch, engine="compiled")
    for ra, rb in zip(a, b):
        assert ra.diagnostics["gated_measurements"] >= 2
        assert rb.diagnostics["gated_measurements"] == ra.diagnostics["gated_measurements"]
        _close(ra, rb, "laukf")


# each case with the worker that compiles its kernel: a laukf batch with the speed-rate terms runs
# run_ukf variant by variant (the lanes kernel has no such terms), with the q_meaning change the lanes
_OPTION_CASES = [("laukf", 1, "speed_rate_terms", STEPS), ("laukf", 1, "q_meaning", STEPS),
                 ("laukf", 8, "speed_rate_terms", STEPS), ("laukf", 8, "q_meaning", LANES),
                 ("laekf", 1, "speed_rate_terms", LANES), ("laekf", 1, "q_meaning", LANES)]
_OPTION = {"speed_rate_terms": dict(speed_rate_terms=True), "q_meaning": dict(q_meaning="per_step")}


@pytest.mark.parametrize("name,B,change", [pytest.param(n, b, _OPTION[o], marks=g, id=f"{n}-{b}-{o}")
                                           for n, b, o, g in _OPTION_CASES])
def test_tuning_options_in_the_kernels(example_vehicle, tuning, braking_stop, change, name, B):
    t, ch = braking_stop
    tun = replace(tuning, **change)
    vehicles = _variants(example_vehicle, B)
    a = run_observer_batch(name, vehicles, tun, t, ch, engine="numpy")
    b = run_observer_batch(name, vehicles, tun, t, ch, engine="compiled")
    for ra, rb in zip(a, b):
        _close(ra, rb, name)


@LANES
def test_small_angle_measurement_in_the_kernels(example_vehicle, tuning, braking_stop):
    t, ch = braking_stop
    runs = []
    for engine in ("numpy", "compiled"):
        obs = Observer("laekf", [example_vehicle], tuning)
        obs.small_angle = True
        runs.append(run_filter(obs, t, ch, engine=engine)[0][0])
    _close(runs[0], runs[1], "laekf")
    normal = run_observer("laekf", example_vehicle, tuning, t, ch, engine="numpy")
    assert np.abs(normal.states[:, State.PHI1] - runs[0].states[:, State.PHI1]).max() > 0


def test_engine_choice_errors(example_vehicle, tuning, braking_stop):
    t, ch = braking_stop
    with pytest.raises(UsageError, match="unknown engine"):
        run_observer("kf", example_vehicle, tuning, t, ch, engine="fast")
    obs = Observer("kf", [example_vehicle], tuning)
    with pytest.raises(UsageError, match="full covariance"):
        run_filter(obs, t, ch, engine="compiled", full_covariance=True)
    # "auto" with the full covariance quietly runs the numpy code
    runs, P = run_filter(obs, t, ch, engine="auto", full_covariance=True)
    assert runs[0].diagnostics["engine"] == "numpy" and P.shape == (1, t.size, 8, 8)


@STEPS
def test_a_failing_kernel_costs_nothing_but_speed(example_vehicle, tuning, braking_stop, monkeypatch):
    """A fault inside the kernels (simulated here) leaves the state as before the call; the numpy
    code finishes the log and the diagnostics say so."""
    from filters.compiled import engine

    t, ch = braking_stop
    calls = []
    real_run = engine.CompiledSteps.run

    def failing_run(self, k0, k1, x, P):
        calls.append(k0)
        if len(calls) == 2:
            raise FloatingPointError("simulated kernel fault")
        return real_run(self, k0, k1, x, P)

    monkeypatch.setattr(engine.CompiledSteps, "run", failing_run)
    b = run_observer("laukf", example_vehicle, tuning, t, ch, engine="compiled")
    monkeypatch.undo()
    a = run_observer("laukf", example_vehicle, tuning, t, ch, engine="numpy")
    assert len(calls) == 2
    assert "kernels failed (FloatingPointError: simulated kernel fault)" in b.diagnostics["engine"]
    assert f"numpy from step {calls[1]}" in b.diagnostics["engine"]
    _close(a, b, "laukf")


@pytest.mark.parametrize("name", [pytest.param("laukf", marks=STEPS), pytest.param("laekf", marks=LANES)])
def test_the_speed_rate_terms_compile_nothing_more(example_vehicle, tuning, braking_stop, name):
    """The speed-rate terms are data, not a kernel type: their rate array was np.broadcast_to's
    read-only view, which numba types apart, so a run with them compiled every kernel again."""
    from numba.core import event

    t, ch = braking_stop
    t, ch = t[:400], {k: v[:400] for k, v in ch.items()}
    run_observer(name, example_vehicle, tuning, t, ch, engine="compiled")
    with event.install_recorder("numba:compile") as recorder:
        run = run_observer(name, example_vehicle, replace(tuning, speed_rate_terms=True), t, ch, engine="compiled")
    assert run.diagnostics["engine"].startswith("numba ")
    assert recorder.buffer == []


@pytest.mark.parametrize("name,B", [pytest.param("kf", 1, marks=STEPS), pytest.param("laekf", 1, marks=LANES),
                                    pytest.param("fukf", 1, marks=STEPS), pytest.param("laukf", 3, marks=STEPS),
                                    pytest.param("laukf", 16, marks=LANES)])
def test_a_second_run_compiles_nothing(example_vehicle, tuning, braking_stop, name, B):
    """Once built, the kernels are called, not recompiled: a dispatch that re-entered numba's
    compiler on every call (as numba.literally in an entry point does) cost 60 us per step."""
    from numba.core import event

    t, ch = braking_stop
    vehicles = _variants(example_vehicle, B)
    run_observer_batch(name, vehicles, tuning, t, ch, engine="compiled")
    with event.install_recorder("numba:compile") as recorder:
        run_observer_batch(name, vehicles, tuning, t[:400], {k: v[:400] for k, v in ch.items()}, engine="compiled")
    assert recorder.buffer == []


@LANES
def test_the_lanes_sine_is_libm_to_rounding_at_every_angle():
    """lanes.py adds g sin(phi) by a polynomial below 0.6 rad and by libm's sin beyond it."""
    from filters.compiled.lanes import SIN_POLY_MAX, lane_add_sin, sin_poly

    phi = np.linspace(-SIN_POLY_MAX, SIN_POLY_MAX, 20001)
    poly = np.array([sin_poly(v) for v in phi])
    assert np.max(np.abs(poly - np.sin(phi)) / np.maximum(np.abs(np.sin(phi)), 1e-300)) < 5e-16
    v = np.array([[-3.0, -0.7, -0.2, 0.0], [0.1, 0.59, 0.61, 2.5]])
    out = np.full_like(v, 0.25)
    lane_add_sin(v, 9.81, out)
    np.testing.assert_allclose(out, 0.25 + 9.81 * np.sin(v), rtol=1e-15, atol=1e-15)


def _covariance(rng, small, large):
    """An 11-state covariance: vehicle variances ~small, three stiffness variances ~large, correlated."""
    A = rng.normal(size=(11, 11))
    scale = np.array([small] * 8 + [large] * 3) ** 0.5
    return (A @ A.T + 11 * np.eye(11)) * np.outer(scale, scale)


@STEPS
@pytest.mark.parametrize("small,large,separates", [(1e-4, 1e9, True), (1.0, 1.0, False)])
def test_the_kernels_eigenvalue_cap_equals_the_reference_cap(small, large, separates):
    """kernels.cap_eigen finds the capped states' eigenpairs by subspace iteration where they
    separate from the rest (the usual case: N^2/rad^2 against rad^2), else by LAPACK; either way
    the capped P is filters.observers.cap_eigenvalues' to rounding."""
    from filters.compiled.kernels import cap_eigen, capped_states, top_eigenpairs
    from filters.observers import cap_eigenvalues

    rng = np.random.default_rng(7)
    states = np.array([8, 9, 10])
    for trial in range(20):
        P = _covariance(rng, small, large)
        w_ref = np.linalg.eigvalsh(P)
        caps = np.sort(w_ref)[-3:] * rng.uniform(0.5, 1.2, 3)      # some above, some below
        cap_of_state = np.full(11, np.inf)
        cap_of_state[states] = caps
        cols = capped_states(cap_of_state)
        w, V = np.empty(3), np.empty((11, 3))
        assert top_eigenpairs(P, cols, w, V) == separates
        if separates:
            np.testing.assert_allclose(np.sort(w), np.sort(w_ref)[-3:], rtol=1e-12)
        P_ref, capped_ref = cap_eigenvalues(P[None], states, caps)
        Pk = P.copy()
        capped = cap_eigen(Pk, cap_of_state, cols, np.empty(11), np.empty((11, 11)))
        assert capped == capped_ref[0]
        np.testing.assert_allclose(Pk, P_ref[0], rtol=1e-9, atol=1e-12 * np.abs(P).max())
