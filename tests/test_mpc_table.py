"""The quasi-static table's share 0 (the battery diode's onset) and its check of each steady state it takes."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybriddesign import presets
from hybriddesign.control.mpc import units
from hybriddesign.control.mpc.ltv import Tracking
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel, missed, steady_point, steady_table
from hybriddesign.models import battery as bat
from hybriddesign.powertrain import topologies as T

HARDWARE = {r: presets.load(r, p) for r, p in (("engine", "zenoah-g320rc"), ("generator", "maytech-mto6374-170"),
                                               ("rectifier", "three-phase-schottky-bridge"),
                                               ("battery", "lipo-12s-10000-25c"), ("bus", "thesis-passive-48v"))}


@pytest.fixture(scope="module")
def unit():
    return units.passive(T.passive(*HARDWARE.values()), HARDWARE)


@pytest.fixture(scope="module")
def model(unit):
    grid = Grid(np.linspace(0.0, 0.9, 6), np.linspace(300.0, 2700.0, 5), np.linspace(0.1, 1.0, 4))
    return QuasiStaticModel.build(unit, HARDWARE, grid, 1.0, jit=False)


@settings(max_examples=15, deadline=None)
@given(load=st.floats(300.0, 1500.0), soc=st.floats(0.1, 1.0))
def test_the_share_0_setpoint_leaves_the_battery_below_the_conducting_share(unit, model, load, soc):
    """Between the table's points too: at the bus voltage written for share 0 the engine carries the load, the
    battery no more than the share below which ``Tracking`` takes its diode as blocking."""
    v = model.setpoint("bus_reference", 0.0, load, soc)
    point = unit.topology.steady_state({"throttle_cmd": 0.4}, {"load_power": load}, soc=soc,
                                       targets={"bus_voltage": v}, solve_for=["throttle_cmd"],
                                       guess=unit.start(0.0, load, soc))
    share = point.outputs["battery_current"] / model.current(1.0, load)
    assert 0.0 <= share < Tracking(model, "bus_reference", 0.1).conducting


def test_a_point_off_its_target_or_its_inputs_range_is_missed(unit):
    current = 0.3 * 1200.0 / unit.nominal_voltage
    point = steady_point(unit, current, 1200.0, 0.7, None)
    assert missed(unit, point, current) == ""
    assert "battery_current" in missed(unit, {**point, "battery_current": current + 1e-3}, current)
    assert "throttle_cmd = 1.2 outside 0..1" in missed(unit, {**point, "throttle_cmd": 1.2}, current)


def test_the_table_takes_no_steady_state_beyond_full_throttle_and_finds_share_0_just_above_the_onset(unit):
    # at 2100 W and SoC 0.4 the share-0.2 search lands at throttle 1.49 (the engine map extrapolated)
    grid = Grid(np.array([0.0, 0.1, 0.2, 0.3]), np.linspace(1200.0, 2100.0, 4), np.array([0.1, 0.4, 0.7, 1.0]))
    table = steady_table(unit, HARDWARE, grid)
    throttle = table["throttle_cmd"][np.isfinite(table["throttle_cmd"])]
    assert throttle.size > 20 and np.all((0.0 <= throttle) & (throttle <= 1.0))
    assert np.isnan(table["throttle_cmd"][2, -1, 1])
    battery, bus = HARDWARE["battery"], HARDWARE["bus"]
    onset = np.array([float(bat.ocv(battery, s)) for s in grid.soc]) - bus.diode_forward_voltage  # emf - V_f
    found = np.isfinite(table["bus_voltage"][0])
    assert found[0].all()  # 1200 W: the engine carries it alone
    above = (table["bus_voltage"][0] - onset)[found]  # the smoothed diode's corner: 5-17 mV at 0.1 % of the load
    assert np.all((0.004 < above) & (above < 0.02)), above
