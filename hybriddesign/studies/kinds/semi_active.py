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
  Option ``converter_model = "primary"`` puts each converter at the primary level
  instead (its averaged stage under its own damping-optimum cascade, designed on the
  ``cascade`` rig: :func:`hybriddesign.models.dcdc.cascade_rhs`); the small step always
  runs on the other model too (``primary_small_*`` or ``lag_small_*``).

Figures after a load step at ``t_step`` (both studies, :func:`hybriddesign.studies.common.step_figures`):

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
it, reported as such (``fit_*`` metrics, ``fit_*`` tables and figures; :mod:`..common`): the common
scale of the rig's lags that gives the 0.9 V cascade dip, and the converter output
resistance whose droop gives the 0.75 V load-sharing dip. Each fit is then checked
on the figures it was not fitted to (recovery and settling times). Every candidate
explanation (lags, ESR, sample time) is then fitted in turn (:func:`common.explain`,
table ``explain``, metrics ``best_*``).

A run that ends in an event is recorded (``event``, ``event_time_s`` under the run's
prefix), not raised: the event policy of :mod:`hybriddesign.studies.common`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Mapping

import pandas as pd
import pydantic

from hybriddesign.control import damping_optimum as do
from hybriddesign.control import loops
from hybriddesign.models import battery as bat
from hybriddesign.models import dcdc
from hybriddesign.models.bus import BusParams
from hybriddesign.models.params import Params
from hybriddesign.powertrain import rigs, topologies
from hybriddesign.report.plots import axis_label, new_figure
from hybriddesign.sim import metrics, profiles
from hybriddesign.sim.simulate import SimResult, simulate
from hybriddesign.studies import common
from hybriddesign.studies.common import Assumed
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register


class _Common(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")

    reference_v: float = pydantic.Field(24.0, gt=0, description="voltage target v_R (thesis: 24 V)")
    ratios: tuple[pydantic.confloat(gt=0.25, le=2), pydantic.confloat(gt=0.25, le=2)] = pydantic.Field(
        (0.5, 0.5), description="damping-optimum D2, D3 of every loop")
    recovery_fraction: float = pydantic.Field(0.1, gt=0, lt=1, description="recovery band as a fraction of the dip")
    settling_fraction: float = pydantic.Field(0.02, gt=0, lt=1, description="settling band as a fraction of the dip")
    sensitivity_factors: list[pydantic.confloat(gt=0)] = pydantic.Field(
        [0.5, 2.0], description="factors on each assumed parameter for the sensitivity table (empty: none)")
    newton_iterations: int | None = pydantic.Field(
        None, ge=1, le=50, description="Newton iterations per radau2 step, unrolled (compilable); unset: CasADi's "
                                       "rootfinder to tolerance, faster on runs of a few hundred steps (no tracing)")


# -- fig. 5.9: buck converter cascade ---------------------------------------------------

class BuckOptions(_Common):
    """Options of ``reproduce_buck_cascade``."""

    load_before_a: float = pydantic.Field(0.0, ge=0, description="load current before the step")
    load_after_a: float = pydantic.Field(20.0, ge=0, description="load current after the step (thesis: 20 A)")
    t_step_s: float = pydantic.Field(1e-3, gt=0)
    t_end_s: float = pydantic.Field(8e-3, gt=0, le=1, description="run length; <= 1 s (memory: 1e5 samples of 8.7 us)")
    substeps: int = pydantic.Field(4, ge=1, le=100, description="radau2 sub-steps per controller sample")
    newton_iterations: int | None = pydantic.Field(
        2, ge=1, le=50, description="Newton iterations per radau2 step, unrolled (unset: CasADi's rootfinder); the "
                                    "rig is linear in its states, so 2 converge to rounding")
    fit_to_thesis: bool = pydantic.Field(
        True, description="also fit every candidate explanation (lags, ESR, sample time) to the thesis' dip")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "BuckOptions":
        if not self.t_end_s > self.t_step_s:
            raise ValueError(f"t_end_s = {self.t_end_s} must be after t_step_s = {self.t_step_s}")
        return self


def run_buck_cascade(converter: dcdc.ConverterParams, rig: rigs.BuckCascadeRig,
                     opt: BuckOptions) -> tuple[SimResult, do.CascadeDesign]:
    """Simulate the load step on the rig under its cascade; the record and the design."""
    design = loops.buck_cascade_design(converter, rig, opt.ratios)
    v_ref, i0 = opt.reference_v, opt.load_before_a
    duty0 = rigs.buck_duty(converter, rig, v_ref, i0)
    plant = rigs.buck_rig_plant(converter, rig)
    x0 = {"inductor_current": i0, "output_voltage": v_ref, "duty_applied": duty0,
          "inductor_current_measured": i0, "output_voltage_measured": v_ref}
    controller = loops.buck_cascade_controller(converter, rig, design, v_ref, i0)
    profile = {"load_current": profiles.step(opt.t_step_s, i0, opt.load_after_a)}
    result = simulate(plant, x0, [controller], profile, opt.t_end_s, step=rig.sample_time, substeps=opt.substeps,
                      newton_iterations=opt.newton_iterations, u0={"duty": duty0, "current_reference": i0})
    return result, design


def _buck_figures(result: SimResult, opt: BuckOptions) -> dict[str, float]:
    """The fig. 5.9 figures of a run, or its event (the event policy)."""
    return common.figures_of(result, lambda r: _buck_step(r.frame, opt))


def _buck_step(frame: pd.DataFrame, opt: BuckOptions) -> dict[str, float]:
    figures = common.step_figures(frame, "output_voltage_output", opt.t_step_s, recovery_band=opt.recovery_fraction,
                                  settling_band=opt.settling_fraction, relative=True)
    after = frame[frame.index >= opt.t_step_s]
    return {**figures, "current_reference_max_a": float(after["current_reference"].max()),
            "inductor_current_max_a": float(after["inductor_current"].max())}


# the input voltage is left out: the design scales with it (2x changes nothing), and at 0.5x (24 V) the
# converter cannot reach 24 V at all
BUCK_ASSUMED = (
    Assumed("rig", "pwm_lag", "PWM lag", "assumed: half a switching period (rig preset)"),
    Assumed("rig", "current_sensor_lag", "current sensor lag", "assumed: sense filter at f_sw / 5 (rig preset)"),
    Assumed("rig", "voltage_sensor_lag", "voltage sensor lag", "assumed: divider filter at 10 kHz (rig preset)"),
    Assumed("rig", "sample_time", "controller sample time", "assumed: one switching period (rig preset)"),
    Assumed("converter", "inductor_resistance", "inductor resistance r_L", "not in the thesis (converter preset)"),
)


@register("reproduce_buck_cascade", options=BuckOptions,
          hardware={"converter": "dcdc/ap-d5830a", "rig": "buck_cascade/thesis-fig-5-9"})
def reproduce_buck_cascade(study: Study, ctx: RunContext) -> StudyResult:
    """Buck converter voltage/current cascade PI under a 0 -> 20 A load step (sec. 5.4.1, fig. 5.9)."""
    opt: BuckOptions = study.options
    hw = dict(study.hardware)
    with ctx.stage("simulation"):
        result, design = run_buck_cascade(hw["converter"], hw["rig"], opt)
    ctx.record_solver("simulate", **{k: v for k, v in result.settings.items()
                                     if k in ("method", "step_s", "substeps", "newton_iterations", "residual_max")})
    figures = _buck_figures(result, opt)
    tables = {"response": result.frame}
    if opt.sensitivity_factors:
        with ctx.stage("sensitivity"):
            figures_of = lambda h, o: _buck_figures(run_buck_cascade(h["converter"], h["rig"], o)[0], o)  # noqa: E731
            tables["sensitivity"] = common.sensitivity(BUCK_ASSUMED, hw, opt, figures_of, opt.sensitivity_factors)
    metrics_ = {**figures, **_design_metrics("current_loop", design.current, "per_a"),
                **_design_metrics("voltage_loop", design.voltage, "a_per_v")}
    if "voltage_dip_v" in figures:
        metrics_["voltage_dip_pct"] = 100.0 * figures["voltage_dip_v"] / opt.reference_v
    fitted, best = None, {}
    if opt.fit_to_thesis:
        with ctx.stage("explain"):
            figures_of = lambda h, o: _buck_figures(run_buck_cascade(h["converter"], h["rig"], o)[0], o)  # noqa: E731
            table, best = common.explain(BUCK_CANDIDATES, hw, opt, figures_of, "voltage_dip_v", THESIS_BUCK)
            if best:
                candidate = next(c for c in BUCK_CANDIDATES if common.candidate_name(c) == best["name"])
                h, o = common.with_candidate(candidate, hw, opt, best["factor"])
                fitted = run_buck_cascade(h["converter"], h["rig"], o)[0]
                tables["best_response"] = fitted.frame
        tables["explain"] = table
        metrics_.update(common.best_metrics(best, ("voltage_dip_v", "recovery_s", "settling_s"), THESIS_BUCK))
    figure = _buck_figure(result.frame, opt, fitted.frame if fitted else None, best.get("parameter"))
    notes = [_buck_note(metrics_, opt)] + ([_buck_explain_note(tables["explain"], best, metrics_, opt),
                                           common.COMPANION_PAPERS] if opt.fit_to_thesis else [])
    return StudyResult(metrics_, tables, {"fig_5_9": figure}, notes)


THESIS_BUCK_DIP_V = 0.9  # sec. 5.4.1, fig. 5.9
# Fig. 5.9: the 0.9 V dip read off the plot (10 %); "recovery within 2.5 ms" is a bound, checked in the note.
THESIS_BUCK = {"voltage_dip_v": (THESIS_BUCK_DIP_V, 0.10)}
BUCK_CANDIDATES = (
    common.Candidate("rig", "voltage_sensor_lag", "voltage-loop lags (PWM, sensors, sample time together)",
                     (5e-6, 60e-6), "divider filter of 2.6-32 kHz; the others scale with it (rig.scaled_lags)",
                     also=(("rig", "pwm_lag"), ("rig", "current_sensor_lag"), ("rig", "sample_time"))),
    common.Candidate("converter", "capacitor_esr", "output capacitor ESR", (5e-3, 20e-3),
                     "electrolytic output capacitors of a 4 mF bank: 10-20 mOhm, 5 mOhm for low-ESR parts",
                     (0.05, 100.0), start=1e-3),
    common.Candidate("rig", "sample_time", "controller sample time", (4e-6, 35e-6),
                     "a digital cascade sampled twice to a quarter per switching period (115 kHz, table 4.5)"),
)


def _buck_explain_note(table: pd.DataFrame, best: Mapping, m: Mapping, opt: BuckOptions) -> str:
    """The fig. 5.9 table: both candidate explanations of the 0.9 V dip, and why the ESR lowers the dip first."""
    note = common.explanation_note("Fig. 5.9 explained (each candidate fitted to the 0.9 V dip; the thesis' "
                                   "recovery within 2.5 ms is a bound, checked in the note above):",
                                   THESIS_BUCK, m, table, best)
    if "voltage_dip_v" not in m:
        return note
    step = opt.load_after_a - opt.load_before_a
    return note + (
        f" Why the output-capacitor ESR lowers the dip before it raises it: at the step the whole {step:g} A flows "
        "out of the capacitor, so the terminal voltage v_C + ESR (i_L - i_load) drops at once by ESR dI; the "
        "capacitive dip bottoms later, where i_L has caught up with the load and the capacitor current, hence the "
        "ESR drop, is zero. The two do not add: the dip is about the larger of the two, and the capacitive part "
        "shrinks, because the inductor sees the lower terminal voltage and the voltage sensor sees the drop at once. "
        f"So the ESR raises the dip only above {1e3 * m['voltage_dip_v'] / step:.0f} mOhm (the ESR-free dip / dI), "
        "and a 0.9 V dip needs about 0.9 V / dI of it, beyond the 5-20 mOhm of the capacitors.")


def _design_metrics(prefix: str, design: do.Design, gain_unit: str) -> dict[str, float]:
    return {f"{prefix}_gain_{gain_unit}": design.gain, f"{prefix}_integral_time_s": design.integral_time,
            f"{prefix}_equivalent_time_s": design.equivalent_time}


def _buck_figure(frame: pd.DataFrame, opt: BuckOptions, fitted: pd.DataFrame | None, best: str | None):
    fig, axes = new_figure("Buck converter cascade, load step (cf. thesis fig. 5.9)", axis_label("time", "ms"),
                           nrows=3, sharex=True, size_in=(6.4, 6.4))
    runs = [(frame, "", "-")] + ([(fitted, f", best explanation ({best})", "--")] if fitted is not None else [])
    for f, tag, style in runs:
        t = 1e3 * f.index.to_numpy()
        axes[0].plot(t, f["output_voltage_output"], ls=style, label=f"v_out{tag}")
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
    if "event" in m:
        return f"The run stopped: {m['event']}."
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
        + (f" At the best explanation (below) the dip is {m['best_voltage_dip_v']:.3f} V and the recovery "
           f"{1e3 * m['best_recovery_s']:.2f} ms, within the thesis' 2.5 ms." if "best_recovery_s" in m else "")
    )


# -- fig. 5.10: centralised load sharing ------------------------------------------------


class SharingOptions(_Common):
    """Options of ``reproduce_load_sharing``."""

    n_converters: int = pydantic.Field(4, ge=1, le=64, description="parallel converters (thesis: 4)")
    small_step_a: float = pydantic.Field(20.0, gt=0, description="small-signal load step (thesis: 20 A)")
    large_step_a: float = pydantic.Field(120.0, gt=0, description="large-signal load step (thesis: 120 A)")
    battery_onset_v: float = pydantic.Field(
        23.3, gt=0, description="bus voltage below which the battery diode conducts (thesis: 23.3 V); sets the SoC")
    t_step_s: float = pydantic.Field(0.01, gt=0)
    t_end_s: float = pydantic.Field(0.1, gt=0, le=60, description="run length; <= 60 s (memory: 2.4e5 steps)")
    steady_window_s: float = pydantic.Field(0.04, gt=0, description="averaging window of the steady-state figures")
    substeps: int = pydantic.Field(4, ge=1, le=100, description="radau2 sub-steps per step (resolve the bus charging lag)")
    steps_per_sample: int = pydantic.Field(4, ge=1, le=100, description="simulation steps per controller sample")
    converter_model: Literal["lag", "primary"] = pydantic.Field(
        "lag", description="each converter as its closed-loop lag (eq. 4.8) or at the primary level (its own cascade)")
    fit_to_thesis: bool = pydantic.Field(
        True, description="also run the small step with R_o set so that the droop equals the thesis' dip, the other "
                          "converter model, and every candidate explanation")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "SharingOptions":
        if not self.t_end_s > self.t_step_s + self.steady_window_s:
            raise ValueError(f"t_end_s = {self.t_end_s} must exceed t_step_s + steady_window_s")
        return self


def sharing_topology(hw: Mapping[str, Params], opt: SharingOptions) -> topologies.Topology:
    """The bus-side topology, its converters at the level of ``opt.converter_model``; the primary level
    takes its cascade gains from the damping-optimum design of the ``cascade`` rig (sec. 5.4.1)."""
    conv, rig = hw["converter"], hw["rig"]
    gains = None
    if opt.converter_model == "primary":
        d = loops.buck_cascade_design(conv, hw["cascade"].replace(input_voltage=rig.input_voltage), opt.ratios)
        gains = dcdc.CascadeGains(d.voltage.gain, d.voltage.integral_time, d.current.gain, d.current.integral_time)
    return _SHARING_PLANTS({"converter": conv, "battery": hw["battery"], "bus_dc": hw["bus"]}, opt.n_converters,
                           rig.input_voltage, gains)


# The scalar fields the sharing sensitivity table and explanation vary: the plant's p, one plant for them all.
SHARING_SWEPT = ("converter.time_constant", "converter.output_resistance", "bus_dc.diode_resistance",
                 "bus_dc.capacitance")
_SHARING_PLANTS = common.PlantCache(lambda parts, exposed, n, v_in, gains: topologies.semi_active_bus(
    *parts.values(), n, v_in, parameters=exposed, cascade=gains), SHARING_SWEPT)


def converter_guess(hw: Mapping[str, Params], n: int, reference: float, current: float) -> dict[str, float]:
    """Steady-state guess of every converter delivering ``current`` at ``reference`` (both models' states)."""
    per = {"v_converter": reference, "inductor_current": current, "voltage_integral": current,
           "current_integral": reference / hw["rig"].input_voltage}
    return {f"{name}_{k}": v for k in range(1, n + 1) for name, v in per.items()}


def run_load_sharing(hw: Mapping[str, Params], opt: SharingOptions, step_a: float) -> tuple[SimResult, do.Design]:
    """Simulate one load step of ``step_a`` on the semi-active bus under the centralised PI."""
    conv, bus, battery, rig = hw["converter"], hw["bus"], hw["battery"], hw["rig"]
    n, v_ref = opt.n_converters, opt.reference_v
    topo = sharing_topology(hw, opt)
    plant = rigs.with_sensor_lags(topo.plant, {"bus_voltage": rig.sensor_lag})
    design = loops.load_sharing_design(conv, bus, rig, n, opt.ratios)
    ref0 = rigs.converter_reference(conv, bus, v_ref, rig.base_load / n)
    refs = {f"converter_ref_{k}": ref0 for k in range(1, n + 1)}
    soc = rigs.onset_soc(battery, bus, opt.battery_onset_v)
    guess = {k: v for k, v in converter_guess(hw, n, ref0, rig.base_load / n).items() if k in topo.plant.states}
    point = topo.steady_state(refs, {"load_current": rig.base_load, "load_conductance": 0.0}, soc=soc,
                              guess={**guess, "v_dc": v_ref})
    controller = loops.load_sharing_controller(design, rig, n, v_ref, ref0)
    profile = {"load_current": profiles.step(opt.t_step_s, rig.base_load, rig.base_load + step_a),
               "load_conductance": 0.0}
    x0 = {**point.states, "bus_voltage_measured": point.outputs["bus_voltage"]}
    result = simulate(plant, x0, [controller], profile, opt.t_end_s, step=rig.sample_time / opt.steps_per_sample,
                      substeps=opt.substeps, newton_iterations=opt.newton_iterations, u0=point.inputs)
    return result, design


def _with_totals(frame: pd.DataFrame, n: int) -> pd.DataFrame:
    out = frame.copy()
    out["converters_current"] = sum(frame[f"converter_current_{k}"] for k in range(1, n + 1))
    return out


def _prefixed(prefix: str, figures: Mapping[str, float]) -> dict[str, float]:
    return {f"{prefix}{k}": v for k, v in figures.items()}


def _small_figures(result: SimResult, opt: SharingOptions) -> dict[str, float]:
    """``small_*`` figures of the small step (or its event: the event policy)."""
    return _prefixed("small_", common.figures_of(result, lambda r: _small_step(r.frame, opt)))


def _small_step(frame: pd.DataFrame, opt: SharingOptions) -> dict[str, float]:
    f = common.step_figures(frame, "bus_voltage", opt.t_step_s, recovery_band=opt.recovery_fraction,
                            settling_band=opt.settling_fraction, relative=True)
    after = frame[frame.index >= opt.t_step_s]
    return {**f, "voltage_min_v": float(after["bus_voltage"].min()),
            "battery_current_max_a": float(after["battery_current"].max())}


def _large_figures(result: SimResult, opt: SharingOptions) -> dict[str, float]:
    """``large_*`` figures of the large step (or its event: the event policy)."""
    return _prefixed("large_", common.figures_of(result, lambda r: _large_step(r.frame, opt)))


def _large_step(frame: pd.DataFrame, opt: SharingOptions) -> dict[str, float]:
    window = _with_totals(frame[frame.index >= frame.index[-1] - opt.steady_window_s], opt.n_converters)
    return {
        **metrics.steady_state_error(frame, "bus_voltage", opt.reference_v, opt.steady_window_s),
        "converter_current_a": float(window["converters_current"].mean()),
        "battery_current_a": float(window["battery_current"].mean()),
        "reference_v": float(window["converter_ref_1"].mean()),
    }


def large_equilibrium_error(hw: Mapping[str, Params], opt: SharingOptions) -> float:
    """``v_R - v_dc`` at the true equilibrium of the large step (references at their maximum,
    SoC held, the battery's polarisation branch charged), V."""
    conv, bus, battery, rig = hw["converter"], hw["bus"], hw["battery"], hw["rig"]
    n = opt.n_converters
    topo = sharing_topology(hw, opt)
    load = rig.base_load + opt.large_step_a
    r1, _ = bat.polarisation(battery)
    converters = converter_guess(hw, n, rig.reference_max, conv.current_limit)
    guess = {**{k: v for k, v in converters.items() if k in topo.plant.states},
             "v_dc": opt.battery_onset_v, "v1": r1 * (load - n * conv.current_limit)}
    point = topo.steady_state({f"converter_ref_{k}": rig.reference_max for k in range(1, n + 1)},
                              {"load_current": load, "load_conductance": 0.0},
                              soc=rigs.onset_soc(battery, bus, opt.battery_onset_v), guess=guess)
    return opt.reference_v - point.outputs["bus_voltage"]


def _sharing_figures(hw: Mapping[str, Params], opt: SharingOptions) -> tuple[dict, dict, do.Design, float]:
    """Both steps: their figures, their records, the design and the largest implicit-step residual."""
    (small, design), (large, _) = (run_load_sharing(hw, opt, a) for a in (opt.small_step_a, opt.large_step_a))
    runs = {case: _with_totals(r.frame, opt.n_converters) for case, r in (("small", small), ("large", large))}
    figures = {**_small_figures(small, opt), **_large_figures(large, opt),
               "large_equilibrium_error_v": large_equilibrium_error(hw, opt)}
    return figures, runs, design, max(r.settings["residual_max"] for r in (small, large))


SHARING_ASSUMED = (
    Assumed("converter", "time_constant", "converter lag T_eu", "not in the thesis (converter preset)"),
    Assumed("converter", "output_resistance", "converter output resistance R_o", "not in the thesis (converter preset)"),
    Assumed("bus", "diode_resistance", "diode resistance r_d", "not in the thesis (bus preset)"),
    Assumed("bus", "capacitance", "bus capacitance C_dc", "not in the thesis (bus preset)"),
    Assumed("rig", "sensor_lag", "bus voltage sensor lag T_dc", "assumed: 160 Hz anti-aliasing filter (rig preset)"),
    Assumed("rig", "sample_time", "controller sample time", "assumed: a 1 kHz supervisory loop (rig preset)"),
)


@register("reproduce_load_sharing", options=SharingOptions,
          hardware={"converter": "dcdc/ap-d5830a", "bus": "bus/thesis-semiactive-24v",
                    "battery": "battery/tattu-6s-10000-25c", "rig": "load_sharing/thesis-fig-5-10",
                    "cascade": "buck_cascade/thesis-fig-5-9"})
def reproduce_load_sharing(study: Study, ctx: RunContext) -> StudyResult:
    """Centralised load-sharing PI on the semi-active bus, 20 A and 120 A load steps (sec. 5.4.2, fig. 5.10)."""
    opt: SharingOptions = study.options
    hw = dict(study.hardware)
    with ctx.stage("simulation"):
        figures, runs, design, residual = _sharing_figures(hw, opt)
    ctx.record_solver("simulate", method="radau2", step_s=hw["rig"].sample_time / opt.steps_per_sample,
                      substeps=opt.substeps, newton_iterations=opt.newton_iterations, residual_max=residual)
    tables = {f"response_{case}": frame for case, frame in runs.items()}
    if opt.sensitivity_factors:
        with ctx.stage("sensitivity"):
            tables["sensitivity"] = common.sensitivity(SHARING_ASSUMED, hw, opt, lambda h, o: _sharing_figures(h, o)[0],
                                                       opt.sensitivity_factors)
    conv, n = hw["converter"], opt.n_converters
    metrics_ = {**figures, **_design_metrics("sharing", design, "v_per_v")}
    for name in ("small_voltage_dip", "large_steady_state_error"):
        if f"{name}_v" in figures:
            metrics_[f"{name}_pct"] = 100.0 * figures[f"{name}_v"] / opt.reference_v
    metrics_.update(joint_current_limit_a=n * conv.current_limit,
                    battery_soc=rigs.onset_soc(hw["battery"], hw["bus"], opt.battery_onset_v))
    fig = {"fig_5_10a_small": _sharing_figure(runs["small"], opt, "(a) small signal"),
           "fig_5_10b_large": _sharing_figure(runs["large"], opt, "(b) large signal")}
    if opt.fit_to_thesis:
        with ctx.stage("fit"):
            fitted_hw = {**hw, "converter": droop_fit(conv, hw["bus"], opt, THESIS_SHARING_DIP_V)}
            droop = run_load_sharing(fitted_hw, opt, opt.small_step_a)[0]
        frame = _with_totals(droop.frame, n)
        droop_fitted = {"value": 1e3 * fitted_hw["converter"].output_resistance, **_small_figures(droop, opt)}
        metrics_.update(common.fit_metrics(droop_fitted, "output_resistance_mohm"))
        tables["fit_response_small"] = frame
        fig["fit_small_droop"] = _sharing_figure(frame, opt, "(a), R_o fitted to the 0.75 V dip")
        with ctx.stage("converter model"):
            other = "primary" if opt.converter_model == "lag" else "lag"
            other_run = run_load_sharing(hw, opt.model_copy(update={"converter_model": other, "steps_per_sample": 16}),
                                         opt.small_step_a)[0]
        metrics_.update(_prefixed(f"{other}_", _small_figures(other_run, opt)))
        tables[f"{other}_response_small"] = _with_totals(other_run.frame, n)
        fig[f"{other}_small"] = _sharing_figure(tables[f"{other}_response_small"], opt, f"(a), {other} converter model")
        with ctx.stage("explain"):
            table, best = common.explain(SHARING_CANDIDATES, hw, opt, _small_only, "small_recovery_s", THESIS_SHARING)
        tables["explain"] = table
        metrics_.update(common.best_metrics(best, tuple(THESIS_SHARING), THESIS_SHARING))
    notes = [_sharing_note(metrics_, opt, hw)] + ([_explain_note(table, best, metrics_, opt), common.COMPANION_PAPERS]
                                                  if opt.fit_to_thesis else [])
    return StudyResult(metrics_, tables, fig, notes)


# Fig. 5.10a as read off the plot, with the tolerance of a plot reading.
THESIS_SHARING = {"small_voltage_dip_v": (0.75, 0.10), "small_recovery_s": (15e-3, 0.20),
                  "small_settling_s": (50e-3, 0.25)}
SHARING_CANDIDATES = (
    common.Candidate("converter", "time_constant", "converter lag T_eu", (1e-3, 20e-3),
                     "eq. 4.8 lag of the converter's response to its low-pass filtered reference (sec. 5.4.2 "
                     "filters the reference): a filter of 8-160 Hz", (0.5, 16.0)),
    common.Candidate("rig", "sensor_lag", "bus voltage sensor lag T_dc", (0.1e-3, 10e-3),
                     "RC anti-aliasing filter of 16-1600 Hz", (0.5, 16.0)),
    common.Candidate("converter", "time_constant", "T_eu and T_dc together", (1e-3, 20e-3),
                     "T_eu as above; T_dc scaled with it stays within an RC filter of 16-1600 Hz up to 10 x",
                     (0.5, 10.0), also=(("rig", "sensor_lag"),)),
    common.Candidate("rig", "sample_time", "controller sample time", (0.1e-3, 10e-3),
                     "a supervisory load-sharing loop of 100 Hz to 10 kHz", (0.5, 5.0)),
)


def _small_only(hw: Mapping[str, Params], opt: SharingOptions) -> dict[str, float]:
    """The ``small_*`` figures of the small step alone."""
    return _small_figures(run_load_sharing(hw, opt, opt.small_step_a)[0], opt)


def _explain_note(table: pd.DataFrame, best: dict, m: Mapping, opt: SharingOptions) -> str:
    """The fig. 5.10a table (:func:`common.explanation_note`), the primary-level model's figures, the dip."""
    other = "primary" if opt.converter_model == "lag" else "lag"
    figs = {k: m.get(f"{other}_{k}") for k in THESIS_SHARING}
    compared = (f" With the {other} converter model instead (physical estimates): dip "
                f"{figs['small_voltage_dip_v']:.3f} V, recovery {1e3 * figs['small_recovery_s']:.2f} ms, settling "
                f"{1e3 * figs['small_settling_s']:.2f} ms ({common.reproduced(figs, THESIS_SHARING)}/"
                f"{len(THESIS_SHARING)}). The primary level (each converter's averaged stage under its own "
                "damping-optimum cascade, no reference filter) adds the sag of each converter's voltage loop at "
                f"dI / n to the droop, but its loops are fast: the thesis' 15 ms / 50 ms need the slower, filtered "
                "reference of the best explanation, and neither model reaches the 0.75 V."
                if isinstance(figs["small_voltage_dip_v"], float) else f" The {other} converter model run stopped.")
    return common.explanation_note("Fig. 5.10a explained (each omitted parameter fitted to the 15 ms recovery):",
                                   THESIS_SHARING, m, table, best) + compared + (
        f" In the lag model the dip does not depend on any lag: it is the droop dI (R_o + r_d) / n (eq. 4.8). The "
        f"thesis' bus bottoms where the battery diode starts to conduct ({opt.battery_onset_v:g} V, "
        f"{opt.reference_v - opt.battery_onset_v:.2f} V below the reference), so its 0.75 V dip was clamped by the "
        "battery.")


THESIS_SHARING_DIP_V = 0.75  # sec. 5.4.2, fig. 5.10a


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
    stopped = [f"{case} step: {m[f'{case}_event']}" for case in ("small", "large") if f"{case}_event" in m]
    if stopped:
        return f"The run stopped ({'; '.join(stopped)})."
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
           "droop effect but slower loops (its T_eu and T_dc are not given)." if "fit_small_voltage_dip_v" in m
           else "")
    )
