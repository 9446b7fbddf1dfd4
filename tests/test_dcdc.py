"""DC-DC converters: averaged stages, transfer functions, closed loop, parallel network."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybriddesign import presets
from hybriddesign.models import dcdc

AP = presets.load("dcdc", "ap-d5830a")
IDEAL = AP.replace(inductor_resistance=0.0)  # the thesis' lossless stage (sec. 3.7 assumptions)
L, C = AP.inductance, AP.capacitance


@settings(max_examples=40, deadline=None)
@given(st.floats(0.05, 0.95), st.floats(20.0, 70.0), st.floats(0.0, 30.0))
def test_buck_steady_state_is_d_times_vin_and_an_equilibrium(duty, v_in, i_load):
    i_l, v_c = dcdc.buck_steady_state(IDEAL, duty, v_in, i_load)
    assert v_c == pytest.approx(duty * v_in)
    lossy = dcdc.buck_steady_state(AP, duty, v_in, i_load)
    assert np.allclose(dcdc.buck_rhs(AP, *lossy, duty, v_in, i_load), 0.0, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.05, 0.8), st.floats(10.0, 40.0), st.floats(0.0, 20.0))
def test_boost_steady_state_is_vin_over_one_minus_d_and_an_equilibrium(duty, v_in, i_load):
    assert dcdc.boost_steady_state(IDEAL, duty, v_in, i_load)[1] == pytest.approx(v_in / (1 - duty))
    lossy = dcdc.boost_steady_state(AP, duty, v_in, i_load)
    assert np.allclose(dcdc.boost_rhs(AP, *lossy, duty, v_in, i_load), 0.0, atol=1e-6)


def test_buck_power_balance_with_inductor_loss():
    i_l, v_c = dcdc.buck_steady_state(AP, 0.5, 48.0, 20.0)
    p_in = 0.5 * 48.0 * i_l  # averaged input current D i_L
    assert p_in - v_c * 20.0 == pytest.approx(AP.inductor_resistance * 20.0**2)


def test_resistive_steady_state_closes_the_load_equation():
    i_l, v = dcdc.resistive_steady_state(AP, "boost", 0.4, 24.0, 5.0)
    assert np.allclose(dcdc.boost_rhs(AP, i_l, v, 0.4, 24.0, v / 5.0), 0.0, atol=1e-6)


def test_buck_transfer_functions_match_eq_3_112_3_113():
    v_in, r = 48.0, 1.2
    tf = dcdc.transfer_functions(IDEAL, "buck", 0.5, v_in, r)
    den = (1 / (L * C), 1 / (r * C), 1.0)  # ascending powers of s
    assert tf["duty_to_voltage"][1] == pytest.approx(den)
    assert tf["duty_to_voltage"][0] == pytest.approx((v_in / (L * C), 0.0))
    assert tf["duty_to_current"][0] == pytest.approx((v_in / (L * r * C), v_in / L))
    assert tf["line_to_voltage"][0] == pytest.approx((0.5 / (L * C), 0.0))
    assert tf["output_impedance"][0] == pytest.approx((0.0, 1 / C))


def test_boost_transfer_functions_match_eq_3_119_3_120():
    d, v_in, r = 0.4, 24.0, 8.0
    tf = dcdc.transfer_functions(IDEAL, "boost", d, v_in, r)
    gain = v_in / (r * C * (1 - d) ** 2)
    assert tf["duty_to_voltage"][0] == pytest.approx((gain * r * (1 - d) ** 2 / L, -gain))  # RHP zero
    assert tf["duty_to_voltage"][1] == pytest.approx(((1 - d) ** 2 / (L * C), 1 / (r * C), 1.0))
    k = v_in / (L * (1 - d))
    assert tf["duty_to_current"][0] == pytest.approx((2 * k / (r * C), k))


def test_buck_dc_gain_of_line_to_output_is_duty_with_losses():
    tf = dcdc.transfer_functions(AP, "buck", 0.5, 48.0, 1.2)
    (n0, _), (d0, _, _) = tf["line_to_voltage"]
    assert n0 / d0 == pytest.approx(0.5 / (1 + AP.inductor_resistance / 1.2))


def test_unknown_stage_is_named():
    with pytest.raises(ValueError, match="'cuk'"):
        dcdc.transfer_functions(AP, "cuk", 0.5, 48.0, 1.0)


def test_closed_loop_lag_reaches_63_percent_after_one_time_constant():
    v, vr = ca.SX.sym("v"), ca.SX.sym("vr")
    ode = {"x": v, "p": vr, "ode": dcdc.closed_loop_rhs(AP, v, vr)}
    step = ca.integrator("lag", "cvodes", ode, 0.0, AP.time_constant)
    assert float(step(x0=0.0, p=24.0)["xf"]) == pytest.approx(24.0 * (1 - np.exp(-1)), rel=1e-5)


def test_current_limit_is_smooth_and_bounded():
    width = AP.limit_smoothing
    i = np.linspace(0.0, 60.0, 601)
    out = dcdc.limited_current(AP, i)
    assert np.all(out <= np.minimum(i, 25.0) + 1e-12)
    assert np.all(out >= np.minimum(i, 25.0) - np.log(2) * width - 1e-12)
    assert out[-1] == pytest.approx(25.0, abs=1e-9)
    assert dcdc.output_current(AP, 24.0, 23.9) == pytest.approx(4.0, abs=1e-6)


def test_margins_flag_the_violated_rating():
    m = dcdc.margins(AP, 48.0, 24.0, 35.0)
    assert m["output_current"] == pytest.approx(-5.0)
    assert m["power"] == pytest.approx(-40.0)
    assert m["input_current"] == pytest.approx(20.0 - 24.0 * 35.0 / (0.95 * 48.0))


def test_current_limit_above_rating_is_rejected():
    with pytest.raises(ValueError, match="current_limit_a = 35"):
        presets.load("dcdc", "ap-d5830a", {"current_limit_a": 35.0})


# -- parallel network (sec. 3.7.3) -----------------------------------------------------


def test_thesis_example_five_percent_gives_36_amperes():
    r = [0.025] * 4
    v = [24.0] * 4
    dv = 0.05 * 24.0
    # eq. 3.127 (load resistance large): S_V = (1 - 1/4) x 40 S = 30 A/V
    assert dcdc.voltage_sensitivity(r)[0, 0] * dv == pytest.approx(36.0)
    shifted = dcdc.parallel_currents([24.0 + dv] + v[1:], r, i_load=40.0)
    base = dcdc.parallel_currents(v, r, i_load=40.0)
    assert shifted[0] - base[0] == pytest.approx(36.0)
    assert shifted[1] - base[1] == pytest.approx(-12.0)
    # with the rated resistive load (4 x 800 W at 24 V, R_L = 0.18 ohm) still about 36 A
    r_load = 24.0**2 / 3200.0
    delta = dcdc.parallel_currents([24.0 + dv] + v[1:], r, r_load)[0] - dcdc.parallel_currents(v, r, r_load)[0]
    assert delta == pytest.approx(36.0, rel=0.02)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(20.0, 28.0), st.floats(0.005, 0.1)), min_size=1, max_size=6),
    st.floats(0.05, 10.0),
)
def test_parallel_currents_sum_to_load_current(sources, r_load):
    v, r = zip(*sources)
    total = sum(dcdc.parallel_currents(v, r, r_load))
    assert total == pytest.approx(dcdc.parallel_voltage(v, r, r_load) / r_load, rel=1e-9, abs=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(st.floats(20.0, 28.0), st.floats(0.005, 0.1)), min_size=2, max_size=5))
def test_sensitivities_match_casadi_derivatives(sources):
    v0, r0 = (list(x) for x in zip(*sources))
    n = len(v0)
    v, g = ca.SX.sym("v", n), ca.SX.sym("g", n)
    currents = ca.vertcat(*dcdc.parallel_currents([v[k] for k in range(n)], [1 / g[k] for k in range(n)], 0.5))
    jac = ca.Function("sens", [v, g], [ca.jacobian(currents, v), ca.jacobian(currents, g)])
    dv, dg = (m.full() for m in jac(v0, [1 / x for x in r0]))
    assert np.allclose(dcdc.voltage_sensitivity(r0, 0.5), dv, rtol=1e-9, atol=1e-9)
    assert np.allclose(dcdc.conductance_sensitivity(v0, r0, 0.5), np.diag(dg), rtol=1e-9, atol=1e-9)
