"""Energy-management MPC: step times at a 50-step horizon and SoC-corrected fuel, against the targets.

    python -m benchmarks.mpc [--steps 1140] [--horizon 50] [--fuel] [--duration 1200] [--json]

(a) Step times: ``mpc_qp`` (LTV-QP, one OSQP QP per call) and ``mpc_nl`` (SQP, QPs by OSQP),
    built as the ``mpc_vs_pid`` study builds them (its default options: co-state terminal
    value to the mission's end, offset-free tracking: its bias stays 0 on the model), in closed loop on their own
    quasi-static model (1 s steps, the pulsed 1300/2400 W mission from 60 s to its end),
    so the figures are the controllers' alone: wall and CPU time per call
    (median, p99, max), OSQP's own time and its median share of the call, iterations, fallbacks. Peers in the same run:
    the same NLP by ipopt (``optim.Problem``) and the same QP by cvxpy/CLARABEL; ratio of
    medians. Targets: QP median < 0.5 ms, NMPC median < 2 ms. A third peer, stepped call by
    call alternately with ``mpc_qp`` on the same mission: the same controller with OSQP
    re-running its own equilibration on every ``P``/``A`` update (OSQP's default scaling)
    instead of the energy QP's scales fixed at the first QP (and warm-started in ``x`` only).
(b) ``--fuel``: the ``mpc_vs_pid`` study's five controllers on the full plant through the
    three missions; SoC-corrected fuel of each MPC against PID, rules and DP (target:
    each MPC <= PID and rules, within 2 % of DP, no limit violated).

The machine is shared: every time is printed with the load average beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import osqp

from benchmarks.machine import describe, table
from hybriddesign import presets
from hybriddesign.control import loops
from hybriddesign.control.mpc import units
from hybriddesign.control.mpc.ltv import LinearMPC
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel
from hybriddesign.control.mpc.nmpc import NonlinearMPC
from hybriddesign.control.mpc.qp import OSQP_SETTINGS, solve_cvxpy
from hybriddesign.sim import harness
from hybriddesign.studies.kinds import mpc as kind

TARGETS_MS = {"mpc_qp": 0.5, "mpc_nl": 2.0}
ROLES = ("engine", "generator", "rectifier", "battery", "bus")
PRESETS = ("zenoah-g320rc", "maytech-mto6374-170", "three-phase-schottky-bridge", "lipo-12s-10000-25c",
           "thesis-passive-48v")


def load_average() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def hardware() -> dict:
    return {r: presets.load(r, p) for r, p in zip(ROLES, PRESETS)}


def model(opt: kind.Options) -> QuasiStaticModel:
    """The study's quasi-static model (its grid, step and compilation from ``opt``)."""
    grid = Grid(np.linspace(0.0, 0.9, opt.share_points), np.linspace(300.0, 2700.0, opt.load_points),
                np.linspace(0.1, 1.0, opt.soc_points))
    hw = hardware()
    return QuasiStaticModel.build(units.passive(kind._topology(hw), hw), hw, grid, opt.sample_s, opt.jit)


def shipped(name: str, m: QuasiStaticModel, opt: kind.Options, mission: harness.Mission):
    """The controller ``name`` exactly as the ``mpc_vs_pid`` study builds it (co-state end, tracking gain)."""
    hw = hardware()
    start = loops.held_point(kind._topology(hw), opt.pid_reference_v, {"load_power": mission.held_load}, opt.soc0)
    laws, _ = kind._laws(name, hw, m, kind.objective_of(hw, opt), opt, mission, start)
    return laws[-1].update


def closed_loop(controllers: list, m: QuasiStaticModel, mission: harness.Mission, steps: int
                ) -> list[dict[str, np.ndarray]]:
    """Per-call wall and CPU times [s], solver times, iterations and fallbacks of each controller on the
    model itself (the controllers stepped alternately, each on its own SoC)."""
    socs = [0.9] * len(controllers)
    out = [{k: [] for k in ("wall", "cpu", "solve", "iterations", "fallback", "share")} for _ in controllers]
    for k in range(steps):
        t = 60.0 + k * m.h
        load = float(mission.load(t))
        for i, controller in enumerate(controllers):
            wall, cpu = time.perf_counter(), time.process_time()
            _, diagnostics = controller(t, {"soc": socs[i], "load_power": load})
            out[i]["wall"].append(time.perf_counter() - wall)
            out[i]["cpu"].append(time.process_time() - cpu)
            for key, name in (("solve", "solve_s"), ("iterations", "iterations"), ("fallback", "fallback"),
                              ("share", "share")):
                out[i][key].append(float(diagnostics[name]))
            socs[i] = float(m.soc_next(socs[i], diagnostics["share"], load))
    return [{k: np.array(v) for k, v in o.items()} for o in out]


def osqp_scaling_peer(controller: LinearMPC) -> LinearMPC:
    """``controller`` with its QPs handed to OSQP unscaled and OSQP's own scaling re-run on every update."""
    solver, ready = osqp.OSQP(), []

    def solve(qp, warm=None):
        if not ready:
            solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **OSQP_SETTINGS)
            ready.append(True)
        else:
            solver.update(q=qp.q, u=qp.u, Px=qp.P.data, Ax=qp.A.data)
        if warm is not None:
            solver.warm_start(x=warm)
        res = solver.solve(raise_error=False)
        ok = str(res.info.status) in ("solved", "solved inaccurate")
        return (np.asarray(res.x) if ok else None), {"status": str(res.info.status), "success": ok,
                                                   "iterations": int(res.info.iter), "solve_s": float(res.info.run_time)}

    controller.qp.solve = solve
    return controller


def ms(values: np.ndarray) -> dict[str, float]:
    return {"median_ms": 1e3 * float(np.median(values)), "p99_ms": 1e3 * float(np.percentile(values, 99)),
            "max_ms": 1e3 * float(np.max(values))}


def step_times(opt: kind.Options, steps: int) -> list[dict]:
    m, mission, horizon = model(opt), harness.load_mission("pulsed"), opt.horizon
    ipopt = NonlinearMPC(m, kind.objective_of(hardware(), opt), horizon, mission.forecast(), method="ipopt",
                         end=mission.duration if opt.costate else None)
    rows = []
    qp_peer = osqp_scaling_peer(shipped("mpc_qp", m, opt, mission))
    runs = [*zip(("mpc_qp", "OSQP scaling every update (peer of mpc_qp)"),
                 closed_loop([shipped("mpc_qp", m, opt, mission), qp_peer], m, mission, steps)),
            ("mpc_nl", closed_loop([shipped("mpc_nl", m, opt, mission)], m, mission, steps)[0]),
            ("ipopt (peer of mpc_nl)", closed_loop([ipopt], m, mission, max(steps // 10, 5))[0])]
    for name, r in runs:
        wall, cpu = ms(r["wall"]), ms(r["cpu"])
        row = {"controller": name, "horizon": horizon, "states": 1, "solver": "ipopt" if "ipopt" in name else "osqp",
               **{k: round(v, 3) for k, v in wall.items()}, "cpu_median_ms": round(cpu["median_ms"], 3),
               "cpu_p99_ms": round(cpu["p99_ms"], 3),
               "solver_median_ms": round(1e3 * float(np.median(r["solve"])), 3),
               "solver_share": round(float(np.median(r["solve"] / r["wall"])), 2),
               "iterations_median": float(np.median(r["iterations"])),
               "iterations_p90": float(np.percentile(r["iterations"], 90)), "fallbacks": int(r["fallback"].sum()),
               "load": load_average()}
        if name in TARGETS_MS:
            row["target"] = f"median < {TARGETS_MS[name]} ms: {'met' if wall['median_ms'] < TARGETS_MS[name] else 'NOT met'}"
        rows.append(row)
    rows[0]["ratio_to_peer"] = round(rows[1]["median_ms"] / rows[0]["median_ms"], 2)
    rows[1]["share_difference_to_mpc_qp"] = float(np.max(np.abs(runs[0][1]["share"] - runs[1][1]["share"])))
    rows[2]["ratio_to_ipopt"] = round(rows[3]["median_ms"] / rows[2]["median_ms"], 1)
    qp_controller = shipped("mpc_qp", m, opt, mission)
    qp_controller(60.0, {"soc": 0.9, "load_power": float(mission.load(60.0))})
    soc, load, floor = qp_controller.problem(61.0, 0.9)
    qp, _ = qp_controller.qp.build(soc, load, floor, qp_controller.plan, qp_controller.applied)
    start = time.perf_counter()
    z_cvx = solve_cvxpy(qp)
    cvx_ms = 1e3 * (time.perf_counter() - start)
    z, _ = qp_controller.qp.solve(qp)
    rows[0]["ratio_to_cvxpy"] = round(cvx_ms / rows[0]["median_ms"], 1)
    rows[0]["cvxpy_share_difference"] = float(np.max(np.abs(z[:horizon] - z_cvx[:horizon])))
    return rows


def fuel_comparison(duration: float | None) -> list[dict]:
    """The study's nominal runs: equivalent fuel of each MPC against PID, rules and DP per mission."""
    from hybriddesign.studies.registry import RunContext, Study

    result = kind.mpc_vs_pid(Study("bench", "mpc_vs_pid", kind.Options(robustness=[], duration_s=duration), hardware()),
                             RunContext())
    rows = []
    for mission, group in result.tables["comparison"].groupby("mission"):
        fuel = dict(zip(group["controller"], group["equiv_fuel_g"]))
        violations = dict(zip(group["controller"], group["violation_s"]))
        for name in ("mpc_nl", "mpc_qp"):
            met = (fuel[name] <= min(fuel["pid"], fuel["rules"]) and fuel[name] <= 1.02 * fuel["dp"]
                   and violations[name] == 0)
            rows.append({"mission": mission, "controller": name, "equiv_fuel_g": round(fuel[name], 2),
                         "vs_pid": round(fuel[name] / fuel["pid"], 4), "vs_rules": round(fuel[name] / fuel["rules"], 4),
                         "vs_dp": round(fuel[name] / fuel["dp"], 4), "violation_s": violations[name],
                         "target": "met" if met else "NOT met"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1140)
    parser.add_argument("--horizon", type=int, default=50)
    parser.add_argument("--fuel", action="store_true", help="also the full-plant fuel comparison (minutes)")
    parser.add_argument("--duration", type=float, default=None, help="cut the missions of --fuel to this [s]")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    print(describe())
    print(load_average())
    results = {"step_times": step_times(kind.Options(horizon=args.horizon), args.steps)}
    rows = results["step_times"]
    print(table(rows, list(dict.fromkeys(k for r in rows for k in r))))
    print("ratio_to_cvxpy: cvxpy/CLARABEL on the same QP, its canonicalisation included (the check, not a controller)")
    if args.fuel:
        results["fuel"] = fuel_comparison(args.duration)
        print(table(results["fuel"], list(results["fuel"][0])))
    print(load_average())
    if args.json:
        print(json.dumps(results, default=float))


if __name__ == "__main__":
    main()
