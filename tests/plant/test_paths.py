"""Reference paths: the nearest point stays on the circle for any corner length.

The fault measured on the code before this: in a corner longer than 3/4 of a lap the nearest
point of the path wrapped onto the approach straight (the last quarter of every lap looks like
the approach from the position alone), and the driver steered off the circle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import dynamics as dyn
from plant.parameters import DEFAULT_PLANT
from plant.paths import CirclePath

RADIUS_M = 40.0
ENTRY_X_M = 25.0


def _on_circle(path: CirclePath, travelled_rad: float, radial_m: float = 0.0) -> tuple[float, float]:
    """The point ``travelled_rad`` round the circle from its entry, ``radial_m`` outside it."""
    cy = path.side * path.radius
    r = path.radius + radial_m
    return path.x0 + r * math.sin(travelled_rad), cy - path.side * r * math.cos(travelled_rad)


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_the_nearest_point_stays_on_the_circle_for_one_and_a_half_laps(side: float) -> None:
    path = CirclePath(ENTRY_X_M, RADIUS_M, side)
    for travelled in np.linspace(0.05, 3.0 * math.pi, 200):     # 1.5 laps
        for radial in (-1.5, 0.0, 1.5):                          # inside, on, outside the circle
            x, y = _on_circle(path, travelled, radial)
            qx, qy = path.nearest(x, y, side * travelled)
            assert math.hypot(qx - path.x0, qy - side * path.radius) == pytest.approx(RADIUS_M), (travelled, radial)
            assert math.hypot(qx - x, qy - y) == pytest.approx(abs(radial), abs=1e-9)
            assert path.travelled_rad(x, y, side * travelled) == pytest.approx(travelled)


def test_the_approach_is_the_straight() -> None:
    path = CirclePath(ENTRY_X_M, RADIUS_M, 1.0)
    for x in (-100.0, 0.0, ENTRY_X_M - 0.5):
        assert path.nearest(x, 0.3, 0.0) == (x, 0.0)


def test_the_driver_steers_the_same_on_every_quarter_of_the_lap(example_vehicle) -> None:
    """The driver's command is the same wherever on the circle the vehicle is (the circle is round)."""
    m = dyn.build_model(example_vehicle, DEFAULT_PLANT)
    path = CirclePath(ENTRY_X_M, RADIUS_M, 1.0)
    inp = dyn.Inputs(brake_target=np.zeros(m.n_wheels), brake_rate=np.zeros(m.n_wheels), braking=False,
                     speed_ref=10.0, path=path, mu0=0.9, muf=0.7, vf=6.0)
    commands = []
    for travelled in (0.5 * math.pi, math.pi, 1.6 * math.pi, 1.9 * math.pi, 2.5 * math.pi):
        x = np.zeros(m.n_states)
        x[dyn.S_X], x[dyn.S_Y] = _on_circle(path, travelled)
        x[dyn.S_PSI1] = travelled
        x[dyn.S_U1] = 10.0
        cmd, error, _dint, _edot = dyn.driver(m, x, inp)
        assert error > 0.0, f"at {math.degrees(travelled):.0f} deg the preview error points off the circle"
        commands.append(cmd)
    assert np.ptp(commands) < 1e-9 and commands[0] > 0.0     # the same left steer everywhere


def test_a_corner_of_one_and_a_half_laps_stays_on_the_circle(example_vehicle) -> None:
    """End to end: a 15 m J-turn driven for 1.5 laps (about 6 s of CPU; the coarsest step the plant allows)."""
    from plant.scenarios import scenario_from_options
    from plant.simulate import simulate

    radius_m, speed_kmh, turn_in_s = 15.0, 30.0, 0.5
    duration_s = turn_in_s + 1.5 * 2.0 * math.pi * radius_m / (speed_kmh / 3.6)
    scenario = scenario_from_options("j_turn", speed_kmh=speed_kmh, mu=1.0, radius_m=radius_m,
                                     turn_in_s=turn_in_s, duration_s=duration_s)
    run = simulate(scenario, example_vehicle, sensor_rate_hz=50.0, max_step_s=5e-3)
    assert run.stats["end"] == "duration"
    centre_x, centre_y = speed_kmh / 3.6 * turn_in_s, radius_m
    settled = run.time_s > 3.0
    off = np.hypot(run.truth["x_m"] - centre_x, run.truth["y_m"] - centre_y)[settled] - radius_m
    assert np.abs(off).max() < 1.0, "the tractor left the circle"
    assert math.degrees(run.truth["psi1_rad"][-1]) > 480.0             # it went on round, past 1.25 laps
