"""Mission segments, wind, flight models with mass as a state, trajectory optimisation and the
DC-bus power demand of a flown mission (arrives with the missions issue). See docs/architecture.md.
"""
