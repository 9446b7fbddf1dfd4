"""Study kind ``mpc_semi_active``: the semi-active power unit through a flown mission, by the thesis' loops and the rules.

The full semi-active plant (``topologies.semi_active``, fig. 3.50, 5.2: the engine-generator and
bridge on the rectifier capacitor, four buck converters as closed-loop lags (eq. 4.8) behind
blocking diodes, the 6S battery behind its diode on the 24 V bus) with the load-sharing rig's
bus-voltage sensor, flies a mission of ``hybriddesign/data/missions`` flown by the 6-DOF model
(:func:`.mpc.flown_mission`, hovers stretched) through :mod:`hybriddesign.sim.harness`, scored
as the passive unit's energy managers are. Controllers:

- ``pid``: the thesis' loops: the rectifier-side voltage PID on the throttle (the sec. 5.3
  design on that side's process, 10 ms) and the centralised load-sharing PI (eq. 5.17-5.21)
  holding the bus at ``reference_v``; the battery carries load only below its diode onset;
- ``rules``: the SoC-scheduled power follower (:mod:`hybriddesign.control.rules`) over the
  sharing PI: it moves the PI's bus reference within the bus band so that the battery carries
  its scheduled share of the load current (the converters' current share).

The run starts at the steady state of the mission's median load (its hover) with the bus at
``start_bus_v`` and the battery idle (the take-off's first samples have no steady state so). The simulation step is the sharing
PI's sample time (the rig's); the speed of each run (``c_realtime_x``) is reported beside it.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd
import pydantic

from hybriddesign.control import loops
from hybriddesign.control.rules import PowerFollower, Schedule
from hybriddesign.mission import segments as sg
from hybriddesign.models import battery as bat
from hybriddesign.powertrain import rigs, topologies
from hybriddesign.sim import harness
from hybriddesign.studies.kinds import mpc
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

HARDWARE = {"engine": "engine/zenoah-g320rc", "generator": "generator/maytech-mto6374-170",
            "rectifier": "rectifier/three-phase-schottky-bridge", "converter": "dcdc/ap-d5830a",
            "battery": "battery/tattu-6s-10000-25c", "bus_in": "bus/thesis-passive-48v",
            "bus_dc": "bus/thesis-semiactive-24v", "rig": "load_sharing/thesis-fig-5-10",
            "airframe": "airframe/hexa-x-17in-10kg", "propulsor": "propulsor/tmotor-mn4014-400-p17x5.8"}
CONTROLLERS = ("pid", "rules")
CONVERTERS = 4
KEYS = ("fuel_g", "final_soc", "equiv_fuel_g", "bus_rms_error_v", "violation_s", "completed", "realtime_x")


class Options(pydantic.BaseModel):
    """Options of ``mpc_semi_active``."""

    model_config = pydantic.ConfigDict(extra="forbid")

    flown: str = pydantic.Field("inspection", description="mission of hybriddesign/data/missions flown by the 6-DOF model")
    flown_duration_s: float = pydantic.Field(1200.0, gt=0, description="the mission's hovers stretched to this length")
    conversion_efficiency: float = pydantic.Field(0.75, gt=0, le=1, description="shaft to bus, for the flight's fuel")
    duration_s: float | None = pydantic.Field(None, gt=1, description="cut the mission to this length (tests)")
    controllers: list[Literal[CONTROLLERS]] = pydantic.Field(list(CONTROLLERS), min_length=1)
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

    @pydantic.model_validator(mode="after")
    def _check(self) -> "Options":
        if not (sg.MISSIONS / f"{self.flown}.toml").is_file():
            raise ValueError(f"flown = {self.flown!r}: no such mission in hybriddesign/data/missions")
        if not self.bus_min_v < self.reference_v < self.bus_max_v:
            raise ValueError(f"reference_v = {self.reference_v} V: expected inside the bus band "
                             f"({self.bus_min_v}, {self.bus_max_v}) V")
        return self


def held(topo: topologies.Topology, refs: dict, load_power: float, opt: Options, points: int = 8):
    """The steady state at ``load_power`` [W], the rectifier side at ``input_reference_v`` by the throttle: reached
    by continuation from a constant-current load (from the default guess the P/v load falls to v_dc -> inf)."""
    solve = lambda load, guess=None: topo.steady_state(  # noqa: E731
        {"throttle_cmd": 0.3, **refs}, {"load_current": 0.0, "load_power": 0.0, **load}, soc=opt.soc0,
        targets={"input_voltage": opt.input_reference_v}, solve_for=["throttle_cmd"], guess=guess)
    point = solve({"load_current": 15.0})
    for p in np.linspace(15.0 * opt.start_bus_v, load_power, points):
        point = solve({"load_power": float(p)}, point.states)
    return point


def _laws(name: str, hardware, opt: Options, start, ref0: float):
    """The controller ``name`` as laws and the host law whose step time is reported."""
    throttle = mpc.bus_pid({**hardware, "bus": hardware["bus_in"]}, start, opt.input_reference_v, "input_voltage")
    design = loops.load_sharing_design(hardware["converter"], hardware["bus_dc"], hardware["rig"], CONVERTERS,
                                       (0.5, 0.5))
    reference = opt.reference_v if name == "pid" else "sharing_reference"
    laws = [throttle, loops.load_sharing_controller(design, hardware["rig"], CONVERTERS, reference, ref0)]
    if name == "pid":
        return laws, None
    follower = PowerFollower(Schedule(soc_low=opt.soc_min + 0.1), opt.rules_period_s, opt.reference_v,
                             gain=opt.rules_gain_v_per_a,
                             limits=(opt.bus_min_v, opt.bus_max_v), output="sharing_reference")
    return laws + [follower.law(name)], name


def _run(name: str, hardware, opt: Options, topo, plant, mission: harness.Mission):
    conv, bus = hardware["converter"], hardware["bus_dc"]
    load = float(np.median(mission.power))
    ref0 = rigs.converter_reference(conv, bus, opt.start_bus_v, load / opt.start_bus_v / CONVERTERS)
    start = held(topo, {f"converter_ref_{k}": ref0 for k in range(1, CONVERTERS + 1)}, load, opt)
    laws, timed = _laws(name, hardware, opt, start, ref0)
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


@register("mpc_semi_active", options=Options, hardware=HARDWARE)
def mpc_semi_active(study: Study, ctx: RunContext) -> StudyResult:
    """The semi-active unit through a flown mission under the thesis' loops and the rule-based power follower."""
    opt, hardware = study.options, study.hardware
    topo = topologies.semi_active(*(hardware[r] for r in ("engine", "generator", "rectifier", "converter", "battery",
                                                            "bus_in", "bus_dc")), n_converters=CONVERTERS)
    plant = rigs.with_sensor_lags(topo.plant, {"bus_voltage": hardware["rig"].sensor_lag})
    with ctx.stage("6-DOF flight"):
        mission = mpc.flown_mission(hardware, opt.flown, opt.flown_duration_s, opt.conversion_efficiency)
    if opt.duration_s:
        mission = mission.shortened(min(opt.duration_s, mission.duration))
    ctx.record_solver("simulate", method="backward_euler", step_s=hardware["rig"].sample_time, newton_iterations=8)
    rows, runs = [], {}
    with ctx.stage("missions"):
        for name in ctx.progress(opt.controllers, description="runs"):
            runs[name], figures = _run(name, hardware, opt, topo, plant, mission)
            rows.append({"mission": mission.name, "controller": name, **figures})
    table = pd.DataFrame(rows)
    metrics = {f"{r['mission']}_{r['controller']}_{k}": float(r[k]) for r in table.to_dict("records") for k in KEYS}
    figure = mpc.time_series(f"Mission {mission.name} on the semi-active unit", runs,
                             (("bus_voltage", "bus voltage [V]"), ("input_voltage", "rectifier-side voltage [V]")),
                             every=100)
    return StudyResult(metrics=metrics, tables={"comparison": table}, figures={"time_series": figure},
                       notes=[_note(table, hardware, opt)])


def _note(table: pd.DataFrame, hardware, opt: Options) -> str:
    step = 1e3 * hardware["rig"].sample_time
    lines = [f"The semi-active unit ({CONVERTERS} converters, {opt.reference_v:g} V bus) on the full plant, backward "
             f"Euler at {step:g} ms (the sharing PI's sample time). A run that ends early names its event and its "
             "figures cover the part flown; speed is simulated time over the compiled loop's wall time (the "
             "machine's load shifts it).", "",
             "| controller | fuel g | final SoC | equiv. fuel g | bus RMS err V | violation s | first violation | "
             "event | simulated s | run s | x real time |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table.to_dict("records"):
        lines.append(f"| {r['controller']} | {r['fuel_g']:.1f} | {r['final_soc']:.3f} | {r['equiv_fuel_g']:.1f} | "
                     f"{r['bus_rms_error_v']:.2f} | {r['violation_s']:.1f} | {r['first_violation'] or '-'} | "
                     f"{r['event'] or '-'} | {r['simulated_s']:.0f} | {r['run_s']:.1f} | {r['realtime_x']:.0f} |")
    return "\n".join(lines)
