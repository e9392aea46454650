"""Reference paths of the manoeuvres and the lateral offset of a point from them.

A path lies in the road plane (X forward along the approach, Y left), starting at the origin
heading along +X. ``nearest(x, y, heading_rad)`` returns (qx, qy): the path point nearest (x, y)
(exact for lines and circles; for the half-cosine lane change, the point at the same X, which is
within 0.5 % of the normal distance for the slopes of a lane change).

A circle entered from a straight passes its entry point again after every lap, and from the
position alone a point on the last quarter of a lap cannot be told from one on the approach. The
heading (the tractor's yaw angle, unwrapped, rad) tells them apart: on the path it grows by the
angle travelled round the circle, so the lap whose angle lies nearest the heading is the one the
vehicle is on. A corner may therefore be any number of laps long.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.scenarios import CORNER_EARLY_ENTRY_S, Scenario


@dataclass(frozen=True)
class CirclePath:
    """Straight along +X up to x0, then a circle of radius R to the side (+1 left, -1 right).

    With ``full_circle=True`` the path is the circle everywhere (a vehicle already on it).
    """

    x0: float
    radius: float
    side: float
    full_circle: bool = False

    def travelled_rad(self, x: float, y: float, heading_rad: float | None = None) -> float:
        """Angle travelled round the circle from its entry point (x0, 0) to (x, y), in the turn's sense.

        Negative before the entry. Without ``heading_rad`` it lies in (-pi, pi]; with it, it is
        taken on the lap nearest ``side * heading_rad`` (the heading on the path is the angle
        travelled), so it keeps growing lap after lap.
        """
        cx, cy = self.x0, self.side * self.radius
        dx, dy = x - cx, y - cy
        sx, sy = 0.0, -cy
        ang = math.atan2(self.side * (sx * dy - sy * dx), sx * dx + sy * dy)
        if heading_rad is not None and math.isfinite(heading_rad):
            laps = round((self.side * heading_rad - ang) / (2.0 * math.pi))
            ang += 2.0 * math.pi * laps
        return ang

    def nearest(self, x: float, y: float, heading_rad: float | None = None) -> tuple[float, float]:
        cx, cy = self.x0, self.side * self.radius
        dx, dy = x - cx, y - cy
        if not self.full_circle:
            # before the entry (the quarter behind it, on the first lap only) the path is the straight
            ang = self.travelled_rad(x, y, heading_rad)
            if -0.5 * math.pi < ang <= 0.0:
                return x, 0.0
        d = math.hypot(dx, dy)
        if d < 1e-9:
            return x, y
        k = self.radius / d
        return cx + dx * k, cy + dy * k


@dataclass(frozen=True)
class LaneChangePath:
    """Straight, a half-cosine shift of width w over length L starting at x0, straight again."""

    x0: float
    width: float
    length: float
    side: float

    def lateral(self, x: float) -> float:
        s = (x - self.x0) / self.length
        if s <= 0.0:
            return 0.0
        if s >= 1.0:
            return self.side * self.width
        # y = w/2 (1 - cos(pi s))
        return self.side * 0.5 * self.width * (1.0 - math.cos(math.pi * s))

    def nearest(self, x: float, y: float, heading_rad: float | None = None) -> tuple[float, float]:
        return x, self.lateral(x)


def path_for(scenario: Scenario):
    """The reference path of a scenario; the circle/shift starts at X = speed * turn_in_s."""
    v = scenario.speed_m_s
    if scenario.kind == "lane_change":
        return LaneChangePath(v * scenario.turn_in_s, scenario.width_m, scenario.length_m, scenario.side)
    if scenario.kind == "j_turn":
        return CirclePath(v * scenario.turn_in_s, scenario.radius_m, scenario.side)
    if scenario.entry == "early":
        return CirclePath(v * CORNER_EARLY_ENTRY_S, scenario.radius_m, scenario.side)
    return CirclePath(0.0, scenario.radius_m, scenario.side, full_circle=True)
