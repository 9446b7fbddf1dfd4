"""Closed-loop simulation of a plant under traced and host laws, profiles, events and metrics.
See docs/architecture.md.
"""
