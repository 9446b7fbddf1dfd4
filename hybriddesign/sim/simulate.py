"""Closed-loop simulation of a :class:`~hybriddesign.powertrain.plant.Plant` with discrete controllers.

One simulation step of length ``step`` [s], from ``t_n`` to ``t_n + step``:

1. sample the profile at ``t_n`` (disturbances, open-loop inputs, set-points),
2. measure the plant outputs with the inputs held from the last step,
3. every controller whose period divides ``t_n`` updates its state and its inputs
   (zero-order hold until its next sample; multi-rate control),
4. integrate the plant over the step with inputs, parameters and disturbances held.

Steps 2-4 for the traced laws (:class:`~hybriddesign.control.laws.TracedLaw`) are one
CasADi Function of ``(carry, profile sample)``, rolled out with ``mapaccum`` in
chunks of :data:`CHUNK_STEPS` steps (one compiled loop per chunk; the run stops after
a chunk with an event), optionally JIT-compiled with the machine's C compiler. Host
laws (:class:`~hybriddesign.control.laws.HostLaw`) run in **host mode**: a Python
loop calls them at their samples and rolls the compiled loop out between them, their
outputs entering it as held channels; the result is the same record, plus each host
law's diagnostics (wall time, status, iterations per call).

The integrator of step 4 (:mod:`hybriddesign.powertrain.discretise`) is one of

- ``"radau2"``: 2-stage Radau IIA (order 3, L-stable), ``substeps`` fixed steps
  per simulation step;
- ``"backward_euler"``: implicit Euler (order 1, L-stable);
- ``"cvodes"`` / ``"idas"``: CasADi's SUNDIALS integrators over each step
  (variable order and step; the accurate reference).

Both implicit fixed-step schemes stay stable on the microsecond time constants of a
stiff bus (a diode against a capacitor) at millisecond steps: such modes are damped
out within a step instead of being resolved. Their Newton solve is CasADi's
``rootfinder`` (``newton_iterations=None``, iterates to tolerance) or a fixed number
of Newton iterations unrolled into the expression graph (``newton_iterations=k``,
needed for ``jit=True``). In both cases the residual of every step is checked, so
an unconverged step is an event, not a silent error. Newton starts from the previous
step's increment extrapolated (:func:`~hybriddesign.powertrain.discretise.newton_step`); after a
jump (a load step, a controller's kick) that start may lie outside Newton's basin, so a step that
does not converge is solved once more from its own initial state, and only if that fails too is
it an event (``settings["retried_steps"]`` counts them; a run whose steps converge is not touched).

Accuracy against the step size, on the stiff speed-loop test plant of ``tests/test_sim.py``
(12 us and 0.12 ms bus modes, 10 ms PI, load and set-point steps), largest error over
1 s relative to the signal's peak, against ``cvodes`` with rtol 1e-10 on the same
held inputs:

=========  ==================  ==================  ==================  ===================
step       radau2 speed        radau2 i_gen [1]_   euler speed         euler i_gen [1]_
=========  ==================  ==================  ==================  ===================
0.5 ms     1e-9                1e-8                9e-5                2e-5
1 ms       3e-9                1e-8                2e-4                4e-5
2 ms       2e-8                1e-8                4e-4                8e-5
5 ms       3e-7                7e-8                8e-4                2e-4
10 ms      3e-6                6e-7                2e-3                4e-4
=========  ==================  ==================  ==================  ===================

.. [1] from 20 ms after the load step on; in the first step after a jump the fast
   modes are damped, not resolved (radau2: 2e-4 at 10 ms, euler: 3e-2).

Order 3 for ``radau2`` and 1 for ``backward_euler``, as expected.

Events (:class:`Event`) end the run: a non-finite value, an output or state
leaving its validity range (``limits``), an unconverged implicit step, or a
solver failure. The frame then holds the rows before the event.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca
import numpy as np
import pandas as pd

from hybriddesign.control.laws import Controller, HostLaw, TracedLaw
from hybriddesign.powertrain import discretise
from hybriddesign.powertrain.plant import Plant
from hybriddesign.sim import cache
from hybriddesign.sim.profiles import Profile, sample
from hybriddesign.sim.rollout import Event, HostSampler, roll_out

METHODS = (*discretise.IMPLICIT, "cvodes", "idas")


@dataclass
class SimResult:
    """The simulated record and what happened.

    ``frame``: DataFrame indexed by ``time_s`` with one column per state, input,
    disturbance and output (a name used twice gets its kind appended to the later
    one: ``level_output``). ``events``: empty for a complete run. ``settings``:
    integrator, step, JIT status and compiler ``flags``, steps solved again from their initial state
    (``retried_steps``), whether the compiled kernel came from the cache
    (``kernel_cached``, ``None`` without JIT), build (with compilation) and run wall times [s], and a profile:
    ``instructions`` per step of the closed-loop kernel (``None`` unless compilable) and CPU seconds
    (:func:`cpu_s`) of building its expression (``trace_cpu_s``), of the cache look-up and compilation
    (``compile_cpu_s``), of the run (``run_cpu_s``) and of its part inside the compiled chunks
    (``kernel_cpu_s``; the rest is Python and copies), and ``residual_max``, the largest scaled
    implicit-step residual of the steps run (the convergence of a fixed Newton count). ``diagnostics``: per
    host law, a DataFrame indexed by ``time_s`` of its calls (``call_s`` wall time and
    what the law reported: status, iterations, ...).
    """

    frame: pd.DataFrame
    events: list[Event] = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    diagnostics: dict[str, pd.DataFrame] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return not self.events


@dataclass(frozen=True)
class _Layout:
    """Where each signal lives: traced-written inputs, profile and host channels, traced-law states."""

    written: tuple[str, ...]
    channels: tuple[str, ...]
    state_slices: tuple[slice, ...]
    ratios: tuple[int, ...]
    host_ratios: tuple[int, ...]


def _ratio(law: Controller, step: float) -> int:
    ratio = round(law.period / step)
    if ratio < 1 or abs(ratio * step - law.period) > 1e-9 * law.period:
        raise ValueError(f"controller {law.name}: period {law.period!r} s is not a whole multiple "
                         f"of the step {step!r} s")
    return ratio


def _layout(plant: Plant, traced: Sequence[TracedLaw], hosts: Sequence[HostLaw], step: float) -> _Layout:
    written: list[str] = []
    setpoints = {r for c in traced for r in c.reads} - set(plant.outputs) - set(plant.states)
    for c in [*traced, *hosts]:
        for name in c.writes:
            if not (isinstance(c, HostLaw) and name in setpoints):  # a host law may set a traced law's set-point
                plant.index("inputs", name)
            if name in written:
                raise ValueError(f"input {name!r} is written by more than one controller")
            written.append(name)
    traced_written = [n for n in written if any(n in c.writes for c in traced)]
    measured = set(plant.outputs) | set(plant.states)
    extra = sorted({r for c in [*traced, *hosts] for r in c.reads if r not in measured})
    open_loop = [n for n in plant.inputs if n not in traced_written]
    channels = tuple(plant.disturbances) + tuple(open_loop) + tuple(n for n in extra if n not in open_loop)
    slices, start = [], 0
    for c in traced:
        slices.append(slice(start, start + c.state_size))
        start += c.state_size
    return _Layout(tuple(traced_written), channels, tuple(slices), tuple(_ratio(c, step) for c in traced),
                   tuple(_ratio(c, step) for c in hosts))


def _step_integrator(plant: Plant, method: str, h: float, newton_iterations: int | None,
                     rtol: float, sym):
    """A Function ``(x, u, p, d, dx) -> (x_next, residual)`` over one sub-step ``h``.

    ``dx`` is the previous sub-step's increment (the Newton start, see
    :func:`discretise.newton_step`); SUNDIALS steps report a zero residual.
    """
    if method in ("cvodes", "idas"):
        nx, nu, npar = len(plant.states), len(plant.inputs), len(plant.parameters)
        xs, ps = ca.SX.sym("x", nx), ca.SX.sym("p", nu + npar + len(plant.disturbances))
        dae = {"x": xs, "p": ps, "ode": plant.rhs(xs, ps[:nu], ps[nu:nu + npar], ps[nu + npar:])}
        # A direct sparse linear solver: the default iterative one stalls on stiff buses.
        options = {"reltol": rtol, "abstol": rtol * 1e-2, "linear_solver": "csparse"}
        solver = ca.integrator("plant_step", method, dae, 0.0, h, options)
        x, u, p, d, dx = (sym.sym(n, k) for n, k in (("x", nx), ("u", nu), ("p", npar),
                                                      ("d", len(plant.disturbances)), ("dx", nx)))
        x_next = solver(x0=x, p=ca.vertcat(u, p, d))["xf"]
        return ca.Function("integrate", [x, u, p, d, dx], [x_next, ca.DM(0.0)])
    if newton_iterations is None:
        return discretise.rootfinder_step(plant, method, h, sym)
    return discretise.newton_step(plant, method, h, newton_iterations, sym, sparse_qr=True)


def _closed_loop_step(plant, controllers, layout, integrate, substeps, sym, merge=True):
    """One simulation step as a Function ``(carry, w) -> (carry_next, log)``, and ``measure``.

    ``carry = [x; written inputs; controller states; last sub-step increment; p; law parameters]``,
    ``w = [channels; update flags]``; the laws' ``parameters`` are kernel inputs, not constants,
    ``log = [x; u; y; max step residual]`` at the start of the step, ``u`` as sampled then;
    ``measure(carry, w)`` is that log row without the integration (the record's last row).
    ``merge`` (SX only): merge common subexpressions (:data:`MERGE_MIN_STEPS`).
    """
    nx, nw, npar = len(plant.states), len(layout.written), len(plant.parameters)
    ns, nq = sum(c.state_size for c in controllers), sum(len(c.parameters) for c in controllers)
    carry = sym.sym("carry", nx + nw + ns + nx + npar + nq)
    w = sym.sym("w", len(layout.channels) + len(controllers))
    x, held, cs = carry[:nx], carry[nx:nx + nw], carry[nx + nw:nx + nw + ns]
    dx, p = carry[nx + nw + ns:nx + nw + ns + nx], carry[nx + nw + ns + nx:nx + nw + ns + nx + npar]
    q = carry[nx + nw + ns + nx + npar:]
    channel = {n: w[i] for i, n in enumerate(layout.channels)}
    flags = w[len(layout.channels):]
    value = {n: held[i] for i, n in enumerate(layout.written)}
    inputs = lambda: ca.vertcat(*[value[n] if n in value else channel[n] for n in plant.inputs])  # noqa: E731
    d = ca.vertcat(*[channel[n] for n in plant.disturbances])
    y = plant.output(x, inputs(), p, d)
    measured = {**channel, **{n: x[i] for i, n in enumerate(plant.states)},
                **{n: y[i] for i, n in enumerate(plant.outputs)}}
    new_states, start = [], 0
    for k, c in enumerate(controllers):
        state = cs[layout.state_slices[k]]
        parameters = [[q[start + i] for i in range(len(c.parameters))]] if c.parameters else []
        start += len(c.parameters)
        outs, nxt = c.update([state[i] for i in range(c.state_size)], [measured[r] for r in c.reads], *parameters)
        for name, out in zip(c.writes, outs):
            value[name] = ca.if_else(flags[k], out, value[name])
        new_states.append(ca.if_else(flags[k], ca.vertcat(*nxt), state))
    measure = ca.Function("measure", [carry, w], [ca.vertcat(x, inputs(), y, 0.0)])
    u = inputs()
    x_next, worst = x, ca.DM(0.0)
    for _ in range(substeps):
        x_prev = x_next
        x_next, res = integrate(x_prev, u, p, d, dx)
        dx, worst = x_next - x_prev, ca.fmax(worst, res)
    carry_next = ca.vertcat(x_next, *[value[n] for n in layout.written], *new_states, dx, p, q)
    log = ca.vertcat(x, u, plant.output(x, u, p, d), worst)
    outputs = [carry_next, log]
    if sym is ca.SX and merge:  # merge the subexpressions shared by outputs, Newton iterations, Jacobians
        outputs = ca.cse(outputs)
    return ca.Function("closed_loop_step", [carry, w], outputs), measure


# ca.cse on the closed loop costs 6-16 us of tracing per instruction and saves 8-11 % of them
# (benchmarks/simulation.py semi-active: 0.13 s, 23.5 k -> 21.5 k; the load-sharing bus of
# reproduce_load_sharing: 0.97 s, 67.7 k -> 60.6 k); in the virtual machine (cache.VM_S_PER_OP) that
# pays from 12-32 k steps on, compiled later still, so shorter runs skip it.
MERGE_MIN_STEPS = 25_000

def cpu_s() -> float:
    """CPU seconds of this process and its finished children (the C compiler): timings that a loaded machine slows less."""
    children = os.times()
    return time.process_time() + children.children_user + children.children_system


def _compile(fn: ca.Function, flags: tuple[str, ...] | None, expression: str,
             notes: list[str]) -> tuple[ca.Function, bool | None]:
    """``fn`` compiled with ``flags`` through the kernel cache (or as is, for None); and whether the cache held it."""
    if flags is None:
        return fn, None
    try:
        return cache.compiled(fn, flags, expression)
    except RuntimeError as exc:
        notes.append(f"jit failed, ran in the CasADi virtual machine: {str(exc).splitlines()[-1][:200]}")
        return fn, None


def _columns(plant: Plant) -> list[str]:
    names, seen = [], set()
    for kind in ("states", "inputs", "disturbances", "outputs"):
        for n in getattr(plant, kind):
            names.append(n if n not in seen else f"{n}_{kind[:-1]}")
            seen.add(n)
    return names


def _first_event(frame: pd.DataFrame, residual: np.ndarray, limits: Mapping[str, tuple[float, float]],
                 residual_limit: float) -> tuple[int, Event] | None:
    """The first row with a non-finite value, an unconverged step or a value out of its range."""
    t = frame.index.to_numpy()
    candidates = []
    values = frame.to_numpy()
    bad = ~np.isfinite(values)
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size:
        i = int(rows[0])
        names = [c for c, b in zip(frame.columns, bad[i]) if b]
        candidates.append((i, Event(t[i], "non_finite", f"non-finite {names} at t = {t[i]:.6g} s")))
    rows = np.flatnonzero(~(residual <= residual_limit))
    if rows.size:
        i = int(rows[0])
        candidates.append((i, Event(t[i], "step_residual",
                                    f"implicit step from t = {t[i]:.6g} s did not converge (scaled residual "
                                    f"{residual[i]:.3g} > {residual_limit:.3g}); "
                                    "shorten the step (or raise newton_iterations)")))
    for name, (lo, hi) in limits.items():
        column = frame[name].to_numpy()
        rows = np.flatnonzero((column < lo) | (column > hi))
        if rows.size:
            i = int(rows[0])
            candidates.append((i, Event(t[i], "out_of_range",
                                        f"{name} = {column[i]:.6g} left its validity range "
                                        f"[{lo:g}, {hi:g}] at t = {t[i]:.6g} s")))
    return min(candidates, key=lambda c: c[0]) if candidates else None


def simulate(
    plant: Plant,
    x0: Mapping[str, float],
    controllers: Sequence[Controller],
    profile: Profile,
    t_end: float,
    step: float | None = None,
    method: str = "radau2",
    substeps: int = 1,
    newton_iterations: int | None = None,
    limits: Mapping[str, tuple[float, float]] | None = None,
    u0: Mapping[str, float] | None = None,
    jit: bool | None = None,
    rtol: float = 1e-8,
    residual_limit: float = 1e-6,
    parameters: Mapping[str, float] | None = None,
) -> SimResult:
    """Simulate ``plant`` from ``x0`` under ``controllers`` and ``profile`` until ``t_end`` [s].

    Parameters
    ----------
    plant, x0 : the plant and its initial states (by name).
    controllers : traced and host laws (:mod:`hybriddesign.control.laws`); every plant
        input not written by one comes from ``profile``. A host law may also write a
        set-point channel that a traced law reads (a slow law over a fast loop).
    profile : channels for every disturbance (those with a plant default may be left out),
        open-loop input and set-point name read by a controller (:mod:`hybriddesign.sim.profiles`).
    step : simulation step [s], default the shortest controller period (or ``t_end / 1000``);
        every controller period must be a whole multiple of it.
    method, substeps, newton_iterations, rtol : the integrator (module doc); ``rtol`` is
        the relative tolerance of cvodes/idas.
    limits : validity ranges ``{column: (low, high)}`` of states or outputs; leaving one is an event.
    u0 : inputs held before the first controller sample (default 0), seen by the first measurement;
        also the first value of a set-point a host law writes for a traced law (a cascade).
    jit : compile the closed-loop step with the system C compiler through the kernel
        cache (:mod:`hybriddesign.sim.cache`; falls back to the CasADi virtual machine,
        with a note in ``settings``, if compilation fails) with ``cache.FLAGS``. ``None``:
        the cheapest of the virtual machine, ``-O0`` and ``-O1`` for the horizon, a
        build's compilation counted unless the cache holds it, less what the build would
        have saved on this kernel's earlier runs in the process (:func:`~hybriddesign.sim.cache.choose_flags`;
        fixed-step methods with ``newton_iterations`` only).
    residual_limit : largest accepted implicit-step residual, relative to ``1 + |x|_inf``.
    parameters : values of the plant's exposed parameters (default its nominal ``p0``).
    """
    step = _check_arguments(plant, controllers, t_end, step, method, substeps)
    limits = dict(limits or {})
    columns = _columns(plant)
    unknown = [n for n in limits if n not in columns]
    if unknown:
        raise KeyError(f"simulate: limits for unknown columns {unknown} (columns are {columns})")
    notes: list[str] = []
    codegen = method not in ("cvodes", "idas") and newton_iterations is not None
    if jit and not codegen:
        notes.append(f"jit needs a fixed-step method with newton_iterations set; ran {method} in the virtual machine")
        jit = False
    built, cpu = time.perf_counter(), cpu_s()
    traced = [c for c in controllers if isinstance(c, TracedLaw)]
    hosts = [c for c in controllers if isinstance(c, HostLaw)]
    layout = _layout(plant, traced, hosts, step)
    sym = ca.SX if codegen else ca.MX
    integrate = _step_integrator(plant, method, step / substeps, newton_iterations, rtol, sym)
    n_steps = max(1, int(round(t_end / step)))
    step_fn, measure = _closed_loop_step(plant, traced, layout, integrate, substeps, sym, n_steps >= MERGE_MIN_STEPS)
    traced_cpu, instructions = cpu_s() - cpu, step_fn.n_instructions() if codegen else None
    expression = step_fn.serialize() if codegen else ""  # serialised once: the cache keys of every build
    if jit is None and codegen:
        build = cache.choose_flags(step_fn, n_steps, expression)
    else:
        build = cache.FLAGS if jit else None
    compiled = cpu_s()
    step_fn, hit = _compile(step_fn, build, expression, notes)
    compiled = cpu_s() - compiled
    jit = build is not None
    t = np.arange(n_steps + 1) * step
    u0 = dict(u0 or {})
    host_values = {n: float(u0.get(n, 0.0)) for c in hosts for n in c.writes}
    channels = sample({**plant.defaults, **profile, **host_values}, layout.channels, t)
    flags = np.array([np.arange(n_steps + 1) % r == 0 for r in layout.ratios], dtype=float)
    flags = flags.reshape(len(traced), n_steps + 1)
    p = plant.pack("parameters", parameters or {})
    setpoints = [n for c in hosts for n in c.writes if n not in plant.inputs]
    carry0 = _initial_carry(plant, x0, traced, layout, channels[:, 0], u0, p, setpoints)
    built = time.perf_counter() - built

    started, cpu = time.perf_counter(), cpu_s()
    w = np.vstack([channels, flags])
    sampler = HostSampler(plant, hosts, layout.channels, layout.host_ratios, measure, t) if hosts else None
    head = len(plant.states) + len(layout.written) + sum(c.state_size for c in traced)
    increment = slice(head, head + len(plant.states))  # the carry's last sub-step increment (Newton's start)
    logs, carry, events, kernel_cpu, retries = roll_out(step_fn, carry0, w, n_steps, t,
                                                       _health_check(plant, limits, residual_limit), increment, sampler)
    if sampler and not events:  # the last row shows the inputs sampled at its time, as every row does
        events = [e for e in [sampler(logs.shape[1], carry, w)] if e is not None]
    logs = np.hstack([logs, np.asarray(measure(carry, w[:, logs.shape[1]]))])
    run, run_cpu = time.perf_counter() - started, cpu_s() - cpu

    nx, nu = len(plant.states), len(plant.inputs)
    rows = logs.shape[1]
    d = channels[:len(plant.disturbances), :rows]
    data = np.vstack([logs[:nx + nu], d, logs[nx + nu:-1]]).T
    frame = pd.DataFrame(data, index=pd.Index(t[:rows], name="time_s"), columns=columns)
    found = _first_event(frame, logs[-1], limits, residual_limit)
    if found is not None:
        frame = frame.iloc[:found[0]]
        events = [found[1]]  # earlier than any solver failure, which ends the record
    settings = dict(method=method, step_s=step, substeps=substeps, newton_iterations=newton_iterations,
                    jit=jit and not notes, flags=list(build or []), kernel_cached=hit, build_s=built, run_s=run,
                    instructions=instructions, trace_cpu_s=traced_cpu, compile_cpu_s=compiled, run_cpu_s=run_cpu,
                    kernel_cpu_s=kernel_cpu, residual_max=float(np.max(logs[-1])), retried_steps=retries,
                    notes=notes)
    return SimResult(frame, events, settings, sampler.frames() if sampler else {})


def _check_arguments(plant, controllers, t_end, step, method, substeps) -> float:
    """The simulation step [s], after checking the scalar arguments."""
    if method not in METHODS:
        raise ValueError(f"simulate: method = {method!r}, expected one of {METHODS}")
    if not (t_end > 0 and math.isfinite(t_end)):
        raise ValueError(f"simulate: t_end = {t_end!r} s, expected a finite number > 0")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise ValueError(f"simulate: substeps = {substeps!r}, expected an integer >= 1")
    step = float(step) if step is not None else min([c.period for c in controllers] or [t_end / 1000])
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"simulate: step = {step!r} s, expected a finite number > 0")
    return step


def _health_check(plant: Plant, limits: Mapping[str, tuple[float, float]], residual_limit: float):
    """A test on log columns ``[x; u; y; residual]``: the first column not finite, converged and within ``limits``,
    and whether only its step's residual is wrong (its state is healthy); None when every column is."""
    names = [*plant.states, *plant.inputs, *plant.outputs]
    bounds = [(names.index(n), lo, hi) for n, (lo, hi) in limits.items() if n in names]

    def unhealthy(logs: np.ndarray) -> tuple[int, bool] | None:
        state = np.all(np.isfinite(logs[:-1]), axis=0)
        for i, lo, hi in bounds:
            state &= (logs[i] >= lo) & (logs[i] <= hi)
        bad = np.flatnonzero(~(state & (logs[-1] <= residual_limit)))
        return (int(bad[0]), bool(state[bad[0]])) if bad.size else None

    return unhealthy


def _initial_carry(plant, x0, controllers, layout, channels0, u0, p, setpoints=()) -> np.ndarray:
    """``[x0; held inputs; controller states; 0 increment; p; law parameters]``, each law started from its first sample."""
    x = plant.pack("states", x0)
    known = set(layout.written) | {n for n in plant.inputs if n in layout.channels} | set(setpoints)
    unknown = [n for n in u0 if n not in known]
    if unknown:
        raise KeyError(f"simulate: u0 names {unknown}, which no controller writes (written: {list(layout.written)})")
    held = np.array([float(u0.get(n, 0.0)) for n in layout.written])
    channel = dict(zip(layout.channels, channels0))
    u = np.array([u0.get(n, 0.0) if n in layout.written else channel[n] for n in plant.inputs], dtype=float)
    d = np.array([channel[n] for n in plant.disturbances])
    y = dict(zip(plant.outputs, np.asarray(plant.output(x, u, p, d)).ravel()))
    signals = {**channel, **dict(zip(plant.states, x)), **y}
    states = [np.asarray(c.initial([signals[r] for r in c.reads]), dtype=float).ravel() for c in controllers]
    laws = np.array([v for c in controllers for v in c.parameters], dtype=float)
    return np.concatenate([x, held, *states, np.zeros(x.size), p, laws])
