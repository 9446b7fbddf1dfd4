"""The energy manager's prediction model: a power unit quasi-static, SoC the one state.

Why not the full plant at a coarse step: its engine speed, generator current, bus and
battery-polarisation states have time constants from microseconds to tens of seconds.
Stepped by backward Euler at 2 s, the step Jacobian ``R_Z`` of the passive plant at
1500 W has condition number 1.3e7 (3.5e5 in the plant's state scales), and the bridge and
battery diodes switch inside it (smoothed over 1 mA): a 50-step multiple-shooting NLP
carries 7 x 50 such coupled states and neither ipopt nor the LTV-QP converged at 50 steps
(40 of 40 calls fell back). At the energy manager's step those states are settled: the
power split is quasi-static and SoC is the only state that moves.

So the model is the plant's own steady states (``Topology.steady_state``, every equation
from ``models/`` through the plant) tabulated over the decision, the load and SoC:

- decision ``a``: the battery's share of the load, battery current ``i_b = a P / V_n`` at
  load power ``P`` and the bus's nominal voltage ``V_n``. In both units the battery sits
  behind its blocking diode (sec. 5.1, fig. 5.2), so ``a >= 0``; the generator carries the rest;
- the unit (:class:`Unit`, built in :mod:`.units`) names what its steady state solves to hold
  the share: the throttle in the passive unit; in the semi-active one the throttle (holding
  the rectifier side at its reference) and the converters' one shared reference;
- at each ``(a, P, SoC)``: the inputs that hold it, fuel flow, bus voltage, engine
  speed, generator current and the engine's torque margin (full-throttle torque at that
  speed, eq. 3.37, minus the generator's shaft torque, eq. 3.55); share 0 solved as the battery
  just conducting (:func:`table_current`: at zero current the diode leaves the bus voltage free),
  so its bus voltage is the set-point at which the battery carries next to nothing; a point taken only
  if it is the one asked for (:func:`missed`); nan where the unit has no such steady state,
  filled by linear extrapolation along the share so the torque limit excludes it;
- a smooth polynomial in ``(a, P, SoC)`` fitted to each table by least squares (degrees
  :data:`DEGREES`; CasADi expressions, so Jacobians are exact and a 50-step stage costs
  microseconds: CasADi's B-spline interpolants took 10 ms for the same, compiled or not);
  the bus voltage's about the battery's steady terminal voltage (:func:`_known`).
  :attr:`QuasiStaticModel.fit_error` is the largest error on the points found; on the
  passive study's 10 x 9 x 4 grid it was 1.7 mg/s (1.1 % of a point's fuel flow at most), 2.9 mV,
  29 rpm and 0.27 A, on the semi-active one's 1.8 mg/s (1.3 %), 2.6 mV, 6.4 rpm and 0.21 A;
- the throttle itself (steep where the engine saturates) from a B-spline of its table,
  called once per sample to apply a plan;
- SoC moves linearly in the decision: ``soc_k+1 = soc_k - h a_k P_k / (V_n Q)`` (eq. 3.87).

The energy manager applies its plan's first share as the bus voltage that holds it (the
set-point of the damping-optimum bus PID under it, or of the semi-active unit's load-sharing
PI), or as its throttle directly; SoC
feedback corrects the model's error at the next sample.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from typing import Callable, Hashable, Mapping

import casadi as ca
import numpy as np

from hybriddesign.models import battery as bat
from hybriddesign.models import engine as eng
from hybriddesign.models import generator as gen
from hybriddesign.models.battery import BatteryParams
from hybriddesign.powertrain.topologies import Topology

FIELDS = ("fuel_mass_flow", "bus_voltage", "speed_rpm", "generator_current", "torque_margin")
DEGREES = (4, 3, 2)  # polynomial degrees in share, load, SoC
BUS_SETPOINTS = ("bus_reference", "sharing_reference")  # the bus PID's (passive) or the sharing PI's (semi-active)
SETPOINTS = (*BUS_SETPOINTS, "throttle_cmd")  # what an energy manager may write
TOLERANCE = 1e-6  # a table point's targets held to this (A, V), as the steady state's residual
SHARE_ZERO = 1e-3  # the share at which the table's share 0 is solved (:func:`table_current`)


@dataclass(frozen=True)
class Grid:
    """Table axes: battery share, load power [W], SoC (each increasing, >= 4 points for the splines)."""

    share: np.ndarray
    load: np.ndarray
    soc: np.ndarray

    def __post_init__(self) -> None:
        for name in ("share", "load", "soc"):
            axis = np.asarray(getattr(self, name), dtype=float)
            if axis.ndim != 1 or axis.size < 4 or np.any(np.diff(axis) <= 0):
                raise ValueError(f"quasi-static grid: {name} = {list(axis)}, expected >= 4 increasing values")


@dataclass(frozen=True)
class Unit:
    """A power unit as its table sees it: the steady states that hold a battery current.

    ``topology``'s steady state at each point solves ``solve_for`` (their values in ``inputs``,
    which gives every input, start the search; ``ranges`` their physical ranges) so that the
    battery gives the point's current and each of ``targets`` (output -> value) holds;
    ``start(current, power, soc)`` is the first guess of a share sweep (states, and solved inputs
    if known); ``nominal_voltage`` [V] turns a share into a current. :mod:`.units` builds the
    passive and semi-active ones.
    """

    topology: Topology
    inputs: Mapping[str, float]
    solve_for: tuple[str, ...]
    targets: Mapping[str, float]
    start: Callable[[float, float, float], Mapping[str, float]]
    nominal_voltage: float
    ranges: Mapping[str, tuple[float, float]]


def steady_point(unit: Unit, current: float, power: float, soc: float,
           guess: Mapping[str, float] | None) -> dict[str, float]:
    """The steady state with the battery giving ``current`` at load ``power`` (``unit.solve_for`` solved)."""
    start = guess or unit.start(current, power, soc)
    inputs = {**unit.inputs, **{n: start[n] for n in unit.solve_for if n in start}}
    point = unit.topology.steady_state(inputs, {"load_power": power}, soc=soc,
                                       targets={**unit.targets, "battery_current": current},
                                       solve_for=list(unit.solve_for), guess=start)
    return {**point.outputs, **point.states, **{n: point.inputs[n] for n in unit.solve_for}}


def missed(unit: Unit, point: Mapping[str, float], current: float) -> str:
    """Why ``point`` is not the steady state asked for at battery ``current`` ("" when it is): a target off
    by more than :data:`TOLERANCE` or a solved input outside its range in ``unit.ranges``."""
    wanted = {**unit.targets, "battery_current": current}
    off = [f"{k} = {point[k]:.6g}, target {v:.6g}" for k, v in wanted.items() if not abs(point[k] - v) <= TOLERANCE]
    out = [f"{n} = {point[n]:.4g} outside {lo:g}..{hi:g}" for n, (lo, hi) in unit.ranges.items()
           if not lo <= point[n] <= hi]
    return "; ".join(off + out)


def table_current(unit: Unit, share: float, power: float) -> float:
    """The battery current [A] of a table point, ``share P / unit.nominal_voltage``; share 0 is solved at
    :data:`SHARE_ZERO`.

    At zero current the steady state is not unique: any bus voltage above the diode's onset blocks
    it, and the smoothed diode never passes exactly zero (Newton found no cell). Share 0 is taken
    as its limit from above, a battery just conducting: the bus 5-18 mV above the ideal diode's
    onset (the smoothing's corner), the engine carrying all but 0.1 % of the load. The onset itself
    is not that limit: the smoothed diode passes ``w ln 2 / R`` there, 0.07-0.12 A on the 12S
    pack, 2 % of the load at 300 W, whose fuel saving the table would book at share 0 (DP and
    MPC planned on it burnt 0.1-0.17 g more equivalent fuel on the plant's missions).
    """
    return float((share if share > 0 else SHARE_ZERO) * power / unit.nominal_voltage)


def steady_table(unit: Unit, hardware: Mapping, grid: Grid) -> dict[str, np.ndarray]:
    """Each of :data:`FIELDS` and ``throttle_cmd`` on ``share x load x soc`` (nan where no steady state was found).

    ``hardware`` maps ``engine, generator`` to the topology's parameters (the torque margin's).

    The battery current at each point is :func:`table_current`. Each search starts from the last
    point found along the share axis, else from ``unit.start``; a point the solver returns is taken
    only if it is the one asked for (:func:`missed`: at full throttle the engine map extrapolates
    beyond 1, where the unit has no steady state).
    """
    states = [n for n in unit.topology.plant.states if n != "soc"]
    shape = (len(grid.share), len(grid.load), len(grid.soc))
    table = {f: np.full(shape, np.nan) for f in (*FIELDS, "throttle_cmd")}
    for j, power in enumerate(grid.load):
        for s, soc in enumerate(grid.soc):
            guess = None
            for i, share in enumerate(grid.share):
                current = table_current(unit, float(share), float(power))
                point = None
                for start in ([guess] if guess else []) + [None]:
                    try:
                        point = steady_point(unit, current, float(power), float(soc), start)
                    except RuntimeError:
                        continue
                    if not missed(unit, point, current):
                        break
                    point = None
                if point is None:
                    continue
                guess = {n: point[n] for n in states}
                w = point["speed"]
                point["torque_margin"] = float(eng.torque(hardware["engine"], 1.0, w)
                                               - gen.shaft_torque(hardware["generator"], point["generator_current"], w))
                for f in table:
                    table[f][i, j, s] = point[f]
    return table


def fill(values: np.ndarray, axis_values: np.ndarray) -> np.ndarray:
    """Holes along the first axis filled linearly: between the points found, and beyond them
    by extrapolation from the two nearest."""
    out, x = values.copy(), np.asarray(axis_values, dtype=float)
    for j, s in np.ndindex(values.shape[1:]):
        column = out[:, j, s]
        ok = np.isfinite(column)
        found = np.flatnonzero(ok)
        if found.size < 2:
            raise ValueError(f"quasi-static table: fewer than 2 steady states at load index {j}, SoC index {s} on "
                             f"the share grid {[round(float(v), 4) for v in x]}: widen the share grid or lower the load grid")
        missing = np.flatnonzero(~ok)
        column[missing] = np.interp(x[missing], x[ok], column[ok])
        for end, (a, b) in ((x[missing] < x[found[0]], found[:2]), (x[missing] > x[found[-1]], found[-2:])):
            k = missing[end]
            column[k] = column[a] + (column[b] - column[a]) * (x[k] - x[a]) / (x[b] - x[a])
    return out


def _basis(axes, share, load, soc):
    """Monomials of the coordinates normalised to [-1, 1] on ``axes``, up to :data:`DEGREES`."""
    x = [2.0 * (v - a[0]) / (a[-1] - a[0]) - 1.0 for v, a in zip((share, load, soc), axes)]
    return [x[0] ** i * x[1] ** j * x[2] ** k for i in range(DEGREES[0] + 1) for j in range(DEGREES[1] + 1)
            for k in range(DEGREES[2] + 1)]


def _known(name: str, battery: BatteryParams, nominal_voltage: float) -> Callable:
    """The part of field ``name`` taken from the models, not fitted: for the bus voltage the battery's steady
    terminal voltage at the share's current (eq. 3.86), which the bus follows behind the diode; else 0.

    The OCV bends between the table's SoC points (fig. 4.22a) where a quadratic in SoC does not: fitted
    whole, the bus voltage was up to 0.2 V off at the table's points, and through the pack and diode's
    0.03 ohm the set-point for share 0 gave the battery 0.41 of the load at 300 W and SoC 0.4. What is
    left, the diode's drop, is near constant.
    """
    if name != "bus_voltage":
        return lambda share, load, soc: 0.0 * share
    return lambda share, load, soc: bat.rint_voltage(battery, soc, share * load / nominal_voltage)


@dataclass(frozen=True)
class QuasiStaticModel:
    """The quasi-static power unit at step ``h`` [s]: SoC the state, the battery share the decision.

    ``outputs(a, load, soc)`` is a CasADi Function giving :data:`FIELDS` (a column), the
    fitted polynomials; ``throttle_table`` the throttle's B-spline; ``capacity`` [A s] the
    battery charge, ``energy`` [J] its stored energy (landing reserve), ``nominal_voltage``
    [V] the bus voltage that turns a share into a current; ``fit_error`` per field.
    """

    h: float
    grid: Grid
    table: Mapping[str, np.ndarray]
    outputs: ca.Function
    throttle_table: ca.Function
    capacity: float
    energy: float
    nominal_voltage: float
    fit_error: Mapping[str, float]
    jit: bool = True
    _compiled: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, unit: Unit, hardware: Mapping, grid: Grid, h: float, jit: bool = True) -> "QuasiStaticModel":
        """Tabulate ``unit``'s steady states on ``grid`` (``hardware``: engine, generator, battery) and fit them."""
        raw = steady_table(unit, hardware, grid)
        found = {f: np.isfinite(v) for f, v in raw.items()}
        table = {f: fill(v, np.asarray(grid.share, float)) for f, v in raw.items()}
        return cls.from_table(grid, table, h, hardware["battery"], unit.nominal_voltage, found, jit)

    @classmethod
    def from_table(cls, grid: Grid, table: Mapping[str, np.ndarray], h: float, battery: BatteryParams,
                   nominal_voltage: float, found: Mapping[str, np.ndarray] | None = None, jit: bool = True
                   ) -> "QuasiStaticModel":
        if not (h > 0 and np.isfinite(h)):
            raise ValueError(f"prediction step h = {h!r} s, expected a finite number > 0")
        axes = [np.asarray(a, dtype=float) for a in (grid.share, grid.load, grid.soc)]
        points = np.meshgrid(*axes, indexing="ij")
        basis = np.stack([np.broadcast_to(b, points[0].shape).ravel() for b in _basis(axes, *points)], axis=1)
        a, p, s = ca.SX.sym("share"), ca.SX.sym("load"), ca.SX.sym("soc")
        symbolic = ca.vertcat(*_basis(axes, a, p, s))
        columns, errors = [], {}
        for f in FIELDS:
            known = _known(f, battery, nominal_voltage)
            y = np.ravel(table[f] - known(*points))
            coefficients = np.linalg.lstsq(basis, y, rcond=None)[0]
            mask = np.ravel(found[f]) if found is not None else np.ones(y.size, bool)
            errors[f] = float(np.max(np.abs(basis @ coefficients - y)[mask]))
            columns.append(ca.dot(ca.DM(coefficients), symbolic) + known(a, p, s))
        outputs = ca.Function("quasi_static", [a, p, s], [ca.vertcat(*columns)], ["share", "load", "soc"], ["y"])
        spline = ca.interpolant("throttle_cmd", "bspline", [list(map(float, x)) for x in axes],
                                np.ravel(table["throttle_cmd"], order="F"))
        return cls(float(h), grid, dict(table), outputs, spline, float(battery.charge), float(bat.energy(battery)),
                   float(nominal_voltage), errors, bool(jit))

    def index(self, name: str) -> int:
        return FIELDS.index(name)

    def mapped(self, key: Hashable, n: int, stage: Callable) -> ca.Function:
        """``stage(a, P, soc, y)`` (a CasADi column from the share, load, SoC and this model's
        :data:`FIELDS` ``y`` at one point) as a Function of rows of ``n`` points.

        With ``jit`` the per-point Function is compiled once per model and ``key`` by CasADi's
        JIT (the system C compiler; the virtual machine if that fails), then mapped over ``n`` points.
        """
        if key not in self._compiled:
            a, p, s = ca.SX.sym("share"), ca.SX.sym("load"), ca.SX.sym("soc")
            out = stage(a, p, s, self.outputs(a, p, s))
            self._compiled[key] = ca.Function("stage", [a, p, s], [out])
            if self.jit:
                try:
                    compiled = ca.Function("stage", [a, p, s], [out], {
                        "jit": True, "compiler": "shell",
                        "jit_options": {"flags": ["-O2"], "directory": tempfile.mkdtemp(prefix="hd-jit-")}})
                    compiled(0.5, 1000.0, 0.5)
                    self._compiled[key] = compiled
                except RuntimeError:
                    pass  # the virtual machine's Function stays
        return self._compiled[key].map(n)

    def current(self, share, load):
        """Battery current [A] at a share of load power ``load`` [W]."""
        return share * load / self.nominal_voltage

    def soc_next(self, soc, share, load):
        """SoC after one step at a share of ``load`` (eq. 3.87 at constant current)."""
        return soc - self.h * self.current(share, load) / self.capacity

    def evaluate(self, share: np.ndarray, load: np.ndarray, soc: np.ndarray) -> dict[str, np.ndarray]:
        """Every field at arrays of points (broadcast together), as numpy arrays of their shape."""
        a, p, s = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (share, load, soc)))
        n = max(a.size, 1)
        y = self.outputs.map(n)(a.ravel()[None, :], p.ravel()[None, :], s.ravel()[None, :]).full()
        return {f: y[k].reshape(a.shape) for k, f in enumerate(FIELDS)}

    def setpoint(self, output: str, share: float, load: float, soc: float, throttle_min: float = 0.0) -> float:
        """What an energy manager writes to apply ``share``: the bus voltage that holds it
        (``output`` one of :data:`BUS_SETPOINTS`, for the bus loop under it) or its throttle (``"throttle_cmd"``)."""
        if output == "throttle_cmd":
            return self.throttle(share, load, soc, throttle_min)
        if output not in BUS_SETPOINTS:
            raise ValueError(f"energy-manager output {output!r}, expected one of {SETPOINTS}")
        return float(self.point(share, load, soc)[self.index("bus_voltage")])

    def point(self, share: float, load: float, soc: float) -> np.ndarray:
        """:data:`FIELDS` at one point, by a zero-copy call of :attr:`outputs` (microseconds, not the generic call's 0.1 ms)."""
        if "point" not in self._compiled:
            args, out = np.zeros(3), np.zeros(len(FIELDS))
            buffer, evaluate = self.outputs.buffer()
            for i in range(3):
                buffer.set_arg(i, memoryview(args[i:i + 1]))
            buffer.set_res(0, memoryview(out))
            self._compiled["point"] = (args, out, buffer, evaluate)
        args, out, _, evaluate = self._compiled["point"]
        args[:] = share, load, soc
        evaluate()
        return out.copy()

    def throttle(self, share: float, load: float, soc: float, low: float = 0.0) -> float:
        """The throttle that holds the battery at ``share`` of ``load`` and ``soc``, within ``[low, 1]``."""
        lo, hi = self.grid.load[[0, -1]]
        u = float(self.throttle_table(ca.vertcat(share, float(np.clip(load, lo, hi)), soc)))
        return float(np.clip(u, low, 1.0))
