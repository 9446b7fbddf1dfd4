"""Dynamic programming over a SoC grid: the fuel optimum of the quasi-static power split.

The fast states of the passive plant settle within the energy manager's step, so the
power split is quasi-static: at a load power and a SoC, each bus voltage the throttle
holds below the battery's open-circuit voltage is a steady state of the plant (SoC
held) with its battery current, fuel flow and throttle. :func:`quasi_static_table`
tabulates them; :func:`solve` runs the backward recursion vectorised over the SoC grid
and the throttle choices (value function interpolated linearly between grid points)
with the MPCs' stage cost (:class:`~.objective.Objective`: fuel, soft limits, the value
of the SoC spent), then the forward pass from the start SoC. :func:`grid_error` repeats
it on a grid twice as fine: the difference of the optimal costs is the grid error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import itertools

import numpy as np

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control import loops
from hybriddesign.models import battery as bat
from hybriddesign.models.battery import BatteryParams
from hybriddesign.powertrain.topologies import Topology

FIELDS = ("battery_current", "fuel_mass_flow", "bus_voltage", "throttle_cmd")


@dataclass(frozen=True)
class QuasiStatic:
    """Steady-state outputs on the grid ``choice x load x soc`` (nan where none was found)."""

    choice: np.ndarray
    load: np.ndarray
    soc: np.ndarray
    values: Mapping[str, np.ndarray]

    def at(self, load_power: float, soc: np.ndarray) -> dict[str, np.ndarray]:
        """Each field at one load power and the SoC values ``soc``: arrays ``(n_throttle, n_soc)``."""
        j = np.clip(np.searchsorted(self.load, load_power) - 1, 0, len(self.load) - 2)
        w = (load_power - self.load[j]) / (self.load[j + 1] - self.load[j])
        out = {}
        for name, v in self.values.items():
            at_load = (1 - w) * v[:, j, :] + w * v[:, j + 1, :]
            out[name] = np.stack([np.interp(soc, self.soc, row) for row in at_load])
        return out


def quasi_static_table(topo: Topology, battery: BatteryParams, drop: np.ndarray, load: np.ndarray,
                       soc: np.ndarray) -> QuasiStatic:
    """Steady states over the grid ``drop x load x soc``, SoC held.

    The choice is parametrised by the bus voltage held ``drop`` [V] below the battery's
    open-circuit voltage (the battery's share grows with the drop; at no drop the engine
    carries the whole load): the throttle that holds it is solved with the state
    (:func:`hybriddesign.control.loops.held_point`). A point without a steady state
    (the engine cannot hold that voltage) is nan.
    """
    if len(load) < 2 or np.any(np.diff(load) <= 0):
        raise ValueError(f"quasi-static table: load grid {list(load)} W, expected >= 2 increasing values")
    values = {f: np.full((len(drop), len(load), len(soc)), np.nan) for f in FIELDS}
    for (i, dv), (j, power), (s, level) in itertools.product(enumerate(drop), enumerate(load), enumerate(soc)):
        reference = float(bat.ocv(battery, level)) - float(dv)
        try:
            point = loops.held_point(topo, reference, {"load_power": float(power)}, float(level))
        except RuntimeError:
            continue
        outputs = {**point.outputs, "throttle_cmd": point.inputs["throttle_cmd"]}
        for f in FIELDS:
            values[f][i, j, s] = outputs[f]
    return QuasiStatic(np.asarray(drop, float), np.asarray(load, float), np.asarray(soc, float), values)


@dataclass(frozen=True)
class DPResult:
    """The optimum: cost [kg] (fuel, limit penalties and the SoC value), its fuel, the SoC and throttle paths, the policy."""

    cost: float
    fuel: float
    soc: np.ndarray
    throttle: np.ndarray
    policy: np.ndarray  # (N, n_soc) throttle at each step and grid SoC
    soc_grid: np.ndarray


def _stage(table: QuasiStatic, objective: Objective, power: float, soc: np.ndarray, h: float,
           capacity: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stage cost, fuel, next SoC and throttle for every choice (rows) and SoC (columns)."""
    q = table.at(power, soc)
    soc_next = soc[None, :] - h * q["battery_current"] / capacity
    excess = (np.maximum(q["bus_voltage"] - objective.bus_max, 0) + np.maximum(objective.bus_min - q["bus_voltage"], 0)
              + np.maximum(objective.soc_min - soc_next, 0))
    fuel = q["fuel_mass_flow"] * h
    cost = fuel + objective.slack_weight * excess
    held = (q["throttle_cmd"] >= objective.throttle_min) & (q["throttle_cmd"] <= 1.0)
    cost[~(np.isfinite(cost) & held)] = np.inf
    return cost, fuel, soc_next, q["throttle_cmd"]


def solve(table: QuasiStatic, load: np.ndarray, h: float, capacity: float, objective: Objective,
          soc0: float, soc_grid: np.ndarray) -> DPResult:
    """Backward recursion over ``soc_grid`` for the load power sequence ``load`` [W] at step ``h`` [s]."""
    n = len(load)
    value = -objective.soc_value * soc_grid
    policy = np.empty((n, len(soc_grid)))
    values = [value]
    for k in range(n - 1, -1, -1):
        cost, _, soc_next, throttle = _stage(table, objective, load[k], soc_grid, h, capacity)
        total = np.nan_to_num(cost + np.interp(soc_next, soc_grid, value), nan=np.inf, posinf=np.inf)  # inf - inf between points
        best = np.argmin(total, axis=0)
        policy[k] = throttle[best, np.arange(len(soc_grid))]
        value = total[best, np.arange(len(soc_grid))]
        values.append(value)
    values.reverse()
    socs, throttles, fuel, stages = [soc0], [], 0.0, 0.0
    for k in range(n):
        cost, f, soc_next, throttle = _stage(table, objective, load[k], np.array([socs[-1]]), h, capacity)
        total = np.nan_to_num(cost[:, 0] + np.interp(soc_next[:, 0], soc_grid, values[k + 1]), nan=np.inf, posinf=np.inf)
        best = int(np.argmin(total))
        if not np.isfinite(total[best]):
            raise RuntimeError(f"DP: no feasible choice at step {k} (t = {k * h:g} s, load {load[k]:g} W, "
                               f"SoC {socs[-1]:.3f}): the unit cannot hold the bus band and throttle limits there")
        throttles.append(throttle[best, 0])
        fuel += float(f[best, 0])
        stages += float(cost[best, 0])
        socs.append(float(soc_next[best, 0]))
    total = stages + objective.soc_value * (soc0 - socs[-1])
    return DPResult(total, fuel, np.array(socs), np.array(throttles), policy, soc_grid)


def grid_error(table: QuasiStatic, load: np.ndarray, h: float, capacity: float, objective: Objective,
               soc0: float, soc_grid: np.ndarray) -> tuple[DPResult, float]:
    """The optimum on ``soc_grid`` and ``|cost - cost on the grid refined twice|`` [kg]."""
    coarse = solve(table, load, h, capacity, objective, soc0, soc_grid)
    fine_grid = np.linspace(soc_grid[0], soc_grid[-1], 2 * len(soc_grid) - 1)
    fine = solve(table, load, h, capacity, objective, soc0, fine_grid)
    return coarse, abs(coarse.cost - fine.cost)


class DPPolicy:
    """The DP policy as a host law: the throttle at the current step, interpolated at the measured SoC."""

    def __init__(self, result: DPResult, h: float) -> None:
        self.result, self.h = result, float(h)

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        k = min(int(round(t / self.h)), len(self.result.policy) - 1)
        u = float(np.interp(signals["soc"], self.result.soc_grid, self.result.policy[k]))
        return [u], {"status": "ok", "step": k}

    def law(self, name: str = "dp_policy") -> HostLaw:
        return HostLaw(name, self.h, ("soc",), ("throttle_cmd",), self)
