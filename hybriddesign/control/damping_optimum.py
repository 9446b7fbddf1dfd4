"""Damping-optimum design of PI/PID controllers (thesis sec. 5.2-5.5).

The closed-loop characteristic polynomial is written in damping-optimum form
(eq. 5.2)::

    A_c(s) = 1 + T_e s + D2 T_e^2 s^2 + D3 D2^2 T_e^3 s^3 + ... + Dn D(n-1)^2 ... D2^(n-1) T_e^n s^n

i.e. ``a_k = D_k a_(k-1)^2 / a_(k-2)``. A controller with ``r`` free parameters sets
``T_e`` and the dominant ratios ``D2 .. D(r+1)`` by matching the lower-order
coefficients; ``Dk = 0.5`` gives about 6 % overshoot, ``D2 = 0.35`` the fastest
response without overshoot.

Polynomials are numpy arrays in ascending powers of ``s`` (see :mod:`.lti`).
Controllers (feedback path, parallel form, eq. 5.11-5.13)::

    PI,  I+P :  K_R (1 + 1/(T_I s))
    PID, I+PD:  K_R (1 + 1/(T_I s) + T_D s)

The ``I+P``/``I+PD`` forms apply P (and D) to the measurement only and I to the
error; they share the characteristic polynomial of ``PI``/``PID`` and add the
reference feed-forward ``K_FF = K_R T_FF / T_I`` with ``T_FF = T_e sqrt(1 - 2 D2)``
(eq. 5.28, 5.33), which places the closed-loop zero ``1 + T_FF s``.

Each design returns a :class:`Design` whose ``ratios`` are those ACHIEVED on the
process as described by its input (lags kept separate, no eq. 5.10 approximation),
so the effect of the design simplifications is visible. The thesis' own loops (bus
voltage, buck cascade, load sharing, rate and attitude) apply these rules in :mod:`.loops`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from numpy.polynomial import polynomial as P

from hybriddesign.control.lti import step_response, trim

#: free controller parameters per structure
STRUCTURES: dict[str, int] = {"PI": 2, "I+P": 2, "PID": 3, "I+PD": 3}
OPTIMAL = 0.5


def characteristic_polynomial(t_e: float, ratios: Sequence[float]) -> np.ndarray:
    """Damping-optimum polynomial (eq. 5.2), ascending coefficients, order ``len(ratios) + 1``.

    Parameters
    ----------
    t_e : closed-loop equivalent time constant T_e [s], > 0.
    ratios : characteristic ratios D2, D3, ..., Dn, each > 0.
    """
    if not t_e > 0 or not math.isfinite(t_e):
        raise ValueError(f"t_e = {t_e!r}: expected a finite number > 0")
    a = [1.0, float(t_e)]
    for k, d in enumerate(ratios, start=2):
        if not d > 0 or not math.isfinite(d):
            raise ValueError(f"ratio D{k} = {d!r}: expected a finite number > 0")
        a.append(float(d) * a[-1] ** 2 / a[-2])
    return np.array(a)


def characteristic_ratios(poly: Iterable[float]) -> tuple[float, tuple[float, ...]]:
    """``(T_e, (D2, ..., Dn))`` of a characteristic polynomial (inverse of eq. 5.2).

    ``T_e = a1/a0`` and ``Dk = a_k a_(k-2) / a_(k-1)^2``.
    """
    a = trim(poly)
    if a.size < 2 or a[0] == 0 or a[1] == 0:
        raise ValueError(f"characteristic_ratios: need a0 != 0 and a1 != 0 (got {a.tolist()})")
    a = a / a[0]
    ratios = tuple(float(a[k] * a[k - 2] / a[k - 1] ** 2) for k in range(2, a.size))
    return float(a[1]), ratios


def prototype_step_response(t: np.ndarray, ratios: Sequence[float], t_e: float = 1.0) -> np.ndarray:
    """Unit-step response of the prototype closed loop ``1 / A_c(s)`` (eq. 5.1) at times ``t`` [s]."""
    return step_response([1.0], characteristic_polynomial(t_e, ratios), t)


def controller_polynomials(
    structure: str, gain: float, integral_time: float, derivative_time: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Feedback path of the controller as ``(N_c, D_c)``, ascending (see module doc)."""
    _check_structure(structure)
    derivative = derivative_time if STRUCTURES[structure] == 3 else 0.0
    num = gain * np.array([1.0, integral_time, integral_time * derivative])
    return trim(num), np.array([0.0, integral_time])


def closed_loop_characteristic(
    num: Iterable[float],
    den: Iterable[float],
    structure: str,
    gain: float,
    integral_time: float,
    derivative_time: float = 0.0,
) -> np.ndarray:
    """``A(s) D_c(s) + B(s) N_c(s)`` for the process ``B/A``, normalised to ``a0 = 1``."""
    n_c, d_c = controller_polynomials(structure, gain, integral_time, derivative_time)
    poly = trim(P.polyadd(P.polymul(trim(den), d_c), P.polymul(trim(num), n_c)))
    if poly[0] == 0:
        raise ValueError("closed-loop characteristic polynomial has a root at s = 0")
    return poly / poly[0]


@dataclass(frozen=True)
class Design:
    """A damping-optimum controller design.

    ``gain`` K_R, ``integral_time`` T_I [s], ``derivative_time`` T_D [s] (0 for PI),
    ``equivalent_time`` the achieved T_e [s], ``ratios`` the achieved D2..Dn of the
    whole closed-loop polynomial ``characteristic`` (ascending, a0 = 1),
    ``target_ratios`` the design values of the dominant ratios, ``feedforward_time``
    T_FF [s] and ``feedforward_gain`` K_FF (I+P and I+PD forms; 0 otherwise and
    when D2 >= 0.5, where no lead zero helps).
    """

    structure: str
    gain: float
    integral_time: float
    derivative_time: float
    equivalent_time: float
    ratios: tuple[float, ...]
    target_ratios: tuple[float, ...]
    characteristic: tuple[float, ...]
    feedforward_time: float = 0.0
    feedforward_gain: float = 0.0


@dataclass(frozen=True)
class CascadeDesign:
    """Inner (current) and outer (voltage) loop designs of a cascade."""

    current: Design
    voltage: Design


def make_design(
    structure: str,
    gain: float,
    integral_time: float,
    derivative_time: float,
    num: Iterable[float],
    den: Iterable[float],
    target_ratios: Sequence[float],
) -> Design:
    """Bundle gains with the closed loop they achieve on the process ``num/den``."""
    poly = closed_loop_characteristic(num, den, structure, gain, integral_time, derivative_time)
    t_e, ratios = characteristic_ratios(poly)
    t_ff = k_ff = 0.0
    if structure.startswith("I+") and target_ratios[0] < OPTIMAL:
        t_ff = t_e * math.sqrt(1.0 - 2.0 * target_ratios[0])  # eq. 5.28 / 5.33
        k_ff = gain * t_ff / integral_time
    derivative = derivative_time if STRUCTURES[structure] == 3 else 0.0
    return Design(
        structure, float(gain), float(integral_time), float(derivative), t_e, ratios,
        tuple(float(d) for d in target_ratios), tuple(poly.tolist()), t_ff, k_ff,
    )


# --- closed-form rules for the process shapes of chapter 5 -------------------------


def pid_integrator_two_lags(gain: float, t1: float, t2: float, ratios: Sequence[float]) -> tuple[float, float, float]:
    """PID for ``K / (s (1 + T1 s)(1 + T2 s))``: ``(K_R, T_I, T_D)``, eq. 5.11-5.13 / 5.24-5.27.

    ``T_e = T_I = T1 T2 / ((T1 + T2) D2 D3 D4)``,
    ``T_D = D2 T_e (1 - D2 D3 T_e / (T1 + T2))``, ``K_R = (T1 + T2) / (K D2^2 D3 T_e^2)``.
    """
    d2, d3, d4 = _ratios(ratios, 3)
    t_e = t1 * t2 / ((t1 + t2) * d2 * d3 * d4)
    t_d = d2 * t_e * (1.0 - d2 * d3 * t_e / (t1 + t2))
    if t_d < 0:
        raise ValueError(f"PID design: D4 = {d4:g} gives a negative derivative time; expected D4 >= 0.25")
    return (t1 + t2) / (gain * d2**2 * d3 * t_e**2), t_e, t_d


def pi_two_lags(gain: float, t1: float, t2: float, ratios: Sequence[float]) -> tuple[float, float]:
    """PI for ``K / ((1 + T1 s)(1 + T2 s))``: ``(K_R, T_I)``, eq. 5.18-5.21 (with gain K).

    ``T_e = T1 T2 / ((T1 + T2) D2 D3)``, ``K K_R = (T1 + T2)/(D2 T_e) - 1``,
    ``T_I = T_e (1 - D2 T_e / (T1 + T2))``. Eq. 5.19 prints ``D2 D2``: the matching
    of the s^3 coefficient gives ``D2 D3``.
    """
    d2, d3 = _ratios(ratios, 2)
    t_e = t1 * t2 / ((t1 + t2) * d2 * d3)
    loop_gain = (t1 + t2) / (d2 * t_e) - 1.0
    if loop_gain <= 0:
        raise ValueError(f"PI design: D3 = {d3:g} gives a non-positive gain; expected D3 > 0.25")
    return loop_gain / gain, t_e * (1.0 - d2 * t_e / (t1 + t2))


def pi_integrator_lag(gain: float, t_sum: float, ratios: Sequence[float]) -> tuple[float, float]:
    """PI for ``K / (s (1 + T s))``: ``(K_R, T_I)``, eq. 5.30-5.32 (with gain K).

    ``T_e = T_I = T / (D2 D3)``, ``K_R = 1 / (K D2 T_e)``.
    """
    d2, d3 = _ratios(ratios, 2)
    t_e = t_sum / (d2 * d3)
    return 1.0 / (gain * d2 * t_e), t_e


# --- numeric design for a rational process -------------------------------------------


def design_numeric(
    num: Iterable[float],
    den: Iterable[float],
    structure: str = "PID",
    ratios: Sequence[float] | None = None,
) -> Design:
    """Damping-optimum gains for ``G(s) = num/den`` by coefficient matching.

    With the controller ``(q0 + q1 s + q2 s^2)/s`` (``q0 = K_R/T_I``, ``q1 = K_R``,
    ``q2 = K_R T_D``) the closed-loop coefficients are linear in ``q``. For a trial
    ``T_e`` the coefficients ``a1 .. a_r`` fix ``q``; ``T_e`` is then the root of the
    ``a_(r+1)`` mismatch, searched on a logarithmic grid around the process time
    constants and refined with Brent's method. Roots that give ``T_I <= 0``,
    ``T_D < 0`` or a closed-loop coefficient of the wrong sign are discarded; of the
    rest the largest ``T_e`` (lowest gains, most robust; sec. 5.2) is taken. Without
    process zeros the root is unique; with zeros several exact solutions can exist.

    Raises ValueError if the process is improper, has a zero at ``s = 0``, gives a
    closed loop of too low an order for the structure, or has no valid ``T_e``.
    """
    _check_structure(structure)
    r = STRUCTURES[structure]
    ratios = tuple(_ratios(ratios if ratios is not None else (OPTIMAL,) * r, r))
    b, a = trim(num), trim(den)
    if b.size > a.size:
        raise ValueError(f"design_numeric: improper process (numerator degree {b.size - 1} > denominator degree {a.size - 1})")
    if b[0] == 0:
        raise ValueError("design_numeric: the process has a zero at s = 0 (no static gain to integrate against)")
    sa = P.polymul([0.0, 1.0], a)
    order = max(sa.size, b.size + r - 1) - 1
    if order < r + 1:
        raise ValueError(
            f"design_numeric: a {structure} controller has {r} parameters and needs a closed loop of order >= {r + 1}; "
            f"this process gives order {order} (use a controller with fewer parameters)"
        )
    size = order + 1
    sa = np.pad(sa, (0, size - sa.size))
    m = np.zeros((size, r))  # closed-loop coefficient k from q_j
    for j in range(r):
        m[j : j + b.size, j] = b
    proto = characteristic_polynomial(1.0, ratios)  # a_k = proto[k] T_e^k

    def gains(t_e: float) -> np.ndarray:
        target = proto[1 : r + 1] * t_e ** np.arange(1, r + 1)
        e = m[1 : r + 1].copy()
        e[:, 0] -= target * b[0]
        try:
            return np.linalg.solve(e, -sa[1 : r + 1])
        except np.linalg.LinAlgError:
            return np.full(r, np.nan)

    def mismatch(t_e: float) -> float:
        q = gains(t_e)
        have = sa[r + 1] + m[r + 1] @ q
        want = proto[r + 1] * t_e ** (r + 1) * b[0] * q[0]
        return float((have - want) / (abs(have) + abs(want) + 1e-300))

    grid = _time_grid(a, b)[::-1]  # largest T_e first
    values = np.array([mismatch(t) for t in grid])
    for hi, lo, f_hi, f_lo in zip(grid[:-1], grid[1:], values[:-1], values[1:]):
        if not (np.isfinite(f_lo) and np.isfinite(f_hi)) or f_lo * f_hi > 0:
            continue
        from scipy import optimize  # imported when a T_e is solved for, not at start-up

        t_e = optimize.brentq(mismatch, lo, hi, xtol=1e-14 * lo, rtol=1e-13)
        if abs(mismatch(t_e)) > 1e-8:
            continue  # a sign change through a pole of q(T_e), not a root
        design = _from_q(structure, gains(t_e), b, a, ratios)
        if design is not None:
            return design
    raise ValueError(f"design_numeric: no positive T_e gives a valid {structure} for this process with ratios {ratios}")


def _from_q(structure: str, q: np.ndarray, b: np.ndarray, a: np.ndarray, ratios: tuple) -> Design | None:
    if not np.all(np.isfinite(q)) or q[0] == 0 or q[1] == 0:
        return None
    k_r, t_i = q[1], q[1] / q[0]
    t_d = q[2] / q[1] if q.size == 3 else 0.0
    if t_i <= 0 or t_d < 0:
        return None
    design = make_design(structure, k_r, t_i, t_d, b, a, ratios)
    return design if min(design.characteristic) > 0 else None


def _time_grid(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    roots = np.concatenate([P.polyroots(a) if a.size > 1 else [], P.polyroots(b) if b.size > 1 else []])
    scales = 1.0 / np.abs(roots[np.abs(roots) > 0])
    if scales.size == 0:
        scales = np.array([1.0])
    return np.geomspace(scales.min() * 1e-3, scales.max() * 1e3, 800)


def _ratios(ratios: Sequence[float], count: int) -> tuple[float, ...]:
    values = tuple(float(d) for d in ratios)
    if len(values) != count:
        raise ValueError(f"expected {count} characteristic ratios (D2..D{count + 1}), got {len(values)}: {values}")
    for k, d in enumerate(values, start=2):
        if not d > 0 or not math.isfinite(d):
            raise ValueError(f"ratio D{k} = {d!r}: expected a finite number > 0")
    return values


def _check_structure(structure: str) -> None:
    if structure not in STRUCTURES:
        raise ValueError(f"controller structure {structure!r}: expected one of {', '.join(STRUCTURES)}")
