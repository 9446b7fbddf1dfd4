"""Continuous co-design: battery energy, fuel and rated generator power optimised with the hover power split.

One NLP (CasADi through :class:`~hybriddesign.optim.Problem`) over the design variables
of a hybrid (rated battery energy ``E``, fuel mass ``F``, rated generator power ``G``)
and the power split of its mission, a hover flown until the usable fuel is gone, on
``N`` intervals of a free length ``dt``:

- mass closure (eq. 3.3) with the catalogue design's fixed terms; the battery mass
  scales with ``E`` at its pack's specific energy, the engine-generator set with ``G``
  at its parts' mass per sustainable kW (the headline form's rule, linearised at the
  catalogue parts), the fuel system with ``F``;
- hover power ``P(m)`` of the propulsor's test curve at the air density
  (:func:`vehicle.propulsor_power`, rounded corner), mass falling with the fuel burnt by the
  engine's Willans line (``idle + P_gen / (eta_conv eta_W H)``, :func:`vehicle.fuel_flow`), its idle flow
  scaled with ``G`` as :mod:`~hybriddesign.sizing.fuel_line` scales it with the rated power (the slope stays);
- the battery supplies ``P - P_gen`` within its C rate and keeps, at every instant, the
  energy to hover ``landing_time`` on the battery alone (failure-aware) above the SoC window;
- the unit sustains the climb power at take-off; full thrust over weight at least
  ``thrust_to_weight`` within the ESCs' current; optionally the take-off mass at most ``max_take_off_mass`` (Pareto fronts).

The objective is the endurance ``N dt``. :func:`baseline` solves the same problem with
the design variables fixed, so a gain compares like with like (the same power-split manager).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from hybriddesign.models import vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.optim.problem import Problem, Solution

CORNER = 0.01  # relative width of the rounded knot of the propulsor curve (as the sizing NLP)


@dataclass(frozen=True)
class CodesignModel:
    """The fixed figures of the co-design NLP (SI), taken from a catalogue design.

    ``fixed_mass`` is every mass term but frame, battery, fuel, fuel system and the
    engine-generator set; ``battery_specific_mass`` kg/J of rated energy,
    ``unit_specific_mass`` kg/W of rated generator power; ``curve`` the propulsor
    test curve (N, W at 50/75/100 %) and ``density`` the air density; ``idle_fuel_flow``
    kg/s and ``marginal_bsfc`` kg/J the catalogue engine's Willans line, at ``start``'s
    generator power.
    """

    rotors: int
    curve: tuple[tuple[float, float, float], tuple[float, float, float]]
    density: float
    diameter: float
    fixed_mass: float
    frame_base_mass: float
    frame_fraction: float
    fuel_system_fraction: float
    usable_fuel_fraction: float
    battery_specific_mass: float
    unit_specific_mass: float
    soc_window: float
    c_rate: float
    landing_time: float
    idle_fuel_flow: float
    marginal_bsfc: float
    conversion_efficiency: float
    climb_speed: float
    thrust_to_weight: float
    esc_power: float
    start: Mapping[str, float]  # battery_energy J, fuel kg, generator_power W of the catalogue design
    max_take_off_mass: float = float("inf")
    fuel_bounds: tuple[float, float] = (0.1, 20.0)  # kg


@dataclass(frozen=True)
class CodesignResult:
    """An NLP solution: design variables, endurance, take-off mass and the power-split trajectory."""

    solution: Solution
    battery_energy: float
    fuel: float
    generator_power: float
    endurance: float
    take_off_mass: float
    time: np.ndarray
    generator_trajectory: np.ndarray
    load_trajectory: np.ndarray
    energy_trajectory: np.ndarray

    @property
    def success(self) -> bool:
        return self.solution.success


def take_off_mass(m: CodesignModel, energy: Any, fuel: Any, generator: Any) -> Any:
    """Eq. 3.3 closed with the frame fraction, kg."""
    parts = {"fixed": m.fixed_mass, "battery": m.battery_specific_mass * energy,
             "fuel": fuel * (1.0 + m.fuel_system_fraction), "unit": m.unit_specific_mass * generator}
    mass, _ = vehicle.mass_closure(parts, m.frame_base_mass, m.frame_fraction)
    return mass


def hover_power(m: CodesignModel, mass: Any) -> Any:
    """Electrical hover power of all rotors, W."""
    thrust = vehicle.thrust_per_rotor(mass, m.rotors)
    return m.rotors * vehicle.propulsor_power(thrust, m.density, m.curve, corner=CORNER)


def solve(m: CodesignModel, nodes: int = 40, fixed: bool = False, warm: CodesignResult | None = None) -> CodesignResult:
    """Maximise the hover endurance over the design (unless ``fixed``) and the power split."""
    s = m.start
    p = Problem()
    lower, upper = (1.0, 1.0) if fixed else (0.2, 5.0)
    energy = p.variable("battery_energy", scale=s["battery_energy"], lower=lower * s["battery_energy"],
                        upper=upper * s["battery_energy"], init=s["battery_energy"])
    fuel_range = (s["fuel"], s["fuel"]) if fixed else m.fuel_bounds
    fuel = p.variable("fuel", scale=s["fuel"], lower=fuel_range[0], upper=fuel_range[1], init=s["fuel"])
    gen = p.variable("generator_power", scale=s["generator_power"], lower=(1.0 if fixed else 0.3) * s["generator_power"],
                     upper=(1.0 if fixed else 3.0) * s["generator_power"], init=s["generator_power"])
    m0 = take_off_mass(m, energy, fuel, gen)
    mass0 = float(take_off_mass(m, s["battery_energy"], s["fuel"], s["generator_power"]))
    hover0 = float(hover_power(m, mass0))
    dt = p.variable("dt", scale=60.0, lower=1.0, upper=3600.0, init=60.0)
    split = p.variable("generator_trajectory", nodes, scale=hover0, lower=0.0, init=hover0)
    mass = p.variable("mass", nodes + 1, scale=mass0, lower=0.1 * mass0, init=mass0)
    stored = p.variable("energy_trajectory", nodes + 1, scale=s["battery_energy"], lower=0.0,
                        init=s["battery_energy"])
    p.subject_to(mass[0] == m0)
    p.subject_to(stored[0] == energy)
    reserve = (1.0 - m.soc_window) * energy
    idle = m.idle_fuel_flow * gen / s["generator_power"]  # the engine is rated for the generator (resized)
    for k in range(nodes):
        load = hover_power(m, mass[k])
        flow = vehicle.fuel_flow(split[k], m.marginal_bsfc, m.conversion_efficiency, idle)
        p.subject_to(mass[k + 1] == mass[k] - flow * dt)
        p.subject_to(stored[k + 1] == stored[k] - (load - split[k]) * dt)
        p.subject_to(split[k] <= gen)
        p.subject_to(load - split[k] <= m.c_rate * energy / 3600.0)  # discharge at the C rate
        p.subject_to(split[k] - load <= energy / 3600.0)  # charge at 1 C
        p.subject_to(stored[k + 1] <= energy)
    for k in range(nodes + 1):  # failure-aware: the battery can always land the aircraft alone
        p.subject_to(stored[k] - reserve >= hover_power(m, mass[k]) * m.landing_time)
    p.subject_to(mass[nodes] >= m0 - m.usable_fuel_fraction * fuel)
    hover_thrust = vehicle.thrust_per_rotor(m0, m.rotors)
    climb = hover_power(m, m0) * vehicle.climb_power_ratio(hover_thrust, m.diameter, m.density, m.climb_speed)
    p.subject_to(gen >= climb)
    full_thrust = m.rotors * vehicle.density_scaled_curve(*m.curve, m.density)[0][2]
    p.subject_to(full_thrust >= m.thrust_to_weight * m0 * GRAVITY)
    peak = m.rotors * vehicle.propulsor_power(vehicle.thrust_per_rotor(m0, m.rotors, m.thrust_to_weight), m.density,
                                              m.curve, corner=CORNER)
    p.subject_to(peak <= m.esc_power)
    if np.isfinite(m.max_take_off_mass):
        p.subject_to(m0 <= m.max_take_off_mass)
    p.minimize(-nodes * dt / 60.0)
    if warm is not None:
        p.warm_start(warm.solution)
    sol = p.solve()
    return _result(m, sol, nodes)


def _result(m: CodesignModel, sol: Solution, nodes: int) -> CodesignResult:
    dt = float(sol["dt"][0]) if np.ndim(sol["dt"]) else float(sol["dt"])
    mass = np.ravel(sol["mass"])
    energy, fuel, gen = (float(np.ravel(sol[k])[0]) for k in ("battery_energy", "fuel", "generator_power"))
    return CodesignResult(sol, energy, fuel, gen, nodes * dt, float(take_off_mass(m, energy, fuel, gen)),
                          dt * np.arange(nodes + 1), np.ravel(sol["generator_trajectory"]),
                          np.asarray(hover_power(m, mass[:-1]), dtype=float), np.ravel(sol["energy_trajectory"]))


def baseline(m: CodesignModel, nodes: int = 40) -> CodesignResult:
    """The catalogue design (variables fixed at ``m.start``) with the optimised power split."""
    return solve(m, nodes, fixed=True)


def front(m: CodesignModel, masses: Any, nodes: int = 40, warm: CodesignResult | None = None) -> list[CodesignResult]:
    """Endurance against take-off mass: the NLP with the take-off mass capped at each of ``masses`` (kg)."""
    out = []
    for cap in masses:
        res = solve(replace(m, max_take_off_mass=float(cap)), nodes, warm=warm)
        out.append(res)
        warm = res if res.success else warm
    return out


def model(hw: Any) -> CodesignModel:
    """The co-design NLP's fixed figures from the :class:`~hybriddesign.sizing.hardware.Hardware` of a catalogue hybrid."""
    o, masses, e, b = hw.options, hw.design["mass_breakdown"], hw.parts["engine"], hw.parts["battery"]
    energy = b.cells_series * b.cells_parallel * b.rated_capacity * o.cell_voltage
    sustained = min(hw.parts["generator"].continuous_power,
                    o.engine_continuous_fraction * o.conversion_efficiency * e.max_power * e.power_lapse)
    fixed = sum(masses[f"{k}_kg"] for k in ("propulsors", "avionics", "power_unit", "payload"))
    return CodesignModel(
        rotors=hw.rotors, curve=hw.curve, density=hw.density, diameter=hw.diameter, fixed_mass=fixed,
        frame_base_mass=o.frame_base_mass, frame_fraction=o.frame_fraction, fuel_system_fraction=o.fuel_system_fraction,
        usable_fuel_fraction=o.usable_fuel_fraction, battery_specific_mass=masses["battery_kg"] / energy,
        unit_specific_mass=(masses["engine_kg"] + masses["generator_kg"]) / sustained, soc_window=o.soc_window,
        c_rate=b.c_rating, landing_time=o.landing_time, idle_fuel_flow=e.fuel_density * e.idle_fuel_flow,
        marginal_bsfc=1.0 / (e.fuel_efficiency * e.fuel_heating_value), conversion_efficiency=o.conversion_efficiency,
        climb_speed=o.climb_speed, thrust_to_weight=o.thrust_to_weight,
        esc_power=hw.rotors * hw.parts["propulsor"].max_current * hw.parts["bus"].nominal_voltage,
        start={"battery_energy": energy, "fuel": masses["fuel_kg"], "generator_power": sustained})


def resized(hw: Any, result: CodesignResult, catalogue: Any = None) -> Any:
    """The catalogue design's hardware resized to an NLP result, to be flown like the catalogue design.

    The pack keeps its cells in series and parallel with the cell capacity scaled to the
    battery energy (:func:`hardware.battery_params`); the engine is its catalogue row with
    power and displacement scaled to the rated generator power at the same speed and BSFC
    (:func:`hardware.engine_from_row`); the generator is the same machine rated for the new
    continuous power; the design's take-off mass and fuel are the NLP's.
    """
    from hybriddesign.sizing import fuel_line, hardware
    from hybriddesign.sizing.catalogue import load_catalogue

    m, parts = model(hw), dict(hw.parts)
    k, r = result.generator_power / m.start["generator_power"], result.battery_energy / m.start["battery_energy"]
    row = (catalogue or load_catalogue()).get("engines", hw.design["engine"]).copy()
    speed = float(parts["engine"].max_power / parts["engine"].max_torque) * 30 / np.pi
    row["max_power_w"], row["displacement_cm3"], row["max_power_speed_rpm"] = (
        k * float(row["max_power_w"]), k * float(row["displacement_cm3"]), speed)
    e, b = parts["engine"], parts["battery"]
    parts["engine"], _ = hardware.engine_from_row(row, 0.0, 0.0)
    parts["engine"] = parts["engine"].replace(power_lapse=e.power_lapse, ambient_pressure=e.ambient_pressure)
    parts["battery"], _ = hardware.battery_params(b.cells_series, b.cells_parallel, r * b.rated_capacity, b.c_rating,
                                                  r * b.mass, "resized")
    parts["generator"] = parts["generator"].replace(continuous_power=k * parts["generator"].continuous_power)
    new = replace(hw, parts=parts, provenance={})
    power = float(hardware.hover_power(hw, result.take_off_mass))
    design = {**hw.design, "take_off_mass_kg": result.take_off_mass, "fuel_kg": result.fuel, "hover_power_w": power,
              "fuel_flow_kg_per_h": float(fuel_line.design_fuel_flow(new, power)) * 3600.0, "endurance_min": float("nan")}
    return replace(new, design=design)


__all__ = ["CodesignModel", "CodesignResult", "take_off_mass", "hover_power", "solve", "baseline", "front", "model",
           "resized"]
