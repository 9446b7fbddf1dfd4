"""Closed-loop simulation benchmark: wall time and real-time factor.

(a) 600 s of the passive topology (Zenoah G320RC, Maytech generator, 12S pack, 48 V
    bus) under a mission-like load profile, bus-voltage PID on the throttle
    (damping optimum, eq. 5.9-5.15) at 10 ms; aim >= 1000x real time.
(b) 10 s of the semi-active topology (4 buck converters, 24 V bus) with the bus PID
    on the throttle (rectifier side) and the centralised load-sharing PI on the
    converters' voltage reference (eq. 5.17-5.21) at 1 ms; aim faster than real time.

Run: ``python -m benchmarks.simulation``. Each row names the integrator settings.
``--json`` prints the end-to-end real-time factors (set-up and compilation included,
cold and warm kernel cache, JIT and optimisation level chosen by ``simulate``; medians
of ``--repeat`` runs, wall and CPU seconds, compiler processes included), the ratio
against the same passive mission as a per-step scipy BDF loop, and the profile of each
case: integrator, step, step count, Newton iterations, the largest scaled step residual of the
run, instructions per step, kernel CPU
per step and per instruction, library size and compiler (``<case>_<key>``), and per run
kind (cold, compile_run, warm) the CPU seconds of set-up (plant, steady state, design),
tracing the kernel, compilation, the run and its part in the kernel, and the Python
time per output sample.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.machine import describe, load_average, table
from hybriddesign import presets
from hybriddesign.control import damping_optimum as do
from hybriddesign.control import loops
from hybriddesign.control.pid import PIDGains, coefficients, pid_law
from hybriddesign.powertrain import topologies as T
from hybriddesign.sim import cache, metrics, profiles
from hybriddesign.sim.profiles import sample
from hybriddesign.control.laws import TracedLaw, pid_controller
from hybriddesign.sim import simulate as sim
from hybriddesign.sim.simulate import cpu_s, simulate

NO_LOAD = {"load_current": 0.0, "load_conductance": 0.0}


def parts():
    load = presets.load
    return dict(engine=load("engine", "zenoah-g320rc"), generator=load("generator", "maytech-mto6374-170"),
                rectifier=load("rectifier", "three-phase-schottky-bridge"))


def bus_pid_gains(p, point, bus, period):
    """Bus-voltage loop gains at the plant's operating point (process of eq. 5.5-5.8).

    The damping-optimum PI on the integrator with all lags summed (eq. 5.30-5.32):
    the closed-form PID of eq. 5.11-5.13 limit-cycles with this hardware (see
    :mod:`hybriddesign.control.loops`).
    """
    process = loops.bus_process({**p, "bus": bus}, point, lags=(period,))
    return loops.bus_gains(loops.bus_voltage_design(process, "pi_summed", do.OPTIMAL), period)


MISSION = {  # time_s, bus power_w: take-off, climb, cruise, hover with a payload drop, descent, landing
    "time_s": [0, 5, 20, 25, 200, 205, 400, 401, 550, 560, 600],
    "power_w": [300, 1500, 1500, 1100, 1100, 1400, 1400, 900, 900, 500, 300],
}


def passive_setup(period: float = 0.01):
    """``(plant, x0, pid, profile, u0)`` of the passive mission."""
    p = parts()
    topo = T.passive(**p, battery=presets.load("battery", "lipo-12s-10000-25c"),
                     bus=presets.load("bus", "thesis-passive-48v"))
    point = topo.steady_state({"throttle_cmd": 0.3}, {"load_power": 300.0},
                              soc=0.8, targets={"bus_voltage": 48.0}, solve_for=["throttle_cmd"])
    gains = bus_pid_gains(p, point, presets.load("bus", "thesis-passive-48v"), period)
    pid = pid_controller("bus_pid", gains, period, "bus_voltage", "throttle_cmd", reference=48.0,
                         integral=point.inputs["throttle_cmd"])
    profile = {"load_power": profiles.mission_power(MISSION)}  # the ESCs draw their power at any bus voltage
    return topo.plant, point.states, pid, profile, point.inputs


def passive_case(period: float = 0.01, **integrator):
    plant, x0, pid, profile, u0 = passive_setup(period)
    return simulate(plant, x0, [pid], profile, 600.0, step=period, u0=u0,
                    limits={"bus_voltage": (30.0, 60.0)}, **integrator)


def passive_scipy_bdf(period: float = 0.01, t_end: float = 600.0):
    """The passive mission as a per-step loop: the PID in Python, ``solve_ivp(BDF)`` over each step.

    Returns the final states (by name) and the wall and CPU times [s], set-up included.
    """
    from scipy.integrate import solve_ivp

    start, cpu = time.perf_counter(), cpu_s()
    plant, x0, pid, profile, u0 = passive_setup(period)
    x, p = plant.pack("states", x0), plant.p0
    t = np.arange(int(round(t_end / period)) + 1) * period
    d = sample({**plant.defaults, **profile}, plant.disturbances, t)
    u = plant.pack("inputs", u0)
    k = plant.inputs.index("throttle_cmd")
    rhs = lambda _, xs, n: np.asarray(plant.rhs(xs, u, p, d[:, n])).ravel()  # noqa: E731
    jac_fn = plant.rhs.jacobian()
    jac = lambda _, xs, n: np.asarray(jac_fn(xs, u, p, d[:, n], 0)[0])  # noqa: E731  d rhs / d x
    bus = plant.outputs.index("bus_voltage")
    state = pid.initial([float(plant.output(x, u, p, d[:, 0])[bus])])
    for n in range(t.size - 1):
        outs, state = pid.update(list(state), [float(plant.output(x, u, p, d[:, n])[bus])])
        u[k] = float(outs[0])
        x = solve_ivp(rhs, (t[n], t[n + 1]), x, method="BDF", jac=jac, args=(n,), rtol=1e-6, atol=1e-8).y[:, -1]
    return dict(zip(plant.states, x)), time.perf_counter() - start, cpu_s() - cpu


def semi_active_case(period: float = 1e-3, **integrator):
    p = parts()
    bus_in, bus_dc = presets.load("bus", "thesis-passive-48v"), presets.load("bus", "thesis-semiactive-24v")
    conv = presets.load("dcdc", "ap-d5830a")
    topo = T.semi_active(**p, converter=conv, battery=presets.load("battery", "tattu-6s-10000-25c"),
                         bus_in=bus_in, bus_dc=bus_dc)
    refs = {f"converter_ref_{k}": 25.0 for k in range(1, 5)}
    load = {"load_current": 15.0, "load_conductance": 0.0}
    point = topo.steady_state({"throttle_cmd": 0.3, **refs}, load, soc=0.8,
                              targets={"input_voltage": 48.0}, solve_for=["throttle_cmd"])
    bus = pid_controller("bus_pid", bus_pid_gains(p, point, bus_in, 10 * period), 10 * period,
                         "input_voltage", "throttle_cmd", reference=48.0, integral=point.inputs["throttle_cmd"])
    sharing = load_sharing(conv, bus_dc, period, v_ref=24.0, offset=25.0)
    profile = {"load_current": profiles.step(5.0, 15.0, 30.0), "load_conductance": 0.0}
    return simulate(topo.plant, point.states, [bus, sharing], profile, 10.0, step=period, u0=point.inputs,
                    limits={"bus_voltage": (15.0, 30.0), "input_voltage": (20.0, 60.0)}, **integrator)


def load_sharing(conv, bus_dc, period, v_ref, offset):
    """Centralised load-sharing PI (eq. 5.17-5.21) writing one reference to all four converters."""
    design = loops.load_sharing_pi(loops.LoadSharingProcess(
        converter_lag=conv.time_constant, diode_resistance=bus_dc.diode_resistance,
        capacitance=bus_dc.total_capacitance, converters=4, sensor_lag=period))
    gains = PIDGains.from_design(design, u_min=-5.0, u_max=5.0)
    writes = tuple(f"converter_ref_{k}" for k in range(1, 5))
    values = (v_ref, offset, *coefficients(gains, period))

    def update(state, signals, parameters=values):
        u, nxt = pid_law(gains, period, state, parameters[0], signals[0], values=parameters[2:])
        return [parameters[1] + u] * 4, list(nxt)

    return TracedLaw("load_sharing", period, ("bus_voltage",), writes, 3, update,
                     lambda signals: [0.0, 0.0, v_ref - signals[0]], values)


PASSIVE = [  # integrator settings, the first is the reference the others are compared with
    dict(method="cvodes", rtol=1e-8),
    dict(method="radau2"),
    dict(method="backward_euler", newton_iterations=3, jit=True),
    dict(method="radau2", newton_iterations=3, jit=True),
]
SEMI_ACTIVE = [
    dict(method="radau2"),
    dict(method="backward_euler", newton_iterations=3, jit=True),
    dict(method="radau2", newton_iterations=3, jit=True),
]


def row(case, simulated_s, run, reference=None):
    s = run.settings
    newton = "rootfinder" if s["newton_iterations"] is None else f"{s['newton_iterations']} it"
    integrator = s["method"] if s["method"] in ("cvodes", "idas") else f"{s['method']} ({newton})"
    out = {
        "case": case, "integrator": integrator, "step_ms": f"{s['step_s'] * 1e3:g}", "jit": s["jit"],
        "steps": len(run.frame) - 1, "build_s": f"{s['build_s']:.2f}", "run_s": f"{s['run_s']:.3f}",
        "realtime_x": f"{simulated_s / s['run_s']:.0f}", "events": len(run.events),
        "notes": s["notes"],
    }
    if reference is not None:
        n = min(len(run.frame), len(reference.frame))
        for column, unit in (("bus_voltage", "v"), ("speed_rpm", "rpm")):
            error = (run.frame[column].iloc[:n] - reference.frame[column].iloc[:n]).abs().max()
            out[f"max_err_{column}_{unit}"] = f"{error:.2g}"
    return out


def cases(label: str, horizon: float, case, settings_list) -> tuple[list[dict], object]:
    """One row per integrator setting; errors against the first run, which is returned."""
    rows, reference = [], None
    for settings in settings_list:
        run = case(**settings)
        rows.append(row(label, horizon, run, reference))
        reference = reference or run
    return rows, reference


@contextlib.contextmanager
def kernel_cache(folder: Path):
    """The kernel cache in ``folder`` for the duration of the block."""
    saved = os.environ.get(cache.ENV)
    os.environ[cache.ENV] = str(folder)
    try:
        yield
    finally:
        os.environ.pop(cache.ENV) if saved is None else os.environ.__setitem__(cache.ENV, saved)


def _timed(case, jit, integrator) -> tuple[float, float, dict]:
    """Wall and CPU seconds of one run and its settings, as a fresh process would run it (no kernel history)."""
    cache.SAVED.clear()
    start, cpu = time.perf_counter(), cpu_s()
    run = case(**integrator, jit=jit)
    return time.perf_counter() - start, cpu_s() - cpu, {**run.settings, "rows": len(run.frame)}


PROFILE = ("trace_cpu_s", "compile_cpu_s", "run_cpu_s", "kernel_cpu_s")


def _profile(label: str, timings: list) -> dict:
    """Medians of a run kind's CPU profile: set-up (plant, steady state, design), tracing, compilation,
    kernel, Python per output sample."""
    settings = [t[2] for t in timings]
    out = {f"{label}_{k}": statistics.median(s[k] for s in settings) for k in PROFILE}
    out[f"{label}_setup_cpu_s"] = statistics.median(t[1] - sum(t[2][k] for k in PROFILE[:3]) for t in timings)
    out[f"{label}_python_us_per_sample"] = statistics.median(
        1e6 * (s["run_cpu_s"] - s["kernel_cpu_s"]) / s["rows"] for s in settings)
    return out


def kernel_profile(settings: dict, folder: Path) -> dict:
    """What one step costs: integrator, step count, instructions, kernel CPU per step and per instruction,
    the compiled library's size and the compiler."""
    steps = settings["rows"] - 1
    libraries = sorted(folder.glob("*.so"))
    return {"method": settings["method"], "step_s": settings["step_s"], "steps": steps,
            "substeps": settings["substeps"], "newton_iterations": settings["newton_iterations"],
            "residual_max": settings["residual_max"],
            "instructions_per_step": settings["instructions"],
            "kernel_us_per_step": 1e6 * settings["kernel_cpu_s"] / steps,
            "kernel_ns_per_instruction": 1e9 * settings["kernel_cpu_s"] / steps / settings["instructions"],
            "library_kb": libraries[0].stat().st_size / 1e3 if libraries else None,
            "compiler": " ".join(cache.compiler()[1:])}


def end_to_end(case, horizon: float, repeat: int, **integrator) -> dict:
    """Wall and CPU times [s] and real-time factors of ``case``, set-up and compilation included, and the profile.

    Cold: each of ``repeat`` runs in an empty kernel cache, JIT and flags chosen by
    ``simulate``; then one ``jit=True`` run fills a cache (``compile_run``); warm:
    ``repeat`` runs choosing again, now with that kernel cached. Medians.
    """
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        runs = {"cold": [], "compile_run": [], "warm": []}
        for i in range(repeat):
            with kernel_cache(Path(tmp) / f"cold-{i}"):
                runs["cold"].append(_timed(case, None, integrator))
        with kernel_cache(Path(tmp) / "warm"):
            runs["compile_run"].append(_timed(case, True, integrator))
            runs["warm"] += [_timed(case, None, integrator) for _ in range(repeat)]
        out.update(kernel_profile(runs["warm"][-1][2], Path(tmp) / "warm"))
    for label, timings in runs.items():
        out[f"{label}_s"] = statistics.median(t[0] for t in timings)
        out[f"{label}_cpu_s"] = statistics.median(t[1] for t in timings)
        out[f"{label}_flags"] = " ".join(timings[-1][2]["flags"]) or "virtual machine"
        out.update(_profile(label, timings))
    out["cold_realtime_x"], out["warm_realtime_x"] = horizon / out["cold_s"], horizon / out["warm_s"]
    out["cold_cpu_realtime_x"], out["warm_cpu_realtime_x"] = horizon / out["cold_cpu_s"], horizon / out["warm_cpu_s"]
    return out


BDF_HORIZON_S = 2.0  # the scipy loop takes ~20 ms a step: its rate is measured on the mission's start


def summary(repeat: int) -> dict:
    """The headline numbers as one flat dict (``--json``)."""
    fixed = dict(method="radau2", newton_iterations=3)
    passive = end_to_end(passive_case, 600.0, repeat, **fixed)
    semi = end_to_end(semi_active_case, 10.0, repeat, **fixed)
    _, bdf_s, bdf_cpu_s = passive_scipy_bdf(t_end=BDF_HORIZON_S)
    out = {f"passive_{k}": v for k, v in passive.items()} | {f"semi_active_{k}": v for k, v in semi.items()}
    ratio = (bdf_s / BDF_HORIZON_S) / (passive["warm_s"] / 600.0)  # per simulated second
    cpu_ratio = (bdf_cpu_s / BDF_HORIZON_S) / (passive["warm_cpu_s"] / 600.0)
    return {**out, "passive_scipy_bdf_horizon_s": BDF_HORIZON_S, "passive_scipy_bdf_s": bdf_s,
            "passive_vs_scipy_bdf_ratio": ratio, "passive_vs_scipy_bdf_cpu_ratio": cpu_ratio, "runs": repeat,
            "load_average": load_average()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the end-to-end headline numbers as one JSON object")
    parser.add_argument("--repeat", type=int, default=3, help="runs whose median --json reports")
    args = parser.parse_args(argv)
    if args.json:
        print(json.dumps(summary(args.repeat), indent=1))
        return
    print(describe())
    rows, reference = cases("(a) passive 600 s", 600.0, passive_case, PASSIVE)
    f = reference.frame
    print(f"(a) mission: {metrics.fuel_used(f)}, {metrics.soc(f)}, bus {f['bus_voltage'].min():.2f}-"
          f"{f['bus_voltage'].max():.2f} V, events {reference.events}")
    semi_rows, reference = cases("(b) semi-active 10 s", 10.0, semi_active_case, SEMI_ACTIVE)
    rows += semi_rows
    f = reference.frame
    print(f"(b) load step 15 -> 30 A at 5 s: {metrics.dip(f, 'input_voltage', 5.0)} (rectifier side), "
          f"{metrics.recovery_time(f, 'input_voltage', 5.0, 48.0, 0.5)}, "
          f"DC bus {f['bus_voltage'].iloc[4000:].min():.3f}-{f['bus_voltage'].iloc[4000:].max():.3f} V")
    notes = sorted({n for r in rows for n in r.pop("notes", [])})
    print(table(rows, ["case", "integrator", "step_ms", "jit", "steps", "build_s", "run_s", "realtime_x", "events",
                       "max_err_bus_voltage_v", "max_err_speed_rpm_rpm"]))
    print("max_err: against the first row of each case (cvodes rtol 1e-8; radau2 with the rootfinder)")
    for n in notes:
        print("note:", n)


if __name__ == "__main__":
    main()
