"""Vectorised evaluation of sizing candidates: the cross product of catalogue parts.

The candidates are those of a :class:`~hybriddesign.sizing.space.SizingSpace` (one
index per axis: parts, counts, fuel, payload). :func:`candidate_figures` computes every derived figure and every
constraint slack from a mapping of field values; the values may be numpy arrays
broadcast over a block of candidates or CasADi symbols (the mixed-integer
formulation in :mod:`hybriddesign.sizing.optimise` calls the same function).

Slacks are relative margins (``available / required - 1`` or similar): a candidate
is feasible when every slack is >= 0, and an infeasible one fails on the first
violated constraint (:func:`failure`). Nothing raises for a design that cannot fly: it is reported.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd

from hybriddesign import presets
from hybriddesign.models import atmosphere, ops, vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import Params, quantity, to_si
from hybriddesign.models.propulsor import air_density
from hybriddesign.sizing import fuel_line
from hybriddesign.sizing.design import Design
from hybriddesign.sizing.space import PART_AXES, Axis, SizingSpace


@dataclass(frozen=True)
class SizingOptions(Params):
    """Requirements and modelling choices of a sizing run (SI inside, edge units outside).

    Masses not in the catalogue (frame, avionics) use the simple models below; the
    defaults marked "assumed" are modelling choices, to be set per study.
    """

    thrust_to_weight: float = quantity("1", 2.0, ge=1, doc="required static thrust over weight (eq. 3.5; thesis: 2)")
    frame_base_mass: float = quantity("kg", 1.0, ge=0, doc="assumed: frame mass independent of size")
    frame_fraction: float = quantity("1", 0.15, ge=0, lt=1, doc="assumed: frame mass per kg of take-off mass")
    avionics_mass: float = quantity("kg", 0.3, ge=0, doc="assumed: flight controller, GNSS, radio, wiring")
    power_unit_mass: float = quantity("kg", 0.5, ge=0, doc="assumed: rectifier, mounts, cooling, starter of the hybrid unit")
    fuel_system_fraction: float = quantity("1", 0.15, ge=0, doc="assumed: tank and lines per kg of fuel")
    usable_fuel_fraction: float = quantity("1", 0.95, gt=0, le=1, doc="assumed: fuel that can be drawn from the tank")
    conversion_efficiency: float = quantity("1", 0.76, gt=0, le=1, doc="generator + rectifier; thesis sec. 6.2: 1500 W / 1980 W")
    part_load_fuel: int = quantity("count", 0, ge=0, le=1, integer=True, doc=(
        "0: the catalogue BSFC at every load (thesis eq. 3.2, sec. 3.3; endurance in closed form); 1: each engine "
        "burns by its part-load line, its simulated engine's (sizing.fuel_line; endurance by quadrature). 0 by "
        "default while conversion_efficiency is the thesis' fixed 0.76: the simulated designs convert at 0.86-0.90, "
        "and the part-load line alone moves the quasi-static endurance 10 % below the simulated one"))
    quadrature_nodes: int = quantity("count", 8, ge=2, integer=True, doc=(
        "Gauss-Legendre nodes when part_load_fuel = 1: 8 match 64 to 1e-15 on every feasible design of the full "
        "catalogue (benchmarks.sizing problem; their hover stays below the propulsor curve's knot)"))
    cell_voltage: float = quantity("v", 3.7, gt=0, doc="nominal cell voltage (LiPo)")
    soc_window: float = quantity("1", 0.8, gt=0, le=1, doc="assumed: usable fraction of rated capacity")
    battery_reserve: float = quantity("1", 0.2, ge=0, lt=1, doc="assumed: energy kept in battery-only flight")
    landing_time: float = quantity("s", 40.0, ge=0, doc="assumed: hover hold on the battery after an engine or generator failure "
                                   "(detect, choose the site), before the descent")
    cruise_height: float = quantity("m", 120.0, ge=0, doc="height the battery must land from: 120 m, the EU open-category ceiling")
    descent_rate: float = quantity("m_per_s", 1.5, gt=0, doc="descent on the battery: ArduCopter WPNAV_SPEED_DN default 150 cm/s")
    descent_power_fraction: float = quantity("1", 1.0, gt=0, le=2, doc="descent power over hover power: 1, momentum "
                                             "theory fails near the vortex-ring state (vehicle.landing_energy)")
    bus_voltage_tolerance: float = quantity("1", 0.1, ge=0, lt=1, doc="accepted relative gap between bus and propulsor test voltage")
    speed_tolerance: float = quantity("1", 0.1, ge=0, lt=1, doc="accepted relative gap between generator and engine best speed")
    held_cell_voltage: float = quantity(
        "v", 4.15, gt=0,
        doc="bus voltage per cell the generator holds at the speed match (passive bus at the charged battery's "
        "voltage; thesis sec. 6.2: bus near 50 V on 12S, usable window up to 4.15 V per cell, ch. 4)",
    )
    generator_time_constant: float = quantity(
        "ms", to_si(0.994, "ms"), gt=0,
        doc="derived: L/R of the thesis generator (40.43 uH / 0.04068 ohm, table 4.3); gives the inductance "
        "of a catalogue generator without one (L ~ R for rewinds of one frame)",
    )
    generator_pole_pairs: int = quantity(
        "count", 7, ge=1, integer=True,
        doc="pole pairs of a catalogue generator without the figure: the thesis generator's 7 (sec. 6.1)",
    )
    gear_ratio_min: float = quantity("1", 1.0, gt=0, doc="generator/engine speed ratio, lower end (1 = direct drive)")
    gear_ratio_max: float = quantity("1", 1.0, gt=0, doc="generator/engine speed ratio, upper end")
    generator_continuous_fraction: float = quantity(
        "1", 0.4, gt=0, le=1,
        doc="continuous/max generator current where the catalogue gives none; thesis sec. 6.2: "
        "1200 W (25 A at 48 V) runs cool, max 65 A",
    )
    best_speed_fraction: float = quantity(
        "1", 0.9, gt=0, le=1,
        doc="assumed: best-efficiency / max-power engine speed; thesis G320RC: loaded 10000-14000 rpm, "
        "max power near 2400 W / 2 Nm = 11460 rpm",
    )
    engine_continuous_fraction: float = quantity("1", 0.8, gt=0, le=1, doc="assumed: continuous/max engine power")
    figure_of_merit: float = quantity("1", vehicle.FIGURE_OF_MERIT, gt=0, le=1,
                                      doc="momentum-theory fallback for missing power curves (vehicle.FIGURE_OF_MERIT)")
    drive_efficiency: float = quantity("1", vehicle.DRIVE_EFFICIENCY, gt=0, le=1,
                                       doc="motor x ESC efficiency in the momentum fallback (vehicle.DRIVE_EFFICIENCY)")
    climb_speed: float = quantity("m_per_s", 2.0, ge=0, doc="axial climb speed the power unit must sustain")
    cruise_speed: float = quantity("m_per_s", 10.0, ge=0, doc="level cruise speed the power unit must sustain")
    drag_area: float = quantity("m2", 0.05, ge=0, doc="assumed: drag area C_D S of the airframe with payload")
    altitude: float = quantity("m", 0.0, ge=0, le=11000, doc="flight altitude (ISA)")
    temperature_offset: float = quantity("k", 0.0, ge=-40, le=40, doc="deviation from the ISA temperature (models.atmosphere)")
    min_endurance: float = quantity("s", 0.0, ge=0, doc="required hybrid endurance (0: no requirement)")

    def _check(self) -> None:
        if self.gear_ratio_max < self.gear_ratio_min:
            raise ValueError(
                f"gear_ratio_max = {self.gear_ratio_max:g} must be >= gear_ratio_min = {self.gear_ratio_min:g}"
            )


def prepared_fields(axis: Axis, options: SizingOptions) -> dict[str, np.ndarray]:
    """An axis' field arrays with missing figures filled by the documented fallbacks.

    Missing power-curve points come from momentum theory at sea level,
    ``P = T^1.5 / sqrt(2 rho A) / (FM eta_drive)`` (:func:`vehicle.propulsor_power`); a
    missing continuous generator current is ``generator_continuous_fraction`` of the max.
    The engine's ``engine_speed`` becomes its best-efficiency speed:
    ``best_speed_fraction`` x the max-power speed (or, where that is not given,
    max power / max torque, the speed of a flat torque curve at max power); an
    engine with neither gives NaN. An engine gains its part-load fuel line
    (:func:`fuel_line.sizing_fields` of its sea-level rated power); its ``engine_power`` is
    lapsed to the flight's air. A generator's resistance, inductance and pole
    pairs become its DC source line with the bridge (:func:`generator_source_fields`).
    ``<part>_known`` is 1 for a row with every figure sizing needs (prices aside) and
    NaN otherwise (the ``catalogue_figures`` constraint); ``<part>_priced`` is 1 for a
    row with a price and 0 without.
    """
    v = dict(axis.values)
    if axis.name == "propulsor":
        for pct in (50, 75, 100):
            fallback = vehicle.propulsor_power(v[f"thrust_{pct}"], air_density(0.0), diameter=v["diameter"],
                                               figure_of_merit=options.figure_of_merit,
                                               drive_efficiency=options.drive_efficiency)
            v[f"power_{pct}"] = np.where(np.isnan(v[f"power_{pct}"]), fallback, v[f"power_{pct}"])
    if axis.name == "engine":
        torque = v.pop("engine_torque")
        rated = np.where(np.isnan(v["engine_speed"]), v["engine_power"] / torque, v["engine_speed"])
        v["engine_speed"] = options.best_speed_fraction * rated
        v.update(fuel_line.sizing_fields(v["engine_power"], v["bsfc"]))  # of the sea-level rated power
        v["engine_power"] = v["engine_power"] * atmosphere.power_lapse(options.altitude, options.temperature_offset)
    if axis.name == "generator":
        fallback = options.generator_continuous_fraction * v["generator_current"]
        v["generator_continuous_current"] = np.where(
            np.isnan(v["generator_continuous_current"]), fallback, v["generator_continuous_current"])
        v.update(generator_source_fields(v, options))
    if axis.name in PART_AXES:
        used = np.vstack([a for f, a in v.items() if not f.endswith("_price")])
        v[f"{axis.name}_known"] = np.where(np.all(np.isfinite(used), axis=0), 1.0, np.nan)
        (price,) = (a for f, a in v.items() if f.endswith("_price"))
        v[f"{axis.name}_priced"] = np.isfinite(price).astype(float)
    return v


SOURCE_LINE = ("emf_offset", "emf_slope", "resistance_offset", "resistance_slope")
GENERATOR_TEMPLATE = "maytech-mto6374-170"  # preset that supplies the machine fields E_dc and R_dc do not use
RECTIFIER_PRESET = "three-phase-schottky-bridge"


def generator_source_fields(v: dict[str, np.ndarray], options: SizingOptions) -> dict[str, np.ndarray]:
    """Pop a generator table's KV, resistance, inductance and pole pairs; return its DC source lines.

    Each row becomes ``generator_<coefficient>`` of :func:`vehicle.dc_source_line`
    (generator + rectifier, ``rectifier.generator_rectifier_dc``) with the bridge of the
    preset ``RECTIFIER_PRESET``. A row without an inductance gets
    ``generator_time_constant x resistance``, one without pole pairs
    ``generator_pole_pairs`` (both from the thesis generator, see :class:`SizingOptions`).
    """
    resistance = v.pop("generator_resistance")
    inductance = v.pop("generator_inductance")
    inductance = np.where(np.isnan(inductance), options.generator_time_constant * resistance, inductance)
    pole_pairs = v.pop("generator_pole_pairs")
    pole_pairs = np.where(np.isnan(pole_pairs), options.generator_pole_pairs, pole_pairs)
    rows = zip(v.pop("kv"), pole_pairs, resistance, inductance)
    lines = np.array([_source_line(*map(float, row)) for row in rows], dtype=float).reshape(-1, len(SOURCE_LINE))
    return {f"generator_{k}": lines[:, j] for j, k in enumerate(SOURCE_LINE)}


@functools.lru_cache(maxsize=4096)
def _source_line(kv: float, pole_pairs: float, resistance: float, inductance: float) -> tuple[float, ...]:
    """:func:`vehicle.dc_source_line` of one generator row, in ``SOURCE_LINE`` order (NaN if a figure is missing)."""
    if not all(math.isfinite(x) for x in (kv, pole_pairs, resistance, inductance)):
        return (math.nan,) * len(SOURCE_LINE)
    machine = presets.load("generator", GENERATOR_TEMPLATE).replace(
        kv=kv, pole_pairs=int(pole_pairs), resistance=resistance, inductance=inductance)
    line = vehicle.dc_source_line(machine, presets.load("rectifier", RECTIFIER_PRESET))
    return tuple(line[k] for k in SOURCE_LINE)


def constraint_names(options: SizingOptions) -> tuple[str, ...]:
    """Names of the constraints evaluated under ``options`` (in evaluation order)."""
    names = ("catalogue_figures", "hover", "thrust_to_weight", "bus_voltage_low", "bus_voltage_high", "esc_current",
             "generator_speed_low", "generator_speed_high", "generator_thermal", "engine_power",
             "battery_current", "landing_reserve", "landing_current")
    return names + (("min_endurance",) if options.min_endurance > 0 else ())


POWER_SOURCE = ("engine", "generator", "power_unit", "fuel", "fuel_system", "battery")  # of part_masses


def part_masses(v: Mapping[str, Any], o: SizingOptions) -> dict[str, Any]:
    """The terms of eq. 3.3 other than the frame, kg, of candidates with field values ``v``.

    Propulsor sets, avionics, the power source (:data:`POWER_SOURCE`: engine,
    generator, hybrid unit, fuel with its tank, battery packs) and payload; the input
    of :func:`vehicle.mass_closure`.
    """
    return {
        "propulsors": v["rotors"] * v["prop_mass"], "avionics": o.avionics_mass, "engine": v["engine_mass"],
        "generator": v["generator_mass"], "power_unit": o.power_unit_mass, "fuel": v["fuel"],
        "fuel_system": o.fuel_system_fraction * v["fuel"],
        "battery": v["series"] * v["parallel"] * v["battery_mass"], "payload": v["payload"],
    }


def candidate_figures(v: Mapping[str, Any], o: SizingOptions,
                      corner: float | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Derived figures and constraint slacks of candidates with field values ``v``.

    Parameters
    ----------
    v : field name -> value (numpy arrays broadcasting over candidates, or CasADi
        symbols): the fields of :data:`PART_COLUMNS` (SI) plus ``rotors``, ``series``,
        ``parallel``, ``fuel`` (kg) and ``payload`` (kg).
    o : requirements and modelling choices.
    corner : None for the exact figures; a relative width rounds the corners of the
        physics (the power curve's knot, :func:`vehicle.curve_power`, the endurance's
        segment split, :func:`vehicle.hover_endurance`, and the least of several
        margins) so that every figure and slack is smooth (the mixed-integer formulation).

    Returns
    -------
    figures : take_off_mass kg; hover/climb/cruise/peak_power W (electrical, at
        take-off mass; the power unit must sustain climb and cruise, the battery
        helps with the peak at full thrust); bus_voltage V; endurance s (hybrid
        hover, fuel burn-off, the fuel line of :func:`fuel_line.line`); battery_only_endurance s (same take-off mass, the
        power-source mass spent on the chosen battery type); battery_energy J
        (usable); cost USD (sum of the chosen parts' prices, each propulsor set and
        pack counted; NaN, never 0, if one part has no price); priced_parts (how many
        of the four part kinds, propulsor set, battery pack, engine, generator, have a
        price: 4 where the cost is known);
        generator_speed rad/s (the speed at which generator + rectifier hold the bus
        at ``held_cell_voltage`` per cell while delivering the hover power; matched to
        the engine's best-efficiency speed times the gear ratio).
    slacks : constraint name -> relative margin, feasible where >= 0. A constraint on a
        max or min (``max(climb, cruise)``) is the least of several margins, a smooth
        minimum with ``corner`` (a softplus of that width in the margins).
    """
    rho = air_density(o.altitude, o.temperature_offset)
    curve = (tuple(v[f"thrust_{p}"] for p in (50, 75, 100)), tuple(v[f"power_{p}"] for p in (50, 75, 100)))
    thrusts, powers = vehicle.density_scaled_curve(*curve, rho)
    n = v["rotors"]
    bus = v["series"] * v["cells"] * o.cell_voltage
    capacity = v["parallel"] * v["capacity"]
    least = ops.hard_min if corner is None else functools.partial(ops.smooth_min, sharpness=1.0 / corner)
    masses = part_masses(v, o)
    m_to, _ = vehicle.mass_closure(masses, o.frame_base_mass, o.frame_fraction)
    source_mass = sum(masses[k] for k in POWER_SOURCE)

    def power(mass, thrust_to_weight=1.0):  # electrical, all rotors, W
        thrust = vehicle.thrust_per_rotor(mass, n, thrust_to_weight)
        return n * vehicle.propulsor_power(thrust, rho, curve, corner=corner)

    hover_thrust = vehicle.thrust_per_rotor(m_to, n)
    hover, peak = power(m_to), power(m_to, o.thrust_to_weight)
    climb = hover * vehicle.climb_power_ratio(hover_thrust, v["diameter"], rho, o.climb_speed)
    weight = m_to * GRAVITY
    cruise = hover * vehicle.cruise_power_ratio(hover_thrust, v["diameter"], rho, o.cruise_speed, o.drag_area, weight)
    usable_fuel = o.usable_fuel_fraction * v["fuel"]
    idle, marginal = fuel_line.line(v, o.part_load_fuel)
    if o.part_load_fuel:
        def rate(m):
            return vehicle.fuel_flow(power(m), marginal, o.conversion_efficiency, idle)
        endurance = vehicle.endurance_quadrature(rate, m_to, usable_fuel, o.quadrature_nodes)
    else:
        fuel_per_joule = vehicle.fuel_flow(1.0, marginal, o.conversion_efficiency)
        endurance = vehicle.hover_endurance(m_to, usable_fuel, n, thrusts, powers, fuel_per_joule, corner)
    energy = vehicle.battery_energy(vehicle.pack_energy(capacity, v["series"] * v["cells"], o.cell_voltage), o.soc_window)
    pack = vehicle.battery_energy(vehicle.pack_energy(v["capacity"], v["cells"], o.cell_voltage), o.soc_window)
    battery_only = vehicle.battery_endurance(pack / v["battery_mass"] * source_mass, hover, o.battery_reserve)
    generator = (bus * v["generator_current"], v["generator_power"], o.conversion_efficiency * v["engine_power"])
    battery_power = v["c_rate"] * capacity / 3600.0 * bus  # C rate x capacity in A, times the bus voltage
    landing = vehicle.landing_energy(hover, o.cruise_height, o.descent_rate, o.descent_power_fraction, o.landing_time)
    held = v["series"] * v["cells"] * o.held_cell_voltage
    source = {k: v[f"generator_{k}"] for k in SOURCE_LINE}
    generator_speed = vehicle.generator_speed_for_voltage(source, held, hover / held)
    gear = generator_speed / v["engine_speed"]
    thermal = v["generator_continuous_current"] * bus
    engine = o.engine_continuous_fraction * o.conversion_efficiency * v["engine_power"]
    slacks = {
        **cheap_slacks(v, o),
        "esc_current": v["esc_current"] * bus * n / peak - 1.0,
        "generator_speed_low": gear / (o.gear_ratio_min * (1.0 - o.speed_tolerance)) - 1.0,
        "generator_speed_high": 1.0 - gear / (o.gear_ratio_max * (1.0 + o.speed_tolerance)),
        "generator_thermal": least(thermal / climb - 1.0, thermal / cruise - 1.0),  # sustains max(climb, cruise)
        "engine_power": least(engine / climb - 1.0, engine / cruise - 1.0),
        "battery_current": functools.reduce(least, [(battery_power + g) / peak - 1.0 for g in generator]),
        "landing_reserve": energy / landing - 1.0 if o.landing_time > 0 or o.cruise_height > 0 else 0.0 * hover + 1.0,
        "landing_current": battery_power / hover - 1.0,
    }
    if o.min_endurance > 0:
        slacks["min_endurance"] = endurance / o.min_endurance - 1.0
    cost = n * v["prop_price"] + v["series"] * v["parallel"] * v["battery_price"] + v["engine_price"] + v["generator_price"]
    priced = v["propulsor_priced"] + v["battery_priced"] + v["engine_priced"] + v["generator_priced"]
    figures = {
        "take_off_mass": m_to, "hover_power": hover, "climb_power": climb, "cruise_power": cruise, "peak_power": peak,
        "bus_voltage": bus, "endurance": endurance, "battery_only_endurance": battery_only,
        "battery_energy": energy, "cost": cost, "priced_parts": priced, "generator_speed": generator_speed,
    }
    return figures, slacks


CHEAP = ("catalogue_figures", "hover", "thrust_to_weight", "bus_voltage_low", "bus_voltage_high")


def cheap_slacks(v: Mapping[str, Any], o: SizingOptions) -> dict[str, Any]:
    """The slacks of :data:`CHEAP`, the first constraints of :func:`constraint_names`.

    They need only sums, products and quotients (the mass closure of eq. 3.3, the
    thrust at full throttle, the bus voltage), so a search evaluates them first on a
    whole block and the rest of :func:`candidate_figures` only on their survivors.
    """
    curve = (tuple(v[f"thrust_{p}"] for p in (50, 75, 100)), tuple(v[f"power_{p}"] for p in (50, 75, 100)))
    thrusts, _ = vehicle.density_scaled_curve(*curve, air_density(o.altitude, o.temperature_offset))
    m_to, _ = vehicle.mass_closure(part_masses(v, o), o.frame_base_mass, o.frame_fraction)
    weight = m_to * GRAVITY
    max_thrust = v["rotors"] * thrusts[2]
    bus = v["series"] * v["cells"] * o.cell_voltage
    return {
        "catalogue_figures": v["propulsor_known"] * v["battery_known"] * v["engine_known"] * v["generator_known"],
        "hover": max_thrust / weight - 1.0,
        "thrust_to_weight": max_thrust / (o.thrust_to_weight * weight) - 1.0,
        "bus_voltage_low": bus / v["prop_voltage"] - (1.0 - o.bus_voltage_tolerance),
        "bus_voltage_high": (1.0 + o.bus_voltage_tolerance) - bus / v["prop_voltage"],
    }


@dataclass(frozen=True)
class Block:
    """A block of candidates: flat indices ``start + arange(size)`` and broadcast fields."""

    start: int
    size: int
    values: Mapping[str, np.ndarray]


def blocks(space: SizingSpace, options: SizingOptions, chunk: int = 1 << 18,
           start: int = 0, stop: int | None = None) -> Iterator[Block]:
    """Split ``space`` (flat indices ``start:stop``) into blocks of at most about ``chunk`` candidates.

    The trailing axes whose product fits in ``chunk`` are broadcast (no copies); the
    leading ones are flattened and gathered, so each block is an array of shape
    ``(outer, *inner_shape)`` in C order, matching the flat candidate index.
    """
    prepared = [prepared_fields(a, options) for a in space.axes]
    shape = space.shape
    split = len(shape)
    while split > 0 and math.prod(shape[split - 1:]) <= chunk:
        split -= 1
    inner = math.prod(shape[split:])
    outer_shape = shape[:split]
    stop = space.size if stop is None else stop
    if start % inner or stop % inner:
        raise ValueError(f"block bounds {start}:{stop} must be multiples of the inner size {inner}")
    per_block = max(1, chunk // inner)
    inner_fields = {}
    for k, (axis, fields_) in enumerate(zip(space.axes, prepared)):
        if k >= split:
            bshape = [1] * (1 + len(shape) - split)
            bshape[1 + k - split] = len(axis)
            inner_fields.update({f: arr.reshape(bshape) for f, arr in fields_.items()})
    tail = (1,) * (len(shape) - split)
    for outer_start in range(start // inner, stop // inner, per_block):
        outer_stop = min(outer_start + per_block, stop // inner)
        idx = np.unravel_index(np.arange(outer_start, outer_stop), outer_shape) if split else ()
        values = dict(inner_fields)
        for k in range(split):
            values.update({f: arr[idx[k]].reshape((-1,) + tail) for f, arr in prepared[k].items()})
        yield Block(outer_start * inner, (outer_stop - outer_start) * inner, values)


def evaluate_block(block: Block, options: SizingOptions,
                   figures: Sequence[str] | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Figures (flat arrays; only ``figures`` if given) and the slack matrix ``(constraints, candidates)``."""
    with np.errstate(all="ignore"):
        values, slacks = candidate_figures(block.values, options)
        keep = values if figures is None else {k: values[k] for k in figures}
        shape = block_shape(block)
        flat = {k: np.broadcast_to(np.asarray(x, dtype=float), shape).reshape(-1) for k, x in keep.items()}
        matrix = np.empty((len(slacks), block.size))
        for row, s in zip(matrix, slacks.values()):
            row.reshape(shape)[...] = s  # broadcast in place: no block-sized temporary
    return flat, matrix


def block_shape(block: Block) -> tuple[int, ...]:
    """The broadcast shape of a block's fields (its candidates in C order)."""
    return np.broadcast_shapes(*(np.shape(a) for a in block.values.values()))


def failure(matrix: np.ndarray, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Feasibility mask and failing-constraint index (-1 if feasible) per candidate.

    The failing constraint is the first violated one in the order of
    :func:`constraint_names`, which runs from the most basic (can it hover?) to the
    most specific, so a design that cannot hover fails on ``hover`` rather than on a
    current limit that its huge hover power also breaks. A NaN slack (a missing
    catalogue figure) counts as violated.
    """
    violated = ~(matrix >= 0)
    feasible = ~violated.any(axis=0)
    return feasible, np.where(feasible, -1, violated.argmax(axis=0))


def evaluate(space: SizingSpace, options: SizingOptions, limit: int = 2_000_000) -> pd.DataFrame:
    """Every candidate of ``space`` as one row: axis labels, figures, slacks, ``feasible``, ``failing``.

    For spaces of up to ``limit`` candidates (memory); use
    :func:`hybriddesign.sizing.optimise.exhaustive_search` for larger ones.
    """
    if space.size > limit:
        raise ValueError(f"space has {space.size} candidates, more than limit = {limit}; use exhaustive_search")
    names = constraint_names(options)
    parts = []
    for block in blocks(space, options):
        figures, matrix = evaluate_block(block, options)
        feasible, failing = failure(matrix, names)
        table = pd.DataFrame(figures)
        for i, name in enumerate(names):
            table[f"slack_{name}"] = matrix[i]
        table["feasible"] = feasible
        table["failing"] = np.where(feasible, "", np.asarray(names, dtype=object)[failing])
        table.insert(0, "index", np.arange(block.start, block.start + block.size))
        parts.append(table)
    table = pd.concat(parts, ignore_index=True)
    return pd.concat([space.labels(table["index"].to_numpy()), table], axis=1)


def design(space: SizingSpace, options: SizingOptions, index: int) -> Design:
    """The :class:`Design` of the candidate with flat index ``index``."""
    if not 0 <= index < space.size:
        raise IndexError(f"candidate index {index} outside 0..{space.size - 1}")
    row = space.labels(np.array([index])).iloc[0]
    sub = space.subset(**{a.name: [int(i)] for a, i in zip(space.axes, np.unravel_index(index, space.shape))})
    (block,) = blocks(sub, options)
    figures, matrix = evaluate_block(block, options)
    return Design(
        propulsor=row["propulsor"], rotors=int(row["rotors"]), battery=row["battery"],
        battery_series=int(row["battery_series"]), battery_parallel=int(row["battery_parallel"]),
        engine=row["engine"], generator=row["generator"], fuel_mass=float(row["fuel_mass"]),
        payload=float(row["payload"]),
        figures={k: float(x[0]) for k, x in figures.items()},
        slacks={k: float(s) for k, s in zip(constraint_names(options), matrix[:, 0])},
    )


__all__ = [
    "design",
    "SizingOptions", "Block", "prepared_fields",
    "constraint_names", "part_masses", "POWER_SOURCE", "candidate_figures", "CHEAP", "cheap_slacks",
    "blocks", "block_shape", "evaluate_block", "failure", "evaluate",
]
