"""Contract tests of the architecture: every plant serves an NMPC, a fit and host-mode control.

- each topology's plant solves a short CasADi NMPC (10 implicit-Euler steps from
  ``powertrain.discretise``, stated through ``optim.Problem``) to solver success;
- the parameter Jacobian ``d rhs / d p`` of exposed parameters matches finite
  differences taken by rebuilding the plant with the numbers changed (exposing a
  parameter changes nothing but its symbol);
- the non-smooth operations in each plant's graph are pinned (a new hard max, if_else
  or abs in a model shows up here);
- a host-mode law runs in ``simulate`` with its diagnostics in the result, and its
  closed loop equals the traced law's to round-off.
"""

import casadi as ca
import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.control.laws import HostLaw, pid_controller
from hybriddesign.control.pid import PIDGains, pid_law
from hybriddesign.models import ops
from hybriddesign.optim.problem import Problem
from hybriddesign.powertrain import discretise, linear
from hybriddesign.powertrain import topologies as T
from hybriddesign.sim import profiles
from hybriddesign.sim.simulate import simulate

LOAD = {"load_current": 10.0}


@pytest.fixture(scope="module")
def hw():
    L = presets.load
    return {"engine": L("engine", "zenoah-g320rc"), "generator": L("generator", "maytech-mto6374-170"),
            "rectifier": L("rectifier", "three-phase-schottky-bridge"), "battery12": L("battery", "lipo-12s-10000-25c"),
            "battery6": L("battery", "tattu-6s-10000-25c"), "bus48": L("bus", "thesis-passive-48v"),
            "bus24": L("bus", "thesis-semiactive-24v"), "converter": L("dcdc", "ap-d5830a")}


def build(hw, name, parameters=(), **changed):
    """Topology ``name`` from ``hw``; ``changed`` maps ``role.field`` to a numeric value."""
    h = dict(hw)
    for key, value in changed.items():
        role, field = key.split(".")
        role = {"battery": "battery12" if name.startswith(("passive", "battery")) else "battery6",
                "bus": "bus48", "bus_dc": "bus24", "bus_in": "bus48"}.get(role, role)
        h[role] = h[role].replace(**{field: value})
    b12, b6 = h["battery12"], h["battery6"]
    return {
        "battery_only": lambda: T.battery_only(b12, h["bus48"], parameters=parameters),
        "passive": lambda: T.passive(h["engine"], h["generator"], h["rectifier"], b12, h["bus48"],
                                     parameters=parameters),
        "passive_mvem": lambda: T.passive(h["engine"], h["generator"], h["rectifier"], b12, h["bus48"],
                                          engine_model="mvem", parameters=parameters),
        "semi_active": lambda: T.semi_active(h["engine"], h["generator"], h["rectifier"], h["converter"], b6,
                                             h["bus48"], h["bus24"], n_converters=2, parameters=parameters),
        "semi_active_bus": lambda: T.semi_active_bus(h["converter"], b6, h["bus24"], n_converters=2,
                                                     parameters=parameters),
    }[name]()


def operating_point(topo):
    """A steady state under 10 A: the bus held by the throttle where there is one."""
    inputs = {n: 24.2 for n in topo.plant.inputs}
    if "throttle_cmd" in inputs:
        inputs["throttle_cmd"] = 0.3
        target = "input_voltage" if "input_voltage" in topo.plant.outputs else "bus_voltage"
        return topo.steady_state(inputs, LOAD, soc=0.6, targets={target: 48.0}, solve_for=["throttle_cmd"])
    return topo.steady_state(inputs, LOAD, soc=0.6)


TOPOLOGIES = ("battery_only", "passive", "passive_mvem", "semi_active", "semi_active_bus")


@pytest.mark.parametrize("name", TOPOLOGIES)
def test_every_plant_solves_a_short_nmpc(hw, name):
    """10 implicit-Euler steps of 1 ms, a load step to 20 A, the bus voltage held near its start."""
    topo = build(hw, name)
    plant, point = topo.plant, operating_point(topo)
    h, n = 1e-3, 10
    residual = discretise.implicit_residual(plant, "backward_euler", h)
    prob = Problem()
    x0 = plant.pack("states", point.states)
    X = prob.variable("x", (len(plant.states), n + 1), scale=plant.scale("states")[:, None], init=x0[:, None])
    U = prob.variable("u", (len(plant.inputs), n), scale=plant.scale("inputs")[:, None],
                      init=plant.pack("inputs", point.inputs)[:, None])
    d = plant.pack("disturbances", {"load_current": 20.0})
    prob.subject_to(X[:, 0] == x0)
    bus = plant.index("outputs", "bus_voltage")
    cost = 0
    for k in range(n):
        prob.subject_to(residual(X[:, k + 1], X[:, k], U[:, k], plant.p0, d) == 0)
        y = plant.output(X[:, k + 1], U[:, k], plant.p0, d)
        cost += (y[bus] - point.outputs["bus_voltage"]) ** 2
    if plant.inputs:
        throttle = [plant.index("inputs", "throttle_cmd")] if "throttle_cmd" in plant.inputs else []
        for i in throttle:
            prob.subject_to(prob.opti.bounded(0.0, U[i, :], 1.0))
        cost += 1e-3 * ca.sumsqr((U - plant.pack("inputs", point.inputs)[:, None]) / plant.scale("inputs")[:, None])
    prob.minimize(cost)
    sol = prob.solve()
    assert sol.success, sol.status
    assert np.all(np.isfinite(sol["x"]))


EXPOSED = {
    "battery_only": ("battery.capacity", "bus.capacitance"),
    "passive": ("engine.inertia", "generator.inductance", "bus.capacitance", "battery.capacity"),
    "passive_mvem": ("engine.inertia", "engine.servo_time_constant"),
    "semi_active": ("engine.inertia", "converter.time_constant", "converter.output_resistance", "bus_dc.capacitance"),
    "semi_active_bus": ("converter.time_constant", "bus_dc.capacitance"),
}


@pytest.mark.parametrize("name", TOPOLOGIES)
def test_parameter_jacobian_matches_rebuilt_plants(hw, name):
    topo = build(hw, name, parameters=EXPOSED[name])
    plant = topo.plant
    assert plant.parameters == EXPOSED[name]
    point = operating_point(topo)
    lin = linear.linearise(plant, point)
    x, u = plant.pack("states", point.states), plant.pack("inputs", point.inputs)
    d = plant.pack("disturbances", point.disturbances)
    for j, key in enumerate(plant.parameters):
        value = plant.p0[j]
        step = 1e-6 * value
        rates = [np.asarray(build(hw, name, **{key: value + s}).plant.rhs(x, u, [], d)).ravel()
                 for s in (step, -step)]
        fd = (rates[0] - rates[1]) / (2 * step)
        np.testing.assert_allclose(lin.G[:, j], fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)) + 1e-12,
                                   err_msg=key)


def test_exposed_plant_equals_the_numeric_plant(hw):
    topo, numeric = build(hw, "passive", parameters=EXPOSED["passive"]), build(hw, "passive")
    point = operating_point(numeric)
    args = [numeric.plant.pack(k, getattr(point, k)) for k in ("states", "inputs", "disturbances")]
    exposed = np.asarray(topo.plant.rhs(args[0], args[1], topo.plant.p0, args[2])).ravel()
    np.testing.assert_array_equal(exposed, np.asarray(numeric.plant.rhs(args[0], args[1], [], args[2])).ravel())


def test_unknown_parameter_is_named(hw):
    with pytest.raises(KeyError, match=r"engine has no scalar parameter 'inertai'.*inertia"):
        build(hw, "passive", parameters=("engine.inertai",))
    with pytest.raises(KeyError, match=r"no component 'motor'"):
        build(hw, "passive", parameters=("motor.kv",))


# Softplus (every smooth max, diode and interpolation) contributes one FMAX and one FABS:
# its overflow-safe form max(x, 0) + log1p(exp(-|x|)) is smooth in value. The bridge's
# reverse-blocking corner (ops.rounded_negative_part) is the one C1 switch (FMIN, LT, NOT,
# two IF_ELSE_ZERO).
NONSMOOTH = {
    "battery_only": {"OP_FMAX": 29, "OP_FABS": 29},
    "passive": {"OP_FMIN": 1, "OP_LT": 1, "OP_IF_ELSE_ZERO": 2, "OP_NOT": 1, "OP_FMAX": 30, "OP_FABS": 30},
    "passive_mvem": {"OP_FMAX": 32, "OP_FABS": 31, "OP_FMIN": 1, "OP_LT": 1, "OP_IF_ELSE_ZERO": 2, "OP_NOT": 1},
    "semi_active": {"OP_FMIN": 1, "OP_LT": 1, "OP_IF_ELSE_ZERO": 2, "OP_NOT": 1, "OP_FMAX": 34, "OP_FABS": 34},
    "semi_active_bus": {"OP_FMAX": 34, "OP_FABS": 34},
}


@pytest.mark.parametrize("name", TOPOLOGIES)
def test_nonsmooth_operations_in_each_plant_are_pinned(hw, name):
    assert ops.count_nonsmooth(build(hw, name).plant.rhs) == NONSMOOTH[name]


class HostPI:
    """The bus PID of the traced loop, as a plain Python object on floats."""

    def __init__(self, gains, period, reference, integral):
        self.gains, self.period, self.reference = gains, period, reference
        self.state = None
        self.integral = integral

    def __call__(self, t, signals):
        v = signals["bus_voltage"]
        if self.state is None:  # the traced law's initial(): preloaded integrator
            self.state = [self.integral, 0.0, self.reference - v]
        u, self.state = pid_law(self.gains, self.period, self.state, self.reference, v)
        return [u], {"status": "ok", "iterations": 1}


def test_host_law_equals_the_traced_law_and_reports_diagnostics(hw):
    topo = build(hw, "passive")
    point = operating_point(topo)
    gains = PIDGains(kp=0.02, ti=0.5, u_min=0.0, u_max=1.0)
    period, reference = 5e-3, 48.0
    profile = {"load_current": profiles.step(0.05, 10.0, 15.0)}
    integral = point.inputs["throttle_cmd"]
    args = dict(step=1e-3, method="backward_euler", newton_iterations=3, u0=point.inputs)
    traced = simulate(topo.plant, point.states, [pid_controller("bus", gains, period, "bus_voltage", "throttle_cmd",
                                                                reference, integral=integral)], profile, 0.2, **args)
    host = HostLaw("bus", period, ("bus_voltage",), ("throttle_cmd",), HostPI(gains, period, reference, integral))
    hosted = simulate(topo.plant, point.states, [host], profile, 0.2, **args)
    assert traced.completed and hosted.completed
    np.testing.assert_allclose(hosted.frame.to_numpy(), traced.frame.to_numpy(), rtol=1e-10, atol=1e-10)
    calls = hosted.diagnostics["bus"]
    assert len(calls) == 41 and set(calls.columns) >= {"call_s", "status", "iterations"}
    assert (calls["status"] == "ok").all() and (calls["call_s"] > 0).all()
    assert calls.index[1] == pytest.approx(period)


def test_a_failing_host_law_is_an_event(hw):
    topo = build(hw, "passive")
    point = operating_point(topo)

    def law(t, signals):
        if t > 0.01:
            raise RuntimeError("solver status Infeasible_Problem_Detected")
        return [point.inputs["throttle_cmd"]], {"status": "ok"}

    result = simulate(topo.plant, point.states, [HostLaw("mpc", 5e-3, ("bus_voltage", "speed"), ("throttle_cmd",), law)],
                      {"load_current": 10.0}, 0.1, step=1e-3, method="backward_euler", newton_iterations=3,
                      u0=point.inputs)
    assert [e.kind for e in result.events] == ["controller"]
    assert "Infeasible_Problem_Detected" in result.events[0].message
    assert result.frame.index[-1] == pytest.approx(0.015)  # the state the failing call saw
