"""Two-stroke SI engine: torque and fuel maps, mean-value models, linearisation.

Implements thesis sec. 3.4.5 and 4.1 for the Zenoah G320RC:

* the single static map ``tau_e(theta, omega)`` of the simplified MVEM (eq. 3.37,
  fig. 3.21-3.22), rebuilt as an analytic form whose few parameters were fitted to
  the figures the thesis states (the map itself is only plotted, see the preset);
* the Willans-line fuel map behind the thesis' "practically linear" fuel
  consumption (sec. 6.2.1, 6.3);
* the single-map model with throttle-servo lag and the combustion dead time as a
  first-order lag (eq. 3.37-3.39), and the full MVEM with the intake-manifold
  pressure state (eq. 3.36, fig. 3.19);
* the linearisation at an operating point (fig. 3.23-3.25, sec. 4.1.2).

Throttle ``theta`` is normalised: 0 is the idle stop, 1 wide open. Speeds are in
rad/s, torques in N m, powers in W, flows in kg/s.

The two models share one indicated-torque speed shape and one loss torque: the
single map is the closed-form static solution of the MVEM when the throttle flow
law is replaced by an elliptic approximation (see :func:`manifold_pressure_ratio`),
so both describe the same engine and differ only by that approximation and by the
throttle-body size the MVEM takes from the hardware.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.polynomial import polynomial as P

from hybriddesign.models import ops
from hybriddesign.models.params import Params, quantity

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EngineParams(Params):
    """Small two-stroke SI engine with carburettor and RC throttle servo (SI inside).

    ``inertia`` is the engine's own rotating parts; a machine coupled to the shaft
    (the generator rotor) is passed as ``coupled_inertia`` to the model functions,
    so that a power-train that sums the inertias of its parts counts each once.
    """

    kind: ClassVar[str] = "engine"

    # ratings and operating points
    inertia: float = quantity("kgm2", gt=0, doc="flywheel, fan, crankshaft and coupling inertia")
    max_torque: float = quantity("nm", gt=0, doc="rated maximum torque")
    max_power: float = quantity("w", gt=0, doc="rated maximum power")
    idle_speed: float = quantity("rpm", gt=0, doc="idle speed at the idle stop, no load")
    best_speed: float = quantity("rpm", gt=0, doc="speed of maximum (optimum) torque")
    # single torque map (see torque())
    indicated_torque_scale: float = quantity("nm", gt=0, doc="indicated torque at ambient manifold pressure, shape peak")
    hump_fraction: float = quantity("1", ge=0, le=1, doc="share of the tuned-exhaust hump in the charge shape")
    hump_speed: float = quantity("rpm", gt=0, doc="speed of the tuned-exhaust charge hump")
    hump_width: float = quantity("rpm", gt=0, doc="half width of the charge hump")
    scavenging_speed: float = quantity("rpm", gt=0, doc="speed at which the broad charge term reaches half")
    throttle_capacity_speed: float = quantity("rpm", gt=0, doc="speed at which wide-open throttle halves p^2 (elliptic law)")
    throttle_leak: float = quantity("1", gt=0, lt=1, doc="effective area at the idle stop, fraction of wide open")
    throttle_exponent: float = quantity("1", ge=1, doc="exponent of the throttle area law a = leak + (1 - leak) theta^n")
    friction_torque: float = quantity("nm", ge=0, doc="loss torque at standstill (friction + pumping)")
    friction_coefficient: float = quantity("nm_per_rad2s2", ge=0, doc="loss torque rise, tau_loss = t0 + c w^2")
    # throttle servo
    servo_time_constant: float = quantity("s", gt=0, doc="first-order lag of the RC throttle servo")
    servo_pulse_min: float = quantity("ms", gt=0, doc="servo pulse width at the idle stop (theta = 0)")
    servo_pulse_max: float = quantity("ms", gt=0, doc="servo pulse width at wide-open throttle (theta = 1)")
    # fuel
    fuel_density: float = quantity("kg_per_l", gt=0, doc="density of the gasoline-oil mix")
    fuel_heating_value: float = quantity("mj_per_kg", gt=0, doc="lower heating value of the fuel")
    idle_fuel_flow: float = quantity("ml_per_min", ge=0, doc="Willans line: fuel volume flow at zero shaft power")
    fuel_efficiency: float = quantity("1", gt=0, lt=1, doc="Willans slope as efficiency dP_shaft / d(fuel power); also the MVEM's indicated efficiency")
    # full MVEM (intake manifold)
    displacement: float = quantity("cm3", gt=0, doc="swept volume")
    manifold_volume: float = quantity("cm3", gt=0, doc="intake volume between throttle and inlet port")
    air_temperature: float = quantity("degc", gt=0, doc="intake air temperature (isothermal manifold)")
    ambient_pressure: float = quantity("kpa", gt=0, doc="air pressure upstream of the throttle")
    throttle_bore: float = quantity("mm", gt=0, doc="carburettor throttle bore diameter")
    discharge_coefficient: float = quantity("1", gt=0, le=1, doc="throttle-body discharge coefficient")
    air_fuel_ratio: float = quantity("1", gt=0, doc="mass air-fuel ratio of the carburettor mixture")
    # physical constants and modelling choices
    gas_constant: float = quantity("j_per_kgk", 287.05, gt=0, doc="specific gas constant of air")
    heat_capacity_ratio: float = quantity("1", 1.4, gt=1, doc="ratio of specific heats of air")
    fuel_power_smoothing: float = quantity("w", 20.0, gt=0, doc="modelling choice: width of the smooth max(P, 0) in the Willans line")
    orifice_smoothing: float = quantity("1", 1e-4, gt=0, doc="modelling choice: regularises the orifice law's infinite slope at p = p_amb")
    power_lapse: float = quantity("1", 1.0, gt=0, le=1.5,
                                  doc="indicated torque over its ISA sea-level value (atmosphere.power_lapse at altitude)")

    def _check(self) -> None:
        if self.idle_speed >= self.best_speed:
            raise ValueError(
                f"engine.idle_speed_rpm = {self.idle_speed * 30 / math.pi:g}: expected below "
                f"best_speed_rpm = {self.best_speed * 30 / math.pi:g}"
            )
        if self.servo_pulse_min >= self.servo_pulse_max:
            raise ValueError(
                f"engine.servo_pulse_min_ms = {self.servo_pulse_min * 1e3:g}: expected below "
                f"servo_pulse_max_ms = {self.servo_pulse_max * 1e3:g}"
            )
        if float(torque(self, 1.0, self.best_speed)) <= 0.0:
            raise ValueError("engine: loss torque exceeds the indicated torque at best_speed_rpm and full throttle")
        eta_v = peak_volumetric_efficiency(self)
        if not 0.2 <= eta_v <= 1.3:
            raise ValueError(
                f"engine: implied peak volumetric efficiency {eta_v:.3g} outside 0.2-1.3; check "
                "indicated_torque_scale_nm, displacement_cm3, fuel_efficiency, air_fuel_ratio"
            )


# --- inputs -----------------------------------------------------------------------


def _check_operating_point(throttle: Any, speed: Any) -> None:
    """Raise ValueError for numeric throttle outside [0, 1] or negative speed."""
    if ops.is_symbolic(throttle, speed):
        return
    for name, value, ok in (
        ("throttle", throttle, lambda v: (v >= 0.0) & (v <= 1.0)),
        ("speed", speed, lambda v: v >= 0.0),
    ):
        v = np.asarray(value, dtype=float)
        bad = ~(np.isfinite(v) & ok(v))
        if np.any(bad):
            shown = v[bad].flat[0]
            expected = "in [0, 1]" if name == "throttle" else ">= 0 rad/s"
            raise ValueError(f"engine {name} = {shown:g}: expected {expected}")


def throttle_from_pulse(p: EngineParams, pulse_width: Any) -> Any:
    """Normalised throttle from the servo PWM pulse width (s), linear (sec. 6.1, 1-2 ms)."""
    return (pulse_width - p.servo_pulse_min) / (p.servo_pulse_max - p.servo_pulse_min)


# --- single static map (eq. 3.37, fig. 3.21) -------------------------------------


def throttle_area_fraction(p: EngineParams, throttle: Any) -> Any:
    """Effective throttle area as a fraction of wide open: ``leak + (1 - leak) theta^n``."""
    return p.throttle_leak + (1.0 - p.throttle_leak) * throttle**p.throttle_exponent


def charge_shape(p: EngineParams, speed: Any) -> Any:
    """Delivery-ratio shape of the crankcase-scavenged two-stroke, about 1 at its peak.

    A broad scavenging term ``w^2 / (w^2 + w_s^2)`` (poor scavenging at low speed)
    plus the resonance hump of the tuned exhaust, a Lorentzian around ``hump_speed``.
    """
    w2 = speed * speed
    broad = w2 / (w2 + p.scavenging_speed**2)
    x = (speed - p.hump_speed) / p.hump_width
    return (1.0 - p.hump_fraction) * broad + p.hump_fraction / (1.0 + x * x)


def ambient_indicated_torque(p: EngineParams, speed: Any) -> Any:
    """Indicated torque with the manifold at ambient pressure, N m (no throttling), times the power lapse."""
    return p.power_lapse * p.indicated_torque_scale * charge_shape(p, speed)


def loss_torque(p: EngineParams, speed: Any) -> Any:
    """Friction and pumping torque ``tau_L = t0 + c w^2``, N m (fig. 3.19 map tau_L)."""
    return p.friction_torque + p.friction_coefficient * speed * speed


def manifold_pressure_ratio(p: EngineParams, throttle: Any, speed: Any) -> Any:
    """Static manifold-to-ambient pressure ratio of the single map (closed form).

    With the elliptic orifice law ``W_i ~ A(theta) sqrt(1 - pr^2)`` and the
    speed-density port flow ``W_o ~ s(w) w pr`` (``s`` = :func:`charge_shape`), the
    balance ``W_i = W_o`` gives ``pr = a / sqrt(a^2 + (s w)^2)`` with
    ``a = throttle_capacity_speed * area_fraction(theta)``. Near the idle stop the
    torque is then throttle-limited, ``~ a / w``, so idle is self-regulating.
    """
    a = p.throttle_capacity_speed * throttle_area_fraction(p, throttle)
    pumping = charge_shape(p, speed) * speed
    return a / ops.sqrt(a * a + pumping * pumping)


def torque(p: EngineParams, throttle: Any, speed: Any) -> Any:
    """Net shaft torque ``tau_e(theta, w)``, N m (single map of eq. 3.37, fig. 3.21).

    ``tau_e = tau_i(w) pr(theta, w) - tau_L(w)``: ambient indicated torque times the
    static manifold pressure ratio, minus the loss torque. Increases monotonically
    with throttle; for each throttle it has a speed of maximum torque.

    Parameters
    ----------
    throttle : normalised throttle in [0, 1].
    speed : shaft speed, rad/s (>= 0).
    """
    _check_operating_point(throttle, speed)
    pr = manifold_pressure_ratio(p, throttle, speed)
    return ambient_indicated_torque(p, speed) * pr - loss_torque(p, speed)


def shaft_power(p: EngineParams, throttle: Any, speed: Any) -> Any:
    """Shaft power ``tau_e w``, W."""
    return torque(p, throttle, speed) * speed


# --- fuel (sec. 6.2.1, 6.3) ---------------------------------------------------------


def fuel_mass_flow(p: EngineParams, throttle: Any, speed: Any) -> Any:
    """Fuel mass flow, kg/s, by a Willans line in shaft power (sec. 6.2.1, fig. 6.12).

    ``m_f = rho_f V_idle + max(P, 0) / (eta H_l)`` with ``P`` the shaft power,
    ``eta`` the marginal efficiency and ``H_l`` the lower heating value; the max is
    a softplus of width ``fuel_power_smoothing``. Linear in load, as measured.
    """
    power = ops.softplus(shaft_power(p, throttle, speed), 1.0 / p.fuel_power_smoothing)
    return p.fuel_density * p.idle_fuel_flow + power / (p.fuel_efficiency * p.fuel_heating_value)


def willans_efficiency(idle_mass_flow: Any, bsfc_at_power: Any, power: Any, heating_value: Any) -> Any:
    """The Willans slope ``eta`` (``fuel_efficiency``) of the line through ``idle_mass_flow`` kg/s that burns
    ``bsfc_at_power`` kg/J at shaft ``power`` W: :func:`fuel_mass_flow` ``= bsfc P`` (eq. 3.8) solved for ``eta``,
    ``eta = P / (H_l (bsfc P - m_idle))``."""
    return power / (heating_value * (bsfc_at_power * power - idle_mass_flow))


def fuel_volume_flow(p: EngineParams, throttle: Any, speed: Any) -> Any:
    """Fuel volume flow, m^3/s (1 ml/min = 1.667e-8 m^3/s)."""
    return fuel_mass_flow(p, throttle, speed) / p.fuel_density


def bsfc(p: EngineParams, throttle: Any, speed: Any) -> Any:
    """Brake-specific fuel consumption, kg/J (1 g/kWh = 2.778e-10 kg/J), eq. 3.8.

    Meaningful only where the shaft power is positive (infinite or negative else).
    """
    return fuel_mass_flow(p, throttle, speed) / shaft_power(p, throttle, speed)


# --- single-map mean-value model (eq. 3.37-3.39) ------------------------------------


def dead_time(speed: Any) -> Any:
    """Combustion dead time of a two-stroke, s: ``T_d = 60 / n`` with n in rpm (eq. 3.39).

    ``speed`` in rad/s, so ``T_d = 2 pi / w`` (one firing per revolution).
    """
    return TWO_PI / speed


def single_map_rhs(p: EngineParams, x: Any, throttle_cmd: Any, load_torque: Any, coupled_inertia: Any = 0.0) -> Any:
    """State derivative of the single-map MVEM (eq. 3.37-3.39, fig. 3.22).

    State ``x = [w, theta, tau]``: shaft speed (rad/s), actual throttle (servo
    first-order lag) and the developed torque, which follows the map through the
    first-order approximation (eq. 3.38) of the dead time ``T_d = 2 pi / w``::

        J w'     = tau - tau_load
        T_s th'  = theta_cmd - theta
        T_d tau' = tau_e(theta, w) - tau

    ``coupled_inertia`` (kg m^2) is added to the engine's (e.g. the generator rotor).
    The throttle command is not clipped: keep it in [0, 1].
    """
    speed, throttle, developed = x[0], x[1], x[2]
    inertia = p.inertia + coupled_inertia
    return ops.vector(
        [
            (developed - load_torque) / inertia,
            (throttle_cmd - throttle) / p.servo_time_constant,
            (torque(p, throttle, speed) - developed) * speed / TWO_PI,
        ]
    )


# --- full MVEM with intake-manifold pressure (eq. 3.36, fig. 3.19) -----------------


def throttle_mass_flow(p: EngineParams, throttle: Any, manifold_pressure: Any) -> Any:
    """Air flow through the throttle ``W_i(theta, p)``, kg/s (compressible orifice).

    ``W_i = C_d A(theta) p_a / sqrt(R T) Psi(p / p_a)`` with the isentropic flow
    function ``Psi``, choked below the critical ratio (smooth max) and regularised
    near ``p = p_a`` (``orifice_smoothing``); no back-flow above ambient.
    """
    g = p.heat_capacity_ratio
    critical = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
    pr = ops.smooth_max(manifold_pressure / p.ambient_pressure, critical, 200.0)
    arg = ops.hard_max(2.0 * g / (g - 1.0) * (pr ** (2.0 / g) - pr ** ((g + 1.0) / g)), 0.0)
    eps = p.orifice_smoothing
    psi = ops.sqrt(arg + eps) - math.sqrt(eps)
    area = math.pi / 4.0 * p.throttle_bore**2 * throttle_area_fraction(p, throttle)
    rt = p.gas_constant * p.air_temperature
    return p.discharge_coefficient * area * p.ambient_pressure / math.sqrt(rt) * psi


def _torque_per_charge(p: EngineParams) -> float:
    """Indicated torque per kg of air inducted per revolution, N m/kg."""
    return p.fuel_efficiency * p.fuel_heating_value / (p.air_fuel_ratio * TWO_PI)


def volumetric_efficiency(p: EngineParams, speed: Any) -> Any:
    """Delivery ratio ``eta_v(w)`` implied by the single map's indicated torque.

    Chosen so that, at ambient manifold pressure, the MVEM's indicated torque equals
    :func:`ambient_indicated_torque`, lapse included: one speed shape and one altitude
    derating for both models. The lapse and the thinner ambient charge cancel, so that
    ``eta_v`` keeps its sea-level value at altitude (up to the DIN temperature factor).
    """
    ambient_charge = p.displacement * p.ambient_pressure / (p.gas_constant * p.air_temperature)
    return ambient_indicated_torque(p, speed) / (_torque_per_charge(p) * ambient_charge)


def peak_volumetric_efficiency(p: EngineParams) -> float:
    """Largest delivery ratio over 0-20000 rpm (plausibility check of the parameters)."""
    speeds = np.linspace(0.0, 20000.0 * math.pi / 30.0, 401)
    return float(np.max(volumetric_efficiency(p, speeds)))


def cylinder_charge(p: EngineParams, manifold_pressure: Any, speed: Any) -> Any:
    """Air mass inducted per revolution ``eta_v V_d p / (R T)``, kg (two-stroke)."""
    density = manifold_pressure / (p.gas_constant * p.air_temperature)
    return volumetric_efficiency(p, speed) * p.displacement * density


def port_mass_flow(p: EngineParams, manifold_pressure: Any, speed: Any) -> Any:
    """Air flow into the engine ``W_o(p, w)``, kg/s: speed-density, one intake per rev."""
    return cylinder_charge(p, manifold_pressure, speed) * speed / TWO_PI


def mvem_torque(p: EngineParams, manifold_pressure: Any, speed: Any) -> Any:
    """Net torque of the full MVEM, N m: indicated torque from the air flow minus losses.

    ``tau_ind = eta H_l (W_o / AFR) / w`` (fuel power to indicated work), written with
    the charge per revolution so that it stays finite at ``w = 0``.
    """
    indicated = _torque_per_charge(p) * cylinder_charge(p, manifold_pressure, speed)
    return indicated - loss_torque(p, speed)


def mvem_rhs(p: EngineParams, x: Any, throttle_cmd: Any, load_torque: Any, coupled_inertia: Any = 0.0) -> Any:
    """State derivative of the full MVEM (eq. 3.36, fig. 3.19).

    State ``x = [w, p, theta]``: shaft speed (rad/s), manifold pressure (Pa) and
    actual throttle::

        J w'    = tau(p, w) - tau_load
        p'      = R T / V (W_i(theta, p) - W_o(p, w))      (eq. 3.36)
        T_s th' = theta_cmd - theta

    The combustion dead time is left out here (add it as in :func:`single_map_rhs`
    when the loop bandwidth approaches ``1 / T_d``).
    """
    speed, pressure, throttle = x[0], x[1], x[2]
    inertia = p.inertia + coupled_inertia
    flow_in = throttle_mass_flow(p, throttle, pressure)
    flow_out = port_mass_flow(p, pressure, speed)
    gain = p.gas_constant * p.air_temperature / p.manifold_volume
    return ops.vector(
        [
            (mvem_torque(p, pressure, speed) - load_torque) / inertia,
            gain * (flow_in - flow_out),
            (throttle_cmd - throttle) / p.servo_time_constant,
        ]
    )


# --- linearisation (fig. 3.23-3.25) -------------------------------------------------


@dataclass(frozen=True)
class EngineLinearisation:
    """Small-signal single-map engine model at an operating point (fig. 3.23-3.25).

    Throttle command to speed::

        w(s) / theta_cmd(s) = K_theta / ((T_s s + 1)(T_d s + 1)(J s - B))

    which for ``B < 0`` is ``speed_gain / ((T_s s + 1)(T_d s + 1)(T_m s + 1))``.
    """

    throttle: float  #: operating throttle, 0-1
    speed: float  #: operating speed, rad/s
    torque: float  #: steady torque = load torque, N m
    torque_gain: float  #: K_theta = d tau / d theta, N m per unit throttle
    speed_feedback: float  #: B = d tau / d w, N m s/rad (negative: self-regulating)
    inertia: float  #: J on the shaft, kg m^2
    dead_time: float  #: T_d = 2 pi / w, s
    servo_time_constant: float  #: T_s, s

    @property
    def mechanical_time_constant(self) -> float:
        """``T_m = J / |B|``, s."""
        return self.inertia / abs(self.speed_feedback)

    @property
    def speed_gain(self) -> float:
        """Static throttle-to-speed gain ``K_theta / |B|``, rad/s per unit throttle."""
        return self.torque_gain / abs(self.speed_feedback)

    @property
    def stable(self) -> bool:
        """True if the speed is self-regulating (``B < 0``)."""
        return self.speed_feedback < 0.0

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """Throttle-command-to-speed transfer function ``(num, den)``, ascending powers of ``s``
        (the convention of ``hybriddesign.control.lti``)."""
        lags = P.polymul([1.0, self.servo_time_constant], [1.0, self.dead_time])
        return np.array([self.torque_gain]), P.polymul(lags, [-self.speed_feedback, self.inertia])


def linearise(p: EngineParams, throttle: float, speed: float, coupled_inertia: float = 0.0) -> EngineLinearisation:
    """Linearise the single torque map at ``(throttle, speed)`` (:func:`ops.jacobians`).

    The same :func:`torque` expression is differentiated by CasADi, so the gains are
    exact. ``speed`` in rad/s; ``coupled_inertia`` as in :func:`single_map_rhs`.
    """
    _check_operating_point(throttle, speed)
    value, (d_theta, d_speed) = ops.jacobians(lambda theta, omega: torque(p, theta, omega), (throttle, speed))
    return EngineLinearisation(
        throttle=float(throttle),
        speed=float(speed),
        torque=float(value[0]),
        torque_gain=float(d_theta[0, 0]),
        speed_feedback=float(d_speed[0, 0]),
        inertia=p.inertia + coupled_inertia,
        dead_time=float(dead_time(speed)),
        servo_time_constant=p.servo_time_constant,
    )
