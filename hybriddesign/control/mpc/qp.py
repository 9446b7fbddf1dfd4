"""The energy manager's QP: the quasi-static problem linearised along a plan, solved by OSQP.

The SoC dynamics are linear and exact in the share (``soc_k+1 = soc_k - c_k a_k``), so SoC
is condensed out of the cost: the variables are ``z = [a_0..a_N-1, e_0..e_N-1, d_0..d_B-1]``
(battery shares, one normalised slack per step, the SoC drop in percent to the end of each
block of :data:`SOC_BLOCK` steps but the last) and the SoC at step ``k`` is
``soc_0 - sum_j<k c_j a_j``. Rows: the limits of :meth:`~.objective.Objective.limit_rows`
linearised in the share at the plan (each in its own unit; their SoC dependence evaluated
along the plan's SoC path, re-linearised every call), the SoC floor with the landing reserve,
the block drops' chain ``d_m = d_m-1 + sum_(j in block m) c_j a_j`` and bounds. Floor row
``k`` of block ``m`` is ``d_m-1 + sum_(j in block m, j <= k) c_j a_j - e_k <= soc_0 - floor_k``:
the constraints of the fully condensed floor, a dense lower triangle (1275 of 2125 entries of
``A`` at 50 steps), in 1107 entries. Cost: the step fuel to second order in the share (its SoC
dependence to first order, through the condensed SoC), the SoC value, effort on share
changes, a trust term around the plan, the slacks (linear and a small quadratic term).
Measured at 50 steps, pulsed mission (``benchmarks/mpc.py``): blocks of 5 take 35 ADMM
iterations a QP on average (p90 50; median 25, OSQP's first check), the full triangle 42
(p90 75), each iteration and the refactorisation on an update cheaper; blocks of 10 take 36,
of 25 38; the chain of every step's SoC (blocks of 1) 37, with plans at ``eps`` 1e-4 further
from those at 1e-7 (1.0e-3 against 0.7e-3 for the triangle, 20 steps; blocks of 5: 0.97e-3).
The sparsity pattern is fixed, so every QP after the first updates OSQP's ``P, A, q, u``
values in place (``l`` is constant) and warm-starts from the last solution, primal and dual,
shifted one step (:meth:`EnergyQP.shift`): without the duals OSQP restarts them from the
last QP's unshifted rows and, at the flat optimum of the co-state's terminal value, takes
twice the iterations. The rows' magnitudes differ by design (battery, engine and bus voltage
set the limits' share derivatives), so the QP is equilibrated (:func:`equilibrate`) once, on
the first QP, and every QP is handed to OSQP in those fixed scales with OSQP's own scaling
off: OSQP re-runs its equilibration on every ``P``/``A`` update otherwise (half its time at
50 steps), and without any equilibration most of a hover's QPs end at ``max_iter``. One
zero-copy call of a compiled CasADi Function mapped over the horizon gives every step's
limit rows, fuel derivatives and curvature; the build writes only the changing entries of
preallocated arrays through the patterns' index maps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from hybriddesign.control.mpc.model import QuasiStaticModel
from hybriddesign.control.mpc.objective import LIMITS, Objective

FUEL_SCALE = 1e-3  # kg: the objective's unit for the solver
SOC_SCALE = 0.01  # SoC variables in percent
NL = len(LIMITS)
OSQP_SETTINGS = {"verbose": False, "eps_abs": 1e-4, "eps_rel": 1e-4, "polishing": False, "max_iter": 4000}
OSQP_INFTY = 1e30  # osqp.constant("OSQP_INFTY"): bounds beyond are infinite
EQUILIBRATION = 10  # Ruiz iterations of the one equilibration (as OSQP's default scaling)
SOC_BLOCK = 5  # steps per block of the SoC floor rows (module doc)


@dataclass
class QP:
    """``min 1/2 z'Pz + q'z`` subject to ``l <= A z <= u`` (P upper triangular, CSC)."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray


class Pattern:
    """A fixed CSC pattern filled from values given in triplet order; ``at[t]`` is triplet ``t``'s place in ``data``."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> None:
        order = sp.coo_matrix((np.arange(1.0, rows.size + 1), (rows, cols)), shape=shape).tocsc()
        if order.nnz != rows.size:
            raise ValueError("pattern has duplicate entries")
        self.matrix, self.perm = order, order.data.astype(int) - 1
        self.at = np.empty_like(self.perm)
        self.at[self.perm] = np.arange(self.perm.size)

    def fill(self, values: np.ndarray) -> sp.csc_matrix:
        m = self.matrix.copy()
        m.data = np.asarray(values, dtype=float)[self.perm]
        return m


class EnergyQP:
    """The QP of an ``horizon``-step plan, its fixed patterns, and OSQP set up once then updated.

    The QP's arrays are preallocated: :meth:`build` rewrites only the entries that change
    (through the patterns' index maps) and returns the same :class:`QP` every call.
    ``settings`` override :data:`OSQP_SETTINGS`; OSQP's own ``scaling`` is always off (the
    QP reaches it equilibrated once, module doc). ``block`` is the steps per block of the SoC
    floor rows (module doc; ``block >= horizon``: the fully condensed floor).
    """

    def __init__(self, model: QuasiStaticModel, objective: Objective, horizon: int, trust: float = 1e-4,
                 slack_curvature: float = 1.0, settings: Mapping[str, Any] | None = None, block: int = SOC_BLOCK
                 ) -> None:
        if not (isinstance(horizon, int) and horizon >= 2):
            raise ValueError(f"horizon = {horizon!r}, expected an integer >= 2")
        self.model, self.objective, self.n, self.trust = model, objective, horizon, float(trust)
        if not (isinstance(block, int) and block >= 1):
            raise ValueError(f"SoC floor block = {block!r}, expected an integer >= 1")
        self.block = block
        self.slack_curvature = float(slack_curvature)
        self.bounds = (float(model.grid.share[0]), float(model.grid.share[-1]))
        self.settings = {**OSQP_SETTINGS, **dict(settings or {}), "scaling": 0}
        self.solver: osqp.OSQP | None = None
        self.scaled: QP | None = None
        self.duals: np.ndarray | None = None  # the last solution's, in the QP's units (warm start with ``warm``)
        self._patterns()
        self._buffers(model.mapped(("energy_qp", objective, self.trust), horizon, self.stage))

    def stage(self, a, p, s, y):
        """One step's QP data at the plan: the scaled limit rows' share derivatives ``ga`` and
        right-hand sides ``ga a - g``, the fuel's curvature (plus the trust term), its
        linear coefficient ``fuel_a - curvature a`` and its SoC derivative (fuel per step, kg)."""
        m, o = self.model, self.objective
        fields = [y[m.index(f)] for f in ("torque_margin", "bus_voltage", "speed_rpm", "generator_current")]
        g = ca.vertcat(*o.limit_rows(*fields, m.current(a, p))) / ca.DM(o.limit_scales())
        ga = ca.jacobian(g, a)
        fuel = m.h * y[m.index("fuel_mass_flow")]
        fa = ca.jacobian(fuel, a)
        curvature = ca.fmax(ca.jacobian(fa, a), 0.0) + self.trust
        return ca.vertcat(ga, ga * a - g, curvature, fa - curvature * a, ca.jacobian(fuel, s))

    def _patterns(self) -> None:
        """The fixed patterns of ``A`` and ``P``; the places in ``A`` of the SoC entries, which change (shares'
        indices ``soc_shares``, signs ``soc_signs``): the floor rows' within their block, the chain's."""
        n, k, block = self.n, np.arange(self.n), self.block
        self.nb = nb = (n - 1) // block  # drop variables: the ends of every block but the last
        limit_rows = NL * k[:, None] + np.arange(NL)[None, :]
        fk, fj = np.tril_indices(n)
        within = fj // block == fk // block
        fk, fj = fk[within], fj[within]  # floor row k: shares j <= k of k's block
        later = k[k >= block]  # floor rows after the first block: their block's start drop
        cj, m = np.arange(nb * block), np.arange(nb)  # chain row m: block m's shares
        floor, chain, drops = NL * n, (NL + 3) * n, 2 * n
        rows = [limit_rows.ravel(), limit_rows.ravel(), floor + fk, chain + cj // block, floor + k, floor + later,
                (NL + 1) * n + k, (NL + 2) * n + k, chain + m, chain + m[1:]]
        cols = [np.repeat(k, NL), np.repeat(n + k, NL), fj, cj, n + k, drops + later // block - 1, k, n + k,
                drops + m, drops + m[:-1]]
        self.soc_shares, self.soc_signs = np.r_[fj, cj], np.r_[np.ones(fj.size), -np.ones(cj.size)]
        self.A_values_const = np.r_[np.zeros(self.soc_shares.size), -np.ones(n), np.ones(later.size + 2 * n + nb),
                                    -np.ones(m[1:].size)]
        self.A_pattern = Pattern(np.concatenate(rows), np.concatenate(cols), ((NL + 3) * n + nb, 2 * n + nb))
        self.P_pattern = Pattern(np.r_[k, k[:-1], n + k], np.r_[k, k[1:], n + k], (2 * n + nb, 2 * n + nb))

    def _buffers(self, stage: ca.Function) -> None:
        """The QP's arrays with their constant entries, the places of the changing ones, and the
        stage Function's zero-copy call on the plan, load and SoC path buffers."""
        n, o, nl = self.n, self.objective, NL * self.n
        at = self.A_pattern.at
        self.A_at = np.r_[at[:nl], at[2 * nl:2 * nl + self.soc_shares.size]]  # changing: limit rows' ga, SoC's c
        A = self.A_pattern.fill(np.r_[np.zeros(nl), -np.ones(nl), self.A_values_const])
        effort = np.full(n, 4.0 * o.effort)  # effort sum (a_k - a_k-1)^2: 2 effort D'D
        effort[-1] = 2.0 * o.effort
        self.effort = effort
        P = self.P_pattern.fill(np.r_[effort, np.full(n - 1, -2.0 * o.effort),
                                      np.full(n, self.slack_curvature * o.slack_weight)] / FUEL_SCALE)
        self.diagonal_at = self.P_pattern.at[:n]
        lo = np.r_[np.full((NL + 1) * n, -np.inf), np.full(n, self.bounds[0]), np.zeros(n + self.nb)]
        hi = np.r_[np.zeros((NL + 1) * n), np.full(n, self.bounds[1]), np.full(n, np.inf), np.zeros(self.nb)]
        q = np.r_[np.zeros(n), np.full(n, o.slack_weight / FUEL_SCALE), np.zeros(self.nb)]
        self.data = QP(P, q, A, lo, hi)
        self.u_limits = hi[:nl].reshape(n, NL).T  # a view: limit row (i, k) is hi[NL k + i]
        self.share, self.load, self.soc = np.zeros(n), np.zeros(n), np.zeros(n + 1)
        self.c, self.later_fs, self.temp = np.zeros(n), np.zeros(n), np.zeros(n)  # later_fs[-1] stays 0
        self.A_values = np.zeros(self.A_at.size)
        self.warm, self.c_next = np.zeros(2 * n + self.nb), np.zeros(n)
        self.warm_head, self.warm_drops = self.warm[:2 * n].reshape(2, n), self.warm[2 * n:]
        self.block_ends = slice(self.block - 1, self.nb * self.block, self.block)
        self.out = np.zeros((n, 2 * NL + 3))  # column-major (2 NL + 3, n), as CasADi writes it
        self.buffer, self.evaluate = stage.buffer()
        for i, arg in enumerate((self.share, self.load, self.soc[:-1])):
            self.buffer.set_arg(i, memoryview(arg))
        self.buffer.set_res(0, memoryview(self.out))

    def build(self, soc0: float, load: np.ndarray, floor: np.ndarray, share: np.ndarray, a_prev: float
              ) -> tuple[QP, np.ndarray]:
        """The QP linearised along the plan ``share`` from ``soc0``; and the plan's SoC path ``soc_0..soc_N``
        (both this object's buffers, overwritten by the next call). ``c`` keeps each step's SoC per unit share."""
        m, o, n, qp, nl = self.model, self.objective, self.n, self.data, NL * self.n
        c, soc, later_fs, t = self.c, self.soc[1:], self.later_fs, self.temp
        np.multiply(m.current(1.0, load), m.h, out=c)
        c /= m.capacity
        self.share[:], self.load[:] = share, load
        self.soc[0] = soc0
        np.multiply(c, share, out=t)
        np.add.accumulate(t, out=soc)  # np.cumsum without its dispatch
        np.subtract(soc0, soc, out=soc)
        self.evaluate()
        out = self.out.T
        curvature, fuel_share, fuel_soc = out[2 * NL], out[2 * NL + 1], out[2 * NL + 2]
        self.A_values[:nl].reshape(n, NL)[:] = self.out[:, :NL]  # ga: the first NL n places of A_at (step-major)
        soc_values = self.A_values[nl:]
        np.take(c, self.soc_shares, out=soc_values)
        soc_values *= self.soc_signs
        soc_values /= SOC_SCALE
        qp.A.data[self.A_at] = self.A_values
        self.u_limits[:] = out[NL:2 * NL]
        self.fuel_soc = fuel_soc
        u_floor = qp.u[nl:nl + n]
        np.subtract(soc0, floor, out=u_floor)
        u_floor /= SOC_SCALE
        np.add(curvature, self.effort, out=t)
        t /= FUEL_SCALE
        qp.P.data[self.diagonal_at] = t
        np.add.accumulate(fuel_soc[:0:-1], out=later_fs[-2::-1])  # sum over k > j of the fuel's SoC derivative at k
        q = qp.q[:n]
        np.subtract(o.soc_value, later_fs, out=q)
        q *= c
        q += fuel_share
        q /= FUEL_SCALE
        qp.q[0] -= 2.0 * o.effort * a_prev / FUEL_SCALE
        return qp, self.soc

    def solve(self, qp: QP, warm: np.ndarray | None = None) -> tuple[np.ndarray | None, dict[str, Any]]:
        """OSQP on ``qp`` in the scales of the first QP: set up on the first call, then values
        updated in place; warm-started. The solution and objective are in ``qp``'s units."""
        if self.solver is None:
            self._scales(qp)
        s = self.scaled
        np.multiply(qp.P.data, self.P_scale, out=s.P.data)
        np.multiply(qp.A.data, self.A_scale, out=s.A.data)
        np.multiply(qp.q, self.q_scale, out=s.q)
        np.multiply(qp.u, self.E, out=s.u)
        np.minimum(s.u, OSQP_INFTY, out=s.u)  # OSQP's infinity, as its setup and update clip u
        update = self.solver is not None
        if not update:
            self.solver = osqp.OSQP()
            self.solver.setup(s.P, s.q, s.A, s.l, s.u, **self.settings)
        x, y = None, None
        if warm is not None:
            x = np.divide(warm, self.D, out=self.warm_x)
            if self.duals is not None:
                y = np.multiply(self.duals, self.cost, out=self.warm_y)
                y /= self.E
        x, y, info = osqp_solve(self.solver, s if update else None, x, y)
        ok = info.status in ("solved", "solved inaccurate") and np.isfinite(x).all()
        self.duals = None
        if ok:
            self.duals = np.multiply(self.E, y, out=self.last_duals)
            self.duals /= self.cost
        return (self.D * x if ok else None), {"status": info.status, "success": ok, "iterations": int(info.iter),
                                              "objective": float(info.obj_val) / self.cost,
                                              "solve_s": float(info.run_time)}

    def _scales(self, qp: QP) -> None:
        """The fixed scales from ``qp``: variables ``D``, rows ``E``, cost; per-entry factors of ``q``, ``P`` and ``A``."""
        self.D, self.E, self.cost = equilibrate(qp.P, qp.q, qp.A, EQUILIBRATION)
        columns = [np.repeat(np.arange(m.shape[1]), np.diff(m.indptr)) for m in (qp.P, qp.A)]
        self.q_scale = self.cost * self.D
        self.P_scale = self.cost * self.D[qp.P.indices] * self.D[columns[0]]
        self.A_scale = self.E[qp.A.indices] * self.D[columns[1]]
        self.scaled = QP(qp.P.copy(), qp.q.copy(), qp.A.copy(), self.E * qp.l, qp.u.copy())
        self.warm_x, self.warm_y, self.last_duals = np.zeros(qp.q.size), np.zeros(qp.u.size), np.zeros(qp.u.size)

    def shift(self, z: np.ndarray) -> np.ndarray:
        """The solution ``z`` moved one step on: shares and slacks with their last step repeated, the block
        drops those of the shifted shares at the last build's ``c`` shifted; the next warm start (a buffer of
        this object, overwritten by the next call). The last duals move with it, in place (each row
        block's last step repeated, the chain's as they are)."""
        n, head, c, t = self.n, self.warm_head, self.c_next, self.temp
        blocks = z[:2 * n].reshape(2, n)
        head[:, :-1] = blocks[:, 1:]
        head[:, -1] = blocks[:, -1]
        if self.nb:
            c[:-1] = self.c[1:]
            c[-1] = self.c[-1]
            np.multiply(c, head[0], out=t)
            np.add.accumulate(t, out=t)
            np.divide(t[self.block_ends], SOC_SCALE, out=self.warm_drops)
        if self.duals is not None:
            limits, rest = self.duals[:NL * n].reshape(n, NL), self.duals[NL * n:(NL + 3) * n].reshape(3, n)
            limits[:-1], rest[:, :-1] = limits[1:].copy(), rest[:, 1:].copy()
        return self.warm

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shares and slacks of a solution."""
        return z[:self.n], z[self.n:2 * self.n]


def osqp_solve(solver: osqp.OSQP, qp: QP | None, x: np.ndarray | None, y: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray, Any]:
    """``solver`` (set up) through its C extension object: ``qp``'s ``q, u, P, A`` values handed over if
    given (``l`` constant, ``u`` within OSQP's infinity), warm-started from ``x`` and ``y`` if given,
    solved; the solution, its duals and the C solver's info (``status``, ``iter``, ``obj_val``, ``run_time``).

    osqp 1.x's ``OSQP.update/warm_start/solve`` make the same C calls with the same values, plus
    ~40 us a QP here (a tenth of the step): ``update`` re-clips ``l, u`` to OSQP's infinity, looking
    the constant up through an import, and copies into a derivative cache; ``solve`` copies the info
    into a namespace through ``getattr`` of every field."""
    c = solver._solver
    if qp is not None:
        c.update_data_vec(q=qp.q, l=None, u=qp.u)
        c.update_data_mat(P_x=qp.P.data, P_i=None, A_x=qp.A.data, A_i=None)
    if x is not None or y is not None:
        c.warm_start(x, y)
    c.solve()
    solution = c.solution
    return solution.x, solution.y, c.info


def equilibrate(P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, iterations: int, bounds: tuple = (1e-4, 1e4)
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Ruiz equilibration of the KKT matrix ``[P A'; A 0]`` (``P`` upper triangular) and a cost scale.

    Returns ``D`` (variables), ``E`` (rows) and ``c``: the QP ``c D P D``, ``c D q``, ``E A D``,
    ``E l``, ``E u`` in ``D``-scaled variables has KKT columns of near unit infinity norm and a
    cost of unit size (the solution is ``D`` times its solution). Each iteration divides every column and row by the square root of its largest
    entry (clipped to ``bounds``), then the cost by the larger of ``P``'s mean column norm and ``|q|``.
    """
    P = abs(P + P.T - sp.diags(P.diagonal())).tocsc()
    A, q = abs(A).tocsc(), np.abs(q)
    D, E, c = np.ones(P.shape[0]), np.ones(A.shape[0]), 1.0

    def norms(m: sp.spmatrix, axis: int) -> np.ndarray:
        return np.asarray(m.max(axis=axis).todense()).ravel()

    for _ in range(iterations):
        d = 1.0 / np.sqrt(np.clip(np.maximum(norms(P, 0), norms(A, 0)), *bounds))
        e = 1.0 / np.sqrt(np.clip(norms(A, 1), *bounds))
        P, A, q = sp.diags(d) @ P @ sp.diags(d), sp.diags(e) @ A @ sp.diags(d), d * q
        D, E = D * d, E * e
        g = 1.0 / float(np.clip(max(norms(P, 0).mean(), q.max()), *bounds))
        P, q, c = g * P, g * q, g * c
    return D, E, c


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
