"""Steady states that must be physical: constant-power loads, bounds, the full-throttle branch."""

import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.powertrain import plant as plant_mod
from hybriddesign.powertrain import topologies as T

load = presets.load


def _refs(volts, n=4):
    return {f"converter_ref_{k}": volts for k in range(1, n + 1)}


@pytest.fixture(scope="module")
def bus_side():
    return T.semi_active_bus(load("dcdc", "ap-d5830a"), load("battery", "tattu-6s-10000-25c"),
                             load("bus", "thesis-semiactive-24v"))


@pytest.fixture(scope="module")
def semi():
    return T.semi_active(load("engine", "zenoah-g320rc"), load("generator", "maytech-mto6374-170"),
                         load("rectifier", "three-phase-schottky-bridge"), load("dcdc", "ap-d5830a"),
                         load("battery", "tattu-6s-10000-25c"), load("bus", "thesis-passive-48v"),
                         load("bus", "thesis-semiactive-24v"))


@pytest.mark.parametrize("power", [200.0, 3000.0])
def test_constant_power_on_the_converter_bus_is_drawn_at_a_physical_voltage(bus_side, power):
    # from the default guess Newton used to run v_dc away to ~1e15 V (P / v -> 0) and report success;
    # at 3000 W the 4 x 25 A converters are at their limit and the battery carries the rest
    point = bus_side.steady_state(_refs(25.0), {"load_power": power})
    v, out = point.outputs["bus_voltage"], point.outputs
    assert 20.0 < v < 25.0
    assert v * out["load_current"] == pytest.approx(power, rel=1e-9)
    sources = out["battery_current"] + sum(out[f"converter_current_{k}"] for k in range(1, 5))
    assert sources == pytest.approx(out["load_current"], rel=1e-9)
    assert (out["battery_current"] > 10.0) == (power > 2500.0)
    current = bus_side.steady_state(_refs(25.0), {"load_current": power / v})
    assert current.outputs["bus_voltage"] == pytest.approx(v, rel=1e-9)


def test_semi_active_constant_power_with_the_throttle_holding_48v_in(semi):
    # from the default guess the root at v_dc ~ 7e15 V was reported; now it is refused (no fallback
    # with a solved input), and the point is reached from a physical guess
    inputs, kw = {"throttle_cmd": 0.3, **_refs(25.0)}, dict(targets={"input_voltage": 48.0}, solve_for=["throttle_cmd"])
    with pytest.raises(RuntimeError, match=r"^semi_active_4_single_map at load_power = 1500: .*non-physical point: "
                                           r"bus_voltage = .*e\+15 outside"):
        semi.steady_state(inputs, {"load_power": 1500.0}, **kw)
    near = semi.steady_state(inputs, {"load_current": 60.0}, **kw)
    point = semi.steady_state(inputs, {"load_power": 1500.0}, guess=near.states, **kw)
    v = point.outputs["bus_voltage"]
    assert 20.0 < v < 25.0
    assert v * point.outputs["load_current"] == pytest.approx(1500.0, rel=1e-9)
    assert point.outputs["input_voltage"] == pytest.approx(48.0, abs=1e-9)
    assert 0.0 < point.inputs["throttle_cmd"] < 1.0


def test_a_non_physical_root_raises_naming_the_plant_the_load_and_the_status(bus_side):
    p = bus_side.plant
    with pytest.raises(RuntimeError, match=r"^semi_active_bus_4 at load_power = 200: steady state not found "
                                           r"\(rootfinder status: success at a non-physical point: "
                                           r"bus_voltage = .* outside 0\.\.1000, residual .*\)$"):
        plant_mod.steady_state(p, _refs(25.0), {"load_power": 200.0}, bus_side.guess, fixed={"soc": 0.5},
                               bounds={"bus_voltage": (0.0, 1000.0)})


def test_full_throttle_branch_is_followed_up_to_its_fold(semi):
    # 60 -> 73.5 A at full throttle: each point from the last; the unscaled rootfinder stalled
    # on round-off (residual ~1e-10 V/s) part-way. The branch is the stable one.
    inputs = {"throttle_cmd": 1.0, **_refs(25.0)}
    point = semi.steady_state(inputs, {"load_current": 60.0})
    speeds = []
    for current in np.arange(60.5, 73.51, 0.5):
        point = semi.steady_state(inputs, {"load_current": current}, guess=point.states)
        speeds.append(point.outputs["speed_rpm"])
    assert np.all(np.diff(speeds) < 0)
    rates = np.linalg.eigvals(semi.linearise(point).A).real
    assert np.sort(rates)[-2] < 0.0  # one zero eigenvalue: the held SoC's drift


def test_a_guess_outside_newtons_basin_settles_to_the_stable_point(semi):
    # throttle 0.3 at 10 A: from the default guess (9500 rpm) Newton left the models' domain;
    # the plant run from the guess settles near 13 000 rpm, where Newton converges
    inputs, load10 = {"throttle_cmd": 0.3, **_refs(25.0)}, {"load_current": 10.0}
    point = semi.steady_state(inputs, load10)
    assert 12000.0 < point.outputs["speed_rpm"] < 14000.0
    assert np.sort(np.linalg.eigvals(semi.linearise(point).A).real)[-2] < 0.0
    residual, scale = semi.balance(point.states, point.inputs, point.disturbances)
    assert abs(residual) < 1e-9 * scale
