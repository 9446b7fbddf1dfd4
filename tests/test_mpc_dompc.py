"""The do-mpc benchmark still imports and states the project's NMPC problem: one short step each."""

import numpy as np
import pytest

from hybriddesign import presets
from hybriddesign.control.mpc import units
from hybriddesign.control.mpc.model import Grid, QuasiStaticModel
from hybriddesign.powertrain import topologies as T

pytest.importorskip("do_mpc", reason="do-mpc (the optional bench extra) is not installed")
from benchmarks import mpc_dompc  # noqa: E402


def test_do_mpc_and_ours_apply_the_same_share_on_one_step():
    L = presets.load
    hardware = {r: L(r, p) for r, p in zip(("engine", "generator", "rectifier", "battery", "bus"),
                                           ("zenoah-g320rc", "maytech-mto6374-170", "three-phase-schottky-bridge",
                                            "lipo-12s-10000-25c", "thesis-passive-48v"))}
    topo = T.passive(*hardware.values())
    grid = Grid(np.linspace(0.0, 0.9, 4), np.linspace(300.0, 2700.0, 4), np.linspace(0.1, 1.0, 4))
    model = QuasiStaticModel.build(units.passive(topo, hardware), hardware, grid, 1.0, jit=False)
    rows = mpc_dompc.run(model, steps=1, horizon=5)
    assert [r["controller"] for r in rows] == list(mpc_dompc.AGREE) + ["do-mpc (ipopt)"]
    for row in rows:
        assert row["fallbacks"] == 0 and np.isfinite(row["median_ms"]), row
        if row["controller"] in mpc_dompc.AGREE:
            assert row["max_share_difference"] <= mpc_dompc.AGREE[row["controller"]], row
