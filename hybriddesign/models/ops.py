"""One math layer for floats, numpy arrays and CasADi symbols (SX, MX, DM).

Model equations call these functions instead of ``numpy`` or ``casadi`` directly,
so the same expression evaluates numerically and builds a symbolic graph:

>>> import casadi as ca
>>> softplus(1.0), softplus(ca.SX.sym("x"))  # doctest: +SKIP

Operations are smooth by default: ``abs``, ``max``, ``min`` and ``clip`` come as
``smooth_*`` with an explicit sharpness, so gradients exist everywhere for optimisers
and integrators. The non-smooth originals are named ``hard_*`` so that each use is
visible; :func:`count_nonsmooth` counts them in a CasADi graph (the contract tests pin
the count of each plant and of the sizing NLP).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*xs: Any) -> bool:
    """True if any argument is a CasADi SX or MX expression."""
    return any(isinstance(x, (ca.SX, ca.MX)) for x in xs)


def _casadi(*xs: Any) -> bool:
    return any(isinstance(x, CASADI_TYPES) for x in xs)


def _unary(np_fn, ca_fn):
    def fn(x):
        return ca_fn(x) if _casadi(x) else np_fn(x)

    fn.__name__ = np_fn.__name__
    fn.__doc__ = f"``{np_fn.__name__}`` for numbers, arrays and CasADi symbols."
    return fn


exp = _unary(np.exp, ca.exp)
log = _unary(np.log, ca.log)
sqrt = _unary(np.sqrt, ca.sqrt)
sin = _unary(np.sin, ca.sin)
cos = _unary(np.cos, ca.cos)
tan = _unary(np.tan, ca.tan)
tanh = _unary(np.tanh, ca.tanh)
arctan = _unary(np.arctan, ca.atan)
arcsin = _unary(np.arcsin, ca.asin)
hard_abs = _unary(np.abs, ca.fabs)
hard_sign = _unary(np.sign, ca.sign)
log1p = _unary(np.log1p, ca.log1p)
expm1 = _unary(np.expm1, ca.expm1)


def arctan2(y: Any, x: Any) -> Any:
    """Four-quadrant arctangent."""
    return ca.atan2(y, x) if _casadi(y, x) else np.arctan2(y, x)


def hard_max(a: Any, b: Any) -> Any:
    """Elementwise (non-smooth) maximum."""
    return ca.fmax(a, b) if _casadi(a, b) else np.maximum(a, b)


def hard_min(a: Any, b: Any) -> Any:
    """Elementwise (non-smooth) minimum."""
    return ca.fmin(a, b) if _casadi(a, b) else np.minimum(a, b)


def hard_where(cond: Any, a: Any, b: Any) -> Any:
    """``a`` where ``cond`` else ``b`` (``if_else`` for symbols; not differentiable at the switch)."""
    if _casadi(cond, a, b):
        return ca.if_else(cond, a, b)
    return np.where(cond, a, b)


NONSMOOTH_OPS = {getattr(ca, name): name for name in (
    "OP_FMIN", "OP_FMAX", "OP_IF_ELSE_ZERO", "OP_FABS", "OP_SIGN", "OP_FLOOR", "OP_CEIL", "OP_FMOD",
    "OP_LT", "OP_LE", "OP_EQ", "OP_NE", "OP_NOT", "OP_AND", "OP_OR")}


def count_nonsmooth(fn: ca.Function) -> dict[str, int]:
    """Non-smooth operations in an SX Function's graph, by CasADi op name (``OP_FMAX``: 2).

    Comparisons count too: they feed ``if_else`` switches. An MX Function is expanded first.
    """
    sx = fn if fn.is_a("SXFunction") else fn.expand()
    counts: dict[str, int] = {}
    for k in range(sx.n_instructions()):
        name = NONSMOOTH_OPS.get(sx.instruction_id(k))
        if name:
            counts[name] = counts.get(name, 0) + 1
    return counts


def jacobians(fn: Callable[..., Any], point: Sequence[Any]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Value of ``fn(*point)`` and its Jacobian with respect to each argument, exact by CasADi AD.

    ``fn`` is any model function written with this module (it is called once on SX
    symbols shaped like ``point``'s entries). The one way numbers are linearised: plants
    (``powertrain.linear``), engine maps, converter stages and loop processes all use it.
    """
    values = [np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in point]
    args = [ca.SX.sym(f"a{i}", v.size) for i, v in enumerate(values)]
    out = ca.vec(ca.vertcat(fn(*[a[0] if a.numel() == 1 else a for a in args])))
    grad = ca.Function("jacobians", args, [out, *[ca.jacobian(out, a) for a in args]])
    value, *jacs = grad(*values)
    return np.asarray(value, dtype=float).ravel(), [np.asarray(j, dtype=float) for j in jacs]


def softplus(x: Any, sharpness: float = 1.0) -> Any:
    """Smooth ``max(x, 0)``: ``log(1 + exp(k x)) / k``; error at most ``log(2)/k``.

    Written in the overflow-safe form ``max(x,0) + log1p(exp(-|k x|)) / k``.
    """
    k = sharpness
    return hard_max(x, 0.0) + log1p(exp(-hard_abs(k * x))) / k


def smooth_abs(x: Any, eps: float) -> Any:
    """Smooth ``|x|``: ``sqrt(x^2 + eps^2) - eps`` (exact at 0, error at most eps)."""
    return sqrt(x * x + eps * eps) - eps


def smooth_max(a: Any, b: Any, sharpness: float) -> Any:
    """Smooth ``max(a, b)`` through :func:`softplus` of the difference."""
    return b + softplus(a - b, sharpness)


def smooth_min(a: Any, b: Any, sharpness: float) -> Any:
    """Smooth ``min(a, b)``."""
    return a - softplus(a - b, sharpness)


def rounded_negative_part(x: Any, width: float) -> Any:
    """C1 ``min(x, 0)`` that is exactly 0 for ``x >= 0``.

    ``-x^2 / (2 w)`` on ``[-w, 0]``, ``x + w/2`` below: monotone, slope 0 at 0 and 1 from
    ``-w`` down (a Huber-type corner of width ``w``).
    """
    m = hard_min(x, 0.0)
    return hard_where(m < -width, m + 0.5 * width, -m * m / (2.0 * width))


def smooth_clip(x: Any, lo: float, hi: float, sharpness: float) -> Any:
    """Smooth saturation of ``x`` into ``[lo, hi]``."""
    return smooth_min(smooth_max(x, lo, sharpness), hi, sharpness)


def sigmoid(x: Any) -> Any:
    """Logistic function ``1 / (1 + exp(-x))``, overflow-safe for numbers."""
    return 0.5 * (1.0 + tanh(0.5 * x))


def polyval(coeffs: Sequence[float], x: Any) -> Any:
    """Polynomial with coefficients highest power first (Horner)."""
    out = 0.0 * x + coeffs[0]
    for c in coeffs[1:]:
        out = out * x + c
    return out


def matrix(rows: Sequence[Sequence[Any]]) -> Any:
    """A matrix from rows: CasADi for CasADi entries, else a numpy array.

    Numeric entries may be arrays of one shape (vectorised evaluation); the
    result then has shape ``(rows, cols, *shape)``.
    """
    if _casadi(*[e for r in rows for e in r]):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def vector(elements: Sequence[Any]) -> Any:
    """A column vector: CasADi column for CasADi entries, else a numpy array."""
    if _casadi(*elements):
        return ca.vertcat(*elements)
    return np.array(elements, dtype=float)


def dot(a: Any, b: Any) -> Any:
    """Matrix product ``a @ b`` for either world."""
    return ca.mtimes(a, b) if _casadi(a, b) else np.asarray(a) @ np.asarray(b)


def cross(a: Any, b: Any) -> Any:
    """Cross product of two 3-vectors."""
    return ca.cross(a, b) if _casadi(a, b) else np.cross(a, b)


def transpose(a: Any) -> Any:
    """Matrix transpose."""
    return a.T


def interp_smooth(x: Any, xp: Sequence[float], fp: Sequence[float], width: float | None = None) -> Any:
    """Smooth piecewise-linear interpolation through ``(xp, fp)``, linear beyond the ends.

    The kinks of the linear interpolant are rounded by softplus ramps of width
    ``width`` (default a tenth of the smallest knot spacing), so the result is
    infinitely differentiable and works on CasADi symbols, in ``x`` and in ``fp`` (a
    symbol column: table values fitted by ``identify``). ``xp`` must be strictly
    increasing. At the knots the error is at most ``log(2) * width * |slope jump|``.
    """
    xp = np.asarray(xp, dtype=float)
    if xp.ndim != 1 or xp.size < 2 or np.any(np.diff(xp) <= 0):
        raise ValueError("interp_smooth: xp must be a strictly increasing sequence of length >= 2")
    fp = fp if is_symbolic(fp) else np.asarray(fp, dtype=float)
    slopes = [(fp[k + 1] - fp[k]) / (xp[k + 1] - xp[k]) for k in range(xp.size - 1)]
    w = float(width) if width is not None else 0.1 * float(np.min(np.diff(xp)))
    out = fp[0] + slopes[0] * (x - xp[0])
    for k, knot in enumerate(xp[1:-1]):
        out = out + (slopes[k + 1] - slopes[k]) * softplus(x - knot, 1.0 / w)
    return out
