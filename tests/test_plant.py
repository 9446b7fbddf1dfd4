"""Plant assembly, steady state and linearisation on a system with a known answer."""

import numpy as np
import pytest

from hybriddesign.powertrain.linear import linearise
from hybriddesign.powertrain.plant import assemble, steady_state


def _tank():
    # dh/dt = (q_in - k sqrt(h)) / area ; outputs level and outflow
    area, k = 2.0, 0.5

    def equations(x, u, d):
        outflow = k * x["level"] ** 0.5
        return {"level": (u["inflow"] - outflow - d["leak"]) / area}, {"level": x["level"], "outflow": outflow}

    return assemble("tank", ["level"], ["inflow"], ["leak"], equations), area, k


def test_steady_state_with_fixed_input_matches_analytic():
    plant, _, k = _tank()
    ss = steady_state(plant, {"inflow": 1.0}, {"leak": 0.0}, {"level": 0.5})
    assert ss.states["level"] == pytest.approx((1.0 / k) ** 2)


def test_steady_state_solves_free_input_for_target():
    plant, _, k = _tank()
    ss = steady_state(plant, {}, {"leak": 0.1}, {"level": 1.0, "inflow": 0.5}, targets={"level": 9.0})
    assert ss.inputs["inflow"] == pytest.approx(k * 3.0 + 0.1)


def test_linearisation_is_the_analytic_jacobian():
    plant, area, k = _tank()
    ss = steady_state(plant, {"inflow": 1.0}, {"leak": 0.0}, {"level": 1.0})
    lin = linearise(plant, ss)
    h = ss.states["level"]
    assert lin.A[0, 0] == pytest.approx(-k / (2 * np.sqrt(h) * area))
    assert lin.B[0, 0] == pytest.approx(1 / area)
    assert lin.E[0, 0] == pytest.approx(-1 / area)
    assert lin.C[1, 0] == pytest.approx(k / (2 * np.sqrt(h)))


def test_unreachable_steady_state_reports_solver_status():
    plant, _, _ = _tank()
    with pytest.raises(RuntimeError, match="rootfinder status"):
        steady_state(plant, {"inflow": -1.0}, {"leak": 0.0}, {"level": 1.0})


def test_pack_names_missing_and_unknown():
    plant, _, _ = _tank()
    with pytest.raises(KeyError, match="missing"):
        plant.pack("inputs", {"inflw": 1.0})
