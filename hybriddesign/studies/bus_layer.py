"""The fast (bus-regulation) layer: the throttle MPC with load preview against the damping-optimum PID.

Both drive the full nonlinear passive plant (:func:`hybriddesign.powertrain.topologies.passive`,
backward Euler at ``step_s``) in host mode at the same sample time through the same pulsed
load-step sequence: from ``base_w`` up to each of ``peaks_w`` (the last the 2.4 kW peak of the
engine, sec. 3.3) for ``pulse_s``, back to ``base_w`` for ``gap_s``. The PID is the sec. 5.3
design of :mod:`hybriddesign.studies.kinds.passive` (numeric damping optimum at ``design_load_w``,
voltage sensor lag). The MPC (:mod:`hybriddesign.control.mpc.bus`) reads what the PID reads, the
bus voltage behind the same sensor lag, plus engine speed, SoC and load power, and estimates the other
states (``fast_mpc_*``); on the exact plant states it gives the upper bound ``fast_mpc_exact_*``; without
the forecast, ``fast_mpc_nopreview_*``. ``fast_drop_*`` (:func:`drop_bounds`) measure what bounds the
overshoot after the largest drop.

Figures per controller ``c`` (``fast_c_*``), every load edge ``e`` (up and down) judged against
the **held level** ``v_e``: the reference, or where the generator cannot hold it at full throttle,
the bus voltage the power unit settles to within a pulse at full throttle (the battery sharing the
load, its slow polarisation, 20 s, still at its value before the edge); each edge is judged over the
same window for every controller, from the edge to one preview span (``horizon`` samples) before
the next edge, after which a controller with preview may act on that edge:

- ``worst_dip_v``: reference minus the lowest bus voltage of the run;
- ``overshoot_v``: the highest bus voltage after a load drop (over the drop's window) minus the reference;
- ``recovery_s``: the longest, over edges, time until the bus is back within ``band_figure_v`` of
  ``v_e`` after its largest deviation (:func:`hybriddesign.sim.metrics.recovery_time`);
- ``settling_s``: the longest time after which it stays within ``band_figure_v`` of ``v_e`` to the
  end of the window (NaN when it does not settle in a window);
- ``effort``: the throttle travel, the sum of ``|u_k - u_k-1|`` over the samples;
- ``step_median_ms``, ``step_p99_ms``: wall time per controller call (the PID's law evaluated in
  Python as well, so both calls are timed the same way); for the MPC also ``switched_calls``, the
  calls whose preview crossed an edge (a QP refactorised), and their ``switched_step_median_ms``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np
import pandas as pd
import pydantic

from hybriddesign import presets
from hybriddesign.control import loops
from hybriddesign.control.laws import HostLaw, TracedLaw
from hybriddesign.control.mpc.bus import THROTTLE, Actuator, BusMPC, BusWeights, HostPID, schedule_points
from hybriddesign.control.mpc.bus_estimator import Measurement
from hybriddesign.powertrain import plant as plant_mod
from hybriddesign.powertrain.topologies import Topology
from hybriddesign.report.plots import axis_label, new_figure
from hybriddesign.sim import metrics
from hybriddesign.sim.profiles import Signal, piecewise_linear
from hybriddesign.sim.simulate import SimResult, simulate
from hybriddesign.studies.kinds import passive
from hybriddesign.studies.registry import split_preset

DROP_WINDOW_S = 0.5  # after the drop in drop_bounds: the overshoot peaks within 0.2 s in every case
POLARISATION = "v1"  # the passive plant's battery polarisation state (eq. 3.87-3.88)


class RunOptions(pydantic.BaseModel):
    """The options both fast-layer comparisons share (this one's and :mod:`.bus_layer_semi`'s): which MPC runs
    beside the measured one with preview, the forecast's timing error, the band of the figures."""

    model_config = pydantic.ConfigDict(extra="forbid")

    band_figure_v: float = pydantic.Field(0.1, gt=0, description="band of the recovery and settling figures")
    forecast_error_s: float = pydantic.Field(0.0, ge=-1, le=1, description=(
        "timing error of the MPC's forecast: it expects each edge this much later (negative: earlier)"))
    no_preview: bool = pydantic.Field(True, description="also run the MPC without the forecast (*_mpc_nopreview_*)")
    exact_state: bool = pydantic.Field(True, description=(
        "also run the MPC on the exact plant states (*_mpc_exact_*, an upper bound)"))


class FastLayerOptions(RunOptions):
    """Options of :func:`fast_layer_comparison` (hardware: the passive kind's, :data:`passive.HARDWARE`)."""

    reference_v: float = pydantic.Field(48.0, gt=40, lt=55, description="bus voltage reference")
    soc: float = pydantic.Field(0.6, ge=0.1, le=1, description="battery state of charge")
    base_w: float = pydantic.Field(600.0, ge=0, description="load between the pulses")
    peaks_w: tuple[float, ...] = pydantic.Field((1200.0, 1800.0, 2400.0), min_length=1, description="pulse loads")
    pulse_s: float = pydantic.Field(2.0, gt=0, description="length of each pulse")
    gap_s: float = pydantic.Field(2.0, gt=0, description="time at base_w before each pulse and after the last")
    period_s: float = pydantic.Field(0.01, gt=0, le=0.1, description=(
        "sample time of both controllers (the 100 Hz bus loop of studies/reproduce_dc_bus_pid.toml)"))
    step_s: float = pydantic.Field(0.001, gt=0, le=0.01, description="simulation step (backward Euler)")
    horizon: int = pydantic.Field(50, ge=1, le=200, description="MPC horizon [samples]")
    band_v: tuple[float, float] = pydantic.Field((47.0, 49.5), description="soft bus-voltage band of the MPC")
    effort_weight: float = pydantic.Field(10.0, gt=0, description="MPC weight on (u_k - u_k-1)^2 per V^2 of error")
    slack_weight: float = pydantic.Field(30.0, gt=0, description="MPC weight on band violation (linear, squared)")
    schedule_w: tuple[float, ...] = pydantic.Field(tuple(np.arange(300.0, 2700.0, 300.0)), min_length=1,
                                                   description="loads of the MPC's linearisation points")
    design_load_w: float = pydantic.Field(1000.0, gt=0, description=(
        "load of the PID's design point (designed at 1500 W it limit-cycles at the 600 W base, where the "
        "throttle-to-voltage gain is about 3 times larger)"))
    sensor_lag_s: float = pydantic.Field(0.005, ge=0, le=0.1, description="PID voltage sensor lag (fig. 5.4)")
    drop_bounds: bool = pydantic.Field(True, description=(
        "measure what bounds the overshoot after the largest drop (fast_drop_*: throttle cut ahead, hardware varied)"))
    cut_leads_s: tuple[float, ...] = pydantic.Field((0.0, 0.05, 0.1), description=(
        "how long before the largest drop the throttle is cut in the fast_drop_lead_* cases"))


def pulses(opt: FastLayerOptions) -> tuple[Signal, list[float], float]:
    """The load-power sequence, its edge times and its end [s]."""
    times, values, edges, t = [0.0], [opt.base_w], [], opt.gap_s
    for peak in opt.peaks_w:
        times += [t, t, t + opt.pulse_s, t + opt.pulse_s]
        values += [opt.base_w, peak, peak, opt.base_w]
        edges += [t, t + opt.pulse_s]
        t += opt.pulse_s + opt.gap_s
    return piecewise_linear(times, values), edges, t


def held_level(topo: Topology, reference: float, load: float, soc: float, actuator: Actuator = THROTTLE) -> float:
    """The bus voltage the power unit holds at ``load`` [W] within a pulse (module doc), the actuator at its
    upper limit where it cannot hold the reference (full throttle, the converters' highest reference)."""
    point = schedule_points(topo, reference, [load], soc, actuator)[0]
    if point.inputs[actuator.input] < actuator.upper:
        return reference
    fixed = {"soc": soc, POLARISATION: 0.0}
    return plant_mod.steady_state(topo.plant, {actuator.input: actuator.upper}, {"load_power": load}, point.states,
                                  fixed=fixed).outputs["bus_voltage"]


def sequence_text(opt: FastLayerOptions) -> str:
    """The load sequence and the controllers' sampling in one sentence (for a study's note)."""
    peaks = ", ".join(f"{p:g}" for p in opt.peaks_w)
    return (f"load power {opt.base_w:g} W with pulses to {peaks} W of {opt.pulse_s:g} s each, {opt.gap_s:g} s apart; "
            f"both controllers at {opt.period_s * 1e3:g} ms, the MPC over {opt.horizon} samples "
            f"({opt.horizon * opt.period_s:g} s of preview), forecast timing error {opt.forecast_error_s:g} s")


def edge_figures(run: SimResult, edges: list[float], levels: list[float], t_end: float, band: float,
                 reference: float, preview_s: float, input_name: str = "throttle_cmd") -> dict[str, float]:
    """Worst dip, longest recovery and settling over the edges, the travel of the input ``input_name``
    (module doc)."""
    f = run.frame
    recovery, settling, overshoot = [], [], []
    for k, (t0, level) in enumerate(zip(edges, levels)):
        window = f[f.index < (edges[k + 1] - preview_s if k + 1 < len(edges) else t_end)]
        recovery.append(metrics.recovery_time(window, "bus_voltage", t0, level, band)["recovery_s"])
        settling.append(metrics.settling_time(window, "bus_voltage", t0, level, band)["settling_s"])
        if f.load_power[f.index >= t0].iloc[0] < f.load_power[f.index < t0].iloc[-1]:  # a load drop
            overshoot.append(window.bus_voltage[window.index >= t0].max() - reference)
    worst = lambda xs: math.nan if any(map(math.isnan, xs)) else max(xs)  # noqa: E731
    return {"worst_dip_v": float(reference - f.bus_voltage[f.index >= edges[0]].min()),
            "overshoot_v": float(max(overshoot, default=math.nan)),
            "recovery_s": worst(recovery), "settling_s": worst(settling),
            "effort": float(np.abs(np.diff(f[input_name].to_numpy())).sum())}


def timing(run: SimResult, law: str) -> dict[str, float]:
    calls = run.diagnostics[law].call_s * 1e3
    return {"step_median_ms": float(calls.median()), "step_p99_ms": float(calls.quantile(0.99))}


def mpc_calls(diagnostics: pd.DataFrame) -> dict[str, float]:
    """An MPC's fallbacks, its calls whose preview crossed an edge and their median wall time (module doc)."""
    switched = diagnostics.call_s[diagnostics.switched == 1] * 1e3
    out = {"fallbacks": int(diagnostics.fallback.sum()), "switched_calls": len(switched)}
    return {**out, "switched_step_median_ms": float(switched.median())} if len(switched) else out


def as_options(options: Any) -> FastLayerOptions:
    """Options from a mapping, a dataclass or a pydantic model of the same field names."""
    if isinstance(options, FastLayerOptions):
        return options
    if isinstance(options, pydantic.BaseModel):
        options = options.model_dump()
    elif dataclasses.is_dataclass(options):
        options = dataclasses.asdict(options)
    return FastLayerOptions(**options)


def passive_hardware() -> dict:
    """The passive kind's default hardware (:data:`passive.HARDWARE`) as parameter sets."""
    return {role: presets.load(*split_preset(ref)) for role, ref in passive.HARDWARE.items()}


def fast_layer_comparison(options: Any) -> tuple[dict[str, float], list]:
    """Metrics ``fast_{mpc,pid}_*`` (and ``fast_mpc_nopreview_*``) on the pulsed load steps, and figures
    as ``(name, Figure)`` pairs; ``options`` as :func:`as_options` takes them. A run that stops early
    reports its event as ``fast_c_event``."""
    opt = as_options(options)
    hardware = passive_hardware()
    loop = passive.LoopOptions(soc=opt.soc, period_s=opt.period_s, step_s=opt.step_s, sensor_lag_s=opt.sensor_lag_s,
                               sensitivity=False, fit_to_thesis=False)
    topo, _, _, _, gains = passive.voltage_loop(hardware, loop, opt.reference_v, {"load_power": opt.design_load_w})
    load, edges, t_end = pulses(opt)
    start, *points = schedule_points(topo, opt.reference_v, (opt.base_w, *opt.schedule_w), opt.soc)
    levels = [held_level(topo, opt.reference_v, float(load(t)), opt.soc) for t in edges]
    throttle0 = start.inputs["throttle_cmd"]
    pid = lambda: loops.bus_controller(gains, opt.period_s, opt.sensor_lag_s, opt.reference_v, throttle0)  # noqa: E731
    weights = BusWeights(opt.reference_v, *opt.band_v, effort=opt.effort_weight, slack=opt.slack_weight)
    sensor = Measurement(opt.sensor_lag_s)
    mpc = lambda forecast, measurement: BusMPC(topo.plant, points, opt.period_s, opt.horizon, weights,  # noqa: E731
                                               pid(), forecast=forecast, measurement=measurement).host_law()
    laws = comparison_laws("pid", pid(), mpc, load, sensor, opt)
    out, runs = {}, {}
    for name, law in laws.items():
        run = simulate(topo.plant, start.states, [law], {"load_power": load}, t_end, step=opt.step_s,
                       method="backward_euler", newton_iterations=loop.newton_iterations, u0=start.inputs)
        runs[name] = run
        if run.events:
            out[f"fast_{name}_event"] = run.events[0].message
            continue
        figures = {**edge_figures(run, edges, levels, t_end, opt.band_figure_v, opt.reference_v,
                                    opt.horizon * opt.period_s), **timing(run, law.name)}
        if "fallback" in run.diagnostics[law.name]:
            figures.update(mpc_calls(run.diagnostics[law.name]))
        out.update({f"fast_{name}_{k}": v for k, v in figures.items()})
    figures = [("fast_layer_bus", bus_figure(runs, opt, load)), ("fast_layer_step_time", step_time_figure(runs, laws))]
    if opt.drop_bounds:
        bounds, drops = drop_bounds(opt, hardware, loop)
        out.update(bounds)
        figures.append(("fast_layer_drop", drop_figure(drops, opt)))
    return out, figures


def comparison_laws(name: str, baseline: TracedLaw, mpc: Callable[[Any, Measurement | None], HostLaw],
                    load: Signal, sensor: Measurement, opt: RunOptions) -> dict[str, HostLaw]:
    """The laws a fast-layer comparison runs, by name: the unit's ``baseline`` law in the host loop, the MPC
    (``mpc(forecast, measurement)`` builds one) measured with the preview of ``load`` (late by the options'
    ``forecast_error_s``), and as the options ask on the exact states and without the forecast."""
    preview = lambda t: load(np.asarray(t) - opt.forecast_error_s)  # noqa: E731
    laws = {name: HostPID(baseline).host_law(), "mpc": mpc(preview, sensor)}
    if opt.exact_state:
        laws["mpc_exact"] = mpc(preview, None)
    if opt.no_preview:
        laws["mpc_nopreview"] = mpc(None, sensor)
    return laws


def drop_variants(hardware: dict, leads: tuple[float, ...]) -> dict[str, tuple[dict, float]]:
    """Hardware and throttle-cut lead [s] of each :func:`drop_bounds` case."""
    e, g, bus = hardware["engine"], hardware["generator"], hardware["bus"]
    cases = {f"lead_{lead * 1e3:g}ms": (hardware, lead) for lead in leads}
    fast_servo = e.replace(servo_time_constant=e.servo_time_constant / 10)
    cases.update(servo_lag_div10=({**hardware, "engine": fast_servo}, 0.0),
                 inertia_x4=({**hardware, "engine": e.replace(inertia=4 * e.inertia),
                              "generator": g.replace(inertia=4 * g.inertia)}, 0.0),
                 capacitance_x10=({**hardware, "bus": bus.replace(capacitance=10 * bus.capacitance)}, 0.0))
    return cases


def drop_bounds(opt: FastLayerOptions, hardware: dict, loop: passive.LoopOptions) -> tuple[dict[str, float], dict]:
    """What bounds the overshoot when the largest pulse ends: the bus PID through a pulse to the largest
    peak, the throttle cut to zero ``lead`` before the drop (lead 0: at the edge, the most a controller
    without preview can do) for each of ``cut_leads_s``, and at the edge on hardware with the servo lag
    / 10, the rotor inertias (engine and generator) x 4, the bus capacitance x 10. Metrics
    ``fast_drop_<case>_overshoot_v`` (highest bus voltage after the drop minus the reference),
    ``_predip_v`` (reference minus the lowest in the pulse's last half) and the lowest battery current
    over all cases (``fast_drop_battery_current_min_a``: the battery's diode lets it absorb nothing),
    ``_peak_generator_current_a`` the generator current at the highest voltage (above 0: the bridge
    conducts, the bus follows the generator's EMF, which rises with the speed); the runs by case."""
    t_drop = opt.gap_s + opt.pulse_s
    load = piecewise_linear([0.0, opt.gap_s, opt.gap_s, t_drop, t_drop, t_drop + DROP_WINDOW_S],
                            [opt.base_w, opt.base_w, max(opt.peaks_w), max(opt.peaks_w), opt.base_w, opt.base_w])
    out, runs, ref = {}, {}, opt.reference_v
    for name, (hw, lead) in drop_variants(hardware, opt.cut_leads_s).items():
        topo, _, _, _, gains = passive.voltage_loop(hw, loop, ref, {"load_power": opt.design_load_w})
        start = schedule_points(topo, ref, [opt.base_w], opt.soc)[0]
        pid = HostPID(loops.bus_controller(gains, opt.period_s, opt.sensor_lag_s, ref, start.inputs["throttle_cmd"]))
        cut = lambda t, s, pid=pid, at=t_drop - lead: ([0.0], {}) if t >= at - 1e-9 else pid(t, s)  # noqa: E731
        law = HostLaw("throttle_cut", opt.period_s, pid.law.reads, pid.law.writes, cut)
        run = simulate(topo.plant, start.states, [law], {"load_power": load}, t_drop + DROP_WINDOW_S, step=opt.step_s,
                       method="backward_euler", newton_iterations=loop.newton_iterations, u0=start.inputs)
        if run.events:
            out[f"fast_drop_{name}_event"] = run.events[0].message
            continue
        runs[name], v = run, run.frame.bus_voltage
        peak = v[v.index >= t_drop].idxmax()
        out[f"fast_drop_{name}_overshoot_v"] = float(v[peak] - ref)
        out[f"fast_drop_{name}_peak_generator_current_a"] = float(run.frame.generator_current[peak])
        before = (v.index >= t_drop - opt.pulse_s / 2) & (v.index < t_drop)
        out[f"fast_drop_{name}_predip_v"] = float(ref - v[before].min())
    if runs:
        out["fast_drop_battery_current_min_a"] = float(min(r.frame.battery_current.min() for r in runs.values()))
    return out, runs


def drop_figure(runs: dict[str, SimResult], opt: FastLayerOptions):
    """Bus voltage and engine speed about the largest drop, one line per :func:`drop_bounds` case."""
    t_drop = opt.gap_s + opt.pulse_s
    fig, axes = new_figure("Fast layer: what bounds the overshoot after the largest drop", axis_label("time", "s"),
                           nrows=2, sharex=True, size_in=(8, 6))
    for name, run in runs.items():
        f = run.frame[run.frame.index >= t_drop - 0.4]
        axes[0].plot(f.index, f.bus_voltage, label=name.replace("_", " "))
        axes[1].plot(f.index, f.speed_rpm)
    axes[0].axhline(opt.reference_v, color="0.6", lw=0.8, ls="--")
    axes[0].set_ylabel(axis_label("bus voltage", "v"))
    axes[1].set_ylabel(axis_label("engine speed", "rpm"))
    axes[0].legend(fontsize=7)
    return fig


def bus_figure(runs: dict[str, SimResult], opt: Any, load: Signal, input_name: str = "throttle_cmd",
               input_label: str = axis_label("throttle command", ""), title: str = "Fast layer: pulsed load steps"):
    """Bus voltage, the input ``input_name`` and load power over the pulsed sequence, one line per controller."""
    fig, axes = new_figure(title, axis_label("time", "s"), nrows=3, sharex=True, size_in=(8, 7))
    for name, run in runs.items():
        f = run.frame
        axes[0].plot(f.index, f.bus_voltage, label=name.replace("_", " "))
        axes[1].plot(f.index, f[input_name], label=name.replace("_", " "))
    t = next(iter(runs.values())).frame.index.to_numpy()
    axes[2].plot(t, load(t), color="k")
    for v in opt.band_v:
        axes[0].axhline(v, color="0.6", lw=0.8, ls=":")
    axes[0].axhline(opt.reference_v, color="0.6", lw=0.8, ls="--")
    axes[0].set_ylabel(axis_label("bus voltage", "v"))
    axes[1].set_ylabel(input_label)
    axes[2].set_ylabel(axis_label("load power", "w"))
    axes[0].legend()
    return fig


def step_time_figure(runs: dict[str, SimResult], laws: dict[str, Any]):
    """Histogram of the wall time per controller call."""
    fig, ax = new_figure("Fast layer: time per control step", axis_label("time per call", "ms"), "calls")
    for name, run in runs.items():
        calls = run.diagnostics.get(laws[name].name, pd.DataFrame()).get("call_s", pd.Series(dtype=float)) * 1e3
        ax.hist(calls, bins=np.logspace(-2.5, 2, 60), alpha=0.5, label=name.replace("_", " "))
    ax.set_xscale("log")
    ax.legend()
    return fig
