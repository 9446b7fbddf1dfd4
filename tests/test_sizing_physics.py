"""The one mass closure and the one propulsor-power interface of models/vehicle.py."""

import casadi as ca
import numpy as np
import pytest

from hybriddesign.models import vehicle
from hybriddesign.models.propulsor import air_density, momentum_hover_power


def test_mass_closure_on_floats_arrays_and_symbols():
    parts = {"propulsors": 5.5, "avionics": 0.3, "payload": np.array([0.0, 2.0])}
    m, breakdown = vehicle.mass_closure(parts, 1.0, 0.15)
    assert list(breakdown) == ["frame", "propulsors", "avionics", "payload"]
    assert np.allclose(m, (1.0 + 5.8 + parts["payload"]) / 0.85, rtol=1e-15)
    assert np.allclose(sum(breakdown.values()), m, rtol=1e-14)  # eq. 3.3 closes
    payload = ca.SX.sym("payload")
    m_sym, _ = vehicle.mass_closure({**parts, "payload": payload}, 1.0, 0.15)
    assert float(ca.Function("m", [payload], [m_sym])(2.0)) == pytest.approx(m[1], rel=1e-15)
    declared, checked = vehicle.mass_closure(parts, 1.0, 0.15, take_off=20.0)
    assert declared == 20.0 and checked["frame"] == pytest.approx(1.0 + 0.15 * 20.0)


def test_propulsor_power_curve_at_altitude_agrees_with_momentum_theory():
    """A sea-level curve from momentum theory, scaled at fixed rpm to 3000 m, is momentum
    theory at the thinner air: the two branches of propulsor_power are one physics."""
    d, fm, eta = 0.7747, 0.7, 0.85
    thrusts = (60.0, 110.0, 180.0)
    powers = tuple(momentum_hover_power(np.array(thrusts), d, air_density(0.0), fm) / eta)
    rho = air_density(3000.0)
    thrust = np.linspace(20.0, 250.0, 40)
    from_curve = vehicle.propulsor_power(thrust, rho, (thrusts, powers))
    from_momentum = vehicle.propulsor_power(thrust, rho, diameter=d, figure_of_merit=fm, drive_efficiency=eta)
    assert np.allclose(from_curve, from_momentum, rtol=1e-12)
    default = vehicle.propulsor_power(100.0, rho, diameter=d)
    assert default == pytest.approx(momentum_hover_power(100.0, d, rho, vehicle.FIGURE_OF_MERIT) / vehicle.DRIVE_EFFICIENCY)
