"""Design to hardware: a sizing design becomes the parameters of its power-train, propulsor and airframe.

A design file (``examples/designs/*.toml``, either form of :mod:`hybriddesign.sizing.headline`)
is evaluated as sizing evaluates it, then each part gets a full parameter set built on
the thesis hardware (the presets) by a stated rule. Every figure carries its
provenance: ``datasheet`` (a published figure: a catalogue cell, a thesis value), ``derived``
(a catalogue cell its row derives, or a figure computed from others), ``measured`` (a thesis
measurement or fit kept as it is), ``scaled`` (a preset value scaled by the rule below) or
``default`` (an assumption or modelling choice), each with its note.

Scaling rules (template -> part):

- engine (template Zenoah G320RC, its single map and Willans line): the row's rated
  power ``P`` at its rated speed ``w`` (the max-power speed; else ``P / T`` with the row's
  max torque; else ``P / (T0 V / V0)``, equal mean effective pressure as the G320RC) give a
  speed factor ``s = w / w0`` and a torque factor ``k = (P / P0) / s``, so the scaled map
  peaks at the row's power. Speeds scale by ``s``, torques by ``k``, the ``c w^2`` loss by
  ``k / s^2``, volumes by ``V / V0``, the inertia by ``(V / V0)^(5/3)``, the throttle bore
  by ``sqrt(V s / V0)``; the idle flow by ``P / P0``; the Willans efficiency is set so
  that the BSFC at 82.5 % of rated power (the G320RC's 1980 W of 2400 W, thesis sec. 6.2.1)
  is the row's (:func:`fuel_line.scaled_line`, the line the sizing search burns by). The power
  lapse is the atmosphere's (DIN 70020).
- generator (template Maytech MTO6374-170): KV, resistance, mass, currents and powers
  from the row; a row without an inductance gets ``L/R`` of the thesis machine, without
  pole pairs the thesis' 7 (as sizing does); rotor inertia scales as ``mass^(5/3)``.
- battery (template: the thesis 12S pack, cells as the characterised Tattu pack): the
  OCV curve per cell as it is, cell resistances and polarisation resistance scaled by
  ``10 Ah / cell capacity``, the polarisation capacitance by its inverse (same time constant).
- bus (template thesis passive 48 V): nominal voltage = cells x the sizing cell voltage,
  capacitor rating scaled with the full-charge voltage (63 V over 12 x 4.2 V).
- propulsor: the method of the preset ``tmotor-mn4014-400-p17x5.8`` applied to the row's
  100 % point (ESC efficiency 0.95, FM 0.7), its no-load current fitted to the row's 50 % point.
- airframe (template hexa-x-17in-10kg): take-off mass and rotors of the design, arm
  length scaled with the propeller diameter, inertias with mass x arm^2.

A headline design gets the thesis engine and generator scaled to its continuous generator power
(engine power = generator power / conversion efficiency / continuous fraction; KV for the bus at
the thesis speed, R and L for the same per-unit impedance), a pack of its energy and, without a
named propulsor, one derived from its headline figures (:func:`headline_propulsor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from hybriddesign import presets
from hybriddesign.models import atmosphere, vehicle
from hybriddesign.models import propulsor as prop
from hybriddesign.models.params import Params, from_si, to_si
from hybriddesign.sizing import evaluate, fuel_line, headline
from hybriddesign.sizing.catalogue import Catalogue, load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions

TEMPLATES = {"engine": "zenoah-g320rc", "generator": "maytech-mto6374-170", "rectifier": "three-phase-schottky-bridge",
             "battery": "lipo-12s-10000-25c", "bus": "thesis-passive-48v",
             "propulsor": "tmotor-mn4014-400-p17x5.8", "airframe": "hexa-x-17in-10kg"}
FULL_CELL_VOLTAGE = 4.2  # V per LiPo cell, charged
ESC_EFFICIENCY = 0.95  # the propulsor preset's method
FIGURE_OF_MERIT = 0.7  # the propulsor preset's method
PROJECT_ROOT = Path(__file__).resolve().parents[2]


class HardwareError(ValueError):
    """Parts of a design that do not fit together (names the part and the figure)."""


@dataclass(frozen=True)
class Hardware:
    """The parts of a design as parameter sets (``parts``: role -> SI parameters; a battery-only design has no
    engine or generator), ``provenance`` (``role.edge_name`` -> ``kind: note``) and ``design``, the sizing
    evaluation of the design file (:func:`headline.evaluate_design`, edge units), with its flight figures."""

    parts: Mapping[str, Params]
    provenance: Mapping[str, str]
    design: Mapping[str, Any]
    rotors: int
    density: float
    diameter: float
    curve: tuple | None = None  # propulsor test curve (thrusts N, powers W at 50/75/100 %), sea level
    figure_of_merit: float = vehicle.FIGURE_OF_MERIT  # momentum theory without a curve
    drive_efficiency: float = vehicle.DRIVE_EFFICIENCY
    options: SizingOptions = SizingOptions()

    @property
    def hybrid(self) -> bool:
        return "engine" in self.parts


def hover_power(hw: Hardware, mass: Any) -> Any:
    """Electrical hover power of all rotors at ``mass`` kg, W: the sizing's propulsor power at the design's air."""
    thrust = vehicle.thrust_per_rotor(mass, hw.rotors)
    return hw.rotors * vehicle.propulsor_power(thrust, hw.density, hw.curve, hw.diameter, hw.figure_of_merit,
                                               hw.drive_efficiency)


class _Builder:
    """Collects the parameter values of one part and their provenance."""

    def __init__(self, role: str):
        self.role, self.values, self.notes = role, {}, {}
        self.preset, self.template = presets.read(role, TEMPLATES[role]), presets.load(role, TEMPLATES[role])

    def set(self, name: str, value: Any, kind: str, note: str = "") -> None:
        self.values[name] = value
        self.notes[name] = f"{kind}: {note}" if note else kind

    def scale(self, name: str, factor: float, rule: str) -> None:
        self.set(name, getattr(self.template, name) * factor, "scaled", f"{TEMPLATES[self.role]} x {factor:.4g} ({rule})")

    def build(self) -> tuple[Params, dict[str, str]]:
        part = self.template.replace(**self.values)
        notes = {}
        for edge, f in part.edge_fields().items():
            notes[f"{self.role}.{edge}"] = self.notes.get(f.name) or _template_note(self.preset, edge)
        return part, notes


def _template_note(preset: presets.PresetFile, edge: str) -> str:
    """A template value kept as it is: ``default`` (assumed or a modelling choice), ``measured``
    (measured or fitted to measurements) or ``datasheet`` (a published figure), with the preset's source."""
    source = preset.sources.get(edge, "")
    if not source or source.startswith("assumed"):
        kind = "default"
    else:
        kind = "measured" if any(w in source[:60] for w in ("measured", "fitted")) else "datasheet"
    return f"{kind}: {preset.name} ({source[:80]})" if source else f"default: {preset.name} (modelling choice)"


def _row_kind(row: Any, column: str) -> str:
    """``datasheet`` for a cell taken from the row's source, ``derived`` for one its ``derived`` cell lists."""
    return "derived" if f"{column}:" in str(row.get("derived", "")) else "datasheet"


def _given(row: Any, column: str) -> bool:
    value = row.get(column)
    return value is not None and not (isinstance(value, float) and math.isnan(value)) and str(value) != "<NA>"


def engine_from_row(row: Any, altitude: float = 0.0, temperature_offset: float = 0.0) -> tuple[Params, dict]:
    """Engine parameters of a catalogue row by the module's scaling rule."""
    b = _Builder("engine")
    t = b.template
    name = row["name"]
    power, volume = float(row["max_power_w"]), to_si(float(row["displacement_cm3"]), "cm3")
    rated0 = t.max_power / t.max_torque
    speed, why = _rated_speed(row, t)
    s, k, v = speed / rated0, power / t.max_power / (speed / rated0), volume / t.displacement
    for field in ("best_speed", "hump_speed", "hump_width", "scavenging_speed", "throttle_capacity_speed"):
        b.scale(field, s, why)
    if _given(row, "idle_speed_rpm"):
        b.set("idle_speed", to_si(float(row["idle_speed_rpm"]), "rpm"), _row_kind(row, "idle_speed_rpm"), name)
    else:
        b.scale("idle_speed", s, why)
    for field in ("max_torque", "indicated_torque_scale", "friction_torque"):
        b.scale(field, k, "torque factor: rated power / speed factor")
    b.scale("friction_coefficient", k / s**2, "loss torque c w^2 at scaled speeds")
    b.set("max_power", power, _row_kind(row, "max_power_w"), name)
    b.set("displacement", volume, _row_kind(row, "displacement_cm3"), name)
    b.scale("manifold_volume", v, "displacement ratio")
    b.scale("inertia", v ** (5 / 3), "displacement ratio ^ 5/3")
    b.scale("throttle_bore", math.sqrt(v * s), "flow area ~ displacement x speed")
    _fuel_line(b, to_si(float(row["bsfc_g_per_kwh"]), "g_per_kwh"), "the row's")
    _atmosphere(b, altitude, temperature_offset)
    return b.build()


def _fuel_line(b: _Builder, bsfc: float, whose: str) -> None:
    """The Willans line of an engine of ``max_power`` burning ``bsfc`` kg/J at ``BSFC_LOAD`` of it: the one the
    sizing search burns by (:func:`fuel_line.scaled_line`)."""
    power = b.values["max_power"]
    line = fuel_line.scaled_line(power, bsfc)
    b.set("idle_fuel_flow", line["idle_fuel_flow"], "scaled",
          f"{TEMPLATES['engine']} x {power / b.template.max_power:.4g} (rated power ratio)")
    b.set("fuel_efficiency", line["fuel_efficiency"], "scaled", f"Willans slope matching {whose} BSFC "
          f"{from_si(bsfc, 'g_per_kwh'):.0f} g/kWh at {fuel_line.BSFC_LOAD:.1%} of rated power")


def _rated_speed(row: Any, t: Params | None = None) -> tuple[float, str]:
    """A catalogue engine's rated speed, rad/s, and the rule that gave it (module doc)."""
    t = t or presets.load("engine", TEMPLATES["engine"])
    power, volume = float(row["max_power_w"]), to_si(float(row["displacement_cm3"]), "cm3")
    if _given(row, "max_power_speed_rpm"):
        return to_si(float(row["max_power_speed_rpm"]), "rpm"), "rated speed from the row"
    if _given(row, "max_torque_nm"):
        return power / float(row["max_torque_nm"]), "rated speed = power / max torque of the row"
    return power / (t.max_torque * volume / t.displacement), "rated speed at the G320RC's mean effective pressure"


def _atmosphere(b: _Builder, altitude: float, temperature_offset: float) -> None:
    where = f"{altitude:g} m, ISA{temperature_offset:+g} K"
    for field, value in atmosphere.engine_air(altitude, temperature_offset).items():
        b.set(field, value, "default", f"{'DIN 70020' if field == 'power_lapse' else 'ISA'} at {where}")


def generator_from_row(row: Any, bus_voltage: float, options: SizingOptions) -> tuple[Params, dict]:
    """Generator parameters of a catalogue row (figures it lacks as sizing fills them)."""
    b = _Builder("generator")
    t, name = b.template, row["name"]
    for field, column, unit in (("kv", "kv_rpm_per_v", "rpm_per_v"), ("resistance", "resistance_ohm", "ohm"),
                                ("mass", "mass_kg", "kg"), ("max_current", "max_current_a", "a"),
                                ("max_power", "max_power_w", "w"), ("no_load_current", "no_load_current_a", "a")):
        b.set(field, to_si(float(row[column]), unit), _row_kind(row, column), name)
    if _given(row, "inductance_h"):
        b.set("inductance", float(row["inductance_h"]), _row_kind(row, "inductance_h"), name)
    else:
        b.set("inductance", options.generator_time_constant * b.values["resistance"], "default",
              "L/R of the thesis generator (SizingOptions.generator_time_constant)")
    if _given(row, "pole_pairs"):
        b.set("pole_pairs", int(row["pole_pairs"]), _row_kind(row, "pole_pairs"), name)
    else:
        b.set("pole_pairs", options.generator_pole_pairs, "default", "the thesis generator's 7 (SizingOptions)")
    if _given(row, "continuous_current_a"):
        current, kind = float(row["continuous_current_a"]), _row_kind(row, "continuous_current_a")
    else:
        current, kind = options.generator_continuous_fraction * b.values["max_current"], "default"
    b.set("rated_current", current, kind, f"{name}" if kind != "default" else "generator_continuous_fraction x max current")
    b.set("continuous_power", current * bus_voltage, "derived", "continuous current x bus voltage")
    cells = int(row["max_cells"]) if _given(row, "max_cells") else None
    if cells is not None:
        b.set("max_voltage", cells * FULL_CELL_VOLTAGE, _row_kind(row, "max_cells"), f"{cells} cells x 4.2 V")
    else:
        b.set("max_voltage", max(t.max_voltage, bus_voltage * FULL_CELL_VOLTAGE / options.cell_voltage), "default",
              "no cell limit published: the charged bus")
    b.scale("inertia", (b.values["mass"] / t.mass) ** (5 / 3), "mass ratio ^ 5/3 (m r^2, r ~ m^1/3)")
    return b.build()


def battery_params(cells_series: int, cells_parallel: int, cell_capacity: float, c_rating: float, mass: float,
                   source: str) -> tuple[Params, dict]:
    """A pack of ``cells_series`` x ``cells_parallel`` cells of rated ``cell_capacity`` (C) on the thesis cells."""
    b = _Builder("battery")
    t = b.template
    ratio = t.rated_capacity / cell_capacity
    for field, value in (("cells_series", cells_series), ("cells_parallel", cells_parallel),
                         ("rated_capacity", cell_capacity), ("c_rating", c_rating), ("mass", mass)):
        b.set(field, value, "datasheet", source)
    b.scale("capacity", 1.0 / ratio, "usable over rated charge of the thesis cells")
    b.set("resistance_points", tuple(r * ratio for r in t.resistance_points), "scaled",
          f"{TEMPLATES['battery']} cell resistances x {ratio:.4g} (10 Ah / cell capacity)")
    b.scale("polarisation_resistance", ratio, "10 Ah / cell capacity")
    b.scale("polarisation_capacitance", 1.0 / ratio, "same R1 C1 time constant")
    return b.build()


def bus_params(cells_series: int, options: SizingOptions) -> tuple[Params, dict]:
    """The passive bus of a ``cells_series`` pack."""
    b = _Builder("bus")
    b.set("nominal_voltage", cells_series * options.cell_voltage, "derived", "cells x SizingOptions.cell_voltage")
    b.scale("rated_voltage", cells_series / 12.0, "63 V capacitors over a 12S bus")
    return b.build()


def propulsor_from_row(row: Any) -> tuple[Params, dict]:
    """Propulsor parameters of a catalogue row: the propulsor preset's method at the row's 100 % point,
    with the no-load current (the preset assumes it) set so that the model draws the row's power at 50 %."""
    b = _Builder("propulsor")
    t, name = b.template, row["name"]
    volts, kv = float(row["voltage_v"]), to_si(float(row["kv_rpm_per_v"]), "rpm_per_v")
    diameter = to_si(float(row["prop_diameter_in"]), "in")
    for field, value, unit in (("diameter", diameter, "prop_diameter_in"), ("mass", float(row["mass_kg"]), "mass_kg"),
                               ("kv", kv, "kv_rpm_per_v"), ("max_current", float(row["max_current_a"]), "max_current_a"),
                               ("rated_voltage", volts, "voltage_v")):
        b.set(field, value, _row_kind(row, unit), name)
    b.scale("inertia", float(row["mass_kg"]) / t.mass * (diameter / t.diameter) ** 2, "mass x diameter^2")
    thrust, power = float(row["thrust_100pct_n"]), float(row["input_power_100pct_w"])
    current = ESC_EFFICIENCY * power / volts
    area = math.pi * diameter**2 / 4

    def constants(i0: float) -> dict[str, float]:  # the preset's method at the 100 % point for a no-load current
        torque = (current - i0) / kv
        speed = thrust**1.5 / math.sqrt(2 * atmosphere.air_density(0.0) * area) / (FIGURE_OF_MERIT * torque)
        return {"no_load_current": i0, "thrust_constant": thrust / speed**2, "torque_constant": torque / speed**2,
                "resistance": max((volts - speed / kv) / current, 1e-3)}

    def excess(i0: float) -> float:  # model over row input power at the 50 % thrust
        p = t.replace(**b.values, **constants(i0))
        speed = prop.hover_speed(p, float(row["thrust_50pct_n"]))
        return float(prop.drive_power(p, speed, prop.torque(p, speed))) - float(row["input_power_50pct_w"])

    lo, hi = 0.0, 0.5 * current
    for _ in range(40 if excess(lo) < 0 < excess(hi) else 0):
        lo, hi = ((lo + hi) / 2, hi) if excess((lo + hi) / 2) < 0 else (lo, (lo + hi) / 2)
    for field, value in constants(lo).items():
        b.set(field, value, "derived", "preset method at the row's 100 % point; no-load current fitted to its 50 % point "
              "(0 where the model draws more there without one)")
    return b.build()


def headline_propulsor(d: Any, volts: float) -> tuple[Params, dict]:
    """A headline design's propulsor: :func:`headline.propulsor_row` through :func:`propulsor_from_row`, the KV
    putting the full-thrust speed of the template's C_T at the design's diameter at 85 % of ``KV V`` (the preset's
    83-86 %), the ESC rated for the full-thrust current; every figure ``derived``."""
    row, t = headline.propulsor_row(d, volts), presets.load("propulsor", TEMPLATES["propulsor"])
    speed = math.sqrt(row["thrust_100pct_n"] / (t.thrust_constant * (to_si(row["prop_diameter_in"], "in") / t.diameter) ** 4))
    row.update(kv_rpm_per_v=from_si(speed / (0.85 * volts), "rpm_per_v"),
               max_current_a=ESC_EFFICIENCY * row["input_power_100pct_w"] / volts)
    return propulsor_from_row({**row, "name": "headline figures", "derived": "; ".join(f"{k}:" for k in row)})


def airframe_params(propulsor: Params, rotors: int, mass: float) -> tuple[Params, dict]:
    """The airframe of the design: take-off mass, rotor count, the propulsor's constants, scaled arms."""
    b = _Builder("airframe")
    t = b.template
    arm = propulsor.diameter / to_si(17.0, "in")
    b.set("mass", mass, "derived", "take-off mass of the design (eq. 3.3)")
    b.set("rotor_count", rotors, "datasheet", "design file")
    b.scale("arm_length", arm, "propeller diameter over 17 in")
    for axis in ("xx", "yy", "zz"):
        b.scale(f"inertia_{axis}", mass / t.mass * arm**2, "mass x arm^2")
    for field, value in (("thrust_constant", propulsor.thrust_constant), ("torque_constant", propulsor.torque_constant),
                         ("rotor_inertia", propulsor.inertia)):
        b.set(field, value, "derived", "propulsor")
    return b.build()


def resolve(path: str | Path) -> Path:
    """A design file path: as given (absolute or from the working folder), else from the project root."""
    given = Path(path)
    return given if given.is_absolute() or given.exists() else PROJECT_ROOT / given


def load(source: str | Path | Mapping[str, Any], catalogue: Catalogue | None = None, altitude: float = 0.0,
         temperature_offset: float = 0.0) -> Hardware:
    """The hardware of a design file (or its mapping) flown at ``altitude`` (m) and ISA + ``temperature_offset`` (K).

    Raises :class:`headline.DesignError` for a design that cannot be read and
    :class:`HardwareError` for parts that do not fit together.
    """
    atmosphere.check(altitude, temperature_offset)
    file = str(source) if not isinstance(source, Mapping) else "<design>"
    data = headline.read_design(resolve(source)) if not isinstance(source, Mapping) else dict(source)
    catalogue = catalogue or load_catalogue()
    table = dict(data["design"])
    if "engine" in table or "generator" in table:
        return _catalogue_hardware(data, file, catalogue, altitude, temperature_offset)
    return _headline_hardware(data, file, catalogue, altitude, temperature_offset)


def _catalogue_hardware(data: Mapping[str, Any], file: str, catalogue: Catalogue, altitude: float,
                        temperature_offset: float) -> Hardware:
    options = {**data.get("options", {}), "altitude_m": altitude, "temperature_offset_k": temperature_offset}
    result = headline.evaluate_design({"design": data["design"], "options": options}, file, catalogue)
    o = SizingOptions.from_edge(options)
    d = data["design"]
    rows = {role: catalogue.get(table, d[role]) for role, table in headline.TABLES.items()}
    series, parallel = int(d.get("battery_series", 1)), int(d.get("battery_parallel", 1))
    cells = series * int(rows["battery"]["cells_series"])
    _check_match(rows, result, cells, o, file, catalogue)
    bus_voltage = cells * o.cell_voltage
    pack = rows["battery"]
    packs = [engine_from_row(rows["engine"], altitude, temperature_offset),
             generator_from_row(rows["generator"], bus_voltage, o),
             battery_params(cells, parallel * int(pack["cells_parallel"]),
                            to_si(float(pack["capacity_mah"]) / int(pack["cells_parallel"]), "mah"),
                            float(pack["c_rating"]), series * parallel * float(pack["mass_kg"]), pack["name"]),
             bus_params(cells, o), propulsor_from_row(rows["propulsor"])]
    curve = headline.propulsor_curve(catalogue, d["propulsor"])
    flight = {"rotors": int(d["rotors"]), "density": float(atmosphere.air_density(altitude, temperature_offset)),
              "diameter": to_si(curve["diameter_in"], "in"), "curve": (curve["thrusts"], curve["powers"]), "options": o}
    return _assemble(packs, result, flight)


def _check_match(rows: Mapping[str, Any], result: Mapping[str, Any], cells: int, o: SizingOptions, file: str,
                 catalogue: Catalogue) -> None:
    """Mismatched parts: generator against engine speed, bus against the propulsor's voltage and the generator's cells."""
    slacks = result["slacks"]
    gen, eng, rotor = (rows[k]["name"] for k in ("generator", "engine", "propulsor"))
    if not (slacks["generator_speed_low"] >= 0 and slacks["generator_speed_high"] >= 0):
        found = evaluate.design(headline.catalogue_space(catalogue, result), o, 0)  # the sizing figure
        need = from_si(float(found.figures["generator_speed"]), "rpm")
        best = from_si(o.best_speed_fraction * _rated_speed(rows["engine"])[0], "rpm")
        raise HardwareError(
            f"{file}: generator {gen!r} needs {need:.0f} rpm to hold the bus at {o.held_cell_voltage:g} V per cell in hover; "
            f"engine {eng!r} runs best at {best:.0f} rpm (gear ratio {o.gear_ratio_min:g}-{o.gear_ratio_max:g} within "
            f"{o.speed_tolerance:.0%})")
    if not (slacks["bus_voltage_low"] >= 0 and slacks["bus_voltage_high"] >= 0):
        raise HardwareError(
            f"{file}: battery {rows['battery']['name']!r} gives a {cells}S bus of {cells * o.cell_voltage:.1f} V; propulsor "
            f"{rotor!r} is rated at {float(rows['propulsor']['voltage_v']):g} V (within {o.bus_voltage_tolerance:.0%})")
    limit = rows["generator"].get("max_cells")
    if _given(rows["generator"], "max_cells") and cells > int(limit):
        raise HardwareError(f"{file}: generator {gen!r} is rated for {int(limit)} cells; the bus has {cells}S")


def _headline_hardware(data: Mapping[str, Any], file: str, catalogue: Catalogue, altitude: float,
                       temperature_offset: float) -> Hardware:
    table = {**data["design"], "altitude_m": altitude, "temperature_offset_k": temperature_offset}
    result = headline.evaluate_design({"design": table}, file, catalogue)
    d = headline.HeadlineDesign.from_edge(headline.headline_table(table, file, catalogue))
    o = SizingOptions()
    prop_row = catalogue.get("propulsors", d.propulsor) if d.propulsor else None
    volts = float(prop_row["voltage_v"]) if prop_row is not None else 12 * o.cell_voltage
    cells = max(1, round(volts / o.cell_voltage))
    capacity = d.battery / (cells * o.cell_voltage)  # C per cell string
    packs = [battery_params(cells, 1, capacity, d.battery_c_rate, headline.battery_mass(d), "design file"),
             bus_params(cells, o), propulsor_from_row(prop_row) if prop_row is not None else headline_propulsor(d, volts)]
    if d.hybrid:
        packs += _headline_unit(d, cells * o.cell_voltage, o, altitude, temperature_offset)
    curve = headline.propulsor_curve(catalogue, d.propulsor) if d.propulsor else None
    flight = {"rotors": d.rotors, "density": float(atmosphere.air_density(altitude, temperature_offset)),
              "diameter": headline.diameter(d), "drive_efficiency": d.drive_efficiency,
              "curve": (curve["thrusts"], curve["powers"]) if curve else None, "figure_of_merit": d.figure_of_merit,
              # part_load_fuel 0: the headline form burns its one BSFC at every load (HeadlineDesign.bsfc)
              "options": o.replace(conversion_efficiency=d.conversion_efficiency, soc_window=d.soc_window, part_load_fuel=0,
                                   landing_time=d.landing_time, usable_fuel_fraction=d.usable_fuel_fraction)}
    return _assemble(packs, result, flight)


def _headline_unit(d: Any, bus_voltage: float, o: SizingOptions, altitude: float, temperature_offset: float) -> list:
    """Thesis engine and generator scaled to the headline's continuous generator power."""
    e = _Builder("engine")
    ratio = d.generator_continuous / (o.conversion_efficiency * o.engine_continuous_fraction) / e.template.max_power
    for field in ("max_power", "max_torque", "indicated_torque_scale", "friction_torque", "friction_coefficient",
                  "displacement", "manifold_volume"):
        e.scale(field, ratio, "engine rated power = generator continuous / conversion eff. / continuous fraction")
    e.scale("inertia", ratio ** (5 / 3), "displacement ratio ^ 5/3")
    e.scale("throttle_bore", math.sqrt(ratio), "flow area ~ displacement")
    _fuel_line(e, d.bsfc, "the design's")
    _atmosphere(e, altitude, temperature_offset)
    g = _Builder("generator")
    power, volts = d.generator_continuous / g.template.continuous_power, bus_voltage / 48.0
    g.set("continuous_power", d.generator_continuous, "datasheet", "design file")
    g.scale("kv", volts, "bus voltage over the thesis 48 V at the thesis speed")
    for field in ("resistance", "inductance"):
        g.scale(field, volts**2 / power, "same per-unit impedance: (V/V0)^2 / (P/P0)")
    for field in ("max_current", "rated_current", "no_load_current"):
        g.scale(field, power / volts, "current = power / voltage")
    for field in ("max_power", "mass"):
        g.scale(field, power, "continuous power ratio")
    g.scale("max_voltage", volts, "bus voltage ratio")
    g.scale("inertia", power ** (5 / 3), "mass ratio ^ 5/3")
    return [e.build(), g.build()]


def _assemble(built: list, result: Mapping[str, Any], flight: Mapping[str, Any]) -> Hardware:
    parts, provenance = {}, {}
    for part, notes in [*built, _Builder("rectifier").build()]:
        parts[part.kind] = part
        provenance.update(notes)
    if "propulsor" in parts:
        parts["propulsor"] = prop.at_density(parts["propulsor"], flight["density"])
        for edge in ("thrust_constant_n_per_rad2s2", "torque_constant_nm_per_rad2s2"):
            provenance[f"propulsor.{edge}"] += f"; at the flight's air density {flight['density']:.4g} kg/m^3"
        frame, notes = airframe_params(parts["propulsor"], flight["rotors"], float(result["take_off_mass_kg"]))
        parts["airframe"] = frame
        provenance.update(notes)
    return Hardware(parts, provenance, result, **flight)


__all__ = ["Hardware", "HardwareError", "hover_power", "TEMPLATES", "engine_from_row", "generator_from_row", "battery_params",
           "bus_params", "propulsor_from_row", "airframe_params", "resolve", "load"]
