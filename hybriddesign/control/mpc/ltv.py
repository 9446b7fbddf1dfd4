"""Linear time-varying energy-management MPC: one sparse QP per sample, solved by OSQP directly.

Each call linearises the quasi-static problem (:class:`~.qp.EnergyQP`) along the last
plan shifted by one step, solves that one QP (a real-time iteration), applies the
first battery share as the bus voltage or throttle that holds it (:meth:`~.model.QuasiStaticModel.setpoint`,
corrected by :class:`Tracking` from the measured battery current) and keeps the plan for the
next call's linearisation and warm start. A failed QP applies the last solved plan's next share
and reports the solver's status; before any QP has been solved the lowest share is applied (the
engine carries the load, as under the bus PID alone), not the guess the first linearisation
started from.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.mpc.model import SETPOINTS, QuasiStaticModel
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.mpc.qp import FUEL_SCALE, QP, EnergyQP, solve_cvxpy  # QP, solve_cvxpy: also the bus layer's

__all__ = ["QP", "Forecast", "LinearMPC", "READS", "Tracking", "solve_cvxpy"]

Forecast = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # times -> (load power [W], height [m])
READS = ("soc", "load_power", "battery_current")


class Tracking:
    """A planned battery share applied offset-free: the model's set-point plus a learnt bias.

    The share moves with the bus voltage through the pack and diode's 0.03 ohm: 10 mV is 0.3 A,
    0.05 of the load at 300 W. The fitted bus voltage is within 3 mV of the table's points
    (open loop a share of 0.1 is applied as 0.09-0.1 over the passive table's range), but a
    plant off the model (another pack resistance) gives another share. Each call
    compares the set-point it wrote last with the model's set-point for the share the plant
    then gave (measured battery current over the load's), and moves the bias a ``gain``
    fraction towards that difference (``gain = 0``: open loop, the model's set-point as is).
    No update while the battery's diode blocks (share below ``conducting``: the set-point for
    share 0, just above the diode's onset, gives the plant 0.001-0.002 of the load, and any
    higher set-point less still) or without a ``battery_current`` signal.
    """

    def __init__(self, model: QuasiStaticModel, output: str, throttle_min: float, gain: float = 0.0,
                 conducting: float = 0.02) -> None:
        if not 0.0 <= gain <= 1.0:
            raise ValueError(f"tracking gain = {gain!r}, expected within [0, 1]")
        self.model, self.output, self.throttle_min = model, output, float(throttle_min)
        self.gain, self.conducting = float(gain), float(conducting)
        self.bias, self.last = 0.0, None

    def __call__(self, share: float, signals: Mapping[str, float]) -> float:
        load, soc = float(signals["load_power"]), float(signals["soc"])
        current = signals.get("battery_current")
        if self.gain and current is not None and self.last is not None and load > 0:
            measured = float(current) / self.model.current(1.0, load)
            if measured > self.conducting:
                offset = self.last - self.model.setpoint(self.output, measured, load, soc, self.throttle_min)
                self.bias += self.gain * (offset - self.bias)
        value = self.model.setpoint(self.output, share, load, soc, self.throttle_min) + self.bias
        if self.output == "throttle_cmd":
            value = float(np.clip(value, self.throttle_min, 1.0))
        self.last = value
        return value


class LinearMPC:
    """The LTV-QP MPC as a host-law update ``(t, signals) -> ([set-point], diagnostics)``.

    ``forecast(times)`` gives the load power and the height at future times (a forecast
    that ends early holds its last value: the caller's interpolation decides).
    ``output`` is what it writes (:meth:`~.model.QuasiStaticModel.setpoint`). ``share0`` starts the first plan, which is solved by SQP (up to ``cold_iterations``
    QPs); every later call is one QP. ``end`` [s] is the mission's end, where SoC is worth
    the objective's ``soc_value``; before it the SoC left at the horizon's end is worth
    more (:meth:`terminal_value`). Without ``end`` the horizon's end is taken as the mission's.
    ``tracking_gain`` is the :class:`Tracking` gain of the applied share (0: open loop).
    """

    def __init__(self, model: QuasiStaticModel, objective: Objective, horizon: int, forecast: Forecast,
                 share0: float = 0.3, settings: Mapping[str, Any] | None = None, cold_iterations: int = 20,
                 output: str = "bus_reference", end: float | None = None, tracking_gain: float = 0.0) -> None:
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
        self.tracking = Tracking(model, output, objective.throttle_min, tracking_gain)
        self.end, self.time = end, 0.0
        self._fuel_soc = self._fuel_soc_call(model, horizon)
        self.offsets, self.step_q = model.h * np.arange(horizon + 1), np.zeros(horizon)

    @staticmethod
    def _fuel_soc_call(model: QuasiStaticModel, n: int):
        """A zero-copy call giving the fuel flow's SoC derivative at ``n`` points of (share, load, soc) buffers."""
        rate = model.mapped("fuel_soc", n, lambda a, p, s, y: ca.jacobian(y[model.index("fuel_mass_flow")], s))
        args, out = np.zeros((3, n)), np.zeros(n)
        buffer, evaluate = rate.buffer()
        for i in range(3):
            buffer.set_arg(i, memoryview(args[i]))
        buffer.set_res(0, memoryview(out))
        return args, out, buffer, evaluate

    def terminal_value(self, load: np.ndarray, path: np.ndarray, rate: np.ndarray | None = None) -> float:
        """The worth [kg per unit SoC] of the SoC left at the horizon's end (``load`` and the
        plan's SoC ``path`` over the horizon; ``rate``: the fuel flow's SoC derivative along
        them if known, as the QP's build gives it).

        At the mission's end it is ``soc_value``, the figure the comparison scores with.
        Earlier, a lower SoC (a lower battery voltage, so a lower bus voltage) also makes
        every later second's fuel flow higher: the co-state of SoC, ``d lambda/dt =
        d(fuel flow)/d(soc)`` (Pontryagin; SoC's own rate does not depend on SoC), adds
        the fuel flow's SoC sensitivity, averaged over the plan, times the time that is
        left after the horizon.
        """
        o, m = self.objective, self.model
        remaining = self.end - self.time - m.h * self.horizon if self.end is not None else 0.0
        if remaining <= 0.0:
            return o.soc_value
        if rate is None:
            args, rate, _, evaluate = self._fuel_soc
            args[0], args[1], args[2] = self.plan, load, path[:-1]
            evaluate()
        return o.soc_value - remaining * float(np.add.reduce(rate) / rate.size)  # np.mean's sum and division

    def problem(self, t: float, soc: float) -> tuple[float, np.ndarray, np.ndarray]:
        """Measured SoC, the load forecast over the horizon and the SoC floors at its step ends.

        A forecast with fewer values than asked for is padded with its last value (and
        ``short_forecast`` counts the calls that needed it)."""
        times = t + self.offsets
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
            qp, path = self.qp.build(soc, load, floor, self.plan, self.applied)
            # the terminal SoC soc_0 - sum c_j a_j valued at terminal_value, not at soc_value
            terminal = self.terminal_value(load, path, self.qp.fuel_soc / self.model.h)
            np.multiply(self.qp.c, terminal - self.objective.soc_value, out=self.step_q)
            self.step_q /= FUEL_SCALE
            qp.q[:self.horizon] += self.step_q
            z, diagnostics = self.qp.solve(qp, self.warm)
            total, solve_s = total + diagnostics["iterations"], solve_s + diagnostics["solve_s"]
            if z is None:
                break
            plan = np.minimum(np.maximum(self.qp.unpack(z)[0], self.qp.bounds[0]), self.qp.bounds[1])  # np.clip's values
            step, self.plan, self.warm = np.abs(plan - self.plan).max(), plan, z
            if step < tolerance:
                break
        return {**diagnostics, "iterations": total, "solve_s": solve_s, "qps": k + 1}

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        soc, load, floor = self.problem(t, float(signals["soc"]))
        self.time = t
        diagnostics = self.optimise(soc, load, floor, self.iterations if self.warm is not None else self.cold_iterations)
        self.solved = self.solved or bool(diagnostics["success"])
        if not self.solved:
            self.plan[:] = self.qp.bounds[0]
        self.applied = float(self.plan[0])
        value = self.tracking(self.applied, signals)
        self.plan = np.concatenate((self.plan[1:], self.plan[-1:]))  # np.r_ takes 5 times as long
        if self.warm is not None:
            self.warm = self.shift(self.warm)
        return [value], {**diagnostics, "fallback": int(not diagnostics["success"]), "share": self.applied,
                            "short_forecast": self.short_forecast, "bias": self.tracking.bias}

    def shift(self, warm: Any) -> Any:
        """The last solution moved one step on: the next call's warm start (the QP's duals with it)."""
        return self.qp.shift(warm)

    def law(self, name: str = "mpc_qp") -> HostLaw:
        """This controller as a host law at the model's step, reading SoC and the present load."""
        return HostLaw(name, self.model.h, READS, (self.output,), self)

