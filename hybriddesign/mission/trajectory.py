"""Mission trajectory optimisation with the power unit in the problem (point mass or rigid body).

The vehicle is a point mass ``m = m_0 - m_fuel`` (``m_0`` the take-off mass plus the
payload carried on that leg) driven by a thrust vector ``F`` against gravity and the
airframe drag in the steady wind (eq. 2.12, 2.22-2.23). The drives draw
:func:`~.flight.thrust_power` from the DC bus; the generator delivers ``P_gen`` (a
control: the power split) and burns fuel by the engine's Willans line through the
generator-rectifier efficiency (sec. 6.2.1); the battery delivers the rest, its SoC a
state (R_int model, eq. 4.5-4.7). States ``x, y, z, vx, vy, vz, fuel, soc, energy``
(bus energy), inputs ``fx, fy, fz, generator_power``. The rigid body (:func:`rigid_body_plant`)
is the 6-DOF airframe of :func:`~hybriddesign.models.airframe.rigid_body_rhs` with the
rotor speeds as controls (steady drive power) and the same power unit and objectives.

Each mission segment is a leg with ``nodes`` collocation intervals (Radau, degree 3,
:func:`hybriddesign.powertrain.discretise.collocation`) on a normalised time whose
length, the leg's duration, is a decision variable for moving legs (free final time) and
fixed for hover and payload legs. The NLP goes through :class:`hybriddesign.optim.Problem`
(scaled variables, status as a result); the initial guess is the trapezoidal plan of
:mod:`.segments` at hover thrust. A failed solve names the most violated constraint group at the
solver's last point (:attr:`Trajectory.violations`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
from scipy import interpolate

from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.mission.limits import Limits, power_shortfall
from hybriddesign.models import airframe as af
from hybriddesign.models import battery as bt
from hybriddesign.models import propulsor as pr
from hybriddesign.models.constants import GRAVITY
from hybriddesign.optim.problem import Problem
from hybriddesign.powertrain import discretise
from hybriddesign.powertrain.plant import Exposed, Plant, assemble

STATES = ("x", "y", "z", "vx", "vy", "vz", "fuel", "soc", "energy")
INPUTS = ("fx", "fy", "fz", "generator_power")
DISTURBANCES = ("wind_n", "wind_e", "wind_d", "base_mass")
POWER = ("fuel", "soc", "energy")
OBJECTIVES = ("fuel", "energy", "time")
MODELS = ("point_mass", "rigid_body")
# The rigid body's objective adds this weight times the mean squared body rate, (rad/s)^2, at the nodes. Without it
# the minimum-time dash (100 nodes) leaves the attitude motion between the tilt limits nearly free: ipopt regularised
# an indefinite Hessian every iteration and had not converged after 1000 (74.91 s); with it, 53 iterations (8.3 s CPU).
RATE_WEIGHT = 0.05
# Iterations allowed when :func:`power_shortfall` finds the mission beyond the power unit (it may still be flown on
# the fuel burnt off); the solver's last point is then the answer's best point.
SHORTFALL_ITERATIONS = 100
# Adaptive barrier update and bounds passed to ipopt as bounds: about a third of the iterations of
# the defaults on these missions (28 against 78 on the dash at 100 nodes).
SOLVER_OPTIONS = {"ipopt.max_iter": 1000, "ipopt.mu_strategy": "adaptive", "detect_simple_bounds": True}


def _normalised_plant(name, states, inputs, v, battery, motion) -> Plant:
    """A flight model ``motion(x, u, d, mass) -> (rates, bus power)`` with the power unit on a normalised
    time: ``dx/dtau = duration * f`` (``p = duration``); generator power the last input."""
    duration = ca.SX.sym("duration")

    def equations(x, u, d):
        rates, power = motion(x, u, d, d["base_mass"] - x["fuel"])
        current = bt.current_for_power(battery, x["soc"], power - u["generator_power"])
        rates.update(fuel=v.fuel_flow(u["generator_power"]), soc=bt.soc_rhs(battery, current), energy=power)
        return {s: duration * rates[s] for s in states}, {"bus_power": power, "battery_current": current}

    return assemble(name, states, inputs, DISTURBANCES, equations, defaults={w: 0.0 for w in fl.WIND},
                    parameters=Exposed(("duration",), (duration,), (1.0,)))


def point_mass_plant(v: fl.Vehicle, battery: bt.BatteryParams) -> Plant:
    """The point mass with a thrust vector (eq. 2.12, 2.22-2.23) and the power unit (module doc)."""

    def motion(x, u, d, mass):
        thrust = [u["fx"], u["fy"], u["fz"]]
        drag = af.drag_force(v.airframe, [x[s] - d[w] for s, w in zip(("vx", "vy", "vz"), fl.WIND)])
        acc = [(thrust[i] + drag[i] + (mass * GRAVITY if i == 2 else 0.0)) / mass for i in range(3)]
        power = fl.thrust_power(v, ca.sqrt(ca.sumsqr(ca.vertcat(*thrust))))
        return dict(zip(STATES, [x["vx"], x["vy"], x["vz"], *acc])), power

    return _normalised_plant("point_mass", STATES, INPUTS, v, battery, motion)


def rigid_body_plant(v: fl.Vehicle, battery: bt.BatteryParams) -> Plant:
    """The 6-DOF rigid body (eq. 2.10-2.23) driven by its rotor speeds, mass ``m_0 - m_fuel``, with the
    power unit (module doc); the drives draw their steady power at those speeds (eq. 3.133, 3.135)."""
    speeds = fl.rotors(v)

    def motion(x, u, d, mass):
        w = [u[s] for s in speeds]
        body = af.rigid_body_rhs(v.airframe.replace(mass=mass), [x[s] for s in fl.BODY], w,
                                 [d[s] for s in fl.WIND])
        power = sum(pr.drive_power(v.propulsor, wi, pr.torque(v.propulsor, wi)) for wi in w)
        return {s: body[i] for i, s in enumerate(fl.BODY)}, power

    return _normalised_plant("rigid_body", (*fl.BODY, *POWER), (*speeds, "generator_power"), v, battery, motion)


@dataclass(frozen=True)
class Trajectory:
    """A solved (or failed) mission: ``success``, ``status``, ``iterations``, ``solve_s``, node ``time``
    (s), ``states``/``inputs`` by name at the nodes (inputs held over the interval after each node),
    ``bus_power`` (W), ``acceleration`` (NED, m/s^2, ``(3, N)``, over the interval after each node),
    ``durations`` per leg (s), ``leg_nodes`` (first node of each leg), the ``violations`` (group ->
    largest violation) at the returned point, the NLP ``size`` (variables, constraints) and, for a failed solve,
    the ``shortfall`` of the power unit that explains it (:func:`power_shortfall`; empty if none)."""

    success: bool
    status: str
    iterations: int
    solve_s: float
    time: np.ndarray
    states: Mapping[str, np.ndarray]
    inputs: Mapping[str, np.ndarray]
    bus_power: np.ndarray
    acceleration: np.ndarray
    durations: tuple[float, ...]
    leg_nodes: tuple[int, ...]
    violations: Mapping[str, float] = field(default_factory=dict)
    size: tuple[int, int] = (0, 0)
    shortfall: str = ""

    @property
    def worst_violation(self) -> tuple[str, float]:
        """The most violated constraint group and by how much (scaled units of the group)."""
        return max(self.violations.items(), key=lambda kv: kv[1], default=("none", 0.0))


@dataclass(frozen=True)
class _Model:
    """What the builder needs of a flight model: the plant, state and input scales, the inputs at hover
    (of a mass), the total thrust and the tilt cosine of node columns, the input bounds, whether the
    attitude is a state, and its states and inputs from a point-mass leg's (an initial guess)."""

    plant: Plant
    x_scale: np.ndarray
    u_scale: np.ndarray
    hover: Callable[[float], np.ndarray]
    thrust: Callable[[ca.MX, ca.MX], ca.MX]
    tilt_cosine: Callable[[ca.MX, ca.MX], ca.MX]
    u_bounds: tuple[np.ndarray, np.ndarray]
    attitude_states: bool
    from_point_mass: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _model(name: str, v: fl.Vehicle, battery: bt.BatteryParams, reach: float, limits: Limits) -> _Model:
    weight, n = v.airframe.mass * GRAVITY, int(v.airframe.rotor_count)
    power = {"fuel": 0.1, "soc": 1.0, "energy": 1e5}
    position = {"x": reach, "y": reach, "z": 30.0, "vx": 10.0, "vy": 10.0, "vz": 3.0}
    if name == "point_mass":
        plant = point_mass_plant(v, battery)
        scales = {**position, **power}
        u_scale, hover = [50.0, 50.0, weight, 1000.0], lambda m: np.array([0.0, 0.0, -m * GRAVITY, 0.0])
        thrust = lambda X, U: ca.sqrt(ca.sum1(U[0:3, :] ** 2) + 1e-6)  # noqa: E731
        tilt = lambda X, U: -U[2, :] / thrust(X, U)  # noqa: E731
        bounds = ([-np.inf, -np.inf, -np.inf, 0.0], [np.inf, np.inf, 0.0, limits.generator_power])
        convert = lambda x, u: (x, u)  # noqa: E731
    elif name == "rigid_body":
        plant = rigid_body_plant(v, battery)
        scales = {**position, "phi": 0.3, "theta": 0.3, "psi": 0.3, "p": 1.0, "q": 1.0, "r": 1.0, **power}
        w_hover = float(pr.hover_speed(v.propulsor, weight / n))
        w_max = float(pr.hover_speed(v.propulsor, limits.thrust_to_weight * weight / n))
        u_scale = [w_hover] * n + [1000.0]
        hover = lambda m: np.array([float(pr.hover_speed(v.propulsor, m * GRAVITY / n))] * n + [0.0])  # noqa: E731
        thrust = lambda X, U: ca.sum1(pr.thrust(v.propulsor, U[0:n, :]))  # noqa: E731
        tilt = lambda X, U: ca.cos(X[6, :]) * ca.cos(X[7, :])  # noqa: E731
        bounds = ([0.0] * (n + 1), [w_max] * n + [limits.generator_power])
        convert = lambda x, u: _rigid_from_point_mass(v, x, u)  # noqa: E731
    else:
        raise ValueError(f"model = {name!r}: expected one of {', '.join(MODELS)}")
    x_scale = np.array([scales[s] for s in plant.states], float)[:, None]
    return _Model(plant, x_scale, np.array(u_scale, float)[:, None], hover, thrust, tilt,
                  tuple(np.array(b, float) for b in bounds), name == "rigid_body", convert)


def _rigid_from_point_mass(v: fl.Vehicle, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid-body states and inputs of a point-mass leg (``x`` (9, N + 1), ``u`` (4, N)): the attitude that points
    the thrust ``-T R e_z`` along the thrust vector (ZYX, heading 0: ``f_y = T sin phi``, ``tan theta = f_x / f_z``),
    body rates 0, equal rotor speeds giving the thrust (eq. 2.12, 3.133)."""
    held = np.column_stack([u, u[:, -1]])  # the attitude at each node from the thrust held after it
    total = np.linalg.norm(held[0:3], axis=0)
    attitude = np.vstack([np.arcsin(held[1] / total), np.arctan2(-held[0], -held[2]), np.zeros((4, total.size))])
    speed = pr.hover_speed(v.propulsor, total[:-1] / int(v.airframe.rotor_count))
    rotors = np.repeat(speed[None, :], int(v.airframe.rotor_count), axis=0)
    return np.vstack([x[0:6], attitude, x[6:9]]), np.vstack([rotors, u[3:4]])


def optimise(v: fl.Vehicle, battery: bt.BatteryParams, mission: sg.Mission, objective: Mapping[str, float],
             limits: Limits = Limits(), nodes: int = 100, soc0: float = 0.8, hover_nodes: int = 4,
             options: Mapping | None = None, degree: int = 3, model: str = "point_mass",
             guess: Trajectory | None = None) -> Trajectory:
    """Optimise ``mission`` for the weighted ``objective`` (``{"fuel": 1}``, ``{"time": 1, "fuel": 0.5}``...).

    ``model`` is one of :data:`MODELS`; ``options`` go to the solver over :data:`SOLVER_OPTIONS`;
    ``degree`` is the Radau degree; a mission :func:`power_shortfall` finds beyond the power unit gets
    :data:`SHORTFALL_ITERATIONS` (unless ``options`` say otherwise). ``guess``: a point-mass solution of the
    same mission and nodes to start from instead of the trapezoidal plan; the rigid body solves the point mass
    first for it (its attitude and rotor speeds from the thrust vector, its leg durations), which its
    minimum-time missions need. Repeated solves of one mission shape: :class:`MissionSolver`."""
    return MissionSolver(v, battery, mission, objective, limits, nodes, soc0, hover_nodes, options, degree, model,
                         guess).solve()


class MissionSolver:
    """The NLP of one mission (arguments as :func:`optimise`) built once, its take-off mass, steady wind and initial
    SoC parameters: :meth:`solve` for other values reuses the graph, derivatives and solver; only the solve is new
    (from the same initial guess, not warm-started)."""

    def __init__(self, v: fl.Vehicle, battery: bt.BatteryParams, mission: sg.Mission, objective: Mapping[str, float],
                 limits: Limits = Limits(), nodes: int = 100, soc0: float = 0.8, hover_nodes: int = 4,
                 options: Mapping | None = None, degree: int = 3, model: str = "point_mass",
                 guess: Trajectory | None = None) -> None:
        unknown = sorted(set(objective) - set(OBJECTIVES))
        if unknown or not objective:
            raise ValueError(f"objective {dict(objective)}: expected weights for some of {', '.join(OBJECTIVES)}")
        legs = sg.plan(mission, 0.01)
        reach = max(10.0, max(float(np.max(np.abs(e))) for _, _, e, _ in legs))
        flight_model = _model(model, v, battery, reach, limits)
        if model == "rigid_body" and guess is None:
            guess = optimise(v, battery, mission, objective, limits, nodes, soc0, hover_nodes, options, degree)
        planned = [n * 0.01 for *_, n in legs]
        moving = [float(np.linalg.norm(e - s)) > 0 for _, s, e, _ in legs]
        total_moving = sum(t for t, m in zip(planned, moving) if m) or 1.0
        counts = [max(4, round(nodes * t / total_moving)) if m else hover_nodes for t, m in zip(planned, moving)]
        self.v, self.battery, self.mission, self.limits, self.options = v, battery, mission, limits, dict(options or {})
        self.prob = Problem(options=self._options(v.airframe.mass, soc0))
        self.builder = _Builder(self.prob, flight_model, v, limits, mission, soc0, degree)
        seeds = _leg_solutions(guess) if guess is not None and guess.success else [None] * len(legs)
        payload = 0.0
        for (segment, start, end, _), n, t_plan, move, seed in zip(legs, counts, planned, moving, seeds):
            payload += segment.mass_change
            self.builder.leg(segment, start, end, n, t_plan, move, payload, seed)
        self.builder.finish(objective)
        self.values = {"mass": v.airframe.mass, "wind": tuple(mission.wind.steady), "soc0": soc0}

    def _options(self, mass: float, soc0: float) -> dict:
        self.shortfall = power_shortfall(replace(self.v, airframe=self.v.airframe.replace(mass=mass)), self.battery,
                                         self.mission, self.limits, soc0)
        capped = {"ipopt.max_iter": SHORTFALL_ITERATIONS} if self.shortfall else {}
        return {**SOLVER_OPTIONS, **capped, **self.options}

    def solve(self, mass: float | None = None, wind: tuple[float, float, float] | None = None,
              soc0: float | None = None) -> Trajectory:
        """Solve for the take-off ``mass`` (kg), steady ``wind`` (NED, m/s) and ``soc0`` (None: as before)."""
        given = {"mass": mass, "wind": None if wind is None else tuple(wind), "soc0": soc0}
        self.values.update({k: value for k, value in given.items() if value is not None})
        self.prob.options.update(self._options(self.values["mass"], self.values["soc0"]))
        self.prob.set("mission", [*self.values["wind"], self.values["mass"], self.values["soc0"]])
        result = self.builder.solve()
        return result if result.success else replace(result, shortfall=self.shortfall)


def _leg_solutions(result: Trajectory) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Per leg of a point-mass solution: node states ``(9, n + 1)``, inputs ``(4, n)``, duration."""
    bounds = [*result.leg_nodes, len(result.time) - 1]
    x = np.array([result.states[s] for s in STATES])
    u = np.array([result.inputs[s] for s in INPUTS])
    return [(x[:, a:b + 1], u[:, a:b], t) for a, b, t in zip(bounds, bounds[1:], result.durations)]


def _stage(plant: Plant, colloc: discretise.Collocation) -> ca.Function:
    """One interval's collocation defects, end state and bus power at its first node, as one SX Function.

    Called once per interval (an unrolled map): with ``jac_penalty`` 0 the NLP's derivatives go
    through this small function's own sparse Jacobian (and that Jacobian's) instead of forward
    sweeps with as many directions as the NLP has colours: about half the derivative evaluation
    time of the mapped formulation, for somewhat more construction."""
    x0, Xc, u, p, d = (ca.SX.sym(n, *colloc.defects.size_in(i)) for i, n in enumerate(colloc.defects.name_in()))
    defects, x_end = colloc.defects(x0, Xc, u, p, d)
    power = plant.output(x0, u, p, d)[0]
    cheap = {"jac_penalty": 0}
    return ca.Function(f"{plant.name}_stage", [x0, Xc, u, p, d], ca.cse([defects, x_end, power]),
                       {**cheap, "jacobian_options": cheap, "der_options": cheap})


class _Builder:
    """Adds the legs of one mission to a :class:`Problem` and reads the solution back."""

    def __init__(self, prob, model: _Model, v, limits, mission, soc0, degree):
        self.prob, self.model, self.plant, self.v, self.limits = prob, model, model.plant, v, limits
        self.degree, self.row = degree, {s: i for i, s in enumerate(model.plant.states)}
        self.soc0, self.accel = soc0, mission.accel  # soc0 and the take-off mass of the guess; the NLP's in data
        self.data = prob.parameter("mission", [*mission.wind.steady, v.airframe.mass, soc0])  # wind, mass, SoC
        self.groups: list[tuple[str, ca.MX, float, float]] = []
        self.legs: list[tuple[ca.MX, ca.MX, ca.MX, int, float]] = []
        self.hover = float(fl.thrust_power(v, v.airframe.mass * GRAVITY))
        self.x_scale, self.u_scale = model.x_scale, model.u_scale
        self.previous, self.plan_time = None, 0.0

    def constrain(self, name: str, expr, lower: float = 0.0, upper: float = 0.0) -> None:
        """``lower <= expr <= upper``, kept by name for the violation report."""
        if lower == upper:
            self.prob.subject_to(expr == lower)
        if lower != upper and lower > -np.inf:
            self.prob.subject_to(expr >= lower)
        if lower != upper and upper < np.inf:
            self.prob.subject_to(expr <= upper)
        self.groups.append((name, expr, lower, upper))

    def leg(self, segment, start, end, n, t_plan, moving, payload, seed=None):
        """Add one leg carrying ``payload`` (kg over the take-off mass); ``seed`` (point-mass states, inputs,
        duration) replaces the plan as its initial guess."""
        prob, plant, lim, k, r = self.prob, self.plant, self.limits, len(self.legs), self.row
        if seed is None:
            guess = self._guess(segment, start, t_plan, n, self.v.airframe.mass + payload)
        else:
            guess = self.model.from_point_mass(*seed[:2])
        X = prob.variable(f"x{k}", (len(plant.states), n + 1), self.x_scale, init=guess[0])
        Xc = prob.variable(f"xc{k}", (len(plant.states), self.degree * n), self.x_scale,
                           init=np.repeat(guess[0][:, 1:], self.degree, axis=1))
        U = prob.variable(f"u{k}", (len(plant.inputs), n), self.u_scale, init=guess[1])
        for i, (name, low, high) in enumerate(zip(plant.inputs, *self.model.u_bounds)):
            if low > -np.inf or high < np.inf:
                self.constrain(f"leg {k} {name} bounds", ca.vec(U[i, :]) / self.u_scale[i, 0],
                               low / self.u_scale[i, 0], high / self.u_scale[i, 0])
        if moving:  # the end nodes are waypoints and hover legs stay at theirs: an altitude bound there is active
            # at the value its equalities fix, which stalled the delivery's ground leg at ipopt's bound relaxation
            self.constrain(f"leg {k} altitude", ca.vec(X[r["z"], 1:-1]), -np.inf, 0.0)
        for name, rows in (("SoC window", X[r["soc"], :]), ("collocation SoC window", Xc[r["soc"], :])):
            self.constrain(f"leg {k} {name}", ca.vec(rows), *lim.soc)
        T = prob.variable(f"t{k}", 1, t_plan, t_plan / 4 if moving else t_plan, 20 * t_plan if moving else t_plan,
                          t_plan if seed is None else seed[2]) if t_plan > 0 else ca.MX(0.0)
        d = ca.repmat(ca.vertcat(self.data[0:3], self.data[3] + payload), 1, n)
        stage = _stage(plant, discretise.collocation(plant, 1.0 / n, self.degree))
        defects, x_end, power = stage.map(n, "unroll")(X[:, :-1], Xc, U, ca.repmat(T, 1, n), d)
        self.constrain(f"leg {k} dynamics", ca.vec(defects / ca.repmat(ca.DM(self.x_scale), self.degree, n)))
        self.constrain(f"leg {k} continuity", ca.vec((x_end - X[:, 1:]) / ca.DM(self.x_scale)))
        if self.previous is None:
            initial = ca.vertcat(*[self.data[4] if i == r["soc"] else 0.0 for i in range(len(plant.states))])
            self.constrain("initial state", (X[:, 0] - initial) / ca.DM(self.x_scale))
        else:
            self.constrain(f"leg {k} joins leg {k - 1}", (X[:, 0] - self.previous) / ca.DM(self.x_scale))
        self.constrain(f"leg {k} waypoint", (X[0:3, -1] - ca.DM(end)) / ca.DM(self.x_scale[0:3]))
        if not moving:
            self.constrain(f"leg {k} hover speed", ca.vec(X[3:6, 1:]))
        speed2 = ca.sum1(X[3:6, :] ** 2)
        self.constrain(f"leg {k} speed", ca.vec(speed2) / lim.max_speed**2, -np.inf, 1.0)
        self.constrain(f"leg {k} climb rate", ca.vec(X[r["vz"], :]) / lim.max_climb, -1.0, 1.0)
        max_thrust = lim.thrust_to_weight * self.data[3] * GRAVITY
        self.constrain(f"leg {k} thrust", ca.vec(self.model.thrust(X[:, :-1], U)) / max_thrust, -np.inf, 1.0)
        points = [("", X[:, :-1], U)]
        if self.model.attitude_states:  # the attitude moves inside an interval: hold the tilt there too
            points.append(("collocation ", Xc, U[:, list(np.repeat(np.arange(n), self.degree))]))
        for where, states, inputs in points:
            self.constrain(f"leg {k} {where}tilt", ca.vec(self.model.tilt_cosine(states, inputs)),
                           math.cos(lim.max_tilt), np.inf)
        battery = (power - U[-1, :]) / lim.battery_power
        self.constrain(f"leg {k} battery power", ca.vec(battery), -lim.charge_power / lim.battery_power, 1.0)
        self.legs.append((X, U, T, n, payload))
        self.plan_time += t_plan
        self.previous = X[:, -1]

    def _guess(self, segment, start, t_plan, n, base_mass):
        t = np.linspace(0.0, t_plan, n + 1)
        ref = sg.reference(segment, start, self.accel, t)
        rows = np.zeros((len(self.plant.states), n + 1))
        rows[0:6] = ref[0:6]
        rows[self.row["soc"]] = self.soc0
        u = np.repeat(self.model.hover(base_mass)[:, None], n, axis=1)
        u[-1] = min(self.hover, self.limits.generator_power)
        return rows, u

    def finish(self, objective):
        X_end, r = self.legs[-1][0][:, -1], self.row
        self.constrain("terminal speed", X_end[3:6])
        soc_final = self.data[4] if self.limits.soc_final is None else self.limits.soc_final
        self.constrain("final SoC", X_end[r["soc"]] - soc_final, 0.0, np.inf)
        duration = sum(leg[2] for leg in self.legs)
        scales = {"fuel": float(self.v.fuel_flow(self.hover)) * self.plan_time, "energy": self.hover * self.plan_time,
                  "time": self.plan_time}
        terms = {"fuel": X_end[r["fuel"]], "energy": X_end[r["energy"]], "time": duration}
        cost = sum(w * terms[name] / scales[name] for name, w in objective.items())
        if self.model.attitude_states:
            rates = ca.horzcat(*[leg[0][r["p"]:r["r"] + 1, :] for leg in self.legs])
            cost += RATE_WEIGHT * ca.sumsqr(rates) / rates.numel()
        self.prob.minimize(cost)

    def solve(self) -> Trajectory:
        sol = self.prob.solve()
        source = self.prob.opti.debug
        violations = {}
        for name, expr, lo, hi in self.groups:
            value = np.asarray(source.value(expr), float).ravel()
            violations[name] = max(violations.get(name, 0.0), float(np.max(np.maximum(lo - value, value - hi), initial=0.0)))
        times, states, inputs, rates, power, durations, starts, t0 = [], [], [], [], [], [], [], 0.0
        data = np.asarray(self.prob.opti.value(self.data), float).ravel()
        for k, (_, _, T, n, payload) in enumerate(self.legs):
            duration = float(np.ravel(sol[f"t{k}"])[0]) if f"t{k}" in sol.values else 0.0
            last = k == len(self.legs) - 1
            starts.append(sum(len(t) for t in times))
            times.append((t0 + np.linspace(0.0, duration, n + 1))[:n + last])
            x, u = sol[f"x{k}"][:, :n + last], sol[f"u{k}"]
            u = np.column_stack([u, u[:, -1]]) if last else u
            states.append(x), inputs.append(u)
            d = np.tile([[*data[0:3], data[3] + payload]], (x.shape[1], 1)).T
            rates.append(np.asarray(self.plant.rhs.map(x.shape[1])(x, u, 1.0, d)))
            power.append(np.asarray(self.plant.output.map(x.shape[1])(x, u, 1.0, d))[0])
            durations.append(duration)
            t0 += duration
        X, U, F = np.hstack(states), np.hstack(inputs), np.hstack(rates)
        return Trajectory(sol.success, sol.status, sol.iterations, sol.solve_s, np.concatenate(times),
                          dict(zip(self.plant.states, X)), dict(zip(self.plant.inputs, U)), np.concatenate(power),
                          F[3:6], tuple(durations), tuple(starts), violations, (self.prob.opti.nx, self.prob.opti.ng))


def references(result: Trajectory, mission: sg.Mission, step: float) -> list[tuple[float, np.ndarray]]:
    """The optimal trajectory as cascade references per leg on the grid ``step`` (for :func:`.segments.fly_references`).

    Position and speed by cubic Hermite interpolation of the nodes; the acceleration
    feed-forward is the model's own (:attr:`Trajectory.acceleration`), held over each interval
    like the inputs.
    """
    legs, t0 = [], 0.0
    bounds = [*result.leg_nodes, len(result.time)]
    s = result.states
    for k, (segment, duration) in enumerate(zip(mission.segments, result.durations)):
        nodes = slice(bounds[k], bounds[k + 1] + 1)
        t = result.time[nodes] - t0
        grid = np.arange(max(1, round(duration / step))) * step
        ref = np.zeros((10, grid.size))
        held = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
        for i, (p, q) in enumerate((("x", "vx"), ("y", "vy"), ("z", "vz"))):
            spline = interpolate.CubicHermiteSpline(t, s[p][nodes], s[q][nodes])
            ref[i], ref[3 + i], ref[6 + i] = spline(grid), spline(grid, 1), result.acceleration[i, nodes][held]
        legs.append((segment.mass_change, ref))
        t0 += duration
    return legs
