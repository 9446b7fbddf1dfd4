"""Linear time-varying energy-management MPC: one sparse QP per sample, solved by OSQP directly.

Each call linearises the quasi-static problem (:class:`~.qp.EnergyQP`) along the last
plan shifted by one step, solves that one QP (a real-time iteration), applies the
first battery share as the bus voltage or throttle that holds it (:meth:`~.model.QuasiStaticModel.setpoint`)
and keeps the plan for the next call's linearisation and warm start. A failed QP
applies the last solved plan's next share and reports the solver's status; before any QP
has been solved the lowest share is applied (the engine carries the load, as under the bus
PID alone), not the guess the first linearisation started from.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.mpc.model import SETPOINTS, QuasiStaticModel
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.mpc.qp import QP, EnergyQP, solve_cvxpy  # QP, solve_cvxpy: also the bus layer's

__all__ = ["QP", "Forecast", "LinearMPC", "READS", "shifted", "solve_cvxpy"]

Forecast = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # times -> (load power [W], height [m])
READS = ("soc", "load_power")


class LinearMPC:
    """The LTV-QP MPC as a host-law update ``(t, signals) -> ([set-point], diagnostics)``.

    ``forecast(times)`` gives the load power and the height at future times (a forecast
    that ends early holds its last value: the caller's interpolation decides).
    ``output`` is what it writes (:meth:`~.model.QuasiStaticModel.setpoint`). ``share0`` starts the first plan, which is solved by SQP (up to ``cold_iterations``
    QPs); every later call is one QP.
    """

    def __init__(self, model: QuasiStaticModel, objective: Objective, horizon: int, forecast: Forecast,
                 share0: float = 0.3, settings: Mapping[str, Any] | None = None, cold_iterations: int = 20,
                 output: str = "bus_reference") -> None:
        if output not in SETPOINTS:
            raise ValueError(f"energy-manager output {output!r}, expected one of {SETPOINTS}")
        self.model, self.objective, self.forecast, self.output = model, objective, forecast, output
        self.iterations, self.cold_iterations = 1, int(cold_iterations)
        self.qp = EnergyQP(model, objective, horizon, settings=settings)
        self.horizon = horizon
        self.plan = np.full(horizon, float(share0))
        self.applied = float(share0)
        self.warm: np.ndarray | None = None
        self.solved = False  # a QP has been solved: the plan is a plan, not the start guess
        self.short_forecast = 0

    def problem(self, t: float, soc: float) -> tuple[float, np.ndarray, np.ndarray]:
        """Measured SoC, the load forecast over the horizon and the SoC floors at its step ends.

        A forecast with fewer values than asked for is padded with its last value (and
        ``short_forecast`` counts the calls that needed it)."""
        times = t + self.model.h * np.arange(self.horizon + 1)
        load, height = (np.atleast_1d(np.asarray(v, dtype=float)) for v in self.forecast(times))
        if min(load.size, height.size) < times.size:
            self.short_forecast += 1
            load, height = (np.r_[v, np.full(times.size - v.size, v[-1])] for v in (load, height))
        return soc, load[:times.size - 1], self.objective.soc_floor(height[1:times.size], self.model.energy)

    def optimise(self, soc: float, load: np.ndarray, floor: np.ndarray, iterations: int = 1,
                 tolerance: float = 1e-3) -> dict[str, Any]:
        """Up to ``iterations`` QPs, each linearised along the last plan (one: a real-time
        iteration; more: SQP until the plan moves less than ``tolerance``)."""
        total, solve_s = 0, 0.0
        for k in range(iterations):
            qp, _ = self.qp.build(soc, load, floor, self.plan, self.applied)
            z, diagnostics = self.qp.solve(qp, self.warm)
            total, solve_s = total + diagnostics["iterations"], solve_s + diagnostics["solve_s"]
            if z is None:
                break
            plan = np.clip(self.qp.unpack(z)[0], *self.qp.bounds)
            step, self.plan, self.warm = np.max(np.abs(plan - self.plan)), plan, z
            if step < tolerance:
                break
        return {**diagnostics, "iterations": total, "solve_s": solve_s, "qps": k + 1}

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        soc, load, floor = self.problem(t, float(signals["soc"]))
        diagnostics = self.optimise(soc, load, floor, self.iterations if self.warm is not None else self.cold_iterations)
        self.solved = self.solved or bool(diagnostics["success"])
        if not self.solved:
            self.plan[:] = self.qp.bounds[0]
        self.applied = float(self.plan[0])
        value = self.model.setpoint(self.output, self.applied, float(signals["load_power"]), soc,
                                    self.objective.throttle_min)
        self.plan = np.r_[self.plan[1:], self.plan[-1]]
        if self.warm is not None:
            self.warm = self.shift(self.warm)
        return [value], {**diagnostics, "fallback": int(not diagnostics["success"]), "share": self.applied,
                            "short_forecast": self.short_forecast}

    def shift(self, warm: Any) -> Any:
        """The last solution moved one step on: the next call's warm start."""
        return shifted(warm, self.horizon)

    def law(self, name: str = "mpc_qp") -> HostLaw:
        """This controller as a host law at the model's step, reading SoC and the present load."""
        return HostLaw(name, self.model.h, READS, (self.output,), self)


def shifted(z: np.ndarray, n: int) -> np.ndarray:
    """A QP solution moved one step on (each block's last entry repeated): the next warm start."""
    blocks = z.reshape(2, n)
    return np.concatenate([blocks[:, 1:], blocks[:, -1:]], axis=1).ravel()
