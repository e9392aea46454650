"""Manoeuvres the built-in plant can drive: J-turn, lane change and constant-radius corner.

A :class:`Scenario` is a frozen description (speed, road friction, braking mode, path geometry,
timing). :func:`scenario_from_options` fills defaults and rejects nonsense with a
:class:`filters.errors.ConfigError`; :data:`SUITES` holds the paper's simulated manoeuvres
(Morrison & Cebon 2016, Section 4.1) and its seven field-test manoeuvres (Section 5.2, Table 1).

Geometry and timing (all paths start at the origin heading along +X; the tractor CoG is at the
origin at t = 0):

- ``j_turn``: straight approach, then a circle of ``radius_m`` entered where the vehicle is at
  ``turn_in_s`` at the initial speed (X = speed * turn_in_s).
- ``lane_change``: straight, then a lateral shift of ``width_m`` over ``length_m`` along a
  half-cosine (y = w/2 (1 - cos(pi s / L))), then straight again; it starts at X = speed * turn_in_s.
- ``corner``: a circle of ``radius_m``. With ``entry = "on_circle"`` the vehicle is already on
  it, settled in steady cornering at t = 0 (the plant runs a settling phase before t = 0 that is
  not recorded); with ``entry = "early"`` it drives a short straight and enters the circle at
  t = ``CORNER_EARLY_ENTRY_S``. ``turn_in_s`` is then only the moment braking starts.

Braking (``asd``/``sc``) starts at ``turn_in_s`` as in the paper's field tests. ``direction`` is
``"left"`` (ISO 8855 positive yaw) or ``"right"`` (the mirror image).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from filters.errors import ConfigError

KINDS: tuple[str, ...] = ("j_turn", "lane_change", "corner")
BRAKING_MODES: tuple[str, ...] = ("none", "asd", "sc")
DIRECTIONS: tuple[str, ...] = ("left", "right")
CORNER_ENTRIES: tuple[str, ...] = ("on_circle", "early")

# A corner entered "early" begins its circle this long after the start of the record, s.
CORNER_EARLY_ENTRY_S = 1.0

# Road friction the plant accepts: below 0.05 nothing can be steered, above 1.5 is not a road.
MU_RANGE = (0.05, 1.5)
SPEED_RANGE_KMH = (5.0, 130.0)

# What the plant accepts for each numeric scenario option: (lowest, highest, unit). The limits
# are the range the plant was built and checked for (a radius below 15 m is tighter than an
# articulated vehicle turns; 600 s is ten minutes of driving, about 15 minutes of computing on
# one core); beyond them a ConfigError names the option and its limits. lane_change also needs
# width_m <= length_m / 2 and every kind turn_in_s < duration_s.
LIMITS: dict[str, tuple[float, float, str]] = {
    "speed_kmh": (SPEED_RANGE_KMH[0], SPEED_RANGE_KMH[1], "km/h"),
    "mu": (MU_RANGE[0], MU_RANGE[1], ""),
    "radius_m": (15.0, 5000.0, "m"),
    "width_m": (0.001, 20.0, "m"),   # a near-zero shift: driving straight
    "length_m": (5.0, 2000.0, "m"),
    "turn_in_s": (0.0, 600.0, "s"),
    "duration_s": (0.1, 600.0, "s"),
}


@dataclass(frozen=True)
class Scenario:
    """One manoeuvre for :func:`plant.simulate.simulate`.

    speed_kmh: initial (and, without braking, held) forward speed, km/h.
    mu: road friction coefficient = the tyres' static friction mu0; the sliding friction is
        mu * (muf/mu0 of the plant's tyre), see ``plant.parameters.TyreFriction``.
    braking: "none" (speed held by a controller on the tractor rear axle), "asd" (anti-lock
        cycling) or "sc" (slip control near the peak-friction slip); starts at ``turn_in_s``.
    radius_m: circle radius (j_turn, corner), m.  width_m, length_m: lane change lateral shift and
        length, m.  turn_in_s: turn-in (path curvature starts; braking starts), s.
    duration_s: length of the record, s (braking runs stop earlier when the speed falls below 1 m/s).
    name, group: labels for reports (the paper's Table 1 rows and groups).
    direction: "left" or "right" (mirror).  entry: "on_circle" or "early" (corner only).
    """

    kind: str
    speed_kmh: float
    mu: float
    braking: str = "none"
    radius_m: float = 300.0
    width_m: float = 3.5
    length_m: float = 61.0
    turn_in_s: float = 2.0
    duration_s: float = 15.0
    name: str = ""
    group: str = ""
    direction: str = "left"
    entry: str = "on_circle"

    @property
    def speed_m_s(self) -> float:
        return self.speed_kmh / 3.6

    @property
    def side(self) -> float:
        """+1 for a left manoeuvre, -1 for its mirror image to the right."""
        return 1.0 if self.direction == "left" else -1.0

    def mirrored(self) -> "Scenario":
        """The same manoeuvre to the other side."""
        return replace(self, direction="right" if self.direction == "left" else "left")


_DEFAULTS: dict[str, dict[str, object]] = {
    "j_turn": dict(speed_kmh=88.0, mu=0.8, radius_m=300.0, turn_in_s=2.0, duration_s=15.0),
    "lane_change": dict(speed_kmh=88.0, mu=0.8, width_m=3.5, length_m=61.0, turn_in_s=2.0, duration_s=10.0),
    "corner": dict(speed_kmh=35.0, mu=0.15, radius_m=100.0, turn_in_s=2.0, duration_s=15.0),
}

_LABELS = {"j_turn": "J-turn", "lane_change": "Lane change", "corner": "Constant radius corner"}


def _number(name: str, value: object) -> float:
    if isinstance(value, bool):
        raise ConfigError(f"scenario option {name} must be a number, found {value!r}")
    try:
        number = float(value)  # accepts strings from a command line
    except (TypeError, ValueError):
        raise ConfigError(f"scenario option {name} must be a number, found {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(f"scenario option {name} must be finite, found {value!r}")
    return number


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> str:
    text = str(value).strip().lower().replace("-", "_") if name == "kind" else str(value).strip().lower()
    if text not in allowed:
        raise ConfigError(f"scenario {name} must be one of {', '.join(allowed)}, found {value!r}")
    return text


def _default_name(kind: str, mu: float) -> str:
    return f"{_LABELS[kind]} ({'low' if mu < 0.5 else 'high'} mu)"


def _default_group(braking: str) -> str:
    return {"none": "Constant speed", "asd": "ASD braking", "sc": "SC braking"}[braking]


def scenario_from_options(kind: str, **options: object) -> Scenario:
    """A validated :class:`Scenario` of ``kind`` with defaults filled in.

    Options are the :class:`Scenario` field names (``speed_kmh``, ``mu``, ``braking``, ``radius_m``,
    ``width_m``, ``length_m``, ``turn_in_s``, ``duration_s``, ``name``, ``group``, ``direction``,
    ``entry``); ``None`` means "use the default". Numbers may be given as strings. Raises
    :class:`ConfigError` naming the option on an unknown option or a value that is not physical.
    """
    kind = _choice("kind", kind, KINDS)
    known = {f.name for f in fields(Scenario)} - {"kind"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigError(f"unknown scenario option(s) {', '.join(unknown)}",
                          hint=f"known options: {', '.join(sorted(known))}")
    values: dict[str, object] = {f.name: f.default for f in fields(Scenario) if f.name != "kind"}
    values.update(_DEFAULTS[kind])
    values.update({k: v for k, v in options.items() if v is not None})

    for key in ("speed_kmh", "mu", "radius_m", "width_m", "length_m", "turn_in_s", "duration_s"):
        values[key] = _number(key, values[key])
    if options.get("turn_in_s") is None and values["turn_in_s"] >= values["duration_s"] > 0:
        values["turn_in_s"] = 0.25 * values["duration_s"]   # a short record keeps a straight lead-in
    values["braking"] = _choice("braking", values["braking"], BRAKING_MODES)
    values["direction"] = _choice("direction", values["direction"], DIRECTIONS)
    values["entry"] = _choice("entry", values["entry"], CORNER_ENTRIES)

    for key, (lo, hi, unit) in LIMITS.items():
        if not lo <= values[key] <= hi:
            unit_text = f" {unit}" if unit else ""
            hint = ("mu is the road's peak friction coefficient, e.g. 0.9 dry, 0.15 wet basalt" if key == "mu"
                    else "the range the plant is built and checked for")
            raise ConfigError(f"scenario {key} must lie in [{lo:g}, {hi:g}]{unit_text}, found {values[key]:g}",
                              hint=hint)
    if values["turn_in_s"] < 0 or values["turn_in_s"] >= values["duration_s"]:
        raise ConfigError(
            f"scenario turn_in_s must lie in [0, duration_s = {values['duration_s']:g}) s, found {values['turn_in_s']:g}")
    if kind == "lane_change" and values["width_m"] > values["length_m"] / 2:
        raise ConfigError(f"scenario width_m ({values['width_m']:g} m) is more than half length_m "
                          f"({values['length_m']:g} m): not a lane change a vehicle can follow")
    if not values["name"]:
        values["name"] = _default_name(kind, values["mu"])
    if not values["group"]:
        values["group"] = _default_group(values["braking"])
    values["name"] = str(values["name"])
    values["group"] = str(values["group"])
    return Scenario(kind=kind, **values)


def _paper_suite() -> tuple[Scenario, ...]:
    """Section 4.1: 88 km/h, J-turn R = 300 m and 3.5 x 61 m lane change, mu = 0.8 and 0.2."""
    out = []
    for mu in (0.8, 0.2):
        # at mu = 0.2 the J-turn asks for 0.203 g, at the peak of what the plant's tyres give: the
        # combination slides at the limit (tractor sideslip past 5 deg about 3 s after turn-in) and
        # jackknifes after about 9 s (docs/plant.md), so that record ends at 8 s; the mu = 0.8
        # record is long for the steady-state drift study of the paper's Section 4.3
        out.append(scenario_from_options("j_turn", speed_kmh=88.0, mu=mu, radius_m=300.0, turn_in_s=2.0,
                                         duration_s=20.0 if mu > 0.5 else 8.0,
                                         name=f"J-turn R300 (mu {mu:g})", group="Simulation"))
        out.append(scenario_from_options("lane_change", speed_kmh=88.0, mu=mu, width_m=3.5, length_m=61.0,
                                         turn_in_s=2.0, duration_s=12.0, name=f"Lane change 3.5x61 (mu {mu:g})",
                                         group="Simulation"))
    return tuple(out)


def _field_suite() -> tuple[Scenario, ...]:
    """Section 5.2 / Table 1: the seven field-test manoeuvres (wet basalt tiles, Delugrip)."""
    corner = dict(radius_m=100.0, speed_kmh=35.0, mu=0.15, name="Constant radius corner (low mu)")
    lane_low = dict(width_m=3.0, length_m=61.0, speed_kmh=40.0, mu=0.12, name="Lane change (low mu)")
    lane_high = dict(width_m=4.4, length_m=61.0, speed_kmh=88.0, mu=0.9, name="Lane change (high mu)")
    return (
        scenario_from_options("corner", braking="none", duration_s=15.0, **corner),
        scenario_from_options("lane_change", braking="none", duration_s=12.0, **lane_low),
        scenario_from_options("lane_change", braking="none", duration_s=10.0, **lane_high),
        scenario_from_options("corner", braking="asd", duration_s=15.0, **corner),
        scenario_from_options("lane_change", braking="asd", duration_s=16.0, **lane_low),
        scenario_from_options("corner", braking="sc", duration_s=15.0, **corner),
        scenario_from_options("lane_change", braking="sc", duration_s=16.0, **lane_low),
    )


SUITES: dict[str, tuple[Scenario, ...]] = {"paper": _paper_suite(), "field": _field_suite()}
