"""A design flown through a mission, the co-design NLP and the design studies' configs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybriddesign.sizing import codesign as cd
from hybriddesign.sizing import fuel_line
from hybriddesign.sizing import hardware as hw
from hybriddesign.studies import config as cfg
from hybriddesign.studies.kinds import codesign as kind
from hybriddesign.studies.registry import RunContext

from conftest import REPO_ROOT

DESIGN = REPO_ROOT / "examples" / "designs" / "hybrid_hexa_catalogue.toml"
FAST = {"window_s": 8.0, "mass_points": 2}


@pytest.fixture(scope="module")
def hardware():
    return hw.load(DESIGN)


@pytest.fixture(scope="module")
def hover(hardware):
    return kind.hover_check(hardware, kind.FlightOptions(**FAST))


def test_quasi_static_burn_off_integral_is_the_sizing_endurance(hover):
    assert hover["quasi_static_min"] == pytest.approx(hover["sizing_min"], rel=1e-3)


def test_simulated_hover_endurance_agrees_with_sizing_within_three_percent(hover):
    """The default sizing (the thesis' constant BSFC and 0.76 conversion) against the simulated design."""
    assert abs(hover["simulated_min"] / hover["quasi_static_min"] - 1.0) < 0.03
    assert abs(hover["battery_share_pct"]) < 0.5  # the PID holds the bus at the battery's OCV: charge-sustaining


@pytest.fixture(scope="module")
def part_load(hardware):
    h = dataclasses.replace(hardware, options=hardware.options.replace(part_load_fuel=1))
    return h, kind.hover_check(h, kind.FlightOptions(**FAST))


def test_simulated_engine_burns_by_the_sizing_fuel_line_so_conversion_is_the_gap(part_load):
    """Sizing's part-load line is the simulated engine's: at the simulated shaft power it gives the simulated fuel
    flow; what remains between the endurances is the conversion (the design's own, against conversion_efficiency)."""
    hardware, hover = part_load
    t = hover["table"]
    shaft = t["unit_power_w"] / t["conversion_efficiency"]
    line = fuel_line.design_fuel_flow(hardware, shaft * hardware.options.conversion_efficiency) * 3.6e6
    assert np.allclose(line, t["fuel_flow_g_per_h"], rtol=1e-6)  # steady hover: the same line, to round-off
    assert hover["conversion_term_pct"] < -5.0 and hover["simulated_min"] > hover["quasi_static_min"]
    ratio = (1 + hover["bsfc_term_pct"] / 100) * (1 + hover["conversion_term_pct"] / 100)
    assert ratio == pytest.approx(np.mean(hover["ratio"]), rel=0.02)  # the terms explain the fuel-flow ratio


def test_mission_metrics_of_a_short_profile(hardware, hover):
    opt = kind.MissionDesignOptions(**FAST, profile_time_s=[0.0, 4.0, 4.5, 10.0], profile_hover_fraction=[1, 1, 1.6, 1.6])
    powers = [hardware.design["hover_power_w"] * x for x in opt.profile_hover_fraction]
    run, reference = kind.fly(hardware, opt.profile_time_s, powers, opt)
    assert not run.events
    m = kind.mission_metrics(hardware, run, reference, hover, opt)
    mean_flow = run.frame["fuel_mass_flow"].mean()
    assert m["fuel_g"] == pytest.approx(mean_flow * 10.0 * 1e3, rel=0.02)
    assert m["worst_bus_dip_v"] > 0.0 and m["mission_within_fuel"]
    bus = run.frame["bus_voltage"].to_numpy()
    assert m["bus_dip_p1_v"] <= m["worst_bus_dip_v"]
    assert np.mean(bus <= reference - m["bus_dip_p1_v"]) == pytest.approx(0.01, abs=1.0 / len(bus))
    assert m["generator_thermal_limit_s"] == pytest.approx(0.0)  # 1.6 x hover stays below the continuous rating
    assert 0 < m["endurance_to_reserve_min"] < hover["simulated_min"]


@pytest.fixture(scope="module")
def model(hardware):
    return dataclasses.replace(cd.model(hardware), fuel_bounds=(0.5, 4.0))


def test_nlp_baseline_closes_the_catalogue_designs_mass(model, hardware):
    base = cd.baseline(model, nodes=20)
    assert base.success, base.solution.status
    assert base.take_off_mass == pytest.approx(hardware.design["take_off_mass_kg"], rel=1e-6)


def test_codesign_is_no_worse_than_its_start_and_keeps_the_failure_reserve(model):
    base, best = cd.baseline(model, nodes=20), cd.solve(model, nodes=20)
    assert best.success, best.solution.status
    assert best.endurance >= base.endurance * (1 - 1e-6)
    reserve = (1 - model.soc_window) * best.battery_energy
    landing = np.asarray(cd.hover_power(model, best.take_off_mass)) * model.landing_time
    assert best.energy_trajectory[0] - reserve >= 0.99 * landing


def test_a_mass_cap_below_the_optimum_costs_endurance(model):
    best = cd.solve(model, nodes=20)
    (capped,) = cd.front(model, [0.9 * best.take_off_mass], nodes=20)
    assert capped.success and capped.take_off_mass <= 0.9 * best.take_off_mass * (1 + 1e-6)
    assert capped.endurance < best.endurance


def test_hardware_design_key_rides_with_the_options():
    config = cfg.load(REPO_ROOT / "studies" / "mission_design.toml")
    assert config.study.options.design == "examples/designs/hybrid_hexa_catalogue.toml"
    with pytest.raises(cfg.ConfigError, match="hardware.design"):
        cfg.loads('name = "x"\nkind = "reproduce_damping_optimum"\n[hardware]\ndesign = "a.toml"\n')


def test_a_battery_only_design_is_refused_by_the_design_studies():
    with pytest.raises(hw.HardwareError, match="battery-only"):
        kind.load_hardware(str(REPO_ROOT / "examples" / "designs" / "battery_hexa_catalogue.toml"), kind.FlightOptions())


def test_rerank_records_a_design_that_cannot_be_built_and_carries_on(hardware):
    from hybriddesign.sizing.design import Design

    good = Design(**{k: hardware.design[k] for k in kind.PARTS}, fuel_mass=3.0, payload=2.0,
                  figures={"take_off_mass": 22.0, "endurance": 15000.0})
    bad = dataclasses.replace(good, generator="AXI 5330/18")
    table, _ = kind.rerank((bad, good), hardware.options, kind.SearchOptions(**FAST), RunContext())
    assert "AXI 5330/18" in table["failure"][0] and np.isnan(table["simulated_endurance_min"][0])
    assert list(table["simulated_rank"]) == [2, 1] and table["failure"][1] == ""


def test_mission_design_run_writes_the_provenance_into_the_manifest(tmp_path):
    import json

    from hybriddesign.studies.runner import run_study

    config = {"name": "md", "kind": "mission_design", "hardware": {"design": str(DESIGN)},
              "options": {**FAST, "profile_time_s": [0.0, 5.0], "profile_hover_fraction": [1.0, 1.0]}}
    run = run_study(config, out=tmp_path)
    manifest = json.loads((run.path / "manifest.json").read_text())
    assert manifest["provenance"]["engine.max_power_w"] == "datasheet: RCV DF70"
    assert run.metrics["completed"] and run.metrics["fuel_g"] > 0


def test_resizing_to_the_baseline_keeps_the_catalogue_hardware(model, hardware):
    same = cd.resized(hardware, cd.baseline(model, nodes=10))
    for role, name in (("engine", "max_power"), ("engine", "indicated_torque_scale"), ("battery", "rated_capacity"),
                       ("battery", "mass"), ("generator", "continuous_power")):
        assert getattr(same.parts[role], name) == pytest.approx(getattr(hardware.parts[role], name), rel=1e-6), name
    assert same.design["take_off_mass_kg"] == pytest.approx(hardware.design["take_off_mass_kg"], rel=1e-6)


def test_a_mission_beyond_the_fuel_is_flagged_without_an_endurance(hardware, hover):
    data = hw.headline.read_design(DESIGN)
    data["design"]["fuel_kg"] = 0.002  # 1.7 g above the reserve; hover burns about 0.2 g/s
    short = hw.load(data)
    opt = kind.MissionDesignOptions(**FAST, profile_time_s=[0.0, 12.0], profile_hover_fraction=[1.0, 1.0])
    run, reference = kind.fly(short, [0.0, 12.0], [short.design["hover_power_w"]] * 2, opt)
    m = kind.mission_metrics(short, run, reference, hover, opt)
    assert not m["mission_within_fuel"] and np.isnan(m["endurance_to_reserve_min"])


@pytest.mark.parametrize("manager", ["rules", "mpc_qp"])
def test_the_harness_managers_fly_a_design(hardware, manager):
    h = kind.hover_check(hardware, kind.FlightOptions(**FAST, manager=manager))
    assert "event" not in h, h.get("event")
    assert 0.0 <= h["battery_share_pct"] < 50.0
    assert abs(h["simulated_min"] / h["quasi_static_min"] - 1.0) < 0.2  # fuel per unit-delivered joule, as sizing's
    assert h["fallbacks"] == 0  # a failed QP flies the last plan: the endurance would move with the solver
    ratio = (1 + h["bsfc_term_pct"] / 100) * (1 + h["conversion_term_pct"] / 100)
    assert ratio == pytest.approx(np.mean(h["ratio"]), rel=0.02)  # the terms explain the fuel-flow ratio
    assert 0 < h["engine_load_pct"] < 100

