"""Parameter fits: a parameter the thesis omits fitted to a figure it reports (``fitting``); least
squares on ``Plant(p)`` and test-bench readers arrive with the identification issue. See docs/architecture.md.
"""
