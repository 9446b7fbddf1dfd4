"""Multirotor airframe: 6-DOF rigid body and control allocation (thesis sec. 2.9).

Frames follow the thesis (sec. 2.9.1): the inertial frame is NED (x north, y east,
z down), the body frame is FRD (x out of the nose, y out of the right side, z
down), origin at the centre of mass, axes along the principal axes of inertia.
Attitude is the ZYX (yaw-pitch-roll) Euler sequence of eq. 2.1-2.3.

Rotor ``i`` (0-based) sits at arm angle ``a_i = a_0 + 2 pi i / n`` measured from
the body x axis towards the body y axis (clockwise seen from above), with
``a_0 = pi / n`` for the "x" layout and 0 for "plus". Rotor spin directions
alternate, starting with rotor 0 spinning about +z_B (clockwise seen from above);
this numbering reproduces the thesis' matrices eq. 2.32 (quad X) and eq. 2.33 (hexa).
Any even rotor count of 4 or more is supported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hybriddesign.models import ops
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import Params, quantity
from hybriddesign.models.propulsor import PropulsorParams

LAYOUTS = ("x", "plus")


@dataclass(frozen=True)
class AirframeParams(Params):
    """Rigid-body and rotor-geometry parameters of a flat multirotor (sec. 2.9).

    Drag coefficients are per axis (x, y, z); zero means neglected, as the thesis
    does for control design (eq. 2.22-2.23).
    """

    kind: ClassVar[str] = "airframe"
    mass: float = quantity("kg", gt=0, doc="take-off mass")
    inertia_xx: float = quantity("kgm2", gt=0, doc="principal moment of inertia about body x (eq. 2.15)")
    inertia_yy: float = quantity("kgm2", gt=0, doc="principal moment of inertia about body y")
    inertia_zz: float = quantity("kgm2", gt=0, doc="principal moment of inertia about body z")
    arm_length: float = quantity("m", gt=0, doc="distance from the centre of mass to each rotor axis")
    rotor_count: int = quantity("count", ge=4, integer=True, doc="number of rotors (even)")
    thrust_constant: float = quantity("n_per_rad2s2", gt=0, doc="rotor K_T (eq. 3.133)")
    torque_constant: float = quantity("nm_per_rad2s2", gt=0, doc="rotor K_Q (eq. 3.135), K_D of eq. 2.32")
    rotor_inertia: float = quantity("kgm2", gt=0, doc="rotor + propeller inertia J_TP (eq. 2.19)")
    layout: str = "x"
    linear_drag: tuple = quantity("n_s_per_m", (0.0, 0.0, 0.0), ge=0, doc="K_dr0 of eq. 2.22, per NED axis")
    quadratic_drag: tuple = quantity("n_s2_per_m2", (0.0, 0.0, 0.0), ge=0, doc="K_dr1 of eq. 2.23, per NED axis")
    rotational_drag: tuple = quantity("nm_s_per_rad", (0.0, 0.0, 0.0), ge=0, doc="body-rate damping, per body axis")

    def _check(self) -> None:
        if self.rotor_count % 2:
            raise ValueError(
                f"airframe.rotor_count = {self.rotor_count:g}: expected an even number "
                "(alternating spin directions cancel the yaw torque)"
            )
        if self.layout not in LAYOUTS:
            raise ValueError(f"airframe.layout = {self.layout!r}: expected one of {', '.join(LAYOUTS)}")
        for name in ("linear_drag", "quadratic_drag", "rotational_drag"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"airframe.{name} has {len(getattr(self, name))} values: expected 3 (x, y, z)")


def with_propulsor(p: AirframeParams, propulsor: PropulsorParams) -> AirframeParams:
    """The airframe with K_T, K_Q and rotor inertia taken from a propulsor."""
    return p.replace(
        thrust_constant=propulsor.thrust_constant,
        torque_constant=propulsor.torque_constant,
        rotor_inertia=propulsor.inertia,
    )


def rotor_angles(p: AirframeParams) -> np.ndarray:
    """Arm angles of the rotors from body x towards body y, rad (see module docstring)."""
    n = int(p.rotor_count)
    offset = math.pi / n if p.layout == "x" else 0.0
    return offset + 2.0 * math.pi * np.arange(n) / n


def spin_directions(p: AirframeParams) -> np.ndarray:
    """+1 for rotors spinning about +z_B (clockwise seen from above), -1 otherwise."""
    return np.where(np.arange(int(p.rotor_count)) % 2 == 0, 1.0, -1.0)


def allocation_matrix(p: AirframeParams) -> np.ndarray:
    """Control allocation matrix Gamma (4 x n) of eq. 2.24, 2.32, 2.33.

    Maps squared rotor speeds ``Omega = [w_1^2 ... w_n^2]`` to
    ``u = [F_z, tau_x, tau_y, tau_z]``: body-z force (NED: negative is upward, so
    the total thrust is ``-F_z``, eq. 2.25), roll, pitch and yaw torques in N m.
    Built from the rotor positions ``r_i`` (``tau = r_i x (0, 0, -K_T w^2)``) and the
    yaw reaction ``-s_i K_Q w^2`` (eq. 2.30-2.31).
    """
    a = rotor_angles(p)
    x, y = p.arm_length * np.cos(a), p.arm_length * np.sin(a)
    kt, kq = p.thrust_constant, p.torque_constant
    return np.vstack([-kt * np.ones_like(a), -kt * y, kt * x, -kq * spin_directions(p)])


def allocate(p: AirframeParams, wrench: Any) -> Any:
    """Squared rotor speeds, rad^2/s^2, realising ``wrench = [F_z, tau_x, tau_y, tau_z]``.

    Uses the Moore-Penrose pseudo-inverse of :func:`allocation_matrix` (the exact
    inverse for four rotors; minimum-norm for more). Negative entries mean the
    wrench is not realisable; they are returned, not clipped.
    """
    return ops.dot(np.linalg.pinv(allocation_matrix(p)), wrench)


def hover_rotor_speeds(p: AirframeParams) -> np.ndarray:
    """Rotor speeds, rad/s, holding level hover: ``sqrt(m g / (n K_T))`` each (eq. 3.4)."""
    n = int(p.rotor_count)
    return np.full(n, math.sqrt(p.mass * GRAVITY / (n * p.thrust_constant)))


def rotation_matrix(phi: Any, theta: Any, psi: Any) -> Any:
    """Body-to-NED rotation ``R = Rz(psi) Ry(theta) Rx(phi)`` (ZYX), ``v_E = R v_B``.

    This is the transpose of the thesis' ``R_BE`` (eq. 2.4, inertial to body, the
    product of eq. 2.1-2.3); eq. 2.4 as printed has typos in entries (2,2) and (3,2),
    corrected here.
    """
    cf, sf = ops.cos(phi), ops.sin(phi)
    ct, st = ops.cos(theta), ops.sin(theta)
    cp, sp = ops.cos(psi), ops.sin(psi)
    return ops.matrix(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def euler_rate_matrix(phi: Any, theta: Any) -> Any:
    """``T_EB`` of eq. 2.9: Euler-angle rates from body rates, ``eta_dot = T_EB [p q r]``.

    Singular at ``theta = +-pi/2``. Entry (1,2) is ``sin(phi) tan(theta)``; the printed
    eq. 2.9 has ``sin(theta)`` there (typo).
    """
    cf, sf = ops.cos(phi), ops.sin(phi)
    ct, tt = ops.cos(theta), ops.tan(theta)
    zero, one = 0.0 * phi, 1.0 + 0.0 * phi
    return ops.matrix([[one, sf * tt, cf * tt], [zero, cf, -sf], [zero, sf / ct, cf / ct]])


def body_rate_matrix(phi: Any, theta: Any) -> Any:
    """``T_BE`` of eq. 2.8: body rates from Euler-angle rates; the inverse of :func:`euler_rate_matrix`."""
    cf, sf = ops.cos(phi), ops.sin(phi)
    ct, st = ops.cos(theta), ops.sin(theta)
    zero, one = 0.0 * phi, 1.0 + 0.0 * phi
    return ops.matrix([[one, zero, -st], [zero, cf, sf * ct], [zero, -sf, cf * ct]])


def rotor_wrench(p: AirframeParams, rotor_speeds: Any) -> list:
    """``[F_z, tau_x, tau_y, tau_z]`` produced by the rotors, eq. 2.24 (``u = Gamma Omega``)."""
    gamma = allocation_matrix(p)
    squares = [rotor_speeds[i] * rotor_speeds[i] for i in range(int(p.rotor_count))]
    return [sum(gamma[row, i] * squares[i] for i in range(len(squares))) for row in range(4)]


def drag_force(p: AirframeParams, air_velocity: Any) -> list:
    """Aerodynamic drag per NED axis, N: ``-K_dr0 v - K_dr1 v |v|`` on the air-relative velocity (eq. 2.22-2.23)."""
    return [-p.linear_drag[i] * v - p.quadratic_drag[i] * v * ops.hard_abs(v) for i, v in enumerate(air_velocity)]


def rigid_body_rhs(p: AirframeParams, state: Any, rotor_speeds: Any, wind: Any = (0.0, 0.0, 0.0)) -> Any:
    """Time derivative of the 12-state 6-DOF multirotor (Newton-Euler, eq. 2.10-2.23).

    Parameters
    ----------
    state : ``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]``: NED position (m),
        NED velocity (m/s), ZYX Euler angles (rad), body rates (rad/s).
    rotor_speeds : n rotor speeds, rad/s (rotor numbering in the module docstring).
    wind : NED wind velocity, m/s; drag acts on the air-relative velocity.

    Translation in the inertial frame (eq. 2.12): ``m a = R [0, 0, F_z] + m g e_z + F_dr``
    with ``F_dr = -K_dr0 v_rel - K_dr1 v_rel |v_rel|`` (eq. 2.22-2.23, per axis).
    Rotation in the body frame (eq. 2.14, 2.19):
    ``I w_dot = tau - w x (I w) - w x (0, 0, J_TP sum s_i w_i) - K_rot w``.
    The gyroscopic term is eq. 2.19-2.21 (the thesis' ``(-1)^i`` is ``-s_i`` here).
    Gravity acts in the inertial frame (eq. 2.17); eq. 2.18 as printed drops ``m g``
    and the sign of its first entry. Rotor acceleration reaction torques
    (``J_TP dw_i/dt``) are neglected.
    Works on numpy arrays (states as columns ``(12, N)`` too) and CasADi symbols.
    """
    vel = [state[3], state[4], state[5]]
    phi, theta, psi = state[6], state[7], state[8]
    rates = [state[9], state[10], state[11]]
    fz, *torques = rotor_wrench(p, rotor_speeds)
    rot = rotation_matrix(phi, theta, psi)

    drag = drag_force(p, [vel[i] - wind[i] for i in range(3)])
    acc = [(rot[i, 2] * fz + (p.mass * GRAVITY if i == 2 else 0.0) + drag[i]) / p.mass for i in range(3)]

    t_eb = euler_rate_matrix(phi, theta)
    euler_dot = [sum(t_eb[i, j] * rates[j] for j in range(3)) for i in range(3)]

    inertia = (p.inertia_xx, p.inertia_yy, p.inertia_zz)
    spins = spin_directions(p)
    h_rotor = p.rotor_inertia * sum(spins[i] * rotor_speeds[i] for i in range(int(p.rotor_count)))
    momentum = [inertia[0] * rates[0], inertia[1] * rates[1], inertia[2] * rates[2] + h_rotor]
    wp, wq, wr = rates
    gyro = [
        wq * momentum[2] - wr * momentum[1],
        wr * momentum[0] - wp * momentum[2],
        wp * momentum[1] - wq * momentum[0],
    ]
    rates_dot = [(torques[i] - gyro[i] - p.rotational_drag[i] * rates[i]) / inertia[i] for i in range(3)]

    return ops.vector(vel + acc + euler_dot + rates_dot)


def with_rotor_count(p: AirframeParams, rotor_count: int) -> AirframeParams:
    """The same class of airframe with ``rotor_count`` rotors of the same propulsor.

    Mass and inertia scale with the rotor count (thrust-to-weight, disc loading and
    the point-mass rotor modules kept), the arm length with the rotor spacing
    (adjacent rotor axes equally far apart: ``l ~ 1 / sin(pi / n)``).
    """
    ratio = rotor_count / p.rotor_count
    arm = p.arm_length * math.sin(math.pi / p.rotor_count) / math.sin(math.pi / rotor_count)
    inertia = ratio * (arm / p.arm_length) ** 2
    return p.replace(rotor_count=rotor_count, mass=p.mass * ratio, arm_length=arm,
                     inertia_xx=p.inertia_xx * inertia, inertia_yy=p.inertia_yy * inertia,
                     inertia_zz=p.inertia_zz * inertia)
