"""Power-train topologies: steady states against circuit algebra, linearisation, bad input."""

import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.models import battery as bat
from hybriddesign.models import rectifier
from hybriddesign.powertrain import topologies as T

LOAD_10A = {"load_current": 10.0, "load_conductance": 0.0}


@pytest.fixture(scope="module")
def parts():
    load = presets.load
    return {
        "engine": load("engine", "zenoah-g320rc"),
        "generator": load("generator", "maytech-mto6374-170"),
        "rectifier": load("rectifier", "three-phase-schottky-bridge"),
        "battery12": load("battery", "lipo-12s-10000-25c"),
        "battery6": load("battery", "tattu-6s-10000-25c"),
        "bus48": load("bus", "thesis-passive-48v"),
        "bus24": load("bus", "thesis-semiactive-24v"),
        "converter": load("dcdc", "ap-d5830a"),
    }


def _passive(p, **kw):
    return T.passive(p["engine"], p["generator"], p["rectifier"], p["battery12"], p["bus48"], **kw)


def _semi(p, converter=None, **kw):
    return T.semi_active(p["engine"], p["generator"], p["rectifier"], converter or p["converter"],
                         p["battery6"], p["bus48"], p["bus24"], **kw)


def _refs(volts, n=4):
    return {f"converter_ref_{k}": volts for k in range(1, n + 1)}


@pytest.fixture(scope="module")
def passive_48v(parts):
    topo = _passive(parts)
    point = topo.steady_state({"throttle_cmd": 0.3}, LOAD_10A, targets={"bus_voltage": 48.0},
                              solve_for=["throttle_cmd"])
    return topo, point


def test_battery_only_steady_bus_voltage_is_the_rint_voltage(parts):
    # in steady discharge the Thevenin pack equals the Rint model (eq. 3.86 vs 3.88)
    topo = T.battery_only(parts["battery12"], parts["bus48"])
    for soc, load in ((0.9, {"load_current": 20.0, "load_conductance": 0.0}),
                      (0.3, {"load_current": 0.0, "load_conductance": 1 / 4.0})):
        point = topo.steady_state({}, load, soc=soc)
        v = point.outputs["bus_voltage"]
        i = load["load_current"] + load["load_conductance"] * v
        assert point.outputs["battery_current"] == pytest.approx(i, rel=1e-9)
        assert v == pytest.approx(float(bat.rint_voltage(parts["battery12"], soc, i)), rel=1e-9)


def test_passive_throttle_for_48v_at_10a(passive_48v):
    _, point = passive_48v
    assert 0.0 <= point.inputs["throttle_cmd"] <= 1.0
    assert 8000.0 <= point.outputs["speed_rpm"] <= 14000.0
    # the 12S pack (46.1 V open-circuit at SoC 0.5) is blocked by its diode at 48 V
    assert point.outputs["battery_current"] < 1e-9
    assert point.outputs["generator_current"] == pytest.approx(10.0, rel=1e-9)
    assert point.outputs["throttle"] == pytest.approx(point.inputs["throttle_cmd"], rel=1e-12)


def test_passive_mvem_holds_the_same_point(parts, passive_48v):
    # same shaft load: same speed (the bus fixes the generator EMF), throttle differs by the model
    topo = _passive(parts, engine_model="mvem")
    point = topo.steady_state({"throttle_cmd": 0.3}, LOAD_10A, targets={"bus_voltage": 48.0},
                              solve_for=["throttle_cmd"])
    assert point.outputs["speed_rpm"] == pytest.approx(passive_48v[1].outputs["speed_rpm"], rel=1e-9)
    assert 0.0 <= point.inputs["throttle_cmd"] <= 1.0
    assert 0.0 < point.states["manifold_pressure"] < parts["engine"].ambient_pressure


def test_passive_battery_shares_an_overload_at_full_throttle(parts):
    # sec. 6.2: at the 1 ohm load the generator saturates and the battery diode conducts
    topo = _passive(parts)
    point = topo.steady_state({"throttle_cmd": 1.0}, {"load_current": 0.0, "load_conductance": 1.0},
                              guess={"speed": 1000.0, "generator_current": 35.0, "v_bus": 46.0})
    assert point.outputs["battery_current"] > 1.0
    assert point.outputs["bus_voltage"] < float(bat.ocv(parts["battery12"], 0.5)) - parts["bus48"].diode_forward_voltage
    i_load = point.outputs["bus_voltage"] * 1.0
    assert point.outputs["generator_current"] + point.outputs["battery_current"] == pytest.approx(i_load, rel=1e-9)


def test_semi_active_bus_voltage_is_reference_minus_droop_and_diode(parts):
    topo = _semi(parts)
    point = topo.steady_state({"throttle_cmd": 0.3, **_refs(24.0)}, LOAD_10A,
                              targets={"input_voltage": 48.0}, solve_for=["throttle_cmd"])
    conv, bus = parts["converter"], parts["bus24"]
    i_k = 10.0 / 4
    for k in range(1, 5):
        assert point.outputs[f"converter_current_{k}"] == pytest.approx(i_k, rel=1e-9)
    expected = 24.0 - conv.output_resistance * i_k - bus.diode_forward_voltage - bus.diode_resistance * i_k
    assert point.outputs["bus_voltage"] == pytest.approx(expected, abs=1e-6)
    assert 0.0 <= point.inputs["throttle_cmd"] <= 1.0
    # input power = output power / efficiency, carried by the generator
    p_out = 10.0 * (point.outputs["bus_voltage"] + bus.diode_forward_voltage + bus.diode_resistance * i_k)
    assert 48.0 * point.outputs["generator_current"] == pytest.approx(p_out / conv.efficiency, rel=1e-9)


def test_semi_active_current_limit_hands_the_rest_to_the_battery(parts):
    # sec. 5.1: i_L = N I_max + i_b and v_dc = E_b - (i_L - N I_max) R_b - v_F
    conv = presets.load("dcdc", "ap-d5830a", overrides={"current_limit_a": 10.0})
    topo = _semi(parts, converter=conv)
    point = topo.steady_state({"throttle_cmd": 0.3, **_refs(24.0)}, {"load_current": 60.0, "load_conductance": 0.0},
                              targets={"input_voltage": 48.0}, solve_for=["throttle_cmd"])
    b, bus = parts["battery6"], parts["bus24"]
    assert point.outputs["battery_current"] == pytest.approx(20.0, abs=1e-6)
    r_b = float(bat.resistance(b, 0.5)) + bus.diode_resistance
    expected = float(bat.ocv(b, 0.5)) - 20.0 * r_b - bus.diode_forward_voltage
    assert point.outputs["bus_voltage"] == pytest.approx(expected, abs=1e-6)


def test_linearisation_shapes_and_finite_differences(parts, passive_48v):
    topo, point = passive_48v
    lin = topo.linearise(point)
    p = topo.plant
    nx, nu, nd, ny = len(p.states), len(p.inputs), len(p.disturbances), len(p.outputs)
    assert (lin.A.shape, lin.B.shape, lin.C.shape, lin.D.shape) == ((nx, nx), (nx, nu), (ny, nx), (ny, nu))
    assert lin.E.shape == (nx, nd)
    x0, u0, d0 = (p.pack(k, getattr(point, k)) for k in ("states", "inputs", "disturbances"))
    scale = np.maximum(np.abs(x0), 1.0)
    for j in range(nx):
        h = 1e-6 * scale[j]
        dx = np.zeros(nx)
        dx[j] = h
        fd = (np.asarray(p.rhs(x0 + dx, u0, p.p0, d0)) - np.asarray(p.rhs(x0 - dx, u0, p.p0, d0))).ravel() / (2 * h)
        np.testing.assert_allclose(lin.A[:, j], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(lin.A)))
    du = 1e-6
    fd_b = (np.asarray(p.rhs(x0, u0 + du, p.p0, d0)) - np.asarray(p.rhs(x0, u0 - du, p.p0, d0))).ravel() / (2 * du)
    np.testing.assert_allclose(lin.B[:, 0], fd_b, rtol=1e-6)
    # the equilibrium is stable apart from the frozen SoC (zero eigenvalue)
    eig = np.linalg.eigvals(lin.A)
    assert np.sum(np.abs(eig) < 1e-9) == 1 and np.all(eig.real < 1e-9)


def test_semi_active_linearisation_shapes(parts):
    topo = _semi(parts, n_converters=2)
    point = topo.steady_state({"throttle_cmd": 0.3, **_refs(24.0, 2)}, LOAD_10A,
                              targets={"input_voltage": 48.0}, solve_for=["throttle_cmd"])
    lin = topo.linearise(point)
    assert lin.B.shape == (len(topo.plant.states), 3)
    assert topo.plant.inputs == ("throttle_cmd", "converter_ref_1", "converter_ref_2")
    # a converter reference moves only that converter's voltage state, with gain 1/T_eu
    row = topo.plant.index("states", "v_converter_2")
    assert lin.B[row, 2] == pytest.approx(1.0 / parts["converter"].time_constant)
    assert np.count_nonzero(lin.B[:, 2]) == 1


def test_wrong_or_missing_components_name_the_argument(parts):
    expected = r"semi_active: argument 'converter' must be dcdc parameters \(ConverterParams\), got NoneType"
    with pytest.raises(TypeError, match=expected):
        T.semi_active(parts["engine"], parts["generator"], parts["rectifier"], None,
                      parts["battery6"], parts["bus48"], parts["bus24"])
    with pytest.raises(TypeError, match=r"passive: argument 'battery' must be battery parameters .*got bus"):
        T.passive(parts["engine"], parts["generator"], parts["rectifier"], parts["bus48"], parts["bus48"])
    with pytest.raises(TypeError, match=r"battery_only: argument 'bus' must be bus parameters"):
        T.battery_only(parts["battery12"], parts["battery12"])
    with pytest.raises(ValueError, match=r"engine_model = 'full': expected one of single_map, mvem"):
        _passive(parts, engine_model="full")
    with pytest.raises(ValueError, match=r"n_converters = 0: expected an integer >= 1"):
        _semi(parts, n_converters=0)
    with pytest.raises(ValueError, match=r"battery soc = 1.2"):
        T.battery_only(parts["battery12"], parts["bus48"]).steady_state({}, LOAD_10A, soc=1.2)


def test_load_beyond_the_engine_raises_with_solver_status(passive_48v):
    # 50 V on 1 ohm is 2500 W: above the engine's ~2000 W, and the battery is blocked at 50 V
    topo, point = passive_48v
    with pytest.raises(RuntimeError, match=r"steady state not found \(rootfinder status: .*residual"):
        topo.steady_state({"throttle_cmd": 0.5}, {"load_current": 0.0, "load_conductance": 1.0},
                          targets={"bus_voltage": 50.0}, solve_for=["throttle_cmd"], guess=point.states)


def test_blocked_bridge_at_idle_leaks_only_through_its_off_resistance(parts):
    # near the idle stop the generator EMF (~20 V) is far below the battery-held bus
    topo = _passive(parts)
    point = topo.steady_state({"throttle_cmd": 0.02}, LOAD_10A,
                              guess={"speed": 450.0, "generator_current": 0.0, "v_bus": 45.0, "torque_lag": 0.05})
    src = rectifier.generator_rectifier_dc(parts["generator"], parts["rectifier"], point.states["speed"], 0.0)
    # deep in reverse the rounded corner of width 1 mA offsets the blocking drop by R_off w / 2
    leak = (src["emf"] - point.outputs["bus_voltage"] - 1000.0 * 0.5e-3) / (1000.0 + src["resistance"])
    assert -0.05 < leak < 0.0
    assert point.outputs["generator_current"] == pytest.approx(leak, rel=1e-3)
    assert point.outputs["battery_current"] == pytest.approx(10.0 - leak, rel=1e-9)


def test_constant_power_load_draws_p_over_v_and_other_loads_default_to_zero(parts):
    topo = T.battery_only(parts["battery12"], parts["bus48"])
    point = topo.steady_state({}, {"load_power": 1500.0}, soc=0.8)
    assert point.disturbances == {"load_current": 0.0, "load_conductance": 0.0, "load_power": 1500.0}
    v, i = point.outputs["bus_voltage"], point.outputs["battery_current"]
    assert v * i == pytest.approx(1500.0, rel=1e-9)
    with pytest.raises(KeyError, match="unknown \\['load_powr'\\]"):
        topo.steady_state({}, {"load_powr": 1500.0}, soc=0.8)
