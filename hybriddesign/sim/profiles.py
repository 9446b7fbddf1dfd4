"""Load and set-point profiles: named signals of time for the closed-loop simulation.

A :class:`Signal` is a function of time ``t`` [s] built from :mod:`hybriddesign.models.ops`
(``fmin``/``fmax``/``where``), so it evaluates on floats, numpy arrays (the simulation
samples it once on its time grid) and CasADi symbols (for optimal control over the
same profile). A profile is a mapping ``channel name -> Signal or number``; the
channel names are plant disturbances, open-loop plant inputs or set-points read by
controllers. The simulation holds each channel at its value at the start of every
step (zero-order hold on the step grid).

Loads enter as the plant defines its disturbances:

- a current sink: ``step``/``ramp``/``piecewise_linear`` of the current [A];
- a resistive load: a conductance [S] (the plant draws ``G * v_bus``);
- a mission power profile (:func:`mission_power`): power [W] against time, for a
  constant-power disturbance (the topologies' ``load_power``: the plant draws
  ``P / v_bus``, which is how the propulsion drives behave under their speed loops).
  To feed a current-sink plant instead, divide by a nominal bus voltage with
  :func:`scaled` (exact only while the bus holds that voltage).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from hybriddesign.models import ops


@dataclass(frozen=True)
class Signal:
    """A named description and a function ``f(t)`` valid for floats, arrays and CasADi."""

    description: str
    function: Callable[[Any], Any]

    def __call__(self, t: Any) -> Any:
        return self.function(t)


Profile = Mapping[str, "Signal | float"]


def _finite(name: str, **values: float) -> None:
    for key, v in values.items():
        if not np.isfinite(v):
            raise ValueError(f"{name}: {key} = {v!r}, expected a finite number")


def constant(value: float) -> Signal:
    """``value`` at all times."""
    _finite("constant", value=value)
    return Signal(f"constant {value:g}", lambda t: 0.0 * t + value)


def step(time: float, before: float, after: float) -> Signal:
    """``before`` for ``t < time``, ``after`` from ``time`` on [s]."""
    _finite("step", time=time, before=before, after=after)
    return Signal(f"step {before:g} -> {after:g} at {time:g} s",
                  lambda t: ops.hard_where(t >= time, 0.0 * t + after, 0.0 * t + before))


def ramp(start: float, end: float, before: float, after: float) -> Signal:
    """``before`` until ``start``, linear to ``after`` at ``end``, then ``after`` [s]."""
    _finite("ramp", start=start, end=end, before=before, after=after)
    if not end > start:
        raise ValueError(f"ramp: end = {end!r} s must be after start = {start!r} s")
    rise, span = after - before, end - start
    return Signal(f"ramp {before:g} -> {after:g} over {start:g}-{end:g} s",
                  lambda t: before + rise * ((ops.hard_min(ops.hard_max(t, start), end) - start) / span))


def piecewise_linear(times: Sequence[float], values: Sequence[float]) -> Signal:
    """Linear interpolation through ``(times, values)``, held constant beyond the ends.

    ``times`` must be non-decreasing; a repeated time is a step (the value jumps
    there). Exact (no smoothing). Numbers and arrays are interpolated by a binary
    search of the knots (``O(samples log knots)``); a CasADi expression gets the
    same function as a sum of clipped ramps and steps (one term per knot).
    """
    t_k = np.asarray(times, dtype=float)
    v_k = np.asarray(values, dtype=float)
    if t_k.ndim != 1 or t_k.shape != v_k.shape or t_k.size < 1:
        raise ValueError(f"piecewise_linear: times and values need one equal length >= 1 "
                         f"(got {t_k.shape}, {v_k.shape})")
    if not (np.all(np.isfinite(t_k)) and np.all(np.isfinite(v_k))):
        raise ValueError("piecewise_linear: times and values must be finite")
    if np.any(np.diff(t_k) < 0):
        raise ValueError(f"piecewise_linear: times must be non-decreasing (got {t_k.tolist()})")
    pieces = [ramp(a, b, 0.0, dv) if b > a else step(a, 0.0, dv)
              for a, b, dv in zip(t_k[:-1], t_k[1:], np.diff(v_k))]
    first = float(v_k[0])

    def f(t):
        if not ops.is_symbolic(t):
            return _interpolate(t_k, v_k, t)
        out = 0.0 * t + first
        for piece in pieces:
            out = out + piece(t)
        return out

    return Signal(f"piecewise linear through {t_k.size} points over {t_k[0]:g}-{t_k[-1]:g} s", f)



def _interpolate(t_k: np.ndarray, v_k: np.ndarray, t: Any) -> Any:
    """The piecewise-linear values at ``t`` (a number or an array): the knots ``lo <= t < hi``
    by one search, the value after the jump at a repeated time, the end values beyond the ends."""
    t = np.asarray(t, dtype=float)
    right = np.searchsorted(t_k, t, side="right")
    lo, hi = np.maximum(right - 1, 0), np.minimum(right, t_k.size - 1)
    width = t_k[hi] - t_k[lo]  # 0 only where lo == hi (before the first or from the last knot on)
    inside = width > 0
    fraction = np.where(inside, (t - t_k[lo]) / np.where(inside, width, 1.0), 0.0)
    return (v_k[lo] + (v_k[hi] - v_k[lo]) * fraction)[()]


def mission_power(table: Any, time_column: str = "time_s", power_column: str = "power_w") -> Signal:
    """Bus power demand [W] of a mission from a table (a DataFrame or a mapping of columns).

    Piecewise linear between the rows (see :func:`piecewise_linear`); feed it to a
    constant-power disturbance of the plant (module doc).
    """
    for column in (time_column, power_column):
        if column not in table:
            raise KeyError(f"mission_power: the table has no column {column!r} (has {list(table)})")
    signal = piecewise_linear(np.asarray(table[time_column], float), np.asarray(table[power_column], float))
    return Signal(f"mission power, {signal.description}", signal.function)


def scaled(signal: Signal, factor: float) -> Signal:
    """``factor * signal(t)``: e.g. power / nominal voltage -> current."""
    _finite("scaled", factor=factor)
    return Signal(f"{factor:g} x {signal.description}", lambda t: factor * signal(t))


def sample(profile: Profile, names: Sequence[str], t: np.ndarray) -> np.ndarray:
    """The channels ``names`` of ``profile`` on the time grid ``t``: shape ``(len(names), len(t))``.

    A KeyError names the missing channels; non-finite samples raise ValueError.
    """
    missing = [n for n in names if n not in profile]
    if missing:
        raise KeyError(f"profile has no channel for {missing} (has {sorted(profile)})")
    t = np.asarray(t, dtype=float)
    rows = [np.broadcast_to(np.asarray(profile[n](t) if callable(profile[n]) else float(profile[n]), float), t.shape)
            for n in names]
    out = np.array(rows, dtype=float).reshape(len(names), t.size)
    bad = [n for n, row in zip(names, out) if not np.all(np.isfinite(row))]
    if bad:
        raise ValueError(f"profile channels {bad} are not finite on the time grid")
    return out
