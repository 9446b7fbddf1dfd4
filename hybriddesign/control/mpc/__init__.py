"""Energy-management MPC of the power unit: the prediction model, an NMPC and an LTV-QP MPC, DP.

- :mod:`.model`: the slow prediction model, the full power-train ``Plant`` stepped by
  backward Euler at the controller's coarse step (its fast states settle within a step);
- :mod:`.nmpc`: multiple shooting on those implicit steps through ``optim.Problem``;
- :mod:`.ltv`: the same problem linearised along the last plan, a sparse QP for OSQP
  (and stated in cvxpy for the cross-check);
- :mod:`.dp`: dynamic programming over a SoC grid on the quasi-static power split.
"""
