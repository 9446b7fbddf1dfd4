"""powertrain.linear and powertrain.discretise on systems with a known answer."""

import math

import casadi as ca
import numpy as np
import pytest

from hybriddesign.powertrain import discretise, linear
from hybriddesign.powertrain.plant import SteadyState, assemble


def mass_spring(k=4.0, c=0.4, m=2.0):
    """x'' = (F - c x' - k x) / m; output the position."""

    def equations(x, u, d):
        return {"pos": x["vel"], "vel": (u["force"] + d["push"] - c * x["vel"] - k * x["pos"]) / m}, {"pos": x["pos"]}

    return assemble("mass_spring", ["pos", "vel"], ["force"], ["push"], equations)


def rest(plant):
    return SteadyState(dict.fromkeys(plant.states, 0.0), {"force": 0.0}, {"push": 0.0}, {"pos": 0.0})


def test_transfer_function_is_the_analytic_one():
    plant = mass_spring()
    num, den = linear.transfer_function(linear.linearise(plant, rest(plant)), plant, "force", "pos")
    # 1 / (m s^2 + c s + k) = 0.5 / (s^2 + 0.2 s + 2), ascending powers of s
    np.testing.assert_allclose(den, [2.0, 0.2, 1.0], rtol=1e-12)
    np.testing.assert_allclose(num, [0.5, 0.0, 0.0], atol=1e-12)


def test_zero_order_hold_matches_the_exact_response():
    plant = mass_spring()
    lin = linear.discretise(linear.linearise(plant, rest(plant)), 0.1)
    # a constant force F held from rest: x(t) = F/k (1 - e^{-a t}(cos w t + a/w sin w t))
    a, w = 0.1, math.sqrt(2.0 - 0.01)
    t = 0.1
    exact = 0.25 * (1 - math.exp(-a * t) * (math.cos(w * t) + a / w * math.sin(w * t)))
    assert lin.B[0, 0] == pytest.approx(exact, rel=1e-10)
    np.testing.assert_allclose(lin.E, lin.B, rtol=1e-14)  # the push enters like the force
    with pytest.raises(ValueError, match="already discrete"):
        linear.discretise(lin, 0.1)


@pytest.mark.parametrize("method, order", [("backward_euler", 1), ("radau2", 3)])
def test_implicit_steps_converge_at_their_order(method, order):
    plant = mass_spring()
    x0 = np.array([1.0, 0.0])
    errors = []
    for n in (20, 40, 80):
        step = discretise.newton_step(plant, method, 1.0 / n, 4)
        x, dx = x0, np.zeros(2)
        for _ in range(n):
            x_next, res = step(x, 0.0, [], 0.0, dx)
            x_next = np.asarray(x_next).ravel()
            assert float(res) < 1e-12
            x, dx = x_next, x_next - x
        errors.append(x)
    exact = _exact(1.0)
    e = [np.max(np.abs(x - exact)) for x in errors]
    rates = [math.log2(e[i] / e[i + 1]) for i in range(2)]
    assert all(abs(r - order) < 0.3 for r in rates), rates


def _exact(t, k=4.0, c=0.4, m=2.0):
    a, w = c / (2 * m), math.sqrt(k / m - (c / (2 * m)) ** 2)
    pos = math.exp(-a * t) * (math.cos(w * t) + a / w * math.sin(w * t))
    vel = -math.exp(-a * t) * (a * a + w * w) / w * math.sin(w * t)
    return np.array([pos, vel])


def test_rk4_and_collocation_reach_their_accuracy():
    plant = mass_spring()
    rk4 = discretise.rk4_step(plant, 0.01)
    x = np.array([1.0, 0.0])
    for _ in range(100):
        x = np.asarray(rk4(x, 0.0, [], 0.0)).ravel()
    assert np.max(np.abs(x - _exact(1.0))) < 1e-9
    col = discretise.collocation(plant, 0.1, degree=3)
    x0 = ca.DM([1.0, 0.0])
    opti = ca.Opti()
    X = opti.variable(2, 3)
    defects, x_end = col.defects(x0, X, 0.0, [], 0.0)
    opti.subject_to(defects == 0)
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
    sol = opti.solve()
    np.testing.assert_allclose(np.asarray(sol.value(x_end)).ravel(), _exact(0.1), atol=1e-8)


def test_bad_arguments_are_named():
    plant = mass_spring()
    with pytest.raises(ValueError, match="method = 'rk9'"):
        discretise.implicit_residual(plant, "rk9", 0.1)
    with pytest.raises(ValueError, match="scheme = 'gauss'"):
        discretise.collocation(plant, 0.1, scheme="gauss")
