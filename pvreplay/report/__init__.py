"""Metrics with the paper's definitions, run-time tables and plots of replay runs.

Kept apart from ``pipeline`` (no numerics of the controller here) and from ``io`` (no
file formats): these modules turn ``frames.csv`` columns into numbers and figures.
"""
