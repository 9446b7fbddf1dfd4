"""Bus-regulation MPC: the millisecond layer, on the engine throttle of the passive topology or on the
converters' shared voltage reference of the semi-active unit (an :class:`Actuator`: :data:`THROTTLE`,
:func:`sharing_actuator`; the input, its range, the inputs it writes and how a schedule point holds the bus).

On the passive unit the prediction model is the full passive plant linearised by
:func:`hybriddesign.powertrain.linear.linearise` and discretised with a zero-order hold at
the controller's period, at a schedule of points over the load range
(:func:`schedule_points`: the bus held at its reference by the throttle,
:func:`hybriddesign.control.loops.held_point`, or full throttle where the generator
cannot hold it). On the semi-active unit it is the bus side (``topologies.semi_active_bus`` with
``rigs.shared_reference`` and the rig's sensor), the bus held by the shared reference
(:func:`hybriddesign.control.loops.sharing_held_point`) or the reference at its top where the converters
reach their current limit. Each sample starts on the point nearest the measured load, because one
linearisation drifts by volts within the horizon away from its load. Condensed over
``N`` steps, the bus voltage is

    y = y_free(x_0, load forecast, w) + G u

with ``u`` the throttle plan and ``w`` a state disturbance held over the horizon (offset-free
prediction: the linear model's bias on the nonlinear plant). The load forecast
(``load_power`` over the horizon) is the previewed disturbance; without a forecast the
measured load is held; where the forecast's present value disagrees with the measured load, the
measured load replaces it up to its next edge (:func:`present`: a late forecast would otherwise
keep the throttle open for a load that has gone). Where the forecast crosses to another point's load, the steps after
the edge predict on that point's model (:func:`switched_prediction`): the model at a high
load has the battery's diode conducting and would let the battery absorb a load drop that the
diode in fact blocks.

``x_0`` and ``w`` are either the exact plant states and the one-step prediction error of the
last sample (an upper bound), or, given a :class:`Measurement`, estimated by a steady-state
Kalman filter per point (:class:`KalmanFilter`) from what the fallback law sees, the bus voltage behind
its sensor lag (the PID's own, the rig's ``bus_voltage_measured``), plus engine speed and SoC (SoC only on
the semi-active unit). The QP

    min  sum_k q_v (y_k - r)^2 + q_u (u_k - u_k-1)^2 + rho (s_k + s_k^2)
    s.t. u_lo <= u_k <= u_hi,   v_min - s_k <= y_k <= v_max + s_k,   s_k >= 0

has fixed ``P`` and ``A`` on one point's model, so OSQP factorises once per point and each call
updates ``q, l, u`` in place and warm-starts; a switched QP updates ``P`` and ``A`` in the one
solver kept for it (the same pattern), which refactorises. A failed solve applies the output
of the unit's damping-optimum law, the throttle PID (sec. 5.3, :func:`hybriddesign.control.loops.bus_controller`)
or the load-sharing PI (eq. 5.17-5.21, :func:`hybriddesign.control.loops.load_sharing_controller`), which
runs beside the MPC on every call on the same measurements (its filter and integrator current,
though its integrator integrates the MPC's error, not its own); the call's diagnostics carry
the status.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import osqp
import scipy.sparse as sp

from hybriddesign.control import loops
from hybriddesign.control.laws import HostLaw, TracedLaw
from hybriddesign.control.mpc.bus_estimator import KalmanFilter, Measurement
from hybriddesign.control.mpc.ltv import QP
from hybriddesign.models.bus import BusParams
from hybriddesign.models.dcdc import ConverterParams
from hybriddesign.powertrain import linear
from hybriddesign.powertrain.plant import Plant, SteadyState
from hybriddesign.powertrain.rigs import LoadSharingRig
from hybriddesign.powertrain.topologies import Topology

Forecast = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class BusWeights:
    """Weights and soft band of the bus MPC (voltages in V, throttle in units of 0..1)."""

    reference: float
    v_min: float
    v_max: float
    voltage: float = 1.0
    effort: float = 10.0
    slack: float = 30.0

    def __post_init__(self) -> None:
        if not self.v_min < self.reference < self.v_max:
            raise ValueError(f"bus band: v_min = {self.v_min!r} V < reference = {self.reference!r} V < "
                             f"v_max = {self.v_max!r} V expected")
        for name in ("voltage", "effort", "slack"):
            if not getattr(self, name) > 0:
                raise ValueError(f"bus weight {name} = {getattr(self, name)!r}, expected > 0")


@dataclass(frozen=True)
class Actuator:
    """What the bus MPC moves on a unit: the prediction plant's ``input`` within ``[lower, upper]``, written
    to the simulated plant's inputs ``writes`` (the value repeated; default the input itself), and how a
    schedule point holds the bus (``held(topo, reference, disturbances, soc)``, a steady state)."""

    input: str
    lower: float
    upper: float
    held: Callable[[Topology, float, Mapping[str, float], float], SteadyState]
    writes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.lower < self.upper:
            raise ValueError(f"bus MPC actuator {self.input}: lower = {self.lower!r} < upper = {self.upper!r} expected")
        if not self.writes:
            object.__setattr__(self, "writes", (self.input,))


THROTTLE = Actuator("throttle_cmd", 0.0, 1.0, loops.held_point)  # the passive unit (sec. 5.3)


def sharing_actuator(converter: ConverterParams, bus: BusParams, rig: LoadSharingRig, n: int) -> Actuator:
    """The semi-active unit's: the converters' shared voltage reference (``rigs.shared_reference``) within the
    rig's range, written to all ``n`` converters as the load-sharing PI writes it (eq. 5.17-5.21)."""
    return Actuator("converter_ref", rig.reference_min, rig.reference_max,
                    functools.partial(loops.sharing_held_point, converter, bus),
                    tuple(f"converter_ref_{k}" for k in range(1, n + 1)))


class HostPID:
    """A traced law (the bus PID, the load-sharing PI) evaluated on floats in the host loop: a host-law update."""

    def __init__(self, law: TracedLaw) -> None:
        self.law, self.state = law, None

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        values = [float(signals[r]) for r in self.law.reads]
        if self.state is None:
            self.state = list(np.asarray(self.law.initial(values), dtype=float))
        outputs, nxt = self.law.update(self.state, values)
        self.state = [float(v) for v in nxt]
        return [float(u) for u in outputs], {}

    @property
    def sensed(self) -> float:
        """The bus voltage behind the sensor lag: the first state of
        :func:`hybriddesign.control.loops.bus_controller`, after the last call."""
        return self.state[0]

    def host_law(self) -> HostLaw:
        return HostLaw(self.law.name, self.law.period, self.law.reads, self.law.writes, self)


def condensed(lin: linear.Linearisation, plant: Plant, horizon: int,
              input_name: str = "throttle_cmd") -> dict[str, np.ndarray]:
    """Bus voltage over ``horizon`` steps of a discrete linearisation, as matrices of the start
    state, the plan of the input ``input_name`` (keys ``throttle``, ``x_throttle`` whatever it is), the
    disturbance plan and a constant state disturbance ``w``.

    ``y_k = C x_k + D u_k-1 + F d_k-1`` for ``k = 1..N`` (the output measured at a sample with
    the inputs held from the one before), ``x_k+1 = A x_k + B u_k + E d_k + w`` (deviations);
    ``x_*`` the same for the state ``x_k``, ``k = 0..N`` (``x_k = x_power[k] x_0 + x_throttle[k] u + ...``).
    """
    n, nx = horizon, lin.A.shape[0]
    row = plant.index("outputs", "bus_voltage")
    c, du, dd = lin.C[row], lin.D[row], lin.F[row]
    b, e = lin.B[:, plant.index("inputs", input_name)], lin.E
    powers = [np.eye(nx)]
    for _ in range(n):
        powers.append(lin.A @ powers[-1])
    cap = np.array([c @ powers[k] for k in range(n + 1)])  # c A^k
    state = cap[1:]
    throttle, load = np.zeros((n, n)), np.zeros((n, n, e.shape[1]))
    for k in range(1, n + 1):
        for j in range(k):
            throttle[k - 1, j] = cap[k - 1 - j] @ b
            load[k - 1, j] = cap[k - 1 - j] @ e
        throttle[k - 1, k - 1] += du[plant.index("inputs", input_name)]
        load[k - 1, k - 1] += dd
    bias = np.cumsum(cap[:-1], axis=0)  # sum_{j<k} c A^j
    x_throttle, x_load = np.zeros((n + 1, nx, n)), np.zeros((n + 1, nx, n, e.shape[1]))
    for k in range(n):
        x_throttle[k + 1], x_load[k + 1] = lin.A @ x_throttle[k], np.einsum("ij,jkd->ikd", lin.A, x_load[k])
        x_throttle[k + 1, :, k], x_load[k + 1, :, k] = b, e
    x_bias = np.r_[np.zeros((1, nx, nx)), np.cumsum(powers[:-1], axis=0)]  # sum_{j<k} A^j
    return {"state": state, "throttle": throttle, "load": load, "bias": bias, "x_power": np.array(powers),
            "x_throttle": x_throttle, "x_load": x_load, "x_bias": x_bias}


@functools.lru_cache(maxsize=None)
def qp_pattern(n: int) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """CSC ``(rows, cols, indptr)`` of the QP's ``P`` (upper triangle) and ``A`` over ``[u, s]`` for a
    horizon ``n``, the throttle gain causal (lower triangular): one pattern, so that OSQP can update
    the data of any QP of the size in place (values that happen to be 0 are kept)."""
    eye, zero, low = np.eye(n), np.zeros((n, n)), np.tril(np.ones((n, n)))
    masks = (np.block([[low.T, zero], [zero, eye]]), np.block([[eye, zero], [low, eye], [low, eye], [zero, eye]]))
    out = []
    for mask in masks:
        cols, rows = np.nonzero(mask.T)  # column by column, rows ascending: CSC order
        out.append((rows, cols, np.r_[0, np.cumsum(np.bincount(cols, minlength=mask.shape[1]))]))
    return tuple(out)


def qp_matrices(g: np.ndarray, o: BusWeights) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """``P`` (upper triangle) and ``A`` of the QP over ``[u, s]`` for the throttle gain ``g`` of the
    prediction, in the pattern of :func:`qp_pattern`."""
    n = g.shape[0]
    diff = np.eye(n) - np.eye(n, k=-1)  # u_k - u_k-1, u_-1 a parameter
    P = np.zeros((2 * n, 2 * n))
    P[:n, :n] = 2.0 * (o.voltage * g.T @ g + o.effort * diff.T @ diff)
    P[n:, n:] = 2.0 * o.slack * np.eye(n)
    eye, zero = np.eye(n), np.zeros((n, n))
    A = np.block([[eye, zero], [g, eye], [g, -eye], [zero, eye]])
    return tuple(sp.csc_matrix((M[rows, cols], rows, indptr), shape=M.shape)
                 for M, (rows, cols, indptr) in zip((P, A), qp_pattern(n)))


def switched_prediction(models: Sequence["LocalModel"], x0: np.ndarray, load: np.ndarray,
                        w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bus voltage over the horizon as ``free + G u`` with step ``k`` on ``models[k]`` (the affine form
    about its point, ``x_k+1 = x_m + A (x_k - x_m) + B (u_k - u_m) + E (d_k - d_m) + w``): the
    prediction across a previewed load edge, each run of one model by its condensed matrices."""
    n = len(models)
    s, gain = x0.astype(float), np.zeros((x0.size, n))  # the state at a run's start: s + gain u
    free, g = np.empty(n), np.zeros((n, n))
    k0 = 0
    while k0 < n:
        m = models[k0]
        run = next((k for k in range(k0, n) if models[k] is not m), n) - k0
        c, span = m.m, slice(k0, k0 + run)
        dd, ds = load[span] - m.load, s - m.x
        free[span] = (m.y + c["state"][:run] @ ds - c["throttle"][:run, :run].sum(axis=1) * m.u
                      + m.load_gain[:run, :run] @ dd + c["bias"][:run] @ w)
        g[span] = c["state"][:run] @ gain
        g[span, span] += c["throttle"][:run, :run]
        s = (m.x + c["x_power"][run] @ ds - c["x_throttle"][run][:, :run].sum(axis=1) * m.u
             + c["x_load"][run][:, :run, m.load_index] @ dd + c["x_bias"][run] @ w)
        gain = c["x_power"][run] @ gain
        gain[:, span] += c["x_throttle"][run][:, :run]
        k0 += run
    return free, g


class LocalModel:
    """The condensed prediction about one held point, and its QP's fixed ``P`` and ``A``."""

    def __init__(self, plant: Plant, point: SteadyState, period: float, horizon: int, weights: BusWeights,
                 settings: Mapping[str, Any], input_name: str = "throttle_cmd") -> None:
        self.lin = linear.discretise(linear.linearise(plant, point), period)
        self.x = plant.pack("states", point.states)
        self.u = float(point.inputs[input_name])
        self.load = float(point.disturbances.get("load_power", 0.0))
        self.y = float(point.outputs["bus_voltage"])
        self.input_index = u = plant.index("inputs", input_name)
        self.b = self.lin.B[:, u]
        self.e = self.lin.E[:, plant.index("disturbances", "load_power")]
        v = plant.index("outputs", "bus_voltage")
        self.load_index = plant.index("disturbances", "load_power")
        self.c, self.du, self.dd = self.lin.C[v], self.lin.D[v, u], self.lin.F[v, self.load_index]
        self.m = condensed(self.lin, plant, horizon, input_name)
        self.load_gain = self.m["load"][:, :, self.load_index]
        self.P, self.A = qp_matrices(self.m["throttle"], weights)
        self.solver = osqp.OSQP()  # factorised here, once: a call only updates vectors
        self.solver.setup(self.P, np.zeros(2 * horizon), self.A, np.full(4 * horizon, -np.inf),
                          np.full(4 * horizon, np.inf), **settings)

    def prediction(self, x0: np.ndarray, load: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bus voltage over the horizon as ``free + G u`` from ``x0`` under the load plan ``load`` [W]."""
        m = self.m
        free = (self.y + m["state"] @ (x0 - self.x) + self.load_gain @ (load - self.load) + m["bias"] @ w
                - m["throttle"].sum(axis=1) * self.u)
        return free, m["throttle"]

    def one_step_error(self, x: np.ndarray, last: tuple[np.ndarray, float, float]) -> np.ndarray:
        """``w``: the measured state minus this model's prediction of it from the last sample."""
        x_prev, u_prev, load_prev = last
        predicted = self.lin.A @ (x_prev - self.x) + self.b * (u_prev - self.u) + self.e * (load_prev - self.load)
        return x - self.x - predicted


class BusMPC:
    """MPC on the bus voltage through an :class:`Actuator` (the throttle, :data:`THROTTLE`, or the converters'
    shared reference, :func:`sharing_actuator`), a host-law update reading every state, the bus voltage
    and the measured ``load_power`` (or with ``measurement`` only what :class:`Measurement` names,
    the states estimated by a :class:`KalmanFilter`); writes the actuator's ``writes``.

    ``plant`` is the prediction plant (with the actuator's ``input``); ``points`` are linearisation points
    (held points over the load range, :func:`schedule_points`); each call uses the one whose load is nearest
    the measured load. ``period`` [s] is the sample time, ``forecast(times)`` the load power [W] at the given
    times (``None``: the measured load held over the horizon), ``fallback`` the unit's traced law (the bus
    PID, the load-sharing PI) whose first output applies when the QP fails.
    """

    def __init__(self, plant: Plant, points: Sequence[SteadyState], period: float, horizon: int,
                 weights: BusWeights, fallback: TracedLaw, forecast: Forecast | None = None,
                 settings: Mapping[str, Any] | None = None, measurement: Measurement | None = None,
                 actuator: Actuator = THROTTLE) -> None:
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon = {horizon!r}, expected an integer >= 1")
        if not points:
            raise ValueError("bus MPC: points is empty, expected at least one linearisation point")
        if actuator.input not in plant.inputs:
            raise ValueError(f"bus MPC: actuator input {actuator.input!r} is not an input of {plant.name} "
                             f"(inputs {list(plant.inputs)})")
        self.plant, self.period, self.horizon, self.weights = plant, float(period), horizon, weights
        self.forecast, self.pid = forecast, HostPID(fallback)
        self.settings = {"verbose": False, "eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 4000,
                         "polishing": False, **dict(settings or {})}
        self.actuator = actuator
        self.models = [LocalModel(plant, p, period, horizon, weights, self.settings, actuator.input) for p in points]
        self.loads = np.array([m.load for m in self.models])
        self.measurement = measurement
        self.filters = None if measurement is None else [KalmanFilter(plant, m, period, measurement)
                                                         for m in self.models]
        self.z: np.ndarray | None = None  # the filter's estimate (absolute)
        self.switched: osqp.OSQP | None = None  # the solver of the QPs across a previewed edge
        self.u_prev: float | None = None  # the PID's first throttle starts the effort term
        self.last: tuple[np.ndarray, float, float] | None = None  # (x, u, load) of the last sample

    def nearest(self, load: float) -> int:
        return int(np.argmin(np.abs(self.loads - load)))

    def estimate(self, k: int, signals: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """The state and the state disturbance ``w`` by model ``k``: measured (exact states and the
        one-step error of the last sample) or estimated by its Kalman filter."""
        model = self.models[k]
        if self.filters is None:
            x0 = self.plant.pack("states", {n: signals[n] for n in self.plant.states})
            w = np.zeros_like(x0) if self.last is None else model.one_step_error(x0, self.last)
            return x0, w
        kf = self.filters[k]
        read = [float(signals[n]) for n in self.measurement.outputs]
        y = np.r_[read] if self.measurement.sensor_lag is None else np.r_[self.pid.sensed, read]
        self.z = kf.initial(y) if self.last is None else kf.update(self.z, self.last[1], self.last[2], y)
        return kf.split(self.z)

    def qp(self, free: np.ndarray, g: np.ndarray, P: sp.csc_matrix, A: sp.csc_matrix) -> QP:
        """The QP of the prediction ``free + g u`` of the bus voltage (N values, V)."""
        n, o = self.horizon, self.weights
        q = np.r_[2.0 * o.voltage * g.T @ (free - o.reference), np.full(n, o.slack)]
        q[0] -= 2.0 * o.effort * self.u_prev
        a = self.actuator
        lo = np.r_[np.full(n, a.lower), o.v_min - free, np.full(n, -np.inf), np.zeros(n)]
        hi = np.r_[np.full(n, a.upper), np.full(n, np.inf), o.v_max - free, np.full(n, np.inf)]
        return QP(P, q, A, lo, hi)

    def plan(self, k: int, x0: np.ndarray, load: np.ndarray, w: np.ndarray) -> tuple[QP, osqp.OSQP | None]:
        """The QP from model ``k`` over the horizon, or where the forecast crosses to other models' loads
        the switched prediction (a new QP, ``None`` for its solver); the model of the measured load first."""
        steps = np.r_[k, np.argmin(np.abs(self.loads[None, :] - load[1:, None]), axis=1)]
        model = self.models[k]
        if np.all(steps == k):
            return self.qp(*model.prediction(x0, load, w), model.P, model.A), model.solver
        free, g = switched_prediction([self.models[i] for i in steps], x0, load, w)
        return self.qp(free, g, *qp_matrices(g, self.weights)), None

    def solve(self, qp: QP, solver: osqp.OSQP | None) -> tuple[np.ndarray | None, dict[str, Any]]:
        """OSQP: a model's factorised QP with its vectors updated in place, or (``solver`` None) the
        switched QP in the one solver kept for it, its matrices updated in place and refactorised;
        each warm-started from its last solution."""
        if solver is not None:
            solver.update(q=qp.q, l=qp.l, u=qp.u)
        elif self.switched is None:
            solver = self.switched = osqp.OSQP()
            solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **self.settings)
        else:
            solver = self.switched
            solver.update(q=qp.q, l=qp.l, u=qp.u, Px=qp.P.data, Ax=qp.A.data)
        res = solver.solve(raise_error=False)
        status = str(res.info.status)
        ok = status == "solved" and res.x is not None and bool(np.all(np.isfinite(res.x)))
        return (np.asarray(res.x) if ok else None), {"status": status, "iterations": int(res.info.iter),
                                                   "objective": float(res.info.obj_val)}

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        measured = float(signals["load_power"])
        times = t + self.period * np.arange(self.horizon)
        load = np.full(self.horizon, measured) if self.forecast is None else np.asarray(self.forecast(times), float)
        if load.shape != (self.horizon,) or not np.all(np.isfinite(load)):
            raise ValueError(f"bus MPC: the load forecast at t = {t:g} s has shape {load.shape} with "
                             f"{np.count_nonzero(~np.isfinite(load))} non-finite values, "
                             f"expected {self.horizon} finite values")
        load = present(load, measured)
        pid_u, _ = self.pid(t, signals)
        self.u_prev = pid_u[0] if self.u_prev is None else self.u_prev
        k = self.nearest(measured)
        x0, w = self.estimate(k, signals)
        qp, solver = self.plan(k, x0, load, w)
        z, diagnostics = self.solve(qp, solver)
        u = float(z[0]) if z is not None else pid_u[0]
        self.last, self.u_prev = (x0, u, measured), u
        return [u] * len(self.actuator.writes), {**diagnostics, "fallback": int(z is None), "model_load": self.loads[k],
                     "switched": int(solver is None)}

    def host_law(self, name: str = "bus_mpc") -> HostLaw:
        states = self.plant.states if self.measurement is None else self.measurement.outputs
        reads = (*states, *self.pid.law.reads, "load_power")
        return HostLaw(name, self.period, tuple(dict.fromkeys(reads)), self.actuator.writes, self)


def present(forecast: np.ndarray, measured: float, tol: float = 1.0) -> np.ndarray:
    """The load plan: the forecast, its first run (up to its first edge) replaced by the measured load
    where the two disagree by more than ``tol`` [W] (the present is measured, the forecast is late or early)."""
    if abs(forecast[0] - measured) <= tol:
        return forecast
    edges = np.flatnonzero(np.abs(np.diff(forecast)) > tol)
    end = edges[0] + 1 if edges.size else forecast.size
    return np.r_[np.full(end, measured), forecast[end:]]


def schedule_points(topo: Topology, reference: float, loads: Sequence[float], soc: float,
                    actuator: Actuator = THROTTLE) -> list[SteadyState]:
    """Linearisation points over ``loads`` [W]: the bus held at ``reference`` by the actuator where
    it can hold it (the generator, the converters), else the steady state at the actuator's upper limit
    (full throttle, the highest reference: the battery sharing the load)."""
    a, points = actuator, []
    for load in loads:
        try:
            point = a.held(topo, reference, {"load_power": load}, soc)
        except RuntimeError:
            point = None
        if point is None or not a.lower <= point.inputs[a.input] <= a.upper:
            point = topo.steady_state({a.input: a.upper}, {"load_power": load}, soc=soc)
        points.append(point)
    return points
