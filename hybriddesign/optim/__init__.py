"""A thin layer over ``casadi.Opti``: scaled variables, bounds, warm start, the solver's status as a
result, silenced solver output. See docs/architecture.md.
"""
