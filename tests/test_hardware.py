"""Design to hardware (sizing/hardware.py) and the atmosphere (models/atmosphere.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign import presets
from hybriddesign.models import atmosphere
from hybriddesign.models import battery as bt
from hybriddesign.models import engine as em
from hybriddesign.sizing import fuel_line
from hybriddesign.sizing import hardware as hw
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions

from conftest import REPO_ROOT

CATALOGUE = load_catalogue()
G320 = presets.load("engine", "zenoah-g320rc")
DESIGN = REPO_ROOT / "examples" / "designs" / "hybrid_hexa_catalogue.toml"
KINDS = ("measured", "datasheet", "derived", "scaled", "default")


def test_the_thesis_engine_row_scales_back_to_its_preset():
    engine, _ = hw.engine_from_row(CATALOGUE.get("engines", "Zenoah G320RC"))
    for name in ("max_torque", "max_power", "best_speed", "indicated_torque_scale", "friction_coefficient", "inertia"):
        assert getattr(engine, name) == pytest.approx(getattr(G320, name), rel=1e-12)
    assert engine.fuel_efficiency == pytest.approx(G320.fuel_efficiency, rel=0.01)  # catalogue BSFC rounded to 673 g/kWh


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.sampled_from(["RCV DF70", "DLE-55RA", "3W-28i", "Sky Power SP-110 FI TS GEN"]),
       st.floats(0.05, 1.0), st.floats(0.3, 1.2))
def test_scaled_map_is_the_g320rc_map_in_power_and_speed_units(name, throttle, speed_fraction):
    row = CATALOGUE.get("engines", name)
    engine, _ = hw.engine_from_row(row)
    s = (engine.max_power / engine.max_torque) / (G320.max_power / G320.max_torque)
    w = speed_fraction * G320.max_power / G320.max_torque
    expected = engine.max_power / G320.max_power * em.shaft_power(G320, throttle, w)
    assert em.shaft_power(engine, throttle, s * w) == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_scaled_engine_burns_the_rows_bsfc_at_the_matching_load():
    row = CATALOGUE.get("engines", "RCV DF70")
    engine, _ = hw.engine_from_row(row)
    speed = engine.max_power / engine.max_torque
    lo, hi = 0.0, 1.0  # throttle giving 82.5 % of rated power at rated speed
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if em.shaft_power(engine, mid, speed) < fuel_line.BSFC_LOAD * engine.max_power else (lo, mid)
    bsfc_g_per_kwh = float(em.bsfc(engine, lo, speed)) * 3.6e9
    assert bsfc_g_per_kwh == pytest.approx(float(row["bsfc_g_per_kwh"]), rel=0.01)


def test_battery_keeps_the_thesis_cells_and_scales_resistance_with_capacity():
    template = presets.load("battery", "lipo-12s-10000-25c")
    pack, _ = hw.battery_params(14, 2, 5000 * 3.6, 30.0, 3.4, "test")
    assert float(bt.ocv(pack, 0.5)) == pytest.approx(float(bt.ocv(template, 0.5)) * 14 / 12, rel=1e-9)
    cell = float(bt.resistance(pack, 0.5)) / (14 / 2)
    assert cell == pytest.approx(2.0 * float(bt.resistance(template, 0.5)) / 12, rel=1e-9)


def test_every_figure_of_a_catalogue_design_has_a_provenance():
    h = hw.load(DESIGN)
    assert set(h.parts) == {"engine", "generator", "rectifier", "battery", "bus", "propulsor", "airframe"}
    for role in ("engine", "generator", "battery", "bus", "propulsor", "airframe"):
        for edge in h.parts[role].edge_fields():
            assert h.provenance[f"{role}.{edge}"].split(":")[0] in KINDS, edge
    assert h.provenance["engine.max_power_w"].startswith("datasheet")
    assert h.parts["airframe"].mass == pytest.approx(h.design["take_off_mass_kg"])
    assert hw.hover_power(h, h.design["take_off_mass_kg"]) == pytest.approx(h.design["hover_power_w"], rel=1e-9)


def test_a_headline_hybrid_gets_a_unit_of_its_generator_power():
    h = hw.load(REPO_ROOT / "examples" / "designs" / "hybrid_hexa_headline.toml")
    assert h.parts["generator"].continuous_power == pytest.approx(2500.0)
    o = SizingOptions()
    assert h.parts["engine"].max_power == pytest.approx(2500.0 / o.conversion_efficiency / o.engine_continuous_fraction)


def _design(**change):
    d = {"propulsor": "KDE8218XF-120 + KDE-CF305-DP @ 53.9 V", "rotors": 6,
         "battery": "SLS XTRON 5000mAh 14S1P 51.8V 30C/60C", "engine": "RCV DF70", "generator": "KDE10218XF-105",
         "fuel_kg": 3.0, "payload_kg": 2.0}
    return {"design": {**d, **change}}


def test_mismatched_bus_names_battery_propulsor_and_voltages():
    with pytest.raises(hw.HardwareError, match=r"battery 'SLS XTRON.*14S bus of 51.8 V.*propulsor 'KDE13218XF-105.*rated at 23.1 V"):
        hw.load(_design(propulsor="KDE13218XF-105 + KDE-CF355-DP @ 23.1 V"))


def test_mismatched_generator_speed_names_both_parts_and_speeds():
    with pytest.raises(hw.HardwareError, match=r"generator 'AXI 5330/18' needs \d+ rpm.*engine 'RCV DF70' runs best at \d+ rpm"):
        hw.load(_design(generator="AXI 5330/18"))


def test_isa_pressure_and_lapse_against_the_standard_table():
    assert atmosphere.pressure(2000.0) == pytest.approx(79495.0, rel=1e-4)  # ISA table, 2000 m
    assert atmosphere.power_lapse(0.0) == pytest.approx(1.0)
    assert atmosphere.power_lapse(2000.0, 20.0) == pytest.approx(79495.0 / 101325.0 * math.sqrt(288.15 / 295.15), rel=1e-4)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.floats(0.0, 11000.0))
def test_density_altitude_of_a_standard_day_is_the_altitude(h):
    assert atmosphere.density_altitude(h) == pytest.approx(h, abs=1e-6 * (1 + h))


@pytest.mark.parametrize("kwargs, field", [({"altitude": 12000.0}, "altitude_m"), ({"temperature_offset": 55.0},
                                                                                 "temperature_offset_k")])
def test_atmosphere_outside_the_model_is_refused(kwargs, field):
    with pytest.raises(ValueError, match=field):
        hw.load(DESIGN, **kwargs)


@settings(max_examples=6, deadline=None, derandomize=True)
@given(st.floats(0.0, 3000.0), st.floats(-20.0, 30.0), st.floats(1.0, 15.0))
def test_hotter_air_needs_more_hover_power_and_lapses_the_engine(altitude, offset, hotter):
    base = {"altitude_m": altitude, "temperature_offset_k": offset}
    hot = {**base, "temperature_offset_k": offset + hotter}
    from hybriddesign.sizing.headline import evaluate_design
    cool, warm = (evaluate_design({**_design(), "options": o}) for o in (base, hot))
    assert warm["hover_power_w"] > cool["hover_power_w"]
    assert warm["slacks"]["engine_power"] < cool["slacks"]["engine_power"]
    assert np.isfinite(warm["endurance_min"])


def test_headline_form_flies_hotter_air_with_more_power_and_a_lapsed_engine():
    headline = REPO_ROOT / "examples" / "designs" / "hybrid_hexa_headline.toml"
    cool, warm = (hw.load(headline, altitude=1000.0, temperature_offset=k) for k in (0.0, 20.0))
    assert warm.density == pytest.approx(atmosphere.air_density(1000.0, 20.0), rel=1e-12)
    assert warm.design["hover_power_w"] > cool.design["hover_power_w"]
    assert warm.parts["engine"].power_lapse < cool.parts["engine"].power_lapse < 1.0



def test_a_headline_design_flown_at_the_6000_m_ceiling_gets_its_derated_engine():
    """The sizing altitude path: the engine takes the air once (it was refused from about 4000 m)."""
    headline = REPO_ROOT / "examples" / "designs" / "hybrid_hexa_headline.toml"
    engine = hw.load(headline, altitude=6000.0).parts["engine"]
    assert engine.power_lapse == pytest.approx(atmosphere.power_lapse(6000.0), rel=1e-12)
    assert engine.ambient_pressure == pytest.approx(atmosphere.pressure(6000.0), rel=1e-12)


@pytest.mark.parametrize("name", ["KDE8218XF-120 + KDE-CF305-DP @ 53.9 V", "T-Motor MN4014-KV400 + T-Motor P17x5.8 @ 22.2 V"])
def test_derived_propulsor_draws_the_rows_power_at_its_test_points(name):
    from hybriddesign.models import propulsor as prop

    row = CATALOGUE.get("propulsors", name)
    p, _ = hw.propulsor_from_row(row)
    for pct in (50, 75, 100):
        speed = prop.hover_speed(p, float(row[f"thrust_{pct}pct_n"]))
        power = float(prop.drive_power(p, speed, prop.torque(p, speed)))
        assert power == pytest.approx(float(row[f"input_power_{pct}pct_w"]), rel=0.03), pct


@pytest.mark.parametrize("name", ["hybrid_hexa_headline", "battery_hexa_headline"])
def test_a_headline_design_without_a_propulsor_gets_one_that_draws_its_hover_power(name):
    from hybriddesign.models import propulsor as prop
    h = hw.load(REPO_ROOT / "examples" / "designs" / f"{name}.toml")
    p, frame = h.parts["propulsor"], h.parts["airframe"]
    speed = prop.hover_speed(p, h.design["take_off_mass_kg"] * 9.80665 / h.rotors)
    flown = h.rotors * float(prop.drive_power(p, speed, prop.torque(p, speed)))
    assert flown == pytest.approx(h.design["hover_power_w"], rel=0.02)  # the sizing's momentum theory, FM 0.7
    assert 0.0 < float(prop.steady_duty(p, speed, h.parts["bus"].nominal_voltage)) < 1.0
    assert frame.rotor_count == h.rotors and frame.thrust_constant == p.thrust_constant
    assert all(h.provenance[f"propulsor.{k}"].startswith("derived") for k in ("kv_rpm_per_v", "diameter_in", "mass_kg"))
