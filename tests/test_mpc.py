"""Energy-management MPC: the quasi-static model, the QP and its cvxpy statement, SQP against ipopt,
the fallback, DP, and the controllers on the full plant through the mission harness."""

import hashlib
import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybriddesign import presets
from hybriddesign.control import loops
from hybriddesign.control.mpc import dp, units
from hybriddesign.control.mpc.ltv import LinearMPC, Tracking
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel
from hybriddesign.control.mpc.nmpc import NonlinearMPC
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.control.mpc.qp import NL, EnergyQP, solve_cvxpy
from hybriddesign.control.rules import PowerFollower, Schedule
from hybriddesign.powertrain import topologies as T
from hybriddesign.sim import harness

L = presets.load
BATTERY = L("battery", "lipo-12s-10000-25c")


@pytest.fixture(scope="module")
def setup():
    topo = T.passive(L("engine", "zenoah-g320rc"), L("generator", "maytech-mto6374-170"),
                     L("rectifier", "three-phase-schottky-bridge"), BATTERY, L("bus", "thesis-passive-48v"))
    grid = Grid(np.linspace(0.0, 0.9, 6), np.linspace(300.0, 2700.0, 5), np.linspace(0.1, 1.0, 4))
    hardware = {"engine": L("engine", "zenoah-g320rc"), "generator": L("generator", "maytech-mto6374-170"),
                "battery": BATTERY, "bus": L("bus", "thesis-passive-48v")}
    return topo, QuasiStaticModel.build(units.passive(topo, hardware), hardware, grid, 1.0, jit=False)  # the VM: no compile in tests


def pulsed(t):
    t = np.asarray(t, dtype=float)
    return np.where(t % 60.0 < 20.0, 2400.0, 1200.0), np.full(t.shape, 30.0)


def test_the_table_is_the_plants_steady_state(setup):
    topo, model = setup
    share, power, soc = 0.54, 1500.0, 0.7
    y = model.evaluate(share, power, soc)
    point = topo.steady_state({"throttle_cmd": model.throttle(share, power, soc)}, {"load_power": power}, soc=soc,
                              guess={"v_bus": float(y["bus_voltage"]), "generator_current": float(y["generator_current"])})
    assert point.outputs["battery_current"] == pytest.approx(model.current(share, power), rel=0.05)
    assert point.outputs["fuel_mass_flow"] == pytest.approx(float(y["fuel_mass_flow"]), rel=0.02)
    assert all(error < bound for error, bound in zip(model.fit_error.values(), (1e-5, 0.5, 100.0, 1.0, 0.1)))
    assert model.soc_next(soc, share, power) == pytest.approx(soc - model.current(share, power) / BATTERY.charge)


def test_bad_arguments_are_named(setup):
    _, model = setup
    with pytest.raises(ValueError, match="share"):
        Grid(np.array([0.0, 0.5]), np.linspace(0, 1, 4), np.linspace(0, 1, 4))
    with pytest.raises(ValueError, match="prediction step h"):
        QuasiStaticModel.from_table(model.grid, model.table, 0.0, BATTERY, 48.0)
    with pytest.raises(ValueError, match="horizon"):
        LinearMPC(model, Objective(soc_value=0.3), 1, pulsed)
    with pytest.raises(ValueError, match="SoC floor block = 0"):
        EnergyQP(model, Objective(soc_value=0.3), 5, block=0)
    with pytest.raises(ValueError, match="bus_min"):
        Objective(soc_value=0.3, bus_min=60.0)
    with pytest.raises(ValueError, match="qp_solver"):
        NonlinearMPC(model, Objective(soc_value=0.3), 5, pulsed, qp_solver="quadprog")
    with pytest.raises(ValueError, match="no such load profile"):
        harness.load_mission("moon")


def test_osqp_solves_the_qp_its_cvxpy_statement_solves(setup):
    _, model = setup
    qp_ = EnergyQP(model, Objective(soc_value=0.3), 20, settings={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 50000})
    load, _ = pulsed(np.arange(20.0))
    problem, _ = qp_.build(0.8, load, np.full(20, 0.25), np.full(20, 0.4), 0.4)
    z, info = qp_.solve(problem)
    assert info["success"], info
    np.testing.assert_allclose(z[:20], solve_cvxpy(problem)[:20], atol=1e-3)


def hover(t):
    t = np.asarray(t, dtype=float)
    return np.full(t.shape, 1500.0), np.full(t.shape, 30.0)


@pytest.mark.parametrize("forecast, soc_value, end", [(pulsed, 0.3, None), (hover, 1.0, None), (pulsed, 0.3, 1200.0)])
def test_closed_loop_plans_do_not_move_with_the_osqp_tolerance_and_no_qp_falls_back(setup, forecast, soc_value, end):
    """Shares inside and at their bound; with the co-state terminal value the optimum is flat (the study's case)."""
    _, model = setup
    shares = []
    for eps in (1e-4, 1e-7):
        law = LinearMPC(model, Objective(soc_value=soc_value), 20, forecast,
                        settings={"eps_abs": eps, "eps_rel": eps, "max_iter": 20000}, end=end)
        soc, applied = 0.8, []
        for t in range(15):
            load = float(forecast(t)[0])
            _, diagnostics = law(float(t), {"soc": soc, "load_power": load})
            assert diagnostics["fallback"] == 0, (eps, t, diagnostics["status"])
            applied.append(diagnostics["share"])
            soc = model.soc_next(soc, diagnostics["share"], load)
        shares.append(applied)
    np.testing.assert_allclose(shares[0], shares[1], atol=1e-3)


def test_a_closed_loop_plans_bit_for_bit_as_recorded(setup):
    """50 steps of the co-state MPC: the digest of every applied share and kept plan, recorded before the
    QP step's Python overhead was cut; any change to the numbers handed to OSQP changes it. Re-recorded
    for the SoC floor in blocks of 5 (qp.py's doc; OSQP's path, not the QP, changed: mpc_vs_pid's
    equivalent fuel moved by at most 1.6e-4 g, no violation, still below PID and rules), and for the
    table's share 0 and bus-voltage fit (model.py's doc)."""
    _, model = setup
    law, soc, digest = LinearMPC(model, Objective(soc_value=0.3), 20, pulsed, end=1200.0), 0.8, hashlib.sha256()
    for t in range(50):
        load = float(pulsed(t)[0])
        _, diagnostics = law(float(t), {"soc": soc, "load_power": load})
        digest.update(np.float64(diagnostics["share"]).tobytes() + law.plan.tobytes())
        soc = model.soc_next(soc, diagnostics["share"], load)
    assert digest.hexdigest() == "2a49591a2fa25edb884aef2bf052da74fda302902694634fb9a736d0c50c4762"


def test_the_in_place_qp_update_equals_a_fresh_build(setup):
    _, model = setup
    objective, rng = Objective(soc_value=0.3), np.random.default_rng(0)
    used, fresh = EnergyQP(model, objective, 12), EnergyQP(model, objective, 12)
    args = [(0.9 - 0.1 * i, rng.uniform(300.0, 2700.0, 12), rng.uniform(0.2, 0.3, 12), rng.uniform(0.0, 0.9, 12),
             0.1 * i) for i in range(2)]
    used.build(*args[0])
    (a, soc_a), (b, soc_b) = used.build(*args[1]), fresh.build(*args[1])
    np.testing.assert_array_equal(soc_a, soc_b)
    for name in ("P", "A"):
        np.testing.assert_array_equal(getattr(a, name).toarray(), getattr(b, name).toarray())
    for name in ("q", "l", "u"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize("end", [None, 1200.0])  # the terminal SoC at soc_value, or at its co-state
def test_sqp_on_osqp_reaches_the_ipopt_plan(setup, end):
    _, model = setup
    objective = Objective(soc_value=0.3)
    sqp = NonlinearMPC(model, objective, 15, pulsed, max_iterations=30, tolerance=1e-5,
                       settings={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 50000}, end=end)
    ipopt = NonlinearMPC(model, objective, 15, pulsed, method="ipopt", end=end)
    signals = {"soc": 0.8, "load_power": 2400.0}
    for law in (sqp, ipopt):
        _, diagnostics = law(0.0, signals)
        assert diagnostics["success"], diagnostics
    np.testing.assert_allclose(np.r_[sqp.applied, sqp.plan[:-1]], np.r_[ipopt.applied, ipopt.plan[:-1]], atol=5e-3)


def test_a_solver_failure_falls_back_to_the_last_plan_and_is_reported(setup):
    _, model = setup
    law = LinearMPC(model, Objective(soc_value=0.3), 10, pulsed, cold_iterations=1, output="throttle_cmd")
    law(0.0, {"soc": 0.8, "load_power": 1200.0})
    plan = law.plan.copy()
    law.qp.solver.update_settings(max_iter=1)
    u, diagnostics = law(1.0, {"soc": 0.8, "load_power": 1200.0})
    assert diagnostics["fallback"] == 1 and diagnostics["status"] == "maximum iterations reached"
    assert diagnostics["share"] == pytest.approx(plan[0]) and 0.0 < u[0] <= 1.0


def test_a_failure_before_any_solved_plan_applies_the_lowest_share_not_the_start_guess(setup):
    _, model = setup
    law = LinearMPC(model, Objective(soc_value=0.3), 10, pulsed, share0=0.3, settings={"max_iter": 1},
                    cold_iterations=1, output="throttle_cmd")
    u, diagnostics = law(0.0, {"soc": 0.8, "load_power": 1200.0})
    assert diagnostics["fallback"] == 1 and diagnostics["status"] == "maximum iterations reached"
    assert diagnostics["share"] == model.grid.share[0] and 0.0 < u[0] <= 1.0


def test_a_short_forecast_and_a_start_below_the_floor_still_give_a_plan(setup):
    _, model = setup
    law = LinearMPC(model, Objective(soc_value=0.3, soc_min=0.5), 10, lambda t: (np.full(3, 1500.0), np.zeros(3)),
                    output="throttle_cmd")
    u, diagnostics = law(0.0, {"soc": 0.4, "load_power": 1500.0})
    assert diagnostics["success"] and diagnostics["short_forecast"] == 1
    assert diagnostics["share"] < 0.05 and 0.0 < u[0] <= 1.0  # below the floor: the engine carries the load


def test_the_terminal_soc_is_worth_its_costate_to_the_missions_end(setup):
    _, model = setup
    objective = Objective(soc_value=0.3)
    load, share, soc = np.full(10, 1500.0), np.full(10, 0.3), 0.8 - 0.001 * np.arange(11)
    law = LinearMPC(model, objective, 10, pulsed, end=1000.0)
    law.plan[:] = share
    rate = np.gradient(model.evaluate(share[:, None], load[:, None], soc[:-1, None] + [[-1e-4, 0.0, 1e-4]])
                       ["fuel_mass_flow"], 1e-4, axis=1)[:, 1]
    assert np.mean(rate) < 0  # a fuller battery holds the bus higher: less fuel
    assert law.terminal_value(load, soc) == pytest.approx(0.3 - (1000.0 - 10.0) * np.mean(rate), rel=1e-4)
    law.time = 990.0  # the horizon reaches the mission's end
    assert law.terminal_value(load, soc) == 0.3
    assert LinearMPC(model, objective, 10, pulsed).terminal_value(load, soc) == 0.3
    law.time = 0.0  # the QP build's fuel-SoC derivative, as the controller uses it, gives the same value
    _, path = law.qp.build(0.8, load, np.full(10, 0.2), share, 0.3)
    assert law.terminal_value(load, path, law.qp.fuel_soc / model.h) == pytest.approx(law.terminal_value(load, path),
                                                                                     rel=1e-9)


def test_the_solution_and_duals_move_one_step_on_with_the_plan(setup):
    _, model = setup
    qp_, n = EnergyQP(model, Objective(soc_value=0.3), 7, block=3), 7  # drops at the ends of steps 2 and 5
    qp_.build(0.8, np.full(n, 1500.0), np.full(n, 0.2), np.full(n, 0.3), 0.3)
    qp_.duals = np.arange((NL + 3) * n + 2, dtype=float)
    limits, rest = qp_.duals[:NL * n].reshape(n, NL).copy(), qp_.duals[NL * n:].copy()
    z = np.r_[np.arange(2.0 * n), -1.0, -2.0]
    warm = qp_.shift(z)
    later = [1, 2, 3, 4, 5, 6, 6]
    np.testing.assert_array_equal(warm[:2 * n], np.r_[z[:n][later], z[n:2 * n][later]])  # shares, slacks
    np.testing.assert_allclose(warm[2 * n:], np.cumsum(qp_.c * warm[:n])[[2, 5]] / 0.01)  # c constant: same load
    np.testing.assert_array_equal(qp_.duals[:NL * n].reshape(n, NL), limits[later])  # per step: NL rows
    np.testing.assert_array_equal(qp_.duals[NL * n:], np.r_[rest[:3 * n].reshape(3, n)[:, later].ravel(), rest[-2:]])


@pytest.mark.parametrize("block", [1, 3, 8])
def test_the_blocked_soc_floor_states_the_fully_condensed_qp(setup, block):
    """Same shares as the dense lower triangle (block = horizon), with a floor that binds every row (soft: slacks)."""
    _, model = setup
    settings, load = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 100000}, pulsed(np.arange(8.0))[0]
    shares = []
    for b in (block, 8):
        qp_ = EnergyQP(model, Objective(soc_value=0.3), 8, settings=settings, block=b)
        qp, _ = qp_.build(0.8, load, 0.8 - 4e-4 * np.arange(1, 9), np.full(8, 0.4), 0.4)
        z, info = qp_.solve(qp)
        assert info["success"], info
        assert np.all(qp_.unpack(z)[1] > 0.01)  # each step's slack carries its floor row
        shares.append(qp_.unpack(z)[0])
    np.testing.assert_allclose(shares[0], shares[1], atol=1e-6)


def _plant_share(model, setpoint, offset, load, soc):
    """The share a plant whose bus voltage is the model's plus ``offset`` gives at the bus set-point (bisection)."""
    low, high = 0.0, 0.9
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if model.setpoint("bus_reference", mid, load, soc) + offset > setpoint else (low, mid)
    return 0.5 * (low + high)


@pytest.mark.parametrize("offset", [-0.2, 0.15])
def test_tracking_applies_the_planned_share_on_a_plant_off_the_model(setup, offset):
    _, model = setup
    load, soc, share = 1500.0, 0.8, 0.35
    tracking, open_loop = Tracking(model, "bus_reference", 0.1, gain=0.5), Tracking(model, "bus_reference", 0.1)
    signals = {"load_power": load, "soc": soc}
    for _ in range(20):
        value = tracking(share, signals)
        signals["battery_current"] = model.current(_plant_share(model, value, offset, load, soc), load)
    assert tracking.bias == pytest.approx(offset, abs=1e-3)
    assert _plant_share(model, value, offset, load, soc) == pytest.approx(share, abs=2e-3)
    assert open_loop(share, signals) == model.setpoint("bus_reference", share, load, soc)  # gain 0: as modelled
    assert abs(_plant_share(model, open_loop(share, signals), offset, load, soc) - share) > 0.02
    with pytest.raises(ValueError, match="tracking gain"):
        Tracking(model, "bus_reference", 0.1, gain=1.5)


def test_dp_equals_brute_force_within_its_grid_error(setup):
    _, model = setup
    objective = Objective(soc_value=0.3)
    load, floor = np.array([1200.0, 2400.0, 1500.0, 2400.0]), np.full(4, 0.2)
    shares = np.array([0.0, 0.3, 0.6, 0.9])
    model10 = QuasiStaticModel.from_table(model.grid, model.table, 60.0, BATTERY, 48.0, jit=False)  # steps that move SoC
    result, error = dp.grid_error(model10, objective, load, floor, 0.6, np.linspace(0.1, 1.0, 201), shares)
    best = np.inf
    for plan in itertools.product(shares, repeat=len(load)):
        soc, cost = 0.6, 0.0
        for k, a in enumerate(plan):
            c, _, nxt = dp._stage(model10, objective, np.array([a]), load[k], floor[k], np.array([soc]))
            cost, soc = cost + c[0, 0], nxt[0, 0]
        best = min(best, cost + objective.soc_value * (0.6 - soc))
    assert result.cost == pytest.approx(best, abs=max(2 * error, 1e-7))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(1, 300), st.floats(0, 2500), st.floats(0, 120)), min_size=1, max_size=6))
def test_a_tabled_mission_holds_each_segments_power_and_ends_at_its_length(segments):
    mission = harness.from_segments("m", segments)
    assert mission.duration == pytest.approx(sum(s[0] for s in segments))
    ends = np.cumsum([s[0] for s in segments])
    np.testing.assert_allclose(mission.load(ends - 1e-3 * np.array([s[0] for s in segments])),
                               [s[1] for s in segments], atol=1e-6)


@given(st.floats(0, 200), st.floats(0, 200))
def test_the_landing_reserve_grows_with_height(low, high):
    objective = Objective(soc_value=0.3)
    a, b = objective.soc_floor(np.array([min(low, high), max(low, high)]), 1.6e6)
    assert objective.soc_min <= a <= b


def test_the_shipped_missions_are_long_and_the_pulses_reach_the_peak():
    missions = {m: harness.load_mission(m) for m in ("inspection", "mixed", "pulsed")}
    assert all(m.duration >= 1200 for m in missions.values())
    assert missions["pulsed"].power.max() == 2400.0 and len(missions["pulsed"].rises()) >= 15


@pytest.mark.parametrize("name", ["mpc_qp", "mpc_qp_direct", "rules"])
def test_a_controller_flies_a_short_mission_on_the_full_plant(setup, name):
    from hybriddesign.studies.kinds.mpc import bus_pid

    topo, model = setup
    objective = Objective(soc_value=0.3)
    mission = harness.load_mission("pulsed").shortened(130.0)
    start = loops.held_point(topo, 48.0, {"load_power": float(mission.load(0.0))}, 0.9)
    hardware = {"engine": L("engine", "zenoah-g320rc"), "generator": L("generator", "maytech-mto6374-170"),
                "rectifier": L("rectifier", "three-phase-schottky-bridge"), "bus": L("bus", "thesis-passive-48v")}
    if name == "rules":
        laws = [PowerFollower(Schedule(), 0.1, start.inputs["throttle_cmd"], throttle_min=0.1).law(name)]
    elif name == "mpc_qp":  # over the bus PID, whose reference it sets
        laws = [bus_pid(hardware, start, "bus_reference"), LinearMPC(model, objective, 20, mission.forecast()).law(name)]
    else:
        laws = [LinearMPC(model, objective, 20, mission.forecast(), output="throttle_cmd").law(name)]
    run = harness.fly(topo.plant, start.states, laws, mission, {**start.inputs, "bus_reference": 48.0}
                      if name == "mpc_qp" else start.inputs)
    assert run.completed, run.events
    figures = harness.score(run, mission, name, 0.3, 0.9, 48.0, {"bus_voltage": (44.0, 52.0)},
                            lambda t: objective.soc_floor(mission.altitude(t), model.energy))
    f = run.frame
    assert figures["fuel_g"] == pytest.approx(1e3 * np.trapezoid(f["fuel_mass_flow"], f.index), rel=0.01)
    assert figures["worst_dip_v"] > 0 and figures["step_median_ms"] > 0 and figures["fallbacks"] == 0
    if name == "mpc_qp":
        assert figures["violation_s"] == 0.0
        written = run.diagnostics[name]["share"]
        assert written.iloc[-1] > 0.05  # the plan spends battery


def test_the_study_scores_every_controller_under_the_issues_keys():
    from hybriddesign.studies.kinds import mpc as kind
    from hybriddesign.studies.registry import RunContext, Study

    hardware = {r: L(r, p) for r, p in (("engine", "zenoah-g320rc"), ("generator", "maytech-mto6374-170"),
                                         ("rectifier", "three-phase-schottky-bridge"), ("battery", "lipo-12s-10000-25c"),
                                         ("bus", "thesis-passive-48v"))}
    opt = kind.Options(missions=["pulsed", "mixed"], duration_s=11.0, robustness=[], horizon=10, share_points=5,
                       load_points=4, soc_points=4, dp_soc_points=11, jit=False, fast_layer=None)
    result = kind.mpc_vs_pid(Study("t", "mpc_vs_pid", opt, hardware), RunContext())
    for prefix in ("", "mixed_"):
        for c in kind.CONTROLLERS:
            for k in kind.KEYS:
                value = result.metrics[f"{prefix}{c}_{k}"]
                if k == "worst_dip_v":  # the first 11 s of both missions hold no load step: no dip to measure
                    assert np.isnan(value), (prefix, c, value)
                else:
                    assert np.isfinite(value), (prefix, c, k)
    assert set(result.figures) >= {"time_series_pulsed", "bsfc_operating_points", "step_time_histograms"}


def test_a_flown_missions_hovers_stretch_to_the_asked_length():
    from hybriddesign.mission import segments as sg
    from hybriddesign.studies.kinds.flown import stretched

    plan = sg.load("inspection")
    length = lambda p: 0.005 * sum(n for *_, n in sg.plan(p, 0.005))  # noqa: E731
    long = stretched(plan, 1200.0, 0.005)
    assert length(long) == pytest.approx(1200.0, abs=0.01) and length(plan) < 1200.0
    assert [s for s in long.segments if s.kind != "hover"] == [s for s in plan.segments if s.kind != "hover"]
    assert stretched(plan, 10.0, 0.005) is plan
    with pytest.raises(ValueError, match="no hover"):
        stretched(sg.Mission("hop", tuple(s for s in plan.segments if s.kind != "hover")), 1200.0, 0.005)


def test_the_study_scores_a_flown_mission_under_its_prefix():
    from hybriddesign.studies.kinds import mpc as kind
    from hybriddesign.studies.registry import RunContext, Study

    hardware = {r: L(*p.split("/")) for r, p in kind.HARDWARE.items()}
    opt = kind.Options(missions=[], flown=["dash"], flown_duration_s=1.0, duration_s=11.0, robustness=[], horizon=10,
                       share_points=5, load_points=4, soc_points=4, dp_soc_points=11, jit=False, fast_layer=None)
    result = kind.mpc_vs_pid(Study("t", "mpc_vs_pid", opt, hardware), RunContext())
    for c in kind.CONTROLLERS:
        assert result.metrics[f"flown_dash_{c}_fuel_g"] > 0, c
        assert 0.8 < result.metrics[f"flown_dash_{c}_final_soc"] <= 0.9, c
    with pytest.raises(ValueError, match="no such mission"):
        kind.Options(flown=["nowhere"])


def test_a_sampled_mission_is_held_from_zero_and_bad_samples_are_named():
    m = harness.from_samples("s", [0.05, 0.15, 0.25], [500.0, 900.0, 700.0], [0.0, 1.0, 2.0])
    assert m.load(0.0) == 500.0 and m.duration == 0.25 and m.altitude(0.15) == 1.0
    with pytest.raises(ValueError, match="expected >= 0 W"):
        harness.from_samples("s", [0.0, 0.1], [500.0, -1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="increasing"):
        harness.from_samples("s", [0.0, 0.0], [500.0, 500.0], [0.0, 0.0])


def test_a_hover_reference_slows_to_the_longer_hover_and_keeps_its_path():
    from hybriddesign.mission import segments as sg
    from hybriddesign.studies.kinds.flown import hovers_slowed, stretched

    plan, step = sg.load("inspection"), 0.05
    longer = stretched(plan, 600.0, step)
    legs = [(s.mass_change, np.tile(np.arange(10.0)[:, None], (1, n))) for s, *_, n in sg.plan(plan, step)]
    hover = [s.kind for s in plan.segments].index("hover")
    n = legs[hover][1].shape[1]
    legs[hover] = (0.0, np.vstack([np.linspace(0.0, 1.0, n)] * 3 + [np.full((3, n), 1.0 / (n * step))] * 2
                                  + [np.zeros((1, n))]))  # a creep of 1 m over the hover at 1 / duration m/s
    slowed = hovers_slowed(legs, plan, longer, step)
    for k, ((_, ref), (_, new)) in enumerate(zip(legs, slowed)):
        if k != hover:
            assert new is ref
    ref, new = legs[hover][1], slowed[hover][1]
    factor = new.shape[1] / n
    assert new.shape[1] == round(longer.segments[hover].duration / step) and factor > 2
    assert new[0, 0] == 0.0 and new[0, -1] == pytest.approx(1.0, abs=1e-3)  # the same path, slower
    np.testing.assert_allclose(new[3], ref[3, 0] / factor)
    np.testing.assert_allclose(new[6], ref[6, 0] / factor**2)


def test_the_study_flies_an_optimised_mission_and_its_constant_speed_twin():
    from hybriddesign.studies.kinds import mpc as kind
    from hybriddesign.studies.registry import RunContext, Study

    hardware = {r: L(*p.split("/")) for r, p in kind.HARDWARE.items()}
    opt = kind.Options(missions=[], optimised=["dash"], trajectory={"nodes": 20}, flown_duration_s=1.0,
                       duration_s=11.0, controllers=["pid", "mpc_qp"], robustness=[], horizon=10, share_points=5,
                       load_points=4, soc_points=4, dp_soc_points=11, jit=False, fast_layer=None)
    m = kind.mpc_vs_pid(Study("t", "mpc_vs_pid", opt, hardware), RunContext()).metrics
    assert m["optimised_dash_converged"] == 1.0 and m["optimised_dash_solver_status"] == "Solve_Succeeded"
    for k in ("optimised", "constant_speed"):
        assert m[f"{k}_dash_tracking_error_max_m"] < 2.0, k
        for c in opt.controllers:
            assert m[f"{k}_dash_{c}_fuel_g"] > 0, (k, c)
    assert m["optimised_dash_flight_fuel_g"] == pytest.approx(m["optimised_dash_ocp_fuel_g"], rel=0.05)  # flies its plan
    assert np.isfinite(m["optimised_dash_pid_equiv_fuel_saving_pct"])
    with pytest.raises(ValueError, match="optimised"):
        kind.Options(optimised=["nowhere"])
    with pytest.raises(ValueError, match="trajectory.mission"):
        kind.Options(optimised=["dash"], trajectory={"mission": "dash"})
    with pytest.raises(ValueError, match="nodes"):
        kind.Options(optimised=["dash"], trajectory={"nodes": 1})
