"""``hybriddesign evaluate``: headline-spec and catalogue designs, slacks, failures, CLI exit codes."""

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.cli import main
from hybriddesign.models import atmosphere, vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import to_si
from hybriddesign.models.propulsor import air_density
from hybriddesign.sizing import headline
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions, design
from hybriddesign.sizing.headline import (
    DesignError, HeadlineDesign, catalogue_space, evaluate_design, evaluate_file, evaluate_headline, failing,
)

DESIGNS = Path(__file__).resolve().parent.parent / "examples" / "designs"  # the suite runs from any folder
HYBRID = str(DESIGNS / "hybrid_hexa_headline.toml")
BATTERY = str(DESIGNS / "battery_hexa_headline.toml")
INFEASIBLE = str(DESIGNS / "hybrid_hexa_infeasible.toml")
CATALOGUE = str(DESIGNS / "hybrid_hexa_catalogue.toml")
BATTERY_CATALOGUE = str(DESIGNS / "battery_hexa_catalogue.toml")
KEYS = {"endurance_min", "hover_power_w", "feasible", "failing", "slacks", "take_off_mass_kg", "mass_breakdown"}


def momentum_power(d, mass):
    """Hover power of a headline design by actuator-disc theory, W (the documented default)."""
    area = math.pi * d.prop_diameter ** 2 / 4
    thrust = mass * GRAVITY / d.rotors
    return d.rotors * thrust ** 1.5 / math.sqrt(2 * air_density(0.0) * area) / (d.figure_of_merit * d.drive_efficiency)


def test_hybrid_headline_matches_the_closed_form_burn_off():
    d = HeadlineDesign.from_edge({"rotors": 6, "takeoff_mass_kg": 20.0, "fuel_kg": 7.77, "generator_continuous_w": 2500,
                                  "prop_diameter_in": 28, "battery_wh": 444, "bsfc_g_per_kwh": 600})
    r = evaluate_headline(d)
    assert KEYS | {"fuel_flow_kg_per_h"} <= set(r)
    m = r["take_off_mass_kg"]  # the flown mass: what the items close to (eq. 3.3)
    assert m == pytest.approx(sum(r["mass_breakdown"].values()), rel=1e-12) and r["max_take_off_mass_kg"] == 20.0
    p0 = momentum_power(d, m)
    assert r["hover_power_w"] == pytest.approx(p0, rel=1e-12)
    assert r["fuel_flow_kg_per_h"] == pytest.approx(d.bsfc * p0 / d.conversion_efficiency * 3600, rel=1e-12)
    # P = a m^1.5, mdot = (bsfc / eta) P: t = 2 (m_end^-0.5 - m_TO^-0.5) / (bsfc a / eta)
    a = p0 / m ** 1.5
    end = m - d.usable_fuel_fraction * d.fuel
    exact = 2 * (end ** -0.5 - m ** -0.5) / (d.bsfc / d.conversion_efficiency * a)
    assert r["endurance_min"] * 60 == pytest.approx(exact, rel=1e-9)
    assert r["slacks"]["hover_power"] == pytest.approx(2500 / p0 - 1, rel=1e-12)
    assert r["slacks"]["mass_closure"] == pytest.approx(20.0 / m - 1, rel=1e-12)


def test_battery_only_endurance_is_usable_energy_over_hover_power():
    r = evaluate_file(BATTERY)
    assert KEYS <= set(r) and "fuel_flow_kg_per_h" not in r and r["aircraft"] == "battery-only"
    d = HeadlineDesign.from_edge({"rotors": 6, "takeoff_mass_kg": 20.0, "prop_diameter_in": 28,
                                  "battery_wh": 1332, "battery_mass_kg": 8.5})
    usable = to_si(1332, "wh") * d.soc_window * (1 - d.battery_reserve)
    assert r["endurance_min"] * 60 == pytest.approx(usable / momentum_power(d, r["take_off_mass_kg"]), rel=1e-12)
    assert r["feasible"] and r["failing"] == []


def test_the_readme_example_is_feasible_and_the_infeasible_one_lists_every_failure_worst_first():
    r = evaluate_file(HYBRID)
    assert r["feasible"] and r["failing"] == [] and r["take_off_mass_kg"] <= r["max_take_off_mass_kg"]
    r = evaluate_file(INFEASIBLE)  # 1800 W generator, items about 28 kg against the stated 20 kg
    assert r["feasible"] is False and set(r["slacks"]) == {"hover_power", "mass_closure", "landing_reserve"}
    assert r["failing"] == ["hover_power", "mass_closure"]
    assert r["slacks"]["hover_power"] < r["slacks"]["mass_closure"] < 0 < r["slacks"]["landing_reserve"]


def test_failing_orders_undefined_then_worst_margin():
    assert failing({"a": -0.1, "b": 0.5, "c": math.nan, "d": -0.4, "e": 0.0}) == ["c", "d", "a"]


def test_fuel_in_litres_equals_fuel_in_kilograms():
    base = {"rotors": 6, "takeoff_mass_kg": 20.0, "generator_continuous_w": 2500, "battery_wh": 444}
    by_volume = evaluate_design({"design": {**base, "fuel_l": 10.0}})
    by_mass = evaluate_design({"design": {**base, "fuel_kg": 7.4}})
    assert by_volume["endurance_min"] == pytest.approx(by_mass["endurance_min"], rel=1e-12)


def test_design_that_cannot_hover_is_infeasible_not_an_error():
    name = "T-Motor MN4014-KV330 + T-Motor P17x5.8 @ 22.2 V"  # 17 in, 31 N full thrust per rotor
    r = evaluate_design({"design": {"rotors": 4, "takeoff_mass_kg": 20.0, "payload_kg": 10.0, "propulsor": name,
                                    "battery_wh": 444}})  # flown about 17 kg
    assert r["feasible"] is False and r["failing"][0] == "hover" and r["slacks"]["hover"] < 0
    row = load_catalogue().get("propulsors", name)
    assert r["slacks"]["hover"] == pytest.approx(4 * row["thrust_100pct_n"] / (r["take_off_mass_kg"] * GRAVITY) - 1)


def test_catalogue_form_is_the_sizing_evaluation():
    r = evaluate_file(CATALOGUE)
    assert KEYS | {"fuel_flow_kg_per_h", "battery_only_endurance_min"} <= set(r) and r["form"] == "catalogue"
    assert r["feasible"] and r["failing"] == []  # the example is the sizing study's optimum
    choice = {"propulsor": r["propulsor"], "rotors": 6, "battery": r["battery"], "battery_series": 1,
              "battery_parallel": 1, "engine": r["engine"], "generator": r["generator"], "fuel_kg": 3.0, "payload_kg": 2.0}
    found = design(catalogue_space(load_catalogue(), choice), SizingOptions(thrust_to_weight=2.0), 0)
    assert r["endurance_min"] == pytest.approx(found.figures["endurance"] / 60, rel=1e-12)
    assert r["slacks"] == pytest.approx(dict(found.slacks))
    assert sum(r["mass_breakdown"].values()) == pytest.approx(r["take_off_mass_kg"], rel=1e-12)
    tables = {"propulsor": "propulsors", "battery": "batteries", "engine": "engines", "generator": "generators"}
    prices = {k: load_catalogue().get(t, r[k]).get("price_usd", math.nan) for k, t in tables.items()}
    assert r["priced_parts"] == sum(math.isfinite(p) for p in prices.values())
    assert math.isnan(r["cost_usd"]) == (r["priced_parts"] < 4)  # never a silent 0


def test_unknown_catalogue_part_names_the_closest_matches():
    data = {"design": {"propulsor": "KDE8218XF-120 + KDE-CF305-DP @ 46.2 V", "rotors": 6,
                       "battery": "LiPo 12S 10000mAh 25C (thesis power-unit tests)", "engine": "RCV DF-70",
                       "generator": "Maytech MTO6374-170-HA-C"}}
    with pytest.raises(DesignError, match="RCV DF70"):
        evaluate_design(data, "d.toml")


def test_a_generator_without_fuel_is_refused():
    with pytest.raises(DesignError, match="generator_continuous_w"):
        evaluate_design({"design": {"rotors": 6, "takeoff_mass_kg": 20.0, "generator_continuous_w": 2000,
                                    "battery_wh": 444}})


def test_a_spec_sheet_hybrid_takes_sized_defaults_and_reports_them():
    r = evaluate_design({"design": {"rotors": 6, "takeoff_mass_kg": 20.0, "payload_kg": 2.0, "fuel_kg": 3.0}})
    d = HeadlineDesign.from_edge({"rotors": 6, "takeoff_mass_kg": 20.0})
    hover_at_stated = momentum_power(d.replace(prop_diameter=headline.diameter(d)), 20.0)
    defaults = r["defaults"]
    assert defaults["generator_continuous_w"]["value"] == pytest.approx(1.5 * hover_at_stated, rel=1e-9)
    assert defaults["battery_wh"]["value"] == pytest.approx(hover_at_stated * 300 / 0.8 / 3600, rel=1e-9)
    assert defaults["generator_continuous_w"]["derived"] and not defaults["bsfc_g_per_kwh"]["derived"]
    assert all(v["source"] for v in defaults.values()) and "payload_kg" not in defaults


def test_a_spec_sheet_battery_aircraft_fills_its_take_off_mass_with_battery():
    r = evaluate_design({"design": {"rotors": 4, "takeoff_mass_kg": 9.0, "payload_kg": 1.0}})
    assert r["take_off_mass_kg"] == pytest.approx(9.0, rel=1e-12) and r["feasible"]
    wh = r["defaults"]["battery_wh"]["value"]
    assert wh == pytest.approx(r["defaults"]["battery_mass_kg"]["value"] * 160.0, rel=1e-12)
    with pytest.raises(DesignError, match="no mass for the default battery"):
        evaluate_design({"design": {"rotors": 8, "takeoff_mass_kg": 1.0, "frame_base_mass_kg": 0.3}})


@pytest.mark.parametrize("mass", [1.0, 1.9, 2.8])
def test_a_small_aircraft_is_refused_a_frame_heavier_than_half_of_it(mass):
    """The size-independent 1 kg frame base is a large aircraft's: 1.9 kg would fly a 1.29 kg frame."""
    with pytest.raises(DesignError, match=rf"takeoff_mass_kg = {mass:g}: the frame model .* holds from 2.86 kg"):
        evaluate_design({"design": {"rotors": 4, "takeoff_mass_kg": mass}})
    small = evaluate_design({"design": {"rotors": 4, "takeoff_mass_kg": mass, "frame_base_mass_kg": 0.1}})
    assert small["take_off_mass_kg"] == pytest.approx(mass, rel=1e-12)
    assert evaluate_design({"design": {"rotors": 4, "takeoff_mass_kg": 2.9}})["take_off_mass_kg"] == pytest.approx(2.9)


def test_the_landing_reserve_grows_with_the_height_to_land_from():
    base = {"rotors": 6, "takeoff_mass_kg": 20.0, "fuel_kg": 3.0, "battery_wh": 200}
    low, high = (evaluate_design({"design": {**base, "cruise_height_m": h}}) for h in (30.0, 600.0))
    assert low["slacks"]["landing_reserve"] > 0 and "landing_reserve" not in low["failing"]
    assert "landing_reserve" in high["failing"] and high["slacks"]["landing_reserve"] < 0
    assert low["endurance_min"] == high["endurance_min"]  # the fuel flies; the battery is the reserve


@settings(max_examples=25, deadline=None)
@given(fuel=st.floats(0.5, 6.0), extra=st.floats(0.1, 2.0), mass=st.floats(10.0, 30.0))
def test_more_fuel_flies_longer_and_more_payload_needs_more_power_and_flies_shorter(fuel, extra, mass):
    base = {"rotors": 6, "takeoff_mass_kg": mass, "generator_continuous_w": 3000, "battery_wh": 444}
    less = evaluate_design({"design": {**base, "fuel_kg": fuel}})
    more = evaluate_design({"design": {**base, "fuel_kg": fuel + extra}})
    loaded = evaluate_design({"design": {**base, "fuel_kg": fuel, "payload_kg": extra}})
    assert more["endurance_min"] > less["endurance_min"]
    assert loaded["take_off_mass_kg"] == pytest.approx(less["take_off_mass_kg"] + extra / (1 - 0.15), rel=1e-12)
    assert loaded["hover_power_w"] > less["hover_power_w"] and loaded["endurance_min"] < less["endurance_min"]
    frame = 0.15 * extra / (1 - 0.15)  # the frame grows with what it carries
    assert loaded["empty_mass_kg"] == pytest.approx(less["empty_mass_kg"] + frame, rel=1e-12)


@pytest.mark.parametrize("payload, fuel", [(20.5, 0.0), (15.0, 6.0)])
def test_payload_and_fuel_above_the_take_off_mass_are_refused_in_one_line(payload, fuel):
    design = {"rotors": 6, "takeoff_mass_kg": 20.0, "payload_kg": payload, "battery_wh": 444}
    if fuel:
        design.update(fuel_kg=fuel, generator_continuous_w=2000)
    with pytest.raises(DesignError) as info:
        evaluate_design({"design": design}, "d.toml")
    message = str(info.value)
    assert "\n" not in message and "design.payload_kg" in message and "includes payload and fuel" in message


# ---------------------------------------------------------------- the command line


def test_cli_json_on_both_forms(capsys):
    for path in (HYBRID, BATTERY, CATALOGUE, BATTERY_CATALOGUE, INFEASIBLE):
        assert main(["evaluate", path, "--json"]) == (3 if path == INFEASIBLE else 0)
        result = json.loads(capsys.readouterr().out)
        assert KEYS <= set(result)
        assert ("fuel_flow_kg_per_h" in result) == (result["aircraft"] == "hybrid")
        assert result["feasible"] == (path != INFEASIBLE)


def _cli_json(capsys, *args):
    main(["evaluate", *args, "--json"])
    return json.loads(capsys.readouterr().out)


def test_cli_atmosphere_options_fly_the_headline_design_in_that_air(capsys):
    sea, hot = (_cli_json(capsys, HYBRID, *extra) for extra in ([], ["--altitude-m", "2000", "--temperature-offset-k", "20"]))
    rho = air_density(2000.0, 20.0)
    assert hot["take_off_mass_kg"] == pytest.approx(sea["take_off_mass_kg"], rel=1e-12)
    assert hot["hover_power_w"] == pytest.approx(sea["hover_power_w"] * math.sqrt(air_density(0.0) / rho), rel=1e-9)
    lapsed = 2500.0 * atmosphere.power_lapse(2000.0, 20.0)  # the file's generator behind a lapsed engine
    assert hot["slacks"]["hover_power"] == pytest.approx(lapsed / hot["hover_power_w"] - 1.0, rel=1e-9)


def test_cli_atmosphere_options_override_the_catalogue_forms_options(capsys):
    sea, hot = (_cli_json(capsys, CATALOGUE, *extra) for extra in ([], ["--temperature-offset-k", "25"]))
    assert hot["hover_power_w"] > sea["hover_power_w"] and hot["slacks"]["engine_power"] < sea["slacks"]["engine_power"]
    assert hot == json.loads(headline.to_json(evaluate_file(CATALOGUE, air={"temperature_offset_k": 25.0})))


def test_cli_prints_an_infeasible_design_as_infeasible_with_every_failure(capsys):
    assert main(["evaluate", INFEASIBLE]) == 3
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    assert "INFEASIBLE" in first and "hover_power, mass_closure" in first
    assert "(infeasible design)" in next(line for line in out.splitlines() if "endurance_min" in line)
    failures = out[out.index("failing constraints"):]
    assert failures.index("hover_power") < failures.index("mass_closure") and "-43.4 %" in failures
    assert main(["evaluate", HYBRID]) == 0 and "INFEASIBLE" not in capsys.readouterr().out


def test_cli_bad_files_exit_2(tmp_path, capsys):
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[design\nrotors = 6\n")
    typo = tmp_path / "typo.toml"
    typo.write_text("[design]\nrotors = 6\ntakeoff_mas_kg = 20.0\nbattery_wh = 444\n")
    no_table = tmp_path / "none.toml"
    no_table.write_text("rotors = 6\n")
    for path, message in ((bad_toml, "not valid TOML"), (typo, "did you mean 'takeoff_mass_kg'"),
                          (no_table, "unknown top-level key 'rotors'"), (tmp_path / "missing.toml", "cannot read")):
        assert main(["evaluate", str(path)]) == 2
        assert message in capsys.readouterr().err.replace("\n", " ")


def test_cli_out_of_range_value_exit_2(tmp_path, capsys):
    path = tmp_path / "neg.toml"
    path.write_text("[design]\nrotors = 6\ntakeoff_mass_kg = 20.0\nbattery_wh = 444\nsoc_window = 1.5\n")
    assert main(["evaluate", str(path)]) == 2
    assert "soc_window" in capsys.readouterr().err


def test_cli_bad_catalogue_row_names_file_row_and_column(tmp_path, monkeypatch, capsys):
    import shutil

    from hybriddesign.sizing import catalogue, headline

    folder = tmp_path / "catalogue"
    shutil.copytree(catalogue.DATA_DIR, folder)
    path = folder / "propulsors.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[1].split(",")
    cells[header.index("mass_kg")] = "-1"  # non-physical figure in data row 1
    path.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    monkeypatch.setattr(headline, "load_catalogue", lambda: catalogue.load_catalogue(directory=folder))
    assert main(["evaluate", HYBRID]) == 2
    err = capsys.readouterr().err
    assert "propulsors.csv" in err and "row 1" in err and "column 'mass_kg'" in err


def test_battery_only_by_catalogue_names():
    r = evaluate_file(BATTERY_CATALOGUE)
    cat = load_catalogue()
    pack = cat.get("batteries", "Tattu 10000mAh 12S 30C 44.4V AS150U")
    prop = cat.get("propulsors", "KDE7215XF-135 + KDE-CF275-DP @ 46.2 V")
    assert r["mass_breakdown"]["battery_kg"] == pytest.approx(2 * pack["mass_kg"])
    assert r["prop_diameter_in"] == prop["prop_diameter_in"]
    thrusts = tuple(float(prop[f"thrust_{p}pct_n"]) for p in (50, 75, 100))
    powers = tuple(float(prop[f"input_power_{p}pct_w"]) for p in (50, 75, 100))
    hover = 6 * vehicle.curve_power(r["take_off_mass_kg"] * GRAVITY / 6, thrusts, powers)
    assert r["hover_power_w"] == pytest.approx(hover, rel=1e-12)
    usable = to_si(2 * pack["energy_wh"], "wh") * 0.8 * (1 - 0.2)
    assert r["endurance_min"] * 60 == pytest.approx(usable / hover, rel=1e-12)
