"""Study kind ``mpc_semi_active``: the semi-active power unit through a flown mission, by the thesis' loops, the
rules and the energy-management MPC and DP.

The full semi-active plant (``topologies.semi_active``, fig. 3.50, 5.2: the engine-generator and
bridge on the rectifier capacitor, four buck converters as closed-loop lags (eq. 4.8) behind
blocking diodes, the 6S battery behind its diode on the 24 V bus) with the load-sharing rig's
bus-voltage sensor, flies a mission of ``hybriddesign/data/missions`` flown by the 6-DOF model
(:func:`.flown.flown_mission`, hovers stretched) through :mod:`hybriddesign.sim.harness`, scored
as the passive unit's energy managers are. Controllers:

- ``pid``: the thesis' loops: the rectifier-side voltage PID on the throttle (the sec. 5.3
  design on that side's process, 10 ms) and the centralised load-sharing PI (eq. 5.17-5.21)
  holding the bus at ``reference_v``; the battery carries load only below its diode onset;
- ``rules``: the SoC-scheduled power follower (:mod:`hybriddesign.control.rules`) over the
  sharing PI: it moves the PI's bus reference within the bus band so that the battery carries
  its scheduled share of the load current (the converters' current share);
- ``mpc_qp``, ``mpc_nl``, ``dp``: the passive kind's LTV-MPC, SQP NMPC and DP
  (:func:`.mpc.energy_manager`) on this unit's quasi-static table (:func:`.units.semi_active`: its
  steady states with the rectifier side at ``input_reference_v`` and the converters' shared
  reference solved for each battery share, load and SoC), writing the sharing PI's reference
  that holds the planned share, offset-free from the measured battery current.

With ``robustness`` (controllers; none by default, each adds four 20-min runs or three for one that reads no
forecast) those controllers fly the mission again with the plant off their model, the passive kind's cases
(:data:`.mpc.VARIANTS`: battery resistance +-20 %, engine torque map -10 %; the table and the loops' designs stay
nominal) and, for an energy manager, the load forecast off by ``forecast_error``: rows ``case`` != "nominal",
keys ``<mission>_robust_<case>_<c>_<key>``, and in the note each run's equivalent fuel less the pid's.

With ``fast_layer`` (options of :class:`hybriddesign.studies.bus_layer_semi.SemiFastOptions`; null skips it)
the kind also runs the fast (bus-regulation) layer's comparison on the bus side (:mod:`..bus_layer_semi`):
the bus MPC on the converters' shared reference with load preview against the load-sharing PI on pulsed
load steps, metrics ``fast_semi_{mpc,mpc_exact,mpc_nopreview,pi}_*`` and ``fast_semi_droop_v``, figure
``fast_semi_bus`` (about 1 s).

The run starts at the steady state of the mission's median load (its hover) with the bus at
``start_bus_v`` and the battery idle (the take-off's first samples have no steady state so: with the rectifier
side at 48 V the engine reaches full throttle near 1.6 kW), and jumps to the take-off's load at its first step.
The simulation step is the sharing PI's sample time (the rig's); the speed of each run (``c_realtime_x``) is
reported beside it.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
import pandas as pd
import pydantic

from hybriddesign.control import loops
from hybriddesign.control.mpc import dp, units
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel
from hybriddesign.control.rules import PowerFollower, Schedule
from hybriddesign.mission import segments as sg
from hybriddesign.models import battery as bat
from hybriddesign.powertrain import rigs, topologies
from hybriddesign.powertrain.plant import Plant
from hybriddesign.sim import harness
from hybriddesign.studies import bus_layer_semi
from hybriddesign.studies.kinds import flown, mpc
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

HARDWARE = {"engine": "engine/zenoah-g320rc", "generator": "generator/maytech-mto6374-170",
            "rectifier": "rectifier/three-phase-schottky-bridge", "converter": "dcdc/ap-d5830a",
            "battery": "battery/tattu-6s-10000-25c", "bus_in": "bus/thesis-passive-48v",
            "bus_dc": "bus/thesis-semiactive-24v", "rig": "load_sharing/thesis-fig-5-10",
            "airframe": "airframe/hexa-x-17in-10kg", "propulsor": "propulsor/tmotor-mn4014-400-p17x5.8"}
CONTROLLERS = ("pid", "rules", "mpc_qp", "mpc_nl", "dp")
MANAGERS = ("mpc_qp", "mpc_nl", "dp")  # the energy managers on the quasi-static model
CONVERTERS = 4
KEYS = ("fuel_g", "final_soc", "equiv_fuel_g", "bus_rms_error_v", "violation_s", "completed", "realtime_x",
        "step_median_ms", "step_p99_ms", "fallbacks")


class Options(pydantic.BaseModel):
    """Options of ``mpc_semi_active``."""

    model_config = pydantic.ConfigDict(extra="forbid")

    flown: str = pydantic.Field("inspection", description="mission of hybriddesign/data/missions flown by the 6-DOF model")
    flown_duration_s: float = pydantic.Field(1200.0, gt=0, description="the mission's hovers stretched to this length")
    conversion_efficiency: float = pydantic.Field(0.75, gt=0, le=1, description="shaft to bus, for the flight's fuel")
    duration_s: float | None = pydantic.Field(None, gt=1, description="cut the mission to this length (tests)")
    controllers: list[Literal[CONTROLLERS]] = pydantic.Field(list(CONTROLLERS), min_length=1)
    robustness: list[Literal[CONTROLLERS]] = pydantic.Field(
        [], description="controllers re-run with the plant off their model (mpc.VARIANTS) and the load forecast off")
    forecast_error: float = pydantic.Field(
        0.1, ge=-0.5, le=0.5, description="relative load forecast error of a robustness run")
    reference_v: float = pydantic.Field(24.0, gt=0, description="bus reference of the sharing PI (thesis: 24 V)")
    input_reference_v: float = pydantic.Field(48.0, gt=0, description="rectifier-side reference of the throttle PID")
    start_bus_v: float = pydantic.Field(
        24.0, gt=0, description="bus voltage of the start's steady state: above the battery diode's onset, the engine "
                                "alone holds the load there")
    soc0: float = pydantic.Field(0.8, gt=0.2, le=1.0, description="SoC at take-off")
    soc_value_kg: float = pydantic.Field(0.15, gt=0, description="fuel worth one unit of SoC (the 6S pack: half the 12S)")
    soc_min: float = pydantic.Field(0.2, ge=0, lt=1, description="SoC floor")
    bus_min_v: float = pydantic.Field(22.0, gt=0, description="lower edge of the bus band (and of the rules' reference)")
    bus_max_v: float = pydantic.Field(26.0, gt=0, description="upper edge of the bus band (and of the rules' reference)")
    rules_period_s: float = pydantic.Field(0.1, ge=0.01, le=10, description="sample time of the power follower")
    rules_gain_v_per_a: float = pydantic.Field(
        0.005, gt=0, description="bus reference per ampere of battery-current error (the 6S pack moves ~50 A per volt)")
    horizon: int = pydantic.Field(50, ge=2, le=400, description="MPC horizon [steps]")
    sample_s: float = pydantic.Field(1.0, ge=0.5, le=10, description="energy-manager step and prediction step")
    tracking_gain: float = pydantic.Field(
        0.5, ge=0, le=1, description="MPC and DP apply their share offset-free from the battery current (0: open loop)")
    costate: bool = pydantic.Field(
        True, description="MPC values the SoC at its horizon's end by the co-state to the mission's end (else soc_value_kg)")
    share_max: float = pydantic.Field(0.9, gt=0, le=1, description="highest battery share of the quasi-static table")
    table_load_w: tuple[float, float] = pydantic.Field(
        (400.0, 2000.0), description="load power range of the quasi-static table (the flown inspection: 630-1760 W)")
    share_points: int = pydantic.Field(10, ge=4, le=40, description="battery-share points of the quasi-static table")
    load_points: int = pydantic.Field(9, ge=4, le=40)
    soc_points: int = pydantic.Field(4, ge=4, le=20)
    dp_soc_points: int = pydantic.Field(61, ge=5, le=1001)
    jit: bool = pydantic.Field(True, description="compile the MPC's model sensitivities (C compiler)")
    fast_layer: dict | None = pydantic.Field(
        {}, description="options of the fast bus layer's comparison (studies.bus_layer_semi); null skips it")

    @pydantic.field_validator("fast_layer")
    @classmethod
    def _fast_layer(cls, value: dict | None) -> dict | None:
        if value is not None:
            bus_layer_semi.SemiFastOptions(**value)  # names a bad option before the mission is flown
        return value

    @pydantic.model_validator(mode="after")
    def _check(self) -> "Options":
        if not (sg.MISSIONS / f"{self.flown}.toml").is_file():
            raise ValueError(f"flown = {self.flown!r}: no such mission in hybriddesign/data/missions")
        if not self.bus_min_v < self.reference_v < self.bus_max_v:
            raise ValueError(f"reference_v = {self.reference_v} V: expected inside the bus band "
                             f"({self.bus_min_v}, {self.bus_max_v}) V")
        return self


def _laws(name: str, hardware, opt: Options, start, ref0: float, model, objective, mission: harness.Mission,
          error: float):
    """The controller ``name`` as laws (the load forecast off by ``error``) and the host law whose step time is
    reported."""
    throttle = mpc.bus_pid({**hardware, "bus": hardware["bus_in"]}, start, opt.input_reference_v, "input_voltage")
    design = loops.load_sharing_design(hardware["converter"], hardware["bus_dc"], hardware["rig"], CONVERTERS,
                                       (0.5, 0.5))
    reference = opt.reference_v if name == "pid" else "sharing_reference"
    laws = [throttle, loops.load_sharing_controller(design, hardware["rig"], CONVERTERS, reference, ref0)]
    if name == "pid":
        return laws, None
    if name == "rules":
        follower = PowerFollower(Schedule(soc_low=opt.soc_min + 0.1), opt.rules_period_s, opt.reference_v,
                                 gain=opt.rules_gain_v_per_a,
                                 limits=(opt.bus_min_v, opt.bus_max_v), output="sharing_reference")
        return laws + [follower.law(name)], name
    return laws + [mpc.energy_manager(name, model, objective, opt, mission, mission.forecast(error),
                                      "sharing_reference")], name


def _unit(hardware) -> tuple[topologies.Topology, Plant]:
    """The semi-active topology of ``hardware`` and its plant with the rig's bus-voltage sensor."""
    topo = topologies.semi_active(*(hardware[r] for r in ("engine", "generator", "rectifier", "converter", "battery",
                                                            "bus_in", "bus_dc")), n_converters=CONVERTERS)
    return topo, rigs.with_sensor_lags(topo.plant, {"bus_voltage": hardware["rig"].sensor_lag})


def _run(name: str, hardware, opt: Options, topo, plant, mission: harness.Mission, model, objective,
         error: float = 0.0):
    """One controller on the unit ``topo`` (its ``plant``: the study's hardware or off it) through ``mission``."""
    conv, bus = hardware["converter"], hardware["bus_dc"]
    load = float(np.median(mission.power))
    ref0 = rigs.converter_reference(conv, bus, opt.start_bus_v, load / opt.start_bus_v / CONVERTERS)
    start = units.held(topo, {f"converter_ref_{k}": ref0 for k in range(1, CONVERTERS + 1)}, load, opt.soc0,
                       opt.input_reference_v, opt.start_bus_v)
    laws, timed = _laws(name, hardware, opt, start, ref0, model, objective, mission, error)
    x0 = {**start.states, "bus_voltage_measured": start.outputs["bus_voltage"]}
    run = harness.fly(plant, x0, laws, mission, {**start.inputs, **({"sharing_reference": opt.reference_v} if timed else {})},
                      step=hardware["rig"].sample_time,
                      limits={"input_voltage": (conv.input_voltage_min, conv.input_voltage_max)})
    limits = {"bus_voltage": (opt.bus_min_v, opt.bus_max_v), "battery_current": (-np.inf, bat.max_current(hardware["battery"])),
              "generator_current": (-np.inf, hardware["generator"].rated_current), "throttle": (0.0, 1.0)}
    figures = harness.score(run, mission, timed, opt.soc_value_kg, opt.soc0, opt.reference_v, limits,
                            lambda t: np.full_like(t, opt.soc_min))
    simulated = float(run.frame.index[-1]) if len(run.frame) else 0.0
    return run, {**figures, "simulated_s": simulated, "run_s": run.settings["run_s"],
                 "realtime_x": simulated / max(run.settings["run_s"], 1e-9)}


def quasi_static(topo, hardware, opt: Options) -> tuple[QuasiStaticModel, float]:
    """The energy managers' model of the semi-active unit (:func:`.units.semi_active`) and its build time [s]."""
    grid = Grid(np.linspace(0.0, opt.share_max, opt.share_points), np.linspace(*opt.table_load_w, opt.load_points),
                np.linspace(0.1, 1.0, opt.soc_points))
    began = time.perf_counter()
    unit = units.semi_active(topo, hardware, CONVERTERS, opt.input_reference_v, opt.start_bus_v)
    model = QuasiStaticModel.build(unit, hardware, grid, opt.sample_s, opt.jit)
    return model, time.perf_counter() - began


@register("mpc_semi_active", options=Options, hardware=HARDWARE)
def mpc_semi_active(study: Study, ctx: RunContext) -> StudyResult:
    """The semi-active unit through a flown mission under the thesis' loops and the rule-based power follower."""
    opt, hardware = study.options, study.hardware
    topo, plant = _unit(hardware)
    with ctx.stage("6-DOF flight"):
        mission = flown.flown_mission(hardware, opt.flown, opt.flown_duration_s, opt.conversion_efficiency)
    if opt.duration_s:
        mission = mission.shortened(min(opt.duration_s, mission.duration))
    model, built, objective = None, {}, mpc.objective_of(hardware, opt)
    if set(opt.controllers + opt.robustness) & set(MANAGERS):
        with ctx.stage("quasi-static table"):
            model, build_s = quasi_static(topo, hardware, opt)
        _, grid_error = dp.grid_error(*mpc.dp_problem(model, objective, opt, mission.forecast(), mission))
        built = {"model_build_s": build_s, "dp_grid_error_g": 1e3 * grid_error,
                 **{f"model_fit_error_{k}": v for k, v in model.fit_error.items()}}
    ctx.record_solver("simulate", method="backward_euler", step_s=hardware["rig"].sample_time, newton_iterations=8)
    rows, runs = [], {}
    with ctx.stage("missions"):
        for name in ctx.progress(opt.controllers, description="runs"):
            runs[name], figures = _run(name, hardware, opt, topo, plant, mission, model, objective)
            rows.append({"mission": mission.name, "controller": name, "case": "nominal", **figures})
    with ctx.stage("robustness"):
        rows += _robustness(hardware, opt, (topo, plant), mission, model, objective)
    table = pd.DataFrame(rows)
    metrics = {f"{r['mission']}_{_case(r['case'])}{r['controller']}_{k}": float(r[k])
               for r in table.to_dict("records") for k in KEYS}
    metrics.update(built)
    figures = {"time_series": mpc.time_series(
        f"Mission {mission.name} on the semi-active unit", runs,
        (("bus_voltage", "bus voltage [V]"), ("input_voltage", "rectifier-side voltage [V]")), every=100)}
    notes = [_note(table, hardware, opt, built)]
    if opt.fast_layer is not None:
        with ctx.stage("fast bus layer"):
            fast, fast_figures = bus_layer_semi.semi_fast_comparison(opt.fast_layer, hardware)
        metrics.update(fast)
        figures.update(dict(fast_figures))
        notes.append(bus_layer_semi.note(fast, opt.fast_layer))
    return StudyResult(metrics=metrics, tables={"comparison": table}, figures=figures, notes=notes)


def _robustness(hardware, opt: Options, nominal: tuple, mission: harness.Mission, model, objective) -> list[dict]:
    """The robustness controllers' runs with the unit off their model (:func:`.mpc.robustness_runs`)."""
    plants = mpc.off_model(hardware, _unit) if opt.robustness else {}
    return [{"mission": mission.name, "controller": name, "case": case,
             **_run(name, hardware, opt, *unit, mission, model, objective, error)[1]}
            for name, case, unit, error in mpc.robustness_runs(opt.robustness, plants, nominal, opt.forecast_error)]


def _case(case: str) -> str:
    """The metric keys' infix of a table row's case: none for the nominal plant, ``robust_<case>_`` off it."""
    return "" if case == "nominal" else f"robust_{case}_"


def _note(table: pd.DataFrame, hardware, opt: Options, built: dict) -> str:
    step = 1e3 * hardware["rig"].sample_time
    lines = [f"The semi-active unit ({CONVERTERS} converters, {opt.reference_v:g} V bus) on the full plant, backward "
             f"Euler at {step:g} ms (the sharing PI's sample time). A run that ends early names its event and its "
             "figures cover the part flown; speed is simulated time over the compiled loop's wall time (the "
             "machine's load shifts it). Equivalent fuel values the SoC spent at "
             f"{opt.soc_value_kg:g} kg per unit SoC; the pid row's step time is the compiled loop's per step."]
    if built:
        errors = ", ".join(f"{k.removeprefix('model_fit_error_')} {v:.3g}" for k, v in built.items()
                           if k.startswith("model_fit_error_"))
        lines += ["", f"MPC (horizon {opt.horizon} steps of {opt.sample_s:g} s) and DP plan the battery share on the "
                      f"unit's quasi-static table ({opt.share_points} x {opt.load_points} x {opt.soc_points} steady "
                      f"states, built in {built['model_build_s']:.1f} s; largest fit errors (SI): {errors}; DP grid "
                      f"error {built['dp_grid_error_g']:.2g} g) and "
                      "write the sharing PI's reference that holds it, offset-free from the measured battery current "
                      f"(gain {opt.tracking_gain:g})."]
    if opt.robustness:
        variants = ", ".join(f"{case} ({role}.{field} x{factor:g})"
                             for case, (role, field, factor) in mpc.VARIANTS.items())
        lines += ["", f"Robustness ({', '.join(opt.robustness)}): the plant off the controllers' model (their table "
                      f"and the loops' designs stay nominal): {variants}; and, for a controller that plans on the load "
                      f"forecast, the forecast's load x{1 + opt.forecast_error:g} on the nominal plant. vs pid is the "
                      "equivalent fuel less the pid's in the same case (the nominal pid's for a forecast error, which "
                      "it does not read): negative, the controller saves fuel; fallbacks count the energy manager's "
                      "samples its solver failed."]
    lines += ["", "| case | controller | fuel g | final SoC | equiv. fuel g | vs pid g | bus RMS err V | violation s "
                  "| first violation | event | fallbacks | step median ms | step p99 ms | simulated s | run s "
                  "| x real time |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    pid = {r["case"]: r["equiv_fuel_g"] for r in table.to_dict("records") if r["controller"] == "pid"}
    for r in table.to_dict("records"):
        ref = pid.get(r["case"], pid.get("nominal"))
        versus = "-" if ref is None else f"{r['equiv_fuel_g'] - ref:+.3f}"
        lines.append(f"| {r['case']} | {r['controller']} | {r['fuel_g']:.1f} | {r['final_soc']:.3f} | "
                     f"{r['equiv_fuel_g']:.3f} | {versus} | {r['bus_rms_error_v']:.2f} | {r['violation_s']:.1f} | "
                     f"{r['first_violation'] or '-'} | {r['event'] or '-'} | {r['fallbacks']:.0f} | "
                     f"{r['step_median_ms']:.3f} | {r['step_p99_ms']:.3f} | {r['simulated_s']:.0f} | "
                     f"{r['run_s']:.1f} | {r['realtime_x']:.0f} |")
    return "\n".join(lines)
