"""Fitting one parameter the thesis omits to one figure it reports.

The reproduction studies (option ``fit_to_thesis``) ask what value of an unstated
parameter (an engine inertia, a sensor lag, a commutation drop) would make the model
give a thesis figure, and report the other figures at that value (through
``hybriddesign.studies.common.fit``). A fit to one figure is not a measurement, and the
studies say so in their notes.
"""

from __future__ import annotations

import math
from typing import Callable

from scipy import optimize


def fit_factor(figure: Callable[[float], float], target: float, bracket: tuple[float, float] = (0.25, 16.0),
               rtol: float = 1e-3, name: str = "figure") -> float:
    """The factor ``f`` in ``bracket`` at which ``figure(f) == target``.

    Brent's method on ``log f`` (the factor is a scale on a positive parameter) to a
    relative tolerance ``rtol`` in ``f``. Raises ``ValueError`` naming the figure at both
    ends of the bracket when the target is not between them.
    """
    lo, hi = bracket
    if not 0 < lo < hi:
        raise ValueError(f"bracket = {bracket}: expected 0 < low < high")
    ends = figure(lo), figure(hi)
    if (ends[0] - target) * (ends[1] - target) > 0:
        raise ValueError(f"{name} = {target:g} is not reached for factors {lo:g}..{hi:g} "
                         f"({name} {ends[0]:.4g}..{ends[1]:.4g})")
    root = optimize.brentq(lambda x: figure(math.exp(x)) - target, math.log(lo), math.log(hi), xtol=rtol)
    return math.exp(root)
