"""The power units the energy manager's table is built for (:class:`~.model.Unit`): passive and semi-active.

- passive (sec. 5.1): the battery on the 48 V bus behind its diode; the throttle alone is
  solved so that the battery gives the point's current (the bus voltage follows);
- semi-active (fig. 3.50, 5.2): the rectifier side held at ``input_voltage`` by the throttle
  (the thesis' throttle PID) and the converters' one shared reference
  (:func:`~hybriddesign.powertrain.rigs.shared_reference`, the load-sharing PI's output) solved
  so that the battery gives the point's current; the 24 V bus voltage then is the sharing PI's
  reference that holds that share. Each share sweep starts from :func:`held`.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from hybriddesign.control.mpc.model import Unit
from hybriddesign.models import battery as bat
from hybriddesign.powertrain import rigs
from hybriddesign.powertrain.plant import SteadyState
from hybriddesign.powertrain.topologies import Topology


def passive(topo: Topology, hardware: Mapping) -> Unit:
    """The passive unit of ``topo`` (``hardware``: battery, bus): the throttle solved; each sweep starts at the
    battery's own terminal voltage."""
    battery = hardware["battery"]

    def start(current: float, power: float, soc: float) -> dict[str, float]:
        v = float(bat.rint_voltage(battery, soc, current)) - 0.4
        return {"v_bus": v, "generator_current": max(power / v - current, 0.5),
                "v1": bat.polarisation(battery)[0] * current}

    return Unit(topo, {"throttle_cmd": 0.4}, ("throttle_cmd",), {}, start, float(hardware["bus"].nominal_voltage),
                {"throttle_cmd": (0.0, 1.0)})


def held(topo: Topology, references: Mapping[str, float], load_power: float, soc: float, input_voltage: float,
         bus_voltage: float, points: int = 8) -> SteadyState:
    """The semi-active steady state at ``load_power`` [W], converter ``references`` given, the rectifier side at
    ``input_voltage`` by the throttle: reached by continuation from a 15 A constant-current load at about
    ``bus_voltage`` (from the default guess the P/v load falls to v_dc -> inf; if the first step fails from the
    topology's guess, again with the DC side at ``bus_voltage`` and each converter at its reference). RuntimeError
    when the engine cannot hold that: no steady state, or one beyond full throttle (the solve does not bound it)."""
    solve = lambda load, guess=None: topo.steady_state(  # noqa: E731
        {"throttle_cmd": 0.3, **references}, {"load_current": 0.0, "load_power": 0.0, **load}, soc=soc,
        targets={"input_voltage": input_voltage}, solve_for=["throttle_cmd"], guess=guess)
    try:
        point = solve({"load_current": 15.0})
    except RuntimeError:  # from the DC side where the references put it, not the topology's nominal guess
        point = solve({"load_current": 15.0}, {"v_dc": bus_voltage, **{
            n.replace("converter_ref_", "v_converter_"): v for n, v in references.items()}})
    for p in np.linspace(15.0 * bus_voltage, load_power, points):
        point = solve({"load_power": float(p)}, point.states)
    if not 0.0 <= point.inputs["throttle_cmd"] <= 1.0:
        raise RuntimeError(f"held: load_power = {load_power:g} W needs throttle_cmd = {point.inputs['throttle_cmd']:.3g} "
                           f"to hold the rectifier side at {input_voltage:g} V; expected a load the engine holds "
                           "(throttle in [0, 1])")
    return point


def semi_active(topo: Topology, hardware: Mapping, converters: int, input_voltage: float,
                bus_voltage: float) -> Unit:
    """The semi-active unit of ``topo`` (``topologies.semi_active`` with ``converters``; ``hardware``: converter,
    bus_dc): throttle and shared converter reference solved, the rectifier side at ``input_voltage``; each sweep
    starts from :func:`held` with the converters sharing the load at ``bus_voltage`` and the battery idle."""
    converter, bus, battery = hardware["converter"], hardware["bus_dc"], hardware["battery"]
    seed = held(topo, {f"converter_ref_{k}": rigs.converter_reference(converter, bus, bus_voltage, 10.0)
                       for k in range(1, converters + 1)}, 40.0 * bus_voltage, 0.8, input_voltage, bus_voltage)

    def start(current: float, power: float, soc: float) -> dict[str, float]:
        # the seed's engine with the DC side where the battery gives ``current`` through its diode (Newton from a
        # blocked diode stalls: the battery current does not move with the bus voltage there)
        v1 = bat.polarisation(battery)[0] * current
        v = float(bat.rint_voltage(battery, soc, current)) - v1 - bus.diode_forward_voltage - bus.diode_resistance * current
        ref = rigs.converter_reference(converter, bus, v, max(power / v - current, 1.0) / converters)
        return {**seed.states, **{f"v_converter_{k}": ref for k in range(1, converters + 1)}, "v_dc": v, "v1": v1,
                "throttle_cmd": seed.inputs["throttle_cmd"], "converter_ref": ref}

    reduced = rigs.shared_reference(topo)
    return Unit(reduced, {"throttle_cmd": 0.3, "converter_ref": bus_voltage}, ("throttle_cmd", "converter_ref"),
                {"input_voltage": float(input_voltage)}, start, float(bus.nominal_voltage),
                {"throttle_cmd": (0.0, 1.0), "converter_ref": (converter.output_voltage_min, converter.output_voltage_max)})
