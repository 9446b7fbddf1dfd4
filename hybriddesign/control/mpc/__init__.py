"""Energy-management MPC of the passive and semi-active power units: the slow-state model, the QP, NMPC, LTV-MPC, DP.

- :mod:`.model`: the prediction model, the plant's own steady states over battery share,
  load and SoC, fitted (SoC the one state); :mod:`.units`: the units it is built for;
- :mod:`.objective`: fuel, the SoC value, effort and the soft limits (landing reserve included);
- :mod:`.qp`: that problem linearised along a plan as a sparse QP for OSQP (and in cvxpy
  for the cross-check);
- :mod:`.ltv`: the LTV-MPC, one QP per sample; :mod:`.nmpc`: the SQP NMPC, ipopt its reference;
- :mod:`.dp`: dynamic programming over a SoC grid on the same model, tracked in closed loop.
"""
