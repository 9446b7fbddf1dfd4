"""The controller contract (traced and host laws), damping-optimum design rules, the discrete PID
and the thesis' loop designs; energy-management MPC and rule-based baselines. See docs/architecture.md.
"""
