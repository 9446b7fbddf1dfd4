"""The mixed-integer sizing NLP is smooth: no hard switch in its graph, and its rounding is small."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from hybriddesign.models import vehicle
from hybriddesign.models.ops import count_nonsmooth
from hybriddesign.sizing import optimise
from hybriddesign.sizing.evaluate import candidate_figures, slack_margins, slack_value
from hybriddesign.sizing.space import SizingSpace
from tests.test_sizing import OPTIONS, TABLES, single

CURVE = ((74.727, 135.528, 214.864), (981.0, 2573.0, 4880.0))  # KDE8218-CF305-46V


def nlp_counts(options):
    space = SizingSpace.from_tables(TABLES, rotor_counts=(4, 6), battery_series=(1, 2), fuel_masses=(0.5, 3.0),
                                    payloads=(1.0,))
    pb = optimise._formulate(space, options, "endurance", None)
    return count_nonsmooth(ca.Function("nlp", [pb.x], [ca.vertcat(pb.objective, *pb.margins)]))


def test_sizing_nlp_graph_has_no_hard_switch():
    """Only the fmax and fabs of ops.softplus' overflow-safe form remain (a smooth function):
    one softplus per rounded corner, the curve knot of hover and peak power and the four
    segment clamps of the closed-form endurance; with an idle flow the endurance is a
    16-node quadrature of the hover power instead (16 + 2 knots)."""
    assert nlp_counts(OPTIONS) == {"OP_FMAX": 6, "OP_FABS": 6}
    assert nlp_counts(dataclasses.replace(OPTIONS, idle_fuel_flow=5e-5)) == {"OP_FMAX": 18, "OP_FABS": 18}


def test_exact_figures_keep_their_switches():
    """The counter sees hard switches: the exact figures (the exhaustive search's) have them."""
    fuel = ca.SX.sym("fuel")
    figures, slacks = candidate_figures({**single(), "fuel": fuel}, OPTIONS)
    counts = count_nonsmooth(ca.Function("exact", [fuel], [ca.vertcat(figures["endurance"], *slack_margins(slacks))]))
    assert counts["OP_IF_ELSE_ZERO"] == 4 and counts["OP_FMIN"] == 2 and counts["OP_FMAX"] == 2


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


def test_max_and_min_in_constraints_are_split_exactly():
    """generator_thermal sustains max(climb, cruise); its slack is the min of the two margins."""
    figures, slacks = candidate_figures(single(), OPTIONS)
    capacity = 60.0 * figures["bus_voltage"]
    sustained = max(figures["climb_power"], figures["cruise_power"])
    assert isinstance(slacks["generator_thermal"], tuple)
    assert slack_value(slacks["generator_thermal"]) == capacity / sustained - 1.0
