"""Experiment 1 of the paper: DQN regimes on a 3x3 grid, against exact Q-values.

Minimal and separate: it imports nothing from ``intersection_adapt`` and no stable-baselines3.
"""
