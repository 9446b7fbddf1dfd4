"""Discretisation of a plant ``xdot = f(x, u, p, d)`` over a step ``h``, written once.

Shared by the simulator, MPC, trajectory optimisation and fits:

- :func:`implicit_residual`: the stage equations of backward Euler (order 1) or the
  2-stage Radau IIA method (order 3), both L-stable, as a residual ``R(Z, x, u, p, d)``
  whose root ``Z`` holds the stage states (the last stage is the state at ``t + h``).
  An optimiser imposes ``R = 0`` as a constraint (multiple shooting on implicit steps);
  the simulator solves it by Newton's method (:func:`newton_step`).
- :func:`newton_step`: one implicit step solved by a fixed number of Newton iterations
  unrolled into the expression graph (compilable), with its scaled residual.
- :func:`rk4_step`: classical explicit Runge-Kutta (non-stiff plants and previews).
- :func:`collocation`: Legendre or Radau collocation polynomials on one interval
  (direct collocation of trajectory problems).

Inputs, parameters and disturbances are held over the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hybriddesign.powertrain.plant import Plant

IMPLICIT = ("backward_euler", "radau2")
_BUTCHER = {
    "backward_euler": (np.array([[1.0]]), (1.0,)),
    "radau2": (np.array([[5 / 12, -1 / 12], [3 / 4, 1 / 4]]), (1 / 3, 1.0)),  # Radau IIA, b = last row
}


def _symbols(plant: Plant, sym=ca.SX):
    return (sym.sym("x", len(plant.states)), sym.sym("u", len(plant.inputs)),
            sym.sym("p", len(plant.parameters)), sym.sym("d", len(plant.disturbances)))


def stage_nodes(method: str) -> tuple[float, ...]:
    """Stage times ``c_i`` of an implicit method, as fractions of the step."""
    _check_method(method)
    return _BUTCHER[method][1]


def implicit_residual(plant: Plant, method: str, h: float, sym=ca.SX) -> ca.Function:
    """``R(Z, x, u, p, d)``: stage equations ``Z_i - x - h sum_j a_ij f(Z_j, u, p, d)`` of one step.

    ``Z`` stacks the stage states (one for backward Euler, two for Radau IIA); its last
    ``nx`` entries are the state at ``t + h``.
    """
    _check_method(method)
    a, _ = _BUTCHER[method]
    stages, nx = a.shape[0], len(plant.states)
    Z = sym.sym("Z", nx * stages)
    x, u, p, d = _symbols(plant, sym)
    zs = [Z[i * nx:(i + 1) * nx] for i in range(stages)]
    fs = [plant.rhs(z, u, p, d) for z in zs]
    res = [zs[i] - x - h * sum(a[i, j] * fs[j] for j in range(stages)) for i in range(stages)]
    return ca.Function(f"{plant.name}_{method}_residual", [Z, x, u, p, d], [ca.vertcat(*res)],
                       ["Z", "x", "u", "p", "d"], ["residual"])


def newton_step(plant: Plant, method: str, h: float, iterations: int, sym=ca.SX,
                sparse_qr: bool = False) -> ca.Function:
    """``(x, u, p, d, dx) -> (x_next, scaled residual)`` by ``iterations`` unrolled Newton steps.

    ``dx`` is the previous step's increment: Newton starts from the linear extrapolation
    ``x + c_i dx`` at each stage time, which halves the iterations needed on smooth
    stretches. The residual is scaled by ``1 + |x|_inf``: a caller checks it, so an
    unconverged step is detected, not silent. ``sparse_qr`` (SX only): solve each Newton
    system by a sparse Householder QR in a fill-reducing column order, stable without
    pivoting on values (on the 14 x 14 Radau Jacobian of the passive plant, 80 non-zeros,
    1.6 k instructions against 3.7 k for ``ca.solve``; the simulator's choice). The
    default, ``ca.solve``, differs from it by rounding only (the shipped fits used it).
    """
    residual = implicit_residual(plant, method, h, sym)
    x, u, p, d = _symbols(plant, sym)
    dx = sym.sym("dx", len(plant.states))
    Z = ca.vertcat(*[x + c * dx for c in stage_nodes(method)])
    z = sym.sym("z", Z.numel())
    r = residual(z, x, u, p, d)
    jac = ca.Function("residual_jac", [z, x, u, p, d], [r, ca.jacobian(r, z)])
    for _ in range(iterations):
        value, J = jac(Z, x, u, p, d)
        Z = Z - (ca.qr_solve(value, *ca.qr_sparse(J)) if sparse_qr and sym is ca.SX else ca.solve(J, value))
    scaled = ca.norm_inf(residual(Z, x, u, p, d)) / (1.0 + ca.norm_inf(x))
    return ca.Function(f"{plant.name}_newton_step", [x, u, p, d, dx], [Z[-len(plant.states):], scaled],
                       ["x", "u", "p", "d", "dx"], ["x_next", "residual"])


def rootfinder_step(plant: Plant, method: str, h: float, sym=ca.MX) -> ca.Function:
    """As :func:`newton_step`, iterated to tolerance by CasADi's ``rootfinder`` (not compilable)."""
    residual = implicit_residual(plant, method, h, ca.SX)
    x, u, p, d = _symbols(plant, sym)
    dx = sym.sym("dx", len(plant.states))
    solver = ca.rootfinder("newton_step", "newton", residual, {"abstol": 1e-12, "max_iter": 50, "error_on_fail": False})
    Z = solver(ca.vertcat(*[x + c * dx for c in stage_nodes(method)]), x, u, p, d)
    scaled = ca.norm_inf(residual(Z, x, u, p, d)) / (1.0 + ca.norm_inf(x))
    return ca.Function(f"{plant.name}_rootfinder_step", [x, u, p, d, dx], [Z[-len(plant.states):], scaled],
                       ["x", "u", "p", "d", "dx"], ["x_next", "residual"])


def rk4_step(plant: Plant, h: float, sym=ca.SX) -> ca.Function:
    """``(x, u, p, d) -> x_next``: one classical Runge-Kutta step of order 4."""
    x, u, p, d = _symbols(plant, sym)
    k1 = plant.rhs(x, u, p, d)
    k2 = plant.rhs(x + 0.5 * h * k1, u, p, d)
    k3 = plant.rhs(x + 0.5 * h * k2, u, p, d)
    k4 = plant.rhs(x + h * k3, u, p, d)
    x_next = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"{plant.name}_rk4", [x, u, p, d], [x_next], ["x", "u", "p", "d"], ["x_next"])


@dataclass(frozen=True)
class Collocation:
    """Collocation on one interval of length ``h``: ``defects(x0, Xc, u, p, d) -> (defects, x_end)``.

    ``Xc`` is ``nx x degree`` (the state at each collocation point); ``defects`` vanish
    when the polynomial through ``x0`` and ``Xc`` satisfies the ODE at every point;
    ``x_end`` is its value at the interval's end (continuity constraint for the next).
    ``tau``: collocation points in (0, 1].
    """

    defects: ca.Function
    tau: np.ndarray
    degree: int


def collocation(plant: Plant, h: float, degree: int = 3, scheme: str = "radau") -> Collocation:
    """Lagrange collocation of ``degree`` at Legendre or Radau points (``scheme``) over a step ``h``."""
    if scheme not in ("radau", "legendre"):
        raise ValueError(f"collocation: scheme = {scheme!r}, expected 'radau' or 'legendre'")
    if not (isinstance(degree, int) and 1 <= degree <= 9):
        raise ValueError(f"collocation: degree = {degree!r}, expected an integer in 1..9")
    tau = np.array([0.0, *ca.collocation_points(degree, scheme)])
    C, D = np.zeros((degree + 1, degree + 1)), np.zeros(degree + 1)
    for j in range(degree + 1):
        basis = np.poly1d([1.0])
        for r in range(degree + 1):
            if r != j:
                basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = basis(1.0)
        derivative = np.polyder(basis)
        C[j, :] = [derivative(t) for t in tau]
    x0, u, p, d = _symbols(plant)
    Xc = ca.SX.sym("Xc", len(plant.states), degree)
    points = ca.horzcat(x0, Xc)
    defects = [points @ C[:, k] - h * plant.rhs(Xc[:, k - 1], u, p, d) for k in range(1, degree + 1)]
    x_end = points @ D
    fn = ca.Function(f"{plant.name}_collocation", [x0, Xc, u, p, d], [ca.vertcat(*defects), x_end],
                     ["x0", "Xc", "u", "p", "d"], ["defects", "x_end"])
    return Collocation(fn, tau[1:], degree)


def _check_method(method: str) -> None:
    if method not in IMPLICIT:
        raise ValueError(f"method = {method!r}, expected one of {IMPLICIT}")
