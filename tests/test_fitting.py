"""One-parameter fits of an omitted parameter to a thesis figure."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.identify.fitting import fit_factor


@given(st.floats(0.3, 15.0), st.floats(0.5, 3.0))
@settings(max_examples=40)
def test_fit_factor_inverts_a_monotone_figure(true_factor, power):
    figure = lambda f: f ** power  # noqa: E731  (a dip growing with a lag scale)
    found = fit_factor(figure, figure(true_factor))
    assert found == pytest.approx(true_factor, rel=2e-3)


def test_fit_factor_names_the_figure_and_its_range_when_out_of_reach():
    drop = lambda f: 100.0 / f  # noqa: E731  (400 rpm at 0.25 x, 6.25 rpm at 16 x)
    with pytest.raises(ValueError, match=r"speed_drop_rpm = 1 is not reached for factors 0.25..16 "
                                         r"\(speed_drop_rpm 400..6.25\)"):
        fit_factor(drop, 1.0, name="speed_drop_rpm")


def test_fit_factor_rejects_a_bad_bracket():
    with pytest.raises(ValueError, match="0 < low < high"):
        fit_factor(math.sqrt, 1.0, bracket=(0.0, 2.0))
