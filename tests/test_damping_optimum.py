"""Damping optimum: prototype polynomial, step metrics, the thesis' loop designs, numeric design, study."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P
from scipy import signal

from hybriddesign.control import damping_optimum as do
from hybriddesign.control import loops
from hybriddesign.control.lti import lag_polynomial, step_metrics, step_response
from hybriddesign.studies.kinds.damping_optimum import Options, reproduce_damping_optimum
from hybriddesign.studies.registry import RunContext, Study

ratio = st.floats(0.3, 0.8)
time_constant = st.floats(1e-3, 10.0)


def ratios_of(a):
    """D2..Dn by the definition Dk = a_k a_(k-2) / a_(k-1)^2 (independent of the module)."""
    a = np.asarray(a, float) / a[0]
    return [a[k] * a[k - 2] / a[k - 1] ** 2 for k in range(2, len(a))]


# --- prototype polynomial ----------------------------------------------------------


def test_characteristic_polynomial_matches_eq_5_2_by_hand():
    te, d2, d3, d4 = 2.0, 0.4, 0.5, 0.6
    expected = [1, te, d2 * te**2, d3 * d2**2 * te**3, d4 * d3**2 * d2**3 * te**4]
    assert do.characteristic_polynomial(te, [d2, d3, d4]) == pytest.approx(expected, rel=1e-14)


@settings(max_examples=50)
@given(st.floats(1e-4, 1e3), st.lists(ratio, min_size=1, max_size=7))
def test_characteristic_ratios_invert_the_polynomial(te, ratios):
    t_e, back = do.characteristic_ratios(3.0 * do.characteristic_polynomial(te, ratios))
    assert t_e == pytest.approx(te, rel=1e-12)
    assert back == pytest.approx(ratios, rel=1e-9)


def test_bad_prototype_arguments_are_named():
    with pytest.raises(ValueError, match="t_e"):
        do.characteristic_polynomial(0.0, [0.5])
    with pytest.raises(ValueError, match="D3"):
        do.characteristic_polynomial(1.0, [0.5, -0.1])


# --- step metrics ------------------------------------------------------------------


def test_step_metrics_second_order_analytic():
    """1 + s + 0.5 s^2: zeta = 1/sqrt(2), wn = sqrt(2): overshoot exp(-pi), reaches 1 at 3 pi / 4."""
    t = np.linspace(0, 15, 30001)
    m = step_metrics(t, step_response([1.0], [1.0, 1.0, 0.5], t))
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-math.pi), abs=1e-4)
    assert m.rise_time == pytest.approx(3 * math.pi / 4, abs=1e-4)
    assert abs(m.steady_state_error) < 1e-6


def test_step_metrics_first_order_and_downward_step():
    t = np.linspace(0, 10, 10001)
    y = 5.0 - 2.0 * (1 - np.exp(-t))  # from 5 down to 3, tau = 1
    m = step_metrics(t, y, reference=3.0)
    assert m.overshoot_pct == 0.0
    assert math.isnan(m.rise_time)
    assert m.settling_time == pytest.approx(-math.log(0.02), abs=1e-4)
    assert m.steady_state_error == pytest.approx(-2.0 * math.exp(-10), rel=1e-6)


def test_step_metrics_not_settled_and_zero_step():
    t = np.linspace(0, 1, 11)
    assert math.isnan(step_metrics(t, 0.5 * t).settling_time)
    with pytest.raises(ValueError, match="zero step"):
        step_metrics(t, np.ones_like(t))


# --- prototype figures of sec. 5.2 -------------------------------------------------

T = np.linspace(0, 12, 12001)


def prototype_metrics(order, d2=0.5):
    return step_metrics(T, do.prototype_step_response(T, [d2] + [0.5] * (order - 2)))


@pytest.mark.parametrize("order, thesis_pct, tol", [(2, 4.3, 0.1), (3, 8.2, 0.3), (4, 6.2, 0.3), (5, 5.5, 0.3)])
def test_prototype_overshoot_by_order(order, thesis_pct, tol):
    assert prototype_metrics(order).overshoot_pct == pytest.approx(thesis_pct, abs=tol)


def test_prototype_response_scales_with_t_e():
    t = np.linspace(0, 5, 501)
    y = do.prototype_step_response(t, [0.5, 0.5], t_e=2.0)
    assert y == pytest.approx(do.prototype_step_response(t / 2.0, [0.5, 0.5]), abs=1e-9)


def test_fourth_order_prototype_times():
    """Thesis: reaches the reference after 1.8-2.1 T_e (we get 1.79); 2 % settling about 3 T_e."""
    m = prototype_metrics(4)
    assert 1.75 <= m.rise_time <= 2.1
    assert m.settling_time == pytest.approx(3.0, abs=0.2)


@pytest.mark.parametrize("order", [3, 4, 5, 6])
def test_d2_035_is_aperiodic(order):
    assert prototype_metrics(order, d2=0.35).overshoot_pct < 0.05


def test_the_step_response_exponential_runs_on_one_blas_thread(monkeypatch):
    """A threaded LAPACK on the small ZOH matrix only adds thread hand-overs (milliseconds a call on a busy machine)."""
    import scipy.linalg
    import threadpoolctl

    real, threads = scipy.linalg.expm, []

    def expm(m):
        threads.extend(lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas")
        return real(m)

    monkeypatch.setattr(scipy.linalg, "expm", expm)
    y = step_response([1.0], [1.0, 1.0], np.linspace(0.0, 5.0, 501))
    assert y[-1] == pytest.approx(1 - math.exp(-5.0), rel=1e-12)
    assert threads and set(threads) == {1}


# --- thesis loop designs -------------------------------------------------------------

SETS3 = [(0.5, 0.5, 0.5), (0.35, 0.5, 0.5), (0.6, 0.45, 0.4)]
SETS2 = [(0.5, 0.5), (0.35, 0.5), (0.6, 0.4)]


def pid_loop(k, t1, t2, d):
    """PID K_R (1 + 1/(T_I s) + T_D s) on K / (s (1 + T1 s)(1 + T2 s)), by hand (cf. eq. 5.23)."""
    kk = k * d.gain
    ti, td = d.integral_time, d.derivative_time
    return [1.0, ti, ti * (td + 1 / kk), ti * (t1 + t2) / kk, ti * t1 * t2 / kk]


def pi_lags(k, t1, t2, d):
    """PI on K / ((1 + T1 s)(1 + T2 s)), by hand (eq. 5.18)."""
    kk = k * d.gain
    ti = d.integral_time
    return [1.0, (1 + kk) * ti / kk, (t1 + t2) * ti / kk, t1 * t2 * ti / kk]


def pi_integrator(k, t, d):
    """PI on K / (s (1 + T s)), by hand (eq. 5.30)."""
    kk = k * d.gain
    ti = d.integral_time
    return [1.0, ti, ti / kk, ti * t / kk]


# Zenoah G320RC + Maytech generator, rounded; values only need to be plausible here
BUS = dict(torque_gain=2.0, inertia=3e-3, emf_constant=0.076, resistance=0.1, inductance=40e-6, capacitance=1.2e-3)


def test_bus_voltage_model_matches_state_space():
    """Eq. 5.5-5.8/5.14-5.15 against J w' = K_MT th - K* i, L i' = K* w - R i - v, C v' = i (i_g = 2)."""
    p = loops.BusVoltageProcess(**BUS, lags=(0.01,), gear_ratio=2.0)
    ks = p.emf_constant / 2.0
    a = [[0, -ks / p.inertia, 0], [ks / p.inductance, -p.resistance / p.inductance, -1 / p.inductance],
         [0, 1 / p.capacitance, 0]]
    num_ss, den_ss = signal.ss2tf(a, [[p.torque_gain / p.inertia], [0], [0]], [[0, 0, 1]], [[0]])
    num, den, _, _ = loops.bus_voltage_model(p)
    den_no_lag = P.polydiv(den, [1.0, 0.01])[0]
    w = 1j * np.logspace(0, 5, 7)
    expected = np.polyval(num_ss[0], w) / np.polyval(den_ss, w)
    assert P.polyval(w, num) / P.polyval(w, den_no_lag) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("ratios", SETS3)
def test_bus_voltage_pid_ratios(ratios):
    p = loops.BusVoltageProcess(**BUS, lags=(0.02, 0.006))
    d = loops.bus_voltage_pid(p, ratios)
    ks = p.emf_constant
    k_pv = (p.inertia + ks**2 * p.capacitance) / ks  # eq. 5.14
    t_pv = p.inertia * p.capacitance * p.resistance / (p.inertia + ks**2 * p.capacitance)  # eq. 5.15
    design_loop = pid_loop(p.torque_gain / k_pv, t_pv, 0.026, d)
    assert ratios_of(design_loop) == pytest.approx(ratios, rel=1e-9)
    assert d.equivalent_time == pytest.approx(d.integral_time)
    # without inductance and with one lag the full model is the design model
    exact = loops.bus_voltage_pid(loops.BusVoltageProcess(**{**BUS, "inductance": 0.0}, lags=(0.026,)), ratios)
    assert exact.ratios == pytest.approx(ratios, rel=1e-9)


@pytest.mark.parametrize("ratios", SETS2)
def test_buck_cascade_ratios(ratios):
    p = loops.BuckProcess(input_voltage=48.0, inductance=36.65e-6, inductor_resistance=0.02, capacitance=4e-3,
                       current_lags=(4.3e-6, 2e-6), voltage_lags=(20e-6,))
    c = loops.buck_cascade_pi(p, ratios, ratios)
    current = pi_lags(48.0 / 0.02, 36.65e-6 / 0.02, 6.3e-6, c.current)
    voltage = pi_integrator(1 / 4e-3, c.current.equivalent_time + 20e-6, c.voltage)
    assert ratios_of(current) == pytest.approx(ratios, rel=1e-9)
    assert ratios_of(voltage) == pytest.approx(ratios, rel=1e-9)
    assert c.voltage.equivalent_time > c.current.equivalent_time > 0


@pytest.mark.parametrize("ratios", SETS2)
def test_load_sharing_pi_ratios(ratios):
    p = loops.LoadSharingProcess(converter_lag=2e-3, diode_resistance=5e-3, capacitance=1.2e-3, converters=4,
                              sensor_lag=1e-4)
    d = loops.load_sharing_pi(p, ratios)
    t_sum = 1e-4 + 5e-3 * 1.2e-3 / 4
    assert ratios_of(pi_lags(1.0, 2e-3, t_sum, d)) == pytest.approx(ratios, rel=1e-9)
    assert d.equivalent_time == pytest.approx(2e-3 * t_sum / ((2e-3 + t_sum) * ratios[0] * ratios[1]))  # eq. 5.19
    # the lumped small lags are much faster than T_eu: achieved ratios within 5 %
    assert d.ratios[:2] == pytest.approx(ratios, rel=0.05)


@pytest.mark.parametrize("ratios", SETS3)
def test_rate_and_attitude_ratios(ratios):
    rate_p = loops.RateProcess(gain=40.0, torque_lag=0.03, filter_lags=(0.004, 0.002))
    rate = loops.rate_loop(rate_p, ratios)
    assert ratios_of(pid_loop(40.0, 0.03, 0.006, rate)) == pytest.approx(ratios, rel=1e-9)
    attitude = loops.attitude_loop(rate, lags=(0.005,), ratios=ratios[:2])
    assert ratios_of(pi_integrator(1.0, rate.equivalent_time + 0.005, attitude)) == pytest.approx(ratios[:2], rel=1e-9)
    assert attitude.integral_time == pytest.approx((rate.equivalent_time + 0.005) / (ratios[0] * ratios[1]))
    assert rate.structure == "I+PD" and attitude.structure == "I+P"


def test_feedforward_places_the_closed_loop_zero():
    """I+PD with K_FF r (eq. 5.28): y/r = (1 + T_FF s) / A_c(s), T_FF = T_e sqrt(1 - 2 D2)."""
    p = loops.RateProcess(gain=40.0, torque_lag=0.03, filter_lags=(0.006,))
    d = loops.rate_loop(p, (0.35, 0.5, 0.5))
    assert d.feedforward_time == pytest.approx(d.equivalent_time * math.sqrt(0.3))
    s = 1j * np.logspace(0, 3, 5)
    g = 40.0 / (s * (1 + 0.03 * s) * (1 + 0.006 * s))
    integral = d.gain / (d.integral_time * s)
    y_over_r = g * (integral + d.feedforward_gain) / (1 + g * (integral + d.gain * (1 + d.derivative_time * s)))
    expected = (1 + d.feedforward_time * s) / P.polyval(s, d.characteristic)
    assert y_over_r == pytest.approx(expected, rel=1e-9)
    assert loops.rate_loop(p).feedforward_gain == 0.0  # D2 = 0.5: no lead


# --- numeric design ------------------------------------------------------------------


@settings(max_examples=15, deadline=None)
@given(st.floats(0.01, 100.0), time_constant, time_constant, st.tuples(ratio, st.floats(0.35, 0.8), st.floats(0.35, 0.8)))
def test_numeric_pid_reproduces_analytic(k, t1, t2, ratios):
    d = do.design_numeric([k], P.polymul([0, 1], lag_polynomial((t1, t2))), "PID", ratios)
    k_r, t_i, t_d = do.pid_integrator_two_lags(k, t1, t2, ratios)
    assert (d.gain, d.integral_time, d.derivative_time) == pytest.approx((k_r, t_i, t_d), rel=1e-6)


@settings(max_examples=15, deadline=None)
@given(st.floats(0.01, 100.0), time_constant, time_constant, st.tuples(ratio, st.floats(0.3, 0.8)))
def test_numeric_pi_reproduces_analytic(k, t1, t2, ratios):
    d = do.design_numeric([k], lag_polynomial((t1, t2)), "PI", ratios)
    assert (d.gain, d.integral_time) == pytest.approx(do.pi_two_lags(k, t1, t2, ratios), rel=1e-6)
    d = do.design_numeric([k], [0.0, 1.0, t1], "I+P", ratios)
    assert (d.gain, d.integral_time) == pytest.approx(do.pi_integrator_lag(k, t1, ratios), rel=1e-6)


def test_numeric_design_of_the_full_bus_model_sets_the_dominant_ratios():
    num, den, _, _ = loops.bus_voltage_model(loops.BusVoltageProcess(**BUS, lags=(0.02, 0.006, 0.001)))
    d = do.design_numeric(num, den, "PID", (0.5, 0.5, 0.5))
    assert d.ratios[:3] == pytest.approx((0.5, 0.5, 0.5), rel=1e-7)
    assert ratios_of(d.characteristic)[:3] == pytest.approx((0.5, 0.5, 0.5), rel=1e-7)


def test_numeric_design_with_a_process_zero():
    """K (1 + T0 s) / ((1 + s)(1 + 0.2 s)(1 + 0.01 s)) with a PID: two exact solutions, the slower is taken."""
    den = lag_polynomial((1.0, 0.2, 0.01))
    d = do.design_numeric([2.0, 2.0 * 0.005], den, "PID", (0.5, 0.5, 0.5))
    assert ratios_of(d.characteristic) == pytest.approx((0.5, 0.5, 0.5), rel=1e-7)
    assert d.gain > 0 and d.integral_time > 0 and d.derivative_time >= 0
    assert 0.05 < d.equivalent_time < 0.07  # the other root, T_e = 0.0123 s, needs a gain of 2e4
    with pytest.raises(ValueError, match="no positive T_e"):  # zero at -20 rad/s: no solution
        do.design_numeric([2.0, 2.0 * 0.05], den, "PID", (0.5, 0.5, 0.5))


@pytest.mark.parametrize(
    "num, den, structure, message",
    [
        ([1.0, 1.0, 1.0], [1.0, 1.0], "PI", "improper"),
        ([0.0, 1.0], [1.0, 1.0, 1.0], "PI", "zero at s = 0"),
        ([1.0], [1.0, 1.0], "PID", "order >= 4"),
        ([1.0], [0.0, 0.0, 0.0, 1.0], "PID", "no positive T_e"),
        ([1.0], [1.0, 1.0, 1.0], "PD", "structure"),
    ],
)
def test_numeric_design_errors(num, den, structure, message):
    with pytest.raises(ValueError, match=message):
        do.design_numeric(num, den, structure)


def test_wrong_number_of_ratios():
    with pytest.raises(ValueError, match="expected 3 characteristic ratios"):
        do.design_numeric([1.0], lag_polynomial((1.0, 0.1, 0.01)), "PID", (0.5, 0.5))


def test_process_parameters_are_validated():
    """Plain dataclasses checked by ``check_quantities``: field, value and range named; lists become tuples."""
    with pytest.raises(ValueError, match="BusVoltageProcess.capacitance_f"):
        loops.BusVoltageProcess(**{**BUS, "capacitance": -1.0}, lags=(0.01,))
    with pytest.raises(ValueError, match="LoadSharingProcess.sensor_lag_s"):
        loops.LoadSharingProcess(converter_lag=2e-3, diode_resistance=5e-3, capacitance=1.2e-3, converters=4,
                                 sensor_lag=0.0)
    assert loops.BusVoltageProcess(**BUS, lags=[0.01, 0.02]).lags == (0.01, 0.02)


def test_bus_voltage_design_rules():
    """The three rules of the bus loop; an unknown one is named with the choices."""
    p = loops.BusVoltageProcess(**BUS, lags=(0.02, 0.006))
    assert loops.bus_voltage_design(p, "thesis_pid", 0.5) == loops.bus_voltage_pid(p, (0.5,) * 3)
    numeric = loops.bus_voltage_design(p, "numeric_pid", 0.5)
    assert numeric.ratios[:3] == pytest.approx((0.5, 0.5, 0.5), rel=1e-8)
    assert loops.bus_voltage_design(p, "pi_summed", 0.5).structure == "PI"
    with pytest.raises(ValueError, match="'ziegler_nichols': expected one of numeric_pid, thesis_pid, pi_summed"):
        loops.bus_voltage_design(p, "ziegler_nichols", 0.5)


# --- study kind ------------------------------------------------------------------------


def test_study_reproduces_thesis_figures():
    result = reproduce_damping_optimum(
        Study(name="test", kind="reproduce_damping_optimum", options=Options(),
              hardware={}),
        RunContext(),
    )
    m = result.metrics
    assert m["overshoot_pct_d050"] == pytest.approx(6.2, abs=0.3)
    assert 1.75 <= m["rise_time_te_d050"] <= 2.1
    assert m["settling_time_2pct_te_d050"] == pytest.approx(3.0, abs=0.2)
    assert m["overshoot_pct_d035"] < 0.05
    assert "rise_time_te_d035" not in m  # aperiodic: never reaches the reference
    for order, pct in [(2, 4.3), (3, 8.2), (4, 6.2), (5, 5.5)]:
        assert m[f"overshoot_pct_order{order}_d050"] == pytest.approx(pct, abs=0.3)
    assert len(result.tables["metrics"]) == 5 * 3
    assert result.figures["step_responses"].axes


def test_study_options_reject_unknown_and_inconsistent():
    with pytest.raises(ValueError):
        Options(order=[4])
    with pytest.raises(ValueError, match="reference_order"):
        Options(orders=[2, 3], reference_order=4)
    with pytest.raises(ValueError, match="repeated"):
        Options(d2_values=[0.5, 0.501])
