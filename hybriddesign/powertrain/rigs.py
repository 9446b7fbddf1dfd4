"""Test rigs of the thesis' converter loops (sec. 5.4) and the physics inverses that start them.

- :class:`BuckCascadeRig` (preset kind ``buck_cascade``) and :func:`buck_rig_plant`: one
  averaged buck stage (eq. 3.107-3.111) with the PWM as a first-order lag and sensed
  current and voltage, the plant of fig. 5.9;
- :class:`LoadSharingRig` (preset kind ``load_sharing``): what the load-sharing loop of
  fig. 5.10 needs beyond converter, bus and battery (run on ``topologies.semi_active_bus``);
- :func:`with_sensor_lags`: any plant with first-order sensors on chosen outputs (:func:`sensed_point`: a
  steady state of it);
- :func:`shared_reference`: a semi-active topology with its converters' references one input
  (what the centralised load-sharing PI writes to all of them);
- :func:`buck_duty`, :func:`converter_reference`, :func:`onset_soc`: the steady duty,
  converter reference and battery SoC that put a rig where a study starts it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Mapping, Sequence

import casadi as ca
from scipy import optimize

from hybriddesign.models import battery as bat
from hybriddesign.models import dcdc
from hybriddesign.models.bus import BusParams
from hybriddesign.models.params import Params, quantity
from hybriddesign.powertrain.plant import Exposed, Plant, SteadyState, assemble
from hybriddesign.powertrain.topologies import Topology

BUCK_STATES = ("inductor_current", "output_voltage", "duty_applied")


@dataclass(frozen=True)
class BuckCascadeRig(Params):
    """What the cascade of fig. 5.9 needs beyond the converter: input, PWM, sensing, sampling."""

    kind: ClassVar[str] = "buck_cascade"
    input_voltage: float = quantity("v", gt=0, doc="converter input voltage (rectifier-side bus)")
    pwm_lag: float = quantity("us", gt=0, doc="first-order lag of the PWM modulator on the duty")
    current_sensor_lag: float = quantity("us", gt=0, doc="inductor-current sensing filter lag")
    voltage_sensor_lag: float = quantity("us", gt=0, doc="output-voltage sensing filter lag")
    sample_time: float = quantity("us", gt=0, doc="sample time of the digital cascade controller")

    def scaled_lags(self, scale: float) -> "BuckCascadeRig":
        """The rig with its PWM lag, both sensor lags and the sample time multiplied by ``scale``."""
        return self.replace(pwm_lag=self.pwm_lag * scale, current_sensor_lag=self.current_sensor_lag * scale,
                            voltage_sensor_lag=self.voltage_sensor_lag * scale, sample_time=self.sample_time * scale)


@dataclass(frozen=True)
class LoadSharingRig(Params):
    """What the load-sharing loop of fig. 5.10 needs beyond converter, bus and battery."""

    kind: ClassVar[str] = "load_sharing"
    input_voltage: float = quantity("v", gt=0, doc="stiff converter input voltage (rectifier-side bus)")
    sensor_lag: float = quantity("ms", gt=0, doc="T_dc: DC-bus voltage sensing filter lag")
    sample_time: float = quantity("ms", gt=0, doc="sample time of the centralised PI")
    reference_min: float = quantity("v", gt=0, doc="lowest converter voltage reference the PI may command")
    reference_max: float = quantity("v", gt=0, doc="highest converter voltage reference the PI may command")
    base_load: float = quantity("a", gt=0, doc="bus load before the steps")

    def _check(self) -> None:
        if self.reference_min >= self.reference_max:
            raise ValueError(f"load_sharing.reference_min_v = {self.reference_min:g} must be below "
                             f"reference_max_v = {self.reference_max:g}")


def with_sensor_lags(plant: Plant, lags: Mapping[str, float]) -> Plant:
    """``plant`` with a first-order sensor on each named output: state and output ``<name>_measured``.

    ``d y_m / dt = (y - y_m) / T`` for each ``{output: T}`` (T in s); the plant's exposed
    parameters and scales are kept.
    """
    measured = [f"{name}_measured" for name in lags]
    parameters = Exposed(plant.parameters, tuple(ca.SX.sym(n) for n in plant.parameters), tuple(plant.p0))

    def equations(x, u, d):
        args = [ca.vertcat(*[v[n] for n in names]) for v, names in
                ((x, plant.states), (u, plant.inputs), (d, plant.disturbances))]
        args.insert(2, parameters.vector)
        f, y = plant.rhs(*args), plant.output(*args)
        rates = {s: f[i] for i, s in enumerate(plant.states)}
        outputs = {s: y[i] for i, s in enumerate(plant.outputs)}
        for (name, lag), m in zip(lags.items(), measured):
            rates[m] = (outputs[name] - x[m]) / lag
            outputs[m] = x[m]
        return rates, outputs

    return assemble(f"{plant.name}_sensed", [*plant.states, *measured], plant.inputs, plant.disturbances, equations,
                    defaults=plant.defaults, parameters=parameters, scales=plant.scales)


def sensed_point(point: SteadyState, outputs: Sequence[str]) -> SteadyState:
    """``point`` of a plant as a steady state of it :func:`with_sensor_lags` on ``outputs``: each sensor settled
    at its output's value (state and output ``<name>_measured``)."""
    measured = {f"{name}_measured": point.outputs[name] for name in outputs}
    return dataclasses.replace(point, states={**point.states, **measured}, outputs={**point.outputs, **measured})


def shared_reference(topo: Topology, prefix: str = "converter_ref_", name: str = "converter_ref") -> Topology:
    """``topo`` with every input named ``prefix...`` replaced by one input ``name`` (last among the inputs).

    The centralised load-sharing PI writes one reference to all converters (eq. 5.17-5.21), so a
    steady state it holds has one converter unknown, not ``N``: with the throttle, two inputs for
    two targets. Plant, outputs and flows are ``topo``'s, called with the reference repeated.
    """
    p = topo.plant
    tied = [n for n in p.inputs if n.startswith(prefix)]
    if not tied:
        raise ValueError(f"{p.name}: no input named {prefix}* to share (inputs {list(p.inputs)})")
    inputs = [n for n in p.inputs if n not in tied] + [name]
    x, u = ca.SX.sym("x", len(p.states)), ca.SX.sym("u", len(inputs))
    q, d = ca.SX.sym("p", len(p.parameters)), ca.SX.sym("d", len(p.disturbances))
    full = ca.vertcat(*[u[-1] if n in tied else u[inputs.index(n)] for n in p.inputs])

    def tied_function(f: ca.Function) -> ca.Function:
        return ca.Function(f"{f.name()}_shared", [x, u, q, d], [f(x, full, q, d)], ["x", "u", "p", "d"], f.name_out())

    scales = {**{n: v for n, v in p.scales.items() if n not in tied}, name: p.scales.get(tied[0], 1.0)}
    plant = dataclasses.replace(p, name=f"{p.name}_shared", inputs=tuple(inputs), rhs=tied_function(p.rhs),
                                output=tied_function(p.output), scales=scales)
    return dataclasses.replace(topo, plant=plant, flows=tied_function(topo.flows))


def buck_rig_plant(converter: dcdc.ConverterParams, rig: BuckCascadeRig) -> Plant:
    """Averaged buck stage (eq. 3.107-3.111) with the PWM as a first-order lag and sensor lags.

    States ``inductor_current, output_voltage`` (``v_C``), ``duty_applied`` and the measured
    current and voltage; output ``output_voltage`` the terminal voltage (with the capacitor ESR,
    column ``output_voltage_output`` of a record); inputs ``duty`` and ``current_reference`` (the latter only
    carried into the record); disturbance ``load_current``.
    """
    def equations(x, u, d):
        rates = dcdc.buck_rhs(converter, x["inductor_current"], x["output_voltage"], x["duty_applied"],
                              rig.input_voltage, d["load_current"])
        return ({"inductor_current": rates[0], "output_voltage": rates[1],
                 "duty_applied": (u["duty"] - x["duty_applied"]) / rig.pwm_lag},
                {"inductor_current": x["inductor_current"],
                 "output_voltage": dcdc.buck_output_voltage(converter, x["inductor_current"], x["output_voltage"],
                                                            d["load_current"]),
                 "current_reference": u["current_reference"]})

    stage = assemble("buck", BUCK_STATES, ("duty", "current_reference"), ("load_current",), equations)
    return with_sensor_lags(stage, {"inductor_current": rig.current_sensor_lag,
                                    "output_voltage": rig.voltage_sensor_lag})


def buck_duty(converter: dcdc.ConverterParams, rig: BuckCascadeRig, v_out: float, i_load: float) -> float:
    """Steady duty ``(v_out + r_L i) / v_in`` of the rig's buck stage (table 3.4)."""
    return (v_out + converter.inductor_resistance * i_load) / rig.input_voltage


def converter_reference(converter: dcdc.ConverterParams, bus: BusParams, v_bus: float, current: float) -> float:
    """Converter voltage reference (its EMF) that delivers ``current`` into a bus at ``v_bus``, V.

    The exact inverse of ``limited_current(diode_current(...))`` of ``topologies.semi_active_bus``.
    """
    k = 1.0 / converter.limit_smoothing
    if not 0 < current < converter.current_limit:
        raise ValueError(f"converter current {current:g} A: expected between 0 and the limit "
                         f"{converter.current_limit:g} A")
    i_diode = -math.log(math.exp(-k * current) - math.exp(-k * converter.current_limit)) / k
    w, r = bus.diode_smoothing, converter.output_resistance + bus.diode_resistance
    return v_bus + bus.diode_forward_voltage + w * math.log(math.expm1(i_diode * r / w))


def onset_soc(battery: bat.BatteryParams, bus: BusParams, onset_v: float) -> float:
    """SoC at which the battery diode starts to conduct at a bus voltage ``onset_v``: OCV - V_f = onset."""
    f = lambda soc: float(bat.ocv(battery, soc)) - bus.diode_forward_voltage - onset_v  # noqa: E731
    if f(0.0) * f(1.0) > 0:
        raise ValueError(f"battery_onset_v = {onset_v:g} V: the battery diode conducts there at no SoC in [0, 1]")
    return float(optimize.brentq(f, 0.0, 1.0, xtol=1e-12))
