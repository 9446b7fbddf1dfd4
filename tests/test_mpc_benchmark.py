"""The MPC benchmark still builds the study's controllers and steps them (it is not run by the suite)."""

import numpy as np

from benchmarks import mpc as bench


def test_the_benchmark_steps_the_shipped_controllers_and_the_osqp_scaling_peer():
    opt = bench.kind.Options(share_points=5, load_points=4, soc_points=4, horizon=5, jit=False)
    model, mission = bench.model(opt), bench.harness.load_mission("pulsed")
    controllers = [bench.shipped(name, model, opt, mission) for name in ("mpc_qp", "mpc_nl")]
    controllers.append(bench.osqp_scaling_peer(bench.shipped("mpc_qp", model, opt, mission)))
    runs = bench.closed_loop(controllers, model, mission, 3)
    for run in runs:
        assert len(run["wall"]) == 3 and not run["fallback"].any() and np.isfinite(run["share"]).all()
