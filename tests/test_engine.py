"""Engine: torque and fuel maps of the Zenoah G320RC, mean-value models, linearisation."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from hybriddesign import presets
from hybriddesign.models import atmosphere
from hybriddesign.models import engine as eng
from hybriddesign.models.params import implausible_values

RPM = math.pi / 30.0
P = presets.load("engine", "zenoah-g320rc")
GENERATOR_INERTIA = 2.8e-4  # generator preset rotor, coupled to the shaft
SPEEDS = np.linspace(500.0, 20000.0, 3901) * RPM

throttles = st.floats(0.0, 1.0)
speeds = st.floats(0.0, 20000.0 * RPM)


def static_manifold_pressure(throttle, speed):
    """W_i(theta, p) = W_o(p, w), solved for the manifold pressure (test helper)."""
    balance = lambda pm: eng.throttle_mass_flow(P, throttle, pm) - eng.port_mass_flow(P, pm, speed)
    return brentq(balance, 10.0, P.ambient_pressure, xtol=1e-9)


# --- torque map against the thesis' points (sec. 3.3, 3.4.5, 6.2.2) ----------------


def test_full_throttle_peak_is_2_nm_near_9500_rpm():
    tau = eng.torque(P, 1.0, SPEEDS)
    assert tau.max() == pytest.approx(P.max_torque, rel=0.01)
    assert abs(SPEEDS[tau.argmax()] - P.best_speed) < 200.0 * RPM


def test_1_8_nm_at_10500_rpm():
    assert eng.torque(P, 1.0, 10500 * RPM) == pytest.approx(1.8, rel=0.01)
    assert eng.shaft_power(P, 1.0, 10500 * RPM) == pytest.approx(1980.0, rel=0.01)


def test_max_power_near_rating():
    # the thesis' 2400 W rating and its 2.0 / 1.8 Nm points do not fit one smooth
    # curve exactly (see the preset); the fit keeps the rating within 3 %
    assert eng.shaft_power(P, 1.0, SPEEDS).max() == pytest.approx(P.max_power, rel=0.03)


def test_peak_load_speed_range_power():
    # sec. 6.2.2: at peak load the generator gives about 1700 W electrical at
    # 13500-14000 rpm, about 2270 W shaft at eta 0.75 (eq. 6.1)
    assert eng.shaft_power(P, 1.0, 13750 * RPM) == pytest.approx(2270.0, rel=0.05)


def test_idle_at_4000_rpm_and_self_regulating():
    idle = brentq(lambda w: eng.torque(P, 0.0, w), 3000 * RPM, 5000 * RPM)
    assert idle == pytest.approx(P.idle_speed, rel=0.03)
    assert eng.linearise(P, 0.0, idle).speed_feedback < 0.0


@settings(max_examples=200, deadline=None)
@given(a=throttles, b=throttles, w=speeds)
def test_torque_monotone_in_throttle(a, b, w):
    lo, hi = sorted((a, b))
    t_lo, t_hi = eng.torque(P, lo, w), eng.torque(P, hi, w)
    assert t_hi >= t_lo
    if hi - lo > 0.01 and w > 100.0:  # strict where the engine runs (pr < 1 in floats)
        assert t_hi > t_lo


@pytest.mark.parametrize("throttle", [0.1, 0.25, 0.5, 0.75, 1.0])
def test_each_throttle_has_interior_speed_of_max_torque(throttle):
    # fig. 3.21: torque rises with speed, reaches a maximum, then falls
    i = int(np.argmax(eng.torque(P, throttle, SPEEDS)))
    assert 0 < i < SPEEDS.size - 1


def test_numeric_symbolic_and_vectorised_agree():
    th, w = ca.SX.sym("th"), ca.MX.sym("w")
    f_sx = ca.Function("f", [th], [eng.torque(P, th, 9000 * RPM)])
    f_mx = ca.Function("g", [w], [eng.fuel_mass_flow(P, 0.6, w)])
    assert float(f_sx(0.3)) == pytest.approx(eng.torque(P, 0.3, 9000 * RPM), rel=1e-12)
    assert float(f_mx(700.0)) == pytest.approx(eng.fuel_mass_flow(P, 0.6, 700.0), rel=1e-12)
    grid = eng.torque(P, np.array([0.2, 0.8]), np.array([500.0, 1200.0]))
    assert grid[1] == pytest.approx(eng.torque(P, 0.8, 1200.0), rel=1e-12)


# --- fuel (sec. 6.2.1, 6.3) ---------------------------------------------------------


def test_30_ml_per_min_at_1500_w_electrical():
    # 1500 W electrical = 1980 W shaft at 1.8 Nm / 10500 rpm (eq. 6.1, eta 0.75)
    ml_per_min = eng.fuel_volume_flow(P, 1.0, 10500 * RPM) * 6e7
    assert ml_per_min == pytest.approx(30.0, rel=0.02)
    assert ml_per_min * 60 / 1000 == pytest.approx(1.8, rel=0.02)  # litres per hour


@settings(max_examples=100, deadline=None)
@given(a=throttles, b=throttles, w=st.floats(3000 * RPM, 16000 * RPM))
def test_fuel_linear_in_shaft_power_and_positive(a, b, w):
    pa, pb = eng.shaft_power(P, a, w), eng.shaft_power(P, b, w)
    fa, fb = eng.fuel_mass_flow(P, a, w), eng.fuel_mass_flow(P, b, w)
    assert fa > 0.0 and fb > 0.0
    assert (fb - fa) * (pb - pa) >= 0.0  # more shaft power, more fuel
    if min(pa, pb) > 300.0:  # well above the smooth max(P, 0): exactly the Willans slope
        slope = 1.0 / (P.fuel_efficiency * P.fuel_heating_value)
        assert fb - fa == pytest.approx(slope * (pb - pa), rel=1e-6, abs=1e-12)


def test_bsfc_at_the_test_point():
    expected = eng.fuel_mass_flow(P, 1.0, 10500 * RPM) / eng.shaft_power(P, 1.0, 10500 * RPM)
    assert eng.bsfc(P, 1.0, 10500 * RPM) == pytest.approx(expected, rel=1e-12)
    assert 600.0 < eng.bsfc(P, 1.0, 10500 * RPM) / 2.7778e-10 < 750.0  # g/kWh, small two-stroke


# --- single-map mean-value model (eq. 3.37-3.39) ------------------------------------


def test_dead_time_is_60_over_n():
    assert eng.dead_time(9500 * RPM) == pytest.approx(60.0 / 9500.0, rel=1e-12)
    assert eng.dead_time(4000 * RPM) == pytest.approx(0.015, rel=1e-12)


def test_single_map_rhs_equations():
    w, th, developed = 9000 * RPM, 0.6, 1.2
    xdot = eng.single_map_rhs(P, [w, th, developed], 0.8, 1.0, GENERATOR_INERTIA)
    assert xdot[0] == pytest.approx((developed - 1.0) / (P.inertia + GENERATOR_INERTIA), rel=1e-12)
    assert xdot[1] == pytest.approx((0.8 - th) / P.servo_time_constant, rel=1e-12)
    lag = (eng.torque(P, th, w) - developed) / eng.dead_time(w)
    assert xdot[2] == pytest.approx(lag, rel=1e-12)


def test_single_map_rhs_symbolic_matches_numeric():
    x, u = ca.MX.sym("x", 3), ca.MX.sym("u", 2)
    f = ca.Function("f", [x, u], [eng.single_map_rhs(P, x, u[0], u[1])])
    x0, u0 = [1000.0, 0.5, 1.0], [0.7, 1.3]
    assert np.allclose(np.array(f(x0, u0)).ravel(), eng.single_map_rhs(P, x0, *u0), rtol=1e-12)


# --- full MVEM (eq. 3.36) -----------------------------------------------------------


def test_mvem_static_torque_matches_single_map_at_best_point():
    # Both models share the indicated-torque speed shape and the loss torque; the
    # single map's manifold pressure follows from an elliptic orifice law with a
    # fitted throttle capacity, the MVEM's from the isentropic orifice law with the
    # carburettor's bore. They must agree to the accuracy of that approximation.
    w = P.best_speed
    pm = static_manifold_pressure(0.75, w)
    assert eng.mvem_torque(P, pm, w) == pytest.approx(eng.torque(P, 0.75, w), rel=0.15)
    xdot = eng.mvem_rhs(P, [w, pm, 0.75], 0.75, eng.mvem_torque(P, pm, w))
    assert np.allclose(xdot, 0.0, atol=1e-6)



@pytest.mark.parametrize("altitude, offset", [(2000.0, 20.0), (6000.0, 0.0), (6000.0, 40.0)])
def test_a_derated_engine_is_accepted_and_both_models_derate_alike(altitude, offset):
    """The air at altitude enters the MVEM once, through ambient_pressure: at wide-open throttle
    (manifold at ambient) its indicated torque is the single map's lapsed torque, and eta_v keeps
    its sea-level value up to the DIN temperature factor (it grew as 1/lapse and refused 4000 m)."""
    air = atmosphere.engine_air(altitude, offset)
    with implausible_values() as warned:
        high = P.replace(**air)
    assert warned == []
    ratio = math.sqrt(atmosphere.SEA_LEVEL_TEMPERATURE / atmosphere.temperature(altitude, offset))
    assert eng.peak_volumetric_efficiency(high) == pytest.approx(eng.peak_volumetric_efficiency(P) * ratio, rel=1e-12)
    indicated = eng.mvem_torque(high, high.ambient_pressure, SPEEDS) + eng.loss_torque(high, SPEEDS)
    assert np.allclose(indicated, air["power_lapse"] * eng.ambient_indicated_torque(P, SPEEDS), rtol=1e-12, atol=0)


def test_mvem_manifold_filling_is_fast():
    # sec. 3.4.5: small engines have fast intake filling, which justifies the single map
    x = ca.SX.sym("x", 3)
    rhs = eng.mvem_rhs(P, x, 0.75, 1.5)
    jac = ca.Function("j", [x], [ca.jacobian(rhs[1], x[1])])
    w = P.best_speed
    time_constant = -1.0 / float(jac([w, static_manifold_pressure(0.75, w), 0.75]))
    assert 0.0 < time_constant < 0.02


@settings(max_examples=100, deadline=None)
@given(a=throttles, b=throttles, r1=st.floats(0.0, 1.0), r2=st.floats(0.0, 1.0))
def test_throttle_flow_grows_with_opening_and_pressure_drop(a, b, r1, r2):
    lo, hi = sorted((a, b))
    p_hi, p_lo = sorted((r1 * P.ambient_pressure, r2 * P.ambient_pressure), reverse=True)
    assert eng.throttle_mass_flow(P, hi, p_lo) >= eng.throttle_mass_flow(P, lo, p_lo) >= 0.0
    assert eng.throttle_mass_flow(P, lo, p_lo) >= eng.throttle_mass_flow(P, lo, p_hi) >= 0.0


def test_mvem_rhs_symbolic_matches_numeric():
    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [eng.mvem_rhs(P, x, 0.6, 1.1, GENERATOR_INERTIA)])
    x0 = [900.0, 80e3, 0.5]
    assert np.allclose(np.array(f(x0)).ravel(), eng.mvem_rhs(P, x0, 0.6, 1.1, GENERATOR_INERTIA), rtol=1e-12)


def test_mvem_torque_finite_at_standstill():
    assert np.isfinite(eng.mvem_torque(P, P.ambient_pressure, 0.0))


# --- linearisation (fig. 3.23-3.25) -------------------------------------------------


@pytest.mark.parametrize("throttle, rpm", [(0.75, 9500.0), (0.3, 6000.0), (1.0, 11000.0)])
def test_linearisation_matches_finite_differences(throttle, rpm):
    w = rpm * RPM
    lin = eng.linearise(P, throttle, w)
    h_t, h_w = 1e-6, 1e-3
    k_fd = (eng.torque(P, throttle + h_t, w) - eng.torque(P, throttle - h_t, w)) / (2 * h_t) if throttle < 1 else (
        eng.torque(P, 1.0, w) - eng.torque(P, 1.0 - h_t, w)
    ) / h_t
    b_fd = (eng.torque(P, throttle, w + h_w) - eng.torque(P, throttle, w - h_w)) / (2 * h_w)
    assert lin.torque_gain == pytest.approx(k_fd, rel=1e-4)
    assert lin.speed_feedback == pytest.approx(b_fd, rel=1e-4, abs=1e-9)


def test_thesis_operating_point_is_a_stable_steady_state():
    w = P.best_speed
    lin = eng.linearise(P, 0.75, w, GENERATOR_INERTIA)
    x = [w, 0.75, lin.torque]
    assert np.allclose(eng.single_map_rhs(P, x, 0.75, lin.torque, GENERATOR_INERTIA), 0.0, atol=1e-12)
    assert lin.stable and lin.torque_gain > 0.0
    assert lin.dead_time == pytest.approx(60.0 / 9500.0, rel=1e-12)
    assert lin.mechanical_time_constant == pytest.approx((P.inertia + GENERATOR_INERTIA) / -lin.speed_feedback)
    # loading 1.9 Nm at 9500 rpm is about 1.9 kW shaft, near the 1980 W test point
    assert 1.7 < lin.torque < 2.0


def test_transfer_function_gain_and_poles():
    lin = eng.linearise(P, 0.75, P.best_speed, GENERATOR_INERTIA)
    num, den = lin.transfer_function()
    assert num[0] / den[0] == pytest.approx(lin.speed_gain, rel=1e-12)  # ascending: den[0] is the s^0 term
    poles = np.sort(np.polynomial.polynomial.polyroots(den).real)
    expected = np.sort([-1 / lin.servo_time_constant, -1 / lin.dead_time, -1 / lin.mechanical_time_constant])
    assert np.allclose(poles, expected, rtol=1e-8)


# --- inputs and parameters ----------------------------------------------------------


def test_throttle_from_pulse():
    assert eng.throttle_from_pulse(P, 1.5e-3) == pytest.approx(0.5)
    assert eng.throttle_from_pulse(P, 2.0e-3) == pytest.approx(1.0)


@pytest.mark.parametrize("throttle, speed, word", [(1.2, 900.0, "throttle"), (-0.1, 900.0, "throttle"), (0.5, -1.0, "speed"), (np.nan, 1.0, "throttle")])
def test_bad_operating_point_raises(throttle, speed, word):
    with pytest.raises(ValueError, match=word):
        eng.torque(P, throttle, speed)
    with pytest.raises(ValueError, match=word):
        eng.linearise(P, throttle, speed)


@pytest.mark.parametrize(
    "override, word",
    [
        ({"idle_speed_rpm": 9600.0}, "idle_speed_rpm"),
        ({"servo_pulse_min_ms": 2.5}, "servo_pulse_min_ms"),
        ({"throttle_leak": 1.0}, "throttle_leak"),
        ({"friction_torque_nm": 5.0}, "loss torque"),
        ({"fuel_efficiency": 0.02}, "volumetric efficiency"),
    ],
)
def test_bad_parameters_raise(override, word):
    with pytest.raises(ValueError, match=word):
        presets.load("engine", "zenoah-g320rc", override)
