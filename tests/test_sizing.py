"""Sizing physics (models/vehicle.py), vectorised evaluation and the optimisers."""

import dataclasses

import casadi as ca
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from hybriddesign import presets
from hybriddesign.models import rectifier, vehicle
from hybriddesign.models.constants import GRAVITY as G
from hybriddesign.models.propulsor import air_density, momentum_hover_power
from hybriddesign.sizing import fuel_line, optimise
from hybriddesign.sizing.evaluate import (
    SizingOptions, blocks, candidate_figures, constraint_names, design, evaluate, evaluate_block, prepared_fields,
)
from hybriddesign.sizing.optimise import (
    MixedIntegerResult, coarse_screen, exhaustive_search, mixed_integer_search, warm_started_search,
)
from hybriddesign.sizing.pareto import pareto_front, pareto_mask, pareto_search
from hybriddesign.sizing.space import SizingSpace

# A few real rows (KDE Direct test tables and the thesis hardware, as in the catalogue).
PROPULSORS = pd.DataFrame({
    "name": ["KDE7215-CF275DP-46V", "KDE8218-CF305-46V", "KDE10218-CF305-46V", "KDE8218-CF305-23V", "KDE7215-CF275TPHex-23V"],
    "prop_diameter_in": [27.5, 30.5, 30.5, 30.5, 27.5],
    "voltage_v": [46.2, 46.2, 46.2, 23.1, 23.1],
    "thrust_50pct_n": [52.269, 74.727, 71.294, 24.713, 25.007],
    "input_power_50pct_w": [657, 981, 913, 182, 221],
    "thrust_75pct_n": [102.185, 135.528, 130.134, 47.66, 48.347],
    "input_power_75pct_w": [1910, 2573, 2166, 472, 618],
    "thrust_100pct_n": [142.883, 214.864, 195.545, 77.374, 73.354],
    "input_power_100pct_w": [3648, 4880, 3815, 926, 1179],
    "mass_kg": [0.641, 0.919, 1.17, 0.919, 0.813],
    "max_current_a": [85, 110, 142, 110, 85],
})
BATTERIES = pd.DataFrame({
    "name": ["Tattu 6S 10000 25C", "Gens ace 6S 5000 60C", "Tattu 12S 10000 30C"],
    "cells_series": [6, 6, 12], "capacity_mah": [10000, 5000, 10000], "c_rating": [25, 60, 30],
    "mass_kg": [1.39, 0.755, 2.826],
})
ENGINES = pd.DataFrame({
    "name": ["Zenoah G320RC", "RCV DF70"], "max_power_w": [2400, 3855], "max_power_speed_rpm": [np.nan, 7698],
    "max_torque_nm": [2.0, np.nan], "mass_kg": [3.17, 3.52], "bsfc_g_per_kwh": [673, 316.2],
})
GENERATORS = pd.DataFrame({
    "name": ["MTO6374-170", "KDE7215XF-135", "KDE8218XF-120"], "kv_rpm_per_v": [169.8, 135, 120],
    "max_current_a": [65, 85, 110], "continuous_current_a": [60, np.nan, np.nan],
    "max_power_w": [3550, 4405, 3250], "mass_kg": [0.83, 0.555, 0.76], "resistance_ohm": [0.04068, 0.057, 0.037],
    "inductance_h": [40.43e-6, np.nan, np.nan], "pole_pairs": [7, np.nan, np.nan],
})
TABLES = {"propulsor": PROPULSORS, "battery": BATTERIES, "engine": ENGINES, "generator": GENERATORS}
OPTIONS = SizingOptions(speed_tolerance=0.3, generator_continuous_fraction=0.6)


def space(**choices):
    base = dict(rotors=(4, 6, 8), battery_series=(1, 2), fuel_masses=np.linspace(0.5, 3.0, 11), payloads=(1.0,))
    base.update(choices)
    rotor_counts = base.pop("rotors")
    return SizingSpace.from_tables(TABLES, rotor_counts=rotor_counts, **base)


def single(**fields):
    """Field values of one hand-made candidate (SI)."""
    v = dict(diameter=0.7747, prop_voltage=46.2, thrust_50=74.727, thrust_75=135.528, thrust_100=214.864,
             power_50=981.0, power_75=2573.0, power_100=4880.0, prop_mass=0.919, esc_current=110.0,
             prop_price=np.nan, rotors=6.0, cells=6.0, series=2.0, parallel=1.0, capacity=36000.0, c_rate=25.0,
             battery_mass=1.39, battery_price=np.nan, engine_power=2400.0, engine_speed=1080.0,
             engine_mass=3.17, bsfc=673e-3 / 3.6e6, engine_price=np.nan,
             generator_emf_offset=-0.74, generator_emf_slope=0.0537038, generator_resistance_offset=0.04468,
             generator_resistance_slope=1.35127e-4, generator_current=65.0, generator_continuous_current=60.0, generator_power=3550.0,
             generator_mass=0.83, generator_price=np.nan, fuel=1.5, payload=2.0,
             propulsor_known=1.0, battery_known=1.0, engine_known=1.0, generator_known=1.0,
             propulsor_priced=0.0, battery_priced=0.0, engine_priced=0.0, generator_priced=0.0,
             **fuel_line.sizing_fields(2400.0, 673e-3 / 3.6e6))
    v.update(fields)
    return v


# --- mass closure (eq. 3.3) ---------------------------------------------------------------

def test_mass_closure_analytic():
    o = SizingOptions(frame_base_mass=1.2, frame_fraction=0.2, avionics_mass=0.4, power_unit_mass=0.5,
                      fuel_system_fraction=0.1)
    v = single()
    figures, _ = candidate_figures(v, o)
    m = figures["take_off_mass"]
    parts = (6 * 0.919 + 0.4 + 2.0 + (3.17 + 0.83 + 0.5 + 1.5 * 1.1 + 2 * 1.39))
    frame = 1.2 + 0.2 * m
    assert m == pytest.approx(frame + parts, rel=1e-12)  # eq. 3.3 closes
    assert m == pytest.approx((1.2 + parts) / 0.8, rel=1e-12)


def test_thrust_per_rotor_eq_3_5_3_6():
    assert vehicle.thrust_per_rotor(12.0, 6, 2.0) == pytest.approx(2 * 12 * G / 6)


# --- power curves -------------------------------------------------------------------------

def test_curve_passes_through_points_and_is_momentum_exact():
    t, p = (74.727, 135.528, 214.864), (981.0, 2573.0, 4880.0)
    assert np.allclose(vehicle.curve_power(np.array(t), t, p), p, rtol=1e-12)
    d, rho, fm = 0.7747, 1.225, 0.7
    mt = tuple(momentum_hover_power(np.array(t), d, rho, fm))
    thrust = np.linspace(10.0, 300.0, 50)
    assert np.allclose(vehicle.curve_power(thrust, t, mt), momentum_hover_power(thrust, d, rho, fm), rtol=1e-12)


def test_momentum_fallback_fills_missing_curve_and_tracks_measured_one():
    """FM x drive efficiency fitted at 50 % throttle of a measured KDE 30.5 in set predicts
    its 75 % point within 8 % (the T^1.5 law); a row without a curve gets the fallback."""
    row = PROPULSORS.iloc[1]
    d = row.prop_diameter_in * 0.0254
    rho = air_density(0.0)
    ideal = momentum_hover_power(np.array([row.thrust_50pct_n, row.thrust_75pct_n]), d, rho, 1.0)
    fm_eta = ideal[0] / row.input_power_50pct_w
    assert ideal[1] / fm_eta == pytest.approx(row.input_power_75pct_w, rel=0.08)
    missing = PROPULSORS.copy()
    missing.loc[1, ["input_power_50pct_w", "input_power_75pct_w", "input_power_100pct_w"]] = np.nan
    sp = SizingSpace.from_tables({**TABLES, "propulsor": missing})
    o = SizingOptions(figure_of_merit=0.7, drive_efficiency=0.8)
    v = prepared_fields(sp.axis("propulsor"), o)
    expected = momentum_hover_power(row.thrust_75pct_n, d, rho, 0.7) / 0.8
    assert v["power_75"][1] == pytest.approx(expected, rel=1e-12)
    assert v["power_75"][0] == PROPULSORS.input_power_75pct_w[0]


def test_climb_ratio_is_one_at_hover_and_grows():
    assert vehicle.climb_power_ratio(100.0, 0.7, 1.2, 0.0) == pytest.approx(1.0)
    assert vehicle.climb_power_ratio(100.0, 0.7, 1.2, 3.0) > vehicle.climb_power_ratio(100.0, 0.7, 1.2, 1.0) > 1


def test_cruise_ratio_limits():
    """No drag: 1 at V = 0, falling towards v_h / V at speed (induced power only); with
    drag the parasite term rho V^3 f / 2 / (W v_h) is added."""
    t, d, rho = 100.0, 0.7, 1.2
    vh = np.sqrt(t / (2 * rho * np.pi * d * d / 4))
    assert vehicle.cruise_power_ratio(t, d, rho, 0.0, 0.0, 600.0) == pytest.approx(1.0)
    assert vehicle.cruise_power_ratio(t, d, rho, 60.0, 0.0, 600.0) == pytest.approx(vh / 60.0, rel=1e-3)
    extra = 0.5 * rho * 10.0**3 * 0.05 / (600.0 * vh)
    gap = vehicle.cruise_power_ratio(t, d, rho, 10.0, 0.05, 600.0) - vehicle.cruise_power_ratio(t, d, rho, 10.0, 0, 600.0)
    assert gap == pytest.approx(extra, rel=1e-12)


# --- endurance with fuel burn-off ---------------------------------------------------------

def _ode_endurance(rate, m0, fuel):
    event = lambda t, m: m[0] - (m0 - fuel)  # noqa: E731
    event.terminal = True
    sol = solve_ivp(lambda t, m: [-rate(m[0])], (0.0, 1e6), [m0], events=event, rtol=1e-10, atol=1e-12)
    return sol.t_events[0][0]


@pytest.mark.parametrize("m0,fuel", [(18.0, 3.0), (40.0, 12.0), (12.0, 0.5)])
def test_closed_form_endurance_matches_ode(m0, fuel):
    """On the low curve segment (hover thrust below the 75 % point); rtol 1e-3 as briefed."""
    t, p, n, fpj = (74.727, 135.528, 214.864), (981.0, 2573.0, 4880.0), 6, 673e-3 / 3.6e6 / 0.76
    rate = lambda m: fpj * n * vehicle.curve_power(m * G / n, t, p)  # noqa: E731
    closed = vehicle.hover_endurance(m0, fuel, n, t, p, fpj)
    assert closed == pytest.approx(_ode_endurance(rate, m0, fuel), rel=1e-3)


def test_endurance_across_the_curve_knot_matches_ode():
    t, p, n, fpj = (74.727, 135.528, 214.864), (981.0, 2573.0, 4880.0), 4, 673e-3 / 3.6e6 / 0.76
    knot = n * t[1] / G  # 55.3 kg: burn from above to below it
    rate = lambda m: fpj * n * vehicle.curve_power(m * G / n, t, p)  # noqa: E731
    closed = vehicle.hover_endurance(knot + 4.0, 8.0, n, t, p, fpj)
    assert closed == pytest.approx(_ode_endurance(rate, knot + 4.0, 8.0), rel=1e-3)


def test_quadrature_with_idle_flow_matches_ode():
    t, p, n = (74.727, 135.528, 214.864), (981.0, 2573.0, 4880.0), 6
    rate = lambda m: vehicle.fuel_flow(n * vehicle.curve_power(m * G / n, t, p), 673e-3 / 3.6e6, 0.76, 5e-5)  # noqa
    assert vehicle.endurance_quadrature(rate, 20.0, 4.0, 16) == pytest.approx(_ode_endurance(rate, 20.0, 4.0), rel=1e-3)


def test_fuel_flow_matches_thesis_at_1500_w():
    """Thesis sec. 6.2.1: about 30 ml/min at 1500 W electrical; with the G320RC's BSFC
    (673 g/kWh), conversion efficiency 0.76 (1500 W / 1980 W) and 0.74 kg/l: within 3 %."""
    flow = vehicle.fuel_flow(1500.0, 673e-3 / 3.6e6, SizingOptions().conversion_efficiency)
    assert flow / 0.74e3 * 1e6 * 60 == pytest.approx(30.0, rel=0.03)


@settings(max_examples=40, deadline=None)
@given(fuel=st.floats(0.1, 5.0), payload=st.floats(0.0, 5.0))
def test_burn_off_beats_constant_mass_estimate(fuel, payload):
    """Power falls as fuel burns, so the endurance exceeds fuel / (flow at take-off mass)."""
    v = single(fuel=fuel, payload=payload)
    figures, _ = candidate_figures(v, OPTIONS)
    idle, marginal = fuel_line.line(v, OPTIONS.part_load_fuel)
    flow = vehicle.fuel_flow(figures["hover_power"], marginal, OPTIONS.conversion_efficiency, idle)
    constant_mass = OPTIONS.usable_fuel_fraction * fuel / flow
    assert figures["endurance"] > constant_mass


def test_battery_only_variant_is_energy_over_hover_power():
    v = single()
    figures, _ = candidate_figures(v, OPTIONS)
    source = 3.17 + 0.83 + OPTIONS.power_unit_mass + 1.5 * (1 + OPTIONS.fuel_system_fraction) + 2 * 1.39
    energy = source / 1.39 * 36000.0 * 6 * 3.7 * OPTIONS.soc_window * (1 - OPTIONS.battery_reserve)
    assert figures["battery_only_endurance"] == pytest.approx(energy / figures["hover_power"], rel=1e-12)


# --- constraints and evaluation -----------------------------------------------------------

def test_design_that_cannot_hover_reports_the_failing_constraint():
    d = design(space(payloads=(150.0,)), OPTIONS, 0)
    assert not d.feasible
    assert d.failing == "hover"
    assert d.slacks["hover"] < 0
    assert d.to_dict()["failing"] == "hover"


def test_wrong_bus_voltage_fails_the_voltage_match():
    sp = space().subset(propulsor=[1], battery=[0], battery_series=[0])  # 46.2 V set on a 22.2 V pack
    d = design(sp, OPTIONS, 0)
    assert d.failing == "bus_voltage_low"


def test_generator_speed_inverts_the_generator_rectifier_model():
    """The speed match solves rectifier.generator_rectifier_dc itself: at the returned speed
    that model gives the asked bus voltage at the asked current (vectorised)."""
    gen = presets.load("generator", "maytech-mto6374-170")
    rect = presets.load("rectifier", "three-phase-schottky-bridge")
    source = vehicle.dc_source_line(gen, rect)
    voltage, current = np.array([44.4, 49.8, 50.0]), np.array([[5.0], [30.0], [60.0]])
    speed = vehicle.generator_speed_for_voltage(source, voltage, current)
    assert speed.shape == (3, 3) and np.all(speed > 0)
    assert np.allclose(rectifier.generator_rectifier_dc(gen, rect, speed, current)["voltage"], voltage, rtol=1e-12)


def test_thesis_power_unit_reaches_the_thesis_speed():
    """Thesis sec. 6.2 (fig. 6.14): at low load (about 12 A, bus near 50 V) the G320RC + MTO6374-170
    unit runs 'around 10000 rpm'; the DC equivalent with the bridge drop gives it within 10 %.
    (At 30-35 A the thesis reports 13500-14000 rpm, which this drop does not reach: about 10100 rpm.)"""
    source = vehicle.dc_source_line(presets.load("generator", "maytech-mto6374-170"),
                                    presets.load("rectifier", "three-phase-schottky-bridge"))
    rpm = vehicle.generator_speed_for_voltage(source, 50.0, 12.0) * 30 / np.pi
    assert rpm == pytest.approx(10000.0, rel=0.10)


def test_thesis_power_unit_passes_the_speed_match_at_the_default_tolerance():
    """Zenoah G320RC (best speed 0.9 x 2400 W / 2 N m = 10313 rpm) with the MTO6374-170 on a 12S bus
    held at 49.8 V: the speed needed at the hover current is within the default 10 %. KV x nominal
    bus (169.8 x 44.4 V = 7539 rpm, the match without the drop) was not."""
    o = SizingOptions(generator_continuous_fraction=0.6)
    sp = space(rotors=(6,), battery_series=(1,), fuel_masses=(1.5,)).subset(propulsor=[1], battery=[2], engine=[0],
                                                                             generator=[0])
    d = design(sp, o, 0)
    best_rpm = o.best_speed_fraction * 2400.0 / 2.0 * 30 / np.pi
    assert d.slacks["generator_speed_low"] >= 0 and d.slacks["generator_speed_high"] >= 0
    assert d.figures["generator_speed"] * 30 / np.pi == pytest.approx(best_rpm, rel=o.speed_tolerance)
    assert 169.8 * 12 * o.cell_voltage / best_rpm < 1 - o.speed_tolerance


def test_generator_without_inductance_gets_the_thesis_time_constant():
    o = SizingOptions()
    v = prepared_fields(space().axis("generator"), o)
    resistance, pole_pairs = GENERATORS.resistance_ohm[1:].to_numpy(), o.generator_pole_pairs
    commutation = 3 * pole_pairs * (o.generator_time_constant * resistance / 2) / np.pi  # 3 p L_s / pi
    assert np.allclose(v["generator_resistance_slope"][1:], commutation, rtol=1e-12)
    assert v["generator_resistance_slope"][0] == pytest.approx(3 * 7 * 40.43e-6 / 2 / np.pi, rel=1e-12)
    assert np.allclose(v["generator_resistance_offset"], GENERATORS.resistance_ohm + 2 * 0.002, rtol=1e-12)


def test_block_chunking_does_not_change_results():
    sp = space()
    one = evaluate(sp, OPTIONS)
    o = OPTIONS
    parts = [evaluate_block(b, o)[0]["endurance"] for b in blocks(sp, o, chunk=50)]
    assert np.allclose(np.concatenate(parts), one["endurance"].to_numpy(), equal_nan=True)
    assert len(one) == sp.size
    i = 1234
    assert design(sp, o, i).figures["endurance"] == pytest.approx(one["endurance"][i])
    assert (one["failing"] == "").to_numpy().tolist() == one["feasible"].tolist()


def test_options_reject_bad_values_with_the_field_name():
    with pytest.raises(ValueError, match="frame_fraction"):
        SizingOptions(frame_fraction=1.2)
    with pytest.raises(ValueError, match="gear_ratio_max"):
        SizingOptions(gear_ratio_min=2.0, gear_ratio_max=1.0)


def test_same_physics_on_casadi_symbols():
    v = single()
    sym = ca.SX.sym("fuel")
    figures, slacks = candidate_figures({**v, "fuel": sym}, OPTIONS)
    f = ca.Function("f", [sym], [figures["endurance"], ca.vertcat(*slacks.values())])
    num_fig, num_slack = candidate_figures(v, OPTIONS)
    e, s = f(1.5)
    assert float(e) == pytest.approx(num_fig["endurance"], rel=1e-12)
    assert np.allclose(np.asarray(s).ravel(), list(num_slack.values()), rtol=1e-12)


def priced_space(**prices):
    """The test space with ``price_usd`` columns: ``prices`` maps a role to its rows' prices (NaN: none)."""
    tables = {role: table.assign(price_usd=prices.get(role, np.full(len(table), np.nan)))
              for role, table in TABLES.items()}
    return SizingSpace.from_tables(tables, rotor_counts=(6, 8), battery_series=(1, 2),
                                   fuel_masses=np.linspace(0.5, 3.0, 6), payloads=(1.0,))


ALL_PRICED = {"propulsor": [600.0, 800.0, 900.0, 700.0, 650.0], "battery": [250.0, 120.0, 500.0],
              "engine": [400.0, 1500.0], "generator": [300.0, 250.0, 280.0]}


def test_cost_is_the_sum_of_the_chosen_parts_prices():
    sp = priced_space(**ALL_PRICED)
    table = evaluate(sp, OPTIONS)
    row = table.iloc[777]
    prices = {role: dict(zip(TABLES[role]["name"], ALL_PRICED[role])) for role in ALL_PRICED}
    expected = (row.rotors * prices["propulsor"][row.propulsor] + row.battery_series * prices["battery"][row.battery]
                + prices["engine"][row.engine] + prices["generator"][row.generator])
    assert row.cost == pytest.approx(expected, rel=1e-12)
    assert (table.priced_parts == 4).all() and table.cost.notna().all()


def test_a_part_without_a_price_makes_the_cost_missing_not_zero():
    engines = [400.0, np.nan]  # RCV DF70 unpriced
    table = evaluate(priced_space(**{**ALL_PRICED, "engine": engines}), OPTIONS)
    unpriced = table.engine == "RCV DF70"
    assert table.cost[unpriced].isna().all() and (table.priced_parts[unpriced] == 3).all()
    assert table.cost[~unpriced].notna().all() and (table.priced_parts[~unpriced] == 4).all()
    d = design(priced_space(), OPTIONS, 0)
    assert np.isnan(d.figures["cost"]) and d.to_dict()["priced_parts"] == 0


def test_pareto_front_by_cost_leaves_out_and_counts_the_unpriced_designs():
    sp = priced_space(**{**ALL_PRICED, "engine": [400.0, np.nan]})
    table = evaluate(sp, OPTIONS)
    feasible = table[table.feasible]
    front = pareto_search(sp, OPTIONS, ["endurance", "cost"])
    assert front.attrs["feasible"] == len(feasible) > 0
    assert front.attrs["missing"] == {"endurance": 0, "cost": int(feasible.cost.isna().sum())} and \
        front.attrs["missing"]["cost"] > 0
    assert len(front) > 0 and front.cost.notna().all()
    assert sorted(front["index"]) == sorted(pareto_front(table, ["endurance", "cost"])["index"])
    unpriced = pareto_search(priced_space(), OPTIONS, ["endurance", "cost"])
    assert len(unpriced) == 0 and unpriced.attrs["missing"]["cost"] == unpriced.attrs["feasible"] > 0


# --- optimisers ---------------------------------------------------------------------------

def test_exhaustive_search_counts_failures_and_ranks():
    sp = space()
    result = exhaustive_search(sp, OPTIONS, top_k=3, chunk=300)
    table = evaluate(sp, OPTIONS)
    assert result.candidates == sp.size
    assert result.feasible == int(table["feasible"].sum()) > 0
    assert result.failures == table.loc[~table["feasible"], "failing"].value_counts().to_dict()
    best = table[table["feasible"]].sort_values("endurance", ascending=False)
    assert [d.figures["endurance"] for d in result.best] == pytest.approx(best["endurance"][:3].tolist())


def test_exhaustive_and_mixed_integer_agree():
    """Same parts; the continuous fuel optimum (engine power binding near 5.1 kg) lies
    within one grid step (0.05 kg) of the grid's and is at least as good."""
    sp = space(fuel_masses=np.linspace(0.5, 8.0, 151), rotors=(6, 8))
    exhaustive = exhaustive_search(sp, OPTIONS, top_k=1).best[0]
    assert 0.5 < exhaustive.fuel_mass < 8.0
    mip = mixed_integer_search(sp, OPTIONS)
    assert mip.success, mip.status
    d = mip.design
    choice = lambda x: (x.propulsor, x.rotors, x.battery, x.battery_series, x.engine, x.generator)  # noqa: E731
    assert choice(d) == choice(exhaustive)
    assert d.feasible
    assert abs(d.fuel_mass - exhaustive.fuel_mass) <= 0.05 + 1e-9
    assert d.figures["endurance"] == pytest.approx(exhaustive.figures["endurance"], rel=0.01)
    assert d.figures["endurance"] >= exhaustive.figures["endurance"] * (1 - 1e-6)


def test_warm_started_search_agrees_with_exhaustive_and_improves_on_its_start():
    """The coarse screen (3 fuel points) gives the start; bonmin moves the fuel off the coarse grid to
    the exhaustive optimum of the fine grid (within one step, at least as good)."""
    sp = space(fuel_masses=np.linspace(0.5, 8.0, 151), rotors=(6, 8))
    exhaustive = exhaustive_search(sp, OPTIONS, top_k=1).best[0]
    screened, coarse = coarse_screen(sp, OPTIONS, top_k=5, fuel_points=3)
    assert {d.fuel_mass for d in coarse.best} <= {0.5, 4.25, 8.0}
    assert len(screened.axis("fuel_mass")) == 151 and screened.axis("battery_series").labels == ("1", "2")
    assert set(screened.axis("propulsor").labels) == {d.propulsor for d in coarse.best}
    warm = warm_started_search(sp, OPTIONS, top_k=5, fuel_points=3)
    assert warm.success, warm.status
    d = warm.design
    choice = lambda x: (x.propulsor, x.rotors, x.battery, x.battery_series, x.engine, x.generator)  # noqa: E731
    assert choice(d) == choice(exhaustive) and d.feasible
    assert abs(d.fuel_mass - exhaustive.fuel_mass) <= 0.05 + 1e-9
    assert d.figures["endurance"] >= exhaustive.figures["endurance"] * (1 - 1e-6)
    assert d.figures["endurance"] > 1.05 * coarse.best[0].figures["endurance"]
    assert 0 < warm.coarse_seconds < warm.seconds


def test_warm_started_search_keeps_the_coarse_design_when_bonmin_gives_none(monkeypatch):
    sp = space(rotors=(6, 8))
    none = MixedIntegerResult(None, "INFEASIBLE", False, 0.0, "endurance")
    monkeypatch.setattr(optimise, "mixed_integer_search", lambda *args, **kwargs: none)
    warm = warm_started_search(sp, OPTIONS, top_k=3)
    coarse = coarse_screen(sp, OPTIONS, top_k=3)[1].best[0]
    assert warm.status == "INFEASIBLE (coarse-search design kept: bonmin's was none)" and not warm.success
    assert warm.design.figures["endurance"] == pytest.approx(coarse.figures["endurance"], rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6), st.integers(0, 6)), min_size=1, max_size=40))
def test_pareto_mask_is_exactly_the_non_dominated_set(points):
    values = np.array(points, dtype=float)
    keep = pareto_mask(values)
    dominated = lambda p: np.any(np.all(values <= p, axis=1) & np.any(values < p, axis=1))  # noqa: E731
    for p, k in zip(values, keep):
        assert k == (not dominated(p))


def test_pareto_front_of_the_space_is_non_dominated_and_streamed_alike():
    sp = space(payloads=(0.5, 2.0, 4.0))
    table = evaluate(sp, OPTIONS)
    objectives = ["endurance", "payload", "take_off_mass"]
    front = pareto_front(table, objectives)
    assert front["feasible"].all() and len(front) > 0
    streamed = pareto_search(sp, OPTIONS, objectives, chunk=500)
    assert sorted(streamed["index"]) == sorted(front["index"])
    feas = table[table["feasible"]]
    for _, row in front.iterrows():
        better = ((feas["endurance"] >= row.endurance) & (feas["payload"] >= row.payload)
                  & (feas["take_off_mass"] <= row.take_off_mass))
        strictly = ((feas["endurance"] > row.endurance) | (feas["payload"] > row.payload)
                    | (feas["take_off_mass"] < row.take_off_mass))
        assert not (better & strictly).any()


def test_design_to_dict_has_edge_units():
    d = design(space(), OPTIONS, 0)
    out = d.to_dict()
    assert out["endurance_min"] == pytest.approx(d.figures["endurance"] / 60)
    assert out["battery_energy_wh"] == pytest.approx(d.figures["battery_energy"] / 3600)
    assert set(constraint_names(OPTIONS)) == {k[len("slack_"):] for k in out if k.startswith("slack_")}
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.rotors = 8


def test_thesis_energy_density_estimate_eq_3_1_and_3_2():
    """12.88 kWh/kg x 0.2 x 0.7 = 1.8 kWh/kg, 5.1 times a 0.35 kWh/kg LiPo (thesis eq. 3.1-3.2)."""
    from hybriddesign.models.params import to_si
    from hybriddesign.models.vehicle import hybrid_specific_energy

    electric = hybrid_specific_energy(to_si(12.88, "kwh_per_kg"), 0.2, 0.7)
    assert electric / 3.6e6 == pytest.approx(1.8, abs=0.01)
    assert electric / to_si(0.35, "kwh_per_kg") == pytest.approx(5.1, abs=0.06)
