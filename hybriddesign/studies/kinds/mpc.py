"""Study kind ``mpc_vs_pid``: energy-management MPC against the bus PID, rules and the DP optimum.

Five controllers drive the same full passive plant (:mod:`hybriddesign.sim.harness`)
through the same missions (tabled, or flown: :func:`.flown.flown_mission`): ``pid`` (the thesis' load following, the damping-optimum
bus PID through the throttle, sec. 5.3), ``rules`` (the SoC-scheduled power follower),
``mpc_nl`` (SQP NMPC, QPs by OSQP), ``mpc_qp`` (LTV-MPC, one OSQP QP per sample) and ``dp``
(the DP plan over the whole mission, tracked). The energy managers run at 1 s over the
damping-optimum bus PID (``bus_layer = "pid"``): each sample sets the PID's bus-voltage
reference to the voltage that holds the planned battery share (the rules' battery-current
loop moves that reference instead of the throttle). With ``"direct"`` they
write the throttle (from the quasi-static table) and hold it for the whole second: on
the passive unit, whose battery cannot take charge (blocking diode), every load drop
then over-speeds the engine and lifts the bus above its band until the next sample (60 V
spikes after each 2400 W pulse), which is why the PID layer is the default. MPC and DP
apply their share offset-free (``tracking_gain``: the set-point's bias learnt from the
measured battery current, which the rules read too) and the MPC values the SoC left at its
horizon's end by its co-state to the mission's end (``costate``): without them the applied
share fell a tenth short of the plan and the MPC spent SoC valued at 0.3 kg where the rest of
the mission values it more, and the rules beat it on inspection and the flown mission. The fast
bus layer's own comparison on the load steps (``fast_mpc_*``, ``fast_pid_*`` keys) is
:func:`hybriddesign.studies.bus_layer.fast_layer_comparison`, called with ``fast_layer``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd
import pydantic

from hybriddesign.control import loops
from hybriddesign.control.laws import pid_controller
from hybriddesign.control.mpc import dp, units
from hybriddesign.control.mpc.ltv import LinearMPC
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel
from hybriddesign.control.mpc.nmpc import NonlinearMPC
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.rules import PowerFollower, Schedule
from hybriddesign.mission import segments as sg
from hybriddesign.models import battery as bat
from hybriddesign.powertrain import topologies
from hybriddesign.report.plots import new_figure
from hybriddesign.sim import harness
from hybriddesign.studies import bus_layer, common
from hybriddesign.studies.kinds import flown, mission as mk
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

HARDWARE = {"engine": "engine/zenoah-g320rc", "generator": "generator/maytech-mto6374-170",
            "rectifier": "rectifier/three-phase-schottky-bridge", "battery": "battery/lipo-12s-10000-25c",
            "bus": "bus/thesis-passive-48v", "airframe": "airframe/hexa-x-17in-10kg",
            "propulsor": "propulsor/tmotor-mn4014-400-p17x5.8"}
CONTROLLERS = ("pid", "rules", "mpc_nl", "mpc_qp", "dp")
Name = Literal[CONTROLLERS]
FORECASTING = ("mpc_nl", "mpc_qp", "dp")  # the controllers that plan on the load forecast
MAIN = "pulsed"
VARIANTS = {"battery_r_plus20": ("battery", "resistance_points", 1.2),
            "battery_r_minus20": ("battery", "resistance_points", 0.8),
            "torque_minus10": ("engine", "indicated_torque_scale", 0.9)}


class Options(pydantic.BaseModel):
    """Options of ``mpc_vs_pid``."""

    model_config = pydantic.ConfigDict(extra="forbid")

    missions: list[str] = pydantic.Field(["pulsed", "inspection", "mixed"], description="tabled load profiles")
    flown: list[str] = pydantic.Field([], description="missions of hybriddesign/data/missions flown by the 6-DOF model")
    flown_duration_s: float = pydantic.Field(1200.0, gt=0, description="a flown mission's hovers stretched to this length")
    optimised: list[str] = pydantic.Field(
        [], description="missions of hybriddesign/data/missions optimised with the power split (the mission kind's OCP), "
                        "flown by the 6-DOF model beside the same waypoints at constant speed")
    trajectory: dict = pydantic.Field({}, description="options of the optimised missions' OCP (the mission kind's)")
    conversion_efficiency: float = pydantic.Field(0.75, gt=0, le=1, description="shaft to bus, for the flight's fuel")
    duration_s: float | None = pydantic.Field(None, gt=10, description="cut every mission to this length (tests)")
    controllers: list[Name] = pydantic.Field(list(CONTROLLERS), min_length=1)
    horizon: int = pydantic.Field(50, ge=2, le=400, description="MPC horizon [steps]")
    sample_s: float = pydantic.Field(1.0, ge=0.5, le=10, description="energy-manager step and prediction step")
    soc0: float = pydantic.Field(0.9, gt=0.2, le=1.0, description="SoC at take-off")
    soc_value_kg: float = pydantic.Field(0.3, gt=0, description="fuel worth one unit of SoC (equivalent fuel)")
    soc_min: float = pydantic.Field(0.2, ge=0, lt=1, description="SoC floor before the landing reserve")
    bus_min_v: float = pydantic.Field(44.0, gt=20, description="lower edge of the bus band")
    bus_max_v: float = pydantic.Field(52.0, gt=20, description="upper edge of the bus band")
    rules_period_s: float = pydantic.Field(0.1, ge=0.01, le=10, description="sample time of the power follower")
    pid_reference_v: float = pydantic.Field(48.0, gt=20, lt=63, description="bus PID reference (sec. 5.3: 48 V)")
    share_points: int = pydantic.Field(10, ge=5, le=40, description="battery-share points of the quasi-static table")
    load_points: int = pydantic.Field(9, ge=4, le=40)
    soc_points: int = pydantic.Field(4, ge=4, le=20)
    dp_soc_points: int = pydantic.Field(61, ge=5, le=1001)
    robustness: list[Name] = pydantic.Field(["pid", "mpc_qp"], description="controllers re-run off-model on the main mission")
    forecast_error: float = pydantic.Field(0.1, ge=-0.5, le=0.5, description="relative load forecast error of a robustness run")
    jit: bool = pydantic.Field(True, description="compile the MPC's model sensitivities (C compiler)")
    fast_layer: dict | None = pydantic.Field(
        {}, description="options of the fast bus layer's own comparison (studies.bus_layer); null skips it")
    bus_layer: Literal["pid", "direct"] = pydantic.Field(
        "pid", description="energy managers set the bus PID's reference (pid) or write the throttle (direct)")
    tracking_gain: float = pydantic.Field(
        0.5, ge=0, le=1, description="MPC and DP apply their share offset-free from the battery current (0: open loop)")
    costate: bool = pydantic.Field(
        True, description="MPC values the SoC at its horizon's end by the co-state to the mission's end (else soc_value_kg)")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "Options":
        unknown = [m for m in self.missions if not (harness.PROFILES / f"{m}.toml").is_file()]
        if unknown:
            raise ValueError(f"missions {unknown}: no such load profile in hybriddesign/data/load_profiles")
        for field in ("flown", "optimised"):
            unknown = [m for m in getattr(self, field) if not (sg.MISSIONS / f"{m}.toml").is_file()]
            if unknown:
                raise ValueError(f"{field} {unknown}: no such mission in hybriddesign/data/missions")
        if "mission" in self.trajectory:
            raise ValueError("trajectory.mission: expected none, the missions are named by optimised")
        self.trajectory_options("")
        if not self.missions + self.flown + self.optimised:
            raise ValueError("missions = [], flown = [] and optimised = []: expected at least one mission")
        if self.bus_min_v >= self.bus_max_v:
            raise ValueError(f"bus_min_v = {self.bus_min_v} V, expected below bus_max_v = {self.bus_max_v} V")
        return self

    def trajectory_options(self, mission: str) -> mk.MissionOptions:
        """The OCP options of the optimised ``mission``: ``trajectory`` over this study's SoC and efficiency."""
        return mk.MissionOptions(**{"soc0": self.soc0, "conversion_efficiency": self.conversion_efficiency,
                                    **self.trajectory, "mission": mission})


def objective_of(hardware, opt) -> Objective:
    """The energy managers' objective from the options' SoC value, bus band and SoC floor (either kind's)."""
    return Objective(soc_value=opt.soc_value_kg, bus_min=opt.bus_min_v, bus_max=opt.bus_max_v, soc_min=opt.soc_min,
                     battery_current_max=bat.max_current(hardware["battery"]),
                     generator_current_max=hardware["generator"].rated_current)


def _topology(hardware) -> topologies.Topology:
    return topologies.passive(*(hardware[r] for r in ("engine", "generator", "rectifier", "battery", "bus")))


def bus_pid(hardware, start, reference, measurement: str = "bus_voltage"):
    """The thesis' bus loop (sec. 5.3): damping-optimum PID (numeric design, ratios 0.5) at 10 ms on the
    throttle, its reference a number or the energy manager's ``bus_reference``; ``measurement`` the voltage
    of ``hardware["bus"]`` it holds (the semi-active unit's rectifier side: ``input_voltage``)."""
    period = 0.01
    process = loops.bus_process(hardware, start, loops.bus_loop_lags(period, 0.0, "numeric_pid"))
    gains = loops.bus_gains(loops.bus_voltage_design(process, "numeric_pid", 0.5), period)
    return pid_controller("bus_voltage_pid", gains, period, measurement, "throttle_cmd", reference,
                          integral=start.inputs["throttle_cmd"])


def _laws(name: str, hardware, model, objective, opt: Options, mission, start, error: float = 0.0):
    """The controller ``name`` as laws, and the host law whose step time is reported."""
    forecast, output = mission.forecast(error), "bus_reference" if opt.bus_layer == "pid" else "throttle_cmd"
    if name == "pid":
        return [bus_pid(hardware, start, opt.pid_reference_v)], None
    if name == "rules":  # over the bus PID: its battery-current loop moves the bus reference, 0.05 V per A
        law = (PowerFollower(Schedule(soc_low=opt.soc_min + 0.1), opt.rules_period_s, opt.pid_reference_v, gain=0.05,
                             limits=(objective.bus_min, objective.bus_max), output=output) if opt.bus_layer == "pid"
               else PowerFollower(Schedule(soc_low=opt.soc_min + 0.1), opt.rules_period_s, start.inputs["throttle_cmd"],
                                  throttle_min=objective.throttle_min))
        return ([bus_pid(hardware, start, output)] if opt.bus_layer == "pid" else []) + [law.law(name)], name
    law = energy_manager(name, model, objective, opt, mission, forecast, output)
    return ([bus_pid(hardware, start, output)] if opt.bus_layer == "pid" else []) + [law], name


def energy_manager(name: str, model, objective, opt, mission, forecast, output: str):
    """The host law of ``name`` (``mpc_qp``, ``mpc_nl`` or ``dp``) on ``model`` writing ``output``; ``opt`` gives
    ``horizon``, ``tracking_gain``, ``costate`` and what :func:`dp_problem` reads (either kind's options)."""
    applied = {"output": output, "tracking_gain": opt.tracking_gain}
    end = mission.duration if opt.costate else None
    if name == "mpc_qp":
        return LinearMPC(model, objective, opt.horizon, forecast, end=end, **applied).law(name)
    if name == "mpc_nl":
        return NonlinearMPC(model, objective, opt.horizon, forecast, end=end, **applied).law(name)
    return dp.DPPolicy(dp.solve(*dp_problem(model, objective, opt, forecast, mission)), model, objective,
                       **applied).law(name)


def dp_problem(model, objective, opt: Options, forecast, mission) -> tuple:
    """The arguments of :func:`dp.solve` for ``mission`` at the energy manager's step."""
    t = np.arange(int(mission.duration / opt.sample_s) + 1) * opt.sample_s
    load, height = forecast(t)
    return (model, objective, load[:-1], objective.soc_floor(height[1:], model.energy), opt.soc0,
            np.linspace(0.1, 1.0, opt.dp_soc_points), np.linspace(*model.grid.share[[0, -1]], 19))


def _limits(hardware, objective: Objective) -> dict:
    return {"bus_voltage": (objective.bus_min, objective.bus_max),
            "battery_current": (-np.inf, objective.battery_current_max),
            "generator_current": (-np.inf, objective.generator_current_max),
            "speed_rpm": (0.0, objective.speed_max * 30 / np.pi), "throttle": (0.0, 1.0)}


def _run(name, hardware, opt, model, objective, mission, topo, error=0.0):
    """One controller through one mission on the full plant ``topo`` (the study's hardware or off it)."""
    start = loops.held_point(topo, opt.pid_reference_v, {"load_power": mission.held_load}, opt.soc0)
    laws, timed = _laws(name, hardware, model, objective, opt, mission, start, error)
    run = harness.fly(topo.plant, start.states, laws, mission,
                      {**start.inputs, **({"bus_reference": opt.pid_reference_v} if len(laws) > 1 else {})})
    floor = lambda t: objective.soc_floor(mission.altitude(t), model.energy)  # noqa: E731
    return run, harness.score(run, mission, timed, opt.soc_value_kg, opt.soc0, hardware["bus"].nominal_voltage,
                              _limits(hardware, objective), floor)


@register("mpc_vs_pid", options=Options, hardware=HARDWARE)
def mpc_vs_pid(study: Study, ctx: RunContext) -> StudyResult:
    """Energy-management MPC (NMPC, LTV-QP) against the bus PID, rules and DP on three 20-min missions."""
    opt, hardware = study.options, study.hardware
    objective = objective_of(hardware, opt)
    topo = _topology(hardware)
    with ctx.stage("quasi-static table"):
        grid = Grid(np.linspace(0.0, 0.9, opt.share_points), np.linspace(300.0, 2700.0, opt.load_points),
                    np.linspace(0.1, 1.0, opt.soc_points))
        model = QuasiStaticModel.build(units.passive(topo, hardware), hardware, grid, opt.sample_s, opt.jit)
    missions = {m: harness.load_mission(m) for m in opt.missions}
    with ctx.stage("6-DOF flights"):
        missions.update({f"flown_{m}": flown.flown_mission(hardware, m, opt.flown_duration_s, opt.conversion_efficiency)
                         for m in opt.flown})
    flights = {}
    for m in opt.optimised:
        optimised, figures = flown.optimised_missions(hardware, opt, m, ctx)
        missions.update(optimised)
        flights.update(figures)
    if not missions:
        raise RuntimeError(f"no mission to fly: every trajectory OCP failed ({flights})")
    if opt.duration_s:
        missions = {m: v.shortened(min(opt.duration_s, v.duration)) for m, v in missions.items()}
    rows, runs = [], {}
    ctx.record_solver("simulate", method="backward_euler", step_s=0.01, newton_iterations=8)
    with ctx.stage("missions"):
        for (m, mission), name in ctx.progress(_pairs(missions, opt), description="runs"):
            run, figures = _run(name, hardware, opt, model, objective, mission, topo)
            runs[m, name] = run
            rows.append({"mission": m, "controller": name, "case": "nominal", **figures})
    with ctx.stage("robustness"):
        rows += _robustness(hardware, opt, model, objective, missions, topo)
    table = pd.DataFrame(rows)
    main = MAIN if MAIN in missions else next(iter(missions))
    _, grid_error = dp.grid_error(*dp_problem(model, objective, opt, missions[main].forecast(), missions[main]))
    metrics = {**_metrics(table), **flights, **_savings(table, opt), "dp_grid_error_g": 1e3 * grid_error,
               **{f"model_fit_error_{k}": v for k, v in model.fit_error.items()}}
    figures = _figures(runs, missions, hardware, opt)
    if opt.fast_layer is not None:
        with ctx.stage("fast bus layer"):
            fast, fast_figures = bus_layer.fast_layer_comparison(opt.fast_layer)
        metrics.update(fast)
        figures.update(dict(fast_figures))
    notes = [_note(table, opt, 1e3 * grid_error)] + ([_optimised_note(metrics, opt)] if opt.optimised else [])
    return StudyResult(metrics=metrics, tables={"comparison": table}, figures=figures, notes=notes)


def _pairs(missions, opt):
    return [((m, v), c) for m, v in missions.items() for c in opt.controllers]


def _robustness(hardware, opt, model, objective, missions, topo) -> list[dict]:
    """The main mission (or the first) with the plant off the controllers' model, and a forecast error."""
    m = MAIN if MAIN in missions else next(iter(missions))
    plants = off_model(hardware, _topology) if opt.robustness else {}
    return [{"mission": m, "controller": name, "case": case,
             **_run(name, hardware, opt, model, objective, missions[m], plant, error)[1]}
            for name, case, plant, error in robustness_runs(opt.robustness, plants, topo, opt.forecast_error)]


def off_model(hardware, topology) -> dict:
    """``topology(hardware)`` with each of :data:`VARIANTS`' parameters scaled: the plants off the controllers'
    model (either kind's), by case."""
    return {case: topology(common.scaled(hardware, role, field, factor))
            for case, (role, field, factor) in VARIANTS.items()}


def robustness_runs(names, plants: dict, nominal, forecast_error: float):
    """(controller, case, plant, forecast error) of each robustness run of the controllers ``names``: every plant
    of ``plants`` (:func:`off_model`), then, for a controller that plans on the load forecast (:data:`FORECASTING`),
    the ``nominal`` plant with the forecast's load off by ``forecast_error``."""
    for name in names:
        yield from ((name, case, plant, 0.0) for case, plant in plants.items())
        if name in FORECASTING:
            yield name, f"forecast_{forecast_error:+.0%}", nominal, forecast_error


KEYS = ("fuel_g", "final_soc", "equiv_fuel_g", "bus_rms_error_v", "worst_dip_v", "violation_s", "step_median_ms",
        "step_p99_ms")


def _metrics(table: pd.DataFrame) -> dict:
    out = {}
    for row in table.to_dict("records"):
        if row["case"] == "nominal":
            prefix = "" if row["mission"] == MAIN else f"{row['mission']}_"
        else:
            prefix = f"robust_{row['case']}_"
        for k in KEYS:
            out[f"{prefix}{row['controller']}_{k}"] = float(row[k])
    return out


def _savings(table: pd.DataFrame, opt: Options) -> dict:
    """``optimised_<m>_<c>_equiv_fuel_saving_pct``: the SoC-corrected fuel the optimised flight of ``m`` saves
    under controller ``c`` against the constant-speed flight of the same waypoints."""
    nominal = table[table["case"] == "nominal"].set_index(["mission", "controller"])["equiv_fuel_g"]
    return {f"optimised_{m}_{c}_equiv_fuel_saving_pct": 100.0 * (1.0 - nominal[f"optimised_{m}", c]
                                                                 / nominal[f"constant_speed_{m}", c])
            for m in opt.optimised for c in opt.controllers if (f"optimised_{m}", c) in nominal.index}


def _optimised_note(m: dict, opt: Options) -> str:
    lines = ["Optimised missions: trajectory and power split optimised (the mission kind's OCP, options "
             f"{opt.trajectory or 'default'}) on the mission as filed, then flown by the 6-DOF model with its hovers "
             "slowed in time to the stretched length; the constant-speed flight of the same waypoints is flown by "
             "the same vehicle and cascade with the same hovers. The flights' bus loads then go through every "
             "energy manager above (the OCP's own power split is not used).", "",
             "| mission | OCP | OCP fuel g (hovers as filed) | flight | duration s | tracking error m | 6-DOF fuel g |",
             "|---|---|---|---|---|---|---|"]
    for name in opt.optimised:
        head = f"| {name} | {m[f'optimised_{name}_solver_status']} | {m[f'optimised_{name}_ocp_fuel_g']:.1f} |"
        for k in ("optimised", "constant_speed"):
            if f"{k}_{name}_duration_s" in m:
                lines.append(f"{head} {k.replace('_', ' ')} | {m[f'{k}_{name}_duration_s']:.0f} | "
                             f"{m[f'{k}_{name}_tracking_error_max_m']:.2f} | {m[f'{k}_{name}_flight_fuel_g']:.1f} |")
    for name in opt.optimised:
        savings = [f"{c} {m[key]:+.1f} %" for c in opt.controllers
                   if (key := f"optimised_{name}_{c}_equiv_fuel_saving_pct") in m]
        lines += ["", f"Mission {name}: SoC-corrected fuel saved by the optimised flight against the constant-speed "
                      f"one, per energy manager: {', '.join(savings) or 'none (the OCP failed)'}."]
    return "\n".join(lines)


def _figures(runs, missions, hardware, opt) -> dict:
    figures = {}
    for name in opt.optimised:
        if f"optimised_{name}" in missions:
            fig, ax = new_figure(f"Bus load of mission {name}: optimised and constant-speed flights", "time [s]",
                                 "bus power [W]")
            for k in ("constant_speed", "optimised"):
                mission = missions[f"{k}_{name}"]
                ax.plot(mission.time, mission.power, lw=0.6, label=k.replace("_", " "))
            ax.legend()
            figures[f"load_{name}"] = fig
    for m in missions:
        figures[f"time_series_{m}"] = time_series(
            f"Mission {m}: controllers on the full passive plant", {name: runs[m, name] for name in opt.controllers},
            (("bus_voltage", "bus voltage [V]"), ("speed_rpm", "engine speed [rpm]")), every=50)
    figures["bsfc_operating_points"] = _bsfc_figure(runs, hardware, opt, MAIN if MAIN in missions else m)
    fig, ax = new_figure("Energy-manager step times", "wall time per call [ms]", "calls")
    for name in opt.controllers:
        calls = runs[MAIN if MAIN in missions else m, name].diagnostics.get(name)
        if calls is not None and len(calls):
            ax.hist(1e3 * calls["call_s"].to_numpy(), bins=40, histtype="step", label=name)
    ax.set_xscale("log")
    ax.legend()
    figures["step_time_histograms"] = fig
    return figures


def time_series(title: str, runs: dict, panels: tuple, every: int):
    """Each run's ``panels`` ((column, axis label) pairs), SoC and fuel burnt over time, every ``every``-th sample."""
    fig, axes = new_figure(title, "time [s]", nrows=len(panels) + 2, sharex=True, size_in=(8, 9))
    labels = [label for _, label in panels] + ["SoC", "fuel [g]"]
    for name, run in runs.items():
        f = run.frame
        values = [f[column] for column, _ in panels] + [f["soc"], pd.Series(1e3 * harness.burnt(f), f.index)]
        for ax, y in zip(axes, values):
            ax.plot(y.index[::every], y.to_numpy()[::every], lw=0.8, label=name)
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
    axes[0].legend(ncol=5, fontsize=7)
    return fig


def _bsfc_figure(runs, hardware, opt, mission):
    from hybriddesign.models import engine as eng

    e = hardware["engine"]
    speed, throttle = np.meshgrid(np.linspace(7000, 14000, 60) * np.pi / 30, np.linspace(0.1, 1.0, 50))
    bsfc = np.asarray(eng.bsfc(e, throttle, speed), dtype=float) * 3.6e9  # kg/J -> g/kWh
    fig, ax = new_figure(f"Engine operating points on the BSFC map (mission {mission})", "speed [rpm]", "throttle")
    levels = np.nanpercentile(bsfc[np.isfinite(bsfc) & (bsfc > 0)], [2, 10, 25, 50, 75])
    contour = ax.contour(speed * 30 / np.pi, throttle, bsfc, levels=np.unique(levels), colors="0.6", linewidths=0.7)
    ax.clabel(contour, fmt="%.0f g/kWh", fontsize=6)
    for name in opt.controllers:
        f = runs[mission, name].frame.iloc[::100]
        ax.plot(f["speed_rpm"], f["throttle"], ".", ms=2, label=name)
    ax.legend(fontsize=7)
    return fig


def _applied(opt: Options) -> str:
    if opt.tracking_gain == 0:
        return "open loop (the quasi-static model's set-point as is)"
    return f"offset-free (the set-point's bias learnt from the measured battery current, gain {opt.tracking_gain:g})"


def _note(table: pd.DataFrame, opt: Options, grid_error_g: float) -> str:
    lines = ["Energy management on the full passive plant (10 ms backward Euler; a run that ends early names its event and its figures cover the part flown). Figures per mission and controller "
             f"(equivalent fuel values the SoC spent at {opt.soc_value_kg:g} kg per unit SoC; MPC horizon "
             f"{opt.horizon} steps of {opt.sample_s:g} s; bus layer: {opt.bus_layer}; the pid row's step time "
             f"is the compiled loop's per 10 ms step; DP grid error {grid_error_g:.3f} g on the main mission).",
             "", f"MPC and DP apply their planned battery share {_applied(opt)}; the MPC values the SoC left at its "
             "horizon's end " + ("by its co-state to the mission's end (soc value plus the remaining time times the "
                                 "fuel flow's SoC sensitivity over the plan)." if opt.costate else
                                 f"at {opt.soc_value_kg:g} kg per unit SoC, as at the mission's end.") +
             " These two closed the MPC's gap to the rules (studies/mpc_vs_pid.toml gives the measured decomposition).",
             "", "| mission | case | controller | fuel g | final SoC | equiv. fuel g | vs pid | bus RMS err V | "
             "worst dip V | violation s | first violation | event | step median ms | step p99 ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    pid = {(r["mission"], r["case"]): r["equiv_fuel_g"] for r in table.to_dict("records") if r["controller"] == "pid"}
    for r in table.to_dict("records"):
        ref = pid.get((r["mission"], r["case"]), pid.get((r["mission"], "nominal")))
        lines.append(f"| {r['mission']} | {r['case']} | {r['controller']} | {r['fuel_g']:.1f} | {r['final_soc']:.3f} | "
                     f"{r['equiv_fuel_g']:.1f} | {100 * (r['equiv_fuel_g'] / ref - 1):+.2f} % | "
                     f"{r['bus_rms_error_v']:.2f} | {r['worst_dip_v']:.2f} | {r['violation_s']:.1f} | "
                     f"{r['first_violation'] or '-'} | {r['event'] or '-'} | {r['step_median_ms']:.3f} | "
                     f"{r['step_p99_ms']:.3f} |")
    return "\n".join(lines)
