"""Energy-management MPC: the coarse prediction model, the NMPC plan, its fallback and its closed loop."""

import itertools

import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.control.rules import PowerFollower, Schedule
from hybriddesign.control.mpc import dp
from hybriddesign.models import battery as bat
from hybriddesign.control.mpc.ltv import LinearMPC, solve_cvxpy
from hybriddesign.control.mpc.model import CoarseModel
from hybriddesign.control.mpc.nmpc import NonlinearMPC
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.powertrain import topologies as T
from hybriddesign.sim.simulate import simulate


@pytest.fixture(scope="module")
def setup():
    L = presets.load
    topo = T.passive(L("engine", "zenoah-g320rc"), L("generator", "maytech-mto6374-170"),
                     L("rectifier", "three-phase-schottky-bridge"), L("battery", "lipo-12s-10000-25c"),
                     L("bus", "thesis-passive-48v"))
    point = topo.steady_state({"throttle_cmd": 0.5}, {"load_power": 1500.0}, soc=0.6)
    return topo, point, CoarseModel.build(topo.plant, 2.0)


def pulsed(t):
    return np.where(np.asarray(t) % 60.0 < 20.0, 2400.0, 1200.0)


def on_full_plant(topo, point, law, t_end, load=pulsed):
    """The full plant at 10 ms steps under ``law`` and ``load`` [W] (the pulsed load by default)."""
    return simulate(topo.plant, point.states, [law], {"load_power": load}, t_end, step=1e-2,
                    method="backward_euler", newton_iterations=4, u0=point.inputs)


def test_coarse_step_holds_the_steady_state_and_drains_soc_at_the_battery_current(setup):
    topo, point, model = setup
    x0 = topo.plant.pack("states", point.states)
    x, y = model.rollout(x0, np.full(3, point.inputs["throttle_cmd"]), np.full(3, 1500.0))
    fast = [topo.plant.index("states", n) for n in ("speed", "generator_current", "v_bus")]
    np.testing.assert_allclose(x[fast, -1], x0[fast], rtol=1e-3)
    capacity = presets.load("battery", "lipo-12s-10000-25c").capacity
    drop = x0[topo.plant.index("states", "soc")] - x[topo.plant.index("states", "soc"), -1]
    assert drop == pytest.approx(3 * 2.0 * point.outputs["battery_current"] / capacity, rel=1e-2)


def test_bad_arguments_are_named(setup):
    topo, _, model = setup
    with pytest.raises(ValueError, match="prediction step h"):
        CoarseModel.build(topo.plant, 0.0)
    with pytest.raises(ValueError, match="horizon"):
        NonlinearMPC(model, Objective(soc_value=0.5), 0, pulsed, 0.5)
    with pytest.raises(ValueError, match="bus_min"):
        Objective(soc_value=0.5, bus_min=60.0)


def test_nmpc_plan_spends_fuel_when_soc_is_dear_and_battery_when_it_is_cheap(setup):
    """With SoC worth more than the fuel that replaces it the plan runs the engine harder."""
    _, point, model = setup
    throttles = {}
    for value in (0.5, 0.05):
        mpc = NonlinearMPC(model, Objective(soc_value=value), 8, pulsed, 0.5)
        u, diag = mpc(0.0, point.states)
        assert diag["success"] and diag["fallback"] == 0, diag["status"]
        throttles[value] = u[0]
    assert throttles[0.5] > throttles[0.05] + 0.1


def test_solver_failure_falls_back_and_is_reported(setup):
    _, point, model = setup
    mpc = NonlinearMPC(model, Objective(soc_value=0.5), 8, pulsed, 0.42, options={"ipopt.max_iter": 1})
    u, diag = mpc(0.0, point.states)
    assert u == [0.42] and diag["fallback"] == 1 and diag["status"] == "Maximum_Iterations_Exceeded"


def test_nmpc_drives_the_full_plant_as_a_host_law(setup):
    topo, point, model = setup
    result = on_full_plant(topo, point, NonlinearMPC(model, Objective(soc_value=0.5), 5, pulsed, 0.5).law(), 6.0)
    assert result.completed, result.events
    calls = result.diagnostics["energy_nmpc"]
    assert len(calls) == 4 and (calls["fallback"] == 0).all()
    assert 40.0 < result.frame["bus_voltage"].min() and result.frame["bus_voltage"].max() < 52.0


def test_ltv_qp_equals_its_cvxpy_statement(setup):
    _, point, model = setup
    mpc = LinearMPC(model, Objective(soc_value=0.5), 8, pulsed, 0.5)
    x0 = model.plant.pack("states", point.states)
    mpc(0.0, point.states)
    qp = mpc.qp(x0, pulsed(2.0 * np.arange(8)), 0.5)
    z_osqp, diag = mpc.solve(qp)
    z_cvxpy = solve_cvxpy(qp)
    assert diag["success"]
    np.testing.assert_allclose(z_osqp, z_cvxpy, atol=1e-5)
    objective = lambda z: 0.5 * z @ (qp.P + qp.P.T - np.diag(qp.P.diagonal())) @ z + qp.q @ z  # noqa: E731
    assert objective(z_osqp) == pytest.approx(objective(z_cvxpy), rel=1e-6, abs=1e-6)


def test_ltv_iterations_reach_the_nmpc_move_and_predict_the_nonlinear_rollout(setup):
    _, point, model = setup
    objective = Objective(soc_value=0.5)
    u_nl, _ = NonlinearMPC(model, objective, 8, pulsed, 0.5)(0.0, point.states)
    ltv = LinearMPC(model, objective, 8, pulsed, 0.5)
    for _ in range(8):  # real-time iterations at a frozen state converge to the NLP's plan
        u_qp, diag = ltv(0.0, point.states)
        assert diag["fallback"] == 0
    assert u_qp[0] == pytest.approx(u_nl[0], abs=0.02)
    x0 = model.plant.pack("states", point.states)
    x, _ = model.rollout(x0, np.r_[u_qp, ltv.u_plan[:-1]], pulsed(2.0 * np.arange(8)))
    soc = model.plant.index("states", "soc")
    np.testing.assert_allclose(ltv.x_plan[soc, 1:-1], x[soc, 2:], atol=1e-4)


def test_ltv_drives_the_full_plant_as_a_host_law(setup):
    topo, point, model = setup
    result = on_full_plant(topo, point, LinearMPC(model, Objective(soc_value=0.5), 5, pulsed, 0.5).law(), 6.0)
    assert result.completed, result.events
    assert (result.diagnostics["energy_ltv"]["fallback"] == 0).all()
    assert result.frame["bus_voltage"].max() < 52.0


def test_power_follower_holds_the_scheduled_battery_share(setup):
    topo, point, _ = setup
    schedule = Schedule(soc_low=0.3, soc_high=0.8, max_share=0.5)
    result = on_full_plant(topo, point, PowerFollower(schedule, 0.1, point.inputs["throttle_cmd"]).law(), 20.0,
                           load=1500.0)
    assert result.completed, result.events
    end = result.frame.iloc[-1]
    assert end["battery_current"] == pytest.approx(schedule.share(end["soc"]) * end["load_current_output"], rel=0.02)
    with pytest.raises(ValueError, match="soc_low"):
        Schedule(soc_low=0.9, soc_high=0.8)


def synthetic_table():
    """Battery current grows with the choice; fuel falls with it, convexly (a quasi-static split)."""
    choice, load, soc = np.array([0.0, 0.5, 1.0]), np.array([1000.0, 2000.0]), np.array([0.0, 1.0])
    current = 20.0 * choice[:, None, None] * load[None, :, None] / 1000.0 + 0 * soc
    fuel = 1e-4 * (load[None, :, None] / 1000.0) * (1.0 - 0.6 * choice[:, None, None] + 0.2 * choice[:, None, None] ** 2) + 0 * soc
    ones = np.ones_like(current)
    return dp.QuasiStatic(choice, load, soc, {"battery_current": current, "fuel_mass_flow": fuel,
                                             "bus_voltage": 46.0 * ones, "throttle_cmd": 0.5 * ones})


def test_dp_equals_brute_force_within_its_grid_error():
    table, h, capacity = synthetic_table(), 10.0, 3600.0
    load = np.array([1000.0, 2000.0, 1500.0, 2000.0, 1000.0])
    objective = Objective(soc_value=2e-3, soc_min=0.3, slack_weight=1.0)
    result, error = dp.grid_error(table, load, h, capacity, objective, 0.6, np.linspace(0.0, 1.0, 201))
    best = np.inf
    for plan in itertools.product(range(3), repeat=len(load)):
        soc, cost = 0.6, 0.0
        for k, i in enumerate(plan):
            c, f, nxt, _ = dp._stage(table, objective, load[k], np.array([soc]), h, capacity)
            cost, soc = cost + c[i, 0], nxt[i, 0]
        best = min(best, cost + objective.soc_value * (0.6 - soc))
    assert error < 1e-6
    assert result.cost == pytest.approx(best, abs=max(error, 1e-9))
    assert result.soc[-1] >= 0.3 - 1e-9  # the floor binds at this slack weight


def test_dp_reports_a_mission_the_unit_cannot_fly():
    table = synthetic_table()
    objective = Objective(soc_value=2e-3, bus_max=45.0, slack_weight=1e-3)
    bad = dp.QuasiStatic(table.choice, table.load, table.soc,
                         {**table.values, "throttle_cmd": np.full_like(table.values["throttle_cmd"], 1.5)})
    with pytest.raises(RuntimeError, match="no feasible choice at step 0"):
        dp.solve(bad, np.array([1000.0]), 10.0, 3600.0, objective, 0.6, np.linspace(0, 1, 11))


def test_quasi_static_table_holds_the_bus_below_the_battery_voltage(setup):
    topo, _, _ = setup
    battery = presets.load("battery", "lipo-12s-10000-25c")
    table = dp.quasi_static_table(topo, battery, np.array([0.5, 1.0]), np.array([1200.0, 1500.0]), np.array([0.6]))
    ocv = float(bat.ocv(battery, 0.6))
    np.testing.assert_allclose(table.values["bus_voltage"][:, 0, 0], [ocv - 0.5, ocv - 1.0], atol=1e-6)
    current = table.values["battery_current"]
    assert np.all(np.diff(current, axis=0) > 0)  # a deeper drop: more from the battery
    assert np.all(np.diff(table.values["fuel_mass_flow"], axis=0) < 0)  # and less fuel
