"""Study kinds ``mission`` (trajectory optimisation with the power unit, flown by the 6-DOF model) and
``flight_step_responses`` (the sec. 5.5 cascade on quad X, hexa and octo)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pandas as pd
import pydantic
from matplotlib.figure import Figure

from hybriddesign.control import flight as fc
from hybriddesign.control.lti import step_metrics, step_response
from hybriddesign.mission import cruise
from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission import trajectory as tr
from hybriddesign.models import airframe as af
from hybriddesign.models import atmosphere
from hybriddesign.models import battery as bt
from hybriddesign.models import propulsor as pr
from hybriddesign.sim import profiles
from hybriddesign.sizing.evaluate import SizingOptions
from hybriddesign.studies.kinds import passive
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

# The power unit is the thesis' passive one (engine, generator, bridge, 12S pack on the 48 V bus), shared
# by the trajectory OCP (generator rating, battery SoC) and the power-train check.
HARDWARE = {"airframe": "airframe/hexa-x-17in-10kg", "propulsor": "propulsor/tmotor-mn4014-400-p17x5.8",
            **passive.HARDWARE}


class MissionOptions(pydantic.BaseModel):
    """Options of ``mission``: the mission file, the objective weights, the OCP settings and limits."""

    model_config = pydantic.ConfigDict(extra="forbid")

    mission: str = "inspection"
    model: Literal[tr.MODELS] = pydantic.Field("point_mass", description="flight model of the OCP")
    objective: dict[Literal["fuel", "energy", "time"], pydantic.confloat(ge=0)] = {"fuel": 1.0}
    nodes: int = pydantic.Field(100, ge=10, le=2000, description="collocation intervals over the moving legs")
    rotor_count: Literal[4, 6, 8] = 6
    soc0: float = pydantic.Field(0.8, gt=0, lt=1)
    soc_final: float | None = pydantic.Field(None, ge=0, le=1, description="SoC at the end at least; None: soc0")
    soc_window: tuple[float, float] = (0.2, 0.95)
    max_speed_m_s: float = pydantic.Field(20.0, gt=0)
    max_climb_m_s: float = pydantic.Field(3.0, gt=0)
    max_tilt_deg: float = pydantic.Field(30.0, gt=0, lt=80)
    thrust_to_weight: float = pydantic.Field(2.0, gt=1)
    battery_power_w: float = pydantic.Field(2000.0, gt=0)
    charge_power_w: float = pydantic.Field(500.0, ge=0)
    conversion_efficiency: float = pydantic.Field(0.75, gt=0, le=1, description="generator + rectifier, shaft to bus")
    step_s: float = pydantic.Field(0.005, gt=0, le=0.01, description="6-DOF integration step")
    controller_tilt_margin_deg: float = pydantic.Field(
        15.0, ge=0, description="tilt authority of the flight cascade above the planned max_tilt_deg, to correct errors")
    degree: int = pydantic.Field(3, ge=1, le=5, description="Radau collocation degree of the OCP")
    bus_reference_v: float = pydantic.Field(50.0, gt=42, lt=63, description="bus-voltage reference of the thesis PID")
    load_window_s: float = pydantic.Field(0.1, gt=0, le=1, description="averaging window of the flown bus load")
    altitude_m: float = pydantic.Field(0.0, ge=0, le=11000, description="ISA altitude the mission flies at")
    temperature_offset_k: float = pydantic.Field(0.0, ge=-40, le=40, description="deviation from the ISA temperature")


def in_air(hardware: dict, altitude: float, temperature_offset: float) -> dict:
    """The hardware at ``altitude`` (m) and ISA + ``temperature_offset`` (K): the propulsor's constants at the air
    density (thrust and torque ~ rho), the engine lapsed (DIN 70020) at the ambient pressure."""
    return {**hardware, "engine": hardware["engine"].replace(**atmosphere.engine_air(altitude, temperature_offset)),
            "propulsor": pr.at_density(hardware["propulsor"], atmosphere.air_density(altitude, temperature_offset))}


def generator_limit(hardware: dict, conversion_efficiency: float) -> float:
    """The power unit's continuous bus power, W: the generator's rating or, if lower, the engine's lapsed power
    at the sizing's continuous fraction through ``conversion_efficiency`` (the sizing's engine_power rule)."""
    e = hardware["engine"]
    engine = SizingOptions().engine_continuous_fraction * conversion_efficiency * e.power_lapse * e.max_power
    return min(hardware["generator"].continuous_power, engine)


def vehicle(h: dict, rotor_count: int, efficiency: float) -> fl.Vehicle:
    frame = af.with_rotor_count(af.with_propulsor(h["airframe"], h["propulsor"]), rotor_count)
    return fl.Vehicle(frame, h["propulsor"], h["engine"], efficiency)


def optimum(hardware: dict, opt: MissionOptions, plan: sg.Mission, ctx: RunContext
            ) -> tuple[fl.Vehicle, tr.Trajectory, fc.FlightCascade]:
    """The vehicle, the optimal trajectory of ``plan`` under ``opt`` (``hardware`` already :func:`in_air`)
    and the flight cascade that flies it (its tilt authority ``controller_tilt_margin_deg`` above the plan's)."""
    v = vehicle(hardware, opt.rotor_count, opt.conversion_efficiency)
    limits = tr.Limits(opt.max_speed_m_s, opt.max_climb_m_s, math.radians(opt.max_tilt_deg), opt.thrust_to_weight,
                       generator_limit(hardware, opt.conversion_efficiency), opt.battery_power_w, opt.charge_power_w,
                       opt.soc_window, opt.soc_final)
    ctx.record_solver("ipopt", nodes=opt.nodes, collocation=f"radau degree {opt.degree}", model=opt.model,
                      objective=dict(opt.objective), **tr.SOLVER_OPTIONS)
    with ctx.stage("trajectory optimisation"):
        best = tr.optimise(v, hardware["battery"], plan, opt.objective, limits, opt.nodes, opt.soc0,
                           degree=opt.degree, model=opt.model)
    if best.shortfall:
        ctx.log(cannot_fly(opt, best))
    cascade = fc.design_cascade(v.airframe, v.rotor_lag, opt.step_s,
                                max_tilt=math.radians(opt.max_tilt_deg + opt.controller_tilt_margin_deg))
    return v, best, cascade


def cannot_fly(opt: MissionOptions, best: tr.Trajectory) -> str:
    """Why the power unit cannot fly the mission at the study's air (``""`` when it can)."""
    air = f"{opt.altitude_m:g} m ISA{opt.temperature_offset_k:+g} K"
    return f"cannot fly at {air}: {best.shortfall}" if best.shortfall else ""


@register("mission", options=MissionOptions, hardware=HARDWARE)
def mission(study: Study, ctx: RunContext) -> StudyResult:
    """Mission trajectory and power split optimised together, flown by the 6-DOF model, against constant speed."""
    opt: MissionOptions = study.options
    hardware = in_air(study.hardware, opt.altitude_m, opt.temperature_offset_k)
    plan = sg.load(opt.mission)
    v, best, cascade = optimum(hardware, opt, plan, ctx)
    with ctx.stage("6-DOF flights"):
        flown = sg.fly_references(v, tr.references(best, plan, opt.step_s), plan.wind, opt.step_s, cascade)
        baseline = sg.fly_mission(v, plan, cascade, opt.step_s)
    with ctx.stage("power-train runs"):
        try:
            runs = {name: powertrain_run(hardware, opt, f) for name, f in (("optimal", flown), ("baseline", baseline))}
        except RuntimeError as exc:  # no steady state at the mean load: recorded, the study's other results stand
            runs, failure = {}, {"powertrain_completed": 0, "powertrain_events": str(exc)}
    with ctx.stage("cruise-speed check"):
        cruise_speed, best_range, _ = cruise.cruise_speed_check(v, hardware["battery"])
    metrics = {
        "converged": int(best.success), "solver_status": best.status, "iterations": best.iterations,
        "solve_time_s": best.solve_s, "fuel_g": best.states["fuel"][-1] * 1e3,
        "energy_wh": best.states["energy"][-1] / 3600.0, "duration_s": float(best.time[-1]),
        "soc_final": best.states["soc"][-1], "worst_violation": best.worst_violation[1], "cannot_fly": cannot_fly(opt, best),
        "battery_energy_used_wh": (opt.soc0 - best.states["soc"][-1]) * bt.energy(hardware["battery"]) / 3600.0,
        "tracking_error_max_m": flown.tracking_error, "flown_fuel_g": flown.fuel * 1e3,
        "baseline_fuel_g": baseline.fuel * 1e3, "baseline_duration_s": float(baseline.series["time_s"][-1]),
        "baseline_tracking_error_max_m": baseline.tracking_error,
        "fuel_saving_vs_constant_speed_pct": 100.0 * (baseline.fuel - flown.fuel) / baseline.fuel,
        "cruise_speed_m_s": cruise_speed, "best_range_speed_m_s": best_range,
        "cruise_speed_error_pct": 100.0 * abs(cruise_speed - best_range) / best_range,
        **(powertrain_metrics(runs, opt.soc0) if runs else failure),
    }
    tables = {**_tables(best, flown), **({"powertrain": runs["optimal"].frame[::10].reset_index()} if runs else {})}
    return StudyResult(metrics=metrics, tables=tables,
                       figures={"trajectory": _figure(best, flown, baseline)}, notes=[_note(plan, best, opt, metrics)])


def powertrain_run(hardware, opt: MissionOptions, flown: sg.FlownMission):
    """The flown bus load through the passive power unit with the thesis' bus-voltage PID (load-following),
    from the steady state at the mean load."""
    load = flown.load_power(opt.load_window_s)
    loop = passive.LoopOptions(soc=opt.soc0, period_s=0.01, step_s=0.01, sensitivity=False, fit_to_thesis=False)
    design_load = {"load_current": 0.0, "load_conductance": 0.0, "load_power": float(np.mean(load["power_w"]))}
    try:
        topo, start, _, _, gains = passive.voltage_loop(hardware, loop, opt.bus_reference_v, design_load)
    except RuntimeError as exc:
        raise RuntimeError(f"the power unit has no steady state at the flown mean bus load {design_load['load_power']:.0f} W "
                           f"(engine power lapse {hardware['engine'].power_lapse:.3f}): {exc}") from None
    profile = {"load_current": 0.0, "load_conductance": 0.0, "load_power": profiles.mission_power(load)}
    return passive.run_loop(hardware, loop, topo, start, gains, opt.bus_reference_v, profile, float(load["time_s"][-1]))


def powertrain_metrics(runs: dict, soc0: float) -> dict:
    """Fuel, SoC and bus-voltage range of the power-train runs; the fuel saving when both completed."""
    fuel = {k: float(np.trapezoid(r.frame["fuel_mass_flow"], r.frame.index)) for k, r in runs.items()}
    f = runs["optimal"].frame
    saving = 100.0 * (fuel["baseline"] - fuel["optimal"]) / fuel["baseline"]
    return {"powertrain_completed": int(all(r.completed for r in runs.values())),
            "powertrain_events": "; ".join(e.message for r in runs.values() for e in r.events),
            "powertrain_fuel_g": fuel["optimal"] * 1e3, "powertrain_baseline_fuel_g": fuel["baseline"] * 1e3,
            "powertrain_fuel_saving_pct": saving if all(r.completed for r in runs.values()) else float("nan"),
            "powertrain_soc_used": soc0 - float(f["soc"].iloc[-1]),
            "powertrain_bus_voltage_min_v": float(f["bus_voltage"].min()),
            "powertrain_bus_voltage_max_v": float(f["bus_voltage"].max())}


def _tables(best: tr.Trajectory, flown: sg.FlownMission) -> dict[str, pd.DataFrame]:
    s = best.states
    trajectory = pd.DataFrame({"time_s": best.time, "x_m": s["x"], "y_m": s["y"], "z_m": s["z"],
                               "speed_m_s": np.sqrt(s["vx"] ** 2 + s["vy"] ** 2 + s["vz"] ** 2),
                               "bus_power_w": best.bus_power, "generator_power_w": best.inputs["generator_power"],
                               "battery_power_w": best.bus_power - best.inputs["generator_power"],
                               "fuel_g": s["fuel"] * 1e3, "soc": s["soc"]})
    every = max(1, int(0.1 / (flown.series["time_s"][1] - flown.series["time_s"][0]) + 0.5))
    rotors = [k for k in flown.series if k.startswith("rotor_")]
    profile = pd.DataFrame({k: flown.series[k][::every] for k in ("time_s", "x_m", "y_m", "z_m", "power_w", *rotors)})
    return {"trajectory": trajectory, "load_power": profile}


def _figure(best: tr.Trajectory, flown: sg.FlownMission, baseline: sg.FlownMission) -> Figure:
    fig = Figure(figsize=(12, 8), layout="constrained")
    path = fig.add_subplot(2, 2, 1, projection="3d")
    speed, power, energy = (fig.add_subplot(2, 2, k) for k in (2, 3, 4))
    s, f, b = best.states, flown.series, baseline.series
    path.plot(s["x"], s["y"], -s["z"], label="optimal (OCP)")
    path.plot(f["x_m"], f["y_m"], -f["z_m"], lw=0.8, label="flown (6-DOF)")
    path.plot(b["x_m"], b["y_m"], -b["z_m"], lw=0.8, ls="--", label="constant speed")
    half = 0.5 * max(np.ptp(s["x"]), np.ptp(s["y"]), 1.0)
    path.set(xlabel="north [m]", ylabel="east [m]", zlabel="altitude [m]",
             xlim=(np.mean(s["x"]) - half, np.mean(s["x"]) + half), ylim=(np.mean(s["y"]) - half, np.mean(s["y"]) + half))
    speed.plot(best.time, np.sqrt(s["vx"] ** 2 + s["vy"] ** 2 + s["vz"] ** 2), label="optimal")
    speed.plot(b["time_s"], np.sqrt(b["vx_m_s"] ** 2 + b["vy_m_s"] ** 2 + b["vz_m_s"] ** 2), lw=0.8, label="constant speed")
    speed.set(xlabel="t [s]", ylabel="speed [m/s]")
    power.plot(f["time_s"], f["power_w"], lw=0.5, color="0.6", label="bus, flown")
    power.step(best.time, best.bus_power, where="post", label="bus, optimal")
    power.step(best.time, best.inputs["generator_power"], where="post", label="generator")
    power.set(xlabel="t [s]", ylabel="power [W]")
    energy.plot(best.time, s["fuel"] * 1e3, label="fuel [g]")
    soc = energy.twinx()
    soc.plot(best.time, s["soc"], color="C3", label="SoC")
    energy.set(xlabel="t [s]", ylabel="fuel [g]")
    soc.set_ylabel("SoC")
    for ax in (path, speed, power, energy):
        ax.legend(fontsize=8)
    return fig


def _note(plan: sg.Mission, best: tr.Trajectory, opt: MissionOptions, m: dict) -> str:
    status = "converged" if best.success else f"did NOT converge ({best.status}; worst constraint {best.worst_violation})"
    if m["cannot_fly"]:
        status += f": the mission is beyond the power unit, {m['cannot_fly']} (the figures below are its last point)"
    air = (f" at {opt.altitude_m:g} m ISA{opt.temperature_offset_k:+g} K (density "
           f"{atmosphere.air_density(opt.altitude_m, opt.temperature_offset_k):.3f} kg/m^3, engine lapse "
           f"{atmosphere.power_lapse(opt.altitude_m, opt.temperature_offset_k):.3f})")
    return (
        f"Mission {plan.name!r}{air}: {plan.description}. The {opt.model.replace('_', '-')} OCP {status} in "
        f"{m['solve_time_s']:.2f} s "
        f"({m['iterations']} iterations): {m['duration_s']:.0f} s, {m['fuel_g']:.1f} g fuel, {m['energy_wh']:.1f} Wh at "
        f"the bus, final SoC {m['soc_final']:.3f} ({m['battery_energy_used_wh']:.1f} Wh from the battery; the "
        "constant-speed baseline is load-following, its SoC unchanged, and ignores the generator's continuous "
        "rating). Flown by the 6-DOF model with the sec. 5.5 cascade "
        f"(load-following fuel), the trajectory is tracked within {m['tracking_error_max_m']:.2f} m and burns "
        f"{m['flown_fuel_g']:.1f} g; the same waypoints at the mission's constant speeds burn {m['baseline_fuel_g']:.1f} g "
        f"in {m['baseline_duration_s']:.0f} s: a saving of {m['fuel_saving_vs_constant_speed_pct']:.1f} %. The saving "
        "comes from the trajectory (speeds and durations): with the engine's linear Willans line a charge-sustaining "
        "power split cannot save fuel beyond the battery's losses. Minimum-energy cruise on a long leg with the power "
        f"limits relaxed: {m['cruise_speed_m_s']:.2f} m/s against the power model's best-range speed "
        f"{m['best_range_speed_m_s']:.2f} m/s ({m['cruise_speed_error_pct']:.2f} %). The power model has no "
        "translational lift (thrust-only rotor power, as in the 6-DOF model), so its best-range speed is high. "
        f"{_powertrain_note(m, opt)}"
    )


def _powertrain_note(m: dict, opt: MissionOptions) -> str:
    head = (f"The flown bus load ({opt.load_window_s:g} s means, braking clipped to 0 W) through the passive power "
            f"unit with the thesis' bus-voltage PID at {opt.bus_reference_v:g} V")
    if not m["powertrain_completed"]:
        return f"{head} ended in an event: {m['powertrain_events']}."
    return (f"{head}: bus {m['powertrain_bus_voltage_min_v']:.1f}-{m['powertrain_bus_voltage_max_v']:.1f} V, "
            f"{m['powertrain_fuel_g']:.1f} g fuel, SoC down {m['powertrain_soc_used']:.4f}; the constant-speed flight "
            f"through the same power train burns {m['powertrain_baseline_fuel_g']:.1f} g "
            f"(the optimal flight saves {m['powertrain_fuel_saving_pct']:.1f} %).")


class StepOptions(pydantic.BaseModel):
    """Options of ``flight_step_responses``."""

    model_config = pydantic.ConfigDict(extra="forbid")

    rotor_counts: list[Literal[4, 6, 8]] = [4, 6, 8]
    step_m: float = pydantic.Field(1.0, gt=0)
    t_end_s: float = pydantic.Field(10.0, gt=1, le=600, description="run length; <= 600 s (memory: 1.2e5 steps of 5 ms)")
    step_s: float = pydantic.Field(0.005, gt=0, le=0.01)
    filter_lag_s: float = pydantic.Field(0.005, gt=0, description="rate-derivative filter lag")


@register("flight_step_responses", options=StepOptions, hardware={k: HARDWARE[k] for k in ("airframe", "propulsor", "engine")})
def flight_step_responses(study: Study, ctx: RunContext) -> StudyResult:
    """Rate, attitude and speed loops (linear designs) and 6-DOF position steps for quad X, hexa and octo."""
    opt: StepOptions = study.options
    rows, curves = [], {}
    for n in opt.rotor_counts:
        v = vehicle(study.hardware, n, 0.75)
        cascade = fc.design_cascade(v.airframe, v.rotor_lag, opt.filter_lag_s)
        plant = fl.closed_loop_plant(v, cascade)
        steps = int(opt.t_end_s / opt.step_s)
        t = np.arange(steps + 1) * opt.step_s
        for axis in ("x", "z"):
            ref = np.zeros((10, steps))
            ref[fc.REFERENCE.index(axis)] = opt.step_m if axis == "x" else -opt.step_m
            states, _ = fl.Flight(plant, opt.step_s)(fl.hover_state(plant, v), ref, np.zeros((3, steps)))
            y = states[plant.index("states", axis)] / ref[fc.REFERENCE.index(axis), 0]
            curves[n, axis] = (t, y)
            rows.append(_row(n, f"position {axis}", t, y))
        for name, design, zero in (("roll rate", cascade.rate[0], cascade.rate[0].feedforward_time),
                                   ("roll", cascade.attitude[0], cascade.attitude[0].feedforward_time),
                                   ("north speed", cascade.speed[0], cascade.speed[0].integral_time),
                                   ("down speed", cascade.speed[1], cascade.speed[1].integral_time)):
            tl = np.linspace(0.0, 12 * design.equivalent_time, 2000)
            y = step_response([1.0, zero], design.characteristic, tl)  # I+P(D): zero 1 + T_FF s; PI: 1 + T_I s
            curves[n, name] = (tl, y)
            rows.append({**_row(n, name, tl, y), "t_e_s": design.equivalent_time, "gain": design.gain})
    table = pd.DataFrame(rows)
    metrics = {f"{r.loop.replace(' ', '_')}_{k}_n{r.rotors}": float(getattr(r, k)) for r in table.itertuples()
               for k in ("overshoot_pct", "settling_time_s") if math.isfinite(getattr(r, k))}
    return StudyResult(metrics=metrics, tables={"steps": table}, figures={"steps": _step_figure(curves, opt)})


def _row(n: int, loop: str, t: np.ndarray, y: np.ndarray) -> dict:
    m = step_metrics(t, y)
    return {"rotors": n, "loop": loop, "overshoot_pct": m.overshoot_pct, "settling_time_s": m.settling_time}


def _step_figure(curves: dict, opt: StepOptions) -> Figure:
    fig = Figure(figsize=(12, 6), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    for ax, loop in zip(axes, ("roll rate", "roll", "north speed", "down speed", "x", "z")):
        for n in opt.rotor_counts:
            t, y = curves[n, loop]
            ax.plot(t, y, label=f"{n} rotors")
        ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
        ax.set(title=loop if len(loop) > 1 else f"position {loop} (6-DOF)", xlabel="t [s]")
        ax.legend(fontsize=8)
    return fig
