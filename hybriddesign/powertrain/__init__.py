"""Topologies assembled from the component models into one CasADi ODE ``xdot = f(x, u, p, d)``,
steady states, the one linearisation (``linear``) and discretisation (``discretise``) shared by
simulation, MPC, trajectory optimisation and fits. See docs/architecture.md.
"""
