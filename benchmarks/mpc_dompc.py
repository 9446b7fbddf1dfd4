"""The nonlinear energy-management MPC against the same problem stated in do-mpc, in one run.

    python -m benchmarks.mpc_dompc [--steps 20] [--horizon 50] [--json]

The problem is that of :func:`hybriddesign.control.mpc.nmpc.reference_nlp`, which
:class:`~hybriddesign.control.mpc.nmpc.NonlinearMPC` solves by SQP on OSQP (``mpc_nl``) or
by ipopt (the reference): the quasi-static model of ``benchmarks/mpc.py`` (1 s steps, SoC
the state, the battery share the decision), the pulsed mission's load and landing-reserve
floor. do-mpc gets it through the same CasADi functions (:func:`~.nmpc.stage_terms`: the
model's fitted outputs, its SoC step, the objective's limit rows): a discrete model with
state ``soc``, inputs ``a`` (share) and ``e`` (the step's slack, >= 0), the load and the
floor as time-varying parameters; stage cost fuel + ``slack_weight e``, terminal cost
``-soc_value soc_N``, do-mpc's ``rterm`` the effort on share changes from the last applied
share, the limits as hard rows ``g <= e``, ipopt with the reference's tolerance. So the
three solve one NLP; do-mpc warm-starts from its own last solution, ours from the shifted plan.

All three are called in lockstep on the same states (SoC moved by the SQP's share), so a
loaded machine slows them alike. Printed: wall time per call (median, p99, max), the ratio
of do-mpc's median to each of ours (aim >= 10 for SQP on OSQP), and the largest difference
between each one's applied share and do-mpc's (the check that they solve one problem).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from importlib import metadata

import casadi as ca
import numpy as np

from benchmarks.machine import describe, load_average, table
from benchmarks.mpc import model as bench_model
from hybriddesign.studies.kinds import mpc as kind
from hybriddesign.control.mpc.model import QuasiStaticModel
from hybriddesign.control.mpc.nmpc import NonlinearMPC, stage_terms
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.mpc.qp import FUEL_SCALE
from hybriddesign.optim.silence import silenced
from hybriddesign.sim import harness

IPOPT = {"ipopt.max_iter": 200, "ipopt.tol": 1e-8, "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
AGREE = {"ours SQP (OSQP)": 2e-2, "ours ipopt": 1e-3}  # stated tolerances on the applied share against do-mpc's


class DoMPC:
    """The NMPC problem in do-mpc, as ``(t, signals) -> ([share], diagnostics)``."""

    def __init__(self, model: QuasiStaticModel, objective: Objective, horizon: int, forecast, share0: float = 0.3):
        import do_mpc

        o = objective
        m = do_mpc.model.Model("discrete", "SX")
        soc, a, e = m.set_variable("_x", "soc"), m.set_variable("_u", "a"), m.set_variable("_u", "e")
        load, floor = m.set_variable("_tvp", "load"), m.set_variable("_tvp", "floor")
        soc_next, fuel, rows = stage_terms(model, o, a, load, soc, floor)
        m.set_rhs("soc", soc_next)
        m.set_expression("stage", (fuel + o.slack_weight * e) / FUEL_SCALE)
        m.set_expression("excess", rows - e)
        m.setup()
        mpc = do_mpc.controller.MPC(m)
        mpc.settings.n_horizon, mpc.settings.t_step = horizon, model.h
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = dict(IPOPT)
        mpc.set_objective(lterm=m.aux["stage"], mterm=-o.soc_value / FUEL_SCALE * soc)
        mpc.set_rterm(a=o.effort / FUEL_SCALE)
        mpc.bounds["lower", "_u", "a"], mpc.bounds["upper", "_u", "a"] = model.grid.share[0], model.grid.share[-1]
        mpc.bounds["lower", "_u", "e"] = 0.0
        mpc.set_nl_cons("excess", m.aux["excess"], ub=0.0)
        mpc.scaling["_x", "soc"] = 0.01
        self.template = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self.template)
        mpc.setup()
        mpc.x0, mpc.u0 = np.array([0.5]), np.array([share0, 0.0])
        mpc.set_initial_guess()
        self.mpc, self.model, self.objective, self.horizon, self.forecast = mpc, model, o, horizon, forecast

    def __call__(self, t: float, signals) -> tuple[list[float], dict]:
        times = t + self.model.h * np.arange(self.horizon + 1)
        load, height = self.forecast(times)
        floor = self.objective.soc_floor(height[1:], self.model.energy)
        for k in range(self.horizon + 1):
            self.template["_tvp", k, "load"] = load[min(k, self.horizon - 1)]
            self.template["_tvp", k, "floor"] = floor[min(k, self.horizon - 1)]
        self.mpc.t0 = t
        u = np.ravel(self.mpc.make_step(np.array([float(signals["soc"])])))
        stats = self.mpc.solver_stats
        share = float(u[0])
        return [share], {"share": share, "success": bool(stats["success"]), "status": stats["return_status"],
                         "iterations": int(stats["iter_count"])}


def controllers(model: QuasiStaticModel, horizon: int) -> dict:
    objective, forecast = Objective(soc_value=0.3), harness.load_mission("pulsed").forecast()
    return {"ours SQP (OSQP)": NonlinearMPC(model, objective, horizon, forecast),
            "ours ipopt": NonlinearMPC(model, objective, horizon, forecast, method="ipopt"),
            "do-mpc (ipopt)": DoMPC(model, objective, horizon, forecast)}


def run(model: QuasiStaticModel, steps: int, horizon: int) -> list[dict]:
    """Every controller called at the same ``(t, soc)`` each step; one row of figures per controller."""
    with warnings.catch_warnings():  # do-mpc's own: optional features missing, numpy on casadi values
        warnings.simplefilter("ignore")
        laws = controllers(model, horizon)
    mission = harness.load_mission("pulsed")
    record = {name: {"wall": [], "share": [], "iterations": [], "fallback": 0} for name in laws}
    soc = 0.9
    for k in range(steps):
        t = 60.0 + k * model.h
        signals = {"soc": soc, "load_power": float(mission.load(t))}
        for name, law in laws.items():
            start = time.perf_counter()
            with silenced():
                _, diagnostics = law(t, signals)
            r = record[name]
            r["wall"].append(time.perf_counter() - start)
            r["share"].append(diagnostics["share"])
            r["iterations"].append(diagnostics["iterations"])
            r["fallback"] += int(not diagnostics["success"])
        soc = float(model.soc_next(soc, record["ours SQP (OSQP)"]["share"][-1], signals["load_power"]))
    reference = record["do-mpc (ipopt)"]
    rows = []
    for name, r in record.items():
        wall = 1e3 * np.array(r["wall"])
        difference = float(np.max(np.abs(np.array(r["share"]) - reference["share"])))
        row = {"controller": name, "horizon": horizon, "states": 1, "steps": steps,
               "median_ms": round(float(np.median(wall)), 3), "p99_ms": round(float(np.percentile(wall, 99)), 3),
               "max_ms": round(float(np.max(wall)), 3), "iterations_median": float(np.median(r["iterations"])),
               "fallbacks": r["fallback"], "max_share_difference": float(f"{difference:.2e}")}
        if name in AGREE:
            row["agrees"] = f"<= {AGREE[name]:g}: {'yes' if difference <= AGREE[name] else 'NO'}"
        rows.append(row)
    for row in rows:
        row["do_mpc_over_this"] = round(rows[-1]["median_ms"] / row["median_ms"], 1)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=50)
    parser.add_argument("--json", action="store_true", help="also print the figures as one JSON object")
    args = parser.parse_args()
    try:
        version = metadata.version("do-mpc")
    except metadata.PackageNotFoundError:
        raise SystemExit("do-mpc is not installed: pip install '.[bench]' for the do-mpc comparison") from None
    print(describe())
    print(f"do-mpc {version}; ipopt through casadi {ca.__version__}")
    rows = run(bench_model(kind.Options()), args.steps, args.horizon)
    print(table(rows, list(dict.fromkeys(k for r in rows for k in r))))
    sqp = rows[0]["do_mpc_over_this"]
    print(f"do-mpc / ours SQP (OSQP), median step time: {sqp} (aim >= 10: {'met' if sqp >= 10 else 'NOT met'})")
    print(f"load average {load_average()}")
    if args.json:
        print(json.dumps({"rows": rows, "machine": describe(), "do_mpc": version, "load_average": load_average()}))


if __name__ == "__main__":
    main()
