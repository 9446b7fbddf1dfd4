"""``hybriddesign evaluate``: headline-spec and catalogue designs, slacks, failures, CLI exit codes."""

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.cli import main
from hybriddesign.models import vehicle
from hybriddesign.models.constants import GRAVITY
from hybriddesign.models.params import to_si
from hybriddesign.models.propulsor import air_density
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions, design
from hybriddesign.sizing.headline import (
    DesignError, HeadlineDesign, catalogue_space, evaluate_design, evaluate_file, evaluate_headline,
)

DESIGNS = Path(__file__).resolve().parent.parent / "examples" / "designs"  # the suite runs from any folder
HYBRID = str(DESIGNS / "hybrid_hexa_headline.toml")
BATTERY = str(DESIGNS / "battery_hexa_headline.toml")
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
    p0 = momentum_power(d, 20.0)
    assert r["hover_power_w"] == pytest.approx(p0, rel=1e-12)
    assert r["fuel_flow_kg_per_h"] == pytest.approx(d.bsfc * p0 / d.conversion_efficiency * 3600, rel=1e-12)
    # P = a m^1.5, mdot = (bsfc / eta) P: t = 2 (m_end^-0.5 - m_TO^-0.5) / (bsfc a / eta)
    a = p0 / 20.0 ** 1.5
    end = 20.0 - d.usable_fuel_fraction * d.fuel
    exact = 2 * (end ** -0.5 - 20.0 ** -0.5) / (d.bsfc / d.conversion_efficiency * a)
    assert r["endurance_min"] * 60 == pytest.approx(exact, rel=1e-9)
    assert r["slacks"]["hover_power"] == pytest.approx(2500 / p0 - 1, rel=1e-12)
    assert r["slacks"]["mass_closure"] == pytest.approx(20.0 / sum(r["mass_breakdown"].values()) - 1, rel=1e-12)


def test_battery_only_endurance_is_usable_energy_over_hover_power():
    r = evaluate_file(BATTERY)
    assert KEYS <= set(r) and "fuel_flow_kg_per_h" not in r and r["aircraft"] == "battery-only"
    d = HeadlineDesign.from_edge({"rotors": 6, "takeoff_mass_kg": 20.0, "prop_diameter_in": 28,
                                  "battery_wh": 1332, "battery_mass_kg": 8.5})
    usable = to_si(1332, "wh") * d.soc_window * (1 - d.battery_reserve)
    assert r["endurance_min"] * 60 == pytest.approx(usable / momentum_power(d, 20.0), rel=1e-12)
    assert r["feasible"]


def test_issue_example_reports_its_failing_constraint():
    r = evaluate_file(HYBRID)  # 1800 W generator, 20 kg hexa with 28 in props: hover needs about 1.9 kW
    assert r["feasible"] is False and r["failing"] == "hover_power" and r["slacks"]["hover_power"] < 0
    assert set(r["slacks"]) == {"hover_power", "mass_closure", "landing_reserve"}


def test_fuel_in_litres_equals_fuel_in_kilograms():
    base = {"rotors": 6, "takeoff_mass_kg": 20.0, "generator_continuous_w": 2500, "battery_wh": 444}
    by_volume = evaluate_design({"design": {**base, "fuel_l": 10.0}})
    by_mass = evaluate_design({"design": {**base, "fuel_kg": 7.4}})
    assert by_volume["endurance_min"] == pytest.approx(by_mass["endurance_min"], rel=1e-12)


def test_design_that_cannot_hover_is_infeasible_not_an_error():
    name = "T-Motor MN4014-KV330 + T-Motor P17x5.8 @ 22.2 V"  # 17 in, 31 N full thrust per rotor
    r = evaluate_design({"design": {"rotors": 4, "takeoff_mass_kg": 20.0, "propulsor": name, "battery_wh": 444}})
    assert r["feasible"] is False and r["failing"] == "hover" and r["slacks"]["hover"] < 0
    row = load_catalogue().get("propulsors", name)
    assert r["slacks"]["hover"] == pytest.approx(4 * row["thrust_100pct_n"] / (20.0 * GRAVITY) - 1)


def test_catalogue_form_is_the_sizing_evaluation():
    r = evaluate_file(CATALOGUE)
    assert KEYS | {"fuel_flow_kg_per_h", "battery_only_endurance_min"} <= set(r) and r["form"] == "catalogue"
    assert r["feasible"] and r["failing"] is None  # the example is the sizing study's optimum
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


def test_hybrid_needs_fuel_and_generator_together():
    with pytest.raises(DesignError, match="generator_continuous_w"):
        evaluate_design({"design": {"rotors": 6, "takeoff_mass_kg": 20.0, "fuel_kg": 2.0, "battery_wh": 444}})


@settings(max_examples=25, deadline=None)
@given(fuel=st.floats(0.5, 6.0), extra=st.floats(0.1, 2.0), mass=st.floats(10.0, 30.0))
def test_more_fuel_flies_longer_and_more_mass_needs_more_power(fuel, extra, mass):
    base = {"rotors": 6, "takeoff_mass_kg": mass, "generator_continuous_w": 3000, "battery_wh": 444}
    less = evaluate_design({"design": {**base, "fuel_kg": fuel}})
    more = evaluate_design({"design": {**base, "fuel_kg": fuel + extra}})
    heavier = evaluate_design({"design": {**base, "fuel_kg": fuel, "takeoff_mass_kg": mass + extra,
                                          "prop_diameter_in": less["prop_diameter_in"]}})
    assert more["endurance_min"] > less["endurance_min"]
    assert heavier["hover_power_w"] > less["hover_power_w"]


# ---------------------------------------------------------------- the command line


def test_cli_json_on_both_forms(capsys):
    for path in (HYBRID, BATTERY, CATALOGUE, BATTERY_CATALOGUE):
        assert main(["evaluate", path, "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert KEYS <= set(result)
        assert ("fuel_flow_kg_per_h" in result) == (result["aircraft"] == "hybrid")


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
    hover = 6 * vehicle.curve_power(14.0 * GRAVITY / 6, thrusts, powers)
    assert r["hover_power_w"] == pytest.approx(hover, rel=1e-12)
    usable = to_si(2 * pack["energy_wh"], "wh") * 0.8 * (1 - 0.2)
    assert r["endurance_min"] * 60 == pytest.approx(usable / hover, rel=1e-12)
