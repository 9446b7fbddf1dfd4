"""The mixed-integer sizing NLP is smooth: no hard switch in its graph, and its rounding is small."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from hybriddesign.models import vehicle
from hybriddesign.models.ops import count_nonsmooth
from hybriddesign.sizing import optimise
from hybriddesign.sizing.evaluate import candidate_figures
from hybriddesign.sizing.space import SizingSpace
from tests.test_sizing import OPTIONS, TABLES, single

CURVE = ((74.727, 135.528, 214.864), (981.0, 2573.0, 4880.0))  # KDE8218-CF305-46V


def nlp_counts(options):
    space = SizingSpace.from_tables(TABLES, rotor_counts=(4, 6), battery_series=(1, 2), fuel_masses=(0.5, 3.0),
                                    payloads=(1.0,))
    pb = optimise._formulate(space, options, "endurance", None)
    return count_nonsmooth(ca.Function("nlp", [pb.x], [ca.vertcat(pb.objective, *pb.slacks.values())]))


def test_sizing_nlp_graph_has_no_hard_switch():
    """Only the fmax and fabs of ops.softplus' overflow-safe form remain (a smooth function):
    one softplus per rounded corner, the curve knot of hover and peak power, the four
    segment clamps of the closed-form endurance (constant BSFC, part_load_fuel = 0) and the
    four smooth minima of margins (generator thermal, engine power, battery current over
    three generator limits); with the part-load fuel line (part_load_fuel = 1) the endurance is a
    quadrature of the hover power instead, one rounded knot per node."""
    assert nlp_counts(dataclasses.replace(OPTIONS, part_load_fuel=0)) == {"OP_FMAX": 10, "OP_FABS": 10}
    nodes = 2 + OPTIONS.quadrature_nodes + 4
    assert nlp_counts(dataclasses.replace(OPTIONS, part_load_fuel=1)) == {"OP_FMAX": nodes, "OP_FABS": nodes}


def test_exact_figures_keep_their_switches():
    """The counter sees hard switches: the exact figures (the exhaustive search's) have them."""
    fuel = ca.SX.sym("fuel")

    def counts(options):
        figures, slacks = candidate_figures({**single(), "fuel": fuel}, options)
        return count_nonsmooth(ca.Function("exact", [fuel], [ca.vertcat(figures["endurance"], *slacks.values())]))

    constant = counts(dataclasses.replace(OPTIONS, part_load_fuel=0))
    assert constant["OP_IF_ELSE_ZERO"] == 4 and constant["OP_FMIN"] == 6 and constant["OP_FMAX"] == 2
    part_load = counts(dataclasses.replace(OPTIONS, part_load_fuel=1))  # the curve's knot at each quadrature node, beside hover and peak power
    assert part_load["OP_IF_ELSE_ZERO"] == 2 * (2 + OPTIONS.quadrature_nodes) and part_load["OP_FMIN"] == 4


def test_rounded_curve_is_close_and_its_slope_continuous():
    thrust = np.linspace(20.0, 300.0, 2001)
    exact = vehicle.curve_power(thrust, *CURVE)
    smooth = vehicle.curve_power(thrust, *CURVE, corner=0.01)
    k1, k2 = vehicle.curve_exponents(*CURVE)
    log_error = np.abs(np.log(smooth / exact))
    assert log_error.max() <= abs(k2 - k1) * np.log(2) * 0.01 * (1 + 1e-9)
    far = np.abs(np.log(thrust / CURVE[0][1])) > 0.1
    assert log_error[far].max() < 1e-6
    t = ca.SX.sym("t")
    slope = ca.Function("slope", [t], [ca.gradient(vehicle.curve_power(t, *CURVE, corner=0.01), t)])
    below, above = (float(slope(CURVE[0][1] * (1 + e))) for e in (-1e-7, 1e-7))
    assert above == pytest.approx(below, rel=1e-5)


@pytest.mark.parametrize("take_off", [40.0, 82.0, 86.0, 95.0])
def test_rounded_endurance_split_is_close(take_off):
    """8 kg of fuel burnt below, across and above the knot (6 rotors at the 75 % thrust: 82.9 kg)."""
    n, fuel, per_joule = 6, 8.0, 673e-3 / 3.6e6 / 0.76
    thrusts, powers = CURVE
    exact = vehicle.hover_endurance(take_off, fuel, n, thrusts, powers, per_joule)
    smooth = vehicle.hover_endurance(take_off, fuel, n, thrusts, powers, per_joule, corner=0.01)
    assert smooth == pytest.approx(exact, rel=2e-4)


def test_least_margin_is_exact_and_its_rounding_conservative():
    """generator_thermal sustains max(climb, cruise): exactly the least of the two margins,
    and in the NLP a smooth minimum below it (stricter) by at most log(2) x corner."""
    exact, slacks = candidate_figures(single(), OPTIONS)
    capacity = 60.0 * exact["bus_voltage"]
    assert slacks["generator_thermal"] == capacity / max(exact["climb_power"], exact["cruise_power"]) - 1.0
    _, smooth = candidate_figures(single(), OPTIONS, corner=0.01)
    for name in ("generator_thermal", "engine_power", "battery_current"):
        assert slacks[name] - 2 * np.log(2) * 0.01 <= smooth[name] <= slacks[name] + 1e-12
