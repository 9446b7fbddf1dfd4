"""Energy-management MPC step times at a 50-step horizon, against the issue's targets.

    python -m benchmarks.mpc [--steps 40] [--horizon 50]

Both MPCs (:mod:`hybriddesign.control.mpc.nmpc`, ipopt on multiple shooting, and
:mod:`hybriddesign.control.mpc.ltv`, OSQP on the sparse QP) run in closed loop on their
own coarse prediction model (2 s steps, passive topology, pulsed 1200/2400 W load) so
the figures are the controllers' alone; median, p99 and max of the wall time per call
and of the solver's own time. Targets: QP median < 0.5 ms, NMPC median < 2 ms. The
do-mpc comparison runs only when do-mpc is installed (``pip install .[bench]``).
"""

from __future__ import annotations

import argparse
import importlib.util
import time

import numpy as np

from benchmarks.machine import describe, table
from hybriddesign import presets
from hybriddesign.control.mpc.ltv import LinearMPC
from hybriddesign.control.mpc.model import CoarseModel
from hybriddesign.control.mpc.nmpc import NonlinearMPC
from hybriddesign.control.mpc.objective import Objective
from hybriddesign.powertrain import topologies as T

TARGETS_MS = {"mpc_qp": 0.5, "mpc_nl": 2.0}


def pulsed(t):
    return np.where(np.asarray(t) % 60.0 < 20.0, 2400.0, 1200.0)


def closed_loop(controller, model: CoarseModel, x0: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Call times [s], solver times [s] and fallbacks over ``steps`` samples on the coarse model."""
    plant, x, dx = model.plant, x0, np.zeros_like(x0)
    calls, solves, fallbacks = [], [], 0
    for k in range(steps):
        t = k * model.h
        start = time.perf_counter()
        u, diag = controller(t, plant.unpack("states", x))
        calls.append(time.perf_counter() - start)
        solves.append(diag["solve_s"])
        fallbacks += int(diag["fallback"])
        d = model.disturbance(np.array([float(pulsed(t))]))[:, 0]
        x_next = np.asarray(model.step(x, u, plant.p0, d, dx)[0], dtype=float).ravel()
        x, dx = x_next, x_next - x
    return np.array(calls), np.array(solves), fallbacks


def stats_ms(values: np.ndarray) -> dict[str, str]:
    return {"median_ms": f"{1e3 * np.median(values):.3f}", "p99_ms": f"{1e3 * np.percentile(values, 99):.3f}",
            "max_ms": f"{1e3 * np.max(values):.3f}"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--horizon", type=int, default=50)
    args = parser.parse_args()
    L = presets.load
    topo = T.passive(L("engine", "zenoah-g320rc"), L("generator", "maytech-mto6374-170"),
                     L("rectifier", "three-phase-schottky-bridge"), L("battery", "lipo-12s-10000-25c"),
                     L("bus", "thesis-passive-48v"))
    point = topo.steady_state({"throttle_cmd": 0.5}, {"load_power": 1500.0}, soc=0.6)
    model, objective = CoarseModel.build(topo.plant, 2.0), Objective(soc_value=0.5)
    x0 = topo.plant.pack("states", point.states)
    rows = []
    for name, controller in (("mpc_qp", LinearMPC(model, objective, args.horizon, pulsed, 0.5)),
                             ("mpc_nl", NonlinearMPC(model, objective, args.horizon, pulsed, 0.5))):
        calls, solves, fallbacks = closed_loop(controller, model, x0, args.steps)
        median = 1e3 * np.median(calls)
        rows.append({"controller": name, "horizon": args.horizon, "states": len(topo.plant.states),
                     "solver": "osqp" if name == "mpc_qp" else "ipopt", **stats_ms(calls),
                     "solver_median_ms": f"{1e3 * np.median(solves):.3f}", "fallbacks": fallbacks,
                     "target": f"median < {TARGETS_MS[name]} ms: {'met' if median < TARGETS_MS[name] else 'NOT met'}"})
    print(describe())
    print(table(rows, list(rows[0])))
    if importlib.util.find_spec("do_mpc") is None:
        print("do-mpc is not installed: the do-mpc step-time comparison is skipped (pip install .[bench])")
    else:
        print("do-mpc is installed, but the do-mpc statement of this problem is not written yet: comparison skipped")


if __name__ == "__main__":
    main()
