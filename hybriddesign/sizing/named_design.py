"""A design named by catalogue parts: its sizing evaluation, mass breakdown and the shared result form.

:func:`evaluate_catalogue` evaluates the parts by :func:`hybriddesign.sizing.evaluate.design`
with the full constraint set; :func:`finish` gives every design result (this form and the
headline form of :mod:`hybriddesign.sizing.headline`) its ``feasible``, ``failing``
(worst first), ``slacks`` and ``mass_breakdown``.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from hybriddesign.models import vehicle
from hybriddesign.sizing import fuel_line
from hybriddesign.sizing.catalogue import Catalogue
from hybriddesign.sizing.design import Design
from hybriddesign.sizing.evaluate import SizingOptions, design, part_masses, prepared_fields
from hybriddesign.sizing.space import SizingSpace

CATALOGUE_KEYS = ("propulsor", "rotors", "battery", "battery_series", "battery_parallel", "engine", "generator",
                  "fuel_kg", "fuel_l", "payload_kg")
TABLES = {"propulsor": "propulsors", "battery": "batteries", "engine": "engines", "generator": "generators"}

def failing(slacks: Mapping[str, float]) -> list[str]:
    """Violated constraints, worst first: undefined (NaN) ones, then by relative margin."""
    bad = [k for k, s in slacks.items() if not s >= 0]
    return sorted(bad, key=lambda k: -math.inf if math.isnan(slacks[k]) else slacks[k])


def finish(out: dict[str, Any], slacks: Mapping[str, float], masses: Mapping[str, float]) -> dict[str, Any]:
    slacks = {k: float(v) for k, v in slacks.items()}
    out.update(feasible=not failing(slacks), failing=failing(slacks), slacks=slacks, mass_breakdown=dict(masses))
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
    v = _fields(space, o)
    bus = found.figures["bus_voltage"]
    _, masses = vehicle.mass_closure(part_masses(v, o), o.frame_base_mass, o.frame_fraction)
    powers = {
        "generator_continuous": v["generator_continuous_current"] * bus,
        "engine_continuous": o.engine_continuous_fraction * o.conversion_efficiency * v["engine_power"],
        "battery": v["c_rate"] * found.battery_parallel * v["capacity"] / 3600.0 * bus,
    }
    return masses, powers


def _fields(space: SizingSpace, o: SizingOptions) -> dict[str, float]:
    """The prepared fields of a one-candidate space as floats."""
    return {k: float(np.ravel(a)[0]) for axis in space.axes for k, a in prepared_fields(axis, o).items()}


def evaluate_catalogue(choice: Mapping[str, Any], options: SizingOptions, catalogue: Catalogue) -> dict[str, Any]:
    """A design named by catalogue parts, evaluated with the full sizing constraint set."""
    space = catalogue_space(catalogue, choice)
    found = design(space, options, 0)
    masses, _ = catalogue_breakdown(space, found, options)
    idle, marginal = fuel_line.line(_fields(space, options), options.part_load_fuel)
    flat = found.to_dict()
    flow = vehicle.fuel_flow(found.figures["hover_power"], marginal, options.conversion_efficiency, idle)
    out = {"form": "catalogue", "aircraft": "hybrid", **{k: flat[k] for k in CATALOGUE_KEYS if k in flat},
           "fuel_kg": flat["fuel_mass_kg"], "take_off_mass_kg": flat["take_off_mass_kg"],
           "hover_power_w": flat["hover_power_w"], "endurance_min": flat["endurance_min"],
           "battery_only_endurance_min": flat["battery_only_endurance_min"], "fuel_flow_kg_per_h": float(flow) * 3600.0,
           "cost_usd": flat["cost_usd"], "priced_parts": int(flat["priced_parts"])}
    return finish(out, found.slacks, {f"{k}_kg": v for k, v in masses.items()})


__all__ = ["CATALOGUE_KEYS", "TABLES", "failing", "finish", "propulsor_curve", "catalogue_space",
           "catalogue_breakdown", "evaluate_catalogue"]
