"""The controller contract: discrete laws with their own sample period, in two kinds.

A **traced law** (:class:`TracedLaw`) is written with :mod:`hybriddesign.models.ops`,
so the same update runs on floats and inside the one compiled CasADi Function of the
whole closed loop (``sim.simulate`` in traced mode): PID/PI loops, state feedback,
an explicit MPC law. A **host law** (:class:`HostLaw`) is any Python callable: it may
call OSQP, cvxpy, an Opti NMPC or a dynamic-programming table, and returns its
diagnostics (status, iterations, objective) beside its outputs; the simulator calls it
at its period from a Python loop, runs the compiled plant between its samples, and
records the time of each call.

Both read named signals (plant outputs, plant states and profile channels: a law may
use state feedback) and write named plant inputs, held until their next sample
(zero-order hold; multi-rate control). Every law samples at t = 0 and then every
``period``.

:func:`pid_controller` wraps :func:`hybriddesign.control.pid.pid_law`, the one
discrete PID law (filtered D, back-calculation anti-windup, output limits, I+PD
form, feed-forward) that ``PID.step`` also runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from hybriddesign.control.pid import PIDGains, coefficients, pid_law

Law = Callable[[Sequence[Any], Sequence[Any]], tuple[Sequence[Any], Sequence[Any]]]
HostUpdate = Callable[[float, Mapping[str, float]], tuple[Sequence[float], Mapping[str, Any]]]


def _check_law(law: Any) -> None:
    if not (law.period > 0 and math.isfinite(law.period)):
        raise ValueError(f"controller {law.name}: period = {law.period!r} s, expected a finite number > 0")
    if not law.writes:
        raise ValueError(f"controller {law.name}: writes no input")


@dataclass(frozen=True)
class TracedLaw:
    """A discrete law traced into the compiled loop, period ``period`` [s] (a whole multiple of the step).

    ``update(state, signals) -> (outputs, next_state)`` gets the signals named in
    ``reads`` and returns one value per name in ``writes``; ``initial(signals)`` gives
    the state at the first sample from that sample's signals. ``parameters``: numbers
    (gains, set-points) that ``update(state, signals, parameters)`` takes as a third
    argument, defaulting to these values; the simulator passes them as kernel inputs,
    so laws that differ only in them share one compiled kernel.
    """

    name: str
    period: float
    reads: tuple[str, ...]
    writes: tuple[str, ...]
    state_size: int
    update: Law
    initial: Callable[[Sequence[float]], Sequence[float]]
    parameters: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        _check_law(self)


@dataclass(frozen=True)
class HostLaw:
    """A discrete law called from Python at period ``period`` [s] (a whole multiple of the step).

    ``update(t, signals) -> (outputs, diagnostics)``: ``signals`` maps each name in
    ``reads`` to its value at ``t``; ``outputs`` has one value per name in ``writes``;
    ``diagnostics`` is a flat mapping of numbers or strings (solver ``status``,
    ``iterations``, ``objective``, ...) recorded per call with the call's wall time.
    Any state lives in the callable (an object with ``__call__``).
    """

    name: str
    period: float
    reads: tuple[str, ...]
    writes: tuple[str, ...]
    update: HostUpdate

    def __post_init__(self) -> None:
        _check_law(self)


Controller = TracedLaw | HostLaw


def pid_controller(name: str, gains: PIDGains, period: float, measurement: str, writes: str,
                   reference: str | float, feedforward: str | None = None, integral: float = 0.0) -> TracedLaw:
    """A :func:`pid_law` controller of one plant input.

    ``reference`` is a number or the name of a profile channel (a set-point
    schedule); ``feedforward`` optionally names a signal added to the output;
    ``integral`` preloads the integrator (bumpless start from a steady state).
    """
    reads = [measurement] + [s for s in (reference, feedforward) if isinstance(s, str)]
    fixed = () if isinstance(reference, str) else (float(reference),)
    parameters = (*fixed, *coefficients(gains, period))

    def signals(values, parameters):
        named = dict(zip(reads, values))
        r = named[reference] if isinstance(reference, str) else parameters[0]
        return r, named[measurement], named[feedforward] if feedforward else 0.0

    def update(state, values, parameters=parameters):
        r, y, ff = signals(values, parameters)
        u, next_state = pid_law(gains, period, state, r, y, ff, values=parameters[len(fixed):])
        return [u], list(next_state)

    def initial(values):
        r, y, _ = signals(values, parameters)
        return np.array([integral, 0.0, r - y if gains.form == "pid" else -y], dtype=float)

    return TracedLaw(name, float(period), tuple(reads), (writes,), 3, update, initial, parameters)
