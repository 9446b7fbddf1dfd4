"""One design's endurance from a design file: headline specs or catalogue names.

Two forms of ``[design]`` table (``hybriddesign evaluate DESIGN.toml``):

- headline specs (:class:`HeadlineDesign`): rotor count, take-off mass, payload,
  fuel, generator continuous power, optionally propeller diameter (or a catalogue
  ``propulsor``), battery energy and mass, BSFC. Without fuel it is a battery-only
  aircraft. Every figure not given takes the documented default of
  its field (the one place the defaults and their sources are stated).
- catalogue names (an ``engine`` and a ``generator`` key): the parts are looked up in
  the catalogue and evaluated by :func:`hybriddesign.sizing.evaluate.design` with the
  full constraint set; an optional ``[options]`` table overrides
  :class:`~hybriddesign.sizing.evaluate.SizingOptions` (edge-unit keys).

:func:`evaluate_file` returns one plain dict (the ``--json`` object): ``endurance_min``,
``hover_power_w``, ``fuel_flow_kg_per_h`` (hybrid), ``take_off_mass_kg``, ``feasible``,
``warnings`` (implausible figures), ``failing`` (every violated constraint, worst first; ``slacks`` holds the relative
margins), ``slacks`` and the mass breakdown (the headline form adds the stated maximum, the
empty mass, the payload and ``defaults``: every figure left out, its value, whether it was
sized to the aircraft, and its source); the catalogue form adds ``cost_usd`` (sum of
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
from typing import Any, ClassVar, Mapping

import numpy as np

from hybriddesign.models import atmosphere, vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import Params, implausible_values, quantity, to_si
from hybriddesign.models.propulsor import air_density
from hybriddesign.sizing.catalogue import Catalogue, CatalogueError, load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions
from hybriddesign.sizing.named_design import (  # noqa: F401  (re-exported: the design-file API lives here)
    CATALOGUE_KEYS, TABLES, catalogue_breakdown, catalogue_space, evaluate_catalogue, failing, finish, propulsor_curve)

_OPTIONS = SizingOptions()  # the sizing defaults the headline defaults share (one source)
_SIZING_DOC = "same default as SizingOptions"
FUEL_DENSITY_KG_PER_L = 0.74  # gasoline (catalogue fuels.csv)
FRAME_LIMIT = 0.5  # largest frame share of the take-off mass the frame model is used for (frame_base_mass + f m_TO)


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
      fuel, 95 % of the fuel usable (the :class:`SizingOptions` assumptions). The size-independent
      1 kg is a large aircraft's: a design whose frame model gives over half its take-off
      mass (below 2.86 kg with these values) is refused rather than flown with a frame heavier
      than everything else (give ``frame_base_mass_kg`` or ``empty_mass_kg`` for a small one).
    - propulsor (motor + propeller) mass ``1.822 kg/m^2 x D^2``: the median of
      ``mass_kg / prop_diameter_in^2`` over the catalogue's 120 propulsor rows
      (1.176e-3 kg/in^2); propeller diameter from a hover disc loading of 88 N/m^2,
      the median of thesis table 3.2 at 50 % throttle (thrust-to-weight 2).
    - hybrid unit: engine-generator set 2.67 kg per kW of continuous generator power
      (thesis sec. 3.3: set about 4 kg; sec. 6.3: 1500 W at medium-high load) plus
      0.5 kg rectifier and mounts (SizingOptions ``power_unit_mass``).
    - battery: 160 Wh/kg where no mass is given (catalogue README: median of the LiPo
      rows with a published mass), 25 C (thesis packs), usable SoC window 0.8 and 20 %
      reserve in battery-only flight; a hybrid's battery must land it after an engine
      or generator failure: a 40 s hold, then a descent from 120 m at 1.5 m/s at hover
      power (SizingOptions; :func:`vehicle.landing_energy`).

    Defaults of the figures a spec sheet leaves out (each reported in ``defaults``):

    - ``generator_continuous_w`` of a hybrid: ``generator_margin`` (1.5) x the hover
      power at the stated take-off mass; the sizing search asks the unit to sustain
      climb at 2 m/s and cruise at 10 m/s, 1.1-1.4 x hover for disc loadings of
      50-300 N/m^2 (:func:`vehicle.climb_power_ratio`, :func:`vehicle.cruise_power_ratio`).
    - ``battery_wh`` of a hybrid: ``backup_time`` (300 s) of hover at the stated take-off
      mass over the usable window (the five-minute battery backup Skyfront states for
      its Perimeter 8 hybrid, https://www.inverse.com/innovation/what-is-the-drone-flight-time-record-skyfront-perimeter-8).
    - ``battery_wh`` of a battery-only aircraft: the battery takes the stated take-off
      mass left over by the other items (eq. 3.3 closed on the stated mass) at
      ``battery_specific_energy``.
    - ``empty_mass_kg`` (the maker's empty mass: airframe, propulsors, avionics, power
      unit and battery, without fuel and payload) replaces the item models above when given.

    Payload and take-off mass: ``takeoff_mass_kg`` is the (maximum) take-off mass the
    aircraft is built for, fuel and payload included; it sizes the default propellers
    (disc loading). The mass flown is what the items add up to (eq. 3.3:
    frame, propulsors, avionics, power unit, fuel and fuel system, battery, payload), so
    a larger payload flies shorter; ``mass_closure`` (stated over flown, minus 1) fails
    when the items exceed the stated mass. The empty mass is what remains of the flown
    mass without payload and fuel. A payload plus fuel above the stated take-off mass
    is refused.

    Hybrid endurance counts the fuel only (with burn-off, eq. 3.3 mass falling); the
    battery is the landing reserve. Battery-only endurance is at constant mass.
    """

    label: ClassVar[str] = "design"

    takeoff_mass: float = quantity("kg", 0.0, ge=0, doc="maximum take-off mass, fuel and payload included (required)")
    rotors: int = quantity("count", 6, ge=3, le=16, integer=True, doc="number of rotors")
    payload: float = quantity("kg", 0.0, ge=0, doc="payload mass")
    fuel: float = quantity("kg", 0.0, ge=0, doc="fuel mass (give fuel_kg or fuel_l); 0: battery-only")
    generator_continuous: float = quantity("w", 0.0, ge=0, doc="continuous generator power; 0: generator_margin x hover")
    prop_diameter: float = quantity("in", 0.0, ge=0, doc="propeller diameter; 0: from disc_loading")
    battery: float = quantity("wh", 0.0, ge=0, doc="rated battery energy; 0: backup_time (hybrid) or the mass left")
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
    cruise_height: float = quantity("m", _OPTIONS.cruise_height, ge=0, doc=_SIZING_DOC)
    descent_rate: float = quantity("m_per_s", _OPTIONS.descent_rate, gt=0, doc=_SIZING_DOC)
    descent_power_fraction: float = quantity("1", _OPTIONS.descent_power_fraction, gt=0, le=2, doc=_SIZING_DOC)
    generator_margin: float = quantity("1", 1.5, ge=1, doc="default generator power over hover power at take-off mass")
    backup_time: float = quantity("s", 300.0, gt=0, doc="default hybrid battery: hover time (Skyfront Perimeter 8: 5 min)")
    empty_mass: float = quantity("kg", 0.0, ge=0, doc="maker's empty mass with battery; 0: from the item models")
    altitude: float = quantity("m", 0.0, ge=0, le=11000, doc="hover altitude (ISA)")
    temperature_offset: float = quantity("k", 0.0, ge=-40, le=40, doc="deviation from the ISA temperature (models.atmosphere)")

    def _check(self) -> None:
        if self.takeoff_mass <= 0:
            raise ValueError("design.takeoff_mass_kg is required: expected a number > 0 (kg, with fuel and payload)")
        if self.payload + self.fuel > self.takeoff_mass:
            raise ValueError(f"design.payload_kg = {self.payload:g} with fuel {self.fuel:g} kg exceeds design.takeoff_mass_kg"
                             f" = {self.takeoff_mass:g}: the take-off mass includes payload and fuel")
        if self.fuel == 0 and self.generator_continuous > 0:
            raise ValueError(f"generator_continuous_w = {self.generator_continuous:g} with fuel 0: a generator needs "
                             "fuel_kg > 0 (a battery-only aircraft has neither)")
        if not self.hybrid and self.battery <= 0 and self.empty_mass > 0:
            raise ValueError("a battery-only design with empty_mass_kg needs battery_wh > 0 (its battery is in that mass)")
        if self.propulsor and self.prop_diameter > 0:
            raise ValueError(f"give either propulsor = {self.propulsor!r} or prop_diameter_in, not both")
        frame = self.frame_base_mass + self.frame_fraction * self.takeoff_mass
        if self.empty_mass == 0 and frame > FRAME_LIMIT * self.takeoff_mass:
            raise ValueError(
                f"design.takeoff_mass_kg = {self.takeoff_mass:g}: the frame model (frame_base_mass_kg "
                f"{self.frame_base_mass:g} + frame_fraction {self.frame_fraction:g} x take-off mass) gives a "
                f"{frame:.3g} kg frame, over {FRAME_LIMIT:.0%} of the aircraft; it holds from "
                f"{self.frame_base_mass / (FRAME_LIMIT - self.frame_fraction):.3g} kg: set a smaller "
                "frame_base_mass_kg (or the maker's empty_mass_kg) for a small aircraft")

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


def mass_breakdown(d: HeadlineDesign, curve: Mapping[str, Any] | None) -> tuple[float, dict[str, float]]:
    """Flown take-off mass and the masses eq. 3.3 sums, kg (:func:`vehicle.mass_closure` of the items).

    With ``empty_mass`` the items are the maker's empty mass, the fuel and the payload.
    """
    if d.empty_mass > 0:
        parts = {"empty": d.empty_mass, "fuel": d.fuel, "payload": d.payload}
        return sum(parts.values()), parts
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
    return vehicle.mass_closure(parts, d.frame_base_mass, d.frame_fraction)


def hover_power(d: HeadlineDesign, curve: Mapping[str, Any] | None, mass: Any) -> Any:
    """Electrical hover power of all rotors at ``mass`` kg, W: the test curve, else momentum theory."""
    test = (curve["thrusts"], curve["powers"]) if curve is not None else None
    thrust = vehicle.thrust_per_rotor(mass, d.rotors)
    rho = air_density(d.altitude, d.temperature_offset)
    return d.rotors * vehicle.propulsor_power(thrust, rho, test, diameter(d), d.figure_of_merit,
                                              d.drive_efficiency)


def propulsor_row(d: HeadlineDesign, volts: float) -> dict[str, Any]:
    """Catalogue-row figures for a headline design without a named propulsor: its diameter and item mass
    (``propulsor_specific_mass D^2``), full thrust ``thrust_to_weight`` x the hover thrust at take-off mass and half
    of it, with the input powers of :func:`hover_power`'s momentum theory in a test's air (ISA sea level)."""
    full, size = _OPTIONS.thrust_to_weight * vehicle.thrust_per_rotor(d.takeoff_mass, d.rotors), diameter(d)

    def power(thrust: float) -> float:
        return float(vehicle.propulsor_power(thrust, air_density(0.0), None, size, d.figure_of_merit, d.drive_efficiency))

    return {"voltage_v": volts, "prop_diameter_in": size / 0.0254, "mass_kg": d.propulsor_specific_mass * size**2,
            "thrust_100pct_n": full, "input_power_100pct_w": power(full),
            "thrust_50pct_n": full / 2, "input_power_50pct_w": power(full / 2)}


def with_defaults(d: HeadlineDesign, curve: Mapping[str, Any] | None) -> tuple[HeadlineDesign, dict[str, float]]:
    """``d`` with the spec-sheet defaults of :class:`HeadlineDesign` filled in, and those figures (edge units)."""
    filled: dict[str, float] = {}
    hover = float(hover_power(d, curve, d.takeoff_mass))
    if d.hybrid and d.generator_continuous == 0:
        filled["generator_continuous_w"] = d.generator_margin * hover
    if d.battery == 0 and d.hybrid:
        filled["battery_wh"] = hover * d.backup_time / d.soc_window / 3600.0
    elif d.battery == 0:
        rest, _ = mass_breakdown(d.replace(battery_mass=0.0), curve)
        left = (d.takeoff_mass - rest) * (1.0 - d.frame_fraction)
        if left <= 0:
            raise ValueError(f"design.takeoff_mass_kg = {d.takeoff_mass:g} leaves no mass for the default battery "
                             f"(the other items close at {rest:.3g} kg): give battery_wh")
        filled.update(battery_mass_kg=left, battery_wh=left * d.battery_specific_energy / 3600.0)
    return (HeadlineDesign.from_edge(filled, base=d) if filled else d), filled


def evaluate_headline(d: HeadlineDesign, curve: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Endurance, hover power, fuel flow and constraint slacks of a headline design.

    Everything is evaluated at the flown mass (the closure of the items, payload
    included; see :class:`HeadlineDesign`). ``curve`` (a catalogue propulsor:
    ``thrusts``, ``powers`` at 50/75/100 %, N and W, and ``mass`` kg) replaces
    momentum theory. Constraints: ``hover`` (full thrust over weight, with a named
    propulsor), ``hover_power`` (generator continuous power, lapsed with the engine's
    power at altitude and temperature, or battery power at its C rate, over hover power),
    ``mass_closure`` (stated take-off mass over the flown
    mass), ``landing_reserve`` (hybrid: battery energy for ``landing_time`` of hover).
    """
    d, filled = with_defaults(d, curve)
    n, rho = d.rotors, air_density(d.altitude, d.temperature_offset)
    m0, masses = mass_breakdown(d, curve)
    test = (curve["thrusts"], curve["powers"]) if curve is not None else None

    def power(mass):  # electrical, all rotors, W
        return hover_power(d, curve, mass)

    hover = float(power(m0))
    energy = vehicle.battery_energy(d.battery, d.soc_window)  # usable, J
    slacks: dict[str, float] = {}
    if test is not None:
        slacks["hover"] = n * vehicle.density_scaled_curve(*test, rho)[0][2] / (m0 * GRAVITY) - 1
    lapse = atmosphere.power_lapse(d.altitude, d.temperature_offset)  # DIN 70020; the engine is rated for the generator
    source = d.generator_continuous * min(1.0, lapse) if d.hybrid else d.battery_c_rate * d.battery / 3600.0
    slacks["hover_power"] = source / hover - 1.0
    slacks["mass_closure"] = round(d.takeoff_mass / m0 - 1.0, 12)  # 1e-12: a default battery closes it up to round-off
    out: dict[str, Any] = {"form": "headline", "aircraft": "hybrid" if d.hybrid else "battery-only",
                           "take_off_mass_kg": m0, "max_take_off_mass_kg": d.takeoff_mass,
                           "empty_mass_kg": m0 - d.payload - d.fuel, "payload_kg": d.payload, "hover_power_w": hover,
                           "prop_diameter_in": curve["diameter_in"] if curve else diameter(d) / 0.0254,
                           "defaults": filled}
    if d.hybrid:
        landing = vehicle.landing_energy(hover, d.cruise_height, d.descent_rate, d.descent_power_fraction, d.landing_time)
        if landing > 0:
            slacks["landing_reserve"] = energy / landing - 1.0
        def flow(mass):  # kg/s at mass kg (eq. 3.2: linear in electrical load)
            return vehicle.fuel_flow(power(mass), d.bsfc, d.conversion_efficiency)

        seconds = vehicle.endurance_quadrature(flow, m0, d.usable_fuel_fraction * d.fuel)
        out["fuel_flow_kg_per_h"] = float(flow(m0)) * 3600.0
    else:
        seconds = vehicle.battery_endurance(energy, hover, d.battery_reserve)
    out["endurance_min"] = float(seconds) / 60.0
    return finish(out, slacks, {f"{k}_kg": v for k, v in masses.items()})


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


def evaluate_design(data: Mapping[str, Any], file: str = "<design>", catalogue: Catalogue | None = None,
                    air: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Evaluate a design mapping (``{"design": {...}, "options": {...}}``); see the module doc.

    ``air`` (``altitude_m``, ``temperature_offset_k``) overrides the file's atmosphere:
    the headline form's ``[design]`` figures, the catalogue form's ``[options]``.

    The result's ``warnings`` lists every :class:`~hybriddesign.models.params.ImplausibleValue`
    (a figure inside its hard range but outside the plausible one), in order, once each.
    """
    with implausible_values() as found:
        result = _evaluate(data, file, catalogue, dict(air or {}))
    return {**result, "warnings": found}


def _evaluate(data: Mapping[str, Any], file: str, catalogue: Catalogue | None, air: dict) -> dict[str, Any]:
    table = dict(data["design"])
    if catalogue is None:
        try:
            catalogue = load_catalogue()
        except CatalogueError as exc:  # names file, row and column of each bad cell
            raise DesignError(f"{exc}") from None
    try:
        if "engine" in table or "generator" in table:
            return _catalogue_form(table, {**data.get("options", {}), **air}, file, catalogue)
        if "options" in data:
            raise DesignError(f"{file}: [options] applies to the catalogue form; put headline defaults in [design]")
        return _headline_form({**table, **air}, file, catalogue)
    except KeyError as exc:  # unknown catalogue names and keys carry their closest matches
        raise DesignError(f"{file}: design: {exc.args[0]}") from None
    except (ValueError, TypeError) as exc:
        if isinstance(exc, DesignError):
            raise
        raise DesignError(f"{file}: design: {exc}") from None


def evaluate_file(path: str | Path, catalogue: Catalogue | None = None,
                  air: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Read and evaluate a design file (see the module doc for the two forms and :func:`evaluate_design` for ``air``)."""
    return evaluate_design(read_design(path), str(path), catalogue, air)


def _headline_form(table: dict[str, Any], file: str, catalogue: Catalogue) -> dict[str, Any]:
    table = headline_table(table, file, catalogue)
    d = HeadlineDesign.from_edge(table)
    curve = propulsor_curve(catalogue, d.propulsor) if d.propulsor else None
    result = evaluate_headline(d, curve)
    fields, derived = HeadlineDesign.edge_fields(), result["defaults"]
    result["defaults"] = {k: {"value": derived.get(k, v), "derived": k in derived, "source": fields[k].metadata.get("doc", "")}
                          for k, v in d.to_edge().items() if k not in table and k != "propulsor"}
    return result


def headline_table(table: Mapping[str, Any], file: str, catalogue: Catalogue) -> dict[str, Any]:
    """A headline-form design table as :class:`HeadlineDesign` edge fields: a named catalogue pack
    (x ``battery_packs``) becomes its energy, mass and C rate, ``fuel_l`` becomes ``fuel_kg``."""
    table = dict(table)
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
    return table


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
    "DesignError", "HeadlineDesign", "diameter", "battery_mass", "mass_breakdown", "evaluate_headline", "failing",
    "propulsor_curve", "catalogue_space", "catalogue_breakdown", "evaluate_catalogue", "read_design",
    "evaluate_design", "evaluate_file", "to_json",
]
