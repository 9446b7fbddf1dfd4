"""Plots (matplotlib) and the study report (Markdown and HTML with the figures). See docs/architecture.md.
"""
