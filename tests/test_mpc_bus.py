"""Bus-regulation MPC: its condensed prediction, its QP against cvxpy, the preview, the PID fallback."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from hybriddesign.control import loops
from hybriddesign.control.mpc.bus import (BusMPC, BusWeights, HostPID, condensed, present, schedule_points,
                                          switched_prediction)
from hybriddesign.control.mpc.bus_estimator import Measurement, steady_gain
from hybriddesign.control.mpc.ltv import solve_cvxpy
from hybriddesign.control.pid import PIDGains
from hybriddesign.sim.profiles import step
from hybriddesign.sim.simulate import simulate
from hybriddesign.studies.bus_layer import as_options, drop_bounds, fast_layer_comparison, passive_hardware
from hybriddesign.studies.kinds import passive

REF, PERIOD, HORIZON = 48.0, 0.01, 20
WEIGHTS = BusWeights(REF, 47.0, 49.5, slack=30.0)


@pytest.fixture(scope="module")
def setup():
    topo = passive.build(passive_hardware(), passive.LoopOptions(soc=0.6))
    start, *points = schedule_points(topo, REF, [600.0, 600.0, 1200.0], 0.6)
    gains = PIDGains(kp=0.05, ti=0.2, td=0.0, u_min=0.0, u_max=1.0)
    pid = lambda: loops.bus_controller(gains, PERIOD, 0.005, REF, start.inputs["throttle_cmd"])  # noqa: E731
    return topo, start, points, pid


def test_condensed_prediction_is_the_linear_model_rolled_out(setup):
    topo, _, points, _ = setup
    mpc = BusMPC(topo.plant, points[:1], PERIOD, HORIZON, WEIGHTS, setup[3]())
    m, lin = mpc.models[0], mpc.models[0].lin
    rng = np.random.default_rng(0)
    dx, du, dd, w = rng.normal(size=7) * 1e-2, rng.normal(size=HORIZON) * 0.1, rng.normal(size=(HORIZON, 3)), \
        rng.normal(size=7) * 1e-3
    k_bus, k_u = topo.plant.index("outputs", "bus_voltage"), topo.plant.index("inputs", "throttle_cmd")
    x, expected = dx, []
    for k in range(HORIZON):
        x = lin.A @ x + lin.B[:, k_u] * du[k] + lin.E @ dd[k] + w
        expected.append(lin.C[k_bus] @ x + lin.D[k_bus, k_u] * du[k] + lin.F[k_bus] @ dd[k])
    c = condensed(lin, topo.plant, HORIZON)
    got = c["state"] @ dx + c["throttle"] @ du + np.einsum("kjd,jd->k", c["load"], dd) + c["bias"] @ w
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
    assert m.A.shape == (4 * HORIZON, 2 * HORIZON)


def test_switched_prediction_is_the_step_by_step_roll_out(setup):
    topo, start, points, pid = setup
    mpc = BusMPC(topo.plant, points, PERIOD, HORIZON, WEIGHTS, pid())
    rng = np.random.default_rng(1)
    x0, w = topo.plant.pack("states", points[1].states) + rng.normal(size=7) * 0.1, rng.normal(size=7) * 1e-3
    load = np.r_[np.full(8, 1200.0), np.full(HORIZON - 8, 600.0)]
    models = [mpc.models[1]] * 8 + [mpc.models[0]] * (HORIZON - 8)
    s, gain, expected_free, expected_g = x0, np.zeros((7, HORIZON)), [], []
    for k, m in enumerate(models):  # x_k+1 = x_m + A (x_k - x_m) + B (u_k - u_m) + E (d_k - d_m) + w
        s = m.x + m.lin.A @ (s - m.x) - m.b * m.u + m.e * (load[k] - m.load) + w
        gain = m.lin.A @ gain
        gain[:, k] += m.b
        expected_free.append(m.y + m.c @ (s - m.x) - m.du * m.u + m.dd * (load[k] - m.load))
        expected_g.append(m.c @ gain + m.du * np.eye(HORIZON)[k])
    free, g = switched_prediction(models, x0, load, w)
    np.testing.assert_allclose(free, expected_free, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(g, expected_g, rtol=1e-12, atol=1e-12)
    one = switched_prediction([mpc.models[1]] * HORIZON, x0, load, w)
    for got, lti in zip(one, mpc.models[1].prediction(x0, load, w)):
        np.testing.assert_allclose(got, lti, rtol=1e-12, atol=1e-9)


def test_qp_matches_cvxpy_on_the_held_and_the_switched_plans(setup):
    topo, start, points, pid = setup
    mpc = BusMPC(topo.plant, points, PERIOD, HORIZON, WEIGHTS, pid(), settings={"eps_abs": 1e-9, "eps_rel": 1e-9})
    mpc.u_prev = start.inputs["throttle_cmd"]
    x0 = topo.plant.pack("states", start.states)
    for edge in (HORIZON, 5, 4):  # no edge in the horizon (the model's solver), then two switched plans
        load = np.r_[np.full(edge, 600.0), np.full(HORIZON - edge, 1200.0)]  # a previewed step: the band binds
        qp, solver = mpc.plan(0, x0, load, np.zeros(7))
        assert (solver is None) == (edge < HORIZON)
        z, diagnostics = mpc.solve(qp, solver)
        assert diagnostics["status"] == "solved"
        np.testing.assert_allclose(z, solve_cvxpy(qp), atol=1e-5)
        if edge < HORIZON:
            assert np.ptp(z[:HORIZON]) > 0.1  # the plan moves: not a trivial QP


def test_steady_kalman_gain_matches_the_riccati_solution():
    rng = np.random.default_rng(2)
    A, C = rng.normal(size=(5, 5)) * 0.4, rng.normal(size=(2, 5))
    Q, R = np.diag(rng.uniform(0.1, 1, 5)), np.diag(rng.uniform(0.1, 1, 2))
    P = solve_discrete_are(A.T, C.T, Q, R)
    np.testing.assert_allclose(steady_gain(A, C, Q, R), P @ C.T @ np.linalg.inv(C @ P @ C.T + R), rtol=1e-8)


def test_the_measured_mpc_reads_only_the_lagged_voltage_speed_soc_and_load(setup):
    topo, _, points, pid = setup
    law = BusMPC(topo.plant, points, PERIOD, HORIZON, WEIGHTS, pid(), measurement=Measurement(0.005)).host_law()
    assert set(law.reads) == {"bus_voltage", "speed_rpm", "soc", "load_power"}
    with pytest.raises(ValueError, match="voltage_sd"):
        Measurement(0.005, voltage_sd=0.0)


def run(topo, start, law, t_end=1.0):
    return simulate(topo.plant, start.states, [law], {"load_power": step(0.4, 600.0, 1200.0)}, t_end, step=1e-3,
                    method="backward_euler", newton_iterations=8, u0=start.inputs)


def test_preview_reduces_the_dip_of_a_load_step(setup):
    topo, start, points, pid = setup
    dips = {}
    for name, forecast in (("preview", step(0.4, 600.0, 1200.0)), ("none", None)):
        law = BusMPC(topo.plant, points, PERIOD, HORIZON, WEIGHTS, pid(), forecast=forecast).host_law()
        result = run(topo, start, law)
        assert result.completed and result.diagnostics["bus_mpc"].fallback.sum() == 0
        dips[name] = REF - result.frame.bus_voltage.min()
    assert dips["preview"] < dips["none"] - 0.5  # measured: 1.31 V against 2.12 V


def test_solver_failure_falls_back_to_the_pid_with_its_status(setup):
    topo, start, points, pid = setup
    mpc = BusMPC(topo.plant, points, PERIOD, HORIZON, WEIGHTS, pid(), settings={"max_iter": 1})
    reference = HostPID(pid())
    signals = {**start.states, **start.outputs, "load_power": 900.0}
    for k in range(3):
        signals["bus_voltage"] = REF - 0.5 * k
        (u,), diagnostics = mpc(k * PERIOD, signals)
        (u_pid,), _ = reference(k * PERIOD, signals)
        assert diagnostics["fallback"] == 1 and diagnostics["status"] == "maximum iterations reached"
        assert u == pytest.approx(u_pid)


def test_bad_band_and_horizon_are_named(setup):
    topo, _, points, pid = setup
    with pytest.raises(ValueError, match="v_min"):
        BusWeights(REF, 49.0, 50.0)
    with pytest.raises(ValueError, match="horizon"):
        BusMPC(topo.plant, points, PERIOD, 0, WEIGHTS, pid())
    with pytest.raises(ValueError, match="points"):
        BusMPC(topo.plant, [], PERIOD, HORIZON, WEIGHTS, pid())


def test_fast_layer_comparison_reports_both_controllers_on_a_short_sequence():
    metrics, figures = fast_layer_comparison({"peaks_w": (1200.0,), "pulse_s": 0.8, "gap_s": 0.6, "horizon": 20,
                                              "schedule_w": (600.0, 1200.0), "no_preview": False,
                                              "drop_bounds": False})
    for c in ("mpc", "mpc_exact", "pid"):
        for key in ("worst_dip_v", "overshoot_v", "recovery_s", "settling_s", "step_median_ms", "step_p99_ms"):
            assert f"fast_{c}_{key}" in metrics
        assert metrics[f"fast_{c}_worst_dip_v"] > 0
    # measured: dips 1.21 V (on the lagged voltage, estimated states), 1.16 V (exact states), PID 2.18 V;
    # overshoot after the drop 1.12 V against the PID's 3.86 V (the drop previewed across models)
    assert metrics["fast_mpc_worst_dip_v"] < metrics["fast_pid_worst_dip_v"] - 0.5
    assert abs(metrics["fast_mpc_worst_dip_v"] - metrics["fast_mpc_exact_worst_dip_v"]) < 0.15
    assert metrics["fast_mpc_overshoot_v"] < metrics["fast_pid_overshoot_v"] - 2.0
    assert metrics["fast_mpc_fallbacks"] == 0 and metrics["fast_mpc_exact_fallbacks"] == 0
    assert [name for name, _ in figures] == ["fast_layer_bus", "fast_layer_step_time"]


def test_a_throttle_cut_ahead_of_the_drop_bounds_the_overshoot_the_battery_absorbs_nothing():
    opt = as_options({"peaks_w": (1800.0,), "pulse_s": 0.8, "gap_s": 0.5, "cut_leads_s": (0.0, 0.1)})
    hardware = passive_hardware()
    loop = passive.LoopOptions(soc=opt.soc, period_s=opt.period_s, step_s=opt.step_s, sensor_lag_s=opt.sensor_lag_s,
                               sensitivity=False, fit_to_thesis=False)
    out, runs = drop_bounds(opt, hardware, loop)
    assert not any(k.endswith("_event") for k in out) and len(runs) == 5
    at_edge, ahead = out["fast_drop_lead_0ms_overshoot_v"], out["fast_drop_lead_100ms_overshoot_v"]
    assert at_edge > 4.0 and ahead < at_edge - 3.0  # the throttle cut a servo lag ahead removes most of it
    assert out["fast_drop_lead_100ms_predip_v"] > out["fast_drop_lead_0ms_predip_v"]  # paid for before the drop
    for case in ("servo_lag_div10", "inertia_x4", "capacitance_x10"):
        assert out[f"fast_drop_{case}_overshoot_v"] < at_edge
    assert out["fast_drop_battery_current_min_a"] > -1e-6 and out["fast_drop_lead_0ms_peak_generator_current_a"] > 1.0


def test_the_present_load_overrides_a_forecast_until_its_next_edge():
    forecast = np.r_[np.full(3, 2400.0), np.full(4, 600.0)]
    np.testing.assert_array_equal(present(forecast, 2400.0), forecast)  # agrees: the forecast
    np.testing.assert_array_equal(present(forecast, 600.0), np.full(7, 600.0))  # late: the drop has happened
    np.testing.assert_array_equal(present(np.full(7, 600.0), 2400.0), np.full(7, 2400.0))  # early: no edge left


def test_a_forecast_of_the_wrong_length_is_named(setup):
    topo, start, points, pid = setup
    mpc = BusMPC(topo.plant, points, PERIOD, HORIZON, WEIGHTS, pid(), forecast=lambda t: np.full(3, 600.0))
    with pytest.raises(ValueError, match="load forecast"):
        mpc(0.0, {**start.states, **start.outputs, "load_power": 600.0})


def test_fast_layer_options_are_checked_by_name():
    with pytest.raises(ValueError, match="horizon"):
        fast_layer_comparison({"horizon": 0})
    with pytest.raises(ValueError, match="peak_w"):
        fast_layer_comparison({"peak_w": 2400.0})
