"""Trajectory optimisation with the power unit: best-range speed, power split bounds, infeasible missions."""


from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign import presets
from hybriddesign.mission import cruise
from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission import trajectory as tr
from hybriddesign.models import airframe as af
from hybriddesign.models import propulsor as pr

VEHICLE = fl.Vehicle(presets.load("airframe", "hexa-x-17in-10kg"), presets.load("propulsor", "tmotor-mn4014-400-p17x5.8"),
                     presets.load("engine", "zenoah-g320rc"))
BATTERY = presets.load("battery", "tattu-6s-10000-25c")
LONG_LEG = sg.from_mapping("leg", {"segments": [{"kind": "cruise", "to_m": [100.0, 0.0], "speed_m_s": 10.0}]})


def test_min_energy_cruise_speed_is_the_best_range_speed():
    speed, best, result = cruise.cruise_speed_check(VEHICLE, BATTERY)
    assert result.success, result.status
    assert 20.0 < best < 40.0  # P ~ |T|^1.5 with quadratic drag: (D/W)^2 = 1/2 at the optimum
    assert speed == pytest.approx(best, rel=0.05)


def test_flown_optimum_tracks_and_burns_the_fuel_it_planned():
    mission = sg.load("dash")
    result = tr.optimise(VEHICLE, BATTERY, mission, {"fuel": 1.0}, nodes=30)
    flown = sg.fly_references(VEHICLE, tr.references(result, mission, 0.005), mission.wind, 0.005)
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


def _failed_with_best_point(result: tr.Trajectory) -> str:
    """The failed result's worst constraint group, after checking it carries the solver's last point."""
    assert not result.success
    assert result.status in ("Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded", "Restoration_Failed")
    assert result.states["x"].size == result.time.size and np.all(np.isfinite(result.states["soc"]))
    name, amount = result.worst_violation
    assert amount > 1e-3 and name in result.violations
    return name


def test_a_mission_beyond_the_power_unit_reports_status_and_the_violated_constraint():
    # 300 W of generator and 0.05 of SoC cannot lift the hexa (hover about 1.2 kW) for a minute
    limits = tr.Limits(generator_power=300.0, soc=(0.75, 0.95), soc_final=0.75)
    result = tr.optimise(VEHICLE, BATTERY, sg.load("dash"), {"fuel": 1.0}, limits, nodes=20, options={"ipopt.max_iter": 50})
    _failed_with_best_point(result)
    assert result.shortfall.startswith("generator 300 W below hover")


def test_an_unreachable_waypoint_reports_status_and_the_violated_constraint():
    # at 0.1 m/s the 100 m leg would take 1000 s, beyond the 20x planned 20 s the leg may stretch to
    result = tr.optimise(VEHICLE, BATTERY, LONG_LEG, {"fuel": 1.0}, tr.Limits(max_speed=0.1), nodes=10,
                         options={"ipopt.max_iter": 50})
    _failed_with_best_point(result)


def test_contradictory_limits_are_named():
    with pytest.raises(ValueError, match="soc_final = 0.99"):
        tr.Limits(soc=(0.2, 0.95), soc_final=0.99)


def test_bad_objective_is_named():
    with pytest.raises(ValueError, match="objective"):
        tr.optimise(VEHICLE, BATTERY, LONG_LEG, {"speed": 1.0})


def test_rigid_body_agrees_with_the_point_mass_and_keeps_its_tilt():
    limits = tr.Limits(max_tilt=0.3)
    leg = sg.from_mapping("leg", {"segments": [{"kind": "cruise", "to_m": [400.0, 0.0], "speed_m_s": 10.0}]})
    point, rigid = (tr.optimise(VEHICLE, BATTERY, leg, {"energy": 1.0}, limits, nodes=20, model=m) for m in tr.MODELS)
    assert point.success and rigid.success, (point.status, rigid.status)
    assert np.all(np.cos(rigid.states["phi"]) * np.cos(rigid.states["theta"]) >= np.cos(0.3) - 1e-6)
    # unequal rotor speeds (attitude changes) can only cost power: P ~ T^1.5 is convex
    assert point.states["energy"][-1] <= rigid.states["energy"][-1] * (1 + 1e-3)
    assert rigid.states["energy"][-1] == pytest.approx(point.states["energy"][-1], rel=0.05)


def test_a_mission_in_thin_hot_air_needs_more_rotor_power_and_lapses_its_engine():
    from hybriddesign.models import atmosphere
    from hybriddesign.models import propulsor as pr
    from hybriddesign.models.constants import GRAVITY
    from hybriddesign.studies.kinds import mission as kind

    hardware = {role: presets.load(*name.split("/")) for role, name in kind.HARDWARE.items()}
    sea, hot = (kind.in_air(hardware, *air) for air in ((0.0, 0.0), (2000.0, 20.0)))
    ratio = atmosphere.air_density(2000.0, 20.0) / atmosphere.air_density(0.0)
    (vs, vh), thrust = (kind.vehicle(h, 6, 0.75) for h in (sea, hot)), 20.0 * GRAVITY / 6

    def shaft_power(v):
        speed = pr.hover_speed(v.propulsor, thrust)
        return float(speed * pr.torque(v.propulsor, speed))

    assert shaft_power(vh) == pytest.approx(shaft_power(vs) / np.sqrt(ratio), rel=1e-9)  # eq. 3.132-3.135
    assert fl.thrust_power(vh, 6 * thrust) > fl.thrust_power(vs, 6 * thrust)
    assert hot["engine"].ambient_pressure == pytest.approx(atmosphere.pressure(2000.0), rel=1e-12)
    engine = 0.8 * 0.75 * atmosphere.power_lapse(2000.0, 20.0) * hardware["engine"].max_power  # 1116 W, lapse 0.775
    assert kind.generator_limit(sea, 0.75) == hardware["generator"].continuous_power  # 1200 W < 0.8 x 0.75 x 2400 W
    assert kind.generator_limit(hot, 0.75) == pytest.approx(engine, rel=1e-12)
    assert engine < hardware["generator"].continuous_power
    with pytest.raises(ValueError, match="altitude_m"):
        kind.MissionOptions(altitude_m=12000.0)


def test_the_20_node_dash_keeps_its_optimum():
    # fuel (the objective) and duration of the 20-node dash solved by the mapped defect and bus-power functions: a
    # reformulation of the NLP (one SX stage per interval, say: the same 100-node fuel to 2e-13) may not move them
    result = tr.optimise(VEHICLE, BATTERY, sg.load("dash"), {"fuel": 1.0}, nodes=20)
    assert result.success, result.status
    assert result.states["fuel"][-1] == pytest.approx(0.035792319049876085, rel=1e-6)
    assert result.time[-1] == pytest.approx(116.1706116275009, rel=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0), st.floats(40.0, 300.0))
def test_point_mass_guess_points_the_rigid_body_thrust_along_the_thrust_vector(fx, fy, lift):
    thrust = np.array([[fx], [fy], [-lift], [500.0]])
    x, u = tr._rigid_from_point_mass(VEHICLE, np.zeros((9, 2)), thrust)
    phi, theta, psi = x[6:9, 0]
    along = -af.rotation_matrix(phi, theta, psi)[:, 2] * np.sum(pr.thrust(VEHICLE.propulsor, u[:-1, 0]))
    np.testing.assert_allclose(along, thrust[0:3, 0], rtol=1e-9, atol=1e-9)
    assert u[-1, 0] == 500.0


def test_generator_below_hover_names_the_shortfall():
    limits = tr.Limits(generator_power=1000.0)  # hover about 1.18 kW: charge-sustaining hover is impossible
    message = tr.power_shortfall(VEHICLE, BATTERY, sg.load("inspection"), limits)
    assert message.startswith("generator 1000 W below hover 118") and "0.0 Wh" in message
    assert tr.power_shortfall(VEHICLE, BATTERY, sg.load("inspection"), tr.Limits()) == ""
    on_battery = tr.Limits(generator_power=1000.0, soc_final=0.5)  # the 120 s hover on 0.3 of the pack's SoC
    assert tr.power_shortfall(VEHICLE, BATTERY, sg.load("inspection"), on_battery) == ""


def test_rigid_body_minimum_time_converges_from_the_point_mass_solution():
    limits, dash = tr.Limits(soc_final=0.4), sg.load("dash")
    point = tr.optimise(VEHICLE, BATTERY, dash, {"time": 1.0, "fuel": 0.1}, limits, nodes=20)
    rigid = tr.optimise(VEHICLE, BATTERY, dash, {"time": 1.0, "fuel": 0.1}, limits, nodes=20, model="rigid_body",
                        guess=point)
    assert point.success and rigid.success, (point.status, rigid.status)
    assert rigid.iterations < 200
    # the attitude within an interval shapes the thrust finer than the point mass's held vector: close, not above
    assert rigid.time[-1] == pytest.approx(point.time[-1], rel=0.03)


def test_a_re_solve_of_the_built_nlp_matches_a_fresh_build():
    # take-off mass, steady wind and initial SoC are parameters of the built NLP: solving it again for other values
    # must give the optimum a new build for those values gives
    solver = tr.MissionSolver(VEHICLE, BATTERY, sg.load("dash"), {"fuel": 1.0}, nodes=20)
    assert solver.solve().success
    lighter = replace(VEHICLE, airframe=VEHICLE.airframe.replace(mass=VEHICLE.airframe.mass - 0.5))
    mission = sg.load("dash")
    mission = replace(mission, wind=replace(mission.wind, steady=(1.0, 2.0, 0.0)))
    again = solver.solve(mass=lighter.airframe.mass, wind=(1.0, 2.0, 0.0), soc0=0.85)
    fresh = tr.optimise(lighter, BATTERY, mission, {"fuel": 1.0}, nodes=20, soc0=0.85)
    assert again.success and fresh.success, (again.status, fresh.status)
    assert again.states["fuel"][-1] == pytest.approx(fresh.states["fuel"][-1], rel=1e-6)
    assert again.states["soc"][0] == pytest.approx(0.85)
    assert again.states["fuel"][-1] < 0.035792319049876085  # lighter: less fuel than the pinned 20-node dash


def test_the_mission_kind_runs_end_to_end_and_reports_a_flyable_mission():
    from hybriddesign.studies.kinds import mission as kind
    from hybriddesign.studies.registry import RunContext, Study

    hardware = {role: presets.load(*name.split("/")) for role, name in kind.HARDWARE.items()}
    opt = kind.MissionOptions(mission="dash", objective={"time": 1.0, "fuel": 0.1}, nodes=20, soc_final=0.4)
    m = kind.mission(Study("t", "mission", opt, hardware), RunContext()).metrics
    assert m["converged"] == 1 and m["cannot_fly"] == ""
    assert m["tracking_error_max_m"] < 2.0 and m["fuel_saving_vs_constant_speed_pct"] > 0.0
