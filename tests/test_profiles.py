"""Load profiles: known values, CasADi and numpy agree, table input, errors."""

import casadi as ca
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybriddesign.sim import profiles


def test_step_and_ramp_values():
    s = profiles.step(1.0, 2.0, 5.0)
    np.testing.assert_array_equal(s(np.array([0.0, 0.999, 1.0, 3.0])), [2.0, 2.0, 5.0, 5.0])
    r = profiles.ramp(1.0, 3.0, 10.0, 20.0)
    np.testing.assert_allclose(r(np.array([0.0, 1.0, 2.0, 3.0, 9.0])), [10.0, 10.0, 15.0, 20.0, 20.0])


def test_piecewise_linear_interpolates_holds_and_steps():
    times, values = [0.0, 10.0, 10.0, 20.0], [100.0, 300.0, 50.0, 50.0]
    f = profiles.piecewise_linear(times, values)
    t = np.array([-5.0, 0.0, 5.0, 9.999, 10.0, 15.0, 30.0])
    np.testing.assert_allclose(f(t), [100.0, 100.0, 200.0, 299.98, 50.0, 50.0, 50.0])



def test_piecewise_linear_on_arrays_is_one_search_not_a_pass_per_knot(monkeypatch):
    """Numbers and arrays take one binary search of the knots (the sum of clipped ramps made a
    pass over all samples per knot); the values are the knots' own at the knots and the CasADi form's between."""
    calls = []
    for name in ("hard_min", "hard_max", "hard_where"):
        real = getattr(profiles.ops, name)
        monkeypatch.setattr(profiles.ops, name, lambda *a, _real=real, _name=name: calls.append(_name) or _real(*a))
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.0, 2.0, 400))
    times[100] = times[99]  # a step
    values = rng.uniform(-50.0, 50.0, times.size)
    f = profiles.piecewise_linear(times, values)
    t = np.concatenate([[times[0] - 1.0, -np.inf, np.inf], times, rng.uniform(times[0], times[-1], 2000)])
    y = f(t)
    assert calls == []
    at_knots = np.delete(np.arange(times.size), 99)  # at the repeated time: the value after the jump
    np.testing.assert_array_equal(y[3:3 + times.size][at_knots], values[at_knots])
    assert y[0] == y[1] == values[0] and y[2] == values[-1] and isinstance(f(1.5), float)
    s = ca.SX.sym("s")
    symbolic = ca.Function("f", [s], [f(s)])
    np.testing.assert_allclose(np.asarray(symbolic(ca.DM(t[3:]).T)).ravel(), y[3:], rtol=0, atol=1e-9)


def test_mission_power_from_a_table_and_scaled_to_current():
    table = pd.DataFrame({"time_s": [0.0, 60.0, 600.0], "power_w": [2000.0, 1500.0, 1500.0]})
    power = profiles.mission_power(table)
    assert power(30.0) == pytest.approx(1750.0)
    assert profiles.scaled(power, 1 / 48.0)(600.0) == pytest.approx(1500.0 / 48.0)
    with pytest.raises(KeyError, match="power_w"):
        profiles.mission_power({"time_s": [0.0, 1.0], "p": [1.0, 2.0]})


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 10), st.floats(-100, 100)), min_size=1, max_size=8),
       st.lists(st.floats(-5, 20), min_size=1, max_size=10))
def test_casadi_evaluation_equals_numpy(points, queries):
    """The same Signal evaluates on CasADi symbols (for optimal control) as on arrays."""
    points = sorted(points)
    f = profiles.piecewise_linear([p[0] for p in points], [p[1] for p in points])
    t = ca.SX.sym("t")
    symbolic = ca.Function("f", [t], [f(t)])
    for q in queries:
        assert float(symbolic(q)) == pytest.approx(float(f(np.array([q]))[0]), abs=1e-9)
    if len({p[0] for p in points}) == len(points):  # no steps: plain linear interpolation
        np.testing.assert_allclose(f(np.array(queries)), np.interp(queries, *zip(*points)), atol=1e-9)


def test_sample_shapes_constants_and_names_missing_channels():
    profile = {"a": 2.0, "b": profiles.step(1.0, 0.0, 1.0)}
    out = profiles.sample(profile, ["b", "a"], np.array([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(out, [[0.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    with pytest.raises(KeyError, match="'c'"):
        profiles.sample(profile, ["c"], np.array([0.0]))


@pytest.mark.parametrize("build", [
    lambda: profiles.ramp(2.0, 1.0, 0.0, 1.0),
    lambda: profiles.piecewise_linear([0.0, 2.0, 1.0], [0.0, 1.0, 2.0]),
    lambda: profiles.step(float("nan"), 0.0, 1.0),
    lambda: profiles.piecewise_linear([0.0, 1.0], [0.0]),
])
def test_bad_profiles_raise(build):
    with pytest.raises(ValueError):
        build()
