"""Nonlinear energy-management MPC: multiple shooting on the coarse implicit steps.

The plan over ``N`` steps of the :class:`~.model.CoarseModel` is an NLP through
:class:`hybriddesign.optim.problem.Problem` (scaled states and throttle, ipopt by
default): the states at every step are variables tied by the backward-Euler residual
(multiple shooting on implicit steps), the measured state and the load forecast are
parameters, each solve is warm-started from the last plan shifted by one step. The
bus-voltage band and the SoC floor are soft (slacks), so every start state has a plan.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.mpc.model import CoarseModel
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.optim.problem import Problem, Solution

FUEL_SCALE = 1e-3  # kg: about a step's fuel, the objective's unit for the solver
Forecast = Callable[[np.ndarray], np.ndarray]


def stage_terms(model: CoarseModel, objective: Objective, x_next: Any, u: Any, d: Any) -> tuple[Any, Any]:
    """Fuel of one step [kg] and the limit excesses ``[bus over, bus under, SoC under, current over]``."""
    y = model.plant.output(x_next, u, model.plant.p0, d)
    fuel = y[model.index("fuel_mass_flow")] * model.h
    excess = ca.vertcat(y[model.index("bus_voltage")] - objective.bus_max,
                        objective.bus_min - y[model.index("bus_voltage")],
                        objective.soc_min - y[model.index("soc")],
                        y[model.index("battery_current")] - objective.battery_current_max)
    return fuel, excess


class NonlinearMPC:
    """The NMPC as a host-law update: ``law(t, signals) -> ([throttle_cmd], diagnostics)``.

    ``signals`` holds every plant state by name (state feedback); ``forecast(times)``
    gives the load power [W] at future times. On a failed solve the law applies the
    last feasible plan's next move (or ``fallback_throttle``) and reports the status.
    """

    def __init__(self, model: CoarseModel, objective: Objective, horizon: int, forecast: Forecast,
                 fallback_throttle: float, solver: str = "ipopt", options: Mapping[str, Any] | None = None) -> None:
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon = {horizon!r}, expected an integer >= 1")
        self.model, self.objective, self.horizon, self.forecast = model, objective, horizon, forecast
        self.fallback_throttle = float(fallback_throttle)
        self.plan: np.ndarray | None = None
        self.last: Solution | None = None
        self._build(solver, {"ipopt.max_iter": 300, "ipopt.tol": 1e-6, **dict(options or {})})

    def _build(self, solver: str, options: Mapping[str, Any]) -> None:
        m, o, n, plant = self.model, self.objective, self.horizon, self.model.plant
        nx, scale = len(plant.states), plant.scale("states")[:, None]
        prob = Problem(solver, options)
        X = prob.variable("x", (nx, n + 1), scale=scale)
        U = prob.variable("u", (1, n), lower=o.throttle_min, upper=1.0,
                         init=self.fallback_throttle)
        S = prob.variable("s", (4, n), scale=np.array([[1.0], [1.0], [0.01], [10.0]]), lower=0.0, init=0.0)
        x0, d = prob.parameter("x0", np.zeros(nx)), prob.parameter("d", m.disturbance(np.zeros(n)))
        u_prev = prob.parameter("u_prev", self.fallback_throttle)
        prob.subject_to(X[:, 0] == x0)
        cost = 0
        for k in range(n):
            prob.subject_to(m.residual(X[:, k + 1], X[:, k], U[:, k], plant.p0, d[:, k]) / scale[:, 0] == 0)
            fuel, excess = stage_terms(m, o, X[:, k + 1], U[:, k], d[:, k])
            prob.subject_to(excess <= S[:, k])
            cost += fuel + o.slack_weight * ca.sum1(S[:, k])
        soc = plant.index("states", "soc")
        du = ca.diff(ca.horzcat(u_prev, U), 1, 1)
        cost += o.soc_value * (X[soc, 0] - X[soc, n]) + o.effort * ca.sumsqr(du)
        prob.minimize(cost / FUEL_SCALE)
        self.problem = prob

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        plant, n = self.model.plant, self.horizon
        x0 = plant.pack("states", signals)
        load = np.asarray(self.forecast(t + self.model.h * np.arange(n)), dtype=float)
        self.problem.set("x0", x0)
        self.problem.set("d", self.model.disturbance(load))
        self.problem.set("u_prev", self.plan[0] if self.plan is not None else self.fallback_throttle)
        self.problem.warm_start(shifted(self.last) if self.last is not None else self._guess(x0, load))
        sol = self.problem.solve()
        diagnostics = {**sol.diagnostics(), "fallback": int(not sol.success)}
        if sol.success:
            self.last, self.plan = sol, np.asarray(sol["u"]).ravel()
        else:
            self.plan = np.r_[self.plan[1:], self.plan[-1]] if self.plan is not None else np.full(n, self.fallback_throttle)
        return [float(self.plan[0])], diagnostics

    def law(self, name: str = "energy_nmpc") -> HostLaw:
        """This controller as a host law at the model's step, reading every plant state."""
        return HostLaw(name, self.model.h, self.model.plant.states, ("throttle_cmd",), self)

    def _guess(self, x0: np.ndarray, load: np.ndarray) -> Solution:
        """A cold start: the roll-out of the fallback throttle."""
        u = np.full(self.horizon, self.fallback_throttle)
        x, _ = self.model.rollout(x0, u, load)
        values = {"x": x, "u": u[None, :], "s": np.zeros((4, self.horizon))}
        return Solution(True, "roll-out", 0, 0.0, 0.0, values)


def shifted(sol: Solution) -> Solution:
    """The plan moved one step on (its last column repeated): the next solve's warm start."""
    values = {k: np.concatenate([v[:, 1:], v[:, -1:]], axis=1) for k, v in sol.values.items()}
    return Solution(sol.success, sol.status, sol.iterations, sol.solve_s, sol.objective, values, sol.lam_g)
