"""Experiment 2 of the paper: adapting DQN and behaviour-cloned agents at an unprotected
crossing."""
