"""Linear time-varying energy-management MPC: a sparse QP solved by OSQP directly.

Each call linearises the coarse implicit step (:func:`~.model.linearised_step`) along
the last plan shifted by one step (a real-time iteration: one QP per sample), and
solves ``min 1/2 z'Pz + q'z, l <= Az <= u`` over ``z = [x_1..x_N / scale, u_0..u_N-1,
slacks]`` with OSQP. The sparsity pattern is fixed at construction, so a call updates
the values of ``A`` and the vectors ``q, l, u`` in place and warm-starts from the last
solution. :func:`solve_cvxpy` states the same QP in cvxpy for the cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import osqp
import scipy.sparse as sp

from hybriddesign.control.laws import HostLaw
from hybriddesign.control.mpc.model import CoarseModel, linearised_step
from hybriddesign.control.mpc.nmpc import FUEL_SCALE, Forecast
from hybriddesign.control.mpc.objective import Objective

LIMITS = (("bus_voltage", 1.0, "bus_max"), ("bus_voltage", -1.0, "bus_min"), ("soc", -1.0, "soc_min"),
          ("battery_current", 1.0, "battery_current_max"))


@dataclass
class QP:
    """``min 1/2 z'Pz + q'z`` subject to ``l <= A z <= u`` (P upper triangular, CSC)."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray


class Pattern:
    """A fixed CSC pattern filled from values given in triplet order."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> None:
        order = sp.coo_matrix((np.arange(1.0, rows.size + 1), (rows, cols)), shape=shape).tocsc()
        if order.nnz != rows.size:
            raise ValueError("pattern has duplicate entries")
        self.matrix, self.perm = order, order.data.astype(int) - 1

    def fill(self, values: np.ndarray) -> sp.csc_matrix:
        m = self.matrix.copy()
        m.data = np.asarray(values, dtype=float)[self.perm]
        return m


class LinearMPC:
    """The LTV-QP MPC as a host-law update (reads every state, writes ``throttle_cmd``).

    ``trust`` [kg per unit throttle squared] keeps each plan near the one it was
    linearised about. A failed QP applies the last plan's next move.
    """

    def __init__(self, model: CoarseModel, objective: Objective, horizon: int, forecast: Forecast,
                 fallback_throttle: float, trust: float = 1e-3, settings: Mapping[str, Any] | None = None) -> None:
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon = {horizon!r}, expected an integer >= 1")
        self.model, self.objective, self.horizon, self.forecast = model, objective, horizon, forecast
        self.trust, self.fallback_throttle = float(trust), float(fallback_throttle)
        self.nx = len(model.plant.states)
        self.scale = model.plant.scale("states")
        self.lin = linearised_step(model).map(horizon)
        self.settings = {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7,
                         "max_iter": 20000, **dict(settings or {})}
        self.x_plan: np.ndarray | None = None
        self.u_plan = np.full(horizon, self.fallback_throttle)
        self._patterns()
        self.solver: osqp.OSQP | None = None

    # --- layout -------------------------------------------------------------------
    def _ix(self, k: int) -> int:  # first column of x_{k+1}, k = 0..N-1
        return k * self.nx

    def _iu(self, k: int) -> int:
        return self.nx * self.horizon + k

    def _is(self, k: int, j: int) -> int:
        return self.nx * self.horizon + self.horizon + 4 * k + j

    def _patterns(self) -> None:
        n, nx = self.horizon, self.nx
        rows, cols = [], []
        for k in range(n):  # dynamics rows k*nx..: x_{k+1} - A x_k - B u_k
            r = np.repeat(np.arange(k * nx, (k + 1) * nx), nx)
            rows.append(r), cols.append(np.tile(np.arange(nx), nx) + self._ix(k))
            if k > 0:
                rows.append(r), cols.append(np.tile(np.arange(nx), nx) + self._ix(k - 1))
            rows.append(np.arange(k * nx, (k + 1) * nx)), cols.append(np.full(nx, self._iu(k)))
        base = n * nx
        for k in range(n):  # limit rows: sign (C x_{k+1} + D u_k) - s <= ...
            for j in range(4):
                r = base + 4 * k + j
                rows.append(np.full(nx + 2, r))
                cols.append(np.r_[np.arange(nx) + self._ix(k), self._iu(k), self._is(k, j)])
        base += 4 * n
        m = 5 * n  # bounds on u and s
        rows.append(base + np.arange(m)), cols.append(self._iu(0) + np.arange(m))
        self.rows, self.cols = np.concatenate(rows), np.concatenate(cols)
        self.size = self.nx * n + 5 * n
        self.A_pattern = Pattern(self.rows, self.cols, (base + m, self.size))
        du = sp.diags([np.full(n, 2.0), np.full(n - 1, -1.0)], [0, 1], shape=(n, n)).toarray()
        du[-1, -1] = 1.0  # sum of (u_k - u_k-1)^2 over k = 0..N-1 with u_-1 a parameter
        P = np.zeros((self.size, self.size))
        iu = slice(self._iu(0), self._iu(0) + n)
        P[iu, iu] = 2.0 * (self.objective.effort * du + self.trust * np.eye(n)) / FUEL_SCALE
        self.P = sp.csc_matrix(np.triu(P))

    # --- one QP ---------------------------------------------------------------------
    def qp(self, x0: np.ndarray, load: np.ndarray, u_prev: float) -> QP:
        """The QP linearised along the current plan from the measured state ``x0``."""
        m, o, n, nx, S = self.model, self.objective, self.horizon, self.nx, self.scale
        xbar = self.x_plan if self.x_plan is not None else np.repeat(x0[:, None], n + 1, axis=1)
        xbar = xbar.copy()
        xbar[:, 0] = x0
        d = m.disturbance(load)
        F, A, B, y, C, D = (np.asarray(v) for v in self.lin(xbar[:, :-1], self.u_plan[None, :], d, xbar[:, 1:]))
        A, C = A.reshape(nx, nx, n, order="F"), C.reshape(-1, nx, n, order="F")
        vals, lo, hi = [], [], []
        q = np.zeros(self.size)
        for k in range(n):
            Ak = A[:, :, k]
            c = F[:, k] - Ak @ xbar[:, k] - B[:, k] * self.u_plan[k]
            vals.append((np.eye(nx)).ravel())
            if k > 0:
                vals.append((-(Ak * S[None, :]) / S[:, None]).ravel())
                rhs = c / S
            else:
                rhs = (c + Ak @ x0) / S
            vals.append(-B[:, k] / S)
            lo.append(rhs), hi.append(rhs)
        fuel = m.index("fuel_mass_flow")
        for k in range(n):
            for j, (name, sign, bound) in enumerate(LIMITS):
                i = m.index(name)
                offset = y[i, k] - C[i, :, k] @ xbar[:, k + 1] - D[i, k] * self.u_plan[k]
                vals.append(np.r_[sign * C[i, :, k] * S, sign * D[i, k], -1.0])
                lo.append([-np.inf]), hi.append([sign * (getattr(o, bound) - offset)])
            q[self._ix(k):self._ix(k) + nx] += m.h * C[fuel, :, k] * S
            q[self._iu(k)] += m.h * D[fuel, k] - 2.0 * self.trust * self.u_plan[k]
            q[self._is(k, 0):self._is(k, 0) + 4] += o.slack_weight
        q[self._iu(0)] -= 2.0 * o.effort * u_prev
        soc = m.plant.index("states", "soc")
        q[self._ix(n - 1) + soc] -= o.soc_value * S[soc]
        vals.append(np.ones(5 * n))
        lo.append(np.r_[np.full(n, o.throttle_min), np.zeros(4 * n)])
        hi.append(np.r_[np.ones(n), np.full(4 * n, np.inf)])
        A_mat = self.A_pattern.fill(np.concatenate([np.ravel(v) for v in vals]))
        return QP(self.P, q / FUEL_SCALE, A_mat, np.concatenate(lo), np.concatenate(hi))

    def solve(self, qp: QP) -> tuple[np.ndarray | None, dict[str, Any]]:
        """OSQP on ``qp``: set up on the first call, then values updated in place and warm-started."""
        if self.solver is None:
            self.solver = osqp.OSQP()
            self.solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **self.settings)
        else:
            self.solver.update(q=qp.q, l=qp.l, u=qp.u, Ax=qp.A.data)
        res = self.solver.solve()
        status = str(res.info.status)
        ok = status in ("solved", "solved inaccurate") and res.x is not None and np.all(np.isfinite(res.x))
        return (np.asarray(res.x) if ok else None), {"status": status, "success": ok, "iterations": int(res.info.iter),
                                                   "objective": float(res.info.obj_val), "solve_s": float(res.info.run_time)}

    def __call__(self, t: float, signals: Mapping[str, float]) -> tuple[list[float], dict[str, Any]]:
        plant, n, nx = self.model.plant, self.horizon, self.nx
        x0 = plant.pack("states", signals)
        load = np.asarray(self.forecast(t + self.model.h * np.arange(n)), dtype=float)
        if self.x_plan is None:
            self.x_plan, _ = self.model.rollout(x0, self.u_plan, load)
        u_prev = self.u_plan[0]
        z, diagnostics = self.solve(self.qp(x0, load, u_prev))
        if z is not None:
            x = z[:nx * n].reshape(n, nx).T * self.scale[:, None]
            u = z[nx * n:nx * n + n]
            self.x_plan = np.concatenate([x0[:, None], x[:, 1:], x[:, -1:]], axis=1)
            applied, self.u_plan = float(u[0]), np.r_[u[1:], u[-1]]
        else:
            applied, self.u_plan = float(self.u_plan[0]), np.r_[self.u_plan[1:], self.u_plan[-1]]
        return [applied], {**diagnostics, "fallback": int(z is None)}

    def law(self, name: str = "energy_ltv") -> HostLaw:
        """This controller as a host law at the model's step, reading every plant state."""
        return HostLaw(name, self.model.h, self.model.plant.states, ("throttle_cmd",), self)


def solve_cvxpy(qp: QP, solver: str = "CLARABEL") -> np.ndarray:
    """The same QP stated in cvxpy and solved by an interior-point solver (the cross-check)."""
    import cvxpy as cp

    z = cp.Variable(qp.q.size)
    P = (qp.P + qp.P.T - sp.diags(qp.P.diagonal())).tocsc()
    finite_lo, finite_hi = np.isfinite(qp.l), np.isfinite(qp.u)
    Az = qp.A @ z
    constraints = [Az[np.flatnonzero(finite_lo)] >= qp.l[finite_lo], Az[np.flatnonzero(finite_hi)] <= qp.u[finite_hi]]
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(P)) + qp.q @ z), constraints).solve(solver=solver)
    return np.asarray(z.value)
