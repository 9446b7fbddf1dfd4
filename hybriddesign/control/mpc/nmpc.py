"""Nonlinear energy-management MPC: SQP on the quasi-static problem, QPs by OSQP; ipopt as the reference.

``method="sqp"`` linearises the problem along the plan with CasADi Jacobians (the same
:class:`~.qp.EnergyQP` as the LTV-MPC) and iterates QPs until the plan moves less than
``tolerance`` (or ``max_iterations``), warm-started from the last plan shifted. The QP
solver is a setting: ``qp_solver="osqp"`` (set up once, updated in place) or
``"cvxpy"`` (any cvxpy solver, for checks). ``method="ipopt"`` states the same NLP
(exact interpolants, the SoC dynamics, the soft limits) through
:class:`hybriddesign.optim.problem.Problem` and solves it with ipopt: the reference.
"""

from __future__ import annotations

from typing import Any, Mapping

import casadi as ca
import numpy as np

from hybriddesign.control.mpc.ltv import Forecast, LinearMPC
from hybriddesign.control.mpc.model import QuasiStaticModel
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.mpc.qp import FUEL_SCALE, solve_cvxpy
from hybriddesign.optim.problem import Problem, Solution

METHODS = ("sqp", "ipopt")
QP_SOLVERS = ("osqp", "cvxpy")


class NonlinearMPC(LinearMPC):
    """The NMPC as a host-law update (reads SoC and the present load, writes its ``output``)."""

    def __init__(self, model: QuasiStaticModel, objective: Objective, horizon: int, forecast: Forecast,
                 method: str = "sqp", qp_solver: str = "osqp", max_iterations: int = 10, tolerance: float = 1e-3,
                 share0: float = 0.3, settings: Mapping[str, Any] | None = None, output: str = "bus_reference",
                 end: float | None = None, tracking_gain: float = 0.0) -> None:
        if method not in METHODS:
            raise ValueError(f"NMPC method = {method!r}, expected one of {METHODS}")
        if qp_solver not in QP_SOLVERS:
            raise ValueError(f"NMPC qp_solver = {qp_solver!r}, expected one of {QP_SOLVERS}")
        super().__init__(model, objective, horizon, forecast, share0, settings, max_iterations, output, end,
                         tracking_gain)
        self.method, self.qp_solver, self.tolerance = method, qp_solver, float(tolerance)
        self.iterations = int(max_iterations)
        if qp_solver == "cvxpy":
            self.qp.solve = self._solve_cvxpy
        if method == "ipopt":
            self.nlp = reference_nlp(model, objective, horizon)

    def _solve_cvxpy(self, qp, warm=None):
        z = solve_cvxpy(qp)
        ok = z.size == qp.q.size and bool(np.all(np.isfinite(z)))
        return (z if ok else None), {"status": "solved" if ok else "failed", "success": ok, "iterations": 1,
                                     "objective": float("nan"), "solve_s": 0.0}

    def optimise(self, soc: float, load: np.ndarray, floor: np.ndarray, iterations: int = 1,
                 tolerance: float = 1e-3) -> dict[str, Any]:
        if self.method == "sqp":
            return super().optimise(soc, load, floor, iterations, self.tolerance)
        prob = self.nlp
        prob.set("soc0", soc), prob.set("load", load[None, :]), prob.set("floor", floor[None, :])
        prob.set("a_prev", self.applied)
        drop = self.model.h * self.model.current(self.plan, load) / self.model.capacity
        prob.set("soc_value", self.terminal_value(load, soc - np.r_[0.0, np.cumsum(drop)]))
        if self.warm is not None:
            prob.warm_start(self.warm)
        sol = prob.solve()
        if sol.success:
            self.plan, self.warm = np.asarray(sol["a"]).ravel(), sol
        return {**sol.diagnostics(), "qps": 0}

    def shift(self, warm: Any) -> Any:
        if self.method == "sqp":
            return super().shift(warm)
        values = {k: np.concatenate([v[:, 1:], v[:, -1:]], axis=1) for k, v in warm.values.items()}
        return Solution(warm.success, warm.status, warm.iterations, warm.solve_s, warm.objective, values, warm.lam_g)


def reference_nlp(model: QuasiStaticModel, objective: Objective, horizon: int) -> Problem:
    """The energy manager's NLP through ``optim.Problem`` (ipopt): shares, SoC and slacks as variables."""
    o, n = objective, horizon
    prob = Problem("ipopt", {"ipopt.max_iter": 200, "ipopt.tol": 1e-8, "expand": True})
    a = prob.variable("a", (1, n), lower=float(model.grid.share[0]), upper=float(model.grid.share[-1]), init=0.3)
    soc = prob.variable("soc", (1, n + 1), scale=0.01, init=0.5)
    e = prob.variable("e", (1, n), lower=0.0, init=0.0)
    soc0, load = prob.parameter("soc0", 0.5), prob.parameter("load", np.full((1, n), 1000.0))
    floor, a_prev = prob.parameter("floor", np.full((1, n), 0.2)), prob.parameter("a_prev", 0.3)
    soc_value = prob.parameter("soc_value", o.soc_value)  # the terminal SoC's worth (LinearMPC.terminal_value)
    prob.subject_to(soc[0, 0] == soc0)
    cost = 0
    for k in range(n):
        soc_next, fuel, rows = stage_terms(model, o, a[0, k], load[0, k], soc[0, k], floor[0, k])
        prob.subject_to(soc[0, k + 1] == soc_next)
        prob.subject_to(rows <= e[0, k])
        cost += fuel + o.slack_weight * e[0, k]
    cost += soc_value * (soc[0, 0] - soc[0, n]) + o.effort * ca.sumsqr(ca.diff(ca.horzcat(a_prev, a), 1, 1))
    prob.minimize(cost / FUEL_SCALE)
    return prob


def stage_terms(model: QuasiStaticModel, objective: Objective, a, load, soc, floor):
    """One step of the NLP (CasADi or numbers): the next SoC, the step's fuel [kg] and the
    limit rows ``g`` in their units with the SoC floor last (the step's slack ``e >= g``)."""
    y = model.outputs(a, load, soc)
    rows = objective.limit_rows(*(y[model.index(f)] for f in ("torque_margin", "bus_voltage", "speed_rpm",
                                                               "generator_current")), model.current(a, load))
    soc_next = model.soc_next(soc, a, load)
    scaled = [r / s for r, s in zip(rows, objective.limit_scales())] + [(floor - soc_next) / 0.01]
    return soc_next, model.h * y[model.index("fuel_mass_flow")], ca.vertcat(*scaled)
