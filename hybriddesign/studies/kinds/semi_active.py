"""Study kinds reproducing the semi-active bus results of thesis sec. 5.4.

- ``reproduce_buck_cascade`` (fig. 5.9): one AP-D5830A buck converter, averaged
  power stage (eq. 3.107-3.111) with the PWM as a first-order lag, under its
  voltage/current cascade PI (damping optimum, sec. 5.4.1) with the output current
  limit on the current reference; load step 0 -> 20 A at 24 V.
- ``reproduce_load_sharing`` (fig. 5.10): four converters as closed-loop lags
  (eq. 4.8) with their current limit, blocking diodes, the 6S battery behind its
  diode and the DC-bus capacitor (``topologies.semi_active_bus``: the converters'
  input held at a stiff 48 V, the engine-generator side left out as in the thesis'
  bus-side study), under the centralised load-sharing PI (eq. 5.17-5.21) writing one
  voltage reference to all converters; small (20 A) and large (120 A) load steps.

Figures after a load step at ``t_step`` (both studies, from :mod:`hybriddesign.sim.metrics`):

- ``voltage_dip``: largest drop of the output/bus voltage below its pre-step value;
- ``recovery``: time from the step until the deviation from the pre-step value first
  falls back below ``recovery_fraction`` (10 %) of the dip, after the dip;
- ``settling``: time from the step after which the deviation stays below
  ``settling_fraction`` (2 %) of the dip.

The bands are relative to the dip so that the times measure the loop's dynamics
even where the model's dip differs from the thesis'. The thesis does not define
its "recovery" and "settling" times.

Parameters the thesis does not give (sensor lags, sampling, the converters' input
voltage, the load-sharing reference range, a base load) are in the presets
``buck_cascade/thesis-fig-5-9`` and ``load_sharing/thesis-fig-5-10`` with their
reasoning; each study repeats its figures at 0.5x and 2x of every assumed parameter
(controller redesigned by the same rule each time) in the table ``sensitivity``.

Where the model misses a thesis figure, the study also shows a one-parameter fit to
it, reported as such (``fit_*`` metrics, ``fit_*`` tables and figures): the common
scale of the rig's lags that gives the 0.9 V cascade dip, and the converter output
resistance whose droop gives the 0.75 V load-sharing dip. Each fit is then checked
on the figures it was not fitted to (recovery and settling times).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, ClassVar, Mapping, Sequence

import casadi as ca
import numpy as np
import pandas as pd
import pydantic
from scipy import optimize

from hybriddesign.control import damping_optimum as do
from hybriddesign.control.pid import PIDGains, pid_law
from hybriddesign.models import battery as bat
from hybriddesign.models import dcdc
from hybriddesign.models.bus import BusParams
from hybriddesign.models.params import Params, from_si, quantity
from hybriddesign.powertrain import topologies
from hybriddesign.powertrain.plant import Exposed, Plant, assemble
from hybriddesign.report.plots import axis_label, new_figure
from hybriddesign.sim import metrics, profiles
from hybriddesign.control.laws import TracedLaw as Controller
from hybriddesign.sim.simulate import SimResult, simulate
from hybriddesign.studies import fitting
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register


@dataclass(frozen=True)
class BuckCascadeRig(Params):
    """What the cascade of fig. 5.9 needs beyond the converter: input, PWM, sensing, sampling."""

    kind: ClassVar[str] = "buck_cascade"
    input_voltage: float = quantity("v", gt=0, doc="converter input voltage (rectifier-side bus)")
    pwm_lag: float = quantity("us", gt=0, doc="first-order lag of the PWM modulator on the duty")
    current_sensor_lag: float = quantity("us", gt=0, doc="inductor-current sensing filter lag")
    voltage_sensor_lag: float = quantity("us", gt=0, doc="output-voltage sensing filter lag")
    sample_time: float = quantity("us", gt=0, doc="sample time of the digital cascade controller")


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


# -- shared pieces ----------------------------------------------------------------------


def with_sensor_lags(plant: Plant, lags: Mapping[str, float]) -> Plant:
    """``plant`` with a first-order sensor on each named output: state and output ``<name>_measured``.

    ``d y_m / dt = (y - y_m) / T`` for each ``{output: T}`` (T in s).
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


def step_figures(frame: pd.DataFrame, column: str, t_step: float, recovery_fraction: float,
                 settling_fraction: float) -> dict[str, float]:
    """``voltage_dip_v``, ``recovery_s`` and ``settling_s`` of ``column`` after ``t_step`` (module doc)."""
    t = frame.index.to_numpy()
    before = float(frame[column].to_numpy()[np.searchsorted(t, t_step) - 1])
    dip = metrics.dip(frame, column, t_step)
    band = dip["voltage_dip_v"]
    return {**dip, **metrics.recovery_time(frame, column, t_step, before, recovery_fraction * band),
            **metrics.settling_time(frame, column, t_step, before, settling_fraction * band)}


def sensitivity(parameters: Sequence[tuple[str, str, str]], hardware: Mapping[str, Params],
                run: Callable[[Mapping[str, Params]], dict[str, float]],
                factors: Sequence[float]) -> pd.DataFrame:
    """The study's figures with each ``(role, field, label)`` parameter scaled by each factor.

    One row per parameter and factor: ``parameter``, ``factor``, ``value`` (edge units)
    and the figures ``run`` returns for the modified hardware.
    """
    rows = []
    for role, name, label in parameters:
        base = hardware[role]
        unit = {f.name: f for f in dataclasses.fields(base)}[name].metadata["unit"]
        for factor in factors:
            changed = dataclasses.replace(base, **{name: getattr(base, name) * factor})
            value = from_si(getattr(changed, name), unit)
            rows.append({"parameter": label, "factor": factor, "value": value, "unit": unit,
                         **run({**hardware, role: changed})})
    return pd.DataFrame(rows)


class _Common(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")

    reference_v: float = pydantic.Field(24.0, gt=0, description="voltage target v_R (thesis: 24 V)")
    ratios: tuple[pydantic.confloat(gt=0.25, le=2), pydantic.confloat(gt=0.25, le=2)] = pydantic.Field(
        (0.5, 0.5), description="damping-optimum D2, D3 of every loop")
    recovery_fraction: float = pydantic.Field(0.1, gt=0, lt=1, description="recovery band as a fraction of the dip")
    settling_fraction: float = pydantic.Field(0.02, gt=0, lt=1, description="settling band as a fraction of the dip")
    sensitivity_factors: list[pydantic.confloat(gt=0)] = pydantic.Field(
        [0.5, 2.0], description="factors on each assumed parameter for the sensitivity table (empty: none)")


# -- fig. 5.9: buck converter cascade ---------------------------------------------------

BUCK_STATES = ("inductor_current", "output_voltage", "duty_applied")


def buck_rig_plant(converter: dcdc.ConverterParams, rig: BuckCascadeRig) -> Plant:
    """Averaged buck stage (eq. 3.107-3.111) with the PWM as a first-order lag and sensor lags.

    States ``inductor_current, output_voltage, duty_applied`` and the measured
    current and voltage; inputs ``duty`` and ``current_reference`` (the latter only
    carried into the record); disturbance ``load_current``.
    """
    def equations(x, u, d):
        rates = dcdc.buck_rhs(converter, x["inductor_current"], x["output_voltage"], x["duty_applied"],
                              rig.input_voltage, d["load_current"])
        return ({"inductor_current": rates[0], "output_voltage": rates[1],
                 "duty_applied": (u["duty"] - x["duty_applied"]) / rig.pwm_lag},
                {"inductor_current": x["inductor_current"], "output_voltage": x["output_voltage"],
                 "current_reference": u["current_reference"]})

    stage = assemble("buck", BUCK_STATES, ("duty", "current_reference"), ("load_current",), equations)
    return with_sensor_lags(stage, {"inductor_current": rig.current_sensor_lag,
                                    "output_voltage": rig.voltage_sensor_lag})


def buck_cascade_design(converter: dcdc.ConverterParams, rig: BuckCascadeRig,
                        ratios: Sequence[float]) -> do.CascadeDesign:
    """Damping-optimum cascade for the rig: PWM lag, sensor lag and half a sample (ZOH) in each loop."""
    half = rig.sample_time / 2
    process = do.BuckProcess(
        input_voltage=rig.input_voltage, inductance=converter.inductance,
        inductor_resistance=converter.inductor_resistance, capacitance=converter.capacitance,
        current_lags=(rig.pwm_lag, rig.current_sensor_lag, half), voltage_lags=(rig.voltage_sensor_lag, half))
    return do.buck_cascade_pi(process, ratios, ratios)


def buck_cascade_controller(converter: dcdc.ConverterParams, rig: BuckCascadeRig, design: do.CascadeDesign,
                            v_ref: float, i_start: float) -> Controller:
    """Voltage PI -> current reference limited to ``[0, I_max]`` -> current PI -> duty in [0, 1].

    Both PIs with back-calculation anti-windup (:func:`pid_law`); integrators preloaded
    at the steady state of load ``i_start``.
    """
    voltage = PIDGains.from_design(design.voltage, u_min=0.0, u_max=converter.current_limit)
    current = PIDGains.from_design(design.current, u_min=0.0, u_max=1.0)
    ts = rig.sample_time
    duty0 = _buck_duty(converter, rig, v_ref, i_start)

    def update(state, signals):
        v, i = signals
        i_ref, sv = pid_law(voltage, ts, state[:3], v_ref, v)
        duty, si = pid_law(current, ts, state[3:], i_ref, i)
        return [duty, i_ref], [*sv, *si]

    def initial(signals):
        v, i = signals
        return [i_start, 0.0, v_ref - v, duty0, 0.0, i_start - i]

    return Controller("buck_cascade", ts, ("output_voltage_measured", "inductor_current_measured"),
                      ("duty", "current_reference"), 6, update, initial)


def _buck_duty(converter: dcdc.ConverterParams, rig: BuckCascadeRig, v_out: float, i_load: float) -> float:
    """Steady duty ``(v_out + r_L i) / v_in`` (table 3.4)."""
    return (v_out + converter.inductor_resistance * i_load) / rig.input_voltage


class BuckOptions(_Common):
    """Options of ``reproduce_buck_cascade``."""

    load_before_a: float = pydantic.Field(0.0, ge=0, description="load current before the step")
    load_after_a: float = pydantic.Field(20.0, ge=0, description="load current after the step (thesis: 20 A)")
    t_step_s: float = pydantic.Field(1e-3, gt=0)
    t_end_s: float = pydantic.Field(8e-3, gt=0)
    substeps: int = pydantic.Field(4, ge=1, le=100, description="radau2 sub-steps per controller sample")
    fit_to_thesis: bool = pydantic.Field(
        True, description="also find the common scale of the rig's lags and sample time that gives the thesis' dip")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "BuckOptions":
        if not self.t_end_s > self.t_step_s:
            raise ValueError(f"t_end_s = {self.t_end_s} must be after t_step_s = {self.t_step_s}")
        return self


def run_buck_cascade(converter: dcdc.ConverterParams, rig: BuckCascadeRig,
                     opt: BuckOptions) -> tuple[SimResult, do.CascadeDesign]:
    """Simulate the load step on the rig under its cascade; the record and the design."""
    design = buck_cascade_design(converter, rig, opt.ratios)
    v_ref, i0 = opt.reference_v, opt.load_before_a
    duty0 = _buck_duty(converter, rig, v_ref, i0)
    plant = buck_rig_plant(converter, rig)
    x0 = {"inductor_current": i0, "output_voltage": v_ref, "duty_applied": duty0,
          "inductor_current_measured": i0, "output_voltage_measured": v_ref}
    controller = buck_cascade_controller(converter, rig, design, v_ref, i0)
    profile = {"load_current": profiles.step(opt.t_step_s, i0, opt.load_after_a)}
    result = simulate(plant, x0, [controller], profile, opt.t_end_s, step=rig.sample_time, substeps=opt.substeps,
                      u0={"duty": duty0, "current_reference": i0})
    _require_complete(result, "buck cascade")
    return result, design


def _buck_figures(frame: pd.DataFrame, opt: BuckOptions) -> dict[str, float]:
    figures = step_figures(frame, "output_voltage", opt.t_step_s, opt.recovery_fraction, opt.settling_fraction)
    after = frame[frame.index >= opt.t_step_s]
    return {**figures, "current_reference_max_a": float(after["current_reference"].max()),
            "inductor_current_max_a": float(after["inductor_current"].max())}


# the input voltage is left out: the design scales with it (2x changes nothing), and at 0.5x (24 V) the
# converter cannot reach 24 V at all
BUCK_ASSUMED = (
    ("rig", "pwm_lag", "PWM lag"),
    ("rig", "current_sensor_lag", "current sensor lag"),
    ("rig", "voltage_sensor_lag", "voltage sensor lag"),
    ("rig", "sample_time", "controller sample time"),
    ("converter", "inductor_resistance", "inductor resistance r_L"),
)


@register("reproduce_buck_cascade", options=BuckOptions,
          hardware={"converter": "dcdc/ap-d5830a", "rig": "buck_cascade/thesis-fig-5-9"})
def reproduce_buck_cascade(study: Study, ctx: RunContext) -> StudyResult:
    """Buck converter voltage/current cascade PI under a 0 -> 20 A load step (sec. 5.4.1, fig. 5.9)."""
    opt: BuckOptions = study.options
    hw = dict(study.hardware)
    with ctx.stage("simulation"):
        result, design = run_buck_cascade(hw["converter"], hw["rig"], opt)
    ctx.record_solver("simulate", **{k: v for k, v in result.settings.items() if k in ("method", "step_s", "substeps")})
    figures = _buck_figures(result.frame, opt)
    tables = {"response": result.frame}
    if opt.sensitivity_factors:
        with ctx.stage("sensitivity"):
            figures_of = lambda h: _buck_figures(run_buck_cascade(h["converter"], h["rig"], opt)[0].frame, opt)  # noqa: E731
            tables["sensitivity"] = sensitivity(BUCK_ASSUMED, hw, figures_of, opt.sensitivity_factors)
    metrics_ = {**figures, **_design_metrics("current_loop", design.current, "per_a"),
                **_design_metrics("voltage_loop", design.voltage, "a_per_v"),
                "voltage_dip_pct": 100.0 * figures["voltage_dip_v"] / opt.reference_v}
    fitted = None
    if opt.fit_to_thesis:
        with ctx.stage("fit"):
            scale, fitted = fit_lag_scale(hw["converter"], hw["rig"], opt, THESIS_BUCK_DIP_V)
        fit_figures = _buck_figures(fitted.frame, opt)
        metrics_.update(fit_lag_scale=scale, **{f"fit_{k}": v for k, v in fit_figures.items()})
        tables["fit_response"] = fitted.frame
    figure = _buck_figure(result.frame, opt, fitted.frame if fitted else None, metrics_.get("fit_lag_scale"))
    return StudyResult(metrics_, tables, {"fig_5_9": figure}, [_buck_note(metrics_, opt)])


THESIS_BUCK_DIP_V = 0.9  # sec. 5.4.1, fig. 5.9


def scaled_lags(rig: BuckCascadeRig, scale: float) -> BuckCascadeRig:
    """The rig with its PWM lag, both sensor lags and the sample time multiplied by ``scale``."""
    return dataclasses.replace(rig, pwm_lag=rig.pwm_lag * scale, current_sensor_lag=rig.current_sensor_lag * scale,
                               voltage_sensor_lag=rig.voltage_sensor_lag * scale, sample_time=rig.sample_time * scale)


def fit_lag_scale(converter: dcdc.ConverterParams, rig: BuckCascadeRig, opt: BuckOptions,
                  dip_v: float) -> tuple[float, SimResult]:
    """The common factor on the rig's lags (:func:`scaled_lags`) whose cascade dips by ``dip_v``.

    A one-parameter fit (:func:`fitting.fit_factor` on the simulated dip, factor 0.25-16,
    to 0.1 %): the dip grows with the loops' equivalent times, which all scale with the
    lags. Returns the factor and the fitted run.
    """
    def dip(scale: float) -> float:
        frame = run_buck_cascade(converter, scaled_lags(rig, scale), opt)[0].frame
        return metrics.dip(frame, "output_voltage", opt.t_step_s)["voltage_dip_v"]

    scale = fitting.fit_factor(dip, dip_v, name="voltage_dip_v")
    return scale, run_buck_cascade(converter, scaled_lags(rig, scale), opt)[0]


def _design_metrics(prefix: str, design: do.Design, gain_unit: str) -> dict[str, float]:
    return {f"{prefix}_gain_{gain_unit}": design.gain, f"{prefix}_integral_time_s": design.integral_time,
            f"{prefix}_equivalent_time_s": design.equivalent_time}


def _buck_figure(frame: pd.DataFrame, opt: BuckOptions, fitted: pd.DataFrame | None, scale: float | None):
    fig, axes = new_figure("Buck converter cascade, load step (cf. thesis fig. 5.9)", axis_label("time", "ms"),
                           nrows=3, sharex=True, size_in=(6.4, 6.4))
    runs = [(frame, "", "-")] + ([(fitted, f", lags x {scale:.2f} (fit to 0.9 V)", "--")] if fitted is not None else [])
    for f, tag, style in runs:
        t = 1e3 * f.index.to_numpy()
        axes[0].plot(t, f["output_voltage"], ls=style, label=f"v_out{tag}")
        axes[1].plot(t, f["inductor_current"], ls=style, label=f"i_L{tag}")
        axes[2].plot(t, f["current_reference"], ls=style, label=f"i_R{tag}")
    axes[0].axhline(opt.reference_v, color="0.6", ls=":", lw=0.8, label="v_R")
    axes[1].plot(1e3 * frame.index.to_numpy(), frame["load_current"], color="0.5", lw=0.8, label="load")
    for ax, label in zip(axes, (axis_label("output voltage", "v"), axis_label("inductor current", "a"),
                                axis_label("current reference", "a"))):
        ax.set_ylabel(label)
        ax.legend(loc="best")
    return fig


def _buck_note(m: Mapping[str, float], opt: BuckOptions) -> str:
    return (
        f"Load step {opt.load_before_a:g} -> {opt.load_after_a:g} A at {opt.reference_v:g} V: dip "
        f"{m['voltage_dip_v']:.3f} V ({m['voltage_dip_pct']:.2f} %; thesis 0.9 V, 3.75 %), recovery to within "
        f"{100 * opt.recovery_fraction:g} % of the dip in {1e3 * m['recovery_s']:.2f} ms (thesis: within 2.5 ms), "
        f"settled to {100 * opt.settling_fraction:g} % in {1e3 * m['settling_s']:.2f} ms. Loop equivalent times "
        f"T_ei = {1e6 * m['current_loop_equivalent_time_s']:.1f} us, T_eu = "
        f"{1e6 * m['voltage_loop_equivalent_time_s']:.1f} us. The thesis gives neither its sensor lags nor its "
        f"sampling; with the physical values of the rig preset the dip is {100 * (1 - m['voltage_dip_v'] / 0.9):.0f} % "
        "below the thesis' (the table 'sensitivity' shows how each assumption moves it): the thesis' loops were "
        "slower than these, by more than a factor 2 on any single lag."
        + (f" Fit: all four lags x {m['fit_lag_scale']:.2f} give the thesis' 0.9 V dip; the recovery is then "
           f"{1e3 * m['fit_recovery_s']:.2f} ms, still within the thesis' 2.5 ms." if "fit_lag_scale" in m else "")
    )


# -- fig. 5.10: centralised load sharing ------------------------------------------------


def load_sharing_design(converter: dcdc.ConverterParams, bus: BusParams, rig: LoadSharingRig, n: int,
                        ratios: Sequence[float]) -> do.Design:
    """Centralised PI by eq. 5.17-5.21: ``T_Sigma_dc`` = sensor lag + half a sample + charging lag.

    The charging lag uses the whole series resistance of a converter branch,
    ``R_o + r_d`` (the thesis writes ``r_d``, the converters' droop being part of it here).
    """
    process = do.LoadSharingProcess(
        converter_lag=converter.time_constant, diode_resistance=converter.output_resistance + bus.diode_resistance,
        capacitance=bus.total_capacitance, converters=n, sensor_lag=rig.sensor_lag + rig.sample_time / 2)
    return do.load_sharing_pi(process, ratios)


def converter_reference(converter: dcdc.ConverterParams, bus: BusParams, v_bus: float, current: float) -> float:
    """Converter voltage reference (its EMF) that delivers ``current`` into a bus at ``v_bus``, V.

    The exact inverse of ``limited_current(diode_current(...))`` of the topology.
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


class SharingOptions(_Common):
    """Options of ``reproduce_load_sharing``."""

    n_converters: int = pydantic.Field(4, ge=1, le=64, description="parallel converters (thesis: 4)")
    small_step_a: float = pydantic.Field(20.0, gt=0, description="small-signal load step (thesis: 20 A)")
    large_step_a: float = pydantic.Field(120.0, gt=0, description="large-signal load step (thesis: 120 A)")
    battery_onset_v: float = pydantic.Field(
        23.3, gt=0, description="bus voltage below which the battery diode conducts (thesis: 23.3 V); sets the SoC")
    t_step_s: float = pydantic.Field(0.01, gt=0)
    t_end_s: float = pydantic.Field(0.1, gt=0)
    steady_window_s: float = pydantic.Field(0.04, gt=0, description="averaging window of the steady-state figures")
    substeps: int = pydantic.Field(4, ge=1, le=100, description="radau2 sub-steps per step (resolve the bus charging lag)")
    steps_per_sample: int = pydantic.Field(4, ge=1, le=100, description="simulation steps per controller sample")
    fit_to_thesis: bool = pydantic.Field(
        True, description="also run the small step with R_o set so that the droop equals the thesis' dip")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "SharingOptions":
        if not self.t_end_s > self.t_step_s + self.steady_window_s:
            raise ValueError(f"t_end_s = {self.t_end_s} must exceed t_step_s + steady_window_s")
        return self


def run_load_sharing(hw: Mapping[str, Params], opt: SharingOptions, step_a: float) -> tuple[SimResult, do.Design]:
    """Simulate one load step of ``step_a`` on the semi-active bus under the centralised PI."""
    conv, bus, battery, rig = hw["converter"], hw["bus"], hw["battery"], hw["rig"]
    n, v_ref = opt.n_converters, opt.reference_v
    topo = topologies.semi_active_bus(conv, battery, bus, n, rig.input_voltage)
    plant = with_sensor_lags(topo.plant, {"bus_voltage": rig.sensor_lag})
    design = load_sharing_design(conv, bus, rig, n, opt.ratios)
    gains = PIDGains.from_design(design, u_min=rig.reference_min, u_max=rig.reference_max)
    ref0 = converter_reference(conv, bus, v_ref, rig.base_load / n)
    refs = {f"converter_ref_{k}": ref0 for k in range(1, n + 1)}
    soc = onset_soc(battery, bus, opt.battery_onset_v)
    guess = {**{f"v_converter_{k}": ref0 for k in range(1, n + 1)}, "v_dc": v_ref}
    point = topo.steady_state(refs, {"load_current": rig.base_load, "load_conductance": 0.0}, soc=soc, guess=guess)
    ts = rig.sample_time

    def update(state, signals):
        u, nxt = pid_law(gains, ts, state, v_ref, signals[0])
        return [u] * n, list(nxt)

    controller = Controller("load_sharing", ts, ("bus_voltage_measured",), tuple(refs), 3, update,
                            lambda signals: [ref0, 0.0, v_ref - signals[0]])
    profile = {"load_current": profiles.step(opt.t_step_s, rig.base_load, rig.base_load + step_a),
               "load_conductance": 0.0}
    x0 = {**point.states, "bus_voltage_measured": point.outputs["bus_voltage"]}
    result = simulate(plant, x0, [controller], profile, opt.t_end_s, step=ts / opt.steps_per_sample,
                      substeps=opt.substeps, u0=point.inputs)
    _require_complete(result, f"load sharing, {step_a:g} A step")
    return result, design


def _with_totals(frame: pd.DataFrame, n: int) -> pd.DataFrame:
    out = frame.copy()
    out["converters_current"] = sum(frame[f"converter_current_{k}"] for k in range(1, n + 1))
    return out


def _small_figures(frame: pd.DataFrame, opt: SharingOptions) -> dict[str, float]:
    f = step_figures(frame, "bus_voltage", opt.t_step_s, opt.recovery_fraction, opt.settling_fraction)
    after = frame[frame.index >= opt.t_step_s]
    return {**{f"small_{k}": v for k, v in f.items()},
            "small_voltage_min_v": float(after["bus_voltage"].min()),
            "small_battery_current_max_a": float(after["battery_current"].max())}


def _large_figures(frame: pd.DataFrame, opt: SharingOptions) -> dict[str, float]:
    window = frame[frame.index >= frame.index[-1] - opt.steady_window_s]
    return {
        **metrics.steady_state_error(frame, "bus_voltage", opt.reference_v, opt.steady_window_s,
                                     name="large_steady_state_error_v"),
        "large_converter_current_a": float(window["converters_current"].mean()),
        "large_battery_current_a": float(window["battery_current"].mean()),
        "large_reference_v": float(window["converter_ref_1"].mean()),
    }


def large_equilibrium_error(hw: Mapping[str, Params], opt: SharingOptions) -> float:
    """``v_R - v_dc`` at the true equilibrium of the large step (references at their maximum,
    SoC held, the battery's polarisation branch charged), V."""
    conv, bus, battery, rig = hw["converter"], hw["bus"], hw["battery"], hw["rig"]
    n = opt.n_converters
    topo = topologies.semi_active_bus(conv, battery, bus, n, rig.input_voltage)
    load = rig.base_load + opt.large_step_a
    r1, _ = bat.polarisation(battery)
    guess = {**{f"v_converter_{k}": rig.reference_max for k in range(1, n + 1)},
             "v_dc": opt.battery_onset_v, "v1": r1 * (load - n * conv.current_limit)}
    point = topo.steady_state({f"converter_ref_{k}": rig.reference_max for k in range(1, n + 1)},
                              {"load_current": load, "load_conductance": 0.0},
                              soc=onset_soc(battery, bus, opt.battery_onset_v), guess=guess)
    return opt.reference_v - point.outputs["bus_voltage"]


def _sharing_figures(hw: Mapping[str, Params], opt: SharingOptions) -> tuple[dict, dict, do.Design]:
    """Both steps: their figures, their records and the design."""
    runs = {}
    for case, step_a in (("small", opt.small_step_a), ("large", opt.large_step_a)):
        result, design = run_load_sharing(hw, opt, step_a)
        runs[case] = _with_totals(result.frame, opt.n_converters)
    figures = {**_small_figures(runs["small"], opt), **_large_figures(runs["large"], opt),
               "large_equilibrium_error_v": large_equilibrium_error(hw, opt)}
    return figures, runs, design


SHARING_ASSUMED = (
    ("converter", "time_constant", "converter lag T_eu"),
    ("converter", "output_resistance", "converter output resistance R_o"),
    ("bus", "diode_resistance", "diode resistance r_d"),
    ("bus", "capacitance", "bus capacitance C_dc"),
    ("rig", "sensor_lag", "bus voltage sensor lag T_dc"),
    ("rig", "sample_time", "controller sample time"),
)


@register("reproduce_load_sharing", options=SharingOptions,
          hardware={"converter": "dcdc/ap-d5830a", "bus": "bus/thesis-semiactive-24v",
                    "battery": "battery/tattu-6s-10000-25c", "rig": "load_sharing/thesis-fig-5-10"})
def reproduce_load_sharing(study: Study, ctx: RunContext) -> StudyResult:
    """Centralised load-sharing PI on the semi-active bus, 20 A and 120 A load steps (sec. 5.4.2, fig. 5.10)."""
    opt: SharingOptions = study.options
    hw = dict(study.hardware)
    with ctx.stage("simulation"):
        figures, runs, design = _sharing_figures(hw, opt)
    ctx.record_solver("simulate", method="radau2", step_s=hw["rig"].sample_time / opt.steps_per_sample,
                      substeps=opt.substeps)
    tables = {f"response_{case}": frame for case, frame in runs.items()}
    if opt.sensitivity_factors:
        with ctx.stage("sensitivity"):
            tables["sensitivity"] = sensitivity(SHARING_ASSUMED, hw, lambda h: _sharing_figures(h, opt)[0],
                                                opt.sensitivity_factors)
    conv, n = hw["converter"], opt.n_converters
    metrics_ = {
        **figures, **_design_metrics("sharing", design, "v_per_v"),
        "small_voltage_dip_pct": 100.0 * figures["small_voltage_dip_v"] / opt.reference_v,
        "large_steady_state_error_pct": 100.0 * figures["large_steady_state_error_v"] / opt.reference_v,
        "joint_current_limit_a": n * conv.current_limit,
        "battery_soc": onset_soc(hw["battery"], hw["bus"], opt.battery_onset_v),
    }
    fig = {"fig_5_10a_small": _sharing_figure(runs["small"], opt, "(a) small signal"),
           "fig_5_10b_large": _sharing_figure(runs["large"], opt, "(b) large signal")}
    if opt.fit_to_thesis:
        with ctx.stage("fit"):
            fitted_hw = {**hw, "converter": droop_fit(conv, hw["bus"], opt, THESIS_SHARING_DIP_V)}
            frame = _with_totals(run_load_sharing(fitted_hw, opt, opt.small_step_a)[0].frame, n)
            scale, lagged = fit_sharing_lags(fitted_hw, opt, THESIS_SHARING_RECOVERY_S)
        metrics_["fit_output_resistance_mohm"] = 1e3 * fitted_hw["converter"].output_resistance
        metrics_.update({f"fit_{k}": v for k, v in _small_figures(frame, opt).items()})
        metrics_["fit_lag_scale"] = scale
        metrics_.update({f"fit_lags_{k}": v for k, v in _small_figures(lagged, opt).items()})
        tables["fit_response_small"] = frame
        tables["fit_lags_response_small"] = lagged
        fig["fit_small_droop"] = _sharing_figure(frame, opt, "(a), R_o fitted to the 0.75 V dip")
        fig["fit_small_droop_lags"] = _sharing_figure(lagged, opt, "(a), R_o and lags fitted to the dip and recovery")
    return StudyResult(metrics_, tables, fig, [_sharing_note(metrics_, opt, hw)])


THESIS_SHARING_DIP_V = 0.75  # sec. 5.4.2, fig. 5.10a
THESIS_SHARING_RECOVERY_S = 15e-3  # sec. 5.4.2, fig. 5.10a


def fit_sharing_lags(hw: Mapping[str, Params], opt: SharingOptions, recovery_s: float) -> tuple[float, pd.DataFrame]:
    """The common factor on ``T_eu`` (eq. 4.8) and the sensor lag ``T_dc`` whose small step recovers in ``recovery_s``.

    The thesis gives neither lag. The PI is re-designed by the damping optimum for each
    factor (:func:`run_load_sharing`), so the factor scales the whole loop; the settling
    time at the fitted factor is then a check against the thesis' 50 ms, not a fit.
    Returns the factor and the small-step record there.
    """
    def lagged(scale: float) -> dict:
        conv, rig = hw["converter"], hw["rig"]
        return {**hw, "converter": dataclasses.replace(conv, time_constant=conv.time_constant * scale),
                "rig": dataclasses.replace(rig, sensor_lag=rig.sensor_lag * scale)}

    def small(scale: float) -> pd.DataFrame:
        result = run_load_sharing(lagged(scale), opt, opt.small_step_a)[0]
        _require_complete(result, f"load sharing with lags x {scale:.3g}")
        return _with_totals(result.frame, opt.n_converters)

    scale = fitting.fit_factor(lambda k: _small_figures(small(k), opt)["small_recovery_s"], recovery_s,
                               bracket=(0.5, 16.0), name="small_recovery_s")
    return scale, small(scale)


def droop_fit(converter: dcdc.ConverterParams, bus: BusParams, opt: SharingOptions, dip_v: float) -> dcdc.ConverterParams:
    """The converter with ``R_o`` set so that the droop ``dI (R_o + r_d) / n`` of the small step is ``dip_v``.

    A one-parameter fit by the droop formula; in simulation the battery diode, opening
    at ``battery_onset_v``, holds the dip a little below ``dip_v`` if the droop reaches it.
    """
    r_o = dip_v * opt.n_converters / opt.small_step_a - bus.diode_resistance
    return dataclasses.replace(converter, output_resistance=r_o)


def _sharing_figure(frame: pd.DataFrame, opt: SharingOptions, title: str):
    fig, axes = new_figure(f"Centralised load sharing {title} (cf. thesis fig. 5.10)", axis_label("time", "ms"),
                           nrows=3, sharex=True, size_in=(6.4, 6.4))
    t = 1e3 * (frame.index.to_numpy() - opt.t_step_s)
    axes[0].plot(t, frame["bus_voltage"], label="v_dc")
    axes[0].axhline(opt.reference_v, color="0.6", ls="--", lw=0.8, label="v_R")
    axes[0].axhline(opt.battery_onset_v, color="C3", ls=":", lw=0.8, label="battery diode onset")
    axes[1].plot(t, frame["converters_current"], label="converters (sum)")
    axes[1].plot(t, frame["battery_current"], label="battery")
    axes[1].plot(t, frame["load_current"], color="0.5", lw=0.8, label="load")
    axes[2].plot(t, frame["converter_ref_1"], label="converter voltage reference")
    for ax, label in zip(axes, (axis_label("bus voltage", "v"), axis_label("current", "a"),
                                axis_label("reference", "v"))):
        ax.set_ylabel(label)
        ax.legend(loc="best")
    axes[-1].set_xlabel(axis_label("time after the step", "ms"))
    return fig


def _sharing_note(m: Mapping[str, float], opt: SharingOptions, hw: Mapping[str, Params]) -> str:
    return (
        f"Converter input held at a stiff {hw['rig'].input_voltage:g} V (engine-generator side not simulated). "
        f"Small signal ({opt.small_step_a:g} A): dip {m['small_voltage_dip_v']:.3f} V "
        f"({m['small_voltage_dip_pct']:.2f} %; thesis 0.75 V, 3.1 %), recovery {1e3 * m['small_recovery_s']:.1f} ms "
        f"(thesis 15 ms), settling {1e3 * m['small_settling_s']:.1f} ms (thesis 50 ms); battery peak current "
        f"{max(m['small_battery_current_max_a'], 0.0):.3f} A (its diode stays blocked). The closed-loop lag model "
        "(eq. 4.8) makes each converter a stiff voltage source behind R_o + r_d, so the bus dips only by the droop "
        "dI (R_o + r_d) / n before the PI restores it: the thesis' 0.75 V dip, deep enough to open the battery "
        f"diode, is not reproduced (that droop would need R_o + r_d = {1e3 * 0.75 * opt.n_converters / opt.small_step_a:.0f} "
        "mOhm per converter). "
        f"Large signal ({opt.large_step_a:g} A): steady-state error {m['large_steady_state_error_v']:.3f} V "
        f"({m['large_steady_state_error_pct']:.2f} %; thesis 1.1 V, 4.6 %) at the end of the record, "
        f"{m['large_equilibrium_error_v']:.3f} V at the equilibrium once the battery's 20 s polarisation branch "
        "has charged; converters "
        f"{m['large_converter_current_a']:.2f} A (joint limit {m['joint_current_limit_a']:g} A), battery "
        f"{m['large_battery_current_a']:.2f} A, reference held at {m['large_reference_v']:.2f} V. The battery SoC "
        f"({m['battery_soc']:.3f}) is set from the thesis' 23.3 V diode onset and its pack resistance was chosen in "
        "its preset from this same 1.1 V figure, so the large-signal error is a consistency check, not an "
        "independent prediction."
        + (f" Fit: with R_o = {m['fit_output_resistance_mohm']:.1f} mOhm the small step dips "
           f"{m['fit_small_voltage_dip_v']:.3f} V, the battery peaks at {m['fit_small_battery_current_max_a']:.2f} A, "
           f"recovery {1e3 * m['fit_small_recovery_s']:.1f} ms and settling {1e3 * m['fit_small_settling_s']:.1f} ms: "
           "the recovery and settling times do not depend on R_o, so the thesis' slower 15 ms / 50 ms are not a "
           "droop effect but slower loops (its T_eu and T_dc are not given)." if "fit_output_resistance_mohm" in m
           else "")
        + (f" With both lags x {m['fit_lag_scale']:.2f} as well (fitted to the 15 ms recovery: T_eu "
           f"{hw['converter'].time_constant * m['fit_lag_scale'] * 1e3:.1f} ms, T_dc "
           f"{hw['rig'].sensor_lag * m['fit_lag_scale'] * 1e3:.1f} ms) the small step dips "
           f"{m['fit_lags_small_voltage_dip_v']:.3f} V and settles in {1e3 * m['fit_lags_small_settling_s']:.1f} ms "
           "(thesis 50 ms), a check the fits were not aimed at." if "fit_lag_scale" in m else "")
    )


def _require_complete(result: SimResult, what: str) -> None:
    if result.events:
        raise RuntimeError(f"{what}: simulation stopped: {result.events[0].message}")
