"""Flight simulation: propulsor drive power and lag, airframe variants, the sec. 5.5 cascade in closed loop."""

import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.control import flight as fc
from hybriddesign.mission import flight as fl
from hybriddesign.models import airframe as af
from hybriddesign.models import ops
from hybriddesign.models import propulsor as pr

HEXA = presets.load("airframe", "hexa-x-17in-10kg")
PROP = presets.load("propulsor", "tmotor-mn4014-400-p17x5.8")
ENGINE = presets.load("engine", "zenoah-g320rc")


def test_drive_power_equals_the_esc_model_at_steady_speed():
    w, v_bus = 600.0, 22.2
    duty = pr.steady_duty(PROP, w, v_bus)
    assert pr.drive_power(PROP, w, pr.torque(PROP, w)) == pytest.approx(pr.electrical_power(PROP, w, duty, v_bus), rel=1e-12)


def test_mechanical_time_constant_is_the_rotor_pole():
    w, v_bus = 600.0, 22.2
    duty = pr.steady_duty(PROP, w, v_bus)
    _, (slope,) = ops.jacobians(lambda s: pr.rotor_rhs(PROP, s, duty, v_bus), [w])
    assert pr.mechanical_time_constant(PROP, w) == pytest.approx(-1.0 / float(slope[0, 0]), rel=1e-6)


@pytest.mark.parametrize("rotors", [4, 8])
def test_rotor_count_variant_keeps_disc_loading_and_spacing(rotors):
    frame = af.with_rotor_count(HEXA, rotors)
    assert af.hover_rotor_speeds(frame)[0] == pytest.approx(af.hover_rotor_speeds(HEXA)[0])
    spacing = lambda f: 2 * f.arm_length * np.sin(np.pi / f.rotor_count)
    assert spacing(frame) == pytest.approx(spacing(HEXA))


def test_rate_and_attitude_designs_reach_the_optimum_ratios():
    cascade = fc.design_cascade(HEXA, 0.06, 0.005)
    assert cascade.rate[0].ratios[:3] == pytest.approx((0.5, 0.5, 0.5), abs=0.02)
    assert cascade.attitude[0].equivalent_time > cascade.rate[0].equivalent_time
    assert cascade.speed[0].equivalent_time > cascade.attitude[0].equivalent_time


def _step(rotors, axis, size=1.0, t_end=12.0, h=0.005):
    v = fl.Vehicle(af.with_rotor_count(HEXA, rotors), PROP, ENGINE)
    plant = fl.closed_loop_plant(v, fc.design_cascade(v.airframe, v.rotor_lag, 0.005))
    n = int(t_end / h)
    reference = np.zeros((10, n))
    reference[fc.REFERENCE.index(axis)] = size
    states, outputs = fl.Flight(plant, h)(fl.hover_state(plant, v), reference, np.zeros((3, n)))
    return v, plant, states, outputs


@pytest.mark.parametrize("rotors", [4, 6, 8])
@pytest.mark.parametrize("axis", ["x", "z"])
def test_position_step_settles(rotors, axis):
    _, plant, states, _ = _step(rotors, axis)
    y = states[plant.index("states", axis)]
    assert abs(y[-1] - 1.0) < 0.01
    assert y.max() < 1.25


def test_hover_holds_and_mass_falls_with_the_fuel_flow():
    v, plant, states, outputs = _step(6, "x", size=0.0, t_end=10.0)
    assert np.max(np.abs(states[plant.index("states", "z")])) < 1e-6
    burned = states[plant.index("states", "mass"), 0] - states[plant.index("states", "mass"), -1]
    assert burned == pytest.approx(np.sum(outputs[plant.outputs.index("fuel_flow")]) * 0.005, rel=1e-3)
    assert burned == pytest.approx(float(v.fuel_flow(outputs[0, -1])) * 10.0, rel=1e-3)
