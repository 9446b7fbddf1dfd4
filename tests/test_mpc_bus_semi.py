"""The bus MPC on the semi-active unit's converter references: preview against the load-sharing PI, the PI
fallback, bad input named (:mod:`hybriddesign.studies.bus_layer_semi`)."""

import pydantic
import pytest

from hybriddesign import presets
from hybriddesign.control import loops
from hybriddesign.control.mpc.bus import Actuator, BusMPC, BusWeights, HostPID, schedule_points, sharing_actuator
from hybriddesign.control.mpc.bus_estimator import Measurement
from hybriddesign.powertrain import rigs, topologies
from hybriddesign.studies import bus_layer_semi as semi
from hybriddesign.studies.kinds import mpc_semi_active as kind

HARDWARE = {r: presets.load(*kind.HARDWARE[r].split("/")) for r in ("converter", "battery", "bus_dc", "rig")}
REF, N = 24.0, semi.CONVERTERS
SHORT = {"peaks_w": (2300.0,), "pulse_s": 0.03, "gap_s": 0.03, "exact_state": False}


@pytest.fixture(scope="module")
def unit():
    conv, bus, rig = HARDWARE["converter"], HARDWARE["bus_dc"], HARDWARE["rig"]
    topo = topologies.semi_active_bus(conv, HARDWARE["battery"], bus, N, rig.input_voltage)
    shared, lag = rigs.shared_reference(topo), {"bus_voltage": rig.sensor_lag}
    actuator = sharing_actuator(conv, bus, rig, N)
    soc = rigs.onset_soc(HARDWARE["battery"], bus, 23.3)
    start, *points = [rigs.sensed_point(p, lag) for p in schedule_points(shared, REF, [480.0, 480.0, 1200.0], soc,
                                                                         actuator)]
    design = loops.load_sharing_design(conv, bus, rig, N, (0.5, 0.5))
    pi = lambda: loops.load_sharing_controller(design, rig, N, REF, start.inputs["converter_ref"])  # noqa: E731
    return rigs.with_sensor_lags(shared.plant, lag), start, points, pi, actuator


def test_preview_on_the_converter_reference_halves_the_pis_dip_on_a_pulse():
    metrics, figures = semi.semi_fast_comparison(SHORT, HARDWARE)
    # measured: MPC 0.259 V, PI 0.517 V, MPC without preview 0.445 V; the converters' droop 0.502 V
    assert metrics["fast_semi_mpc_worst_dip_v"] < 0.6 * metrics["fast_semi_pi_worst_dip_v"]
    assert metrics["fast_semi_mpc_worst_dip_v"] < metrics["fast_semi_mpc_nopreview_worst_dip_v"] - 0.1
    # the PI sags by about the droop; the MPC splits it into a rise before the edge and the dip after
    assert metrics["fast_semi_pi_worst_dip_v"] == pytest.approx(metrics["fast_semi_droop_v"], rel=0.1)
    assert 0.05 < metrics["fast_semi_mpc_pre_rise_v"] < metrics["fast_semi_mpc_worst_dip_v"]
    assert metrics["fast_semi_mpc_fallbacks"] == 0 and metrics["fast_semi_mpc_switched_calls"] > 0
    assert metrics["fast_semi_mpc_battery_peak_a"] < 1e-6  # the bus stays above the battery diode's onset
    assert metrics["fast_semi_mpc_converter_peak_a"] < HARDWARE["converter"].current_limit
    assert [name for name, _ in figures] == ["fast_semi_bus", "fast_semi_step_time"]
    assert "| mpc | 0.2" in semi.note(metrics, SHORT)


def test_solver_failure_falls_back_to_the_sharing_pi_with_its_status(unit):
    plant, start, points, pi, actuator = unit
    mpc = BusMPC(plant, points, HARDWARE["rig"].sample_time, 10, BusWeights(REF, 23.5, 24.5), pi(),
                 settings={"max_iter": 1}, measurement=Measurement(None, ("bus_voltage_measured", "soc"), None),
                 actuator=actuator)
    reference = HostPID(pi())
    signals = {**start.states, **start.outputs, "load_power": 900.0}
    for k in range(3):
        signals["bus_voltage_measured"] = REF - 0.2 * k
        u, diagnostics = mpc(k * 1e-3, signals)
        u_pi, _ = reference(k * 1e-3, signals)
        assert diagnostics["fallback"] == 1 and diagnostics["status"] == "maximum iterations reached"
        assert u == pytest.approx(u_pi) and len(u) == N
    law = mpc.host_law()
    assert set(law.reads) == {"bus_voltage_measured", "soc", "load_power"}
    assert law.writes == tuple(f"converter_ref_{k}" for k in range(1, N + 1))


def test_bad_semi_active_input_is_named(unit):
    with pytest.raises(pydantic.ValidationError, match="horizon"):
        semi.semi_fast_comparison({"horizon": 0}, HARDWARE)
    with pytest.raises(pydantic.ValidationError, match="peak_w"):
        kind.Options(fast_layer={"peak_w": 2400.0})
    with pytest.raises(ValueError, match="lower = 26.0 < upper = 22.0"):
        Actuator("converter_ref", 26.0, 22.0, loops.sharing_held_point)
    with pytest.raises(ValueError, match="outputs = \\('bus_voltage',\\)"):
        Measurement(None, ("bus_voltage",))
    plant, _, points, pi, _ = unit
    with pytest.raises(ValueError, match="actuator input 'throttle_cmd' is not an input of semi_active_bus_4"):
        BusMPC(plant, points, 1e-3, 10, BusWeights(REF, 23.5, 24.5), pi())  # the default actuator: the throttle
    conv, bus, rig = HARDWARE["converter"], HARDWARE["bus_dc"], HARDWARE["rig"]
    topo = rigs.shared_reference(topologies.semi_active_bus(conv, HARDWARE["battery"], bus, N, rig.input_voltage))
    with pytest.raises(RuntimeError, match="current limit 25 A"):
        loops.sharing_held_point(conv, bus, topo, REF, {"load_power": 2500.0}, 0.7)
