"""Power-train topologies assembled from the component models (thesis sec. 3.10, 5.1).

Four plants, each returned as a :class:`Topology`:

* :func:`battery_only`: Thevenin battery straight on the bus capacitor;
* :func:`passive`: engine-generator set through the diode bridge on the bus, battery
  behind its blocking diode (passive load sharing, fig. 3.49, 5.1);
* :func:`semi_active`: engine-generator set on the rectifier capacitor ``C_in``, N
  parallel closed-loop buck converters behind blocking diodes on the DC bus, battery
  behind its diode (semi-active load sharing, fig. 3.50, 5.2);
* :func:`semi_active_bus`: the DC-bus side of the semi-active plant, its converters fed
  from a stiff source (the bus-side study of sec. 5.4.2).

The load on the bus is three disturbances, each 0 when not given: ``load_current`` (A),
``load_conductance`` (S) and ``load_power`` (W), drawing ``i = I + G v_bus + P / v_bus``;
a resistor R is ``G = 1/R``, a current step ``I``, propeller drives behind their ESCs
(which hold their shaft power whatever the bus voltage) ``P``.
Currents are positive in the direction of normal power flow (out of the sources,
into the bus).

Power-flow bookkeeping: each topology has a CasADi Function of named power flows (W)
evaluated from the component models. The balance

    engine_shaft + battery_chemical = stored (kinetic, inductor, capacitors,
                                      polarisation) + losses + load

closes exactly (to round-off) at any state, transient or steady; ``fuel_power``
(fuel mass flow x LHV) is reported beside it, fuel-to-shaft being a map.

Steady states are solved with SoC held (it drifts whenever the battery delivers
current, so it has no equilibrium): :meth:`Topology.steady_state` solves all other
states, and the returned point holds SoC among the states so :meth:`Topology.linearise`
linearises the whole plant (whose SoC row then carries the constant drift ``-i_b / Q``).
When Newton fails from the guess with every input given, it is tried scaled, from
where the plant settles, then by continuation in load; a point is accepted only with
its bus voltages between 0 and the plausible bus voltage's top. A load the sources
cannot hold raises RuntimeError naming the load, the solver status and the residual
of each attempt (from :func:`hybriddesign.powertrain.plant.steady_state`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from hybriddesign.models import battery as bat
from hybriddesign.models import engine
from hybriddesign.models.battery import BatteryParams
from hybriddesign.models.bus import BusParams
from hybriddesign.models.dcdc import CascadeGains, ConverterParams
from hybriddesign.models.engine import EngineParams
from hybriddesign.models.generator import MachineParams
from hybriddesign.models.params import plausible_ranges
from hybriddesign.models.rectifier import RectifierParams
from hybriddesign.powertrain import branches, linear
from hybriddesign.powertrain.branches import RPM  # noqa: F401 (rad/s to rpm, used by callers)
from hybriddesign.powertrain import plant as plant_mod
from hybriddesign.powertrain.linear import Linearisation
from hybriddesign.powertrain.plant import Plant, SteadyState

LOAD = ("load_current", "load_conductance", "load_power")
SOURCES = ("engine_shaft", "battery_chemical", "input_source")
INFO = ("fuel_power",)
CONTINUATION_STEPS = 4  # steps of each phase of a load continuation
SETTLE_TIME = 30.0  # s a plant is simulated from a guess Newton fails from (engine run-ups take seconds)

@dataclass(frozen=True)
class Topology:
    """A power-train plant with its power-flow bookkeeping.

    ``plant``: the ODE; ``flows``: CasADi Function ``(x, u, p, d) -> W`` of
    the flows named in ``flow_names``; ``sources`` / ``sinks`` split them for the
    balance, the rest (``fuel_power``) is information; ``guess``: default states for
    the steady-state solver (near the nominal operating point).
    """

    plant: Plant
    flows: ca.Function
    flow_names: tuple[str, ...]
    sources: tuple[str, ...]
    sinks: tuple[str, ...]
    guess: Mapping[str, float] = field(default_factory=dict)

    def flow_values(self, states: Mapping[str, float], inputs: Mapping[str, float],
                    disturbances: Mapping[str, float]) -> dict[str, float]:
        """Named power flows (W) at a state, from name mappings."""
        p = self.plant
        args = (p.pack("states", states), p.pack("inputs", inputs), p.p0, p.pack("disturbances", disturbances))
        return dict(zip(self.flow_names, np.asarray(self.flows(*args), dtype=float).ravel()))

    def balance(self, states: Mapping[str, float], inputs: Mapping[str, float],
                disturbances: Mapping[str, float]) -> tuple[float, float]:
        """``(sources - sinks, sum of |flows|)`` in W: the residual and its scale."""
        f = self.flow_values(states, inputs, disturbances)
        residual = sum(f[n] for n in self.sources) - sum(f[n] for n in self.sinks)
        return residual, sum(abs(f[n]) for n in self.sources + self.sinks)

    def steady_state(
        self,
        inputs: Mapping[str, float],
        disturbances: Mapping[str, float],
        soc: float = 0.5,
        targets: Mapping[str, float] | None = None,
        solve_for: Sequence[str] = (),
        guess: Mapping[str, float] | None = None,
    ) -> SteadyState:
        """Equilibrium of all states but SoC (held at ``soc``).

        ``inputs`` gives every input; those named in ``solve_for`` are unknowns (their
        given values start the search) fixed by ``targets`` (output name -> value),
        e.g. ``solve_for=["throttle_cmd"], targets={"bus_voltage": 48}``. ``guess``
        overrides the default state guess. If Newton fails from it with every input given,
        it tries again with its unknowns scaled, then from where the plant settles
        (:meth:`_settled`), then following the load up (:meth:`_load_continuation`).
        RuntimeError when no physical equilibrium is found (e.g. a load above what the
        sources can hold).
        """
        fixed = {"soc": bat.check_soc(soc)}
        start = {**self.guess, **(guess or {}), **{n: inputs[n] for n in solve_for}, **fixed}
        solve = lambda load, first, scaled=True: plant_mod.steady_state(  # noqa: E731
            self.plant, inputs, load, first, targets, fixed=fixed, bounds=self._bounds(), scaled=scaled)
        try:
            return solve(disturbances, start, scaled=False)
        except RuntimeError as direct:
            if solve_for:  # a target may hold over a range of inputs (a blocked battery's zero current)
                raise
            notes = [str(direct)]
        retries = [lambda: solve(disturbances, start), lambda: self._settled(solve, inputs, disturbances, start)]
        retries += [lambda ramp=ramp: self._load_continuation(solve, inputs, disturbances, start, ramp)
                    for ramp in ((False, True) if disturbances.get("load_power") else (True,))]
        for retry in retries:
            try:
                return retry()
            except RuntimeError as failed:
                notes.append(str(failed))
        raise RuntimeError("; ".join(notes))

    def _bounds(self) -> dict[str, tuple[float, float]]:
        """Physical range of the bus voltages: 0 to the plausible bus voltage's top, V."""
        top = plausible_ranges()["bus.nominal_voltage_v"][1]
        return {n: (0.0, top) for n in ("bus_voltage", "input_voltage") if n in self.plant.outputs}

    def _load_continuation(self, solve: Callable, inputs: Mapping[str, float], disturbances: Mapping[str, float],
                           start: Mapping[str, float], ramp: bool) -> SteadyState:
        """The load reached in steps, each point starting the next.

        The load, its constant power ``P`` drawn as the current it draws at the guess's
        bus voltage ``v0``, is applied at once or (``ramp``) in steps; then ``P / v0`` is
        traded for ``P``: Newton on the stiff ``P / v`` term from a guess can run the bus
        voltage away.
        """
        p = self.plant
        d = {**dict.fromkeys(LOAD, 0.0), **disturbances}
        x0, u0 = p.pack("states", {s: start[s] for s in p.states}), p.pack("inputs", inputs)
        v0 = float(p.output(x0, u0, p.p0, p.pack("disturbances", d))[p.index("outputs", "bus_voltage")])
        current, power = d["load_current"] + d["load_power"] / v0, d["load_power"]
        shares = np.linspace(0.0, 1.0, CONTINUATION_STEPS + 1)[1:]
        steps = [{"load_current": s * current, "load_conductance": s * d["load_conductance"], "load_power": 0.0}
                 for s in (shares if ramp else [1.0])]
        steps += [{**d, "load_current": current - s * power / v0, "load_power": s * power} for s in shares if power]
        for step in steps:
            try:
                point = solve(step, start)
            except RuntimeError as failed:
                shown = ", ".join(f"{k} = {v:.4g}" for k, v in step.items())
                raise RuntimeError(f"continuation in load failed at {shown}") from failed
            start = point.states
        return point

    def _settled(self, solve: Callable, inputs: Mapping[str, float], disturbances: Mapping[str, float],
                 start: Mapping[str, float]) -> SteadyState:
        """Newton from where the plant settles in :data:`SETTLE_TIME` from the guess, inputs and SoC held.

        A guess outside Newton's basin still lies in the basin of a stable equilibrium
        the plant's own trajectory reaches (the engine running up to the speed of its
        load, say).
        """
        p = self.plant
        x = ca.SX.sym("x", len(p.states))
        held = np.array([s != "soc" for s in p.states], dtype=float)
        ode = p.rhs(x, p.pack("inputs", inputs), p.p0, p.pack("disturbances", disturbances))
        settle = ca.integrator(f"{p.name}_settle", "cvodes", {"x": x, "ode": ode * held}, 0.0, SETTLE_TIME,
                               {"disable_internal_warnings": True, "max_num_steps": 5000})
        try:
            xf = settle(x0=p.pack("states", {s: start[s] for s in p.states}))["xf"]
        except RuntimeError as failed:
            raise RuntimeError(f"the plant did not settle in {SETTLE_TIME:g} s from the guess (it stalled or "
                               f"left its domain)") from failed
        return solve(disturbances, {**start, **p.unpack("states", xf)})

    def linearise(self, point: SteadyState) -> Linearisation:
        """A, B, C, D (and E, F for the disturbances) of the full plant at ``point``."""
        return linear.linearise(self.plant, point)


# --- argument checks ---------------------------------------------------------------


def _require(topology: str, name: str, value: Any, cls: type) -> None:
    """TypeError naming the argument and the expected component kind."""
    if not isinstance(value, cls):
        got = getattr(value, "kind", None) or type(value).__name__
        raise TypeError(
            f"{topology}: argument {name!r} must be {cls.kind} parameters ({cls.__name__}), got {got}"
        )


# --- building a Topology -----------------------------------------------------------


def _build(name: str, states: Sequence[str], inputs: Sequence[str], equations: Callable,
           guess: Mapping[str, float], scales: Mapping[str, float], exposed: plant_mod.Exposed) -> Topology:
    """Assemble the plant and the flows Function.

    ``equations(x, u, d)`` returns ``(rates, outputs, flows)`` as name mappings; the
    parameters in ``exposed`` are the symbols it closes over.
    """
    disturbances = list(LOAD)
    full = plant_mod.assemble(name, states, inputs, disturbances, lambda x, u, d: equations(x, u, d)[:2],
                              defaults=dict.fromkeys(LOAD, 0.0), parameters=exposed, scales=scales)
    x, u, d = ca.SX.sym("x", len(states)), ca.SX.sym("u", len(inputs)), ca.SX.sym("d", len(disturbances))
    p = exposed.vector
    named = lambda names, vec: {n: vec[i] for i, n in enumerate(names)}  # noqa: E731
    _, _, flows = equations(named(states, x), named(inputs, u), named(disturbances, d))
    names = tuple(flows)
    function = ca.Function(f"{name}_flows", [x, u, p, d], [ca.vertcat(*flows.values())], ["x", "u", "p", "d"],
                           ["flows"])
    sinks = tuple(n for n in names if n not in SOURCES + INFO)
    sources = tuple(n for n in SOURCES if n in names)
    return Topology(full, function, names, sources, sinks, dict(guess))


def _scales(states: Sequence[str], inputs: Sequence[str], bus_voltage: float, speed: float = 1.0,
            current: float = 10.0, torque: float = 1.0, pressure: float = 1.0) -> dict[str, float]:
    """Typical magnitudes (SI) of the topology's states and inputs, by name, for scaling optimisers."""
    by_name = {"speed": speed, "throttle_actual": 1.0, "throttle_cmd": 1.0, "torque_lag": torque,
               "manifold_pressure": pressure, "generator_current": current, "soc": 1.0, "v1": 1.0}
    voltage = ("v_bus", "v_in", "v_dc", "v_converter_", "converter_ref_")
    by_prefix = {"inductor_current_": current, "voltage_integral_": current, "current_integral_": 1.0}
    prefixed = lambda n: next((v for k, v in by_prefix.items() if n.startswith(k)), None)  # noqa: E731
    return {n: (bus_voltage if n.startswith(voltage) else prefixed(n) or by_name[n]) for n in [*states, *inputs]}


def _engine_scales(p: EngineParams) -> dict[str, float]:
    return {"speed": p.best_speed, "torque": float(engine.torque(p, 1.0, p.best_speed)),
            "pressure": p.ambient_pressure}


PARAMETERS_DOC = """``parameters`` names scalar fields to expose as the plant's ``p`` (``"engine.inertia"``,
    ``"bus.capacitance"``; roles as the argument names), for fits and parametric MPC."""


def _components(topology: str, parts: Mapping[str, tuple[Any, type]],
                parameters: Sequence[str]) -> tuple[dict[str, Any], plant_mod.Exposed]:
    """Check each component's kind, then expose the named parameter fields as symbols."""
    for name, (value, cls) in parts.items():
        _require(topology, name, value, cls)
    return plant_mod.expose({name: value for name, (value, _) in parts.items()}, parameters)


def battery_only(battery: BatteryParams, bus: BusParams, parameters: Sequence[str] = ()) -> Topology:
    """Battery-only power train: Thevenin pack on the bus capacitor, load on the bus.

    States ``soc, v1, v_bus``; no inputs; disturbances the load. Outputs ``bus_voltage``,
    ``battery_current``, ``soc``, ``load_current``. The pack connects without a diode
    (it is the only source). ``parameters``: see :data:`PARAMETERS_DOC`.
    """
    c, exposed = _components("battery_only", {"battery": (battery, BatteryParams), "bus": (bus, BusParams)},
                             parameters)

    def equations(x, u, d):
        v = x["v_bus"]
        i_b, rates, flows = branches.battery_branch(c["battery"], x["soc"], x["v1"], v, None)
        i_load = branches.load(d, v)
        rates["v_bus"], flows["bus_capacitor"] = branches.capacitor(c["bus"].total_capacitance, v, [i_b], i_load)
        flows["load"] = v * i_load
        outputs = {"bus_voltage": v, "battery_current": i_b, "soc": x["soc"], "load_current": i_load}
        return rates, outputs, flows

    states = ["soc", "v1", "v_bus"]
    guess = {"soc": 0.5, "v1": 0.0, "v_bus": float(bat.ocv(battery, 0.5))}
    return _build("battery_only", states, [], equations, guess, _scales(states, [], bus.nominal_voltage), exposed)


def passive(
    engine: EngineParams,
    generator: MachineParams,
    rectifier: RectifierParams,
    battery: BatteryParams,
    bus: BusParams,
    engine_model: str = "single_map",
    blocking_resistance: float = 1000.0,
    blocking_width: float = 1e-3,
    parameters: Sequence[str] = (),
) -> Topology:
    """Passive load sharing (fig. 3.49, 5.1): engine-generator-bridge and battery on one bus.

    States: the engine's (``speed, throttle_actual, torque_lag`` for the single map,
    eq. 3.37-3.39; ``speed, manifold_pressure, throttle_actual`` for
    ``engine_model="mvem"``, eq. 3.36), ``generator_current`` (DC-equivalent, see
    :func:`branches.generator_branch`), ``v_bus``, ``soc``, ``v1``. Input ``throttle_cmd``;
    disturbances the load. Outputs ``bus_voltage, speed_rpm, generator_current,
    battery_current, soc, fuel_mass_flow, throttle, load_current``.

    ``blocking_resistance`` (ohm) and ``blocking_width`` (A) are modelling choices for
    the bridge's reverse blocking (leakage ``(v - E) / R_off`` when blocked; the stiff
    pole ``-R_off / L`` exists only then). ``parameters``: see :data:`PARAMETERS_DOC`.
    """
    c, exposed = _components("passive", {
        "engine": (engine, EngineParams), "generator": (generator, MachineParams),
        "rectifier": (rectifier, RectifierParams), "battery": (battery, BatteryParams), "bus": (bus, BusParams)},
        parameters)
    engine_states = branches.engine_states(engine_model)

    def equations(x, u, d):
        v = x["v_bus"]
        rates, flows, outputs = branches.engine_generator(c, engine_model, x, u["throttle_cmd"], v,
                                                  (blocking_resistance, blocking_width))
        i_b, brates, bflows = branches.battery_branch(c["battery"], x["soc"], x["v1"], v, c["bus"])
        i_load = branches.load(d, v)
        dv, stored = branches.capacitor(c["bus"].total_capacitance, v, [x["generator_current"], i_b], i_load)
        rates.update(brates, v_bus=dv)
        flows.update(bflows, bus_capacitor=stored, load=v * i_load)
        outputs.update(bus_voltage=v, battery_current=i_b, soc=x["soc"], load_current=i_load)
        return rates, outputs, flows

    states = [*engine_states, "generator_current", "v_bus", "soc", "v1"]
    guess = {**_engine_guess(engine, engine_model), "generator_current": 10.0, "v_bus": bus.nominal_voltage,
             "soc": 0.5, "v1": 0.0}
    scales = _scales(states, ["throttle_cmd"], bus.nominal_voltage, **_engine_scales(engine))
    return _build(f"passive_{engine_model}", states, ["throttle_cmd"], equations, guess, scales, exposed)


def semi_active(
    engine: EngineParams,
    generator: MachineParams,
    rectifier: RectifierParams,
    converter: ConverterParams,
    battery: BatteryParams,
    bus_in: BusParams,
    bus_dc: BusParams,
    n_converters: int = 4,
    engine_model: str = "single_map",
    blocking_resistance: float = 1000.0,
    blocking_width: float = 1e-3,
    parameters: Sequence[str] = (),
) -> Topology:
    """Semi-active load sharing (fig. 3.50, 5.2): rectifier capacitor, N buck converters, DC bus.

    The generator and bridge charge ``C_in`` (``bus_in.total_capacitance``, state
    ``v_in``). Each converter ``k`` is the closed-loop lag of eq. 4.8 (state
    ``v_converter_k``, its controlled voltage behind ``R_o``) feeding the DC bus
    (``bus_dc``, state ``v_dc``) through its blocking diode with the smooth output
    current limit (sec. 5.4.1); its input current follows from
    ``dcdc.input_current`` with the output terminal at ``v_dc + V_f + r_d i`` (so its
    loss is ``(1/eta - 1)`` times the output power). The battery feeds the DC bus
    through ``bus_dc``'s diode. Inputs ``throttle_cmd``, ``converter_ref_1..N`` (V).
    Outputs ``input_voltage, bus_voltage, speed_rpm, generator_current,
    converter_current_1..N, converter_input_current, battery_current, soc,
    fuel_mass_flow, throttle, load_current``. Other arguments as in :func:`passive`.
    """
    c, exposed = _components("semi_active", {
        "engine": (engine, EngineParams), "generator": (generator, MachineParams),
        "rectifier": (rectifier, RectifierParams), "converter": (converter, ConverterParams),
        "battery": (battery, BatteryParams), "bus_in": (bus_in, BusParams), "bus_dc": (bus_dc, BusParams)},
        parameters)
    _check_count("semi_active", n_converters)
    engine_states = branches.engine_states(engine_model)

    def equations(x, u, d):
        v_in = x["v_in"]
        rates, flows, outputs = branches.engine_generator(c, engine_model, x, u["throttle_cmd"], v_in,
                                                  (blocking_resistance, blocking_width))
        drates, dflows, doutputs, i_in = branches.dc_side(c["converter"], c["battery"], c["bus_dc"], n_converters,
                                                  x, u, d, v_in)
        dv_in, stored_in = branches.capacitor(c["bus_in"].total_capacitance, v_in, [x["generator_current"]], i_in)
        rates.update(drates, v_in=dv_in)
        flows.update(input_capacitor=stored_in, **dflows)
        outputs.update(doutputs, input_voltage=v_in)
        return rates, outputs, flows

    states = [*engine_states, "generator_current", "v_in", *branches.dc_side_states(n_converters)]
    inputs = ["throttle_cmd", *[f"converter_ref_{k}" for k in range(1, n_converters + 1)]]
    guess = {**_engine_guess(engine, engine_model), "generator_current": 5.0, "v_in": bus_in.nominal_voltage,
             **branches.dc_side_guess(bus_dc, n_converters)}
    scales = _scales(states, inputs, bus_dc.nominal_voltage, **_engine_scales(engine))
    return _build(f"semi_active_{n_converters}_{engine_model}", states, inputs, equations, guess, scales, exposed)


def semi_active_bus(
    converter: ConverterParams,
    battery: BatteryParams,
    bus_dc: BusParams,
    n_converters: int = 4,
    input_voltage: float = 48.0,
    parameters: Sequence[str] = (),
    cascade: CascadeGains | None = None,
) -> Topology:
    """The DC-bus side of :func:`semi_active` with the converters fed from a stiff source.

    The engine-generator-rectifier set is replaced by an ideal source holding the
    converters' input at ``input_voltage`` (V): the bus-side study of sec. 5.4.2
    (fig. 5.10). States ``v_converter_1..N, v_dc, soc, v1``; inputs
    ``converter_ref_1..N`` (V); outputs ``bus_voltage, converter_current_1..N,
    converter_input_current, battery_current, soc, load_current``. The source's power
    ``input_source`` (W) joins the sources of the power balance. ``parameters``: see
    :data:`PARAMETERS_DOC`. With ``cascade`` gains each converter is the primary-level
    model (``branches.cascade_converter``: states ``inductor_current_k, v_converter_k``
    (its capacitor), ``voltage_integral_k, current_integral_k``) instead of its lag.
    """
    c, exposed = _components("semi_active_bus", {
        "converter": (converter, ConverterParams), "battery": (battery, BatteryParams),
        "bus_dc": (bus_dc, BusParams)}, parameters)
    _check_count("semi_active_bus", n_converters)
    if not input_voltage > 0:
        raise ValueError(f"semi_active_bus: input_voltage = {input_voltage!r} V: expected > 0")

    def equations(x, u, d):
        rates, flows, outputs, i_in = branches.dc_side(c["converter"], c["battery"], c["bus_dc"], n_converters, x, u, d,
                                               input_voltage, cascade)
        flows["input_source"] = input_voltage * i_in
        return rates, outputs, flows

    primary = cascade is not None
    states = branches.dc_side_states(n_converters, primary)
    inputs = [f"converter_ref_{k}" for k in range(1, n_converters + 1)]
    name = f"semi_active_bus_{n_converters}" + ("_primary" if primary else "")
    return _build(name, states, inputs, equations, branches.dc_side_guess(bus_dc, n_converters, primary),
                  _scales(states, inputs, bus_dc.nominal_voltage), exposed)


def _check_count(topology: str, n_converters: Any) -> None:
    if isinstance(n_converters, bool) or not isinstance(n_converters, int) or n_converters < 1:
        raise ValueError(f"{topology}: n_converters = {n_converters!r}: expected an integer >= 1")


def _engine_guess(p: EngineParams, model: str) -> dict[str, float]:
    """Engine states near a light-load point at the speed of best torque."""
    throttle = 0.3
    guess = {"speed": p.best_speed, "throttle_actual": throttle}
    if model == "mvem":
        guess["manifold_pressure"] = 0.5 * p.ambient_pressure
    else:
        guess["torque_lag"] = float(engine.torque(p, throttle, p.best_speed))
    return guess
