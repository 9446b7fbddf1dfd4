"""Multirotor flight-control cascade of sec. 5.5, designed by the damping optimum.

Loops, innermost first (each designed on the closed loop below it as a lag, eq. 5.16):

- body rate (roll, pitch, yaw): I+PD with reference feed-forward on ``1 / (J s)``,
  the rotor-speed lag ``T_m`` and the rate-filter lag (:func:`~.loops.rate_loop`,
  eq. 5.22-5.28); output a torque, N m;
- attitude (ZYX Euler angles): I+P with feed-forward on the rate loop
  (:func:`~.loops.attitude_loop`, eq. 5.29-5.33); output a body-rate reference;
- speed (north, east, down): PI on ``1/s`` and the lag of the loop below (the attitude
  loop for the horizontal axes, the rotor lag for the vertical one), by eq. 5.30-5.32, with
  the reference's acceleration as feed-forward; output an acceleration, turned into tilt
  references and a thrust. P acts on the error here, not on the measurement (I+P): with
  I+P the integrator would have to take up ``K_R`` times every change of the speed
  reference, a position error of ``T_I`` times the speed change on a trajectory;
- position: a P loop on the speed loop, ``K = D2 / T_e`` (damping optimum of an
  integrator with a lag), with speed and acceleration feed-forward of the reference.

:func:`cascade_law` writes the controller with :mod:`hybriddesign.models.ops`, so the
same law runs on numpy and compiles into CasADi.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybriddesign.control import damping_optimum as do
from hybriddesign.control import loops
from hybriddesign.models import airframe as af
from hybriddesign.models import ops
from hybriddesign.models.constants import GRAVITY

#: controller states: speed integrals (3), attitude integrals (3), rate integrals (3), rate filters (3)
CONTROLLER_STATES = tuple(f"{group}_{axis}" for group, axes in
                          (("speed_int", "ned"), ("attitude_int", "xyz"), ("rate_int", "xyz"), ("rate_filter", "xyz"))
                          for axis in axes)
#: reference: position (3), speed (3), acceleration (3), yaw
REFERENCE = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "psi")


@dataclass(frozen=True)
class FlightCascade:
    """The designs of every loop: ``rate``/``attitude`` per body axis, ``speed`` (horizontal, vertical),
    ``position_gain``/``altitude_gain`` (1/s), ``filter_lag`` of the rate derivative, ``max_tilt`` (rad)."""

    rate: tuple[do.Design, do.Design, do.Design]
    attitude: tuple[do.Design, do.Design, do.Design]
    speed: tuple[do.Design, do.Design]
    position_gain: float
    altitude_gain: float
    filter_lag: float
    max_tilt: float


def design_cascade(
    airframe: af.AirframeParams,
    rotor_lag: float,
    filter_lag: float,
    ratios: Sequence[float] = (do.OPTIMAL,) * 3,
    max_tilt: float = math.radians(30.0),
) -> FlightCascade:
    """Damping-optimum designs of the cascade for ``airframe`` with rotor-speed lag ``rotor_lag`` (s).

    ``ratios`` are the D2..D4 of the rate loop; the outer loops use its first two.
    """
    if not (rotor_lag > 0 and filter_lag > 0):
        raise ValueError(f"design_cascade: rotor_lag = {rotor_lag!r} s, filter_lag = {filter_lag!r} s; expected > 0")
    inertia = (airframe.inertia_xx, airframe.inertia_yy, airframe.inertia_zz)
    rate = tuple(loops.rate_loop(loops.RateProcess(gain=1.0 / j, torque_lag=rotor_lag, filter_lags=(filter_lag,)), ratios)
                 for j in inertia)
    attitude = tuple(loops.attitude_loop(r, ratios=ratios[:2]) for r in rate)
    speed = (_speed_loop(attitude[0].equivalent_time, ratios[:2]), _speed_loop(rotor_lag + filter_lag, ratios[:2]))
    return FlightCascade(rate, attitude, speed, ratios[0] / speed[0].equivalent_time,
                         ratios[0] / speed[1].equivalent_time, filter_lag, max_tilt)


def _speed_loop(lag: float, ratios: Sequence[float]) -> do.Design:
    """PI from acceleration command to speed, ``1 / (s (1 + T s))`` (eq. 5.30-5.32)."""
    k_r, t_i = do.pi_integrator_lag(1.0, lag, ratios)
    return do.make_design("PI", k_r, t_i, 0.0, [1.0], [0.0, 1.0, lag], ratios)


def _i_p(design: do.Design, integral: Any, measured: Any, reference: Any) -> Any:
    """I+P(D) output without the D term: ``K_R/T_I int(e) - K_R y + K_FF r`` (sec. 5.5)."""
    return design.gain / design.integral_time * integral - design.gain * measured + design.feedforward_gain * reference


def cascade_law(cascade: FlightCascade, airframe: af.AirframeParams, state: Any, mass: Any,
                controller: Any, reference: Any) -> tuple[Any, Any]:
    """``(rotor speed commands, controller state derivative)`` of the cascade.

    ``state`` is the 12-state rigid body of :func:`~hybriddesign.models.airframe.rigid_body_rhs`,
    ``controller`` the :data:`CONTROLLER_STATES`, ``reference`` the :data:`REFERENCE`
    (NED position, speed, acceleration feed-forward, yaw). The commanded squared
    speeds come from the allocation pseudo-inverse (eq. 2.24); negative ones are
    smoothly clipped to zero (``softplus``).
    """
    pos, vel = [state[i] for i in range(3)], [state[i] for i in range(3, 6)]
    eta, rates = [state[i] for i in range(6, 9)], [state[i] for i in range(9, 12)]
    c = [controller[i] for i in range(12)]
    r = [reference[i] for i in range(10)]
    gains = (cascade.position_gain, cascade.position_gain, cascade.altitude_gain)
    v_ref = [r[3 + i] + gains[i] * (r[i] - pos[i]) for i in range(3)]
    loops = (cascade.speed[0], cascade.speed[0], cascade.speed[1])
    acc = [r[6 + i] + loops[i].gain * (v_ref[i] - vel[i] + c[i] / loops[i].integral_time) for i in range(3)]

    psi = eta[2]
    forward = ops.cos(psi) * acc[0] + ops.sin(psi) * acc[1]
    right = -ops.sin(psi) * acc[0] + ops.cos(psi) * acc[1]
    lift = GRAVITY - acc[2]
    tilt = cascade.max_tilt
    eta_ref = [tilt * ops.tanh(ops.arctan(right / lift) / tilt), tilt * ops.tanh(ops.arctan(-forward / lift) / tilt), r[9]]
    rate_ref = [_i_p(cascade.attitude[i], c[3 + i], eta[i], eta_ref[i]) for i in range(3)]
    t_f = cascade.filter_lag
    derivative = [(rates[i] - c[9 + i]) / t_f for i in range(3)]
    torque = [_i_p(cascade.rate[i], c[6 + i], rates[i], rate_ref[i])
              - cascade.rate[i].gain * cascade.rate[i].derivative_time * derivative[i] for i in range(3)]
    thrust = mass * lift / (ops.cos(eta[0]) * ops.cos(eta[1]))
    squares = af.allocate(airframe, ops.vector([-thrust, *torque]))
    n = int(airframe.rotor_count)
    scale = float(np.mean(af.hover_rotor_speeds(airframe))) ** 2
    commands = [ops.sqrt(ops.softplus(squares[i] / scale, 50.0) * scale) for i in range(n)]
    errors = [v_ref[i] - vel[i] for i in range(3)] + [eta_ref[i] - eta[i] for i in range(3)] + \
             [rate_ref[i] - rates[i] for i in range(3)] + derivative
    return commands, errors
