"""Study kinds ``mission_design`` (a sized design flown through a mission), ``codesign`` (the catalogue
optimum re-ranked by simulation, the continuous co-design NLP, fronts) and ``hot_high`` (the optimum
design at sea level ISA against altitude and heat).

A design becomes its hardware by :mod:`hybriddesign.sizing.hardware` and flies the passive
power-train (:func:`topologies.passive`) with an energy manager: ``pid``, the thesis' bus-voltage
PID on the throttle (sec. 5.3, :mod:`control.loops`), its reference the battery's open-circuit
voltage at the start SoC, so that the battery only buffers transients (charge-sustaining load
following); ``rules`` and ``mpc_qp``, the managers of the mission harness (:func:`_managed`).

Simulated hover endurance: the design hovers at ``mass_points`` masses between take-off
and dry (``window_s`` each); the simulated fuel flow over the quasi-static one of sizing
for the power the unit delivered (:func:`fuel_line.design_fuel_flow`: the engine's part-load line at shaft
power ``P_unit / eta_conv``, or the catalogue BSFC with ``part_load_fuel = 0``) at each mass,
interpolated in mass, scales the quasi-static fuel flow in the same burn-off integral (a battery
share of the load is reported, not extrapolated: the battery cannot carry it for the whole hover).
The terms of the ratio are the simulated engine's BSFC against sizing's at the shaft power each
puts on the engine, and the generator-rectifier-diode efficiency (against ``conversion_efficiency``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np
import pandas as pd
import pydantic
from matplotlib.figure import Figure

from hybriddesign.control import loops
from hybriddesign.control.laws import pid_controller
from hybriddesign.control.mpc import units
from hybriddesign.control.mpc.ltv import LinearMPC
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.rules import PowerFollower, Schedule
from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.models import atmosphere
from hybriddesign.models import battery as bt
from hybriddesign.models.constants import GRAVITY
from hybriddesign.powertrain import topologies
from hybriddesign.sim import harness, profiles
from hybriddesign.sim.simulate import SimResult, simulate
from hybriddesign.sizing import codesign as cd
from hybriddesign.sizing import evaluate, fuel_line
from hybriddesign.sizing import hardware as hwm
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions
from hybriddesign.sizing.optimise import exhaustive_search
from hybriddesign.sizing.pareto import pareto_search
from hybriddesign.sizing.space import SizingSpace
from hybriddesign.studies.registry import RunContext, Study, StudyResult, register

ROLES = ("engine", "generator", "rectifier", "battery", "bus")
MANAGERS = ("pid", "rules", "mpc_qp")
TERMS = ("engine_load_pct", "bsfc_term_pct", "conversion_term_pct", "battery_share_pct", "fallbacks")  # per design
SIZING_FUEL = {1: "its engine's part-load Willans line, the simulated engine's own (idle flow scaled from the G320RC, "
                  "slope matched to the catalogue BSFC at 82.5 % of rated power)",
               0: "its engine's catalogue BSFC at every load (thesis eq. 3.2)"}  # by SizingOptions.part_load_fuel
LOAD_SAMPLE_S = 0.05  # a flown mission's bus power is handed to the power-train at 20 Hz (piecewise linear)


class FlightOptions(pydantic.BaseModel):
    """How a design is flown: the energy manager, its loop settings and the hover-endurance check."""

    model_config = pydantic.ConfigDict(extra="forbid")

    manager: Literal[MANAGERS] = pydantic.Field("pid", description="energy manager (module doc)")
    mpc_horizon: int = pydantic.Field(20, ge=2, le=200, description="mpc_qp: prediction steps")
    mpc_sample_s: float = pydantic.Field(1.0, ge=0.5, le=10, description="mpc_qp: sample and prediction step")
    soc_value_kg: float = pydantic.Field(0.3, gt=0, description="mpc_qp: fuel worth one unit of SoC")
    soc0: float = pydantic.Field(0.9, gt=0, le=1, description="battery SoC at the start; the PID holds its OCV")
    pid_design: Literal[loops.BUS_DESIGNS] = "numeric_pid"
    ratios: float = pydantic.Field(0.5, gt=0.25, le=1.0, description="damping-optimum ratios of the PID design")
    period_s: float = pydantic.Field(0.01, gt=0, le=0.1)
    sensor_lag_s: float = pydantic.Field(0.005, ge=0, le=0.1)
    step_s: float = pydantic.Field(0.002, gt=0, le=0.01, description="simulation step (backward Euler)")
    mass_points: int = pydantic.Field(3, ge=2, le=10, description="hover masses of the endurance check")
    window_s: float = pydantic.Field(20.0, gt=2, le=600, description="hover time at each mass")
    altitude_m: float = pydantic.Field(0.0, ge=0, le=11000)
    temperature_offset_k: float = pydantic.Field(0.0, ge=-40, le=40, description="ISA deviation")


def fly(hw: hwm.Hardware, times: Any, powers: Any, opt: FlightOptions) -> tuple[SimResult, float]:
    """The design's passive power-train under the energy manager through the bus power ``powers`` (W, piecewise
    linear at ``times``, s); the result and the bus reference, V."""
    topo = topologies.passive(*(hw.parts[r] for r in ROLES))
    battery = hw.parts["battery"]
    reference = float(bt.ocv(battery, opt.soc0))  # pack OCV
    load, t_end = profiles.piecewise_linear(times, powers), float(times[-1])
    held = min(float(powers[0]), hw.parts["generator"].continuous_power)  # a take-off transient starts from the rating
    start = loops.held_point(topo, reference, {"load_power": held}, opt.soc0)
    if opt.manager != "pid":
        return _managed(hw, topo, start, reference, times, powers, opt), reference
    process = loops.bus_process(hw.parts, start, loops.bus_loop_lags(opt.period_s, opt.sensor_lag_s, opt.pid_design))
    gains = loops.bus_gains(loops.bus_voltage_design(process, opt.pid_design, opt.ratios), opt.period_s)
    law = loops.bus_controller(gains, opt.period_s, opt.sensor_lag_s, reference, start.inputs["throttle_cmd"])
    floor = battery.cutoff_voltage * battery.cells_series
    run = simulate(topo.plant, start.states, [law], {"load_power": load}, t_end, step=opt.step_s,
                   method="backward_euler", newton_iterations=8, u0=start.inputs,
                   limits={"bus_voltage": (floor, hw.parts["bus"].rated_voltage)})
    return run, reference


def _managed(hw: hwm.Hardware, topo: Any, start: Any, reference: float, times: Any, powers: Any,
             opt: FlightOptions) -> SimResult:
    """The energy managers of the mission harness (``hybriddesign.sim.harness``, ``control.mpc``, ``control.rules``),
    called as its ``mpc_vs_pid`` kind calls them: ``rules`` writes the throttle, ``mpc_qp`` sets the reference
    of the bus PID under it; the harness flies the full plant at its 10 ms step."""
    b, g, e = hw.parts["battery"], hw.parts["generator"], hw.parts["engine"]
    times, powers = np.asarray(times, float), np.asarray(powers, float)
    mission = harness.Mission("design", times, powers, times[[0, -1]], np.zeros(2), "tabled bus power")
    objective = Objective(soc_value=opt.soc_value_kg, bus_min=b.cells_series * b.cutoff_voltage,
                          bus_max=hw.parts["bus"].rated_voltage, battery_current_max=bt.max_current(b),
                          generator_current_max=g.rated_current, speed_max=1.2 * e.max_power / e.max_torque)
    if opt.manager == "rules":
        laws = [PowerFollower(Schedule(soc_low=objective.soc_min + 0.1), 0.1, start.inputs["throttle_cmd"],
                              throttle_min=objective.throttle_min).law("rules")]
    else:
        top = min(1.3 * float(np.max(powers)), g.continuous_power)  # the table spans what the unit can sustain
        grid = Grid(np.linspace(0.0, 0.9, 10), np.linspace(0.3 * top, top, 9), np.linspace(0.1, 1.0, 4))
        model = QuasiStaticModel.build(units.passive(topo, hw.parts), hw.parts, grid, opt.mpc_sample_s)
        process = loops.bus_process(hw.parts, start, loops.bus_loop_lags(0.01, 0.0, "numeric_pid"))
        gains = loops.bus_gains(loops.bus_voltage_design(process, "numeric_pid", 0.5), 0.01)
        laws = [pid_controller("bus_voltage_pid", gains, 0.01, "bus_voltage", "throttle_cmd", "bus_reference",
                               integral=start.inputs["throttle_cmd"]),
                LinearMPC(model, objective, opt.mpc_horizon, mission.forecast(0.0), output="bus_reference").law("mpc_qp")]
    u0 = {**start.inputs, **({"bus_reference": reference} if len(laws) > 1 else {})}
    return harness.fly(topo.plant, start.states, laws, mission, u0)


def _shaft_power(frame: pd.DataFrame) -> np.ndarray:
    """Engine shaft power, W: the lagged single-map torque (eq. 3.38) times the speed."""
    return frame["torque_lag"].to_numpy() * frame["speed"].to_numpy()


def burn_time(hw: hwm.Hardware, m_high: float, m_low: float, ratio: Any = None) -> float:
    """Hover time burning from ``m_high`` to ``m_low`` kg, s; the fuel flow of sizing times ``ratio(m)``."""
    if m_high <= m_low:
        return 0.0
    m = np.linspace(m_low, m_high, 401)
    flow = fuel_line.design_fuel_flow(hw, hover_power(hw, m)) * (1.0 if ratio is None else ratio(m))
    return float(np.trapezoid(1.0 / flow, m))


def hover_power(hw: hwm.Hardware, mass: Any) -> np.ndarray:
    return np.asarray(hwm.hover_power(hw, mass), dtype=float)


def hover_check(hw: hwm.Hardware, opt: FlightOptions) -> dict[str, Any]:
    """Quasi-static against simulated hover endurance of one design (module doc) with the ratio's terms."""
    m0 = hw.design["take_off_mass_kg"]
    dry = m0 - hw.options.usable_fuel_fraction * hw.design["fuel_kg"]
    masses = np.linspace(m0, dry, opt.mass_points)
    powers = hover_power(hw, masses)
    edges = np.arange(opt.mass_points + 1) * opt.window_s
    times = np.ravel([[a, b - 0.05] for a, b in zip(edges[:-1], edges[1:])])
    run, _ = fly(hw, times, np.repeat(powers, 2), opt)
    if run.events:
        return {"event": run.events[0].message}
    f = run.frame
    t = f.index.to_numpy()
    rows = []
    for k, (m, p) in enumerate(zip(masses, powers)):
        w = (t >= edges[k] + 0.75 * opt.window_s) & (t < edges[k + 1] - 0.05)
        shaft, fuel = _shaft_power(f[w]).mean(), f["fuel_mass_flow"][w].mean()
        unit = p - (f["battery_current"][w] * f["bus_voltage"][w]).mean()  # the power unit's part of the load
        static = float(fuel_line.design_fuel_flow(hw, unit))
        rows.append({"mass_kg": m, "hover_power_w": p, "unit_power_w": unit, "fuel_flow_g_per_h": fuel * 3.6e6,
                     "quasi_static_fuel_flow_g_per_h": static * 3.6e6, "bsfc_g_per_kwh": fuel / shaft * 3.6e9,
                     "quasi_static_bsfc_g_per_kwh": static / unit * hw.options.conversion_efficiency * 3.6e9,
                     "conversion_efficiency": unit / shaft,
                     "battery_share": 1.0 - unit / p, "speed_rpm": f["speed_rpm"][w].mean(),
                     "throttle": f["throttle"][w].mean()})
    table = pd.DataFrame(rows)
    ratio = (table["fuel_flow_g_per_h"] / table["quasi_static_fuel_flow_g_per_h"]).to_numpy()
    simulated = burn_time(hw, m0, dry, lambda m: np.interp(m, masses[::-1], ratio[::-1]))
    static = burn_time(hw, m0, dry)
    calls = run.diagnostics.get(opt.manager)
    fallbacks = int(calls["fallback"].sum()) if calls is not None and "fallback" in calls else 0
    return {"manager": opt.manager, "fallbacks": fallbacks, "table": table, "quasi_static_min": static / 60.0,
            "part_load_fuel": hw.options.part_load_fuel,
            "simulated_min": simulated / 60.0,
            "sizing_min": hw.design["endurance_min"], "ratio": ratio, "masses": masses,
            "bsfc_term_pct": 100.0 * (table["bsfc_g_per_kwh"].mean() / table["quasi_static_bsfc_g_per_kwh"].mean() - 1.0),
            "conversion_term_pct": 100.0 * (hw.options.conversion_efficiency / table["conversion_efficiency"].mean() - 1.0),
            "battery_share_pct": 100.0 * table["battery_share"].mean(), "run_s": run.settings.get("run_s"),
            "engine_load_pct": 100.0 * (table["unit_power_w"] / table["conversion_efficiency"]).mean()
            / (hw.parts["engine"].max_power * hw.parts["engine"].power_lapse)}


def hover_note(name: str, h: dict[str, Any]) -> str:
    """What separates the simulated from the quasi-static hover endurance, term by term."""
    if "event" in h:
        return f"{name}: the hover check ended with an event: {h['event']}"
    diff = 100.0 * (h["simulated_min"] / h["quasi_static_min"] - 1.0)
    return (f"{name}: quasi-static hover endurance {h['quasi_static_min']:.1f} min (sizing reports "
            f"{h['sizing_min']:.1f} min), simulated with the {h['manager']} manager {h['simulated_min']:.1f} min ({diff:+.1f} %). "
            f"Terms of the fuel-flow ratio: the simulated engine's BSFC against sizing's at the shaft power each puts "
            f"on the engine {h['bsfc_term_pct']:+.1f} % (sizing burns by {SIZING_FUEL[h['part_load_fuel']]}), the "
            f"simulated generator-rectifier-diode efficiency against conversion_efficiency "
            f"{h['conversion_term_pct']:+.1f} % (fuel flow up where positive); the battery carried "
            f"{h['battery_share_pct']:.2f} % of the load (left out of the endurance).")


def load_hardware(design: str | dict, opt: FlightOptions) -> hwm.Hardware:
    """The design's hardware at the study's atmosphere; a battery-only design is refused (nothing to manage)."""
    hw = hwm.load(design, altitude=opt.altitude_m, temperature_offset=opt.temperature_offset_k)
    if not hw.hybrid:
        raise hwm.HardwareError(f"design {design}: battery-only; the design studies fly a hybrid power unit")
    return hw


class MissionDesignOptions(FlightOptions):
    """Options of ``mission_design``: the design file ([hardware] design) and a tabled load profile."""

    design: str = "examples/designs/hybrid_hexa_catalogue.toml"
    profile_time_s: list[pydantic.confloat(ge=0)] = [0.0, 30.0, 40.0, 160.0, 170.0, 290.0, 300.0, 330.0]
    profile_hover_fraction: list[pydantic.confloat(ge=0, le=3)] = pydantic.Field(
        [1.0, 1.0, 1.3, 1.3, 0.9, 0.9, 1.0, 1.0],
        description="bus power over the design's hover power at take-off mass, at each profile time")
    fuel_reserve: float = pydantic.Field(0.1, ge=0, lt=1, description="share of the usable fuel kept as reserve")
    mission: str | None = pydantic.Field(None, description="a mission of hybriddesign/data/missions flown by the 6-DOF "
                                         "model with the design's airframe and propulsors, instead of the table")

    @pydantic.model_validator(mode="after")
    def _profile(self) -> "MissionDesignOptions":
        if len(self.profile_time_s) != len(self.profile_hover_fraction) or len(self.profile_time_s) < 2:
            raise ValueError("profile_time_s and profile_hover_fraction: expected two lists of equal length >= 2")
        return self


def mission_metrics(hw: hwm.Hardware, run: SimResult, reference: float, h: dict, opt: MissionDesignOptions) -> dict:
    """Fuel, final SoC, endurance to the fuel reserve, time at the generator's thermal limit, bus dips.

    ``worst_bus_dip_v`` is the reference minus the lowest bus sample; ``bus_dip_p1_v`` the reference minus the bus
    voltage's 1st percentile over the mission's samples (the dip exceeded 1 % of the time). On a flown mission the
    worst sample is ill-conditioned: the saturating PID (throttle at 0 or 1 most of the time) and the battery's
    blocking diode (thousands of switches) amplify round-off, so runs whose every Newton step converges (residual
    1e-13) part by 0.04 V after 50 s. The worst dip, at one of several +1.5 kW load edges of 0.05 s, then moves by
    10 % with the linear solver, the Newton iterations or the step (1.43-1.63 V on the inspection mission, at 17,
    278 or 307 s); the 1st percentile by 0.002 V. That one keeps the backward-Euler step error: 0.40 V at 2 ms,
    0.43 V at 0.25 ms, 0.436 V by Radau IIA at 2 and 1 ms.
    """
    f = run.frame
    t = f.index.to_numpy()
    fuel = float(np.trapezoid(f["fuel_mass_flow"], t))
    power = f["generator_current_output"] * f["bus_voltage"]
    at_limit = float(np.sum(np.diff(t) * (power.to_numpy()[1:] >= hw.parts["generator"].continuous_power)))
    m0 = hw.design["take_off_mass_kg"]
    usable = hw.options.usable_fuel_fraction * hw.design["fuel_kg"]
    left = (1.0 - opt.fuel_reserve) * usable - fuel
    ratio = (lambda m: np.interp(m, h["masses"][::-1], h["ratio"][::-1])) if "ratio" in h else None
    endurance = t[-1] + burn_time(hw, m0 - fuel, m0 - fuel - left, ratio) if left >= 0 else float("nan")
    return {"fuel_g": fuel * 1e3, "soc_final": float(f["soc"].iloc[-1]), "mission_s": float(t[-1]),
            "endurance_to_reserve_min": endurance / 60.0, "mission_within_fuel": bool(left >= 0),
            "generator_thermal_limit_s": at_limit, "worst_bus_dip_v": reference - float(f["bus_voltage"].min()),
            "bus_dip_p1_v": reference - float(np.percentile(f["bus_voltage"], 1.0)),
            "bus_reference_v": reference, "peak_generator_power_w": float(power.max())}


@register("mission_design", options=MissionDesignOptions, hardware={})
def mission_design(study: Study, ctx: RunContext) -> StudyResult:
    """A sized design flown through a tabled mission with an energy manager; quasi-static vs simulated endurance."""
    opt: MissionDesignOptions = study.options
    hw = load_hardware(opt.design, opt)
    ctx.record_solver("simulate", method="backward_euler", step_s=opt.step_s, newton_iterations=8, manager=opt.manager)
    ctx.record_provenance(hw.provenance)
    flight: dict[str, Any] = {}
    if opt.mission:
        with ctx.stage("6-DOF flight"):
            times, powers, flight = flown_load(hw, opt.mission)
    else:
        times = opt.profile_time_s
        powers = [hw.design["hover_power_w"] * x for x in opt.profile_hover_fraction]
    with ctx.stage("mission"):
        run, reference = fly(hw, times, powers, opt)
    with ctx.stage("hover check"):
        h = hover_check(hw, opt)
    if run.events:
        metrics = {"completed": False, "event": run.events[0].message}
    else:
        metrics = {"completed": True, **mission_metrics(hw, run, reference, h, opt)}
    metrics.update(flight)
    if "event" not in h:
        metrics.update(quasi_static_endurance_min=h["quasi_static_min"], simulated_endurance_min=h["simulated_min"],
                       sizing_endurance_min=h["sizing_min"],
                       endurance_difference_pct=100.0 * (h["simulated_min"] / h["quasi_static_min"] - 1.0),
                       bsfc_term_pct=h["bsfc_term_pct"], conversion_term_pct=h["conversion_term_pct"],
                       battery_share_pct=h["battery_share_pct"])
    tables = {"provenance": pd.DataFrame(sorted(hw.provenance.items()), columns=["figure", "provenance"]),
              "mission": run.frame.iloc[:: max(1, int(0.1 / opt.step_s))].reset_index()}
    if "table" in h:
        tables["hover_check"] = h["table"]
    notes = [hover_note(opt.design, h), _mission_note(metrics, opt)]
    return StudyResult(metrics=metrics, tables=tables, figures={"mission": _mission_figure(run, reference)}, notes=notes)


def flown_load(hw: hwm.Hardware, name: str) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Times and bus power of mission ``name`` flown by the 6-DOF model (mass falling with its fuel), and figures."""
    vehicle = fl.Vehicle(hw.parts["airframe"], hw.parts["propulsor"], hw.parts["engine"], hw.options.conversion_efficiency)
    flown = sg.fly_mission(vehicle, sg.load(name))
    series = flown.series
    every = max(1, round(LOAD_SAMPLE_S / (series["time_s"][1] - series["time_s"][0])))
    weight = hw.design["take_off_mass_kg"] * GRAVITY
    times, powers = (np.r_[series[k][::every], series[k][-1]] for k in ("time_s", "power_w"))
    return times, powers, {
        "flown_tracking_error_m": flown.tracking_error, "flown_mean_power_w": float(np.mean(series["power_w"])),
        "flight_model_hover_power_w": float(fl.thrust_power(vehicle, weight))}


def _mission_note(m: dict, opt: MissionDesignOptions) -> str:
    if not m["completed"]:
        return f"The mission did not complete: {m['event']}."
    within = "within its fuel" if m["mission_within_fuel"] else "BEYOND its fuel (no endurance to the reserve)"
    source = (f"Mission {opt.mission!r} flown by the 6-DOF model on the design's derived airframe and propulsors "
              f"(tracking within {m['flown_tracking_error_m']:.2f} m, mean bus power {m['flown_mean_power_w']:.0f} W; "
              f"the flight model's hover power at take-off mass {m['flight_model_hover_power_w']:.0f} W), its power "
              f"then flown by the power-train (sampled every {LOAD_SAMPLE_S:g} s). " if opt.mission else
              "The profile is in multiples of the hover power at take-off mass; it does not fall with the fuel burnt. ")
    return source + (f"Mission of {m['mission_s']:.0f} s flown with the {opt.manager} manager {within}: {m['fuel_g']:.0f} g fuel, "
            f"final SoC {m['soc_final']:.3f}, {m['generator_thermal_limit_s']:.0f} s at or above the generator's "
            f"continuous power, worst bus dip {m['worst_bus_dip_v']:.2f} V below the {m['bus_reference_v']:.2f} V "
            f"reference (a single sample, sensitive to round-off; {m['bus_dip_p1_v']:.2f} V exceeded 1 % of the time); "
            f"endurance to a {opt.fuel_reserve:.0%} fuel reserve {m['endurance_to_reserve_min']:.1f} min "
            "(the mission, then hover on the remaining fuel at the simulated fuel-flow ratio).")


def _mission_figure(run: SimResult, reference: float) -> Figure:
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    f = run.frame
    axes[0].plot(f.index, f["load_power"], label="load")
    axes[0].plot(f.index, f["generator_current_output"] * f["bus_voltage"], label="generator")
    axes[0].plot(f.index, f["battery_current"] * f["bus_voltage"], label="battery")
    axes[0].set_ylabel("power [W]")
    axes[1].plot(f.index, f["bus_voltage"])
    axes[1].axhline(reference, color="0.6", ls="--")
    axes[1].set_ylabel("bus [V]")
    axes[2].plot(f.index, f["fuel_mass_flow"] * 3.6e6)
    axes[2].set(ylabel="fuel flow [g/h]", xlabel="t [s]")
    axes[0].legend(fontsize=8)
    return fig


# ---------------------------------------------------------------- catalogue search, co-design, hot and high


class SearchOptions(FlightOptions):
    """The catalogue search: counts, fuel grid, one payload, SizingOptions overrides (edge units)."""

    rotor_counts: list[pydantic.conint(ge=3, le=16)] = pydantic.Field([6], min_length=1)
    battery_series: list[pydantic.conint(ge=1, le=4)] = pydantic.Field([1, 2], min_length=1)
    battery_parallel: list[pydantic.conint(ge=1, le=4)] = pydantic.Field([1, 2], min_length=1)
    fuel_kg: list[pydantic.confloat(gt=0, le=50)] = pydantic.Field([0.5, 1.0, 1.5, 2.0, 3.0, 4.0], min_length=1)
    payload_kg: float = pydantic.Field(2.0, ge=0, le=100)
    sizing: dict[str, float] = pydantic.Field({}, description="SizingOptions overrides, edge-unit keys")
    top_k: int = pydantic.Field(10, ge=1, le=50)
    workers: int = pydantic.Field(2, ge=1, le=64)

    @pydantic.field_validator("sizing")
    @classmethod
    def _sizing(cls, values: dict[str, float]) -> dict[str, float]:
        SizingOptions.from_edge(values)
        return values

    def sizing_options(self, altitude: float | None = None, offset: float | None = None) -> SizingOptions:
        """The SizingOptions of the search at the study's (or the given) atmosphere."""
        return SizingOptions.from_edge({**self.sizing, "altitude_m": self.altitude_m if altitude is None else altitude,
                                        "temperature_offset_k": self.temperature_offset_k if offset is None else offset})

    def space(self) -> SizingSpace:
        return SizingSpace.from_catalogue(load_catalogue(), rotor_counts=self.rotor_counts,
                                          battery_series=self.battery_series, battery_parallel=self.battery_parallel,
                                          fuel_masses=self.fuel_kg, payloads=(self.payload_kg,))


PARTS = ("propulsor", "rotors", "battery", "battery_series", "battery_parallel", "engine", "generator")


def design_file(d: Any, o: SizingOptions) -> dict[str, Any]:
    """A found design as a design mapping (the catalogue form of a design file)."""
    table = {k: getattr(d, k) for k in PARTS}
    return {"design": {**table, "fuel_kg": d.fuel_mass, "payload_kg": d.payload},
            "options": {k: v for k, v in o.to_edge().items() if k not in ("altitude_m", "temperature_offset_k")}}


def rerank(found: tuple, o: SizingOptions, opt: SearchOptions, ctx: RunContext) -> tuple[pd.DataFrame, list]:
    """The top designs with their quasi-static and simulated endurance and both ranks; failures recorded per design."""
    rows, checks = [], []
    for rank, d in enumerate(ctx.progress(found, len(found), "flying the top designs"), start=1):
        row = {"quasi_static_rank": rank, **{k: getattr(d, k) for k in PARTS}, "fuel_kg": d.fuel_mass,
               "take_off_mass_kg": d.figures["take_off_mass"], "quasi_static_endurance_min": d.figures["endurance"] / 60}
        h = _checked(lambda: hover_check(load_hardware(design_file(d, o), opt), opt))
        row["simulated_endurance_min"] = h.get("simulated_min", float("nan"))
        row.update({k: h.get(k, float("nan")) for k in TERMS})
        row["failure"] = h.get("event", "")
        rows.append(row)
        checks.append(h)
    table = pd.DataFrame(rows)
    order = table["simulated_endurance_min"].rank(ascending=False, method="first", na_option="bottom")
    table["simulated_rank"] = order.astype(int)
    table["rank_change"] = table["quasi_static_rank"] - table["simulated_rank"]
    return table, checks


def _checked(check: Any) -> dict[str, Any]:
    """A hover check, or the reason it could not run (a part that cannot be built, a plant or an energy
    manager's table without a steady state): recorded per design, the study carries on."""
    try:
        return check()
    except (ValueError, RuntimeError) as exc:
        return {"event": f"{type(exc).__name__}: {exc}"}


class CodesignOptions(SearchOptions):
    """Options of ``codesign``: the search, the NLP's grid and bounds, the take-off masses of the front."""

    nodes: int = pydantic.Field(40, ge=5, le=400, description="intervals of the hover power split")
    fuel_bounds_kg: tuple[pydantic.confloat(gt=0), pydantic.confloat(gt=0)] = (0.5, 4.0)
    front_masses_kg: list[pydantic.confloat(gt=0)] = [16.0, 18.0, 20.0, 22.0, 24.0, 26.0]


@register("codesign", options=CodesignOptions, hardware={})
def codesign(study: Study, ctx: RunContext) -> StudyResult:
    """Top catalogue designs re-ranked by simulation; continuous co-design NLP from the optimum; fronts."""
    opt: CodesignOptions = study.options
    o, space = opt.sizing_options(), opt.space()
    ctx.record_solver("exhaustive_search", candidates=space.size, workers=opt.workers)
    ctx.record_solver("ipopt", nodes=opt.nodes, fuel_bounds_kg=list(opt.fuel_bounds_kg))
    with ctx.stage("catalogue search"):
        search = exhaustive_search(space, o, "endurance", top_k=opt.top_k, workers=opt.workers)
    if not search.best:
        return StudyResult(metrics={"feasible_designs": 0}, notes=[f"No feasible design: failures {search.failures}"])
    with ctx.stage("simulated re-ranking"):
        ranked, checks = rerank(search.best, o, opt, ctx)
    with ctx.stage("co-design NLP"):
        hw = load_hardware(design_file(search.best[0], o), opt)
        ctx.record_provenance(hw.provenance)
        model = cd.model(hw)
        model = dataclasses.replace(model, fuel_bounds=tuple(opt.fuel_bounds_kg))
        base, best = cd.baseline(model, opt.nodes), cd.solve(model, opt.nodes)
        mass_front = cd.front(model, opt.front_masses_kg, opt.nodes, warm=best)
    with ctx.stage("co-design optimum flown"):
        flown = _checked(lambda: hover_check(cd.resized(hw, best), opt)) if best.success else {
            "event": best.solution.status}
    with ctx.stage("cost front"):
        cost_front = pareto_search(space, o, ["endurance", "cost"])
    metrics = {**_codesign_metrics(search, ranked, base, best),
               "codesign_simulated_endurance_min": flown.get("simulated_min", float("nan")),
               "codesign_gain_pct": 100.0 * (flown.get("simulated_min", float("nan"))
                                                       / float(ranked["simulated_endurance_min"].iloc[0]) - 1.0)}
    tables = {"reranking": ranked, "codesign": _nlp_table(base, best), "front_mass": _front_table(mass_front, opt.front_masses_kg),
              "front_cost": cost_front, "trajectory": pd.DataFrame({
                  "time_min": best.time[:-1] / 60, "load_w": best.load_trajectory, "generator_w": best.generator_trajectory,
                  "battery_wh": best.energy_trajectory[:-1] / 3600})}
    notes = [hover_note("catalogue optimum", checks[0]), _rerank_note(ranked, opt.manager, o.part_load_fuel),
             _codesign_note(metrics, ranked, base, best, cost_front, opt), _flown_note(metrics, flown)]
    return StudyResult(metrics=metrics, tables=tables, notes=notes,
                       figures={"codesign": _codesign_figure(ranked, mass_front, base, best)})


def _codesign_metrics(search: Any, ranked: pd.DataFrame, base: cd.CodesignResult, best: cd.CodesignResult) -> dict:
    flown = ranked["simulated_endurance_min"]
    gain = 100.0 * (best.endurance / base.endurance - 1.0) if best.success and base.success else float("nan")
    return {"candidates": search.candidates, "feasible_designs": search.feasible,
            "quasi_static_best_endurance_min": float(ranked["quasi_static_endurance_min"].iloc[0]),
            "simulated_best_endurance_min": float(flown.max()), "simulated_failures": int(flown.isna().sum()),
            "ranking_changes": int((ranked["rank_change"] != 0).sum()),
            "catalogue_optimum_simulated_endurance_min": float(flown.iloc[0]),
            "baseline_nlp_endurance_min": base.endurance / 60, "baseline_status": base.solution.status,
            "codesign_endurance_min": best.endurance / 60, "codesign_status": best.solution.status,
            "codesign_nlp_gain_pct": gain, "codesign_take_off_mass_kg": best.take_off_mass,
            "codesign_battery_wh": best.battery_energy / 3600, "codesign_fuel_kg": best.fuel,
            "codesign_generator_w": best.generator_power, "codesign_solve_s": best.solution.solve_s}


def _nlp_table(base: cd.CodesignResult, best: cd.CodesignResult) -> pd.DataFrame:
    return pd.DataFrame([{"case": name, "status": r.solution.status, "endurance_min": r.endurance / 60,
                          "take_off_mass_kg": r.take_off_mass, "battery_wh": r.battery_energy / 3600, "fuel_kg": r.fuel,
                          "generator_w": r.generator_power, "iterations": r.solution.iterations,
                          "solve_s": r.solution.solve_s}
                         for name, r in (("catalogue optimum, split optimised", base), ("co-design", best))])


def _front_table(front: list, caps: list[float]) -> pd.DataFrame:
    return pd.DataFrame([{"max_take_off_mass_kg": cap, "status": r.solution.status,
                          "take_off_mass_kg": r.take_off_mass if r.success else float("nan"),
                          "endurance_min": r.endurance / 60 if r.success else float("nan"),
                          "battery_wh": r.battery_energy / 3600, "fuel_kg": r.fuel, "generator_w": r.generator_power}
                         for cap, r in zip(caps, front)])


def _rerank_note(ranked: pd.DataFrame, manager: str, part_load_fuel: int) -> str:
    """Why each design's simulated hover endurance differs from its quasi-static one, term by term."""
    rows = "; ".join(
        f"rank {r.quasi_static_rank}: {100 * (r.simulated_endurance_min / r.quasi_static_endurance_min - 1):+.1f} % "
        f"(engine at {r.engine_load_pct:.0f} % of rated power, BSFC {r.bsfc_term_pct:+.1f} %, conversion "
        f"{r.conversion_term_pct:+.1f} %, battery {r.battery_share_pct:.1f} % of the load, {r.fallbacks:.0f} fallbacks)"
        for r in ranked.itertuples() if np.isfinite(r.simulated_endurance_min))
    mpc = (" Under mpc_qp a plan's share is applied as the bus voltage the quasi-static table gives for it; the "
           "table's share 0 is the battery just conducting (0.1 % of the load, the bus a few mV above its diode's "
           "onset), so where the plan gives the battery none the engine carries the hover."
           ) if manager == "mpc_qp" else ""
    return ("Simulated against quasi-static hover endurance of the top designs, with the terms of the fuel-flow "
            f"ratio: sizing burns every design's fuel by {SIZING_FUEL[part_load_fuel]} through conversion_efficiency; "
            "the simulated engine is a Willans line with idle flow matched to the catalogue BSFC at 82.5 % of rated "
            "power, so its BSFC grows as it runs lighter, and the simulated generator-rectifier-diode efficiency is "
            "the design's own. "
            + ("Both burn by the same line, so the BSFC term is the operating point alone: a conversion better than "
               "conversion_efficiency runs the engine lighter, where the line's BSFC is higher, and gives back more "
               "than that costs." if part_load_fuel else
               "A design that loads its engine lightly in hover loses endurance unless its conversion gains it back.")
            + mpc + " " + rows + ".")


def _codesign_note(m: dict, ranked: pd.DataFrame, base: cd.CodesignResult, best: cd.CodesignResult,
                   cost: pd.DataFrame, opt: CodesignOptions) -> str:
    moved = ranked[ranked["rank_change"] != 0]
    missing = cost.attrs.get("missing", {}).get("cost", 0)
    return (f"Re-ranking: of the top {len(ranked)} designs by quasi-static endurance, {m['ranking_changes']} change "
            f"place when flown with the {opt.manager} manager ({m['simulated_failures']} could not be flown); "
            f"best simulated {m['simulated_best_endurance_min']:.1f} min against "
            f"{m['quasi_static_best_endurance_min']:.1f} min quasi-static. "
            + (f"Largest move: rank {int(moved.iloc[moved['rank_change'].abs().argmax()]['quasi_static_rank'])}. "
               if len(moved) else "")
            + f"Co-design NLP (battery energy, fuel in {opt.fuel_bounds_kg[0]:g}-{opt.fuel_bounds_kg[1]:g} kg, rated "
            f"generator power, with the {opt.nodes}-interval hover power split): {m['codesign_status']}, "
            f"{m['codesign_endurance_min']:.1f} min at {best.take_off_mass:.2f} kg ({best.battery_energy / 3600:.0f} Wh, "
            f"{best.fuel:.2f} kg fuel, {best.generator_power:.0f} W) against {m['baseline_nlp_endurance_min']:.1f} min for "
            f"the catalogue optimum in the same NLP ({base.battery_energy / 3600:.0f} Wh, {base.fuel:.2f} kg, "
            f"{base.generator_power:.0f} W): {m['codesign_nlp_gain_pct']:+.1f} %. The NLP's engine-generator set scales "
            "continuously with its rated power (the catalogue parts' kg per kW), which no catalogue row offers; with a "
            "linear Willans fuel line the optimal split is load following, the battery kept for the failure reserve. "
            f"Cost front: {len(cost)} non-dominated designs among those with every price; {missing} feasible designs "
            "have no cost (most catalogue rows carry no price).")


def _flown_note(m: dict, flown: dict) -> str:
    if "event" in flown:
        return f"The co-design optimum could not be flown: {flown['event']}."
    return (f"Flown like the catalogue designs (its hardware resized: cell capacity to the battery energy, the engine "
            f"row's power and displacement to the rated generator power, the generator rated for it), the co-design "
            f"optimum hovers {m['codesign_simulated_endurance_min']:.1f} min with the {flown['manager']} manager "
            f"({flown['quasi_static_min']:.1f} min quasi-static): {m['codesign_gain_pct']:+.1f} % on the "
            f"catalogue optimum flown with the same manager ({m['catalogue_optimum_simulated_endurance_min']:.1f} min). "
            f"The NLP's own figure is {m['codesign_endurance_min']:.1f} min: it burns by the engine's Willans line, the "
            "idle flow scaled with the rated generator power as the resized engine's.")


def _codesign_figure(ranked: pd.DataFrame, front: list, base: cd.CodesignResult, best: cd.CodesignResult) -> Figure:
    fig = Figure(figsize=(12, 4), layout="constrained")
    rank, pareto, split = fig.subplots(1, 3)
    x = np.arange(len(ranked))
    rank.bar(x - 0.2, ranked["quasi_static_endurance_min"], 0.4, label="quasi-static")
    rank.bar(x + 0.2, ranked["simulated_endurance_min"], 0.4, label="simulated")
    rank.set(xlabel="quasi-static rank", ylabel="endurance [min]", xticks=x, xticklabels=x + 1)
    ok = [r for r in front if r.success]
    pareto.plot([r.take_off_mass for r in ok], [r.endurance / 60 for r in ok], "o-", label="co-design front")
    pareto.plot(base.take_off_mass, base.endurance / 60, "s", label="catalogue optimum")
    pareto.plot(best.take_off_mass, best.endurance / 60, "*", ms=12, label="co-design optimum")
    pareto.set(xlabel="take-off mass [kg]", ylabel="endurance [min]")
    split.plot(best.time[:-1] / 60, best.load_trajectory, label="load")
    split.step(best.time[:-1] / 60, best.generator_trajectory, where="post", label="generator")
    split.set(xlabel="t [min]", ylabel="power [W]")
    for ax in (rank, pareto, split):
        ax.legend(fontsize=8)
    return fig


class HotHighOptions(SearchOptions):
    """Options of ``hot_high``: the atmospheres compared, ``[altitude_m, temperature_offset_k]`` each."""

    atmospheres: list[tuple[pydantic.confloat(ge=0, le=11000), pydantic.confloat(ge=-40, le=40)]] = pydantic.Field(
        [(0.0, 0.0), (2000.0, 20.0)], min_length=2)
    top_k: int = 1
    fly: bool = pydantic.Field(True, description="also hover each optimum with the energy manager (engine lapsed)")


@register("hot_high", options=HotHighOptions, hardware={})
def hot_high(study: Study, ctx: RunContext) -> StudyResult:
    """The catalogue optimum at each atmosphere, and the first atmosphere's optimum evaluated at the others."""
    opt: HotHighOptions = study.options
    space, rows, first = opt.space(), [], None
    ctx.record_solver("exhaustive_search", candidates=space.size, workers=opt.workers)
    for altitude, offset in opt.atmospheres:
        o = opt.sizing_options(altitude, offset)
        with ctx.stage(f"search at {altitude:g} m ISA{offset:+g}"):
            found = exhaustive_search(space, o, "endurance", top_k=1, workers=opt.workers).best
        rows.append(_atmosphere_row(altitude, offset, "optimum here", found[0] if found else None))
        if found and opt.fly:
            with ctx.stage(f"hover at {altitude:g} m ISA{offset:+g}"):
                here = opt.model_copy(update={"altitude_m": altitude, "temperature_offset_k": offset})
                rows[-1]["simulated_endurance_min"] = hover_check(load_hardware(design_file(found[0], o), here),
                                                                  here).get("simulated_min", float("nan"))
        if first is not None:
            rows.append(_atmosphere_row(altitude, offset, "first optimum here", evaluate.design(_one(space, first), o, 0)))
        first = first or (found[0] if found else None)
    table = pd.DataFrame(rows)
    return StudyResult(metrics=_hot_high_metrics(table), tables={"atmospheres": table}, notes=[_hot_high_note(table)])


def _one(space: SizingSpace, d: Any) -> SizingSpace:
    """The one-candidate subspace of design ``d``."""
    values = {**{k: getattr(d, k) for k in PARTS}, "fuel_mass": d.fuel_mass, "payload": d.payload}
    return space.subset(**{a.name: [a.labels.index(v if isinstance(v, str) else f"{v:g}")]
                           for a in space.axes for v in (values[a.name],)})


def _atmosphere_row(altitude: float, offset: float, case: str, d: Any) -> dict:
    row = {"altitude_m": altitude, "temperature_offset_k": offset, "case": case,
           "density_kg_per_m3": float(atmosphere.air_density(altitude, offset)),
           "power_lapse": float(atmosphere.power_lapse(altitude, offset))}
    if d is None:
        return {**row, "feasible": False, "failing": "no feasible design"}
    return {**row, "feasible": d.feasible, "failing": d.failing or "", **{k: getattr(d, k) for k in PARTS},
            "fuel_kg": d.fuel_mass, "endurance_min": d.figures["endurance"] / 60,
            "take_off_mass_kg": d.figures["take_off_mass"], "hover_power_w": d.figures["hover_power"],
            "slack_engine_power": d.slacks["engine_power"], "slack_generator_thermal": d.slacks["generator_thermal"]}


def _hot_high_metrics(table: pd.DataFrame) -> dict:
    here = table[table["case"] == "optimum here"]
    first, last = here.iloc[0], here.iloc[-1]
    moved = table[table["case"] == "first optimum here"]
    out = {"sea_level_endurance_min": float(first.get("endurance_min", float("nan"))),
           "hot_high_endurance_min": float(last.get("endurance_min", float("nan"))),
           "design_changed": bool(any(first.get(k) != last.get(k) for k in (*PARTS, "fuel_kg")))}
    if len(moved):
        m = moved.iloc[-1]
        out.update(first_design_at_hot_high_feasible=bool(m["feasible"]), first_design_at_hot_high_failing=m["failing"],
                   first_design_at_hot_high_endurance_min=float(m["endurance_min"]))
    out["endurance_change_pct"] = 100.0 * (out["hot_high_endurance_min"] / out["sea_level_endurance_min"] - 1.0)
    if "simulated_endurance_min" in here:
        out.update(sea_level_simulated_endurance_min=float(first["simulated_endurance_min"]),
                   hot_high_simulated_endurance_min=float(last["simulated_endurance_min"]))
    return out


def _hot_high_note(table: pd.DataFrame) -> str:
    lines = []
    for r in table.itertuples():
        what = (f"{r.engine}, {r.generator}, {r.battery} {r.battery_series}S{r.battery_parallel}P, {r.fuel_kg:g} kg fuel: "
                f"{r.endurance_min:.1f} min at {r.take_off_mass_kg:.2f} kg" if isinstance(getattr(r, "engine", None), str)
                else "no feasible design")
        if np.isfinite(getattr(r, "simulated_endurance_min", np.nan)):
            what += f" ({r.simulated_endurance_min:.1f} min flown by the energy manager)"
        status = "" if r.feasible else f" (infeasible: {r.failing})"
        lines.append(f"{r.altitude_m:g} m ISA{r.temperature_offset_k:+g} K (density {r.density_kg_per_m3:.3f} kg/m^3, "
                     f"engine power lapse {r.power_lapse:.3f}), {r.case}: {what}{status}")
    return ("Hot and high: air density scales the propulsor test curves (thrust and power at fixed rpm, so hover "
            "power rises as 1/sqrt(density)) and the engine's rated power lapses by DIN 70020. " + "; ".join(lines) + ".")
