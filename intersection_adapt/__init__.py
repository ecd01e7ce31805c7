"""Experiment 2 of the paper: adapting DQN and behaviour-cloned agents at an unprotected
crossing. Importing the package pins the numeric code paths (``provenance.NUMERIC_PATHS``) and
notes the checkout the process runs (``provenance.remember_start``)."""

from intersection_adapt.provenance import pin_numeric_paths, remember_start

pin_numeric_paths()
remember_start()
