"""Experiment 1 of the paper: DQN regimes on a 3x3 grid, against exact Q-values.

Minimal and separate: no stable-baselines3, and from ``intersection_adapt`` only the small base
the two share (``argtypes``, ``atomic``, ``provenance``: argparse number types, atomic writes,
the commit and versions of a record); ``tests/test_layout.py`` holds it to that.
"""
