"""Observer tuning (Q, R, initial state and covariance) from the shipped presets or a user TOML file.

``load_tuning("experiment" | "simulation" | path)``. The presets live in ``filters/tuning.toml``
(paper Appendix 2; the file's header says what Q means and where our own choices are). A user file
has the layout of one preset at its top level. Errors are :class:`ConfigError` naming the file and
the key.

Any layout: tuning by kind (docs/observers.md, "Tuning on any layout"). The presets are written for
the paper's tractor-semitrailer (states phi1 ... r2, channels tractor_* and trailer_*, groups dC_1f,
dC_1r, dC_2). :meth:`Tuning.resolve` (the one place the rule lives) gives the vectors of any
vehicle's layout, each state, channel and group from the entry of its own name where the file gives
one, else from the entry of its kind:

* states: unit 1's phi, phi_dot, beta, r from phi1, phi1_dot, beta1, r1; units 2 and 3 from phi2,
  phi2_dot, beta2, r2;
* R: unit 1's channels from tractor_*, units 2 and 3 from trailer_* (an "auto" entry carries over);
* dC (q, p0 per nominal squared, eigenvalue caps): the group holding unit 1's steered axle(s) from
  dC_1f, unit 1's other groups from dC_1r, groups of later units from dC_2.

A user file must give the paper's entries (they are every layout's defaults) and may add the
layout's own names (beta3, trailer2_yaw_rate, dC_tractor_rear), which win. A name that is not a
state, channel or group name at all is a ConfigError at load; one that the vehicle does not have
(beta3 on a car) is a ConfigError at :meth:`Tuning.resolve`, both naming the file and the key.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from filters.errors import ConfigError, UsageError
from filters.toml_text import toml_from_bytes
from filters.layout import MEASUREMENT_CHANNELS, OBSERVERS, SENSOR_KINDS, STATE_NAMES, UNIT_CHANNEL_PREFIXES
from filters.tyres import ADAPTIVE_STATES, FRICTION_STATES

PRESETS = ("experiment", "simulation")
Q_MEANINGS = ("spectral_density", "per_step")

# Names a tuning file may give beyond the paper vehicle's: any layout's states, channels, groups.
STATE_NAME_PATTERN = re.compile(r"phi[1-3](?:_dot)?|beta[1-3]|r[1-3]")
GROUP_NAME_PATTERN = re.compile(r"dC_[0-9a-z_]+")
ALL_MEASUREMENT_CHANNELS: tuple[str, ...] = tuple(f"{p}_{k}" for p in UNIT_CHANNEL_PREFIXES for k in SENSOR_KINDS)
# The kind rule (module docstring): the preset entry a state kind of unit 1 / of units 2-3 takes.
KIND_SOURCE: dict[str, tuple[str, str]] = {"phi": ("phi1", "phi2"), "phi_dot": ("phi1_dot", "phi2_dot"),
                                           "beta": ("beta1", "beta2"), "r": ("r1", "r2")}
CHANNEL_KIND_SOURCE: tuple[str, str] = ("tractor", "trailer")      # prefix of unit 1's / units 2-3's
GROUP_KIND_SOURCE: dict[str, str] = {"steered": "dC_1f", "unit1": "dC_1r", "later": "dC_2"}

# Extra states of each observer on the PAPER vehicle (after its 8 vehicle states). On any layout the
# adaptive observers' names are the vehicle's (vehicle.adaptive_state_names; ObserverRun.state_names
# after the layout's states); see :func:`observer_extra_states`.
OBSERVER_EXTRA_STATES: dict[str, tuple[str, ...]] = {
    "kf": (),
    "laekf": ADAPTIVE_STATES,
    "laukf": ADAPTIVE_STATES,
    "laukfe": ADAPTIVE_STATES,
    "fukf": FRICTION_STATES,
}


def observer_extra_states(name: str, vehicle) -> tuple[str, ...]:
    """Names of observer ``name``'s extra states on ``vehicle`` (dC_<group> per adaptive group of
    the vehicle for laekf/laukf/laukfe, mu0, mu_ratio, vf for the fukf, none for the kf)."""
    if OBSERVER_EXTRA_STATES[name] == ADAPTIVE_STATES:
        return tuple(vehicle.adaptive_state_names)
    return OBSERVER_EXTRA_STATES[name]


@dataclass(frozen=True)
class ObserverNoise:
    """One observer's noise and start, the fields a file's table and its resolution share.

    q, p0: vehicle-state entries in SI units squared, then the law's extra states other than dC
    (the fukf's mu0, mu_ratio, vf, in their units squared); q_dC, p0_dC: per adaptive group,
    multiples of the group's nominal stiffness squared (N^2 per (N/rad)^2). x0_extra: start of the
    extra states (dC: 0; friction: paper Section 4.1). eigenvalue_cap: N^2 per dC state (laukfe),
    else empty. clamp: friction clamps (fukf). stiffness_range: total C / C0 kept within (ours,
    not the paper's).
    """

    q: tuple[float, ...]
    p0: tuple[float, ...]
    q_dC: tuple[float, ...] = ()
    p0_dC: tuple[float, ...] = ()
    x0_extra: tuple[float, ...] = ()
    eigenvalue_cap: tuple[float, ...] = ()
    clamp: Mapping[str, float] = field(default_factory=dict)
    stiffness_range: tuple[float, float] = (0.02, 3.0)


@dataclass(frozen=True)
class ObserverTuning(ObserverNoise):
    """One observer's table as a tuning file gives it. The vectors are in the PAPER vehicle's
    names and order (STATE_NAMES, ADAPTIVE_STATES): the kind defaults of :meth:`Tuning.resolve`.
    named: entries a user file gave under a layout's own names, per table ("q", "p0", "q_dC",
    "p0_dC", "eigenvalue_cap") -> {name: value}; they win in :meth:`Tuning.resolve`.
    """

    named: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class ResolvedObserverTuning(ObserverNoise):
    """One observer's tuning on one layout (:meth:`Tuning.resolve`): q, p0 in the layout's state
    order, q_dC, p0_dC and eigenvalue_cap in the vehicle's adaptive-group order."""


@dataclass(frozen=True)
class Tuning:
    name: str
    source: str
    description: str
    q_meaning: str                      # "spectral_density" (Q_d = Q dt) or "per_step"
    r: tuple[float, ...]                # measurement variances in Measurement order
    sigma_alpha: float
    sigma_beta: float
    sigma_kappa: float
    observers: Mapping[str, ObserverTuning]
    speed_rate_terms: bool = False      # add u' beta to a_i (ours; the paper's model has constant speed)
    innovation_gate: float = 0.0        # > 0: rows beyond this many sigma get a raised variance (ours,
                                        # filters.kalman.gate_rows; on in the presets); 0 = off
    r_auto: tuple[str, ...] = ()        # measurement channels whose R is estimated per log (R = "auto",
                                        # filters/noise.py); ``r`` holds their fallback (paper) values
    r_named: Mapping[str, float] = field(default_factory=dict)   # R of channels beyond the paper's six
                                        # (trailer2_*), by name; they win in :meth:`resolve`
    calibrated_for: tuple[str, ...] = ()  # observers whose Q a ``calibrate`` fitted (its tuning.toml
                                        # says so: ``calibrated_for``); () = not a calibration's file
    calibrated_vehicle_sha256: str = ""  # SHA-256 of the vehicle.toml that calibrate wrote beside this
                                        # file (R and Q were fitted with it); "" = not recorded

    def for_observer(self, name: str) -> ObserverTuning:
        if name not in self.observers:
            raise ConfigError(f"tuning {self.name!r} has no [{name}] table", path=self.source if self.source != "<preset>" else None,
                              hint=f"add [{name}] to the tuning file, or run --observers {','.join(self.observers)}")
        return self.observers[name]

    def discrete_q(self, q: np.ndarray, dt: float | np.ndarray) -> np.ndarray:
        """Q added per step: Q dt for a spectral density, Q itself per step."""
        return q * dt if self.q_meaning == "spectral_density" else q

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["observers"] = {k: {kk: (dict(vv) if isinstance(vv, Mapping) else list(vv)) for kk, vv in asdict(v).items()}
                          for k, v in self.observers.items()}
        return d

    def resolve(self, vehicle) -> "ResolvedTuning":
        """This tuning on ``vehicle``'s layout: q, p0, R and the dC entries as vectors in the layout's
        order, by the kind rule of the module docstring (the one place it is applied)."""
        return _resolve(self, vehicle)


def _group_kind(vehicle, g: int) -> str:
    """"steered" (holds a steered axle of unit 1), "unit1" (unit 1's other groups) or "later"."""
    axles = [k for k, gg in enumerate(vehicle.axle_group) if gg == g]
    if any(vehicle.axle_unit[k] == 0 and vehicle.axles[k].steer_ratio != 0.0 for k in axles):
        return "steered"
    return "unit1" if vehicle.axle_unit[axles[0]] == 0 else "later"


@dataclass(frozen=True)
class ResolvedTuning:
    """A :class:`Tuning` resolved on one vehicle layout (``Tuning.resolve``). ``r`` (nz,) in
    ``measurement_channels`` order, ``r_auto`` the layout's channels estimated per log (R = "auto");
    ``sources`` says which file entry each state, channel and group took ("beta3" -> "beta2")."""

    name: str
    source: str
    description: str
    q_meaning: str
    r: tuple[float, ...]
    sigma_alpha: float
    sigma_beta: float
    sigma_kappa: float
    observers: Mapping[str, ResolvedObserverTuning]
    state_names: tuple[str, ...]
    measurement_channels: tuple[str, ...]
    group_names: tuple[str, ...]
    sources: Mapping[str, str] = field(default_factory=dict)
    speed_rate_terms: bool = False
    innovation_gate: float = 0.0
    r_auto: tuple[str, ...] = ()

    for_observer = Tuning.for_observer
    discrete_q = Tuning.discrete_q
    to_dict = Tuning.to_dict

    def resolve(self, vehicle) -> "ResolvedTuning":
        """Itself, if it was resolved for ``vehicle``'s layout (a UsageError otherwise)."""
        lay = vehicle.layout
        if (lay.state_names, lay.measurement_channels, tuple(vehicle.adaptive_state_names)) != \
                (self.state_names, self.measurement_channels, self.group_names):
            raise UsageError(f"tuning {self.name!r} was resolved for another vehicle layout "
                             f"(states {', '.join(self.state_names)}), not for {vehicle.layout_name}",
                             hint="resolve the Tuning on this vehicle (Tuning.resolve)")
        return self


def _resolve(t: Tuning, vehicle) -> ResolvedTuning:
    lay = vehicle.layout
    groups = tuple(vehicle.adaptive_state_names)
    where = t.source if t.source != "<preset>" else None
    sources: dict[str, str] = {}

    def check_named(named: Mapping[str, Any], known: tuple[str, ...], key: str, what: str) -> None:
        for extra in named:
            if extra not in known:
                raise ConfigError(f"{key}.{extra} names no {what} of the vehicle ({vehicle.layout_name}: "
                                  f"{', '.join(known)})", path=where,
                                  hint=f"remove {extra} or use this vehicle's names")

    state_src = []
    for name, kind, unit in zip(lay.state_names, lay.state_kinds, lay.state_unit):
        state_src.append(name if name in STATE_NAMES else KIND_SOURCE[kind][0 if unit == 0 else 1])
    group_src = [g if g in ADAPTIVE_STATES else GROUP_KIND_SOURCE[_group_kind(vehicle, i)]
                 for i, g in enumerate(groups)]

    def states(vec: tuple[float, ...], named: Mapping[str, float]) -> tuple[float, ...]:
        return tuple(float(named[n]) if n in named else vec[STATE_NAMES.index(s)]
                     for n, s in zip(lay.state_names, state_src))

    def dC(vec: tuple[float, ...], named: Mapping[str, float]) -> tuple[float, ...]:
        return tuple(float(named[g]) if g in named else vec[ADAPTIVE_STATES.index(s)] for g, s in zip(groups, group_src))

    observers = {}
    for obs, ot in t.observers.items():
        named = {k: dict(v) for k, v in ot.named.items()}
        for table in ("q", "p0"):
            check_named(named.get(table, {}), lay.state_names, f"{obs}.{table}", "state")
        for table in ("q_dC", "p0_dC", "eigenvalue_cap"):
            check_named(named.get(table, {}), groups, f"{obs}.{table}", "adaptive group")
        nv = len(STATE_NAMES)
        adaptive = bool(ot.q_dC)
        observers[obs] = ResolvedObserverTuning(
            q=states(ot.q[:nv], named.get("q", {})) + tuple(ot.q[nv:]),
            p0=states(ot.p0[:nv], named.get("p0", {})) + tuple(ot.p0[nv:]),
            q_dC=dC(ot.q_dC, named.get("q_dC", {})) if adaptive else (),
            p0_dC=dC(ot.p0_dC, named.get("p0_dC", {})) if adaptive else (),
            x0_extra=(0.0,) * len(groups) if adaptive else tuple(ot.x0_extra),
            eigenvalue_cap=dC(ot.eigenvalue_cap, named.get("eigenvalue_cap", {})) if ot.eigenvalue_cap else (),
            clamp=dict(ot.clamp), stiffness_range=tuple(ot.stiffness_range))
        for n, s in zip(lay.state_names, state_src):
            sources.setdefault(n, s)
        if adaptive:
            for g, s in zip(groups, group_src):
                sources.setdefault(g, s)
    # R: the channel's own entry, else its kind's (unit 1 tractor_*, units 2-3 trailer_*)
    check_named(t.r_named, lay.measurement_channels, "R", "measurement channel")
    given = dict(zip(MEASUREMENT_CHANNELS, t.r)) | dict(t.r_named)
    r, auto = [], []
    for name, kind, unit in zip(lay.measurement_channels, lay.measurement_kinds, lay.measurement_unit):
        src = name if name in given else f"{CHANNEL_KIND_SOURCE[0 if unit == 0 else 1]}_{kind}"
        r.append(float(given[src]))
        if src in t.r_auto:
            auto.append(name)
        sources[name] = src
    return ResolvedTuning(
        name=t.name, source=t.source, description=t.description, q_meaning=t.q_meaning, r=tuple(r),
        sigma_alpha=t.sigma_alpha, sigma_beta=t.sigma_beta, sigma_kappa=t.sigma_kappa, observers=observers,
        state_names=lay.state_names, measurement_channels=lay.measurement_channels, group_names=groups,
        sources=sources, speed_rate_terms=t.speed_rate_terms, innovation_gate=t.innovation_gate,
        r_auto=tuple(auto))


def _number(value: Any, key: str, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(f"{key} must be a finite number, found {value!r}", path=path, hint=_number_hint(value, key))
    return float(value)


def _number_hint(value: Any, key: str) -> str | None:
    """What to write for a string where a number belongs: the number without quotes, or "auto"
    (lower case, the one spelling) for an R entry spelt "Auto" or "automatic"."""
    if not isinstance(value, str):
        return None
    text = value.strip()
    if key.split(".")[-2:-1] == ["R"] and text.lower().startswith("auto"):
        return f'write {key.rsplit(".", 1)[-1]} = "{AUTO}" (lower case) to estimate it from each log'
    try:
        float(text)
    except ValueError:
        return None
    return f"write {key.rsplit('.', 1)[-1]} = {text} without quotes"


def _named_vector(table: Any, names: tuple[str, ...], key: str, path: str, *, positive: bool = True,
                  extra=None) -> tuple[float, ...] | tuple[tuple[float, ...], dict[str, float]]:
    """The entries ``names`` of ``table`` in that order. With ``extra`` (a compiled pattern or a
    collection of names: a layout's own names) also returns {extra name: value} of the others."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{key} must be a table of {', '.join(names)}", path=path)

    def allowed(n: str) -> bool:
        if extra is None:
            return False
        return bool(extra.fullmatch(n)) if hasattr(extra, "fullmatch") else n in extra
    unknown = sorted(n for n in set(table) - set(names) if not allowed(n))
    missing = [n for n in names if n not in table]
    if unknown or missing:
        raise ConfigError(
            f"{key} must name {'exactly ' if extra is None else ''}{', '.join(names)}"
            + ("" if extra is None else " (and may add a layout's own names)") + "; "
            + (f"unknown {', '.join(unknown)}" if unknown else "") + ("; " if unknown and missing else "")
            + (f"missing {', '.join(missing)}" if missing else ""), path=path)
    out, more = [], {}
    for n in list(names) + sorted(set(table) - set(names)):
        v = _number(table[n], f"{key}.{n}", path)
        if positive and v < 0:
            raise ConfigError(f"{key}.{n} must be >= 0 (a variance), found {v}", path=path)
        if n in names:
            out.append(v)
        else:
            more[n] = v
    return tuple(out) if extra is None else (tuple(out), more)


def _observer(name: str, table: Any, prefix: str, path: str) -> ObserverTuning:
    key = f"{prefix}{name}"
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{key}] must be a table", path=path)
    extra = OBSERVER_EXTRA_STATES[name]
    adaptive = extra == ADAPTIVE_STATES
    names = STATE_NAMES + (() if adaptive else extra)
    allowed = {"q", "p0"} | ({"q_dC_per_nominal_squared", "p0_dC_per_nominal_squared", "stiffness_range"} if adaptive else set())
    if name == "laukfe":
        allowed |= {"eigenvalue_cap"}
    if name == "fukf":
        allowed |= {"x0", "clamp"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"[{key}] has unknown key(s) {', '.join(unknown)}", path=path, hint=f"known: {', '.join(sorted(allowed))}")
    for req in sorted(allowed - {"clamp", "stiffness_range"}):
        if req not in table:
            raise ConfigError(f"[{key}] is missing {req}", path=path, hint="see filters/tuning.toml for the layout")
    named: dict[str, dict[str, float]] = {}

    def vector(entry: str, vec_names, pattern, slot: str):
        values, more = _named_vector(table[entry], vec_names, f"{key}.{entry}", path, extra=pattern)
        if more:
            named[slot] = more
        return values
    kw: dict[str, Any] = dict(q=vector("q", names, STATE_NAME_PATTERN, "q"),
                              p0=vector("p0", names, STATE_NAME_PATTERN, "p0"))
    if adaptive:
        kw["q_dC"] = vector("q_dC_per_nominal_squared", extra, GROUP_NAME_PATTERN, "q_dC")
        kw["p0_dC"] = vector("p0_dC_per_nominal_squared", extra, GROUP_NAME_PATTERN, "p0_dC")
        kw["x0_extra"] = (0.0,) * len(extra)
        if "stiffness_range" in table:
            rng = table["stiffness_range"]
            if not isinstance(rng, Mapping) or set(rng) != {"min_fraction", "max_fraction"}:
                raise ConfigError(f"{key}.stiffness_range takes min_fraction and max_fraction", path=path)
            lo = _number(rng["min_fraction"], f"{key}.stiffness_range.min_fraction", path)
            hi = _number(rng["max_fraction"], f"{key}.stiffness_range.max_fraction", path)
            if not 0.0 <= lo < 1.0 < hi:
                raise ConfigError(f"{key}.stiffness_range must have 0 <= min_fraction < 1 < max_fraction, found {lo}, {hi}",
                                  path=path)
            kw["stiffness_range"] = (lo, hi)
    if name == "laukfe":
        cap = vector("eigenvalue_cap", extra, GROUP_NAME_PATTERN, "eigenvalue_cap")
        if min(cap + tuple(named.get("eigenvalue_cap", {}).values())) <= 0:
            raise ConfigError(f"{key}.eigenvalue_cap entries must be > 0 N^2", path=path)
        kw["eigenvalue_cap"] = cap
    if name == "fukf":
        kw["x0_extra"] = _named_vector(table["x0"], extra, f"{key}.x0", path)
        clamp = dict(mu0_min=0.01, mu_ratio_min=0.2, mu_ratio_max=1.0)
        if "clamp" in table:
            given = table["clamp"]
            if not isinstance(given, Mapping) or set(given) - set(clamp):
                raise ConfigError(f"{key}.clamp takes {', '.join(clamp)}", path=path)
            clamp.update({k: _number(v, f"{key}.clamp.{k}", path) for k, v in given.items()})
        kw["clamp"] = clamp
    return ObserverTuning(**kw, named=named)


AUTO = "auto"


def _measurement_noise(value: Any, prefix: str, source: str):
    """(R variances of the paper's six channels, channels estimated per log, {other channel: R}) from
    ``R = "auto"``, or an [R] table of variances in which any entry may be "auto". An auto entry's
    variance is the experiment preset's (the paper's Appendix 2; a trailer2_* entry the trailer_*
    one), used where a log cannot give an estimate. The table may add any layout's channels
    (trailer2_yaw_rate); the others follow by kind (:meth:`Tuning.resolve`)."""
    if value == AUTO:
        value = {name: AUTO for name in MEASUREMENT_CHANNELS}
    if isinstance(value, Mapping) and any(v == AUTO for v in value.values()):
        fallback = dict(zip(MEASUREMENT_CHANNELS, load_tuning("experiment").r))
        auto = tuple(name for name in ALL_MEASUREMENT_CHANNELS if value.get(name) == AUTO)
        value = {name: (fallback[name.replace("trailer2_", "trailer_")] if v == AUTO and name in ALL_MEASUREMENT_CHANNELS
                        else v) for name, v in value.items()}
    else:
        auto = ()
        if isinstance(value, str):
            raise ConfigError(f'{prefix}R must be "auto" or a table of variances, found {value!r}', path=source,
                              hint='write R = "auto" to estimate the sensor noise from each log')
    r, more = _named_vector(value, MEASUREMENT_CHANNELS, f"{prefix}R", path=source, extra=ALL_MEASUREMENT_CHANNELS)
    for name, v in list(zip(MEASUREMENT_CHANNELS, r)) + list(more.items()):
        if v <= 0:
            raise ConfigError(f"{prefix}R.{name} must be > 0 (a measurement variance), found {v:g}", path=source,
                              hint=f'write the sensor\'s noise variance in SI units squared, or {name} = "{AUTO}"')
    return r, auto, more


# A rate channel's R above this, (rad/s)^2, is a noise of more than 3 deg/s standard deviation: no
# vehicle gyro is that noisy (the paper's are 0.2-1.2 deg/s), a value in (deg/s)^2 usually is.
RATE_R_DEG2_SUSPECT = math.radians(3.0) ** 2


def r_unit_warnings(tuning: "Tuning") -> list[str]:
    """Warnings for R entries of rate channels (yaw, roll) so large that they look written in
    (deg/s)^2 rather than (rad/s)^2; "auto" entries are not the user's numbers and are skipped."""
    out = []
    for name, v in list(zip(MEASUREMENT_CHANNELS, tuning.r)) + list(tuning.r_named.items()):
        if name in tuning.r_auto or not name.endswith("_rate") or v <= RATE_R_DEG2_SUSPECT:
            continue
        out.append(f"{tuning.source}: R.{name} = {v:g} (rad/s)^2 is a noise of {math.degrees(math.sqrt(v)):.3g} deg/s; "
                   f"if it is in (deg/s)^2, write {name} = {v * math.radians(1.0) ** 2:.3g} (R is in SI units squared)")
    return out


def tuning_from_mapping(data: Mapping[str, Any], source: str, prefix: str = "") -> Tuning:
    """Build a :class:`Tuning` from one parsed preset (``prefix`` names its table in messages)."""
    allowed = {"name", "description", "q_meaning", "sigma_points", "R", "speed_rate_terms", "innovation_gate",
               "calibrated_for", "calibrated_vehicle_sha256", *OBSERVERS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        missing = sorted(allowed - set(data))   # a typo is for a table the file lacks (laukef: laukfe, not laukf)
        close = {u: [a for a in missing if a.lower() == u.lower()] or difflib.get_close_matches(u, missing, n=1)
                 or difflib.get_close_matches(u, sorted(allowed), n=1)
                 for u in unknown}
        if set(unknown) & set(PRESETS):
            hint = (f"a tuning file has one preset's layout at its top level: drop the [{unknown[0]}] table and "
                    f"the \"{unknown[0]}.\" prefix of the others")
        elif any(close.values()):
            hint = "did you mean " + ", ".join(f"{c[0]!r} for {u!r}" for u, c in close.items() if c) + "?"
        else:
            hint = "a tuning file has q_meaning, [R], [sigma_points] and one table per observer"
        raise ConfigError(f"unknown key(s) {', '.join(prefix + u for u in unknown)}", path=source, hint=hint)
    meaning = data.get("q_meaning")
    if meaning not in Q_MEANINGS:
        raise ConfigError(f"{prefix}q_meaning must be one of {', '.join(Q_MEANINGS)}, found {meaning!r}", path=source,
                          hint="say whether Q is a spectral density (Q dt per step) or per step")
    if "R" not in data:
        raise ConfigError(f"[{prefix}R] is missing", path=source,
                          hint='add an [R] table of measurement variances (SI units squared), or R = "auto"')
    r, r_auto, r_named = _measurement_noise(data["R"], prefix, source)
    sp = data.get("sigma_points", {})
    if not isinstance(sp, Mapping) or set(sp) - {"alpha", "beta", "kappa"}:
        raise ConfigError(f"[{prefix}sigma_points] takes alpha, beta, kappa", path=source)
    observers = {name: _observer(name, data[name], prefix, source) for name in OBSERVERS if name in data}
    rate_terms = data.get("speed_rate_terms", False)
    if not isinstance(rate_terms, bool):
        raise ConfigError(f"{prefix}speed_rate_terms must be true or false, found {rate_terms!r}", path=source)
    gate = _number(data.get("innovation_gate", 0.0), f"{prefix}innovation_gate", source)
    if gate < 0 or 0 < gate < 1:
        raise ConfigError(f"{prefix}innovation_gate must be 0 (off) or at least 1 (standard deviations), found {gate}",
                          path=source)
    calibrated_for = data.get("calibrated_for", [])
    if not (isinstance(calibrated_for, list) and all(isinstance(o, str) and o in observers for o in calibrated_for)):
        raise ConfigError(f"{prefix}calibrated_for must be a list of observers this file has tables for "
                          f"({', '.join(observers)}), found {calibrated_for!r}", path=source,
                          hint="calibrate writes it; remove the line to use the file as a hand-made tuning")
    vehicle_sha = data.get("calibrated_vehicle_sha256", "")
    if not (isinstance(vehicle_sha, str) and (vehicle_sha == "" or (len(vehicle_sha) == 64 and all(
            c in "0123456789abcdef" for c in vehicle_sha)))):
        raise ConfigError(f"{prefix}calibrated_vehicle_sha256 must be the 64 hex digits of a SHA-256, found "
                          f"{vehicle_sha!r}", path=source,
                          hint="calibrate writes it; remove the line to use the file as a hand-made tuning")
    return Tuning(
        calibrated_for=tuple(calibrated_for),
        calibrated_vehicle_sha256=vehicle_sha,
        r_auto=r_auto,
        r_named=r_named,
        innovation_gate=gate,
        speed_rate_terms=rate_terms,
        name=str(data.get("name", Path(source).stem)),
        source=source,
        description=str(data.get("description", "")),
        q_meaning=meaning,
        r=r,
        sigma_alpha=_number(sp.get("alpha", 1.0), f"{prefix}sigma_points.alpha", source),
        sigma_beta=_number(sp.get("beta", 0.0), f"{prefix}sigma_points.beta", source),
        sigma_kappa=_number(sp.get("kappa", 0.0), f"{prefix}sigma_points.kappa", source),
        observers=observers,
    )


def load_tuning(name_or_path: str | Path) -> Tuning:
    """The preset "experiment" or "simulation", or a tuning TOML file (one preset's layout)."""
    if isinstance(name_or_path, str) and name_or_path in PRESETS:
        text = resources.files("filters").joinpath("tuning.toml").read_text(encoding="utf-8")
        data = tomllib.loads(text)
        return tuning_from_mapping(data[name_or_path], "<preset>", prefix=f"{name_or_path}.")
    path = Path(name_or_path)
    if not path.is_file():
        raise ConfigError(f"tuning {str(name_or_path)!r} is neither a preset nor a file", path=path,
                          hint=f"use {' or '.join(PRESETS)} or the path of a tuning TOML file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read the tuning file ({exc})", path=path) from None
    return tuning_from_mapping(toml_from_bytes(raw, path), str(path))


def _toml_number(value: float) -> str:
    text = repr(float(value))
    return text if any(c in text for c in ".eEn") else text + ".0"


def _toml_inline(names: tuple[str, ...], values: tuple[float, ...]) -> str:
    return "{ " + ", ".join(f"{n} = {_toml_number(v)}" for n, v in zip(names, values)) + " }"


def tuning_toml_text(tuning: Tuning, header: str = "") -> str:
    """A user tuning file (one preset's layout at the top level) that :func:`load_tuning` reads back
    as ``tuning``; ``header`` lines become comments at the top. R is written as numbers (an
    ``auto`` entry as the value it holds)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [
        f"name = {_toml_string(tuning.name)}",
        f"description = {_toml_string(tuning.description)}",
        f"q_meaning = {_toml_string(tuning.q_meaning)}",
        f"speed_rate_terms = {'true' if tuning.speed_rate_terms else 'false'}",
        f"innovation_gate = {_toml_number(tuning.innovation_gate)}",
        *([f"calibrated_for = [{', '.join(_toml_string(o) for o in tuning.calibrated_for)}]"
           "   # the observers whose Q calibrate fitted"] if tuning.calibrated_for else []),
        *([f"calibrated_vehicle_sha256 = {_toml_string(tuning.calibrated_vehicle_sha256)}"
           "   # the vehicle.toml calibrate wrote beside this file"] if tuning.calibrated_vehicle_sha256 else []),
        "",
        "[sigma_points]",
        f"alpha = {_toml_number(tuning.sigma_alpha)}",
        f"beta = {_toml_number(tuning.sigma_beta)}",
        f"kappa = {_toml_number(tuning.sigma_kappa)}",
        "",
        "[R]                         # measurement noise variances, SI units squared",
    ]
    lines += [f"{name} = {_toml_number(v)}" for name, v in zip(MEASUREMENT_CHANNELS, tuning.r)]
    lines += [f"{name} = {_toml_number(v)}" for name, v in tuning.r_named.items()]   # a layout's own channels
    for name in OBSERVERS:
        if name not in tuning.observers:
            continue
        t = tuning.observers[name]
        extra = OBSERVER_EXTRA_STATES[name]
        adaptive = extra == ADAPTIVE_STATES
        names = STATE_NAMES + (() if adaptive else extra)

        def inline(vec_names, values, slot, t=t):
            """The kind defaults, then the entries named for a layout (ObserverTuning.named)."""
            own = dict(t.named.get(slot, {}))
            return _toml_inline(tuple(vec_names) + tuple(own), tuple(values) + tuple(own.values()))
        lines += ["", f"[{name}]", f"q = {inline(names, t.q, 'q')}", f"p0 = {inline(names, t.p0, 'p0')}"]
        if adaptive:
            lines += [f"q_dC_per_nominal_squared = {inline(extra, t.q_dC, 'q_dC')}",
                      f"p0_dC_per_nominal_squared = {inline(extra, t.p0_dC, 'p0_dC')}",
                      "stiffness_range = " + _toml_inline(("min_fraction", "max_fraction"), t.stiffness_range)]
        if name == "laukfe":
            lines.append(f"eigenvalue_cap = {inline(extra, t.eigenvalue_cap, 'eigenvalue_cap')}")
        if name == "fukf":
            lines.append(f"x0 = {_toml_inline(extra, t.x0_extra)}")
            lines.append("clamp = " + _toml_inline(tuple(t.clamp), tuple(t.clamp.values())))
    return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'
