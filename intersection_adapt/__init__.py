"""Experiment 2 of the paper: adapting DQN and behaviour-cloned agents at an unprotected
crossing. Importing the package pins the numeric code paths (``provenance.NUMERIC_PATHS``)."""

from intersection_adapt.provenance import pin_numeric_paths

pin_numeric_paths()
