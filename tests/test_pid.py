"""Discrete PID: tracking, anti-windup, output limits, derivative filter, I+PD form."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.control import damping_optimum as do
from hybriddesign.control import loops
from hybriddesign.control.lti import step_metrics
from hybriddesign.control.pid import PID, PIDGains


def first_order_loop(gains, dt=0.01, t_end=5.0, k=2.0, tau=0.5, reference=1.0):
    """Closed loop with the exact zero-order-hold plant y+ = a y + k (1 - a) u."""
    pid, a = PID(gains, dt), math.exp(-dt / tau)
    y, ys, us = 0.0, [], []
    for _ in range(int(round(t_end / dt))):
        u = pid.step(reference, y)
        ys.append(y)
        us.append(u)
        y = a * y + k * (1 - a) * u
    return np.arange(len(ys)) * dt, np.array(ys), np.array(us)


def test_pi_tracks_a_step_without_steady_state_error():
    """Damping-optimum PI (eq. 5.19-5.21), sample-and-hold and sampling lag taken as 1.5 dt.

    The I+P form has the zero-free closed loop of the design (8.1 % overshoot in
    continuous time); the parallel form adds the controller zero 1 + T_I s.
    """
    dt = 0.01
    k_r, t_i = do.pi_two_lags(2.0, 0.5, 1.5 * dt, (0.5, 0.5))
    t, y, _ = first_order_loop(PIDGains(kp=k_r, ti=t_i, form="i_pd"), dt=dt)
    m = step_metrics(t, y)
    assert abs(m.steady_state_error) < 1e-6
    assert m.overshoot_pct == pytest.approx(8.1, abs=2.0)
    t, y, _ = first_order_loop(PIDGains(kp=k_r, ti=t_i), dt=dt)
    parallel = step_metrics(t, y)
    assert abs(parallel.steady_state_error) < 1e-6
    assert parallel.overshoot_pct > m.overshoot_pct + 10


def test_anti_windup_limits_overshoot_after_saturation():
    gains = dict(kp=2.0, ti=0.2, u_min=0.0, u_max=0.6)  # steady state needs u = 0.5, near the limit
    _, y_aw, u_aw = first_order_loop(PIDGains(**gains))
    _, y_wind, _ = first_order_loop(PIDGains(**gains, tt=math.inf))
    assert u_aw.max() == 0.6  # it did saturate
    over_aw, over_wind = y_aw.max() - 1.0, y_wind.max() - 1.0
    assert over_wind > 0.05
    assert over_aw < 0.5 * over_wind
    assert abs(y_aw[-1] - 1.0) < 1e-3


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-50, 50), st.floats(1e-3, 10), st.floats(0, 1), st.floats(0, 0.1), st.sampled_from(["pid", "i_pd"]),
    st.floats(-5, 5), st.floats(-10, 0), st.floats(0.01, 10),
    st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-10, 10)), min_size=1, max_size=40),
)
def test_output_limits_hold(kp, ti, td, tf, form, kff, u_min, span, signals):
    gains = PIDGains(kp=kp, ti=ti, td=td, tf=tf, form=form, kff=kff, u_min=u_min, u_max=u_min + span)
    pid = PID(gains, dt=0.01)
    for r, y, ff in signals:
        u = pid.step(r, y, ff)
        assert gains.u_min <= u <= gains.u_max


def test_derivative_filter_bounds_the_kick():
    """Backward-Euler filtered D: a unit error step kicks by K_p T_d / (T_f + dt), then decays by T_f/(T_f + dt)."""
    kp, td, tf, dt = 2.0, 0.1, 0.02, 0.001
    pid = PID(PIDGains(kp=kp, td=td, tf=tf), dt)
    pid.step(0.0, 0.0)
    u0 = pid.step(1.0, 0.0)
    u1 = pid.step(1.0, 0.0)
    kick = kp * td / (tf + dt)
    assert u0 - kp == pytest.approx(kick)
    assert u1 - kp == pytest.approx(kick * tf / (tf + dt))
    unfiltered = PID(PIDGains(kp=kp, td=td), dt)
    unfiltered.step(0.0, 0.0)
    assert unfiltered.step(1.0, 0.0) - kp == pytest.approx(kp * td / dt)  # 10 times the filtered kick
    assert kick < 0.05 * kp * td / dt


def test_i_pd_form_has_no_proportional_or_derivative_kick():
    gains = PIDGains(kp=3.0, ti=0.5, td=0.05, tf=0.005, form="i_pd", kff=1.5)
    pid = PID(gains, 0.01)
    before = [pid.step(0.0, 0.2) for _ in range(5)][-1]
    after = pid.step(1.0, 0.2)
    integral_step = 0.01 * 3.0 / 0.5 * (0.0 - 0.2)  # the error of the previous sample
    assert after - before == pytest.approx(1.5 * 1.0 + integral_step)


def test_feedforward_adds_and_reset_clears():
    pid = PID(PIDGains(kp=1.0, ti=1.0), 0.1)
    assert pid.step(1.0, 0.0, feedforward=0.25) == pytest.approx(1.25)
    assert pid.integral == pytest.approx(0.1)
    pid.reset()
    assert pid.integral == 0.0 and pid.step(0.0, 0.0) == 0.0


def test_gains_from_design():
    rate = loops.rate_loop(loops.RateProcess(gain=40.0, torque_lag=0.03, filter_lags=(0.006,)), (0.35, 0.5, 0.5))
    g = PIDGains.from_design(rate, tf=0.001, u_min=-1.0, u_max=1.0)
    assert (g.form, g.kp, g.ti, g.td, g.kff) == ("i_pd", rate.gain, rate.integral_time, rate.derivative_time,
                                                rate.feedforward_gain)
    assert g.kff > 0


@pytest.mark.parametrize(
    "kwargs, message",
    [(dict(kp=1.0, ti=0.0), "ti"), (dict(kp=1.0, td=-1.0), "td"), (dict(kp=1.0, form="p"), "form"),
     (dict(kp=1.0, u_min=1.0, u_max=1.0), "u_min"), (dict(kp=math.nan), "kp")],
)
def test_bad_gains_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PIDGains(**kwargs)
    with pytest.raises(ValueError, match="dt"):
        PID(PIDGains(kp=1.0), 0.0)
