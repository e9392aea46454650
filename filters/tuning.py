"""Observer tuning (Q, R, initial state and covariance) from the shipped presets or a user TOML file.

``load_tuning("experiment" | "simulation" | path)``. The presets live in ``filters/tuning.toml``
(paper Appendix 2; the file's header says what Q means and where our own choices are). A user file
has the layout of one preset at its top level. Errors are :class:`ConfigError` naming the file and
the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from filters.errors import ConfigError
from filters.layout import MEASUREMENT_CHANNELS, OBSERVERS, STATE_NAMES
from filters.tyres import ADAPTIVE_STATES, FRICTION_STATES

PRESETS = ("experiment", "simulation")
Q_MEANINGS = ("spectral_density", "per_step")

# extra states of each observer (after the 8 vehicle states)
OBSERVER_EXTRA_STATES: dict[str, tuple[str, ...]] = {
    "kf": (),
    "laekf": ADAPTIVE_STATES,
    "laukf": ADAPTIVE_STATES,
    "laukfe": ADAPTIVE_STATES,
    "fukf": FRICTION_STATES,
}


@dataclass(frozen=True)
class ObserverTuning:
    """One observer's noise and start. Vectors follow the observer's state order.

    q, p0: vehicle-state entries in SI units squared; for dC states ``q_dC``/``p0_dC`` are multiples
    of the nominal group stiffness squared (N^2 per (N/rad)^2); friction entries in q/p0 directly.
    x0_extra: start of the extra states (dC: 0; friction: paper Section 4.1).
    eigenvalue_cap: N^2 per dC state (laukfe), else empty. clamp: friction clamps (fukf).
    """

    q: tuple[float, ...]
    p0: tuple[float, ...]
    q_dC: tuple[float, ...] = ()
    p0_dC: tuple[float, ...] = ()
    x0_extra: tuple[float, ...] = ()
    eigenvalue_cap: tuple[float, ...] = ()
    clamp: Mapping[str, float] = field(default_factory=dict)
    stiffness_range: tuple[float, float] = (0.02, 3.0)   # total C / C0 kept within (ours, not the paper's)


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

    def for_observer(self, name: str) -> ObserverTuning:
        if name not in self.observers:
            raise ConfigError(f"tuning {self.name!r} has no [{name}] table", path=self.source if self.source != "<preset>" else None,
                              hint=f"add [{name}] or use one of {', '.join(self.observers)}")
        return self.observers[name]

    def discrete_q(self, q: np.ndarray, dt: float | np.ndarray) -> np.ndarray:
        """Q added per step: Q dt for a spectral density, Q itself per step."""
        return q * dt if self.q_meaning == "spectral_density" else q

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["observers"] = {k: {kk: (dict(vv) if isinstance(vv, Mapping) else list(vv)) for kk, vv in asdict(v).items()}
                          for k, v in self.observers.items()}
        return d


def _number(value: Any, key: str, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(f"{key} must be a finite number, found {value!r}", path=path)
    return float(value)


def _named_vector(table: Any, names: tuple[str, ...], key: str, path: str, *, positive: bool = True) -> tuple[float, ...]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{key} must be a table of {', '.join(names)}", path=path)
    unknown = sorted(set(table) - set(names))
    missing = [n for n in names if n not in table]
    if unknown or missing:
        raise ConfigError(
            f"{key} must name exactly {', '.join(names)}; "
            + (f"unknown {', '.join(unknown)}" if unknown else "") + ("; " if unknown and missing else "")
            + (f"missing {', '.join(missing)}" if missing else ""), path=path)
    out = []
    for n in names:
        v = _number(table[n], f"{key}.{n}", path)
        if positive and v < 0:
            raise ConfigError(f"{key}.{n} must be >= 0 (a variance), found {v}", path=path)
        out.append(v)
    return tuple(out)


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
    kw: dict[str, Any] = dict(q=_named_vector(table["q"], names, f"{key}.q", path),
                              p0=_named_vector(table["p0"], names, f"{key}.p0", path))
    if adaptive:
        kw["q_dC"] = _named_vector(table["q_dC_per_nominal_squared"], extra, f"{key}.q_dC_per_nominal_squared", path)
        kw["p0_dC"] = _named_vector(table["p0_dC_per_nominal_squared"], extra, f"{key}.p0_dC_per_nominal_squared", path)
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
        cap = _named_vector(table["eigenvalue_cap"], extra, f"{key}.eigenvalue_cap", path)
        if min(cap) <= 0:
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
    return ObserverTuning(**kw)


AUTO = "auto"


def _measurement_noise(value: Any, prefix: str, source: str) -> tuple[tuple[float, ...], tuple[str, ...]]:
    """(R variances in measurement order, channels estimated per log) from ``R = "auto"``, or an
    [R] table of variances in which any entry may be "auto". An auto entry's variance is the
    experiment preset's (the paper's Appendix 2), used where a log cannot give an estimate."""
    if value == AUTO:
        value = {name: AUTO for name in MEASUREMENT_CHANNELS}
    if isinstance(value, Mapping) and any(v == AUTO for v in value.values()):
        fallback = dict(zip(MEASUREMENT_CHANNELS, load_tuning("experiment").r))
        auto = tuple(name for name in MEASUREMENT_CHANNELS if value.get(name) == AUTO)
        value = {name: (fallback[name] if v == AUTO else v) for name, v in value.items()}
    else:
        auto = ()
        if isinstance(value, str):
            raise ConfigError(f'{prefix}R must be "auto" or a table of variances, found {value!r}', path=source,
                              hint='write R = "auto" to estimate the sensor noise from each log')
    r = _named_vector(value, MEASUREMENT_CHANNELS, f"{prefix}R", path=source)
    if min(r) <= 0:
        raise ConfigError(f"{prefix}R entries must be > 0 (measurement variances)", path=source)
    return r, auto


def tuning_from_mapping(data: Mapping[str, Any], source: str, prefix: str = "") -> Tuning:
    """Build a :class:`Tuning` from one parsed preset (``prefix`` names its table in messages)."""
    allowed = {"name", "description", "q_meaning", "sigma_points", "R", "speed_rate_terms", "innovation_gate", *OBSERVERS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(prefix + u for u in unknown)}", path=source,
                          hint="a tuning file has q_meaning, [R], [sigma_points] and one table per observer")
    meaning = data.get("q_meaning")
    if meaning not in Q_MEANINGS:
        raise ConfigError(f"{prefix}q_meaning must be one of {', '.join(Q_MEANINGS)}, found {meaning!r}", path=source,
                          hint="say whether Q is a spectral density (Q dt per step) or per step")
    if "R" not in data:
        raise ConfigError(f"[{prefix}R] is missing", path=source)
    r, r_auto = _measurement_noise(data["R"], prefix, source)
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
    return Tuning(
        r_auto=r_auto,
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
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", path=path) from None
    except UnicodeDecodeError:
        raise ConfigError("not a UTF-8 text file", path=path) from None
    return tuning_from_mapping(data, str(path))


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
        "",
        "[sigma_points]",
        f"alpha = {_toml_number(tuning.sigma_alpha)}",
        f"beta = {_toml_number(tuning.sigma_beta)}",
        f"kappa = {_toml_number(tuning.sigma_kappa)}",
        "",
        "[R]                         # measurement noise variances, SI units squared",
    ]
    lines += [f"{name} = {_toml_number(v)}" for name, v in zip(MEASUREMENT_CHANNELS, tuning.r)]
    for name in OBSERVERS:
        if name not in tuning.observers:
            continue
        t = tuning.observers[name]
        extra = OBSERVER_EXTRA_STATES[name]
        adaptive = extra == ADAPTIVE_STATES
        names = STATE_NAMES + (() if adaptive else extra)
        lines += ["", f"[{name}]", f"q = {_toml_inline(names, t.q)}", f"p0 = {_toml_inline(names, t.p0)}"]
        if adaptive:
            lines += [f"q_dC_per_nominal_squared = {_toml_inline(extra, t.q_dC)}",
                      f"p0_dC_per_nominal_squared = {_toml_inline(extra, t.p0_dC)}",
                      "stiffness_range = " + _toml_inline(("min_fraction", "max_fraction"), t.stiffness_range)]
        if name == "laukfe":
            lines.append(f"eigenvalue_cap = {_toml_inline(extra, t.eigenvalue_cap)}")
        if name == "fukf":
            lines.append(f"x0 = {_toml_inline(extra, t.x0_extra)}")
            lines.append("clamp = " + _toml_inline(tuple(t.clamp), tuple(t.clamp.values())))
    return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'
