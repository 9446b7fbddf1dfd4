"""A plant: one CasADi ODE ``xdot = f(x, u, p, d)`` with named states, inputs, parameters, disturbances.

Topologies are written as a function of named symbols::

    def equations(x, u, d):
        speed_dot = (engine.torque(...) - load) / inertia
        return {"speed": speed_dot}, {"speed_rpm": x["speed"] * 30 / pi}

    plant = assemble("engine", ["speed"], ["throttle"], ["load_torque"], equations)

``p`` holds the parameter fields a caller chose to expose (:func:`expose`: the
engine inertia as a symbol, say), so that a fit or a parametric MPC can vary them;
``Plant.p0`` is their nominal value (an empty vector when none is exposed). The same
plant feeds simulation, steady state (a CasADi rootfinder), linearisation
(``powertrain.linear``), discretisation (``powertrain.discretise``), MPC and
trajectory optimisation.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from hybriddesign.models.params import Params

Equations = Callable[[Mapping[str, ca.SX], Mapping[str, ca.SX], Mapping[str, ca.SX]], tuple[dict, dict]]
KINDS = ("states", "inputs", "parameters", "disturbances")


@dataclass(frozen=True)
class Plant:
    """A named ODE with outputs; ``rhs`` and ``output`` are CasADi Functions of (x, u, p, d).

    ``p0``: nominal values of the exposed ``parameters`` (SI); ``defaults``: values of
    disturbances that may be left out; ``scales``: typical magnitudes of the states and
    inputs (SI), for scaling optimisation variables (not limits).
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    disturbances: tuple[str, ...]
    outputs: tuple[str, ...]
    rhs: ca.Function
    output: ca.Function
    defaults: Mapping[str, float] = field(default_factory=dict)
    parameters: tuple[str, ...] = ()
    p0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scales: Mapping[str, float] = field(default_factory=dict)

    def pack(self, kind: str, values: Mapping[str, float]) -> np.ndarray:
        """A vector of ``kind`` (one of :data:`KINDS`) from a name mapping.

        A disturbance with a default (``defaults``) and a parameter (nominal ``p0``) may
        be left out.
        """
        names = getattr(self, kind)
        if kind == "disturbances":
            values = {**self.defaults, **values}
        elif kind == "parameters":
            values = {**dict(zip(self.parameters, self.p0)), **values}
        missing = [n for n in names if n not in values]
        unknown = [k for k in values if k not in names]
        if missing or unknown:
            raise KeyError(
                f"{self.name} {kind}: missing {missing or 'none'}, unknown {unknown or 'none'} "
                f"(expected {list(names)})"
            )
        return np.array([float(values[n]) for n in names])

    def unpack(self, kind: str, vector: Sequence[float]) -> dict[str, float]:
        """A name mapping from a vector of ``kind``."""
        return dict(zip(getattr(self, kind), np.asarray(vector, dtype=float).ravel()))

    def index(self, kind: str, name: str) -> int:
        """Position of ``name`` in ``kind``; KeyError names the accepted names."""
        names = getattr(self, kind)
        if name not in names:
            raise KeyError(f"{self.name} has no {kind[:-1]} {name!r} (has {list(names)})")
        return names.index(name)

    def scale(self, kind: str) -> np.ndarray:
        """Typical magnitudes of the ``kind`` ("states" or "inputs") vector; 1 where none is set."""
        return np.array([self.scales.get(n, 1.0) for n in getattr(self, kind)])


@dataclass(frozen=True)
class Exposed:
    """Parameter fields turned into symbols: ``names`` ("engine.inertia"), ``symbols``, nominal ``values``."""

    names: tuple[str, ...] = ()
    symbols: tuple[ca.SX, ...] = ()
    values: tuple[float, ...] = ()

    @property
    def vector(self) -> ca.SX:
        """The symbols as one column (0 x 1 when none is exposed)."""
        return ca.vertcat(*self.symbols) if self.symbols else ca.SX(0, 1)


def expose(components: Mapping[str, Params], names: Sequence[str]) -> tuple[dict[str, Params], Exposed]:
    """Copies of ``components`` whose fields named ``"role.field"`` hold SX symbols instead of numbers.

    Only scalar fields can be exposed; an unknown role or field is a KeyError naming
    the accepted ones.
    """
    parts, symbols, values = dict(components), [], []
    for name in names:
        role, _, field_name = name.partition(".")
        if role not in parts:
            raise KeyError(f"parameter {name!r}: no component {role!r} (components: {sorted(parts)})")
        scalars = [f.name for f in dataclasses.fields(parts[role])
                   if isinstance(getattr(components[role], f.name), (int, float)) and "unit" in f.metadata]
        if field_name not in scalars:
            raise KeyError(f"parameter {name!r}: {role} has no scalar parameter {field_name!r} "
                           f"(scalar parameters: {', '.join(scalars)})")
        symbol = ca.SX.sym(name)
        values.append(float(getattr(components[role], field_name)))
        symbols.append(symbol)
        parts[role] = parts[role].replace(**{field_name: symbol})
    return parts, Exposed(tuple(names), tuple(symbols), tuple(values))


def assemble(
    name: str,
    states: Sequence[str],
    inputs: Sequence[str],
    disturbances: Sequence[str],
    equations: Equations,
    defaults: Mapping[str, float] | None = None,
    parameters: Exposed = Exposed(),
    scales: Mapping[str, float] | None = None,
) -> Plant:
    """Build a :class:`Plant` by calling ``equations`` on named SX symbols once.

    ``defaults``: values of disturbances a caller may leave out; ``parameters``: the
    symbols of :func:`expose` that ``equations`` closes over; ``scales``: typical state
    and input magnitudes.
    """
    unknown = sorted(set(defaults or {}) - set(disturbances))
    if unknown:
        raise ValueError(f"{name}: defaults given for {unknown}, disturbances are {list(disturbances)}")
    x = ca.SX.sym("x", len(states))
    u = ca.SX.sym("u", len(inputs))
    d = ca.SX.sym("d", len(disturbances))
    p = parameters.vector
    named = lambda names, vec: {n: vec[i] for i, n in enumerate(names)}  # noqa: E731
    xdot, y = equations(named(states, x), named(inputs, u), named(disturbances, d))
    if set(xdot) != set(states):
        raise ValueError(f"{name}: derivatives given for {sorted(xdot)}, states are {sorted(states)}")
    args, names = [x, u, p, d], ["x", "u", "p", "d"]
    rhs = ca.Function(f"{name}_rhs", args, [ca.vertcat(*[xdot[s] for s in states])], names, ["xdot"])
    output = ca.Function(f"{name}_output", args, [ca.vertcat(*y.values())], names, ["y"])
    return Plant(name, tuple(states), tuple(inputs), tuple(disturbances), tuple(y), rhs, output,
                 dict(defaults or {}), parameters.names, np.array(parameters.values, dtype=float), dict(scales or {}))


@dataclass(frozen=True)
class SteadyState:
    """An equilibrium: named states, inputs, disturbances and outputs."""

    states: dict[str, float]
    inputs: dict[str, float]
    disturbances: dict[str, float]
    outputs: dict[str, float]


def steady_state(
    plant: Plant,
    inputs: Mapping[str, float],
    disturbances: Mapping[str, float],
    guess: Mapping[str, float],
    targets: Mapping[str, float] | None = None,
    fixed: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    scaled: bool = False,
) -> SteadyState:
    """Solve ``f(x, u, p0, d) = 0`` (and ``y[k] = target`` for each target) by Newton's method.

    Inputs named in ``guess`` are unknowns, solved so that the targets hold (one
    free input per target): the throttle that holds the bus at 48 V, say. States
    named in ``fixed`` are held at the given value and their own equations dropped
    (a battery's SoC, which drifts whenever it delivers current). ``scaled``: solve for
    the unknowns over ``plant.scales`` (the step tolerance then relative: no stall on
    round-off where speeds are 1e3 rad/s). ``bounds``: output
    name -> (low, high), the physical range of a point. A solver failure, a residual
    above 1e-6, a non-finite value or an output out of its bounds raises RuntimeError
    naming the plant, the disturbances, the solver's status and the residual.
    """
    targets, fixed = dict(targets or {}), dict(fixed or {})
    free = [n for n in plant.inputs if n in guess]
    if len(free) != len(targets):
        raise ValueError(f"{plant.name}: {len(free)} free inputs {free} but {len(targets)} targets {list(targets)}")
    solved = [s for s in plant.states if s not in fixed]
    fixed_inputs = {n: v for n, v in inputs.items() if n not in free}
    scale = np.concatenate([plant.scale("states")[[plant.index("states", s) for s in solved]],
                            plant.scale("inputs")[[plant.index("inputs", n) for n in free]]]) if scaled else 1.0
    unknowns = ca.SX.sym("z", len(solved) + len(free))
    value = dict(zip(solved + free, ca.vertsplit(unknowns * scale)))
    x = ca.vertcat(*[value.get(s, fixed.get(s)) for s in plant.states])
    u = ca.vertcat(*[value.get(n, fixed_inputs.get(n)) for n in plant.inputs])
    d = plant.pack("disturbances", disturbances)
    rates = plant.rhs(x, u, plant.p0, d)
    y = plant.output(x, u, plant.p0, d)
    residual = [rates[plant.index("states", s)] for s in solved]
    residual += [y[plant.index("outputs", k)] - v for k, v in targets.items()]
    g = ca.Function("g", [unknowns], [ca.vertcat(*residual)])
    solver = ca.rootfinder(f"{plant.name}_steady", "newton", g, {"error_on_fail": False, "max_iter": 200, "abstol": 1e-10,
                                                                    "show_eval_warnings": False})
    start = np.array([float(guess[n]) for n in solved + free]) / scale
    solution = np.asarray(solver(start)).ravel() * scale
    status = solver.stats().get("return_status", "") or "not converged"
    # CasADi's newton can report success on a NaN iterate: check the residual too.
    residual_norm = float(np.max(np.abs(np.asarray(g(solution / scale)))))
    found = {**fixed, **fixed_inputs, **dict(zip(solved + free, solution))}
    xs = plant.pack("states", {s: found[s] for s in plant.states})
    us = plant.pack("inputs", {n: found[n] for n in plant.inputs})
    ys = np.asarray(plant.output(xs, us, plant.p0, d)).ravel()
    point = SteadyState(plant.unpack("states", xs), plant.unpack("inputs", us), plant.unpack("disturbances", d),
                        plant.unpack("outputs", ys))
    problem = _steady_problem(point, solver.stats().get("success", False), status, residual_norm, bounds or {})
    if problem:
        load = ", ".join(f"{k} = {v:g}" for k, v in point.disturbances.items() if v) or "no disturbance"
        raise RuntimeError(f"{plant.name} at {load}: steady state not found ({problem}, residual {residual_norm:.3g})")
    return point


def _steady_problem(point: SteadyState, success: bool, status: str, residual_norm: float,
                    bounds: Mapping[str, tuple[float, float]]) -> str:
    """Why ``point`` is not an equilibrium ("" when it is one)."""
    values = [*point.states.values(), *point.inputs.values(), *point.outputs.values()]
    if not np.all(np.isfinite(values)) or not np.isfinite(residual_norm):
        return f"rootfinder status: {status} on a non-finite iterate (a model left its domain)"
    if not success or residual_norm > 1e-6:
        return f"rootfinder status: {status}"
    outside = [f"{k} = {point.outputs[k]:.4g} outside {lo:g}..{hi:g}" for k, (lo, hi) in bounds.items()
               if not lo <= point.outputs[k] <= hi]
    return f"rootfinder status: {status} at a non-physical point: {'; '.join(outside)}" if outside else ""
