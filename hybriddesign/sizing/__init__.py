"""The component catalogue, vectorised evaluation of many candidate designs, and the optimisers
(exhaustive, mixed-integer, Pareto) that choose parts against endurance. See docs/architecture.md.
"""
