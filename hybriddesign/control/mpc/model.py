"""The energy manager's prediction model: the full plant at a coarse implicit step.

The prediction model is the power-train ``Plant`` itself (no copy of its equations),
discretised by backward Euler (:func:`hybriddesign.powertrain.discretise.implicit_residual`)
at the energy manager's step ``h`` of seconds. Backward Euler is L-stable, so the
millisecond states (speed, generator current, bus voltage) settle to their quasi-static
values within one step while SoC integrates: the quasi-static power split with SoC as
the slow state, written by the component models of ``models/`` through the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hybriddesign.powertrain import discretise
from hybriddesign.powertrain.plant import Plant

OUTPUTS = ("fuel_mass_flow", "bus_voltage", "battery_current", "soc", "generator_current", "speed_rpm")


@dataclass(frozen=True)
class CoarseModel:
    """``plant`` at backward-Euler step ``h`` [s], its load disturbance ``load_power``.

    ``residual(Z, x, u, p, d)`` is the implicit step (multiple shooting imposes it);
    ``step(x, u, p, d, dx)`` solves it by CasADi's rootfinder (roll-outs, DP tables);
    ``outputs(x, u, p, d)`` the outputs named in :data:`OUTPUTS`.
    """

    plant: Plant
    h: float
    residual: ca.Function
    step: ca.Function

    @classmethod
    def build(cls, plant: Plant, h: float) -> "CoarseModel":
        if not (h > 0 and np.isfinite(h)):
            raise ValueError(f"prediction step h = {h!r} s, expected a finite number > 0")
        missing = [n for n in OUTPUTS if n not in plant.outputs]
        if missing or "throttle_cmd" not in plant.inputs:
            raise ValueError(f"plant {plant.name}: the energy manager needs input throttle_cmd and outputs "
                             f"{', '.join(OUTPUTS)} (missing: {', '.join(missing) or 'throttle_cmd'})")
        return cls(plant, float(h), discretise.implicit_residual(plant, "backward_euler", h),
                   discretise.rootfinder_step(plant, "backward_euler", h))

    def index(self, name: str) -> int:
        """Row of output ``name`` in ``plant.output``."""
        return self.plant.index("outputs", name)

    def disturbance(self, load_power: np.ndarray) -> np.ndarray:
        """Disturbance columns ``(nd, N)`` for a load-power forecast [W] (other loads at their defaults)."""
        base = self.plant.pack("disturbances", {})
        d = np.repeat(base[:, None], len(load_power), axis=1)
        d[self.plant.index("disturbances", "load_power"), :] = load_power
        return d

    def rollout(self, x0: np.ndarray, throttle: np.ndarray, load_power: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(nx, N+1)`` and outputs ``(ny, N)`` (at the step ends) under a throttle plan."""
        p, d = self.plant.p0, self.disturbance(load_power)
        xs, ys, dx = [np.asarray(x0, dtype=float)], [], np.zeros(len(x0))
        for k, u in enumerate(throttle):
            x = np.asarray(self.step(xs[-1], [u], p, d[:, k], dx)[0], dtype=float).ravel()
            dx = x - xs[-1]
            xs.append(x)
            ys.append(np.asarray(self.plant.output(x, [u], p, d[:, k]), dtype=float).ravel())
        return np.array(xs).T, np.array(ys).T


def linearised_step(model: CoarseModel) -> ca.Function:
    """``(x, u, d, x_next) -> (F, A, B, y, C, D)``: the implicit step linearised at a guess of its end.

    ``F = x_next - R_Z^-1 R`` is one Newton correction of the guess (the step's end to
    first order), ``A = -R_Z^-1 R_x`` and ``B = -R_Z^-1 R_u`` its sensitivities
    (implicit function theorem on ``R(Z, x, u) = 0``), ``y, C, D`` the outputs at the end
    and their Jacobians in the state and the throttle. Mapped over a horizon by the LTV-MPC.
    """
    plant = model.plant
    nx, nd = len(plant.states), len(plant.disturbances)
    x, z = ca.SX.sym("x", nx), ca.SX.sym("z", nx)
    u, d = ca.SX.sym("u", 1), ca.SX.sym("d", nd)
    r = model.residual(z, x, u, plant.p0, d)
    rz = ca.jacobian(r, z)
    correction = ca.solve(rz, ca.horzcat(r, ca.jacobian(r, x), ca.jacobian(r, u)))
    y = plant.output(z, u, plant.p0, d)
    return ca.Function("linearised_step", [x, u, d, z],
                       [z - correction[:, 0], -correction[:, 1:nx + 1], -correction[:, nx + 1:],
                        y, ca.jacobian(y, z), ca.jacobian(y, u)],
                       ["x", "u", "d", "x_next"], ["F", "A", "B", "y", "C", "D"])
