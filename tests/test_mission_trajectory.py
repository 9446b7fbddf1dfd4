"""Trajectory optimisation with the power unit: best-range speed, power split bounds, infeasible missions."""


import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission import trajectory as tr

VEHICLE = fl.Vehicle(presets.load("airframe", "hexa-x-17in-10kg"), presets.load("propulsor", "tmotor-mn4014-400-p17x5.8"),
                     presets.load("engine", "zenoah-g320rc"))
BATTERY = presets.load("battery", "tattu-6s-10000-25c")
LONG_LEG = sg.from_mapping("leg", {"segments": [{"kind": "cruise", "to_m": [100.0, 0.0], "speed_m_s": 10.0}]})


def test_min_energy_cruise_speed_is_the_best_range_speed():
    cruise, best, result = tr.cruise_speed_check(VEHICLE, BATTERY)
    assert result.success, result.status
    assert 20.0 < best < 40.0  # P ~ |T|^1.5 with quadratic drag: (D/W)^2 = 1/2 at the optimum
    assert cruise == pytest.approx(best, rel=0.05)


def test_flown_optimum_tracks_and_burns_the_fuel_it_planned():
    mission = sg.load("dash")
    result = tr.optimise(VEHICLE, BATTERY, mission, {"fuel": 1.0}, nodes=30)
    flown = sg.fly_references(VEHICLE, tr.references(result, mission, VEHICLE, 0.005), mission.wind, 0.005)
    assert flown.tracking_error < 2.0
    assert flown.fuel == pytest.approx(result.states["fuel"][-1], rel=0.05)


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
