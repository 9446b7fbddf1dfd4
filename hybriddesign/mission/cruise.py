"""The cruise-speed verification of the trajectory OCP: the optimal cruise of a long straight leg against the
speed that minimises the power model's energy per distance."""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission.trajectory import Limits, Trajectory, optimise
from hybriddesign.models import airframe as af
from hybriddesign.models import battery as bt
from hybriddesign.models.constants import GRAVITY


def best_range_speed(v: fl.Vehicle, wind: float = 0.0) -> float:
    """Air speed minimising the bus energy per ground distance of the power model (level flight into ``wind`` m/s)."""
    weight = v.airframe.mass * GRAVITY

    def per_distance(speed: float) -> float:
        drag = -af.drag_force(v.airframe, [speed + wind, 0.0, 0.0])[0]
        return float(fl.thrust_power(v, math.hypot(weight, drag))) / speed

    return float(optimize.minimize_scalar(per_distance, bounds=(0.5, 80.0), method="bounded").x)


def cruise_speed_check(v: fl.Vehicle, battery: bt.BatteryParams, length: float = 4000.0,
                       nodes: int = 40) -> tuple[float, float, Trajectory]:
    """``(optimal cruise speed, best-range speed, trajectory)`` of a minimum-energy straight leg with the
    power and attitude limits relaxed (the unconstrained optimum of the power model)."""
    leg = sg.from_mapping("long leg", {"accel_m_s2": 2.0, "segments": [
        {"kind": "takeoff", "altitude_m": 10.0, "speed_m_s": 2.0},
        {"kind": "cruise", "to_m": [length, 0.0], "speed_m_s": 10.0},
        {"kind": "landing", "speed_m_s": 2.0}]})
    free = Limits(max_speed=80.0, max_tilt=math.radians(70.0), thrust_to_weight=4.0, generator_power=1e4,
                  battery_power=1e4, soc=(0.0, 1.0), soc_final=0.0)
    result = optimise(v, battery, leg, {"energy": 1.0}, free, nodes=nodes)
    first, last = result.leg_nodes[1], result.leg_nodes[2]
    middle = slice(first + (last - first) // 4, last - (last - first) // 4)
    return float(np.median(np.hypot(result.states["vx"], result.states["vy"])[middle])), best_range_speed(v), result
