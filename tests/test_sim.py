"""Closed-loop simulation: analytic plants, integrator agreement, PID law, multi-rate, events."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.control.pid import PID, PIDGains
from hybriddesign.models import ops
from hybriddesign.powertrain.plant import assemble
from hybriddesign.sim import profiles
from hybriddesign.control.pid import pid_law
from hybriddesign.control.laws import TracedLaw, pid_controller
from hybriddesign.sim.simulate import simulate

R, C = 2.0, 0.5  # RC circuit: tau = 1 s, final value R * i


def rc_plant():
    def equations(x, u, d):
        return {"v": (u["i"] - x["v"] / R - d["g"] * x["v"]) / C}, {"v_out": x["v"], "power": x["v"] * u["i"]}

    return assemble("rc", ["v"], ["i"], ["g"], equations)


def stiff_plant():
    """Engine-like inertia driving a generator into a 2.4 mF bus held by a 5 mOhm, 48 V battery.

    Bus time constants: 12 us (battery) and 0.1 ms (generator); the generator
    delivers ~40 A at 1000 rad/s (4 Nm, throttle ~0.8); the speed loop ~0.1 s.
    """
    c_bus, r_bat, r_gen, k_e, inertia = 2.4e-3, 5e-3, 0.05, 0.05, 2e-3

    def equations(x, u, d):
        i_gen = ops.softplus(k_e * x["speed"] - x["v_bus"], 200.0) / r_gen
        i_bat = (48.0 - x["v_bus"]) / r_bat
        torque = 5.0 * u["throttle"] - 0.002 * x["speed"]
        return ({"v_bus": (i_gen + i_bat - d["load"]) / c_bus, "speed": (torque - k_e * i_gen) / inertia},
                {"v_bus": x["v_bus"], "speed_out": x["speed"], "i_gen": i_gen, "i_bat": i_bat})

    return assemble("stiff", ["v_bus", "speed"], ["throttle"], ["load"], equations)


def speed_loop(period=0.01):
    return pid_controller("speed", PIDGains(kp=0.02, ti=0.3, u_min=0.0, u_max=1.0), period,
                          "speed_out", "throttle", reference="speed_ref")


@pytest.mark.parametrize("method, atol", [("radau2", 1e-7), ("cvodes", 1e-5), ("idas", 1e-5)])
def test_rc_step_matches_the_analytic_solution(method, atol):
    r = simulate(rc_plant(), {"v": 0.0}, [], {"g": 0.0, "i": 1.0}, 5.0, step=0.01, method=method)
    t = r.frame.index.to_numpy()
    assert r.completed and t[-1] == pytest.approx(5.0)
    np.testing.assert_allclose(r.frame["v"], R * (1 - np.exp(-t / (R * C))), atol=atol)
    np.testing.assert_allclose(r.frame["power"], r.frame["v"] * 1.0)


@pytest.mark.parametrize("h, t_end", [(0.05, 2.0), (1e-3, 4.5)])  # one chunk; 2 chunks and a part
def test_backward_euler_is_the_exact_implicit_recursion(h, t_end):
    """Linear plant: v_n = R (1 - (1 + h / tau)^-n) exactly."""
    r = simulate(rc_plant(), {"v": 0.0}, [], {"g": 0.0, "i": 1.0}, t_end, step=h, method="backward_euler",
                 newton_iterations=1)
    assert len(r.frame) == round(t_end / h) + 1
    n = np.arange(len(r.frame))
    np.testing.assert_allclose(r.frame["v"], R * (1 - (1 + h / (R * C)) ** -n), rtol=1e-10, atol=1e-12)


def test_implicit_fixed_step_agrees_with_cvodes_on_a_stiff_loop():
    plant = stiff_plant()
    x0 = {"v_bus": 48.0, "speed": 1000.0}
    profile = {"load": profiles.step(0.5, 10.0, 60.0), "speed_ref": profiles.step(0.2, 1000.0, 1010.0)}
    args = dict(t_end=1.0, step=1e-3, u0={"throttle": 0.0})
    ref = simulate(plant, x0, [speed_loop()], profile, method="cvodes", rtol=1e-10, **args).frame
    radau = simulate(plant, x0, [speed_loop()], profile, method="radau2", **args).frame
    euler = simulate(plant, x0, [speed_loop()], profile, method="backward_euler", **args).frame
    def error(frame, name, rows=slice(None)):
        return np.max(np.abs(frame[name].to_numpy()[rows] - ref[name].to_numpy()[rows])) / ref[name].abs().max()

    assert error(radau, "speed") < 1e-6  # measured 2.5e-8
    assert error(euler, "speed") < 1e-3  # measured 1.8e-4: first order
    # Fast bus currents: right after a load step the 0.12 ms generator-bus mode is damped
    # but not yet resolved at 1 ms steps (Radau IIA R(-8) = -0.1 vs exp(-8)); 3 steps on they agree.
    t = ref.index.to_numpy()
    settled = ~(((t > 0) & (t < 0.004)) | ((t > 0.5) & (t < 0.504)))
    for name in ("i_gen", "i_bat", "v_bus"):
        assert error(radau, name, settled) < 1e-4  # measured 6e-6 (i_bat), 3e-7 (i_gen)
    assert abs(radau["speed"].iloc[-1] - 1010.0) < 5.0  # the loop works


def test_unrolled_newton_matches_the_rootfinder_and_jit_matches_the_vm():
    plant, x0 = stiff_plant(), {"v_bus": 48.0, "speed": 1000.0}
    profile = {"load": profiles.step(0.1, 10.0, 40.0), "speed_ref": 1000.0}
    args = dict(t_end=0.3, step=1e-3, u0={"throttle": 0.0})
    rf = simulate(plant, x0, [speed_loop()], profile, **args).frame
    unrolled = simulate(plant, x0, [speed_loop()], profile, newton_iterations=4, jit=False, **args)
    np.testing.assert_allclose(unrolled.frame, rf, rtol=1e-8, atol=1e-8)
    compiled = simulate(plant, x0, [speed_loop()], profile, newton_iterations=4, jit=True, **args)
    if compiled.settings["notes"]:
        pytest.skip(f"no working C compiler: {compiled.settings['notes']}")
    assert compiled.settings["jit"]
    np.testing.assert_allclose(compiled.frame, unrolled.frame, rtol=1e-12, atol=1e-9)


gains_strategy = st.builds(
    PIDGains, kp=st.floats(0.01, 20), ti=st.one_of(st.just(math.inf), st.floats(1e-2, 5)),
    td=st.floats(0, 0.5), tf=st.floats(0, 0.05), form=st.sampled_from(["pid", "i_pd"]),
    kff=st.floats(-2, 2), u_min=st.floats(-5, -0.1), u_max=st.floats(0.1, 5),
    tt=st.one_of(st.none(), st.just(math.inf), st.floats(1e-2, 5)),
)


@settings(max_examples=40, deadline=None)
@given(gains_strategy, st.integers(0, 2**31 - 1))
def test_pid_law_is_pid_step_exactly(gains, seed):
    """The pure law reproduces PID.step bit for bit (floats) and to rounding (CasADi)."""
    rng = np.random.default_rng(seed)
    signals = rng.normal(0.0, 2.0, size=(30, 3))
    dt = 0.01
    pid = PID(gains, dt)
    r0, y0 = signals[0, :2]
    state = (0.0, 0.0, r0 - y0 if gains.form == "pid" else -y0)
    s = ca.SX.sym("s", 3)
    r, y, ff = ca.SX.sym("r"), ca.SX.sym("y"), ca.SX.sym("ff")
    u_sym, next_sym = pid_law(gains, dt, [s[0], s[1], s[2]], r, y, ff)
    law = ca.Function("law", [s, r, y, ff], [u_sym, ca.vertcat(*next_sym)])
    sym_state = np.array(state)
    for ref, meas, feed in signals:
        expected = pid.step(ref, meas, feed)
        u, state = pid_law(gains, dt, state, ref, meas, feed)
        assert u == expected
        assert (state[0], state[1]) == (pid.integral, pid.derivative)
        u_ca, sym_state = law(sym_state, ref, meas, feed)
        assert float(u_ca) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def counter(name, period, writes):
    """Counts its own samples and writes the count: shows when it updates."""
    return TracedLaw(name, period, (), (writes,), 1,
                      lambda state, signals: ([state[0] + 1.0], [state[0] + 1.0]), lambda signals: [0.0])


def test_each_controller_updates_exactly_on_its_period():
    def equations(x, u, d):
        return {"x": u["fast"] + u["slow"] - x["x"]}, {"x_out": x["x"]}

    plant = assemble("counter", ["x"], ["fast", "slow"], [], equations)
    controllers = [counter("fast", 0.002, "fast"), counter("slow", 0.01, "slow")]
    r = simulate(plant, {"x": 0.0}, controllers, {}, 0.1, step=0.001, method="backward_euler")
    t = r.frame.index.to_numpy()
    n = np.rint(t / 0.001).astype(int)[:-1]  # last row: held inputs, no sample
    np.testing.assert_array_equal(r.frame["fast"].to_numpy()[:-1], n // 2 + 1)
    np.testing.assert_array_equal(r.frame["slow"].to_numpy()[:-1], n // 10 + 1)
    changes = t[1:][np.diff(r.frame["slow"].to_numpy()) != 0]
    np.testing.assert_allclose(changes, np.arange(1, changes.size + 1) * 0.01, atol=1e-12)


def test_period_must_be_a_multiple_of_the_step():
    with pytest.raises(ValueError, match="whole multiple"):
        simulate(rc_plant(), {"v": 0.0}, [counter("c", 0.015, "i")], {"g": 0.0}, 1.0, step=0.01)


def test_missing_profile_channel_is_named():
    with pytest.raises(KeyError, match="'g'"):
        simulate(rc_plant(), {"v": 0.0}, [], {"i": 1.0}, 1.0, step=0.01)


def test_leaving_a_validity_range_stops_the_run():
    r = simulate(rc_plant(), {"v": 0.0}, [], {"g": 0.0, "i": 1.0}, 5.0, step=0.01, limits={"v_out": (-1.0, 1.0)})
    crossing = -R * C * math.log(1 - 1.0 / R)  # v = 1 at t = tau ln 2
    (event,) = r.events
    assert event.kind == "out_of_range" and "v_out" in event.message
    assert crossing <= event.time < crossing + 0.01
    assert r.frame["v_out"].max() <= 1.0 and r.frame.index[-1] < event.time


def test_non_finite_state_is_an_event_not_a_nan():
    def equations(x, u, d):  # sqrt of a state driven negative: NaN once x < 0
        return {"x": -1.0 + 0.0 * u["u"] + 0.0 * d["d"]}, {"root": ops.sqrt(x["x"])}

    plant = assemble("drain", ["x"], ["u"], ["d"], equations)
    r = simulate(plant, {"x": 1.0}, [], {"u": 0.0, "d": 0.0}, 3.0, step=0.01, method="backward_euler")
    (event,) = r.events
    assert event.kind == "non_finite" and "root" in event.message
    assert event.time == pytest.approx(1.01, abs=0.011)
    assert np.all(np.isfinite(r.frame.to_numpy()))


@pytest.mark.parametrize("method, kind", [("cvodes", "solver"), ("radau2", "step_residual")])
def test_finite_time_blow_up_is_an_event(method, kind):
    def equations(x, u, d):  # x' = x^2, x(0) = 1 -> x = 1 / (1 - t), infinite at t = 1
        return {"x": x["x"] ** 2 + 0.0 * u["u"] + 0.0 * d["d"]}, {"x_out": x["x"]}

    plant = assemble("blow", ["x"], ["u"], ["d"], equations)
    r = simulate(plant, {"x": 1.0}, [], {"u": 0.0, "d": 0.0}, 2.0, step=0.01, method=method)
    (event,) = r.events
    assert event.kind == kind
    assert 0.9 < event.time < 1.0
    assert np.all(np.isfinite(r.frame.to_numpy()))


def test_pid_controller_in_the_loop_is_pid_step_on_the_exact_recursion():
    """RC + PI at 20 ms on a 10 ms backward-Euler grid, against PID.step on the same recursion."""
    gains, h = PIDGains(kp=2.0, ti=0.4, td=0.05, tf=0.01, u_min=0.0, u_max=1.5), 0.01
    ref = profiles.step(0.5, 1.0, 2.0)
    r = simulate(rc_plant(), {"v": 0.0}, [pid_controller("pi", gains, 2 * h, "v_out", "i", reference="v_ref")],
                 {"g": 0.0, "v_ref": ref}, 2.0, step=h, method="backward_euler", newton_iterations=1)
    pid, v, i, expected = PID(gains, 2 * h), 0.0, 0.0, []
    for n in range(len(r.frame) - 1):
        if n % 2 == 0:
            i = pid.step(float(ref(n * h)), v)
        expected.append(i)
        v = (v + h * i / C) / (1 + h / (R * C))
    np.testing.assert_allclose(r.frame["i"].to_numpy()[:-1], expected, rtol=1e-12, atol=1e-12)
    assert r.frame["v"].iloc[-1] == pytest.approx(v, rel=1e-12)
