"""Small linear-system helpers: polynomials, step responses, step-response metrics.

Polynomials in ``s`` are numpy arrays of coefficients in ASCENDING powers
(``c[k]`` multiplies ``s**k``), the order the damping optimum is written in
(thesis eq. 5.1-5.2) and the order of :mod:`numpy.polynomial.polynomial`.
This is the one order of the package: the transfer functions ``(num, den)`` of the
``models.engine`` and ``models.dcdc`` linearisations, of the loop processes
(:mod:`.loops`) and of the designs (:mod:`.damping_optimum`) are pairs of such arrays;
``powertrain.linear.transfer_function`` gives ``numpy.polynomial.Polynomial`` objects
in the same order (their ``coef``).
:func:`step_metrics` is general: the closed-loop simulations use it too.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np
from numpy.polynomial import polynomial as P


def lag_polynomial(time_constants: Iterable[float]) -> np.ndarray:
    """Denominator of a chain of first-order lags, prod_i (1 + T_i s); T_i in s."""
    poly = np.array([1.0])
    for tau in time_constants:
        poly = P.polymul(poly, [1.0, float(tau)])
    return poly


def trim(poly: Iterable[float]) -> np.ndarray:
    """The polynomial without zero leading (highest-power) coefficients."""
    c = np.atleast_1d(np.asarray(poly, dtype=float))
    nonzero = np.flatnonzero(c)
    if nonzero.size == 0:
        raise ValueError("polynomial is identically zero")
    return c[: nonzero[-1] + 1]


def step_response(num: Iterable[float], den: Iterable[float], t: np.ndarray) -> np.ndarray:
    """Unit-step response of num(s)/den(s) (ascending coefficients) at times ``t`` [s].

    The system must be proper (deg num <= deg den); ``t`` starts at 0 and is uniform.
    Exact for a held unit step: the controllable canonical form is discretised with the
    sampling period (zero-order hold, matrix exponential) and the recursion
    ``x[k+1] = Ad x[k] + Bd`` evaluated in blocks of powers of ``Ad`` (no per-sample loop).
    """
    b, a = trim(num), trim(den)
    if b.size > a.size:
        raise ValueError(f"step_response: improper system (numerator degree {b.size - 1} > denominator degree {a.size - 1})")
    t = np.asarray(t, dtype=float)
    n = a.size - 1
    b = np.concatenate([b, np.zeros(a.size - b.size)]) / a[-1]
    a = a / a[-1]
    feedthrough = b[-1]
    if n == 0 or t.size < 2:
        return np.full(t.shape, feedthrough)
    companion = np.zeros((n, n))
    companion[:-1, 1:] = np.eye(n - 1)
    companion[-1] = -a[:-1]
    ad, bd = _zoh(companion, t[1] - t[0])
    x = _held_recursion(ad, bd, t.size)
    return x @ (b[:-1] - feedthrough * a[:-1]) + feedthrough


def _zoh(a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``dx/dt = A x + e_n u`` held over ``dt``.

    The matrix exponential runs on one BLAS thread: on a small matrix a threaded LAPACK
    only adds hand-overs, and on a busy machine those cost 5-30 ms a call instead of 50 us.
    """
    from scipy.linalg import expm

    n = a.shape[0]
    augmented = np.zeros((n + 1, n + 1))
    augmented[:n, :n], augmented[n - 1, n] = a, 1.0
    with _blas().limit(limits=1, user_api="blas"):
        phi = expm(augmented * dt)
    return phi[:n, :n], phi[:n, n]


@functools.cache
def _blas():
    """The loaded BLAS libraries (scipy's among them once it is imported), found once: a search costs milliseconds."""
    import threadpoolctl

    return threadpoolctl.ThreadpoolController()


def _held_recursion(ad: np.ndarray, bd: np.ndarray, count: int) -> np.ndarray:
    """States ``x[0..count-1]`` (rows) of ``x[k+1] = Ad x[k] + Bd`` from ``x[0] = 0``, in blocks."""
    n, block = ad.shape[0], max(1, math.isqrt(count))
    powers, sums = np.empty((block + 1, n, n)), np.empty((block + 1, n))
    powers[0], sums[0] = np.eye(n), 0.0
    for j in range(block):  # Ad^j and x[j] = sum_{i<j} Ad^i Bd
        powers[j + 1] = ad @ powers[j]
        sums[j + 1] = ad @ sums[j] + bd
    starts = np.empty((-(-count // block), n))
    starts[0] = 0.0
    for m in range(1, starts.shape[0]):
        starts[m] = powers[block] @ starts[m - 1] + sums[block]
    x = np.einsum("jik,mk->mji", powers[:block], starts) + sums[:block]
    return x.reshape(-1, n)[:count]


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures; times in the unit of ``t`` given to :func:`step_metrics`.

    ``rise_time`` is the first time the output reaches the reference (NaN if it never
    does), ``settling_time`` the time after which the output stays within the band
    around the reference (NaN if it has not settled by the end of the record).
    """

    overshoot_pct: float
    rise_time: float
    settling_time: float
    steady_state_error: float

    def as_dict(self) -> dict[str, float]:
        return dict(
            overshoot_pct=self.overshoot_pct,
            rise_time=self.rise_time,
            settling_time=self.settling_time,
            steady_state_error=self.steady_state_error,
        )


def _crossing_time(t: np.ndarray, f: np.ndarray, i: int) -> float:
    """Time where f crosses zero between samples i-1 and i (linear interpolation)."""
    if i == 0 or f[i] == f[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (t[i] - t[i - 1]) * f[i - 1] / (f[i - 1] - f[i]))


def step_metrics(t: Iterable[float], y: Iterable[float], reference: float = 1.0, band: float = 0.02) -> StepMetrics:
    """Overshoot, rise time, settling time and steady-state error of a step response.

    Parameters
    ----------
    t, y : sampled time and output; the step goes from ``y[0]`` to ``reference``.
    reference : the target value.
    band : settling band as a fraction of the step size ``|reference - y[0]|`` (0.02 = 2 %).

    Overshoot (%) is the largest excursion beyond the reference, relative to the step
    size (0 if there is none); the steady-state error is ``reference - y[-1]``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.size < 2:
        raise ValueError(f"step_metrics: t and y need the same shape with at least 2 samples (got {t.shape}, {y.shape})")
    step = reference - y[0]
    if step == 0:
        raise ValueError("step_metrics: the response starts at the reference (zero step)")
    progress = (y - y[0]) / step  # 0 at the start, 1 at the reference
    overshoot = max(0.0, float(progress.max()) - 1.0) * 100.0
    reached = np.flatnonzero(progress >= 1.0)
    rise = _crossing_time(t, progress - 1.0, int(reached[0])) if reached.size else math.nan
    outside = np.flatnonzero(np.abs(progress - 1.0) > band)
    if outside.size == 0:
        settling = float(t[0])
    elif outside[-1] == t.size - 1:
        settling = math.nan
    else:
        k = int(outside[-1]) + 1
        settling = _crossing_time(t, np.abs(progress - 1.0) - band, k)
    return StepMetrics(overshoot, rise, settling, float(reference - y[-1]))
