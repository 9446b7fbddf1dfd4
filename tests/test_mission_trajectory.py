"""Trajectory optimisation with the power unit: best-range speed, power split bounds, infeasible missions."""

import math

import numpy as np
import pytest
from scipy import optimize

from hybriddesign import presets
from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission import trajectory as tr
from hybriddesign.models import airframe as af
from hybriddesign.models.propulsor import GRAVITY

VEHICLE = fl.Vehicle(presets.load("airframe", "hexa-x-17in-10kg"), presets.load("propulsor", "tmotor-mn4014-400-p17x5.8"),
                     presets.load("engine", "zenoah-g320rc"))
BATTERY = presets.load("battery", "tattu-6s-10000-25c")
LONG_LEG = sg.from_mapping("leg", {"accel_m_s2": 2.0, "segments": [
    {"kind": "takeoff", "altitude_m": 10.0, "speed_m_s": 2.0},
    {"kind": "cruise", "to_m": [4000.0, 0.0], "speed_m_s": 10.0},
    {"kind": "landing", "speed_m_s": 2.0}]})
FREE = tr.Limits(max_speed=50.0, max_tilt=math.radians(60.0), generator_power=3000.0, battery_power=3000.0,
                 soc=(0.05, 1.0), soc_final=0.05)


def energy_per_distance(speed):
    weight = VEHICLE.airframe.mass * GRAVITY
    drag = -af.drag_force(VEHICLE.airframe, [speed, 0.0, 0.0])[0]
    return float(fl.thrust_power(VEHICLE, math.hypot(weight, drag))) / speed


def test_min_energy_cruise_speed_is_the_best_range_speed():
    best = optimize.minimize_scalar(energy_per_distance, bounds=(1.0, 50.0), method="bounded").x
    result = tr.optimise(VEHICLE, BATTERY, LONG_LEG, {"energy": 1.0}, FREE, nodes=40)
    assert result.success, result.status
    cruise = result.leg_nodes[1] + np.arange(10, 30)
    speed = np.hypot(result.states["vx"], result.states["vy"])[cruise]
    assert np.median(speed) == pytest.approx(best, rel=0.05)


def test_charge_sustaining_split_keeps_every_limit():
    limits = tr.Limits()
    result = tr.optimise(VEHICLE, BATTERY, sg.load("dash"), {"fuel": 1.0}, limits, nodes=30)
    assert result.success, result.status
    assert result.states["soc"][-1] >= 0.8 - 1e-6
    assert np.all(result.inputs["generator_power"] <= limits.generator_power * (1 + 1e-6))
    assert np.all(np.hypot(result.states["vx"], result.states["vy"]) <= limits.max_speed + 1e-6)
    assert result.worst_violation[1] < 1e-6


def test_an_impossible_mission_reports_status_and_the_violated_constraint():
    limits = tr.Limits(soc=(0.2, 0.95), soc_final=0.99)
    result = tr.optimise(VEHICLE, BATTERY, sg.load("dash"), {"fuel": 1.0}, limits, nodes=20, options={"ipopt.max_iter": 200})
    assert not result.success
    assert result.status in ("Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded", "Restoration_Failed")
    assert result.worst_violation[1] > 1e-3


def test_bad_objective_is_named():
    with pytest.raises(ValueError, match="objective"):
        tr.optimise(VEHICLE, BATTERY, LONG_LEG, {"speed": 1.0})
