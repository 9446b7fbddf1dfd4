"""A catalogue engine's part-load fuel line: one rule for the sizing search and the design's simulated engine.

A catalogue row gives one BSFC figure. Its engine (:func:`hardware.engine_from_row`) is the
template Zenoah G320RC's Willans line scaled to the row: the idle flow by the rated-power
ratio, the slope set so that the engine burns the row's BSFC at ``BSFC_LOAD`` of its rated
power (the G320RC's 1980 W of 2400 W, where its figure was measured, thesis sec. 6.2.1).
So the engine burns more per joule at part load: ``m_f = m_idle + P / (eta H_l)``
(:func:`~hybriddesign.models.engine.fuel_mass_flow`). :func:`scaled_line` gives that line on
floats and numpy arrays (one element per catalogue row); :func:`sizing_fields` its two numbers as
the sizing evaluation reads them, :func:`line` the ones a candidate burns by, and
:func:`design_fuel_flow` a sized design's fuel flow at any bus power.
"""

from __future__ import annotations

from typing import Any, Mapping

from hybriddesign import presets
from hybriddesign.models import engine, vehicle

TEMPLATE = "zenoah-g320rc"  # engine preset whose Willans line is scaled
BSFC_LOAD = 1980.0 / 2400.0  # share of rated power at which a row's BSFC is matched (thesis sec. 6.2.1)


def scaled_line(max_power: Any, bsfc: Any) -> dict[str, Any]:
    """``idle_fuel_flow`` (m^3/s) and ``fuel_efficiency`` of an engine of sea-level rated ``max_power`` W that burns
    ``bsfc`` kg/J at ``BSFC_LOAD`` of it: the template's idle flow x ``max_power / P0``, the Willans slope through
    it (:func:`engine.willans_efficiency`). Fields of :class:`~hybriddesign.models.engine.EngineParams`."""
    t = presets.load("engine", TEMPLATE)
    idle = t.idle_fuel_flow * max_power / t.max_power
    load = BSFC_LOAD * max_power
    return {"idle_fuel_flow": idle,
            "fuel_efficiency": engine.willans_efficiency(t.fuel_density * idle, bsfc, load, t.fuel_heating_value)}


def sizing_fields(max_power: Any, bsfc: Any) -> dict[str, Any]:
    """The line of :func:`scaled_line` as sizing fields: ``engine_idle_flow`` kg/s and ``engine_marginal_bsfc``
    kg/J of shaft work (``1 / (eta H_l)``), for :func:`vehicle.fuel_flow`."""
    t, line_ = presets.load("engine", TEMPLATE), scaled_line(max_power, bsfc)
    return {"engine_idle_flow": t.fuel_density * line_["idle_fuel_flow"],
            "engine_marginal_bsfc": 1.0 / (line_["fuel_efficiency"] * t.fuel_heating_value)}


def design_fuel_flow(hw: Any, power: Any) -> Any:
    """Sizing's fuel flow, kg/s, of a hybrid :class:`~hybriddesign.sizing.hardware.Hardware` delivering bus ``power``
    W: its engine's Willans line (:func:`scaled_line`) through ``conversion_efficiency``; with ``part_load_fuel =
    0`` the design's fuel per joule at hover, the catalogue BSFC over ``conversion_efficiency`` (thesis eq. 3.2)."""
    o, e = hw.options, hw.parts["engine"]
    if o.part_load_fuel:
        return vehicle.fuel_flow(power, 1.0 / (e.fuel_efficiency * e.fuel_heating_value), o.conversion_efficiency,
                                 e.fuel_density * e.idle_fuel_flow)
    return hw.design["fuel_flow_kg_per_h"] / 3600.0 / hw.design["hover_power_w"] * power


def line(v: Mapping[str, Any], part_load: bool) -> tuple[Any, Any]:
    """Idle flow kg/s and marginal BSFC kg/J candidates with fields ``v`` burn by: the part-load line of
    :func:`sizing_fields`, or (``part_load`` false) no idle flow and the catalogue ``bsfc`` at every load, the
    thesis' assumption (eq. 3.2, sec. 3.3: fuel flow proportional to the electrical load)."""
    return (v["engine_idle_flow"], v["engine_marginal_bsfc"]) if part_load else (0.0, v["bsfc"])


__all__ = ["TEMPLATE", "BSFC_LOAD", "scaled_line", "sizing_fields", "design_fuel_flow", "line"]
