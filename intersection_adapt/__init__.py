"""Experiment 2 of the paper: adapting DQN and behaviour-cloned agents at an unprotected
crossing.

Importing the package does one thing: it pins the numeric code paths
(``provenance.NUMERIC_PATHS``: the thread and instruction-set settings of the numeric
libraries), which must happen before torch and numpy's kernels start in this process. Git is
asked nothing on import: the checkout a run comes from is noted when a command or a study's
worker starts its work (``provenance.remember_start``) and read again when a record is
written."""

from intersection_adapt.provenance import pin_numeric_paths

pin_numeric_paths()
