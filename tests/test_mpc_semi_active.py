"""The semi-active unit's quasi-static table (a shared converter reference) and its energy managers."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybriddesign import presets
from hybriddesign.control.mpc import units
from hybriddesign.control.mpc.model import FIELDS, Grid, QuasiStaticModel, fill, steady_point, steady_table
from hybriddesign.powertrain import rigs, topologies
from hybriddesign.studies.kinds import flown, mpc_semi_active as kind

HARDWARE = {r: presets.load(*p.split("/")) for r, p in kind.HARDWARE.items()}
TINY = Grid(np.linspace(0.1, 0.7, 4), np.linspace(600.0, 1800.0, 4), np.linspace(0.3, 0.9, 4))


@pytest.fixture(scope="module")
def topo():
    return topologies.semi_active(*(HARDWARE[r] for r in ("engine", "generator", "rectifier", "converter", "battery",
                                                           "bus_in", "bus_dc")), n_converters=kind.CONVERTERS)


@pytest.fixture(scope="module")
def unit(topo):
    return units.semi_active(topo, HARDWARE, kind.CONVERTERS, 48.0, 24.0)


@settings(max_examples=10, deadline=None)
@given(ref=st.floats(22.0, 26.0), throttle=st.floats(0.1, 0.9))
def test_the_shared_reference_is_the_plant_with_every_converter_at_it(topo, ref, throttle):
    reduced = rigs.shared_reference(topo)
    assert reduced.plant.inputs == ("throttle_cmd", "converter_ref")
    x = topo.plant.pack("states", {**topo.guess, "soc": 0.6})
    d = topo.plant.pack("disturbances", {"load_power": 900.0})
    full = topo.plant.pack("inputs", {"throttle_cmd": throttle,
                                      **{f"converter_ref_{k}": ref for k in range(1, kind.CONVERTERS + 1)}})
    for f, g in ((topo.plant.rhs, reduced.plant.rhs), (topo.plant.output, reduced.plant.output),
                 (topo.flows, reduced.flows)):
        np.testing.assert_array_equal(np.asarray(f(x, full, topo.plant.p0, d)),
                                      np.asarray(g(x, [throttle, ref], topo.plant.p0, d)))
    with pytest.raises(ValueError, match="no input named converter_ref"):
        rigs.shared_reference(reduced, prefix="converter_ref_")


def test_a_steady_state_holds_its_share_with_the_rectifier_side_at_its_reference(unit):
    power, share, soc = 1200.0, 0.3, 0.7
    point = steady_point(unit, share * power / unit.nominal_voltage, power, soc, None)
    assert point["battery_current"] == pytest.approx(share * power / 24.0, abs=1e-6)
    assert point["input_voltage"] == pytest.approx(48.0, abs=1e-6)
    converters = [point[f"converter_current_{k}"] for k in range(1, kind.CONVERTERS + 1)]
    assert np.ptp(converters) < 1e-9 and 0 < converters[0] < HARDWARE["converter"].current_limit
    assert 0 < point["throttle_cmd"] < 1 and 21.0 < point["bus_voltage"] < point["converter_ref"]


def test_a_start_beyond_full_throttle_is_named(topo):
    # with the rectifier side at 48 V the engine reaches full throttle near 1.62 kW (measured: 0.92 at 1.60 kW)
    refs = {f"converter_ref_{k}": rigs.converter_reference(HARDWARE["converter"], HARDWARE["bus_dc"], 24.0, 1650.0 / 96)
            for k in range(1, kind.CONVERTERS + 1)}
    with pytest.raises(RuntimeError, match=r"load_power = 1650 W needs throttle_cmd = 1\.2"):
        units.held(topo, refs, 1650.0, 0.8, 48.0, 24.0)


def test_the_tiny_table_is_found_and_a_higher_share_burns_less_and_sags_the_bus(unit):
    table = steady_table(unit, HARDWARE, TINY)
    found = np.isfinite(table["bus_voltage"])
    assert found[1:].all() and found.mean() > 0.9  # the lowest share at the top load may need a guess closer by
    for f in (*FIELDS, "throttle_cmd"):
        assert np.array_equal(np.isfinite(table[f]), found), f
    both = found[1:] & found[:-1]
    assert np.all(np.diff(table["fuel_mass_flow"], axis=0)[both] < 0)
    assert np.all(np.diff(table["bus_voltage"], axis=0)[both] < 0)
    filled = {f: fill(v, TINY.share) for f, v in table.items()}
    model = QuasiStaticModel.from_table(TINY, filled, 1.0, HARDWARE["battery"], unit.nominal_voltage, jit=False)
    assert model.fit_error["bus_voltage"] < 0.2 and model.setpoint("sharing_reference", 0.3, 1200.0, 0.7) < 24.0


def test_a_share_grid_the_unit_cannot_hold_is_named(unit):
    # above the load's whole current the converters would have to sink the battery's surplus (their diodes block)
    grid = Grid(np.linspace(1.2, 1.5, 4), np.linspace(600.0, 1800.0, 4), np.linspace(0.3, 0.9, 4))
    with pytest.raises(ValueError, match=r"share grid \[1.2, 1.3, 1.4, 1.5\]"):
        QuasiStaticModel.build(unit, HARDWARE, grid, 1.0, jit=False)


def test_the_study_flies_all_five_controllers_on_a_tiny_table():
    from hybriddesign.studies.registry import RunContext, Study

    # the dash takes off at 2.4 kW from the default 24 V start (test_the_take_off_step_is_solved_again_...)
    opt = kind.Options(flown="dash", flown_duration_s=1.0, duration_s=3.0, reference_v=23.0,
                       horizon=5, share_points=4, load_points=4, soc_points=4, dp_soc_points=11, jit=False)
    result = kind.mpc_semi_active(Study("t", "mpc_semi_active", opt, HARDWARE), RunContext())
    m, table = result.metrics, result.tables["comparison"].set_index("controller")
    for c in kind.CONTROLLERS:
        assert m[f"flown_dash_{c}_completed"] == 1.0 and m[f"flown_dash_{c}_fuel_g"] > 0, table.loc[c, "event"]
        for k in kind.KEYS:
            assert np.isfinite(m[f"flown_dash_{c}_{k}"]), (c, k)
    assert m["flown_dash_rules_final_soc"] < 0.8  # the follower hands the battery its share from the start
    assert m["model_fit_error_bus_voltage"] < 0.5 and m["model_build_s"] > 0 and m["dp_grid_error_g"] >= 0
    assert "| mpc_qp |" in result.notes[0] and "| dp |" in result.notes[0]
    # the fast layer runs by default (about 1 s): its metrics, figure and note beside the mission's
    assert m["fast_semi_mpc_worst_dip_v"] < m["fast_semi_pi_worst_dip_v"] and "fast_semi_bus" in result.figures
    assert "| mpc_nopreview |" in result.notes[1]
    with pytest.raises(ValueError, match="inside the bus band"):
        kind.Options(reference_v=30.0)


def test_the_take_off_step_newton_misses_from_its_extrapolated_start_is_solved_again_from_its_state(topo):
    # the dash's 2.4 kW take-off from the 24 V start held at its 1.44 kW median, the sharing PI at 2 ms: the first
    # step sags the bus to 23.34 V, below the battery diode's 23.59 V onset; Newton from that increment extrapolated
    # cycles across the diode's 5 mV knee (scaled residual 2.9 after 8 iterations), from the step's own state it
    # converges in 3 (on main the run ends there)
    hardware = {**HARDWARE, "rig": HARDWARE["rig"].replace(sample_time=2e-3)}
    plant = rigs.with_sensor_lags(topo.plant, {"bus_voltage": hardware["rig"].sensor_lag})
    mission = flown.flown_mission(hardware, "dash", 1.0, 0.75).shortened(3.0)  # held at its 1.44 kW median
    opt = kind.Options(flown="dash", reference_v=23.0, controllers=["pid"])
    run, _ = kind._run("pid", hardware, opt, topo, plant, mission, None, None)
    assert run.completed and run.settings["retried_steps"] == 1 and run.settings["residual_max"] < 1e-6
    after = run.frame.loc[0.004]  # the four converters' 25 A each fall short of the 2.4 kW: the battery's diode conducts
    assert 22.0 < after["bus_voltage"] < 23.3 and after["battery_current"] > 10.0


def test_the_robustness_runs_fly_the_plant_off_the_model_and_the_mpc_stays_feasible():
    from hybriddesign.studies.kinds import mpc
    from hybriddesign.studies.registry import RunContext, Study

    # the inspection, not the dash: the engine 10 % weaker holds no start at the dash's 1.44 kW median (throttle 1.18)
    opt = kind.Options(flown="inspection", flown_duration_s=1.0, duration_s=3.0, reference_v=23.0,
                       controllers=["pid", "mpc_qp"], robustness=["pid", "mpc_qp"], horizon=5, share_points=4,
                       load_points=4, soc_points=4, dp_soc_points=11, jit=False, fast_layer=None)
    result = kind.mpc_semi_active(Study("t", "mpc_semi_active", opt, HARDWARE), RunContext())
    m, table = result.metrics, result.tables["comparison"]
    cases = {c: set(table.loc[table["controller"] == c, "case"]) for c in opt.controllers}
    assert cases == {"pid": {"nominal", *mpc.VARIANTS}, "mpc_qp": {"nominal", *mpc.VARIANTS, "forecast_+10%"}}
    for c in opt.controllers:
        for case in cases[c] - {"nominal"}:
            key = f"flown_inspection_robust_{case}_{c}"
            assert m[f"{key}_completed"] == 1.0 and m[f"{key}_fallbacks"] == 0 and m[f"{key}_violation_s"] == 0, \
                table.to_dict("records")
            assert all(np.isfinite(m[f"{key}_{k}"]) for k in kind.KEYS), (case, c)
            # the plant (or the forecast) is changed, not only the row renamed
            assert m[f"{key}_equiv_fuel_g"] != m[f"flown_inspection_{c}_equiv_fuel_g"], (case, c)
            assert f"| {case} | {c} |" in result.notes[0]
    assert "flown_inspection_robust_forecast_+10%_pid_fuel_g" not in m  # the pid reads no forecast
