"""Rule-based energy management of the passive power unit: the SoC-scheduled power follower.

The engine follows the load while the battery carries a share of the load current
scheduled by SoC: ``share = max_share clip((soc - soc_low) / (soc_high - soc_low), 0, 1)``
(all the battery can give above ``soc_high``, nothing below ``soc_low``: the landing
reserve). The throttle tracks that battery current with the one discrete PID law
(:class:`hybriddesign.control.pid.PID`, reverse acting: more throttle, less battery
current), so the rule needs no model. The engine is never switched off (a multirotor's
engine-generator feeds the bus throughout), so the thermostat's "engine off" state is the
throttle floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.pid import PID, PIDGains

READS = ("battery_current", "load_current", "soc")


@dataclass(frozen=True)
class Schedule:
    """The battery's share of the load current against SoC."""

    soc_low: float = 0.3
    soc_high: float = 0.8
    max_share: float = 0.3

    def __post_init__(self) -> None:
        if not 0.0 <= self.soc_low < self.soc_high <= 1.0:
            raise ValueError(f"Schedule: soc_low = {self.soc_low}, soc_high = {self.soc_high}: "
                             "expected 0 <= soc_low < soc_high <= 1")
        if not 0.0 <= self.max_share <= 1.0:
            raise ValueError(f"Schedule: max_share = {self.max_share}, expected within [0, 1]")

    def share(self, soc: float) -> float:
        return self.max_share * float(np.clip((soc - self.soc_low) / (self.soc_high - self.soc_low), 0.0, 1.0))


class PowerFollower:
    """Host-law update ``(t, signals) -> ([throttle_cmd], diagnostics)`` of the power follower.

    ``gain`` [throttle per A] and ``integral_time`` [s] tune the battery-current loop;
    ``throttle0`` preloads its integrator (bumpless start).
    """

    def __init__(self, schedule: Schedule, period: float, throttle0: float, gain: float = 1e-2,
                 integral_time: float = 1.0, throttle_min: float = 0.3) -> None:
        self.schedule, self.period = schedule, float(period)
        self.pid = PID(PIDGains(kp=-gain, ti=integral_time, u_min=throttle_min, u_max=1.0), period)
        self.pid.reset(throttle0)

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        target = self.schedule.share(signals["soc"]) * signals["load_current"]
        u = self.pid.step(target, signals["battery_current"])
        return [u], {"status": "ok", "battery_target_a": target}

    def law(self, name: str = "power_follower") -> HostLaw:
        return HostLaw(name, self.period, READS, ("throttle_cmd",), self)
