"""The one linearisation of a plant: continuous Jacobians at a point, and their zero-order-hold discretisation.

About an operating point ``(x0, u0, p0, d0)``::

    dx/dt = A dx + B du + E dd + G dp        dy = C dx + D du + F dd + H dp

exact by CasADi AD (:func:`hybriddesign.models.ops.jacobians`). :func:`discretise`
turns it into ``dx[k+1] = Ad dx[k] + Bd du[k] + Ed dd[k] + Gd dp`` for inputs held over
a sample period ``dt`` (zero-order hold, by the matrix exponential of the augmented
system), the form a linear MPC or a Kalman filter needs. Transfer functions from one
input to one output use ascending-order polynomials, as everywhere in the project
(:mod:`hybriddesign.control.lti`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial
from scipy.linalg import expm

from hybriddesign.models import ops
from hybriddesign.powertrain.plant import Plant, SteadyState


@dataclass(frozen=True)
class Linearisation:
    """Jacobians of a plant about ``point``; ``dt`` is None for the continuous form, else the sample period [s]."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    G: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    H: np.ndarray
    point: SteadyState
    p: np.ndarray
    dt: float | None = None


def linearise(plant: Plant, point: SteadyState, p: np.ndarray | None = None) -> Linearisation:
    """Continuous Jacobians of ``plant`` at ``point`` (parameters at ``p``, default the nominal ``p0``)."""
    p = plant.p0 if p is None else np.asarray(p, dtype=float)
    args = [plant.pack("states", point.states), plant.pack("inputs", point.inputs), p,
            plant.pack("disturbances", point.disturbances)]

    def jac(fn):
        _, (dx, du, dp, dd) = ops.jacobians(fn, args)
        return dx, du, dd, dp

    A, B, E, G = jac(plant.rhs)
    C, D, F, H = jac(plant.output)
    return Linearisation(A, B, E, G, C, D, F, H, point, p)


def discretise(lin: Linearisation, dt: float) -> Linearisation:
    """Zero-order-hold discretisation over ``dt`` [s] of a continuous linearisation.

    ``exp([[A, W], [0, 0]] dt) = [[Ad, Wd], [0, I]]`` with ``W = [B, E, G]``: inputs,
    disturbances and parameters held over the period. ``C, D, F, H`` are unchanged.
    """
    if lin.dt is not None:
        raise ValueError(f"discretise: the linearisation is already discrete (dt = {lin.dt} s)")
    if not dt > 0:
        raise ValueError(f"discretise: dt = {dt!r} s, expected > 0")
    n = lin.A.shape[0]
    W = np.hstack([lin.B, lin.E, lin.G])
    M = np.zeros((n + W.shape[1], n + W.shape[1]))
    M[:n, :n], M[:n, n:] = lin.A, W
    phi = expm(M * dt)
    Ad, Wd = phi[:n, :n], phi[:n, n:]
    nu, nd = lin.B.shape[1], lin.E.shape[1]
    return Linearisation(Ad, Wd[:, :nu], Wd[:, nu:nu + nd], Wd[:, nu + nd:], lin.C, lin.D, lin.F, lin.H,
                         lin.point, lin.p, float(dt))


def transfer_function(lin: Linearisation, plant: Plant, source: str, output: str) -> tuple[np.ndarray, np.ndarray]:
    """``Y(s) / U(s)`` from one input or disturbance to one output of a continuous linearisation.

    Numerator and denominator as ascending coefficient arrays in ``s`` (the ``control.lti``
    convention): the denominator
    ``det(sI - A)`` from the eigenvalues of ``A``, the numerator
    ``C adj(sI - A) b + D det(sI - A)`` interpolated at ``n + 1`` points on a circle
    enclosing the eigenvalues (exact up to round-off for the small systems of loop design).
    """
    if lin.dt is not None:
        raise ValueError("transfer_function: needs the continuous linearisation (dt is None)")
    if source in plant.inputs:
        j = plant.index("inputs", source)
        b, feedthrough = lin.B[:, [j]], lin.D[:, j]
    else:
        j = plant.index("disturbances", source)
        b, feedthrough = lin.E[:, [j]], lin.F[:, j]
    k = plant.index("outputs", output)
    n = lin.A.shape[0]
    poles = np.linalg.eigvals(lin.A)
    den = Polynomial.fromroots(poles)
    s = np.exp(2j * np.pi * np.arange(n + 1) / (n + 1)) * (1.0 + np.max(np.abs(poles), initial=0.0))
    gain = np.array([(lin.C[[k], :] @ np.linalg.solve(si * np.eye(n) - lin.A, b)).item() for si in s])
    values = (gain + feedthrough[k]) * den(s)
    num = np.linalg.solve(np.vander(s, n + 1, increasing=True), values)
    return num.real, den.coef.real
