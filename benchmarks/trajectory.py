"""Trajectory benchmark: the 6-DOF flight simulation against scipy, and the trajectory OCPs' solve times.

(a) 60 s of the hexa's closed loop (6-DOF, rotor lags, mass, sec. 5.5 cascade) through a
    1 m position step and a 10 m/s north transit: the compiled RK4 ``mapaccum`` loop of
    :class:`hybriddesign.mission.flight.Flight` at 5 ms against ``scipy.integrate.solve_ivp``
    (RK45 and LSODA, rtol 1e-6, atol 1e-8) calling the same compiled right-hand side; the
    ratio of wall times and the largest position difference.
(b) The mission OCPs with the power unit (dash mission, minimum fuel, charge-sustaining):
    the point mass at 100 and 400 nodes (Radau degree 3, and degrees 2 and 1 at 100: the fuel
    against the 400-node figure is the discretisation error) and the rigid body at 100 nodes,
    also for minimum time (plus 0.1 fuel, SoC down to 0.4, as ``trajectory_dash``), with
    :data:`hybriddesign.mission.trajectory.SOLVER_OPTIONS` (ipopt, mumps). Wall time of
    ``Problem.solve`` (solver construction included), of the whole ``optimise`` and its CPU
    time (the rigid body's include the point-mass solve it starts from), iterations, NLP size: the first
    solve, building the NLP. Then ``resolve_*``: the built :class:`~hybriddesign.mission.trajectory.MissionSolver`
    solved again for a take-off mass 0.5 kg lighter (a parameter: no new graph, derivatives or solver; same initial
    guess), wall time of ``Problem.solve``, CPU time, iterations, status. The peer, in the same run: a planar quadrotor (x, z, pitch; two rotor thrusts)
    minimum-energy transfer of 10 m in 5 s, hover to hover, in plain CasADi Opti + ipopt
    (defaults; RK4 multiple shooting, the step an SX Function mapped over the intervals) at 100
    and 400 intervals; ``ratio`` is our wall time over the peer's at the same node count.

Run: ``python -m benchmarks.trajectory [--json]``. The machine may be shared: the load
average is printed beside the times.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from benchmarks.machine import describe, table
from hybriddesign import presets
from hybriddesign.control import flight as fc
from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission import trajectory as tr

STEP, T_END = 0.005, 60.0


def parts() -> tuple[fl.Vehicle, object]:
    load = presets.load
    v = fl.Vehicle(load("airframe", "hexa-x-17in-10kg"), load("propulsor", "tmotor-mn4014-400-p17x5.8"),
                   load("engine", "zenoah-g320rc"))
    return v, load("battery", "tattu-6s-10000-25c")


def reference(t: np.ndarray) -> np.ndarray:
    """1 m up at 0 s, then a 10 m/s north transit from 20 s to 40 s (speed feed-forward only)."""
    ref = np.zeros((10, t.size))
    ref[2] = -1.0
    moving = (t >= 20.0) & (t < 40.0)
    ref[0] = 10.0 * np.clip(t - 20.0, 0.0, 20.0)
    ref[3] = np.where(moving, 10.0, 0.0)
    return ref


def flight_rows(v: fl.Vehicle) -> list[dict]:
    plant = fl.closed_loop_plant(v, fc.design_cascade(v.airframe, v.rotor_lag, STEP))
    x0 = fl.hover_state(plant, v)
    t = np.arange(int(T_END / STEP)) * STEP
    ref, wind = reference(t), np.zeros((3, t.size))
    start = time.perf_counter()
    fly = fl.Flight(plant, STEP)
    build = time.perf_counter() - start
    start = time.perf_counter()
    states, _ = fly(x0, ref, wind)
    ours = time.perf_counter() - start
    rows = [{"case": "(a) 6-DOF 60 s", "method": f"casadi RK4 mapaccum, h = {STEP * 1e3:g} ms", "build_s": f"{build:.3f}",
             "run_s": f"{ours:.3f}", "rhs_calls": 4 * t.size, "ratio": "1", "max_diff_m": "0"}]
    rhs = plant.rhs

    def f(time_s, x):
        k = min(int(time_s / STEP), t.size - 1)
        return np.asarray(rhs(x, ref[:, k], plant.p0, wind[:, k])).ravel()

    for method in ("RK45", "LSODA"):
        start = time.perf_counter()
        sol = solve_ivp(f, (0.0, t[-1] + STEP), x0, method=method, t_eval=np.append(t, t[-1] + STEP), rtol=1e-6,
                        atol=1e-8, max_step=STEP)
        wall = time.perf_counter() - start
        diff = np.max(np.abs(sol.y[0:3] - states[0:3, :sol.y.shape[1]]))
        rows.append({"case": "(a) 6-DOF 60 s", "method": f"scipy solve_ivp {method}, max_step {STEP * 1e3:g} ms",
                     "build_s": "-", "run_s": f"{wall:.3f}", "rhs_calls": sol.nfev, "ratio": f"{wall / ours:.1f}",
                     "max_diff_m": f"{diff:.2e}"})
    return rows


CASES = (("point_mass", 100, 3, "fuel"), ("point_mass", 100, 2, "fuel"), ("point_mass", 100, 1, "fuel"),
         ("point_mass", 400, 3, "fuel"), ("rigid_body", 100, 3, "fuel"), ("rigid_body", 100, 3, "time"))
RESOLVE_LIGHTER = 0.5  # kg off the take-off mass for the re-solve of the built NLP
OBJECTIVES = {"fuel": ({"fuel": 1.0}, tr.Limits()), "time": ({"time": 1.0, "fuel": 0.1}, tr.Limits(soc_final=0.4))}


def ocp_rows(v: fl.Vehicle, battery) -> list[dict]:
    mission, rows = sg.load("dash"), []
    for model, nodes, degree, goal in CASES:
        objective, limits = OBJECTIVES[goal]
        wall, cpu = time.perf_counter(), time.process_time()
        solver = tr.MissionSolver(v, battery, mission, objective, limits, nodes=nodes, degree=degree, model=model)
        result = solver.solve()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        again_cpu = time.process_time()
        again = solver.solve(mass=v.airframe.mass - RESOLVE_LIGHTER)
        again_cpu = time.process_time() - again_cpu
        rows.append({"case": f"(b) {model} OCP, min {goal}", "nodes": nodes,
                     "method": f"ipopt (mumps), Radau degree {degree}", "variables": result.size[0],
                     "constraints": result.size[1], "solve_s": result.solve_s, "optimise_s": wall, "optimise_cpu_s": cpu,
                     "iterations": result.iterations, "status": result.status,
                     "fuel_g": result.states["fuel"][-1] * 1e3, "duration_s": float(result.time[-1]),
                     "resolve_s": again.solve_s, "resolve_cpu_s": again_cpu, "resolve_iterations": again.iterations,
                     "resolve_status": again.status})
    return rows


def peer(nodes: int, mass: float = 1.0, inertia: float = 0.01, arm: float = 0.2) -> dict:
    """Planar quadrotor minimum-energy transfer (module doc) in plain CasADi Opti + ipopt."""
    opti, t_end, g = ca.Opti(), 5.0, 9.81
    X, U = opti.variable(6, nodes + 1), opti.variable(2, nodes)  # x, z, pitch, vx, vz, pitch rate; thrusts

    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 2)
    total = u[0] + u[1]
    rhs = ca.vertcat(x[3], x[4], x[5], -total * ca.sin(x[2]) / mass, total * ca.cos(x[2]) / mass - g,
                     arm * (u[1] - u[0]) / inertia)
    f = ca.Function("f", [x, u], [rhs])
    h = t_end / nodes
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    step = ca.Function("rk4", [x, u], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + f(x + h * k3, u))])
    opti.subject_to(X[:, 1:] == step.map(nodes)(X[:, :-1], U))
    opti.subject_to(X[:, 0] == 0)
    opti.subject_to(X[:, -1] == ca.vertcat(10.0, 0, 0, 0, 0, 0))
    opti.subject_to(opti.bounded(0, ca.vec(U), 2 * mass * g))
    opti.set_initial(U, mass * g / 2)
    opti.minimize(h * ca.sumsqr(U))
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
    start = time.perf_counter()
    opti.solve()
    wall = time.perf_counter() - start
    stats = opti.stats()
    return {"case": "(b) peer: planar quadrotor", "nodes": nodes, "method": "plain Opti + ipopt, RK4 shooting",
            "variables": opti.nx, "constraints": opti.ng, "solve_s": wall, "iterations": stats["iter_count"],
            "status": stats["return_status"]}


def with_ratios(rows: list[dict], peers: dict[int, dict]) -> list[dict]:
    return [{**r, "ratio": r["solve_s"] / peers[r["nodes"]]["solve_s"]} for r in rows]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the OCP rows as JSON (no 6-DOF rows)")
    args = parser.parse_args()
    v, battery = parts()
    peers = {n: peer(n) for n in (100, 400)}
    ocp = with_ratios(ocp_rows(v, battery), peers) + with_ratios(list(peers.values()), peers)
    load = os.getloadavg()
    if args.json:
        print(json.dumps({"machine": describe(), "load_average": load, "solver_options": tr.SOLVER_OPTIONS,
                          "rows": ocp}, indent=1, default=str))
        return
    print(describe())
    print(table(flight_rows(v), ["case", "method", "build_s", "run_s", "rhs_calls", "ratio", "max_diff_m"]))
    print("ratio: scipy wall time / casadi wall time; max_diff_m: largest position difference to the RK4 run")
    numbers = ("solve_s", "optimise_s", "optimise_cpu_s", "resolve_s", "resolve_cpu_s", "ratio", "fuel_g", "duration_s")
    shown = [{**r, **{k: f"{r[k]:.2f}" for k in numbers if k in r}} for r in ocp]
    print(table(shown, ["case", "nodes", "method", "variables", "constraints", "solve_s", "optimise_s", "optimise_cpu_s",
                        "iterations", "status", "resolve_s", "resolve_cpu_s", "resolve_iterations", "ratio", "fuel_g",
                        "duration_s"]))
    print(f"solver options: {tr.SOLVER_OPTIONS}; ratio: wall time / the peer's at the same nodes; "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print("targets of the missions issue: point mass at 100 nodes under 0.3 s, rigid body at 100 nodes under 3 s")


if __name__ == "__main__":
    main()
