"""The rigs of the semi-active loops (powertrain.rigs) and the bus-side pieces they run on:
the inverse of the converter diode and limit, the battery-diode onset, the sensor-lag
wrapper, the buck rig's equilibrium, the load-sharing design, the bus-side power balance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.control import damping_optimum as do
from hybriddesign.control import loops
from hybriddesign.models import battery as bat
from hybriddesign.powertrain import rigs
from hybriddesign.powertrain import topologies as T


@pytest.fixture(scope="module")
def bus_side():
    conv, bus = presets.load("dcdc", "ap-d5830a"), presets.load("bus", "thesis-semiactive-24v")
    battery = presets.load("battery", "tattu-6s-10000-25c")
    return conv, bus, battery, T.semi_active_bus(conv, battery, bus, n_converters=3)


@pytest.mark.parametrize("current", [0.05, 0.5, 5.0, 24.0])
def test_converter_reference_inverts_the_diode_and_limit(bus_side, current):
    """The reference the study starts from gives exactly the wanted current into 24 V."""
    conv, bus, battery, topo = bus_side
    ref = rigs.converter_reference(conv, bus, 24.0, current)
    point = topo.steady_state({f"converter_ref_{k}": ref for k in range(1, 4)},
                              {"load_current": 3 * current, "load_conductance": 0.0}, soc=0.5,
                              guess={**{f"v_converter_{k}": ref for k in range(1, 4)}, "v_dc": 24.0})
    assert point.outputs["bus_voltage"] == pytest.approx(24.0, abs=1e-9)
    assert point.outputs["converter_current_1"] == pytest.approx(current, rel=1e-9)


def test_onset_soc_puts_the_battery_diode_threshold_at_the_given_voltage(bus_side):
    conv, bus, battery, _ = bus_side
    soc = rigs.onset_soc(battery, bus, 23.3)
    assert float(bat.ocv(battery, soc)) - bus.diode_forward_voltage == pytest.approx(23.3, abs=1e-9)
    with pytest.raises(ValueError, match="battery_onset_v = 30"):
        rigs.onset_soc(battery, bus, 30.0)


def test_semi_active_bus_power_balance_and_source(bus_side):
    """The stiff source's power closes the balance at a transient state (round-off)."""
    conv, bus, battery, topo = bus_side
    states = {"v_converter_1": 24.6, "v_converter_2": 24.9, "v_converter_3": 23.0, "v_dc": 23.9, "soc": 0.7,
              "v1": 0.02}
    inputs = {"converter_ref_1": 25.0, "converter_ref_2": 24.0, "converter_ref_3": 24.5}
    load = {"load_current": 30.0, "load_conductance": 0.1}
    residual, scale = topo.balance(states, inputs, load)
    assert abs(residual) < 1e-9 * scale
    assert "input_source" in topo.sources
    flows = topo.flow_values(states, inputs, load)
    p = topo.plant
    args = (p.pack("states", states), p.pack("inputs", inputs), p.p0, p.pack("disturbances", load))
    y = dict(zip(p.outputs, np.asarray(p.output(*args)).ravel()))
    assert flows["input_source"] == pytest.approx(48.0 * y["converter_input_current"], rel=1e-12)


def test_sensor_lag_wrapper_is_a_first_order_lag(bus_side):
    """``with_sensor_lags`` adds ``dy_m/dt = (y - y_m) / T`` and leaves the plant's rows alone."""
    _, _, _, topo = bus_side
    plant = rigs.with_sensor_lags(topo.plant, {"bus_voltage": 1e-3})
    assert plant.states[-1] == "bus_voltage_measured" and plant.outputs[-1] == "bus_voltage_measured"
    x = np.r_[24.5, 24.4, 24.3, 23.9, 0.7, 0.0, 23.0]
    u, d = np.full(3, 24.4), np.array([10.0, 0.0, 0.0])
    f, f0 = np.asarray(plant.rhs(x, u, plant.p0, d)).ravel(), np.asarray(topo.plant.rhs(x[:-1], u, topo.plant.p0, d)).ravel()
    np.testing.assert_allclose(f[:-1], f0, rtol=1e-15)
    assert f[-1] == pytest.approx((23.9 - 23.0) / 1e-3)


def test_load_sharing_design_uses_the_whole_branch_resistance():
    conv, bus = presets.load("dcdc", "ap-d5830a"), presets.load("bus", "thesis-semiactive-24v")
    rig = presets.load("load_sharing", "thesis-fig-5-10")
    design = loops.load_sharing_design(conv, bus, rig, 4, (0.5, 0.5))
    t_sigma = rig.sensor_lag + rig.sample_time / 2 + (conv.output_resistance + bus.diode_resistance) * \
        bus.total_capacitance / 4
    t_eu = conv.time_constant
    assert design.equivalent_time == pytest.approx(t_eu * t_sigma / ((t_eu + t_sigma) * 0.25), rel=1e-12)  # eq. 5.19
    assert design.gain == pytest.approx((t_eu + t_sigma) / (0.5 * design.equivalent_time) - 1, rel=1e-12)  # eq. 5.20
    assert isinstance(design, do.Design) and math.isfinite(design.integral_time)


def test_buck_rig_rests_at_the_steady_duty():
    """At ``buck_duty`` the rig's stage, PWM lag and sensors are all at rest (table 3.4)."""
    conv, rig = presets.load("dcdc", "ap-d5830a"), presets.load("buck_cascade", "thesis-fig-5-9")
    plant = rigs.buck_rig_plant(conv, rig)
    duty = rigs.buck_duty(conv, rig, 24.0, 20.0)
    x = plant.pack("states", {"inductor_current": 20.0, "output_voltage": 24.0, "duty_applied": duty,
                              "inductor_current_measured": 20.0, "output_voltage_measured": 24.0})
    u = plant.pack("inputs", {"duty": duty, "current_reference": 20.0})
    f = np.asarray(plant.rhs(x, u, plant.p0, plant.pack("disturbances", {"load_current": 20.0}))).ravel()
    np.testing.assert_allclose(f, 0.0, atol=1e-9)


def test_rig_checks_and_scaled_lags():
    rig = presets.load("load_sharing", "thesis-fig-5-10")
    with pytest.raises(ValueError, match="reference_min_v = 26 must be below reference_max_v = 26"):
        rig.replace(reference_min=26.0)
    buck = presets.load("buck_cascade", "thesis-fig-5-9")
    slow = buck.scaled_lags(2.0)
    assert (slow.pwm_lag, slow.sample_time, slow.input_voltage) == (2 * buck.pwm_lag, 2 * buck.sample_time,
                                                                  buck.input_voltage)
