"""The ``vehicle.toml`` and ``sideslip.toml`` written beside a simulated log, by hand (no TOML writer).

``vehicle.toml`` is in the form the vehicle was read from (the legacy ``[tractor]``/``[trailer]``
form for the paper vehicle, so the shipped examples stay as they are; the general ``[[unit]]``
form otherwise). It carries the plant's vehicle with the nominal axle cornering stiffnesses of
its tyre model at static load (paper Section 4.1: the observers are given the tyre model's
linearisation, not the values of the input file), and its static axle loads written out, so
the observers see exactly the plant's parameters. ``sideslip.toml`` maps the logger's units and
signs back to SI / ISO 8855 (``plant.export_layout``) and holds one ``[[manoeuvre]]`` per log.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Sequence

from filters.errors import UsageError
from filters.vehicle import Tyre, Vehicle

from plant.export_layout import LogLayout, toml_float, toml_string

# key -> (symbol, unit) for the comments, as in docs/interfaces.md ("vehicle.toml"); {i} is 1 or 2
_KEY_NOTES = {
    "mass": ("m{i}", "kg, whole unit"), "sprung_mass": ("m{i}s", "kg"),
    "yaw_inertia": ("I{i}zz", "kg m^2, whole unit"), "roll_inertia": ("I{i}sxx", "kg m^2, sprung mass about its CoG"),
    "yaw_roll_product": ("I{i}sxz", "kg m^2"), "front_axle": ("l1f", "m, CoG to front axle"),
    "rear_axle": ("l1r", "m, CoG to rear axle"), "middle_axle": ("l2r", "m, CoG to middle axle"),
    "axle_spacing": ("l2aa", "m"), "roll_axis_to_cog": ("h{i}sr", "m"), "roll_axis_to_hitch": ("h{i}cr", "m"),
    "roll_stiffness": ("K{i}", "N m/rad"), "roll_damping": ("C{i}", "N m s/rad"),
    "front_cornering_stiffness": ("C_alpha(0),1f", "N/rad, whole axle"),
    "rear_cornering_stiffness": ("C_alpha(0),1r", "N/rad, whole axle"),
    "axle_cornering_stiffness": ("C_alpha(0),2", "N/rad, each trailer axle"),
    "front_tyres": ("N_a,1f", "tyres"), "rear_tyres": ("N_a,1r", "tyres"), "axle_tyres": ("N_a,2", "tyres per axle"),
    "lateral_stiffness": ("C1", "N/rad per tyre"), "longitudinal_stiffness": ("C2", "N per unit slip, per tyre"),
    "rolling_radius": ("R", "m"),
    "tractor_front": ("Fzs,1f", "N"), "tractor_rear": ("Fzs,1r", "N"), "trailer_front": ("Fzs,2f", "N"),
    "trailer_middle": ("Fzs,2m", "N"), "trailer_rear": ("Fzs,2r", "N"),
}
_SECTION_NOTES = {
    ("tractor", "hitch"): ("l1c", "m, CoG to hitch (behind)"),
    ("trailer", "hitch"): ("l2c", "m, hitch to CoG (ahead)"),
    ("hitch", "roll_stiffness"): ("K12", "N m/rad, fifth wheel"),
}


def _legacy_loads(vehicle: Vehicle):
    from filters.vehicle_legacy import StaticLoads

    return StaticLoads(*vehicle.static_loads)


def _where(source: str) -> str:
    """The vehicle's source without this machine's folders (an absolute path keeps its file name)."""
    path = Path(source)
    return path.name if path.is_absolute() else source


def _value(value: float | int) -> str:
    return str(value) if isinstance(value, int) and not isinstance(value, bool) else toml_float(value)


def vehicle_toml_text(vehicle: Vehicle, nominal_stiffness_N_per_rad: Sequence[float], *, note: str = "",
                      tyre: Tyre | None = None) -> str:
    """``vehicle.toml`` text: ``vehicle`` with the plant's nominal axle cornering stiffnesses (N/rad, one per axle).

    A vehicle read from the legacy ``[tractor]``/``[trailer]`` form is written in that form (as
    the shipped examples are); any other in the general ``[[unit]]`` form, with every axle's
    static load written out and ``tyre`` (the plant's tyre; default the vehicle's own).
    """
    c = [float(v) for v in nominal_stiffness_N_per_rad]
    if len(c) != len(vehicle.axles):
        raise UsageError(f"expected {len(vehicle.axles)} nominal axle cornering stiffnesses "
                         f"({', '.join(vehicle.axle_tags)}), found {len(c)}")
    if vehicle.legacy is not None and len(c) == 5:
        return _legacy_vehicle_toml_text(vehicle, c, note=note)
    return _general_vehicle_toml_text(vehicle, c, note=note, tyre=tyre or vehicle.tyre)


def _line(key: str, value, comment: str = "", indent: str = "") -> str:
    text = f"{indent}{key} = {toml_string(value) if isinstance(value, str) else _value(value)}"
    return f"{text:<44} # {comment}" if comment else text


def _general_vehicle_toml_text(vehicle: Vehicle, c: list[float], *, note: str, tyre: Tyre | None) -> str:
    lines = [
        "# The simulated vehicle, written by sideslip-cli simulate (plant.export).",
        f"# Parameters from: {_where(vehicle.source)}",
        "# Cornering stiffnesses: the plant's Fancher tyres linearised at static load (paper 4.1).",
        "# Static loads: the ones the plant used, written out. SI units; x from each unit's CoG, forward.",
    ]
    if note:
        lines.extend(f"# {line}" for line in note.splitlines())
    k = 0
    for i, unit in enumerate(vehicle.units):
        lines += ["", "[[unit]]", _line("name", unit.name), _line("mass", unit.mass, f"m{i + 1}, kg, whole unit"),
                  _line("yaw_inertia", unit.yaw_inertia, f"I{i + 1}zz, kg m^2, whole unit")]
        if unit.front_coupling is not None:
            lines.append(_line("front_coupling", unit.front_coupling, "m, coupling ahead (x)"))
        if unit.rear_coupling is not None:
            lines.append(_line("rear_coupling", unit.rear_coupling, "m, coupling behind (x)"))
        r = unit.roll
        if r is not None:
            for f in fields(r):
                value = getattr(r, f.name)
                if value is not None:
                    symbol, unit_text = _ROLL_NOTES.get(f.name, ("", ""))
                    lines.append(_line(f.name, value, f"{symbol.format(i=i + 1)}, {unit_text}" if symbol else ""))
        for axle in unit.axles:
            tag = vehicle.axle_tags[k]
            lines += ["", "  [[unit.axle]]" + f"{'':<30}# {tag}",
                      _line("x", axle.x, "m from the CoG, forward", "  "),
                      _line("cornering_stiffness", c[k], f"C_alpha(0),{tag}, N/rad, whole axle", "  "),
                      _line("tyres", int(axle.tyres), "", "  ")]
            if axle.steer_ratio != 0.0:
                lines.append(_line("steer_ratio", axle.steer_ratio, "road-wheel angle / steer", "  "))
            if axle.adaptive_group is not None:
                lines.append(_line("adaptive_group", axle.adaptive_group, "", "  "))
            lines.append(_line("static_load", float(vehicle.static_loads[k]), f"Fzs,{tag}, N", "  "))
            k += 1
    for j, coupling in enumerate(vehicle.couplings):
        lines += ["", "[[coupling]]"]
        if coupling.roll_stiffness is not None:
            lines.append(_line("roll_stiffness", coupling.roll_stiffness, f"K{j + 1}{j + 2}, N m/rad"))
    if tyre is not None:
        lines += ["", "[tyre]"]
        for f in fields(tyre):
            symbol, unit_text = _KEY_NOTES[f.name]
            lines.append(_line(f.name, getattr(tyre, f.name), f"{symbol}, {unit_text}"))
    return "\n".join(lines) + "\n"


_ROLL_NOTES = {
    "sprung_mass": ("m{i}s", "kg"), "roll_inertia": ("I{i}sxx", "kg m^2, sprung mass about its CoG"),
    "yaw_roll_product": ("I{i}sxz", "kg m^2"), "roll_axis_to_cog": ("h{i}sr", "m"),
    "roll_stiffness": ("K{i}", "N m/rad"), "roll_damping": ("C{i}", "N m s/rad"),
    "roll_axis_to_front_coupling": ("h{i}c,front", "m"), "roll_axis_to_rear_coupling": ("h{i}c,rear", "m"),
}


def _legacy_vehicle_toml_text(vehicle: Vehicle, nominal_stiffness_N_per_rad: Sequence[float], *, note: str = "") -> str:
    """The legacy ``[tractor]``/``[trailer]`` text of a vehicle read from that form (5 axle stiffnesses, N/rad).

    The trailer has one stiffness for its three axles; if the plant's three differ (unequal
    static loads) their mean is written and the comment says so.
    """
    c = [float(v) for v in nominal_stiffness_N_per_rad]
    trailer_c = sum(c[2:]) / 3.0
    spread = max(c[2:]) - min(c[2:])
    tractor = replace(vehicle.tractor, front_cornering_stiffness=c[0], rear_cornering_stiffness=c[1])
    trailer = replace(vehicle.trailer, axle_cornering_stiffness=trailer_c)
    lines = [
        "# The simulated vehicle, written by sideslip-cli simulate (plant.export).",
        f"# Parameters from: {_where(vehicle.source)}",
        "# Cornering stiffnesses: the plant's Fancher tyres linearised at static load (paper 4.1).",
        "# Static loads: the ones the plant used, written out. SI units.",
    ]
    if spread > 0:
        lines.append(f"# The trailer axles' stiffnesses differ by {spread:.4g} N/rad; their mean is written.")
    if note:
        lines.extend(f"# {line}" for line in note.splitlines())
    sections = (("tractor", tractor), ("trailer", trailer), ("hitch", vehicle.hitch), ("tyre", vehicle.tyre),
                ("static_loads", _legacy_loads(vehicle)))
    for name, obj in sections:
        lines.append("")
        lines.append(f"[{name}]")
        for f in fields(obj):
            value = getattr(obj, f.name)
            symbol, unit = _SECTION_NOTES.get((name, f.name)) or _KEY_NOTES.get(f.name, ("", ""))
            symbol = symbol.format(i=2 if name == "trailer" else 1)
            text = f"{f.name} = {_value(value)}"
            lines.append(f"{text:<44} # {symbol}, {unit}" if symbol else text)
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class ManoeuvreEntry:
    """One ``[[manoeuvre]]`` table: the log's file name (relative to sideslip.toml) and metadata."""

    file: str
    name: str
    group: str
    mu: float
    window: tuple[float, float] | None


def sideslip_toml_text(layout: LogLayout, channels: set[str], manoeuvres: Sequence[ManoeuvreEntry], *,
                       databases: Sequence[str] = (), rate_hz: float = 100.0, min_speed_m_s: float = 2.0,
                       ins_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                       table_time_column: str | None = None, asc_time_zone: str | None = None,
                       notes: Sequence[str] = ()) -> str:
    """``sideslip.toml`` text that makes ``sideslip-cli run`` work on the written log(s) as is;
    ``asc_time_zone``: the zone of the ASC logs' ``date`` line (``[asc] time_zone``), None for other formats."""
    lines = [
        "# Written by sideslip-cli simulate (plant.export): a synthetic log from the built-in plant.",
        "# The channel map undoes the simulated loggers' units and signs: an RT3000-style INS",
        "# (x forward, y right, z down), a steering-wheel angle sensor, wheel speeds in rpm.",
        *(f"# {n}" for n in notes),
        'vehicle = "vehicle.toml"',
    ]
    if databases:
        lines.append(f"databases = [{', '.join(toml_string(d) for d in databases)}]")
    rate = f"{rate_hz:.0f}" if float(rate_hz).is_integer() else toml_float(rate_hz)
    lines.append(f"{'rate = ' + rate:<42}# Hz of the aligned channels (the sensor rate)")
    lines.append(f"{'min_speed = ' + toml_float(min_speed_m_s):<42}# m/s; below it observers hold")
    lines += ["", "[ins]                                     # the INS from the tractor CoG, m (ISO 8855):",
              "                                          # the plant's sits at the whole-mass CoG, z above",
              "                                          # the roll-axis point its sideslip refers to"]
    for axis, value in zip("xyz", ins_offset_m):
        lines.append(f"{axis} = {toml_float(value)}")
    if table_time_column is not None:
        lines += ["", "[table]", f"time_column = {toml_string(table_time_column)}", 'time_unit = "s"']
    if asc_time_zone is not None:
        lines += ["", "[asc]", f"{'time_zone = ' + toml_string(asc_time_zone):<42}# the zone of the ASC 'date' line"]
    lines += ["", "[channels]"]
    lines += layout.toml_lines(channels)
    for m in manoeuvres:
        lines += ["", "[[manoeuvre]]", f"file = {toml_string(m.file)}", f"name = {toml_string(m.name)}",
                  f"group = {toml_string(m.group)}", f"mu = {toml_float(m.mu)}"]
        if m.window is not None:
            lines.append(f"window = [{toml_float(m.window[0])}, {toml_float(m.window[1])}]"
                         "   # s from the log's start")
    return "\n".join(lines) + "\n"
