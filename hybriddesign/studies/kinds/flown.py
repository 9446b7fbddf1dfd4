"""Missions for the power-train kinds from the flight models: flown by the 6-DOF closed loop or trajectory-optimised.

A mission of ``hybriddesign/data/missions`` (its hovers stretched to a set length) is flown by
the 6-DOF model and its bus power sampled into a :class:`hybriddesign.sim.harness.Mission`
(:func:`flown_mission`); :func:`optimised_missions` optimises it with the power split (the
mission kind's OCP) and flies the optimum beside the same waypoints at constant speed. The
``mpc_vs_pid`` and ``mpc_semi_active`` kinds fly their power units through these.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hybriddesign.mission import flight as fl, segments as sg, trajectory as tr
from hybriddesign.models.constants import GRAVITY
from hybriddesign.sim import harness
from hybriddesign.studies.kinds import mission as mk
from hybriddesign.studies.registry import RunContext


def stretched(plan: sg.Mission, duration: float, step: float) -> sg.Mission:
    """``plan`` with its hovers lengthened in proportion so that it lasts ``duration`` [s] (as is if longer)."""
    length = step * sum(n for *_, n in sg.plan(plan, step))
    hover = sum(s.duration for s in plan.segments if s.kind == "hover")
    if length >= duration:
        return plan
    if hover <= 0:
        raise ValueError(f"flown mission {plan.name}: lasts {length:.0f} s and has no hover to stretch to "
                         f"flown_duration_s = {duration:g} s")
    factor = 1.0 + (duration - length) / hover
    return replace(plan, segments=tuple(replace(s, duration=factor * s.duration) if s.kind == "hover" else s
                                        for s in plan.segments))


def flown_mission(hardware, name: str, duration: float, efficiency: float, step: float = 0.005,
                  window: float = 0.1) -> harness.Mission:
    """Mission ``name`` (its hovers stretched to ``duration`` [s], plus the ``window`` the averaging loses) flown by
    the 6-DOF closed loop (generator-rectifier ``efficiency`` for its fuel); its bus power in ``window`` means
    (braking clipped to 0 W) and its height."""
    plan = stretched(sg.load(name), duration + window, step)
    vehicle = fl.Vehicle(hardware["airframe"], hardware["propulsor"], hardware["engine"], efficiency)
    return _sampled(f"flown_{name}", sg.fly_mission(vehicle, plan, step=step), window,
                    f"hybriddesign/data/missions/{name}.toml flown by the 6-DOF model")


def _sampled(name: str, flown: sg.FlownMission, window: float, source: str,
             start_power: float | None = None) -> harness.Mission:
    """A flown mission's bus power in ``window`` means (braking clipped to 0 W) and its height as a harness mission."""
    load = flown.load_power(window)
    height = np.interp(load["time_s"], flown.series["time_s"], -flown.series["z_m"])
    return harness.from_samples(name, load["time_s"], load["power_w"], height, source, start_power)


def hovers_slowed(legs: list, plan: sg.Mission, longer: sg.Mission, step: float) -> list:
    """The references ``legs`` of ``plan`` (:func:`trajectory.references`) with each hover leg slowed in time to
    last as long as in ``longer`` (the same segments, hovers longer): positions resampled, speeds and
    accelerations scaled by the time factor and its square."""
    out = []
    for (mass_change, ref), short, long in zip(legs, plan.segments, longer.segments):
        n = max(1, round(long.duration / step))
        if short.kind != "hover" or n <= ref.shape[1]:
            out.append((mass_change, ref))
            continue
        factor = n / ref.shape[1]
        slow = np.array([np.interp(np.arange(n) / factor, np.arange(ref.shape[1]), row) for row in ref])
        slow[3:6] /= factor
        slow[6:9] /= factor**2
        out.append((mass_change, slow))
    return out


def optimised_missions(hardware, opt, name: str, ctx: RunContext, window: float = 0.1
                       ) -> tuple[dict[str, harness.Mission], dict[str, float]]:
    """Mission ``name`` optimised with the power split (:func:`mission.optimum`) and flown by the 6-DOF model as
    ``optimised_<name>``, and its waypoints at the mission's constant speeds flown by the same vehicle and
    cascade as ``constant_speed_<name>``; both with the same hovers, stretched so that the shorter flight lasts
    ``opt.flown_duration_s``; the power unit starts at the steady state of the hover power (the optimum's take-off
    draws up to 2.7 kW, more than the unit holds). With the figures of the OCP and the flights (no missions if the
    OCP fails). ``opt``: the kind's options (``trajectory_options``, ``flown_duration_s``)."""
    topt = opt.trajectory_options(name)
    h, plan, step = mk.in_air(hardware, topt.altitude_m, topt.temperature_offset_k), sg.load(name), topt.step_s
    v, best, cascade = mk.optimum(h, topt, plan, ctx)
    figures = {f"optimised_{name}_{k}": value for k, value in (
        ("converged", float(best.success)), ("solver_status", best.status), ("solve_time_s", best.solve_s),
        ("ocp_fuel_g", 1e3 * best.states["fuel"][-1]))}
    if not best.success:
        return {}, figures
    shorter = max(0.0, step * sum(n for *_, n in sg.plan(plan, step)) - float(best.time[-1]))
    longer = stretched(plan, opt.flown_duration_s + window + shorter, step)
    with ctx.stage("6-DOF flights"):
        flights = {"optimised": sg.fly_references(v, hovers_slowed(tr.references(best, plan, step), plan, longer, step),
                                                  plan.wind, step, cascade),
                   "constant_speed": sg.fly_mission(v, longer, cascade, step)}
    source = f"hybriddesign/data/missions/{name}.toml flown by the 6-DOF model"
    hover = float(fl.thrust_power(v, v.airframe.mass * GRAVITY))
    missions = {f"{k}_{name}": _sampled(f"{k}_{name}", f, window, f"{source} ({k.replace('_', ' ')})", hover)
                for k, f in flights.items()}
    for k, f in flights.items():
        figures.update({f"{k}_{name}_tracking_error_max_m": f.tracking_error, f"{k}_{name}_flight_fuel_g": 1e3 * f.fuel,
                        f"{k}_{name}_duration_s": missions[f"{k}_{name}"].duration})
    return missions, figures
