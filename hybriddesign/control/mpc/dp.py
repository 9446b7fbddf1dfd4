"""Dynamic programming over a SoC grid: the fuel optimum of the quasi-static power split.

On the energy manager's own model (:class:`~.model.QuasiStaticModel`) and stage cost
(:class:`~.objective.Objective`: fuel, the soft limits as the largest normalised excess
times ``slack_weight``, the SoC floor, the value of the SoC left), :func:`solve` runs the
backward recursion over the whole mission, vectorised over the SoC grid and the share
choices (value function interpolated linearly between grid points), then the forward pass
from the start SoC. :func:`grid_error` repeats it on a SoC grid twice as fine: the
difference of the optimal costs is the grid error. :class:`DPPolicy` tracks the plan in
closed loop: the policy's share at the measured SoC, applied as its bus voltage or throttle
(:class:`~.ltv.Tracking` with ``tracking_gain``, as the MPC applies its plan).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.mpc.ltv import READS, Tracking
from hybriddesign.control.mpc.model import QuasiStaticModel
from hybriddesign.control.mpc.objective import Objective


@dataclass(frozen=True)
class DPResult:
    """The optimum: cost [kg] (fuel, limit penalties, minus the SoC value), its fuel [kg], SoC and share paths, the policy."""

    cost: float
    fuel: float
    soc: np.ndarray
    share: np.ndarray
    policy: np.ndarray  # (N, n_soc) share at each step and grid SoC
    soc_grid: np.ndarray


def _stage(model: QuasiStaticModel, objective: Objective, shares: np.ndarray, power: float, floor: float,
           soc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage cost, fuel and next SoC for every share (rows) and SoC (columns)."""
    a, s = np.meshgrid(shares, soc, indexing="ij")
    y = model.evaluate(a, power, s)
    rows = objective.limit_rows(y["torque_margin"], y["bus_voltage"], y["speed_rpm"], y["generator_current"],
                                model.current(a, power))
    soc_next = model.soc_next(s, a, power)
    excess = np.max([r / k for r, k in zip(rows, objective.limit_scales())] + [(floor - soc_next) / 0.01], axis=0)
    fuel = y["fuel_mass_flow"] * model.h
    return fuel + objective.slack_weight * np.maximum(excess, 0.0), fuel, soc_next


def solve(model: QuasiStaticModel, objective: Objective, load: np.ndarray, floor: np.ndarray, soc0: float,
          soc_grid: np.ndarray, shares: np.ndarray) -> DPResult:
    """Backward recursion over ``soc_grid`` for the load power sequence ``load`` [W] (SoC floors ``floor``)."""
    n, columns = len(load), np.arange(len(soc_grid))
    value = -objective.soc_value * soc_grid
    policy, values = np.empty((n, len(soc_grid))), [value]
    for k in range(n - 1, -1, -1):
        cost, _, soc_next = _stage(model, objective, shares, load[k], floor[k], soc_grid)
        total = cost + np.interp(soc_next, soc_grid, value)
        best = np.argmin(total, axis=0)
        policy[k], value = shares[best], total[best, columns]
        values.append(value)
    values.reverse()
    socs, path, fuel, stages = [float(soc0)], [], 0.0, 0.0
    for k in range(n):
        cost, f, soc_next = _stage(model, objective, shares, load[k], floor[k], np.array([socs[-1]]))
        best = int(np.argmin(cost[:, 0] + np.interp(soc_next[:, 0], soc_grid, values[k + 1])))
        path.append(shares[best])
        fuel, stages = fuel + float(f[best, 0]), stages + float(cost[best, 0])
        socs.append(float(soc_next[best, 0]))
    total = stages + objective.soc_value * (soc0 - socs[-1])
    return DPResult(total, fuel, np.array(socs), np.array(path), policy, soc_grid)


def grid_error(model: QuasiStaticModel, objective: Objective, load: np.ndarray, floor: np.ndarray, soc0: float,
               soc_grid: np.ndarray, shares: np.ndarray) -> tuple[DPResult, float]:
    """The optimum on ``soc_grid`` and ``|cost - cost on the grid refined twice|`` [kg]."""
    coarse = solve(model, objective, load, floor, soc0, soc_grid, shares)
    fine_grid = np.linspace(soc_grid[0], soc_grid[-1], 2 * len(soc_grid) - 1)
    fine = solve(model, objective, load, floor, soc0, fine_grid, shares)
    return coarse, abs(coarse.cost - fine.cost)


class DPPolicy:
    """The DP policy as a host law: the share at the current step and measured SoC, as its set-point."""

    def __init__(self, result: DPResult, model: QuasiStaticModel, objective: Objective,
                 output: str = "bus_reference", tracking_gain: float = 0.0) -> None:
        self.result, self.model, self.objective, self.output = result, model, objective, output
        self.tracking = Tracking(model, output, objective.throttle_min, tracking_gain)

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        k = min(int(round(t / self.model.h)), len(self.result.policy) - 1)
        soc = float(signals["soc"])
        share = float(np.interp(soc, self.result.soc_grid, self.result.policy[k]))
        value = self.tracking(share, signals)
        return [value], {"status": "ok", "step": k, "share": share, "solve_s": 0.0}

    def law(self, name: str = "dp") -> HostLaw:
        return HostLaw(name, self.model.h, READS, (self.output,), self)
