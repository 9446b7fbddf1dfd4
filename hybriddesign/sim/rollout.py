"""Rolling a compiled closed-loop step out over a horizon, and sampling host laws between chunks."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca
import numpy as np
import pandas as pd

from hybriddesign.control.laws import HostLaw
from hybriddesign.powertrain.plant import Plant

CHUNK_STEPS = 2000  # steps per mapaccum call: events stop the run within one chunk


@dataclass(frozen=True)
class Event:
    """Why a run stopped: ``kind`` is "non_finite", "out_of_range", "step_residual", "solver" or "controller"."""

    time: float
    kind: str
    message: str



class HostSampler:
    """Calls the host laws at their samples and writes their outputs into the held channels ``w``."""

    def __init__(self, plant: Plant, hosts: Sequence[HostLaw], channels: Sequence[str], ratios: Sequence[int],
                 measure: ca.Function, t: np.ndarray) -> None:
        self.hosts, self.ratios, self.measure, self.t = hosts, tuple(ratios), measure, t
        self.names = [*plant.states, *plant.inputs, *plant.outputs]
        self.rows = {n: list(channels).index(n) for c in hosts for n in c.writes}
        self.channels = tuple(channels)
        self.records: dict[str, list[dict]] = {c.name: [] for c in hosts}
        self.period = math.gcd(*self.ratios)

    def __call__(self, n: int, carry: np.ndarray, w: np.ndarray) -> Event | None:
        """Sample every host law due at step ``n``; an exception of a law is an event."""
        due = [k for k, r in enumerate(self.ratios) if n % r == 0]
        if not due:
            return None
        log = np.asarray(self.measure(carry, w[:, n])).ravel()
        signals = {**dict(zip(self.channels, w[:len(self.channels), n])), **dict(zip(self.names, log))}
        for k in due:
            law = self.hosts[k]
            started = time.perf_counter()
            try:
                outputs, diagnostics = law.update(float(self.t[n]), {r: signals[r] for r in law.reads})
            except Exception as exc:  # noqa: BLE001 - a failing law ends the run as an event
                return Event(self.t[n], "controller", f"controller {law.name} failed at t = {self.t[n]:.6g} s: "
                                                      f"{type(exc).__name__}: {exc}")
            call = time.perf_counter() - started
            for name, value in zip(law.writes, outputs, strict=True):
                w[self.rows[name], n:] = float(value)
            self.records[law.name].append({"time_s": float(self.t[n]), "call_s": call, **dict(diagnostics)})
        return None

    def frames(self) -> dict[str, pd.DataFrame]:
        """Per law, its calls as a DataFrame indexed by ``time_s``."""
        empty = pd.DataFrame(index=pd.Index([], name="time_s"))
        return {name: pd.DataFrame(rows).set_index("time_s") if rows else empty for name, rows in self.records.items()}


def roll_out(step_fn: ca.Function, carry0: np.ndarray, w: np.ndarray, n_steps: int, t: np.ndarray,
             unhealthy: Callable[[np.ndarray], tuple[int, bool] | None], increment: slice,
             sampler: HostSampler | None = None):
    """The steps in ``mapaccum`` chunks, stopping after a chunk that is not healthy.

    Chunks are :data:`CHUNK_STEPS` long, or the host laws' common period when there are
    host laws (``sampler`` samples them before each chunk). ``unhealthy(logs)`` names the first
    log column that is not finite, converged and in range, and whether only its step's residual is
    wrong: that step is solved again with Newton started from its initial state (the ``increment``
    slice of the carry zeroed, :func:`_retried`) and the chunk goes on from it; a run whose steps all
    converge is not touched. On a solver exception, that chunk runs step by step up to the failure.
    Returns ``(logs, carry, events, kernel_s, retries)``: one log column per step done, the carry after
    the last, the CPU seconds spent in the compiled chunks (the rest of the roll-out is Python and
    copies) and the number of steps solved again.
    """
    size = min(sampler.period if sampler else CHUNK_STEPS, n_steps)
    chunk = _Chunk(step_fn, carry0.size, w, size)
    start, logs, retries = carry0.copy(), [], 0
    for first in range(0, n_steps, size):
        event = sampler(first, start, w) if sampler else None
        if event is not None:
            return _stacked(step_fn, logs), start, [event], chunk.kernel_s, retries
        done = min(size, n_steps - first)
        try:
            log, carries = chunk(start, first, done)
        except RuntimeError:
            return (*_step_by_step(step_fn, start.copy(), w, first, first + done, t, logs), chunk.kernel_s, retries)
        fault = unhealthy(log)
        while fault is not None and fault[1]:  # a step that did not converge from its extrapolated start
            n = fault[0]
            carry, column = _retried(step_fn, carries[:, n - 1] if n else start, w[:, first + n], increment)
            if unhealthy(column[:, None]) is not None:  # the event stands
                break
            retries += 1
            log, carries = np.c_[log[:, :n], column], np.c_[carries[:, :n], carry]  # copies: the buffer is reused
            rest, rest_carries = chunk(carry, first + n + 1, done - n - 1)
            log, carries = np.c_[log, rest], np.c_[carries, rest_carries]
            fault = unhealthy(log)
        start[:] = carries[:, done - 1]  # the carry after the last real step
        logs.append(log)
        if fault is not None:
            break
    return np.hstack(logs), start, [], chunk.kernel_s, retries


def _retried(step_fn: ca.Function, carry: np.ndarray, w: np.ndarray, increment: slice):
    """One step from ``carry`` with the last increment zeroed: Newton from the step's initial state instead of the
    linear extrapolation of the previous step, which after a jump (a load step, a controller's kick) may lie
    outside Newton's basin. Returns the carry after it and its log column."""
    cold = carry.copy()
    cold[increment] = 0.0
    nxt, log = step_fn(cold, w)
    return np.asarray(nxt).ravel(), np.asarray(log).ravel()


def _stacked(step_fn: ca.Function, logs: list[np.ndarray]) -> np.ndarray:
    return np.hstack(logs) if logs else np.zeros((step_fn.size1_out(1), 0))


class _Chunk:
    """The compiled chunk called through a buffer: arguments and results in numpy memory, no DM conversions.

    CasADi is column-major, so a C-order (steps, rows) array is the (rows, steps) matrix.
    """

    def __init__(self, step_fn: ca.Function, n_carry: int, w: np.ndarray, size: int) -> None:
        self.buffer, self.trigger = _chunk(step_fn, n_carry, w.shape[0], size).buffer()
        self.w, self.kernel_s = w, 0.0
        self.start, self.w_chunk = np.empty(n_carry), np.empty((size, w.shape[0]))
        self.carries, self.log = np.empty((size, n_carry)), np.empty((size, step_fn.size1_out(1)))
        for i, array in enumerate((self.start, self.w_chunk)):
            self.buffer.set_arg(i, memoryview(array))
        for i, array in enumerate((self.carries, self.log)):
            self.buffer.set_res(i, memoryview(array))

    def __call__(self, carry: np.ndarray, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Steps ``first`` to ``first + count`` from ``carry``: their log columns and the carry after each (a view
        of the buffer, overwritten by the next call)."""
        if count == 0:
            return self.log[:0].T, self.carries[:0].T
        self.start[:] = carry
        self.w_chunk[:count] = self.w[:, first:first + count].T
        self.w_chunk[count:] = self.w[:, -2]  # padding after the end, discarded
        started = time.process_time()
        self.trigger()
        self.kernel_s += time.process_time() - started
        return self.log[:count].T.copy(), self.carries[:count].T


def _chunk(step_fn: ca.Function, n_carry: int, n_w: int, size: int) -> ca.Function:
    """``(carry, w) -> (carries, logs)`` over ``size`` steps: the carry after each step and its log.

    A ``mapaccum`` of ``size`` steps costs time in proportion to ``size`` to build (22 ms
    for 2000 steps); a mapaccum of blocks, each a mapaccum of about ``sqrt(size)`` steps,
    runs the same steps in the same order and builds in a fraction of that.
    """
    inner = max(k for k in range(1, math.isqrt(size) + 1) if size % k == 0)
    carry, w = ca.MX.sym("carry", n_carry), ca.MX.sym("w", n_w, inner)
    carries, logs = step_fn.mapaccum("steps", inner)(carry, w)
    block = ca.Function("block", [carry, w], [carries[:, -1], carries, logs])
    carry, w = ca.MX.sym("carry", n_carry), ca.MX.sym("w", n_w, size)
    _, carries, logs = block.mapaccum("blocks", size // inner)(carry, w)
    return ca.Function("chunk", [carry, w], [carries, logs])


def _step_by_step(step_fn, carry, w, first, last, t, logs):
    """Steps ``first`` to ``last`` one call each, to find the one whose integrator fails."""
    for n in range(first, last):
        try:
            nxt, log = step_fn(carry, w[:, n])
        except RuntimeError as exc:
            event = Event(t[n], "solver", f"integrator failed on the step from t = {t[n]:.6g} s: "
                                          f"{str(exc).splitlines()[-1][:200]}")
            return _stacked(step_fn, logs), carry, [event]
        logs.append(np.asarray(log))
        carry = np.asarray(nxt).ravel()
    return np.hstack(logs), carry, []
