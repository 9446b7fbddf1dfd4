"""One design's endurance from a design file: headline specs or catalogue names.

Two forms of ``[design]`` table (``hybriddesign evaluate DESIGN.toml``):

- headline specs (:class:`HeadlineDesign`): rotor count, take-off mass, payload,
  fuel, generator continuous power, optionally propeller diameter (or a catalogue
  ``propulsor``), battery energy and mass, BSFC. Without fuel and generator it is a
  battery-only aircraft. Every figure not given takes the documented default of
  its field (the one place the defaults and their sources are stated).
- catalogue names (an ``engine`` and a ``generator`` key): the parts are looked up in
  the catalogue and evaluated by :func:`hybriddesign.sizing.evaluate.design` with the
  full constraint set; an optional ``[options]`` table overrides
  :class:`~hybriddesign.sizing.evaluate.SizingOptions` (edge-unit keys).

:func:`evaluate_file` returns one plain dict (the ``--json`` object): ``endurance_min``,
``hover_power_w``, ``fuel_flow_kg_per_h`` (hybrid), ``take_off_mass_kg``, ``feasible``,
``failing``, ``slacks`` and the mass breakdown; the catalogue form adds ``cost_usd`` (sum of
the parts' prices; ``null`` if one has none) and ``priced_parts`` (part kinds with a price, of 4). A design that cannot hover is an
answer (``feasible: false`` and the failing constraint), not an exception; a bad file
raises :class:`DesignError` naming the file, key and what was expected.
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hybriddesign.models import vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import Params, quantity, to_si
from hybriddesign.models.propulsor import air_density
from hybriddesign.sizing.catalogue import Catalogue, CatalogueError, load_catalogue
from hybriddesign.sizing.design import Design
from hybriddesign.sizing.evaluate import SizingOptions, design, part_masses, prepared_fields
from hybriddesign.sizing.space import SizingSpace

_OPTIONS = SizingOptions()  # the sizing defaults the headline defaults share (one source)
_SIZING_DOC = "same default as SizingOptions"
FUEL_DENSITY_KG_PER_L = 0.74  # gasoline (catalogue fuels.csv)
CATALOGUE_KEYS = ("propulsor", "rotors", "battery", "battery_series", "battery_parallel", "engine", "generator",
                  "fuel_kg", "fuel_l", "payload_kg")
TABLES = {"propulsor": "propulsors", "battery": "batteries", "engine": "engines", "generator": "generators"}


class DesignError(ValueError):
    """A design file that cannot be read as a design (names file, key and the expected form)."""


@dataclass(frozen=True)
class HeadlineDesign(Params):
    """A design given by headline figures; every default is documented on its field.

    Modelling defaults (sources):

    - figure of merit 0.70 x motor/ESC efficiency 0.85 = 0.595 (momentum theory, sec.
      3.9): the electrical hover power is ``T^1.5 / sqrt(2 rho A) / (FM eta)``; 0.595 is
      the median of ideal over electrical power at the 50 % throttle points of thesis
      table 3.2 (0.52-0.66 over 18-30 in). The sizing search's momentum fallback
      (SizingOptions: 0.65 x 0.8 = 0.52) is the more conservative choice.
    - efficiency chain engine shaft -> DC bus 0.76 (generator + rectifier, thesis sec.
      6.2: 1500 W electrical from 1980 W mechanical); BSFC 673 g/kWh (thesis G320RC,
      sec. 6.2.1: 30 ml/min at 1500 W electrical), fuel density 0.74 kg/l (catalogue
      ``fuels.csv``).
    - frame mass ``1 kg + 0.15 m_TO``, avionics 0.3 kg, fuel system 0.15 kg per kg of
      fuel, 95 % of the fuel usable (the :class:`SizingOptions` assumptions).
    - propulsor (motor + propeller) mass ``1.822 kg/m^2 x D^2``: the median of
      ``mass_kg / prop_diameter_in^2`` over the catalogue's 120 propulsor rows
      (1.176e-3 kg/in^2); propeller diameter from a hover disc loading of 88 N/m^2,
      the median of thesis table 3.2 at 50 % throttle (thrust-to-weight 2).
    - hybrid unit: engine-generator set 2.67 kg per kW of continuous generator power
      (thesis sec. 3.3: set about 4 kg; sec. 6.3: 1500 W at medium-high load) plus
      0.5 kg rectifier and mounts (SizingOptions ``power_unit_mass``).
    - battery: 160 Wh/kg where no mass is given (catalogue README: median of the LiPo
      rows with a published mass), 25 C (thesis packs), usable SoC window 0.8 and 20 %
      reserve in battery-only flight, and in a hybrid 120 s of hover on the battery
      alone after a generator failure (SizingOptions).

    Hybrid endurance counts the fuel only (with burn-off, eq. 3.3 mass falling); the
    battery is the landing reserve. Battery-only endurance is at constant mass.
    """

    takeoff_mass: float = quantity("kg", 0.0, ge=0, doc="take-off mass including fuel and payload (required)")
    rotors: int = quantity("count", 6, ge=3, le=16, integer=True, doc="number of rotors")
    payload: float = quantity("kg", 0.0, ge=0, doc="payload mass")
    fuel: float = quantity("kg", 0.0, ge=0, doc="fuel mass (give fuel_kg or fuel_l); 0: battery-only")
    generator_continuous: float = quantity("w", 0.0, ge=0, doc="continuous electrical power of the generator; 0: none")
    prop_diameter: float = quantity("in", 0.0, ge=0, doc="propeller diameter; 0: from disc_loading")
    battery: float = quantity("wh", 0.0, ge=0, doc="rated battery energy (battery_wh); 0: no battery")
    battery_mass: float = quantity("kg", 0.0, ge=0, doc="battery mass; 0: battery_wh / battery_specific_energy")
    bsfc: float = quantity("g_per_kwh", to_si(673.0, "g_per_kwh"), gt=0, doc="thesis G320RC, sec. 6.2.1 (catalogue engines.csv)")
    propulsor: str = ""  # catalogue propulsor name: its test curve, thrust and mass replace momentum theory
    # (in a file, ``battery = "<catalogue name>"`` with ``battery_packs = N`` sets battery_wh, _mass_kg and _c_rate)
    fuel_density: float = quantity("kg_per_l", to_si(FUEL_DENSITY_KG_PER_L, "kg_per_l"), gt=0, doc="gasoline (fuels.csv)")
    figure_of_merit: float = quantity("1", 0.70, gt=0, le=1, doc="with drive_efficiency: thesis table 3.2")
    drive_efficiency: float = quantity("1", 0.85, gt=0, le=1, doc="motor x ESC; with figure_of_merit: table 3.2")
    conversion_efficiency: float = quantity("1", _OPTIONS.conversion_efficiency, gt=0, le=1, doc=_SIZING_DOC)
    disc_loading: float = quantity("pa", 88.0, gt=0, doc="median of thesis table 3.2 at 50 % throttle")
    propulsor_specific_mass: float = quantity("kg_per_m2", 1.822, gt=0, doc="motor + prop mass / D^2, catalogue median")
    frame_base_mass: float = quantity("kg", _OPTIONS.frame_base_mass, ge=0, doc=_SIZING_DOC)
    frame_fraction: float = quantity("1", _OPTIONS.frame_fraction, ge=0, lt=1, doc=_SIZING_DOC)
    avionics_mass: float = quantity("kg", _OPTIONS.avionics_mass, ge=0, doc=_SIZING_DOC)
    power_unit_mass: float = quantity("kg", _OPTIONS.power_unit_mass, ge=0, doc=_SIZING_DOC)
    unit_specific_mass: float = quantity("kg_per_kw", to_si(2.67, "kg_per_kw"), ge=0, doc="thesis set 4 kg / 1.5 kW")
    fuel_system_fraction: float = quantity("1", _OPTIONS.fuel_system_fraction, ge=0, doc=_SIZING_DOC)
    usable_fuel_fraction: float = quantity("1", _OPTIONS.usable_fuel_fraction, gt=0, le=1, doc=_SIZING_DOC)
    battery_specific_energy: float = quantity("wh_per_kg", to_si(160.0, "wh_per_kg"), gt=0, doc="catalogue LiPo median")
    battery_c_rate: float = quantity("1", 25.0, gt=0, doc="thesis packs (25 C)")
    soc_window: float = quantity("1", _OPTIONS.soc_window, gt=0, le=1, doc=_SIZING_DOC)
    battery_reserve: float = quantity("1", _OPTIONS.battery_reserve, ge=0, lt=1, doc=_SIZING_DOC)
    landing_time: float = quantity("s", _OPTIONS.landing_time, ge=0, doc=_SIZING_DOC)
    altitude: float = quantity("m", 0.0, ge=0, le=11000, doc="hover altitude (ISA)")

    def _check(self) -> None:
        if self.takeoff_mass <= 0:
            raise ValueError("design.takeoff_mass_kg is required: expected a number > 0 (kg, with fuel and payload)")
        if (self.fuel > 0) != (self.generator_continuous > 0):
            raise ValueError(
                f"fuel = {self.fuel:g} kg and generator_continuous_w = {self.generator_continuous:g}: a hybrid needs "
                "both > 0, a battery-only aircraft neither"
            )
        if not self.hybrid and self.battery <= 0:
            raise ValueError("battery-only design needs battery_wh > 0")
        if self.propulsor and self.prop_diameter > 0:
            raise ValueError(f"give either propulsor = {self.propulsor!r} or prop_diameter_in, not both")

    @property
    def hybrid(self) -> bool:
        return self.fuel > 0


def diameter(d: HeadlineDesign) -> float:
    """Propeller diameter, m: given, or from the default hover disc loading ``T / A``."""
    if d.prop_diameter > 0:
        return d.prop_diameter
    thrust = vehicle.thrust_per_rotor(d.takeoff_mass, d.rotors)
    return math.sqrt(4.0 * thrust / (math.pi * d.disc_loading))


def battery_mass(d: HeadlineDesign) -> float:
    """Battery mass, kg: given, or rated energy over the default specific energy."""
    return d.battery_mass if d.battery_mass > 0 else d.battery / d.battery_specific_energy


def mass_breakdown(d: HeadlineDesign, curve: Mapping[str, Any] | None) -> dict[str, float]:
    """The masses eq. 3.3 sums, kg (:func:`vehicle.mass_closure` at the declared take-off mass)."""
    each = curve["mass"] if curve is not None else d.propulsor_specific_mass * diameter(d) ** 2
    parts = {
        "propulsors": d.rotors * each,
        "avionics": d.avionics_mass,
        "engine_generator": d.unit_specific_mass * d.generator_continuous,
        "power_unit": d.power_unit_mass if d.hybrid else 0.0,
        "fuel": d.fuel,
        "fuel_system": d.fuel_system_fraction * d.fuel,
        "battery": battery_mass(d),
        "payload": d.payload,
    }
    return vehicle.mass_closure(parts, d.frame_base_mass, d.frame_fraction, take_off=d.takeoff_mass)[1]


def evaluate_headline(d: HeadlineDesign, curve: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Endurance, hover power, fuel flow and constraint slacks of a headline design.

    ``curve`` (a catalogue propulsor: ``thrusts``, ``powers`` at 50/75/100 %, N and W,
    and ``mass`` kg) replaces momentum theory. Constraints, in order: ``hover`` (full
    thrust over weight, with a named propulsor), ``hover_power`` (generator continuous
    power, or battery power at its C rate, over hover power), ``mass_closure``
    (take-off mass over the sum of the listed masses), ``landing_reserve`` (hybrid:
    battery energy for ``landing_time`` of hover).
    """
    n, m0, rho = d.rotors, d.takeoff_mass, air_density(d.altitude)
    test = (curve["thrusts"], curve["powers"]) if curve is not None else None

    def power(mass):  # electrical, all rotors, W: the test curve, else momentum theory with d's efficiencies
        thrust = vehicle.thrust_per_rotor(mass, n)
        return n * vehicle.propulsor_power(thrust, rho, test, diameter(d), d.figure_of_merit, d.drive_efficiency)

    hover = float(power(m0))
    masses = mass_breakdown(d, curve)
    energy = vehicle.battery_energy(d.battery, d.soc_window)  # usable, J
    slacks: dict[str, float] = {}
    if test is not None:
        slacks["hover"] = n * vehicle.density_scaled_curve(*test, rho)[0][2] / (m0 * GRAVITY) - 1
    source = d.generator_continuous if d.hybrid else d.battery_c_rate * d.battery / 3600.0
    slacks["hover_power"] = source / hover - 1.0
    slacks["mass_closure"] = m0 / sum(masses.values()) - 1.0
    out: dict[str, Any] = {"form": "headline", "aircraft": "hybrid" if d.hybrid else "battery-only",
                           "take_off_mass_kg": m0, "hover_power_w": hover,
                           "prop_diameter_in": curve["diameter_in"] if curve else diameter(d) / 0.0254}
    if d.hybrid:
        if d.landing_time > 0:
            slacks["landing_reserve"] = energy / (hover * d.landing_time) - 1.0
        def flow(mass):  # kg/s at mass kg (eq. 3.2: linear in electrical load)
            return vehicle.fuel_flow(power(mass), d.bsfc, d.conversion_efficiency)

        seconds = vehicle.endurance_quadrature(flow, m0, d.usable_fuel_fraction * d.fuel)
        out["fuel_flow_kg_per_h"] = float(flow(m0)) * 3600.0
    else:
        seconds = vehicle.battery_endurance(energy, hover, d.battery_reserve)
    out["endurance_min"] = float(seconds) / 60.0
    return _finish(out, slacks, {f"{k}_kg": v for k, v in masses.items()})


def _finish(out: dict[str, Any], slacks: Mapping[str, float], masses: Mapping[str, float]) -> dict[str, Any]:
    failing = next((k for k, s in slacks.items() if not s >= 0), None)
    out.update(feasible=failing is None, failing=failing, slacks={k: float(v) for k, v in slacks.items()},
               mass_breakdown=dict(masses))
    return out


def propulsor_curve(catalogue: Catalogue, name: str) -> dict[str, Any]:
    """Test curve (N, W at 50/75/100 %), mass (kg) and diameter (in) of a catalogue propulsor row."""
    row = catalogue.get("propulsors", name)
    return {"thrusts": tuple(float(row[f"thrust_{p}pct_n"]) for p in (50, 75, 100)),
            "powers": tuple(float(row[f"input_power_{p}pct_w"]) for p in (50, 75, 100)),
            "mass": float(row["mass_kg"]), "diameter_in": float(row["prop_diameter_in"])}


def catalogue_space(catalogue: Catalogue, choice: Mapping[str, Any]) -> SizingSpace:
    """The one-candidate sizing space of named parts, counts, fuel and payload (kg)."""
    tables = {}
    for role, table in TABLES.items():
        row = catalogue.get(table, choice[role])  # KeyError with the closest names
        frame = catalogue.table(table)
        tables[role] = frame[frame["name"] == row["name"]]
    return SizingSpace.from_tables(
        tables, rotor_counts=(choice["rotors"],), battery_series=(choice["battery_series"],),
        battery_parallel=(choice["battery_parallel"],), fuel_masses=(choice["fuel_kg"],),
        payloads=(choice["payload_kg"],))


def catalogue_breakdown(space: SizingSpace, found: Design, o: SizingOptions) -> tuple[dict[str, float], dict[str, float]]:
    """Mass terms of eq. 3.3 (kg) and sustainable powers (W) of a one-candidate space.

    The masses are those :func:`~hybriddesign.sizing.evaluate.candidate_figures` closes
    (:func:`~hybriddesign.sizing.evaluate.part_masses`; their total is the design's
    take-off mass); the powers are what the parts can
    give: generator continuous (current x bus voltage), engine continuous electrical
    (``engine_continuous_fraction x conversion_efficiency x max power``) and the
    battery at its C rate.
    """
    v = {k: float(np.ravel(a)[0]) for axis in space.axes for k, a in prepared_fields(axis, o).items()}
    bus = found.figures["bus_voltage"]
    _, masses = vehicle.mass_closure(part_masses(v, o), o.frame_base_mass, o.frame_fraction)
    powers = {
        "generator_continuous": v["generator_continuous_current"] * bus,
        "engine_continuous": o.engine_continuous_fraction * o.conversion_efficiency * v["engine_power"],
        "battery": v["c_rate"] * found.battery_parallel * v["capacity"] / 3600.0 * bus,
    }
    return masses, powers


def evaluate_catalogue(choice: Mapping[str, Any], options: SizingOptions, catalogue: Catalogue) -> dict[str, Any]:
    """A design named by catalogue parts, evaluated with the full sizing constraint set."""
    space = catalogue_space(catalogue, choice)
    found = design(space, options, 0)
    masses, _ = catalogue_breakdown(space, found, options)
    row = catalogue.get("engines", choice["engine"])
    bsfc = to_si(float(row["bsfc_g_per_kwh"]), "g_per_kwh")
    flat = found.to_dict()
    flow = vehicle.fuel_flow(found.figures["hover_power"], bsfc, options.conversion_efficiency, options.idle_fuel_flow)
    out = {"form": "catalogue", "aircraft": "hybrid", **{k: flat[k] for k in CATALOGUE_KEYS if k in flat},
           "fuel_kg": flat["fuel_mass_kg"], "take_off_mass_kg": flat["take_off_mass_kg"],
           "hover_power_w": flat["hover_power_w"], "endurance_min": flat["endurance_min"],
           "battery_only_endurance_min": flat["battery_only_endurance_min"], "fuel_flow_kg_per_h": float(flow) * 3600.0,
           "cost_usd": flat["cost_usd"], "priced_parts": int(flat["priced_parts"])}
    return _finish(out, found.slacks, {f"{k}_kg": v for k, v in masses.items()})


def to_json(result: Mapping[str, Any]) -> str:
    """The result as one JSON object; non-finite numbers (an unknown figure) become ``null``."""

    def plain(value: Any) -> Any:
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (float, np.floating)):
            return float(value) if math.isfinite(value) else None
        if isinstance(value, np.integer):
            return int(value)
        return value

    return json.dumps(plain(result), allow_nan=False)


# ---------------------------------------------------------------- reading design files


def read_design(path: str | Path) -> dict[str, Any]:
    """The TOML of a design file; unreadable or malformed files raise :class:`DesignError`."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise DesignError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DesignError(f"{path}: not valid TOML: {exc}") from None
    _known_keys(data, ("design", "options"), f"{path}", "top-level key")
    if not isinstance(data.get("design"), dict):
        raise DesignError(f"{path}: expected a [design] table")
    return data


def evaluate_design(data: Mapping[str, Any], file: str = "<design>", catalogue: Catalogue | None = None) -> dict[str, Any]:
    """Evaluate a design mapping (``{"design": {...}, "options": {...}}``); see the module doc."""
    table = dict(data["design"])
    if catalogue is None:
        try:
            catalogue = load_catalogue()
        except CatalogueError as exc:  # names file, row and column of each bad cell
            raise DesignError(f"{exc}") from None
    try:
        if "engine" in table or "generator" in table:
            return _catalogue_form(table, data.get("options", {}), file, catalogue)
        if "options" in data:
            raise DesignError(f"{file}: [options] applies to the catalogue form; put headline defaults in [design]")
        return _headline_form(table, file, catalogue)
    except KeyError as exc:  # unknown catalogue names and keys carry their closest matches
        raise DesignError(f"{file}: design: {exc.args[0]}") from None
    except (ValueError, TypeError) as exc:
        if isinstance(exc, DesignError):
            raise
        raise DesignError(f"{file}: design: {exc}") from None


def evaluate_file(path: str | Path, catalogue: Catalogue | None = None) -> dict[str, Any]:
    """Read and evaluate a design file (see the module doc for the two forms)."""
    return evaluate_design(read_design(path), str(path), catalogue)


def _headline_form(table: dict[str, Any], file: str, catalogue: Catalogue) -> dict[str, Any]:
    _known_keys(table, [*HeadlineDesign.edge_fields(), "fuel_l", "battery", "battery_packs"], f"{file}: design", "key")
    if "fuel_kg" in table and "fuel_l" in table:
        raise DesignError(f"{file}: design: give fuel_kg or fuel_l, not both")
    if "battery" in table:  # a catalogue pack (x battery_packs) gives energy, mass and C rate
        given = [k for k in ("battery_wh", "battery_mass_kg", "battery_c_rate") if k in table]
        if given:
            raise DesignError(f"{file}: design: battery = {table['battery']!r} already sets {', '.join(given)}")
        row, packs = catalogue.get("batteries", table.pop("battery")), table.pop("battery_packs", 1)
        if isinstance(packs, bool) or not isinstance(packs, int) or packs < 1:
            raise DesignError(f"{file}: design.battery_packs = {packs!r}: expected a positive integer")
        table.update(battery_wh=packs * float(row["energy_wh"]), battery_mass_kg=packs * float(row["mass_kg"]),
                     battery_c_rate=float(row["c_rating"]))
    elif "battery_packs" in table:
        raise DesignError(f"{file}: design: battery_packs needs battery = <catalogue name>")
    if "fuel_l" in table:  # l x kg/l
        density = table.get("fuel_density_kg_per_l", FUEL_DENSITY_KG_PER_L)
        table["fuel_kg"] = _number(table.pop("fuel_l"), file, "fuel_l") * _number(density, file, "fuel_density_kg_per_l")
    d = HeadlineDesign.from_edge(table)
    curve = propulsor_curve(catalogue, d.propulsor) if d.propulsor else None
    return evaluate_headline(d, curve)


def _catalogue_form(table: dict[str, Any], options: Any, file: str, catalogue: Catalogue) -> dict[str, Any]:
    _known_keys(table, CATALOGUE_KEYS, f"{file}: design", "key")
    missing = [k for k in ("propulsor", "rotors", "battery", "engine", "generator") if k not in table]
    if missing:
        raise DesignError(f"{file}: design: catalogue form needs {', '.join(missing)}")
    if "fuel_kg" in table and "fuel_l" in table:
        raise DesignError(f"{file}: design: give fuel_kg or fuel_l, not both")
    if not isinstance(options, dict):
        raise DesignError(f"{file}: options: expected a table of SizingOptions keys")
    sizing = SizingOptions.from_edge(options)
    fuel = (to_si(_number(table["fuel_l"], file, "fuel_l"), "l") * to_si(FUEL_DENSITY_KG_PER_L, "kg_per_l") if "fuel_l" in table
            else _number(table.get("fuel_kg", 1.0), file, "fuel_kg"))
    choice = {**{k: table.get(k, 1) for k in ("battery_series", "battery_parallel")}, **table,
              "fuel_kg": fuel, "payload_kg": _number(table.get("payload_kg", 0.0), file, "payload_kg")}
    for key in ("rotors", "battery_series", "battery_parallel"):
        if isinstance(choice[key], bool) or not isinstance(choice[key], int) or choice[key] < 1:
            raise DesignError(f"{file}: design.{key} = {choice[key]!r}: expected a positive integer")
    return evaluate_catalogue(choice, sizing, catalogue)


def _number(value: Any, file: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise DesignError(f"{file}: design.{key} = {value!r}: expected a number >= 0")
    return float(value)


def _known_keys(table: Mapping[str, Any], known: Any, where: str, what: str) -> None:
    known = list(known)
    for key in table:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise DesignError(f"{where}: unknown {what} {key!r}{hint} (accepted: {', '.join(sorted(known))})")


__all__ = [
    "DesignError", "HeadlineDesign", "diameter", "battery_mass", "mass_breakdown", "evaluate_headline",
    "propulsor_curve", "catalogue_space", "catalogue_breakdown", "evaluate_catalogue", "read_design",
    "evaluate_design", "evaluate_file", "to_json",
]
