"""The thesis' control loops: processes, damping-optimum designs and the controllers they give.

- DC-bus voltage through the engine throttle (sec. 5.3, fig. 5.4-5.6): the eq. 5.5
  process at a steady state of the passive plant (:func:`bus_process`), its design by
  one of three rules (:func:`bus_voltage_design`), its gains (:func:`bus_gains`) and the
  throttle PID behind a voltage sensor lag (:func:`bus_controller`);
- buck converter voltage/current cascade (sec. 5.4.1, fig. 5.7-5.9):
  :func:`buck_cascade_pi`, on a rig :func:`buck_cascade_design`, :func:`buck_cascade_controller`;
- centralised load sharing of parallel converters (sec. 5.4.2, eq. 5.17-5.21):
  :func:`load_sharing_pi`, :func:`load_sharing_design`, :func:`load_sharing_controller`;
- multirotor rate and attitude loops (sec. 5.5): :func:`rate_loop`, :func:`attitude_loop`.

Processes are frozen dataclasses of SI quantities, checked on creation; designs are
:class:`~.damping_optimum.Design`; controllers are traced laws (:class:`~.laws.TracedLaw`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from numpy.polynomial import polynomial as P

from hybriddesign.control import damping_optimum as do
from hybriddesign.control.laws import TracedLaw
from hybriddesign.control.lti import lag_polynomial
from hybriddesign.control.pid import PIDGains, coefficients, pid_law
from hybriddesign.models import dcdc, ops
from hybriddesign.models import engine as engine_model
from hybriddesign.models import rectifier as rectifier_model
from hybriddesign.models.bus import BusParams
from hybriddesign.models.params import check_quantities, quantity
from hybriddesign.powertrain import branches, rigs
from hybriddesign.powertrain.plant import SteadyState
from hybriddesign.powertrain.topologies import Topology

BUS_DESIGNS = ("numeric_pid", "thesis_pid", "pi_summed")

# --- DC-bus voltage via the throttle (sec. 5.3) ---------------------------------------


@dataclass(frozen=True)
class BusVoltageProcess:
    """Engine-generator-bus process of the DC-bus voltage loop (fig. 5.4, eq. 5.3-5.8)."""

    torque_gain: float = quantity("nm", gt=0, doc="K_MT: engine torque per unit throttle command at the operating point")
    inertia: float = quantity("kgm2", gt=0, doc="J: inertia at the engine shaft")
    emf_constant: float = quantity("vs_per_rad", gt=0, doc="K_EQ: DC-equivalent generator EMF per generator speed")
    resistance: float = quantity("ohm", gt=0, doc="R_EQ: DC-equivalent generator + rectifier resistance")
    inductance: float = quantity("h", ge=0, doc="L_EQ: DC-equivalent generator inductance")
    capacitance: float = quantity("f", gt=0, doc="C_DC: bus capacitance")
    lags: tuple = quantity("s", gt=0, doc="small lags summed into T_SigmaICE: throttle servo, torque development, dead time, sampling (eq. 5.3-5.4)")
    gear_ratio: float = quantity("1", 1.0, gt=0, doc="i_g: engine speed / generator speed")

    def __post_init__(self) -> None:
        check_quantities(self, "BusVoltageProcess")


def bus_voltage_model(process: BusVoltageProcess) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Throttle -> bus voltage ``(num, den, K_PV, T_PV)`` of eq. 5.5 with eq. 5.6-5.8, 5.14-5.15.

    ``G_p = K_MT / (K_PV s prod(1 + T_i s) (1 + T_PV s + T_PV T_EQ s^2))``,
    ``K_PV = (J + K*^2 C) / K*``, ``T_PV = J C R / (J + K*^2 C)``, ``K* = K_EQ / i_g``.
    """
    k_star = process.emf_constant / process.gear_ratio
    stiffness = process.inertia + k_star**2 * process.capacitance
    k_pv = stiffness / k_star
    t_pv = process.inertia * process.capacitance * process.resistance / stiffness
    t_eq = process.inductance / process.resistance
    den = P.polymul(P.polymul([0.0, k_pv], lag_polynomial(process.lags)), [1.0, t_pv, t_pv * t_eq])
    return np.array([process.torque_gain]), den, k_pv, t_pv


def bus_voltage_pid(process: BusVoltageProcess, ratios: Sequence[float] = (do.OPTIMAL,) * 3) -> do.Design:
    """DC-bus voltage PID through the engine throttle (eq. 5.9-5.15).

    Designed on the eq. 5.10 approximation (``T_PV >> T_EQ``) with the lags summed
    into ``T_SigmaICE`` (eq. 5.3); the achieved ratios are those of the full eq. 5.5.
    Gain K_R in throttle units per volt.
    """
    num, den, k_pv, t_pv = bus_voltage_model(process)
    k_r, t_i, t_d = do.pid_integrator_two_lags(process.torque_gain / k_pv, t_pv, sum(process.lags), ratios)
    return do.make_design("PID", k_r, t_i, t_d, num, den, ratios)


def held_point(topo: Topology, reference: float, load: Mapping[str, float], soc: float) -> SteadyState:
    """Steady state with the bus held at ``reference`` by the throttle (search started at that bus voltage)."""
    full = topo.plant.unpack("disturbances", topo.plant.pack("disturbances", load))
    current = branches.load(full, reference)
    return topo.steady_state({"throttle_cmd": 0.3}, load, soc=soc, targets={"bus_voltage": reference},
                             solve_for=["throttle_cmd"], guess={"v_bus": reference, "generator_current": current})


def sharing_held_point(converter: dcdc.ConverterParams, bus: BusParams, topo: Topology, reference: float,
                       load: Mapping[str, float], soc: float) -> SteadyState:
    """Steady state of a semi-active topology with its converters' references tied (``rigs.shared_reference``:
    input ``converter_ref``) with the bus held at ``reference`` by that reference, as the centralised
    load-sharing PI holds it (eq. 5.17-5.21); the search starts at the reference that delivers the load
    current shared equally with the battery idle (:func:`rigs.converter_reference`)."""
    full = topo.plant.unpack("disturbances", topo.plant.pack("disturbances", load))
    current = branches.load(full, reference)
    converters = [n for n in topo.plant.states if n.startswith("v_converter_")]
    if not current / len(converters) < converter.current_limit:
        raise RuntimeError(f"{topo.plant.name}: load current {current:g} A at {reference:g} V: beyond the "
                           f"{len(converters)} converters' current limit {converter.current_limit:g} A each")
    start = rigs.converter_reference(converter, bus, reference, current / len(converters))
    return topo.steady_state({"converter_ref": start}, load, soc=soc, targets={"bus_voltage": reference},
                             solve_for=["converter_ref"], guess={**dict.fromkeys(converters, start), "v_dc": reference})


def bus_process(hardware: Mapping, point: SteadyState, lags: Sequence[float]) -> BusVoltageProcess:
    """The eq. 5.5 process at a steady state of the passive plant (fig. 5.4, eq. 5.3-5.8).

    ``K_MT`` from the engine's single-map linearisation (fig. 3.23), ``K_EQ = dE/dw``
    and ``R_EQ = -dv/di`` of the generator-rectifier DC equivalent (eq. 3.130-3.131,
    including the commutation overlap), ``L_EQ`` the generator inductance, ``C_DC`` the
    bus capacitance, ``J`` engine plus generator rotor. ``lags`` [s] are added to the
    throttle servo and the combustion dead time ``60/n`` (eq. 3.39) in ``T_SigmaICE``.
    ``hardware`` maps the roles ``engine``, ``generator``, ``rectifier``, ``bus`` to their parameters.
    """
    e, g, r = hardware["engine"], hardware["generator"], hardware["rectifier"]
    speed, current = point.states["speed"], point.states["generator_current"]
    _, (dv_dw, dv_di) = ops.jacobians(lambda w, i: rectifier_model.generator_rectifier_dc(g, r, w, i)["voltage"],
                                      (speed, current))
    throttle = min(max(point.inputs["throttle_cmd"], 0.0), 1.0)
    torque_gain = engine_model.linearise(e, throttle, speed).torque_gain
    all_lags = (e.servo_time_constant, float(engine_model.dead_time(speed)), *(t for t in lags if t > 0))
    return BusVoltageProcess(torque_gain=torque_gain, inertia=e.inertia + g.inertia, emf_constant=float(dv_dw[0, 0]),
                             resistance=-float(dv_di[0, 0]), inductance=g.inductance,
                             capacitance=hardware["bus"].total_capacitance, lags=all_lags)


def bus_voltage_design(process: BusVoltageProcess, rule: str, ratio: float) -> do.Design:
    """The bus-voltage controller by one of :data:`BUS_DESIGNS`; gain in throttle per volt.

    ``numeric_pid``: PID whose closed loop on the full eq. 5.5 process has the ratios
    D2 = D3 = D4 = ``ratio`` (:func:`~.damping_optimum.design_numeric`); ``thesis_pid``:
    the closed form eq. 5.11-5.13 (:func:`bus_voltage_pid`); ``pi_summed``: PI for the
    integrator with all lags summed, eq. 5.30-5.32.
    """
    if rule not in BUS_DESIGNS:
        raise ValueError(f"bus-voltage design {rule!r}: expected one of {', '.join(BUS_DESIGNS)}")
    if rule == "thesis_pid":
        return bus_voltage_pid(process, (ratio,) * 3)
    num, den, k_pv, t_pv = bus_voltage_model(process)
    if rule == "numeric_pid":
        return do.design_numeric(num, den, "PID", (ratio,) * 3)
    kp, ti = do.pi_integrator_lag(process.torque_gain / k_pv, t_pv + sum(process.lags), (ratio,) * 2)
    return do.make_design("PI", kp, ti, 0.0, num, den, (ratio,) * 2)


def bus_loop_lags(period: float, sensor_lag: float, rule: str) -> tuple[float, float, float]:
    """Controller-side lags of the bus-voltage loop for the design: the zero-order hold as
    ``T/2`` (the rule of every loop of this module), the sensor lag, and for the PID rules the
    derivative filter ``T_f = T`` of :func:`bus_gains` as a lag on the controller output."""
    return period / 2, sensor_lag, period if rule != "pi_summed" else 0.0


def bus_gains(design: do.Design, period: float, gain_scale: float = 1.0) -> PIDGains:
    """Discrete gains of a bus-voltage design: throttle limited to [0, 1], the derivative
    filtered at the sample time ``period``, ``K_R`` times ``gain_scale`` (sec. 6.2.2 ran below design)."""
    gains = PIDGains.from_design(design, tf=period if design.derivative_time > 0 else 0.0, u_min=0.0, u_max=1.0)
    return dataclasses.replace(gains, kp=gains.kp * gain_scale)


def bus_controller(gains: PIDGains, period: float, sensor_lag: float, reference: float,
                   integral: float) -> TracedLaw:
    """Throttle PID on the bus voltage seen through a first-order sensor lag.

    The sensor ``T_s dv_f/dt = v - v_f`` is discretised by backward Euler at the
    controller's sample time (``v_f += dt / (T_s + dt) (v - v_f)``; ``T_s = 0`` passes
    the measurement through), then :func:`pid_law` acts on ``v_f``. State
    ``[v_f, integral, derivative, x_prev]``; ``integral`` preloads the integrator.
    Parameters ``[dt / (T_s + dt), reference, PID coefficients]`` (kernel inputs).
    """
    values = (period / (sensor_lag + period), reference, *coefficients(gains, period))

    def update(state, signals, parameters=values):
        a, r, *pid = parameters
        filtered = state[0] + a * (signals[0] - state[0])
        u, nxt = pid_law(gains, period, state[1:], r, filtered, values=pid)
        return [u], [filtered, *nxt]

    def initial(signals):
        return np.array([signals[0], integral, 0.0, reference - signals[0]], dtype=float)

    return TracedLaw("bus_voltage_pid", period, ("bus_voltage",), ("throttle_cmd",), 4, update, initial, values)


# --- buck converter cascade (sec. 5.4.1) -----------------------------------------------


@dataclass(frozen=True)
class BuckProcess:
    """Averaged buck converter for the cascade voltage/current PI (sec. 5.4.1, fig. 5.7)."""

    input_voltage: float = quantity("v", gt=0, doc="v_in: input (rectified bus) voltage")
    inductance: float = quantity("h", gt=0, doc="L: converter inductance")
    inductor_resistance: float = quantity("ohm", gt=0, doc="R_L: inductor and switch resistance")
    capacitance: float = quantity("f", gt=0, doc="C_out: output capacitance")
    current_lags: tuple = quantity("s", gt=0, doc="PWM first-order lag, current sensing, sampling")
    voltage_lags: tuple = quantity("s", gt=0, doc="voltage sensing and sampling lags")

    def __post_init__(self) -> None:
        check_quantities(self, "BuckProcess")


def buck_cascade_pi(
    process: BuckProcess,
    current_ratios: Sequence[float] = (do.OPTIMAL,) * 2,
    voltage_ratios: Sequence[float] = (do.OPTIMAL,) * 2,
) -> do.CascadeDesign:
    """Buck converter voltage/current cascade PI (sec. 5.4.1; the thesis gives no formulas).

    Current loop: duty -> inductor current ``(v_in/R_L) / (1 + (L/R_L) s)`` times the
    current lags, PI by :func:`pi_two_lags` (output voltage taken as a disturbance).
    Voltage loop: the current loop as ``1/(1 + T_ei s)`` (eq. 5.16) into the capacitor
    ``1/(C s)`` with the voltage lags, PI by :func:`pi_integrator_lag` with
    ``T = T_ei + sum(voltage lags)`` (load current as a disturbance).
    Current gain in duty per ampere, voltage gain in amperes per volt.
    """
    p = process
    k_i, t_l = p.input_voltage / p.inductor_resistance, p.inductance / p.inductor_resistance
    kr_i, ti_i = do.pi_two_lags(k_i, t_l, sum(p.current_lags), current_ratios)
    den_i = P.polymul([1.0, t_l], lag_polynomial(p.current_lags))
    current = do.make_design("PI", kr_i, ti_i, 0.0, [k_i], den_i, current_ratios)

    t_ei = current.equivalent_time
    kr_u, ti_u = do.pi_integrator_lag(1.0 / p.capacitance, t_ei + sum(p.voltage_lags), voltage_ratios)
    den_u = P.polymul([0.0, p.capacitance], lag_polynomial((t_ei, *p.voltage_lags)))
    voltage = do.make_design("PI", kr_u, ti_u, 0.0, [1.0], den_u, voltage_ratios)
    return do.CascadeDesign(current, voltage)


def buck_cascade_design(converter: dcdc.ConverterParams, rig: rigs.BuckCascadeRig,
                        ratios: Sequence[float]) -> do.CascadeDesign:
    """Damping-optimum cascade for the rig: PWM lag, sensor lag and half a sample (ZOH) in each loop."""
    half = rig.sample_time / 2
    process = BuckProcess(
        input_voltage=rig.input_voltage, inductance=converter.inductance,
        inductor_resistance=converter.inductor_resistance, capacitance=converter.capacitance,
        current_lags=(rig.pwm_lag, rig.current_sensor_lag, half), voltage_lags=(rig.voltage_sensor_lag, half))
    return buck_cascade_pi(process, ratios, ratios)


def buck_cascade_controller(converter: dcdc.ConverterParams, rig: rigs.BuckCascadeRig, design: do.CascadeDesign,
                            v_ref: float, i_start: float) -> TracedLaw:
    """Voltage PI -> current reference limited to ``[0, I_max]`` -> current PI -> duty in [0, 1].

    Both PIs with back-calculation anti-windup (:func:`pid_law`); integrators preloaded
    at the steady state of load ``i_start``. Reads the measured outputs of
    :func:`~hybriddesign.powertrain.rigs.buck_rig_plant`.
    """
    voltage = PIDGains.from_design(design.voltage, u_min=0.0, u_max=converter.current_limit)
    current = PIDGains.from_design(design.current, u_min=0.0, u_max=1.0)
    ts = rig.sample_time
    duty0 = rigs.buck_duty(converter, rig, v_ref, i_start)
    values = (v_ref, *coefficients(voltage, ts), *coefficients(current, ts))
    split = 1 + len(coefficients(voltage, ts))

    def update(state, signals, parameters=values):
        v, i = signals
        i_ref, sv = pid_law(voltage, ts, state[:3], parameters[0], v, values=parameters[1:split])
        duty, si = pid_law(current, ts, state[3:], i_ref, i, values=parameters[split:])
        return [duty, i_ref], [*sv, *si]

    def initial(signals):
        v, i = signals
        return [i_start, 0.0, v_ref - v, duty0, 0.0, i_start - i]

    return TracedLaw("buck_cascade", ts, ("output_voltage_measured", "inductor_current_measured"),
                      ("duty", "current_reference"), 6, update, initial, values)


# --- centralised load sharing (sec. 5.4.2) ---------------------------------------------


@dataclass(frozen=True)
class LoadSharingProcess:
    """Parallel buck converters feeding the DC bus through blocking diodes (eq. 5.17)."""

    converter_lag: float = quantity("s", gt=0, doc="T_eu: equivalent lag of each voltage-controlled converter")
    diode_resistance: float = quantity("ohm", gt=0, doc="r_d: blocking diode dynamic resistance")
    capacitance: float = quantity("f", gt=0, doc="C_dc: DC bus capacitance")
    converters: float = quantity("count", gt=0, integer=True, doc="nu_conv: number of parallel converters")
    sensor_lag: float = quantity("s", gt=0, doc="T_dc: bus voltage sensor (and sampling) lag")

    def __post_init__(self) -> None:
        check_quantities(self, "LoadSharingProcess")


def load_sharing_pi(process: LoadSharingProcess, ratios: Sequence[float] = (do.OPTIMAL,) * 2) -> do.Design:
    """Centralised load-sharing PI on the bus voltage (eq. 5.17-5.21).

    ``T_Sigma_dc = T_dc + r_d C_dc / nu`` (the thesis prints a product; the lags add).
    Unit-gain process from the converters' voltage-reference offset to the measured
    bus voltage. Achieved ratios with the three lags kept separate.
    """
    p = process
    t_charge = p.diode_resistance * p.capacitance / p.converters
    k_r, t_i = do.pi_two_lags(1.0, p.converter_lag, p.sensor_lag + t_charge, ratios)
    den = lag_polynomial((p.converter_lag, t_charge, p.sensor_lag))
    return do.make_design("PI", k_r, t_i, 0.0, [1.0], den, ratios)


def load_sharing_design(converter: dcdc.ConverterParams, bus: BusParams, rig: rigs.LoadSharingRig, n: int,
                        ratios: Sequence[float]) -> do.Design:
    """Centralised PI by eq. 5.17-5.21: ``T_Sigma_dc`` = sensor lag + half a sample + charging lag.

    The charging lag uses the whole series resistance of a converter branch,
    ``R_o + r_d`` (the thesis writes ``r_d``, the converters' droop being part of it here).
    """
    process = LoadSharingProcess(
        converter_lag=converter.time_constant, diode_resistance=converter.output_resistance + bus.diode_resistance,
        capacitance=bus.total_capacitance, converters=n, sensor_lag=rig.sensor_lag + rig.sample_time / 2)
    return load_sharing_pi(process, ratios)


def load_sharing_controller(design: do.Design, rig: rigs.LoadSharingRig, n: int, v_ref: float | str,
                            start_reference: float) -> TracedLaw:
    """The PI on the measured bus voltage writing one voltage reference to all ``n`` converters.

    ``v_ref`` is a number or the name of a set-point channel (an energy manager's bus reference).
    Output limited to the rig's ``[reference_min, reference_max]``; the integrator
    starts at ``start_reference`` (bumpless start from a steady state).
    """
    gains = PIDGains.from_design(design, u_min=rig.reference_min, u_max=rig.reference_max)
    ts = rig.sample_time
    fixed = () if isinstance(v_ref, str) else (float(v_ref),)
    values = (*fixed, *coefficients(gains, ts))

    def target(signals, parameters):
        return signals[1] if isinstance(v_ref, str) else parameters[0]

    def update(state, signals, parameters=values):
        u, nxt = pid_law(gains, ts, state, target(signals, parameters), signals[0], values=parameters[len(fixed):])
        return [u] * n, list(nxt)

    return TracedLaw("load_sharing", ts, ("bus_voltage_measured", *([v_ref] if isinstance(v_ref, str) else [])),
                      tuple(f"converter_ref_{k}" for k in range(1, n + 1)), 3, update,
                      lambda signals: [start_reference, 0.0, target(signals, values) - signals[0]], values)


# --- multirotor rate and attitude (sec. 5.5) -------------------------------------------


@dataclass(frozen=True)
class RateProcess:
    """One multirotor axis from normalised command to angular rate (sec. 5.5.1)."""

    gain: float = quantity("rad_per_s2", gt=0, doc="K_P = M_max / J: angular acceleration per unit command")
    torque_lag: float = quantity("s", gt=0, doc="T_P (T_m): lag between command and torque")
    filter_lags: tuple = quantity("s", gt=0, doc="roll-off and feedback filter lags, summed into T_Sigma0 (eq. 5.22)")

    def __post_init__(self) -> None:
        check_quantities(self, "RateProcess")


def rate_loop(process: RateProcess, ratios: Sequence[float] = (do.OPTIMAL,) * 3) -> do.Design:
    """Rate loop I+PD with reference feed-forward (eq. 5.22-5.28)."""
    num = [process.gain]
    den = P.polymul([0.0, 1.0, process.torque_lag], lag_polynomial(process.filter_lags))
    k_r, t_i, t_d = do.pid_integrator_two_lags(process.gain, process.torque_lag, sum(process.filter_lags), ratios)
    return do.make_design("I+PD", k_r, t_i, t_d, num, den, ratios)


def attitude_loop(rate: do.Design, lags: Sequence[float] = (), ratios: Sequence[float] = (do.OPTIMAL,) * 2) -> do.Design:
    """Attitude loop I+P with reference feed-forward (eq. 5.29-5.33).

    Designed on the rate loop as ``1/(1 + T_er s)`` (eq. 5.29) plus the summed
    ``lags`` [s]; the achieved ratios use the rate loop's full characteristic
    polynomial ``1/A_cr(s)`` (its feed-forward zero left out) and the lags.
    """
    k_r, t_i = do.pi_integrator_lag(1.0, rate.equivalent_time + sum(lags), ratios)
    den = P.polymul(P.polymul([0.0, 1.0], rate.characteristic), lag_polynomial(lags))
    return do.make_design("I+P", k_r, t_i, 0.0, [1.0], den, ratios)
