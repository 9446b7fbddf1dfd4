"""The semi-active unit's fast (bus-regulation) layer: the MPC on the converters' shared reference with load
preview against the damping-optimum load-sharing PI (the passive unit's is :mod:`.bus_layer`).

The plant is the bus side, :func:`hybriddesign.powertrain.topologies.semi_active_bus` (fig. 5.10: four
converters as closed-loop lags (eq. 4.8) behind ``R_o`` and their diodes with their current limit, the 6S
battery behind its diode, the bus capacitor, the load), with the rig's bus-voltage sensor
(``rigs.with_sensor_lags``), backward Euler at ``steps_per_sample`` steps a sample. Not the full
semi-active plant: a converter's output follows its reference by its own lag whatever its input voltage
(:func:`hybriddesign.models.dcdc.closed_loop_rhs`), so the engine side reaches the 24 V bus only if the
rectifier-side voltage leaves the converters' input range, a matter of the rectifier-side loop on the
engine's slower time scale (its servo lag and inertia); the milliseconds are the converters', the bus
capacitor's and the battery diode's.

Both controllers sample at ``period_s`` (default the rig's; the PI designed for it by eq. 5.17-5.21,
ratios 0.5 as :mod:`.kinds.mpc_semi_active` builds it) through the same pulsed sequence as the passive
layer's (:func:`.bus_layer.pulses`: ``base_w`` up to each of ``peaks_w``, the last near the converters'
current limit, 4 x 25 A at 24 V = 2.4 kW). The MPC (:class:`hybriddesign.control.mpc.bus.BusMPC` with
:func:`~hybriddesign.control.mpc.bus.sharing_actuator`) predicts on the shared-reference plant
(``rigs.shared_reference``), reads what the PI reads, the bus voltage behind the rig's sensor, plus SoC and
load power, estimates the rest (``fast_semi_mpc_*``); on the exact states ``fast_semi_mpc_exact_*``;
without the forecast ``fast_semi_mpc_nopreview_*``; the PI ``fast_semi_pi_*``. Figures per controller as
:func:`.bus_layer.edge_figures` (the effort the reference travel in V), :func:`.bus_layer.timing` and for an
MPC :func:`.bus_layer.mpc_calls`; ``pre_rise_v``, the highest bus voltage over the preview span before a load
rise minus the reference (what the preview pays for its smaller dip); and what could bound the dip:
``battery_peak_a`` (the battery's highest current: it carries only once the bus falls below its diode's
onset, ``battery_onset_v``), ``converter_peak_a`` (the highest converter current, against the limit),
``reference_peak_v`` (the highest reference, against the rig's ``reference_max``) and ``fast_semi_droop_v``
(:func:`droop`, the converters' droop over the largest step).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pydantic

from hybriddesign.control import loops
from hybriddesign.control.mpc.bus import BusMPC, BusWeights, schedule_points, sharing_actuator
from hybriddesign.control.mpc.bus_estimator import Measurement
from hybriddesign.powertrain import rigs, topologies
from hybriddesign.sim.simulate import SimResult, simulate
from hybriddesign.studies.bus_layer import (RunOptions, bus_figure, comparison_laws, edge_figures, held_level,
                                            mpc_calls, pulses, step_time_figure, timing)

CONVERTERS = 4
SENSED = ("bus_voltage_measured", "soc")  # what the load-sharing PI's rig measures, and the battery management


class SemiFastOptions(RunOptions):
    """Options of :func:`semi_fast_comparison` (hardware: the ``mpc_semi_active`` kind's converter, battery,
    24 V bus and load-sharing rig) beside the shared :class:`.bus_layer.RunOptions`."""

    reference_v: float = pydantic.Field(24.0, gt=20, lt=26, description="bus voltage reference (thesis: 24 V)")
    battery_onset_v: float = pydantic.Field(
        23.3, gt=20, lt=26, description="bus voltage below which the battery diode conducts (fig. 5.10); sets the SoC")
    base_w: float = pydantic.Field(480.0, ge=0, description="load between the pulses (20 A at 24 V)")
    peaks_w: tuple[float, ...] = pydantic.Field(
        (1200.0, 1800.0, 2300.0), min_length=1, description="pulse loads (the converters carry 2.4 kW at 24 V)")
    pulse_s: float = pydantic.Field(0.05, gt=0, description="length of each pulse")
    gap_s: float = pydantic.Field(0.05, gt=0, description="time at base_w before each pulse and after the last")
    period_s: float | None = pydantic.Field(
        None, gt=0, le=0.01, description="sample time of both controllers (None: the rig's; the PI designed for it)")
    steps_per_sample: int = pydantic.Field(4, ge=1, le=20, description="simulation steps per sample (backward Euler)")
    horizon: int = pydantic.Field(10, ge=1, le=200, description=(
        "MPC horizon [samples] (10: five converter lags; 20 gives the same dip at 1.2x the step time)"))
    band_v: tuple[float, float] = pydantic.Field((23.5, 24.5), description="soft bus-voltage band of the MPC")
    effort_weight: float = pydantic.Field(1.0, gt=0, description=(
        "MPC weight on (r_k - r_k-1)^2 per V^2 of error (0.1 to 10 measured: dip 0.30 to 0.26 V, 1 the knee)"))
    slack_weight: float = pydantic.Field(30.0, gt=0, description="MPC weight on band violation (linear, squared)")
    schedule_w: tuple[float, ...] = pydantic.Field(tuple(np.arange(300.0, 2400.0, 300.0)), min_length=1,
                                                   description="loads of the MPC's linearisation points")
    band_figure_v: float = pydantic.Field(0.05, gt=0, description="band of the recovery and settling figures")


def semi_fast_comparison(options: Mapping[str, Any] | SemiFastOptions, hardware: Mapping[str, Any],
                         settings: Mapping[str, Any] | None = None) -> tuple[dict[str, float], list]:
    """Metrics ``fast_semi_{mpc,pi}_*`` (and the MPC's variants) on the pulsed load steps and the figures as
    ``(name, Figure)`` pairs; ``hardware`` maps ``converter``, ``battery``, ``bus_dc``, ``rig`` to parameter sets,
    ``settings`` go to the MPC's OSQP. A run that stops early reports its event as ``fast_semi_c_event``."""
    opt = options if isinstance(options, SemiFastOptions) else SemiFastOptions(**options)
    conv, battery, bus = hardware["converter"], hardware["battery"], hardware["bus_dc"]
    rig = hardware["rig"] if opt.period_s is None else hardware["rig"].replace(sample_time=opt.period_s)
    topo = topologies.semi_active_bus(conv, battery, bus, CONVERTERS, rig.input_voltage)
    shared, lag = rigs.shared_reference(topo), {"bus_voltage": rig.sensor_lag}
    plant, model = rigs.with_sensor_lags(topo.plant, lag), rigs.with_sensor_lags(shared.plant, lag)
    soc, actuator = rigs.onset_soc(battery, bus, opt.battery_onset_v), sharing_actuator(conv, bus, rig, CONVERTERS)
    start, *points = [rigs.sensed_point(p, lag) for p in
                      schedule_points(shared, opt.reference_v, (opt.base_w, *opt.schedule_w), soc, actuator)]
    load, edges, t_end = pulses(opt)
    levels = [held_level(shared, opt.reference_v, float(load(t)), soc, actuator) for t in edges]
    design = loops.load_sharing_design(conv, bus, rig, CONVERTERS, (0.5, 0.5))
    pi = lambda: loops.load_sharing_controller(design, rig, CONVERTERS, opt.reference_v,  # noqa: E731
                                               start.inputs["converter_ref"])
    weights = BusWeights(opt.reference_v, *opt.band_v, effort=opt.effort_weight, slack=opt.slack_weight)
    sensor = Measurement(None, outputs=SENSED, shaft=None)
    mpc = lambda forecast, measurement: BusMPC(  # noqa: E731
        model, points, rig.sample_time, opt.horizon, weights, pi(), forecast=forecast, settings=settings,
        measurement=measurement, actuator=actuator).host_law()
    laws = comparison_laws("pi", pi(), mpc, load, sensor, opt)
    u0 = dict.fromkeys(actuator.writes, start.inputs["converter_ref"])
    out, runs = {}, {}
    for name, law in laws.items():
        run = simulate(plant, start.states, [law], {"load_power": load, "load_current": 0.0, "load_conductance": 0.0},
                       t_end, step=rig.sample_time / opt.steps_per_sample, method="backward_euler",
                       newton_iterations=8, u0=u0)
        runs[name] = run
        if run.events:
            out[f"fast_semi_{name}_event"] = run.events[0].message
            continue
        figures = run_figures(run, law.name, opt, rig.sample_time, edges, levels, t_end)
        out.update({f"fast_semi_{name}_{k}": v for k, v in figures.items()})
    out["fast_semi_droop_v"] = droop(conv, bus, opt, CONVERTERS)
    figs = [("fast_semi_bus", bus_figure(runs, opt, load, "converter_ref_1", "converter reference [V]",
                                         "Fast layer, semi-active unit: pulsed load steps")),
            ("fast_semi_step_time", step_time_figure(runs, laws))]
    return out, figs


def droop(converter, bus, opt: SemiFastOptions, n: int) -> float:
    """The converters' droop over the largest step: the rise of their EMF (all ``n`` sharing, the battery
    idle, :func:`rigs.converter_reference`) that holds the bus at the reference from ``base_w`` to the highest
    peak. Without preview the bus sags by about this much at the edge, before the EMF moves by its lag
    (eq. 4.8); NaN beyond the converters' current limit."""
    current = lambda p: p / opt.reference_v / n  # noqa: E731
    if not current(max(opt.peaks_w)) < converter.current_limit:
        return float("nan")
    low, high = (rigs.converter_reference(converter, bus, opt.reference_v, current(p))
                 for p in (opt.base_w, max(opt.peaks_w)))
    return float(high - low)


def run_figures(run: SimResult, law: str, opt: SemiFastOptions, period: float, edges: list[float],
                levels: list[float], t_end: float) -> dict[str, float]:
    """One run's figures (module doc)."""
    f = run.frame
    currents = f[[f"converter_current_{k}" for k in range(1, CONVERTERS + 1)]]
    out = {**edge_figures(run, edges, levels, t_end, opt.band_figure_v, opt.reference_v, opt.horizon * period,
                          "converter_ref_1"), **timing(run, law),
           "battery_peak_a": float(f.battery_current.max()), "converter_peak_a": float(currents.max().max()),
           "reference_peak_v": float(f.converter_ref_1.max())}
    before = [f.bus_voltage[(f.index >= t - opt.horizon * period) & (f.index < t)].max() for t in edges[::2]]
    out["pre_rise_v"] = float(max(before) - opt.reference_v)
    return {**out, **mpc_calls(run.diagnostics[law])} if "fallback" in run.diagnostics[law] else out


def note(metrics: Mapping[str, float], options: Mapping[str, Any] | SemiFastOptions) -> str:
    """The fast layer's figures as a study note: one row per controller run, the droop bound beside."""
    opt = options if isinstance(options, SemiFastOptions) else SemiFastOptions(**options)
    peaks = ", ".join(f"{p:g}" for p in opt.peaks_w)
    lines = [f"Fast layer on the bus side ({CONVERTERS} converters, battery diode onset {opt.battery_onset_v:g} V): "
             f"load power {opt.base_w:g} W with pulses to {peaks} W of {1e3 * opt.pulse_s:g} ms, the MPC over "
             f"{opt.horizon} samples of preview on the converters' shared reference against the load-sharing PI. "
             f"The converters' droop over the largest step, {metrics['fast_semi_droop_v']:.3f} V, is about the sag "
             "at the edge before their EMF moves (by its lag, eq. 4.8) and bounds the dip without preview; with "
             "preview the MPC raises the bus before the edge (pre-rise) and splits it.", "",
             "| controller | worst dip V | pre-rise V | overshoot V | recovery ms | settling ms | effort V | "
             "step median ms | step p99 ms |", "|---|---|---|---|---|---|---|---|---|"]
    for c in ("pi", "mpc", "mpc_exact", "mpc_nopreview"):
        m = {k.removeprefix(f"fast_semi_{c}_"): v for k, v in metrics.items() if k.startswith(f"fast_semi_{c}_")}
        if "event" in m:
            lines.append(f"| {c} | {m['event']} |")
        elif m:
            lines.append(f"| {c} | {m['worst_dip_v']:.3f} | {m['pre_rise_v']:.3f} | {m['overshoot_v']:.3f} | "
                         f"{1e3 * m['recovery_s']:.2f} | {1e3 * m['settling_s']:.2f} | {m['effort']:.2f} | "
                         f"{m['step_median_ms']:.3f} | {m['step_p99_ms']:.3f} |")
    return "\n".join(lines)
